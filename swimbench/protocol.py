"""The paper protocol in one place: its constants, names, observation, reward and argument checks.

Everything that must be identical wherever an episode is played lives here: the single environment
(:mod:`swimbench.env`), the vector environment (:mod:`swimbench.vec_env`), the recorded-episode
score (:func:`swimbench.dynamics.episode_return`) and the optimiser's objective
(:mod:`swimbench.optim.problem`) all call these functions, so none of them can drift. The dynamics
step itself (clips, then RK4) is :func:`swimbench.mechanism.protocol_step_expr`.

Protocol (Hu & Dear; ``docs/design.md`` in the repository explains each choice):

* step dt = 0.04 s, an action held over the step; 1000 steps (40 s) per episode, truncation only;
* start g = 0, t = 0, alpha = (0.6, 0.6 cos 1) rad, the BFG gait's shape at t = 0;
* observation (alpha_1, alpha_2, theta, t): rad, rad, rad, s;
* action alpha_dot in [-1.2, 1.2]^2 rad/s; joint limits |alpha_i| <= 1 rad, cut before integrating;
* an N-link swimmer (:data:`LINK_COUNTS`; three is the benchmark) has N - 1 joints, each with
  the same limits: its observation is (alpha_1 .. alpha_{N-1}, theta, t), its action the N - 1
  joint velocities, and it starts at the serpenoid baseline's shape at t = 0, alpha0_j =
  0.6 cos((j - 1) 1 rad) (:func:`alpha0_for`; for N = 3 the BFG start above, to the bit);
* reward R_t = s (x_{t+1} - x_t), minus beta ||a_t||^2 (beta = 0.1, a_t the *applied* action) for
  the energy task; s is calibrated per fluid (:func:`swimbench.dynamics.distance_scale`).

The paper leaves some of these choices unstated; :class:`swimbench.variants.Variant` states one
reading of them (limits, link density, observation scaling, penalty form); its default is the
protocol above. The two penalty forms (:data:`PENALTIES`) and the observation scaling
(:func:`observation_scaling`) are defined here.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from gymnasium import spaces

from swimbench.checks import is_int

DT = 0.04  #: environment step, s
EPISODE_STEPS = 1000  #: steps per episode (40 s)
V_MAX = 1.2  #: joint speed limit, rad/s
ALPHA_MAX = 1.0  #: joint angle limit, rad
BETA = 0.1  #: energy-penalty weight, per (rad/s)^2

#: The baseline gait's travelling wave (BFG for three links, the serpenoid for N): joint j is
#: BFG_AMPLITUDE cos(BFG_OMEGA t + (j - 1) BFG_LAG), so each joint leads the one before it by
#: BFG_LAG and the wave runs from link N back toward link 1 as the swimmer swims toward +x
#: (:func:`swimbench.gaits.serpenoid`; ``docs/design.md``, "N links", says why one wave for all N).
BFG_AMPLITUDE = 0.6  #: rad
BFG_LAG = 1.0  #: rad, between neighbouring joints
BFG_OMEGA = 1.0  #: rad/s

LINKS = 3  #: links of the benchmark's swimmer (the paper's); a swimmer parameter like the fluid
LINK_COUNTS = range(3, 7)  #: the link counts the command line and the configs take, 3 to 6


def links_tag(links: int) -> str:
    """The suffix that names a result of a ``links``-link swimmer (file names, gait names, run
    folders, bench cells): empty for the benchmark's three links, so their names are as before;
    ``-links5`` for five."""
    return "" if links == LINKS else f"-links{links}"


def alpha0_for(links: int = LINKS) -> tuple[float, ...]:
    """The protocol's initial shape of a ``links``-link swimmer, rad: the baseline gait's shape at
    t = 0, alpha0_j = BFG_AMPLITUDE cos((j - 1) BFG_LAG) for its ``links`` - 1 joints, so every
    method starts from the same state. For three links, (0.6, 0.6 cos 1)."""
    if not is_int(links) or links < 2:
        raise ValueError(f"a swimmer has at least 2 links, got {links!r}")
    return tuple(BFG_AMPLITUDE * math.cos(BFG_LAG * j) for j in range(int(links) - 1))


ALPHA0 = alpha0_for(LINKS)  #: initial shape of the three-link swimmer: BFG at t = 0, rad

SWIMMERS = ("low", "high")  #: the two fluids: low Reynolds (viscous) and high Reynolds (ideal)
TASKS = ("distance", "energy")
LEARN_STEPS = 2_500_000  #: the paper's learning budget per trial, swimmer-steps
MAX_ACTION_RANGE = 0.6  #: the largest BGPS action range (the paper's 0.6 rad/s)
#: energy-penalty forms: beta ||a||^2 (the default; it reproduces the paper's BFG energy returns)
#: and beta ||a|| (the paper writes a norm)
PENALTIES = ("squared", "norm")
#: what the learners' networks see: the observation as it is, or scaled into [-1, 1]
#: (:func:`observation_scaling`)
OBSERVATIONS = ("raw", "normalised")

#: Table 1 of Hu & Dear: the BFG returns the distance scale is calibrated to (distance), and the
#: energy returns it must then reproduce to about 1 %.
PAPER_BFG = {"low": {"distance": 111.05, "energy": 75.08},
             "high": {"distance": 94.71, "energy": 58.75}}


def check_swimmer(swimmer: str) -> str:
    """``swimmer`` if it names a fluid, else a ValueError naming the choices."""
    if swimmer not in SWIMMERS:
        raise ValueError(f"unknown swimmer {swimmer!r}; choose one of {', '.join(SWIMMERS)}")
    return swimmer


def check_task(task: str) -> str:
    """``task`` if it names a task, else a ValueError naming the choices."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    return task


def check_links(links) -> int:
    """``links`` if it is one of :data:`LINK_COUNTS`, else a ValueError naming the range."""
    if not is_int(links) or links not in LINK_COUNTS:
        raise ValueError(f"links must be an integer from {LINK_COUNTS[0]} to {LINK_COUNTS[-1]}, "
                         f"got {links!r}")
    return int(links)


def check_settings(*, dt, max_steps, alpha_max, v_max, beta, alpha0,
                   n_joints: int = LINKS - 1) -> np.ndarray:
    """Validate an environment's protocol arguments; returns alpha0 as a float array (n_joints,).

    The one argument check shared by :class:`swimbench.env.SwimmerEnv` and
    :class:`swimbench.vec_env.SwimmerVecEnv`. ``alpha0=None`` is the protocol's start of a swimmer
    with ``n_joints`` joints (:func:`alpha0_for`).
    """
    for name, value in (("dt", dt), ("alpha_max", alpha_max), ("v_max", v_max)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    if not is_int(max_steps) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if isinstance(beta, bool) or not isinstance(beta, (int, float)) \
            or not (math.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta must be a non-negative finite number, got {beta!r}")
    alpha0 = np.asarray(alpha0_for(n_joints + 1) if alpha0 is None else alpha0, dtype=float)
    if alpha0.shape != (n_joints,) or not np.all(np.isfinite(alpha0)):
        raise ValueError(f"alpha0 must be {n_joints} finite joint angles (rad), one per joint of "
                         f"the {n_joints + 1}-link swimmer, got {alpha0.tolist()}")
    if np.any(np.abs(alpha0) > alpha_max):
        raise ValueError(f"initial shape {alpha0.tolist()} lies outside the joint limit "
                         f"|alpha| <= {alpha_max}")
    return alpha0


def observation_space(alpha_max: float, horizon: float,
                      n_joints: int = LINKS - 1) -> spaces.Box:
    """Box of (alpha_1 .. alpha_{n_joints}, theta, t): rad, ..., rad, rad, s; t runs from 0 to
    ``horizon``. Three links: (alpha_1, alpha_2, theta, t)."""
    return spaces.Box(low=np.array([-alpha_max] * n_joints + [-np.inf, 0.0]),
                      high=np.array([alpha_max] * n_joints + [np.inf, horizon]), dtype=np.float64)


def action_space(v_max: float, n_joints: int = LINKS - 1) -> spaces.Box:
    """Box of the joint velocities (alpha_1 dot .. alpha_{n_joints} dot), rad/s."""
    return spaces.Box(-v_max, v_max, shape=(n_joints,), dtype=np.float64)


def observation(state: np.ndarray, time_s: float) -> np.ndarray:
    """Observations (n, n_joints + 2) = (alpha_1 .. alpha_{n_joints}, theta, t) of swimmer states
    (n, 3 + n_joints) = (x, y, theta, alpha_1 .. alpha_{n_joints}) at time ``time_s`` (s)."""
    n_joints = state.shape[1] - 3
    obs = np.empty((state.shape[0], n_joints + 2))
    obs[:, 0:n_joints] = state[:, 3:]
    obs[:, n_joints] = state[:, 2]
    obs[:, n_joints + 1] = time_s
    return obs


def check_penalty(penalty: str) -> str:
    """``penalty`` if it names a penalty form, else a ValueError naming the choices."""
    if penalty not in PENALTIES:
        raise ValueError(f"unknown penalty {penalty!r}; choose one of {', '.join(PENALTIES)}")
    return penalty


def energy_penalty(applied, beta: float, penalty: str = "squared"):
    """The energy penalty per step, beta ||a||^2 (``penalty="squared"``, the default) or
    beta ||a|| (``"norm"``): ``applied`` (..., n_joints) rad/s -> (...). Works on NumPy arrays and
    on CasADi expressions (one column per step, for the optimiser; summed over the columns)."""
    if isinstance(applied, np.ndarray):
        squares = np.einsum("...j,...j->...", applied, applied)
        return beta * (squares if check_penalty(penalty) == "squared" else np.sqrt(squares))
    if check_penalty(penalty) == "squared":
        return beta * ca.sumsqr(applied)
    return beta * ca.sum2(ca.sqrt(ca.sum1(applied * applied)))


def observation_scaling(alpha_max: float, horizon: float,
                        n_joints: int = LINKS - 1) -> tuple[np.ndarray, np.ndarray]:
    """(offset, gain), each (n_joints + 2,), of the normalised observation (obs - offset) * gain =
    (alpha_1 / alpha_max, .., alpha_{n_joints} / alpha_max, theta / pi, 2 t / horizon - 1).

    The joint angles and t lie in [-1, 1] (the joint limit and the episode, ``horizon`` s);
    theta / pi lies in [-1, 1] while the heading stays within half a turn of the start (it is not
    wrapped: the heading is integrated, and a wrap would put a jump into the input).
    """
    offset = np.array([0.0] * n_joints + [0.0, horizon / 2])
    gain = np.array([1 / alpha_max] * n_joints + [1 / math.pi, 2 / horizon])
    return offset, gain


def reward(dx, penalty, *, scale: float, task: str):
    """R = s dx (distance) or s dx - penalty (energy), elementwise.

    :param dx: world-x displacement of the step(s), m.
    :param penalty: :func:`energy_penalty` of the applied action(s).
    :param scale: the distance scale s, per metre.
    """
    return scale * dx - penalty if task == "energy" else scale * dx
