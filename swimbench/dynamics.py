"""The paper protocol's discrete step, for N swimmers at once, and the distance scale.

Both environments (:mod:`swimbench.env`, :mod:`swimbench.vec_env`) and every evaluation use this
one step, so the single and batched environments agree exactly. The step (clip the action to the
speed limit, cut it at the joint limits, advance by RK4) is one CasADi expression,
:func:`swimbench.mechanism.protocol_step_expr`, compiled with the model into the kernel that
advances all N swimmers in one call; the reward is :func:`swimbench.protocol.reward`.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from swimbench import kernels
from swimbench.gaits import GaitPolicy, bfg
from swimbench.model import make_swimmer
from swimbench.protocol import (ALPHA_MAX, BETA, DT, EPISODE_STEPS, PAPER_BFG, V_MAX, alpha0_for,
                                check_swimmer, check_task, energy_penalty, reward)


class Dynamics:
    """State and step of ``n`` swimmers under the paper protocol.

    :param swimmer: a :class:`swimbench.model.Swimmer` (two joints for the benchmark's three
        links; any number).
    :param n: number of swimmers stepped together.
    :param dt: step length, s.
    :param alpha_max: joint angle limit, rad.
    :param v_max: joint speed limit, rad/s.
    :param per_swimmer: give every swimmer its own parameter vector (``params`` is then (n, 4),
        filled with ``swimmer.params``; a perturbed environment redraws it at reset).

    ``state`` is (n, 3 + n_joints): x (m), y (m), theta (rad), alpha_1 .. alpha_{n_joints} (rad)
    (n, 5) for three links. ``params`` is the
    mechanism's parameter vector (l, K_xx, K_yy, K_thetatheta) the kernel reads, (4,) or (n, 4);
    change it in place.
    """

    def __init__(self, swimmer, n: int = 1, *, dt: float = DT, alpha_max: float = ALPHA_MAX,
                 v_max: float = V_MAX, per_swimmer: bool = False):
        for name, value in (("dt", dt), ("alpha_max", alpha_max), ("v_max", v_max)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.swimmer = swimmer
        self.n = int(n)
        self.dt, self.alpha_max, self.v_max = float(dt), float(alpha_max), float(v_max)
        nj = swimmer.n_joints
        self.state = np.zeros((self.n, 3 + nj))
        self._action = np.zeros((self.n, nj))
        self._out = np.zeros((self.n, 3 + 2 * nj))  # next state, then the applied action
        self.params = np.ascontiguousarray(
            np.tile(swimmer.params, (self.n, 1)) if per_swimmer else swimmer.params)
        self._limits = np.array([self.dt, self.alpha_max, self.v_max])
        k = kernels.kernels(nj).step_kernel
        self._advance = k.bind(self.state, self._action, self._limits, self.params, n=self.n,
                               out=self._out)

    def reset(self, alpha0=None) -> None:
        """g = 0 and alpha = alpha0 for every swimmer (``None``: the protocol's start of this
        swimmer, :func:`swimbench.protocol.alpha0_for`)."""
        alpha0 = np.asarray(alpha0_for(self.swimmer.n_links) if alpha0 is None else alpha0,
                            dtype=float)
        if np.any(np.abs(alpha0) > self.alpha_max):
            raise ValueError(f"initial shape {alpha0.tolist()} lies outside the joint limit "
                             f"|alpha| <= {self.alpha_max}")
        self.state[:, :3] = 0.0
        self.state[:, 3:] = alpha0

    def step(self, action) -> tuple[np.ndarray, np.ndarray]:
        """Advance every swimmer by one step under ``action`` (n, n_joints), rad/s.

        :return: (applied action after both clips, world-x displacement in m), arrays of shape
            (n, n_joints) and (n,). Both are fresh arrays.
        :raises ValueError: for an action of another shape, or a NaN or infinite one; nothing is
            advanced.
        """
        action = np.asarray(action, dtype=float)
        if action.size != self._action.size:
            raise ValueError(f"action must hold {self._action.shape[1]} joint velocities per "
                             f"swimmer, shape {self._action.shape}, got shape {action.shape}")
        self._action[...] = action.reshape(self._action.shape)
        if not np.isfinite(self._action).all():
            raise ValueError("action must be finite (got NaN or infinity)")
        nx = self.state.shape[1]
        x_before = self.state[:, 0].copy()
        self._advance()
        self.state[...] = self._out[:, :nx]
        return self._out[:, nx:].copy(), self.state[:, 0] - x_before


def rollout(swimmer, actions, *, alpha0=None, **limits) -> dict[str, np.ndarray]:
    """Run one open-loop action sequence (steps, n_joints) from g = 0, alpha = alpha0 (``None``:
    the protocol's start of ``swimmer``).

    :return: dict with ``states`` (steps + 1, 3 + n_joints), ``applied`` (steps, n_joints) and
        ``dx`` (steps,) world-x displacement per step in m.
    """
    actions = np.asarray(actions, dtype=float)
    dyn = Dynamics(swimmer, 1, **limits)
    dyn.reset(alpha0)
    states = [dyn.state[0].copy()]
    applied, dx = [], []
    for a in actions:
        ap, d = dyn.step(a[None])
        applied.append(ap[0])
        dx.append(d[0])
        states.append(dyn.state[0].copy())
    return {"states": np.array(states), "applied": np.array(applied), "dx": np.array(dx)}


@functools.lru_cache(maxsize=None)
def distance_scale(fluid: str) -> float:
    """The reward scale s of the distance term, per fluid.

    The paper does not state its distance units. s is calibrated once, with the default swimmer of
    each fluid, so that the BFG gait's distance return over the episode equals the paper's (111.05
    low Re, 94.71 high Re); nothing else is fitted. The same s is used for swimmers with other
    parameters, so their returns stay comparable in metres.
    """
    check_swimmer(fluid)
    actions = GaitPolicy(bfg(), DT).actions(EPISODE_STEPS)
    metres = rollout(make_swimmer(fluid), actions)["dx"].sum()
    return PAPER_BFG[fluid]["distance"] / metres


def episode_return(dx, applied, *, fluid: str, task: str, beta: float = BETA,
                   penalty: str = "squared") -> dict[str, float]:
    """Return, world distance (m) and energy penalty of a recorded episode.

    :param dx: world-x displacement per step, m.
    :param applied: applied action per step, rad/s.
    :param penalty: the penalty's form, ``"squared"`` (beta ||a||^2) or ``"norm"`` (beta ||a||).

    The penalty beta sum ||a||^2 (or beta sum ||a||) is reported for both tasks; only the energy
    task subtracts it.
    """
    check_task(task)
    distance = float(np.sum(dx))
    penalty = float(np.sum(energy_penalty(np.asarray(applied, dtype=float), beta, penalty)))
    value = float(reward(distance, penalty, scale=distance_scale(fluid), task=task))
    return {"return": value, "distance_m": distance, "penalty": penalty}
