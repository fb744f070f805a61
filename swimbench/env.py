"""The three-link (or N-link) swimmer as a Gymnasium environment, under Hu & Dear's protocol."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from swimbench import protocol
from swimbench.drawing import draw_swimmer
from swimbench.dynamics import Dynamics, distance_scale
from swimbench.model import Swimmer, make_swimmer
from swimbench.perturbations import Disturber, Perturbation
from swimbench.protocol import ALPHA_MAX, BETA, DT, EPISODE_STEPS, V_MAX


class SwimmerEnv(gym.Env):
    """
    ## Description

    A planar three-link swimmer (link 1 -- joint 1 -- link 2 -- joint 2 -- link 3) in a low-Reynolds
    (viscous, resistive force theory) or high-Reynolds (ideal fluid, added mass) fluid, after Hu &
    Dear, "Guided Deep Reinforcement Learning for Articulated Swimming Robots". The joints are
    velocity-controlled; the fluid makes the swimmer kinematic, xi = -A(alpha) alpha_dot, so the
    body frame at the centre of link 1 moves only while the shape changes. The goal is to swim
    along the world +x axis. The protocol is the paper's (:mod:`swimbench.protocol`, and
    ``docs/design.md`` for the choices the paper leaves open).

    A swimmer of N links (``swimmer=make_swimmer(fluid, n_links=N)``, N = 3 to 6) has N - 1
    joints under the same protocol, joint by joint: the tables below then run over alpha_1 ..
    alpha_{N-1}, with theta and t last, and the start is the serpenoid baseline's shape at t = 0
    (:func:`swimbench.protocol.alpha0_for`). The three-link swimmer is the benchmark.

    ## Action Space

    ``Box(-v_max, v_max, (2,), float64)``: joint velocities in rad/s, counter-clockwise positive,
    held over the step (``(N - 1,)`` for N links).

    | Num | Action              | Min    | Max    |
    |-----|---------------------|--------|--------|
    | 0   | alpha_1 dot (rad/s) | -v_max | v_max  |
    | 1   | alpha_2 dot (rad/s) | -v_max | v_max  |

    v_max = 1.2 rad/s, the BFG amplitude 0.6 plus the largest BGPS action range 0.6. An action
    outside the box is clipped; an action that would carry a joint past |alpha_i| <= alpha_max is
    cut so the joint stops exactly at the limit (a joint held against its limit does not move).

    ## Observation Space

    ``Box((4,), float64)``, as in the paper (``Box((N + 1,), float64)`` for N links):

    | Num | Observation                      | Min        | Max       |
    |-----|----------------------------------|------------|-----------|
    | 0   | alpha_1, joint 1 angle (rad)     | -alpha_max | alpha_max |
    | 1   | alpha_2, joint 2 angle (rad)     | -alpha_max | alpha_max |
    | 2   | theta, heading of link 1 (rad)   | -Inf       | Inf       |
    | 3   | t, time since reset (s)          | 0          | 40        |

    ## Rewards

    With x the world-frame x (m) of link 1's centre and a_t the applied action:

    * ``task="distance"``: R_t = s (x_{t+1} - x_t)
    * ``task="energy"``:   R_t = s (x_{t+1} - x_t) - beta ||a_t||^2, beta = 0.1 (with
      ``penalty="norm"``: beta ||a_t||, the paper's notation; see :mod:`swimbench.variants`)

    The paper does not state its distance units. The scale s is calibrated per fluid so that the BFG
    gait's distance return equals the paper's Table 1 (111.05 low Re, 94.71 high Re): s = 937.47
    per metre at low Re, 3.1208 per metre at high Re. Nothing else is fitted; with it the BFG energy
    return lands within 1 % of the paper's 75.08 and 58.75. Rewards are unbounded in principle;
    |R_t| <= s |xi|max dt in practice.

    ## Starting State

    g = (0, 0, 0), t = 0 and alpha = (0.6, 0.6 cos 1), the BFG gait's shape at t = 0, so every
    method starts from the same state (N links: alpha_j = 0.6 cos(j - 1), the serpenoid's). The environment is deterministic; ``seed`` only seeds the
    action space, unless a perturbation is given.

    ## Perturbations (the robustness track; off by default)

    ``perturbation={"start": l1, "action_noise": l2, "mismatch": l3, "shove": l4}`` (levels in
    [0, 1], any subset; :class:`swimbench.perturbations.Perturbation`) adds seeded disturbances
    drawn from the environment's generator, so ``reset(seed=k)`` fixes them:

    * ``start``: initial shape drawn between alpha0 and a uniform point of the joint box, heading
      uniform in [-l1 pi, l1 pi];
    * ``action_noise``: N(0, (l2 v_max)^2) added to each joint velocity every step, before the clips
      (the energy penalty is charged on the applied, noisy action);
    * ``mismatch``: at reset, link length and drag ratio (low Re) or link length, aspect ratio and
      fluid density (high Re) drawn from [1 - l3, 1 + l3] x nominal; the distance scale s stays the
      nominal fluid's;
    * ``shove``: once, at a step drawn from the middle half of the episode, the heading jumps by
      l4 pi/2 (random sign) and the shape by l4 alpha_max u, u uniform in [-1, 1]^2, clipped to the
      joint box.

    ## Episode Truncation

    Truncated after 1000 steps (40 s), the protocol's episode; the episode never terminates.
    ``gym.make`` sets the length through the spec (``max_episode_steps``, registered as 1000):
    made that way the environment has no limit of its own and Gymnasium's ``TimeLimit`` ends the
    episode, so ``gym.make(..., max_episode_steps=2000)`` runs 2000 steps. Built directly,
    ``SwimmerEnv(max_steps=N)`` truncates itself after N steps (``max_steps=None``: never; the
    registration passes ``None``).

    ## Arguments

    * ``swimmer``: ``"low"`` or ``"high"`` (three links), or a :class:`swimbench.model.Swimmer`
      (any link count: ``make_swimmer("low", n_links=5)``).
    * ``task``: ``"distance"`` or ``"energy"``.
    * ``dt`` (0.04 s), ``max_steps`` (1000; ``None``: no limit of its own, as ``gym.make``
      builds it; refused through ``gym.make``, whose ``max_episode_steps`` sets the length),
      ``alpha_max`` (1.0 rad), ``v_max`` (1.2 rad/s),
      ``beta`` (0.1), ``penalty`` (``"squared"``: beta ||a||^2, or ``"norm"``: beta ||a||),
      ``alpha0`` (``None``: the protocol's start, (0.6, 0.6 cos 1) rad for three links, one angle
      per joint). A :class:`swimbench.variants.Variant` states the
      paper's unstated choices among these (``**variant.env_kwargs(fluid)``).
    * ``perturbation``: ``None`` (the paper's protocol) or levels as above.
    * ``render_mode``: ``None`` or ``"rgb_array"`` (the links and the path of link 1's centre).

    ``info`` holds ``displacement_m`` (world x displacement of this step, m), ``distance_m`` (since
    reset, m), ``energy_penalty`` (beta ||a_t||^2, or beta ||a_t|| with ``penalty="norm"``;
    reported for both tasks) and ``applied_action``
    (after both clips, rad/s).

    Example::

    >>> import gymnasium as gym, swimbench
    >>> env = gym.make("swimbench/Swimmer-v0", swimmer="low", task="distance")
    >>> obs, info = env.reset(seed=0)
    >>> obs.round(3)
    array([0.6  , 0.324, 0.   , 0.   ])

    ## Notes for users of Gymnasium and SB3

    * Gymnasium's and SB3's environment checkers warn that the action space is not
      ``Box(-1, 1)`` and that observations are unbounded. Both are deliberate: actions are
      joint velocities in rad/s (the physical quantity the paper's gaits and the optimiser
      speak), and an RL algorithm acts through a ``Box(-1, 1)`` wrapper that scales them
      (:class:`swimbench.rl.actions.PhysicalActions`); theta, the heading, is an angle that
      accumulates as the swimmer turns, so it has no bound.
    * Set torch to one thread before training on this environment (``torch.set_num_threads(1)``):
      the networks are far too small to gain from threads, and stock SB3 PPO runs many times
      slower at torch's default thread count on a small machine. ``swimbench learn`` and the
      bench do this themselves.
    * ``gym.make(..., max_episode_steps=N)`` sets the episode length, as for any Gymnasium
      environment (``spec.max_episode_steps`` is the protocol's 1000). Made without a limit of
      its own, the observation's t has no upper bound, and a perturbation's shoves fall in the
      middle half of the protocol's 1000-step episode (as in the robustness track).
    * ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` gives N swimmers stepped
      together by one kernel call (:class:`swimbench.vector.SwimmerVectorEnv`); ``"sync"`` and
      ``"async"`` wrap this class as usual.

    ## Version History

    * v0: first version, the paper protocol; the optional ``perturbation`` (default off) adds the
      robustness track's disturbances without changing the unperturbed environment.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, swimmer: str | Swimmer = "low", task: str = "distance", *, dt: float = DT,
                 max_steps: int | None = EPISODE_STEPS, alpha_max: float = ALPHA_MAX,
                 v_max: float = V_MAX, beta: float = BETA, penalty: str = "squared",
                 alpha0=None, perturbation: Perturbation | dict | None = None,
                 render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use None or 'rgb_array'")
        self.task = protocol.check_task(task)
        self.swimmer = swimmer if isinstance(swimmer, Swimmer) else make_swimmer(swimmer)
        nj = self.swimmer.n_joints
        own_limit = max_steps is not None
        self.alpha0 = protocol.check_settings(dt=dt, max_steps=max_steps if own_limit else 1,
                                              alpha_max=alpha_max, v_max=v_max, beta=beta,
                                              alpha0=alpha0, n_joints=nj)
        self.penalty = protocol.check_penalty(penalty)
        self.perturbation = Perturbation.make(perturbation)
        self.dynamics = Dynamics(self.swimmer, 1, dt=dt, alpha_max=alpha_max, v_max=v_max,
                                 per_swimmer=bool(self.perturbation.mismatch))
        self.dynamics.reset(self.alpha0)
        self._disturber = (Disturber(self.perturbation, self.dynamics, self.alpha0,
                                     max_steps if own_limit else EPISODE_STEPS)
                           if self.perturbation.active else None)
        self.dt, self.beta = float(dt), float(beta)
        self.max_steps = int(max_steps) if own_limit else None
        self.scale = distance_scale(self.swimmer.fluid)
        self.render_mode = render_mode
        self.action_space = protocol.action_space(v_max, nj)
        self.observation_space = protocol.observation_space(
            alpha_max, self.max_steps * self.dt if own_limit else np.inf, nj)
        self._steps = 0
        self._distance = 0.0
        self._path: list[tuple[float, float]] = []

    @property
    def spec(self):
        """The Gymnasium spec ``gym.make`` made this environment from (``None`` if built
        directly)."""
        return self._spec

    @spec.setter
    def spec(self, spec) -> None:
        # gym.make sets the spec after building the environment; an explicit max_steps there
        # would end episodes before a longer max_episode_steps, without a word
        if spec is not None and (spec.kwargs or {}).get("max_steps") is not None:
            raise ValueError(f"max_steps={spec.kwargs['max_steps']!r} given to gym.make: there the "
                             f"episode length is max_episode_steps=N (max_steps is SwimmerEnv's "
                             f"own keyword)")
        self._spec = spec

    _spec = None

    @property
    def elapsed_steps(self) -> int:
        """Steps since the last reset."""
        return self._steps

    def _obs(self) -> np.ndarray:
        return protocol.observation(self.dynamics.state, self._steps * self.dt)[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.dynamics.reset(self.alpha0)
        if self._disturber is not None:
            self._disturber.reset(self.np_random)
        self._steps = 0
        self._distance = 0.0
        self._path = [(0.0, 0.0)]
        return self._obs(), {}

    def step(self, action):
        if self._disturber is not None:
            action = self._disturber.action(self.np_random, np.asarray(action, dtype=float))
        applied, dx = self.dynamics.step(action)
        applied, dx = applied[0], float(dx[0])
        penalty = float(protocol.energy_penalty(applied, self.beta, self.penalty))
        reward = protocol.reward(dx, penalty, scale=self.scale, task=self.task)
        self._steps += 1
        self._distance += dx
        if self._disturber is not None:
            self._disturber.after_step(self.np_random, self._steps)
        if self.render_mode is not None:
            self._path.append((float(self.dynamics.state[0, 0]), float(self.dynamics.state[0, 1])))
        info = {"displacement_m": dx, "distance_m": self._distance, "energy_penalty": penalty,
                "applied_action": applied}
        truncated = self.max_steps is not None and self._steps >= self.max_steps
        return self._obs(), reward, False, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return draw_swimmer(self.swimmer, self.dynamics.state[0], np.array(self._path))
