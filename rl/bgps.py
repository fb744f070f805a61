"""Baseline-Guided Policy Search (Hu & Dear): PPO learns a bounded residual on a baseline gait.

    a = clip(pi_base(s) + pi_RL(s), -v_max, v_max),   pi_RL(s) = r u,  u in [-1, 1]^2,

so |pi_RL| <= r, the *action range*. pi_base is a gait played by its secant velocity
(:class:`swimbench.gaits.GaitPolicy`): BFG, as in the paper, or a Fourier gait from
``swimbench optimise``. Everything else is PPO with the same networks and settings
(:mod:`swimbench.rl.ppo`): the paper's for ``bgps``; for ``bgps-tuned`` (the fair fight), the RL
Baselines3 Zoo's tuned Swimmer PPO (:data:`swimbench.rl.ppo.ZOO`: gamma 0.9999, GAE lambda 0.98,
VecNormalize, tanh networks, 4 x 1024 steps; tuned there for Gymnasium's Swimmer, not here). The
residual is added in :meth:`ResidualActions.__call__` and nowhere else. SB3's initial policy mean
is ~0 (orthogonal initialisation with gain 0.01 on the action layer), so training starts from the
baseline: the first evaluation is the baseline's return up to that small residual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swimbench.gaits import BFG_NAME, FourierGait, GaitPolicy, bfg, check_playable, load_gait
from swimbench.protocol import DT, EPISODE_STEPS, LINKS, V_MAX, alpha0_for

#: The paper's five action ranges r, rad/s (Table 1). 0.15 was its best low-Re distance setting.
ACTION_RANGES = (0.6, 0.3, 0.2, 0.15, 0.1)
DEFAULT_ACTION_RANGE = 0.15


class ResidualActions:
    """BGPS's action map: joint velocities a = clip(pi_base(obs) + r u, -v_max, v_max), rad/s.

    :param baseline: the baseline policy pi_base, observations (N, 4) -> rad/s (N, 2).
    :param action_range: r > 0, rad/s; u is clipped to [-1, 1]^2 first, so |r u| <= r.
    :param v_max: joint speed limit, rad/s.
    """

    def __init__(self, baseline, action_range: float, v_max: float = V_MAX):
        if not action_range > 0:
            raise ValueError(f"action range must be positive, got {action_range!r}")
        self.baseline = baseline
        self.action_range = float(action_range)
        self.v_max = float(v_max)

    def __call__(self, obs: np.ndarray, u: np.ndarray) -> np.ndarray:
        residual = self.action_range * np.clip(u, -1.0, 1.0)
        return np.clip(self.baseline(obs) + residual, -self.v_max, self.v_max)


def load_baseline(spec: str, links: int = LINKS, **limits) -> tuple[FourierGait, str]:
    """The baseline gait named by ``spec``: ``"bfg"`` or a gait JSON file (``swimbench optimise``
    output such as ``fourier-low-distance-h3.json``, or any file :meth:`FourierGait.load` reads),
    for the ``links``-link swimmer (three: the benchmark's; for N links ``bfg`` is the serpenoid
    and a file's gait must have N - 1 joints and start at the N-link protocol's shape).

    :param limits: ``alpha_max``, ``v_max`` of a protocol variant (default: the protocol's).
    :return: (gait, name), the name being ``"bfg"`` or the file's stem, for run folder names.
    :raises ValueError: for a missing file, a file that is not a gait, a gait of another joint
        count, or a gait the environment would not play as written under the limits
        (:func:`swimbench.gaits.check_playable`).
    """
    if spec == BFG_NAME:
        label = "the BGPS baseline BFG" + ("" if links == LINKS else f" ({links} links)")
        return check_playable(bfg(links), label, **limits), BFG_NAME
    return load_gait(spec, alpha0=alpha0_for(links), **limits), Path(spec).stem


class TabulatedGait:
    """A gait policy with its actions looked up instead of recomputed: the secant velocity at
    observation time t = k dt depends only on k, so the ``steps`` actions of an episode are
    computed once (:meth:`GaitPolicy.actions`) and indexed; other times fall back to
    :class:`GaitPolicy`. Same values, a fraction of the cost per rollout step.

    :param gait: the gait. :param dt: the environment step, s. :param steps: episode length.
    """

    def __init__(self, gait: FourierGait, dt: float = DT, steps: int = EPISODE_STEPS):
        self.policy = GaitPolicy(gait, dt)
        self.table = self.policy.actions(steps)

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        k = np.rint(obs[..., -1] / self.policy.dt).astype(np.int64)
        if k.size and k.min() >= 0 and k.max() < len(self.table):
            return self.table[k]
        return self.policy(obs)


def residual_actions(gait: FourierGait, action_range: float,
                     v_max: float = V_MAX) -> ResidualActions:
    """BGPS's action map around ``gait`` played at the environment step, clipped to ``v_max``
    (rad/s, the protocol's speed limit)."""
    return ResidualActions(TabulatedGait(gait, DT), action_range, v_max)
