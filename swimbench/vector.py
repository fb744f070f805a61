"""The batched swimmers as a Gymnasium vector environment, for ``gym.make_vec``.

``gym.make_vec("swimbench/Swimmer-v0", num_envs=N, vectorization_mode="vector_entry_point")``
gives this: N swimmers stepped together by one kernel call (:class:`swimbench.vec_env.
SwimmerVecEnv`, which Stable-Baselines3's learners use), behind Gymnasium's ``VectorEnv`` API.
Every episode has the protocol's fixed length and all N swimmers truncate together; they are
reset in the same step (Gymnasium's ``AutoresetMode.SAME_STEP``): the step that truncates returns
the first observation of the next episode, and ``info["final_obs"]`` (with the mask
``info["_final_obs"]``) the last of the one that ended, as SB3's ``terminal_observation``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from swimbench.vec_env import SwimmerVecEnv


class SwimmerVectorEnv(gym.vector.VectorEnv):
    """N swimmers as a Gymnasium ``VectorEnv``; the keywords are :class:`SwimmerVecEnv`'s.

    :param num_envs: number of swimmers N.
    :param max_episode_steps: the episode length, which ``gym.make_vec`` passes from the spec
        (the protocol's 1000) or from its own keyword; the same as ``max_steps``, which only a
        direct construction may give (both given and different: ``ValueError``).
    :param kwargs: ``swimmer``, ``task``, ``max_steps``, ``alpha_max``, ... as for
        :class:`swimbench.env.SwimmerEnv` (``max_steps=None``: ``max_episode_steps``).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs):
        max_steps = kwargs.pop("max_steps", None)
        if max_steps is not None and max_episode_steps is not None \
                and max_steps != max_episode_steps:
            raise ValueError(f"max_steps={max_steps!r} and max_episode_steps={max_episode_steps!r} "
                             f"disagree: through gym.make_vec the episode length is "
                             f"max_episode_steps=N")
        if max_episode_steps is not None and max_episode_steps == -1:
            raise ValueError("max_episode_steps=-1 (no limit): the batched swimmers need a finite "
                             "episode, they truncate together")
        steps = max_steps if max_steps is not None else max_episode_steps
        if steps is not None:
            kwargs["max_steps"] = steps
        self.batch = SwimmerVecEnv(num_envs, **kwargs)
        self.num_envs = self.batch.num_envs
        self.single_observation_space = self.batch.observation_space
        self.single_action_space = self.batch.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """The first observations (N, n_joints + 2); ``seed`` reseeds the disturbances (the unperturbed
        protocol is deterministic)."""
        if seed is not None:
            self.batch.seed(seed)
        return self.batch.reset(), {}

    def step(self, actions):
        """Joint velocities (N, n_joints) in rad/s -> observations, rewards, terminations (never),
        truncations (all together at the episode's end) and infos (per swimmer arrays:
        ``displacement_m``, ``energy_penalty``, ``applied_action``)."""
        self.batch.step_async(np.asarray(actions, dtype=float))
        obs, rewards, dones, infos = self.batch.step_wait()
        info = {"displacement_m": self.batch.last_displacement_m,
                "energy_penalty": self.batch.last_penalty,
                "applied_action": self.batch.last_applied_action}
        if dones.any():
            info["final_obs"] = np.array([i.get("terminal_observation") for i in infos])
            info["_final_obs"] = dones.copy()
        return obs, rewards, np.zeros(self.num_envs, dtype=bool), dones, info

    def close_extras(self, **kwargs) -> None:
        self.batch.close()
