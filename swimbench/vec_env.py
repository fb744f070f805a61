"""N swimmers stepped together with array operations, behind Stable-Baselines3's ``VecEnv``.

Same protocol and the same :class:`swimbench.dynamics.Dynamics` as :class:`swimbench.env.SwimmerEnv`,
so the two agree exactly; here one compiled kernel call advances all N swimmers. Every episode has
the same fixed length and starts from the same state, so all N swimmers truncate together; on
truncation each ``info`` holds ``terminal_observation`` and ``TimeLimit.truncated`` (SB3's
convention) and the swimmers are reset.

To keep the per-step cost at array speed, the per-swimmer diagnostics are arrays on the object
rather than N dicts: after ``step_wait``, ``last_displacement_m`` (N,), ``last_penalty`` (N,) and
``last_applied_action`` (N, n_joints) hold the same values the single environment puts in ``info``.

With a perturbation, the swimmers may be split into equal consecutive *blocks* that draw their
disturbances from generators of their own (``perturbation_seed`` a list of one seed per block):
block b then sees exactly what a SwimmerVecEnv of its swimmers alone, seeded with the b-th seed,
would see, in the same order of draws. This is how a population's agents
(:class:`swimbench.rl.population.PPOPopulation`) each keep their single-agent run's
disturbances; ``get_state`` and ``set_state`` move blocks between the two.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from swimbench import protocol
from swimbench.checks import is_int, require_int
from swimbench.dynamics import Dynamics, distance_scale
from swimbench.model import Swimmer, make_swimmer
from swimbench.perturbations import Disturber, Perturbation
from swimbench.protocol import ALPHA_MAX, BETA, DT, EPISODE_STEPS, V_MAX


class SwimmerVecEnv(VecEnv):
    """A batch of ``num_envs`` identical swimmers (see :class:`swimbench.env.SwimmerEnv`).

    :param num_envs: number of swimmers N.
    :param swimmer: ``"low"``, ``"high"`` or a :class:`swimbench.model.Swimmer` (any link count;
        observations and actions then have its joints, as in :class:`swimbench.env.SwimmerEnv`).
    :param task: ``"distance"`` or ``"energy"``.
    :param dt: step, s. :param max_steps: episode length. :param alpha_max: joint limit, rad.
    :param v_max: joint speed limit, rad/s. :param beta: energy weight. :param penalty: its form,
        ``"squared"`` (beta ||a||^2) or ``"norm"`` (beta ||a||). :param alpha0: start shape
        (``None``: the protocol's, :func:`swimbench.protocol.alpha0_for`).
    :param perturbation: ``None`` or the robustness track's levels (see
        :class:`swimbench.env.SwimmerEnv`); every swimmer draws its own disturbances, from a
        generator seeded by ``perturbation_seed`` (and reseeded by ``seed(s)``, which SB3 calls
        with the learner's seed).
    :param perturbation_seed: that seed; or a list of B seeds, one per block of num_envs / B
        consecutive swimmers, each block drawing from its own generator (see the module
        docstring; ``blocks`` is B, 1 for a single seed).
    """

    def __init__(self, num_envs: int, swimmer: str | Swimmer = "low", task: str = "distance", *,
                 dt: float = DT, max_steps: int = EPISODE_STEPS, alpha_max: float = ALPHA_MAX,
                 v_max: float = V_MAX, beta: float = BETA, penalty: str = "squared",
                 alpha0=None, perturbation: Perturbation | dict | None = None,
                 perturbation_seed: int = 0):
        num_envs = require_int("num_envs", num_envs)
        self.task = protocol.check_task(task)
        self.swimmer = swimmer if isinstance(swimmer, Swimmer) else make_swimmer(swimmer)
        nj = self.swimmer.n_joints
        self.alpha0 = protocol.check_settings(dt=dt, max_steps=max_steps, alpha_max=alpha_max,
                                              v_max=v_max, beta=beta, alpha0=alpha0, n_joints=nj)
        self.penalty = protocol.check_penalty(penalty)
        self.perturbation = Perturbation.make(perturbation)
        self.dynamics = Dynamics(self.swimmer, num_envs, dt=dt, alpha_max=alpha_max, v_max=v_max,
                                 per_swimmer=bool(self.perturbation.mismatch))
        self.dynamics.reset(self.alpha0)
        seeds = _block_seeds(perturbation_seed, num_envs)
        self.blocks, width = len(seeds), num_envs // len(seeds)
        self._rngs = [np.random.default_rng(s) for s in seeds]  # one per block
        self._disturbers = [Disturber(self.perturbation, self.dynamics, self.alpha0, max_steps,
                                      slice(b * width, (b + 1) * width))
                            for b in range(self.blocks)] if self.perturbation.active else []
        self.dt, self.max_steps, self.beta = float(dt), int(max_steps), float(beta)
        self.scale = distance_scale(self.swimmer.fluid)
        self.render_mode = None
        super().__init__(num_envs,
                         protocol.observation_space(alpha_max, self.max_steps * self.dt, nj),
                         protocol.action_space(v_max, nj))
        self._steps = 0
        self._actions = np.zeros((num_envs, nj))
        self.last_displacement_m = np.zeros(num_envs)
        self.last_penalty = np.zeros(num_envs)
        self.last_applied_action = np.zeros((num_envs, nj))

    def _obs(self) -> np.ndarray:
        return protocol.observation(self.dynamics.state, self._steps * self.dt)

    def reset(self) -> np.ndarray:
        self.dynamics.reset(self.alpha0)
        for disturber, rng in zip(self._disturbers, self._rngs):
            disturber.reset(rng)
        self._steps = 0
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions) -> None:
        self._actions = np.asarray(actions, dtype=float).reshape(self._actions.shape)

    def seed(self, seed: int | None = None):
        """Reseed the disturbances' generator (with a perturbation); SB3's seeding contract. An
        environment of several blocks is seeded per block, at construction only."""
        if seed is not None:
            if self.blocks > 1:
                raise ValueError(f"this SwimmerVecEnv draws from {self.blocks} generators, "
                                 f"seeded by its perturbation_seed list; seed() cannot reseed it")
            self._rngs = [np.random.default_rng(seed)]
        return super().seed(seed)

    def step_wait(self):
        actions = self._actions
        if self._disturbers:
            actions = np.concatenate([d.action(rng, actions[d.rows])
                                      for d, rng in zip(self._disturbers, self._rngs)])
        applied, dx = self.dynamics.step(actions)
        penalty = protocol.energy_penalty(applied, self.beta, self.penalty)
        rewards = protocol.reward(dx, penalty, scale=self.scale, task=self.task)
        self._steps += 1
        for disturber, rng in zip(self._disturbers, self._rngs):
            disturber.after_step(rng, self._steps)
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

    def get_state(self, blocks=None) -> dict:
        """The batch's full mid-episode state, for checkpoints: arrays and plain numbers only.

        :param blocks: indices of blocks, to save only their swimmers (in that order): the state
            a SwimmerVecEnv of those blocks alone takes (default: every block). ``rng`` holds the
            generator's state, or a list of them for several blocks.
        """
        blocks = range(self.blocks) if blocks is None else list(blocks)
        rows = self._rows(blocks)
        saved = {"state": self.dynamics.state[rows], "steps": self._steps}
        if self._disturbers:
            rngs = [self._rngs[b].bit_generator.state for b in blocks]
            params = self.dynamics.params
            saved.update(rng=rngs[0] if len(rngs) == 1 else rngs,
                         params=params[rows] if params.ndim == 2 else params.copy(),
                         shove_at=np.concatenate([self._disturbers[b].shove_at for b in blocks]))
        return saved

    def set_state(self, saved: dict, blocks=None) -> None:
        """Restore :meth:`get_state`'s result into every block (same ``num_envs``), or into the
        blocks ``blocks`` (indices, in the order of ``saved``'s swimmers)."""
        blocks = range(self.blocks) if blocks is None else list(blocks)
        rows = self._rows(blocks)
        self.dynamics.state[rows] = saved["state"]
        self._steps = int(saved["steps"])
        if self._disturbers:
            rngs = saved["rng"] if isinstance(saved["rng"], list) else [saved["rng"]]
            if len(rngs) != len(blocks):
                raise ValueError(f"a state of {len(rngs)} block(s) for {len(blocks)}")
            shoves = np.split(np.asarray(saved["shove_at"]), len(blocks))
            for b, rng_state, shove_at in zip(blocks, rngs, shoves):
                self._rngs[b].bit_generator.state = rng_state
                self._disturbers[b].shove_at[...] = shove_at
            if self.dynamics.params.ndim == 2:
                self.dynamics.params[rows] = saved["params"]
            else:
                self.dynamics.params[...] = saved["params"]

    def _rows(self, blocks) -> np.ndarray:
        """The swimmers (row indices) of ``blocks``, in order."""
        width = self.num_envs // self.blocks
        return np.concatenate([np.arange(b * width, (b + 1) * width) for b in blocks]
                              or [np.zeros(0, int)])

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


def _block_seeds(value, num_envs: int) -> list[int]:
    """``perturbation_seed`` as a list of one seed per block, checked."""
    if is_int(value):
        return [require_int("perturbation_seed", value, 0)]
    if not isinstance(value, (list, tuple)) or not value or num_envs % len(value):
        raise ValueError(f"perturbation_seed must be a seed or a list of seeds splitting the "
                         f"{num_envs} swimmers into equal blocks, got {value!r}")
    return [require_int("perturbation_seed", s, 0) for s in value]
