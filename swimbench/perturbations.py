"""Perturbed settings of the protocol, for the robustness track: where feedback should matter.

The paper's environment is deterministic from one initial state, so an open-loop gait is all a
policy needs. A :class:`Perturbation` adds four independent, seeded disturbances, each with a level
in [0, 1] (0 is the paper's protocol; :data:`LEVELS` are the levels the robustness config uses):

========================  =====================================================================
``start``                 at reset, the shape is drawn uniformly between alpha0 and a uniform
                          point of the joint box (level 1: anywhere in the box), and the heading
                          uniformly in [-level pi, level pi] rad
``action_noise``          every step, Gaussian noise of standard deviation level * v_max (rad/s)
                          is added to each joint velocity before the environment's clips
``mismatch``              at reset, the swimmer's physical parameters are drawn from
                          [1 - level, 1 + level] times their nominal values (low Re: link length
                          and drag ratio; high Re: link length, ellipse aspect ratio a/b and fluid
                          density); the reward's distance scale stays the nominal fluid's
``shove``                 once per episode, at a step drawn uniformly from the middle half of the
                          episode, the heading jumps by level * pi/2 rad (random sign) and the
                          shape by level * alpha_max * u, u uniform in [-1, 1]^(N-1) (clipped to the
                          joint box)
========================  =====================================================================

Two physical facts to keep in mind when reading results: the local connection is homogeneous of
degree zero in the per-link tensor, so at low Re the overall drag coefficient cancels (only the
drag *ratio* is drawn), and at high Re with massless links the fluid density cancels too (it
matters only with ``link_density``). The draws come from the environment's own generator, seeded
by ``reset(seed=...)`` (single environment) or ``seed(...)`` (vector environment), so an
evaluation on held-out seeds is exactly reproducible.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from swimbench.model import Swimmer, make_swimmer

#: The levels of each disturbance used by ``configs/robustness.toml``.
LEVELS = (0.0, 0.1, 0.25, 0.5)


@dataclass(frozen=True)
class Perturbation:
    """Levels in [0, 1] of the four disturbances (see the module docstring); all 0 is the paper's
    deterministic protocol."""

    start: float = 0.0
    """random initial shape (toward anywhere in the joint box) and heading (up to +-pi)"""
    action_noise: float = 0.0
    """Gaussian actuation noise, standard deviation level * v_max per joint"""
    mismatch: float = 0.0
    """physical parameters drawn from [1 - level, 1 + level] x nominal at reset"""
    shove: float = 0.0
    """one mid-episode jump of the heading (level * pi/2) and the shape (level * alpha_max)"""

    def __post_init__(self):
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"perturbation {name} must be a level in [0, 1], got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def make(cls, value) -> "Perturbation":
        """From ``None`` (none), a dict of levels, or a Perturbation."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = set(value) - set(asdict(cls()))
            if unknown:
                raise ValueError(f"unknown perturbation {sorted(unknown)[0]!r}; choose from "
                                 f"{', '.join(asdict(cls()))}")
            return cls(**value)
        raise ValueError(f"perturbation must be a dict of levels, got {value!r}")

    @property
    def active(self) -> bool:
        return any(asdict(self).values())

    # -- the draws, for n swimmers at once -------------------------------------------------------

    def start_state(self, rng: np.random.Generator, n: int, alpha0, alpha_max: float):
        """Initial shapes (n, n_joints) rad and headings (n,) rad."""
        alpha0 = np.asarray(alpha0, dtype=float)
        alpha0 = np.broadcast_to(alpha0, (n, alpha0.size))
        if not self.start:
            return alpha0.copy(), np.zeros(n)
        corner = rng.uniform(-alpha_max, alpha_max, size=alpha0.shape)
        shape = alpha0 + self.start * (corner - alpha0)
        heading = rng.uniform(-self.start * math.pi, self.start * math.pi, size=n)
        return shape, heading

    def params(self, rng: np.random.Generator, swimmer: Swimmer, n: int) -> np.ndarray:
        """Mechanism parameter vectors (n, 4) of the mismatched swimmers."""
        if not self.mismatch:
            return np.tile(swimmer.params, (n, 1))
        s = dict(swimmer.settings)
        fluid = s.pop("fluid")
        factors = rng.uniform(1 - self.mismatch, 1 + self.mismatch, size=(n, 3))
        rows = []
        for f_length, f_shape, f_density in factors:
            if fluid == "low":
                kw = dict(s, link_length=s["link_length"] * f_length,
                          drag_ratio=s["drag_ratio"] * f_shape)
            else:
                a = s["semi_major"] * f_length
                aspect = s["semi_major"] / s["semi_minor"] * f_shape
                kw = dict(s, semi_major=a, semi_minor=a / max(aspect, 1.0),
                          fluid_density=s["fluid_density"] * f_density)
            rows.append(make_swimmer(fluid, **kw).params)
        return np.array(rows)

    def noise(self, rng: np.random.Generator, shape, v_max: float) -> np.ndarray | None:
        """Actuation noise (rad/s) of the given shape, or None without noise."""
        if not self.action_noise:
            return None
        return rng.normal(0.0, self.action_noise * v_max, size=shape)

    def shove_steps(self, rng: np.random.Generator, n: int, max_steps: int) -> np.ndarray:
        """The step after which each swimmer is shoved (n,), -1 for none."""
        if not self.shove:
            return np.full(n, -1)
        return rng.integers(max_steps // 4, max(max_steps // 4 + 1, 3 * max_steps // 4), size=n)

    def shove_jump(self, rng: np.random.Generator, n: int, alpha_max: float, n_joints: int):
        """The jumps (n, n_joints) of the shape (rad) and (n,) of the heading (rad)."""
        d_alpha = self.shove * alpha_max * rng.uniform(-1.0, 1.0, size=(n, n_joints))
        d_theta = self.shove * (math.pi / 2) * rng.choice((-1.0, 1.0), size=n)
        return d_alpha, d_theta


class Disturber:
    """A :class:`Perturbation` applied to the swimmers ``rows`` of a
    :class:`swimbench.dynamics.Dynamics` (built with ``per_swimmer=True`` when there is mismatch);
    the one implementation behind both environments. Its draws depend only on the generator
    passed in and on ``n``, the number of its swimmers, never on the other rows.

    :param perturbation: the levels.
    :param dynamics: the swimmers' dynamics, whose state and parameters it changes in place.
    :param alpha0: the protocol's start shape, rad. :param max_steps: episode length.
    :param rows: the swimmers it disturbs, a slice of the dynamics' rows (default all).
    """

    def __init__(self, perturbation: Perturbation, dynamics, alpha0, max_steps: int,
                 rows: slice = slice(None)):
        self.p, self.dynamics, self.rows = perturbation, dynamics, rows
        self.alpha0, self.max_steps = np.asarray(alpha0, dtype=float), int(max_steps)
        self.n = len(range(dynamics.n)[rows])
        self.shove_at = np.full(self.n, -1)  #: step after which each swimmer is shoved

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's start, parameters and shove; the swimmers are reset to the start."""
        dyn, state = self.dynamics, self.dynamics.state[self.rows]
        shape, heading = self.p.start_state(rng, self.n, self.alpha0, dyn.alpha_max)
        state[:, :2] = 0.0
        state[:, 2] = heading
        state[:, 3:] = shape
        if self.p.mismatch:
            dyn.params[self.rows] = self.p.params(rng, dyn.swimmer, self.n)
        self.shove_at = self.p.shove_steps(rng, self.n, self.max_steps)

    def action(self, rng: np.random.Generator, action: np.ndarray) -> np.ndarray:
        """The commanded joint velocities (n, n_joints) of its swimmers plus actuation noise
        (before the clips)."""
        noise = self.p.noise(rng, (self.n, self.alpha0.size), self.dynamics.v_max)
        return action if noise is None else np.reshape(action, noise.shape) + noise

    def after_step(self, rng: np.random.Generator, step: int) -> None:
        """Shove the swimmers whose shove is due after ``step`` steps."""
        due = self.shove_at == step
        if not due.any():
            return
        d_alpha, d_theta = self.p.shove_jump(rng, int(due.sum()), self.dynamics.alpha_max,
                                             self.alpha0.size)
        state = self.dynamics.state[self.rows]
        state[due, 2] += d_theta
        lim = self.dynamics.alpha_max
        state[due, 3:] = np.clip(state[due, 3:] + d_alpha, -lim, lim)
