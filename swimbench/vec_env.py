"""N swimmers stepped together with array operations, behind Stable-Baselines3's ``VecEnv``.

Same protocol and the same :class:`swimbench.dynamics.Dynamics` as :class:`swimbench.env.SwimmerEnv`,
so the two agree exactly; here one compiled kernel call advances all N swimmers. Every episode has
the same fixed length and starts from the same state, so all N swimmers truncate together; on
truncation each ``info`` holds ``terminal_observation`` and ``TimeLimit.truncated`` (SB3's
convention) and the swimmers are reset.

To keep the per-step cost at array speed, the per-swimmer diagnostics are arrays on the object
rather than N dicts: after ``step_wait``, ``last_displacement_m`` (N,), ``last_penalty`` (N,) and
``last_applied_action`` (N, 2) hold the same values the single environment puts in ``info``.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from swimbench import protocol
from swimbench.checks import require_int
from swimbench.dynamics import Dynamics, distance_scale
from swimbench.model import Swimmer, make_swimmer
from swimbench.perturbations import Disturber, Perturbation
from swimbench.protocol import ALPHA0, ALPHA_MAX, BETA, DT, EPISODE_STEPS, V_MAX


class SwimmerVecEnv(VecEnv):
    """A batch of ``num_envs`` identical swimmers (see :class:`swimbench.env.SwimmerEnv`).

    :param num_envs: number of swimmers N.
    :param swimmer: ``"low"``, ``"high"`` or a :class:`swimbench.model.Swimmer`.
    :param task: ``"distance"`` or ``"energy"``.
    :param dt: step, s. :param max_steps: episode length. :param alpha_max: joint limit, rad.
    :param v_max: joint speed limit, rad/s. :param beta: energy weight. :param penalty: its form,
        ``"squared"`` (beta ||a||^2) or ``"norm"`` (beta ||a||). :param alpha0: start shape.
    :param perturbation: ``None`` or the robustness track's levels (see
        :class:`swimbench.env.SwimmerEnv`); every swimmer draws its own disturbances, from a
        generator seeded by ``perturbation_seed`` (and reseeded by ``seed(s)``, which SB3 calls
        with the learner's seed).
    """

    def __init__(self, num_envs: int, swimmer: str | Swimmer = "low", task: str = "distance", *,
                 dt: float = DT, max_steps: int = EPISODE_STEPS, alpha_max: float = ALPHA_MAX,
                 v_max: float = V_MAX, beta: float = BETA, penalty: str = "squared",
                 alpha0=ALPHA0, perturbation: Perturbation | dict | None = None,
                 perturbation_seed: int = 0):
        num_envs = require_int("num_envs", num_envs)
        self.task = protocol.check_task(task)
        self.alpha0 = protocol.check_settings(dt=dt, max_steps=max_steps, alpha_max=alpha_max,
                                              v_max=v_max, beta=beta, alpha0=alpha0)
        self.penalty = protocol.check_penalty(penalty)
        self.swimmer = swimmer if isinstance(swimmer, Swimmer) else make_swimmer(swimmer)
        self.perturbation = Perturbation.make(perturbation)
        self.dynamics = Dynamics(self.swimmer, num_envs, dt=dt, alpha_max=alpha_max, v_max=v_max,
                                 per_swimmer=bool(self.perturbation.mismatch))
        self.dynamics.reset(self.alpha0)
        self._rng = np.random.default_rng(require_int("perturbation_seed", perturbation_seed, 0))
        self._disturber = (Disturber(self.perturbation, self.dynamics, self.alpha0, max_steps)
                           if self.perturbation.active else None)
        self.dt, self.max_steps, self.beta = float(dt), int(max_steps), float(beta)
        self.scale = distance_scale(self.swimmer.fluid)
        self.render_mode = None
        super().__init__(num_envs, protocol.observation_space(alpha_max, self.max_steps * self.dt),
                         protocol.action_space(v_max))
        self._steps = 0
        self._actions = np.zeros((num_envs, 2))
        self.last_displacement_m = np.zeros(num_envs)
        self.last_penalty = np.zeros(num_envs)
        self.last_applied_action = np.zeros((num_envs, 2))

    def _obs(self) -> np.ndarray:
        return protocol.observation(self.dynamics.state, self._steps * self.dt)

    def reset(self) -> np.ndarray:
        self.dynamics.reset(self.alpha0)
        if self._disturber is not None:
            self._disturber.reset(self._rng)
        self._steps = 0
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions) -> None:
        self._actions = np.asarray(actions, dtype=float).reshape(self.num_envs, 2)

    def seed(self, seed: int | None = None):
        """Reseed the disturbances' generator (with a perturbation); SB3's seeding contract."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return super().seed(seed)

    def step_wait(self):
        actions = self._actions
        if self._disturber is not None:
            actions = self._disturber.action(self._rng, actions)
        applied, dx = self.dynamics.step(actions)
        penalty = protocol.energy_penalty(applied, self.beta, self.penalty)
        rewards = protocol.reward(dx, penalty, scale=self.scale, task=self.task)
        self._steps += 1
        if self._disturber is not None:
            self._disturber.after_step(self._rng, self._steps)
        self.last_displacement_m, self.last_penalty, self.last_applied_action = dx, penalty, applied
        obs = self._obs()
        if self._steps >= self.max_steps:
            infos = [{"terminal_observation": o, "TimeLimit.truncated": True} for o in obs]
            obs = self.reset()
            dones = np.ones(self.num_envs, dtype=bool)
        else:
            infos = [{} for _ in range(self.num_envs)]
            dones = np.zeros(self.num_envs, dtype=bool)
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass

    def settings(self) -> dict:
        """The protocol this batch runs: ``SwimmerVecEnv(n, **env.settings())`` is a batch of
        ``n`` swimmers under the same one (swimmer, task, limits, energy weight and form, start;
        not the perturbation)."""
        return {"swimmer": self.swimmer, "task": self.task, "dt": self.dt,
                "max_steps": self.max_steps, "alpha_max": self.dynamics.alpha_max,
                "v_max": self.dynamics.v_max, "beta": self.beta, "penalty": self.penalty,
                "alpha0": tuple(float(a) for a in self.alpha0)}

    def get_state(self) -> dict:
        """The batch's full mid-episode state, for checkpoints: arrays and plain numbers only."""
        saved = {"state": self.dynamics.state.copy(), "steps": self._steps}
        if self._disturber is not None:
            saved.update(rng=self._rng.bit_generator.state, params=self.dynamics.params.copy(),
                         shove_at=self._disturber.shove_at.copy())
        return saved

    def set_state(self, saved: dict) -> None:
        """Restore :meth:`get_state`'s result (same ``num_envs``)."""
        self.dynamics.state[...] = saved["state"]
        self._steps = int(saved["steps"])
        if self._disturber is not None:
            self._rng.bit_generator.state = saved["rng"]
            self.dynamics.params[...] = saved["params"]
            self._disturber.shove_at[...] = saved["shove_at"]

    # The swimmers are identical and deterministic: attributes are the batch's own.
    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs)
                for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices
