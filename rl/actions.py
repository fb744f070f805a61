"""Action maps: what an SB3 algorithm's box action u in [-1, 1]^2 means in joint velocities.

The algorithm acts in the box u in [-1, 1]^2 ([-1, 1]^(N-1) for an N-link swimmer: one entry per
joint, the swimmers' own action width) (SB3 samples a Gaussian and clips it to the box before
the environment); :class:`PhysicalActions` turns u into joint velocities (rad/s) with an *action
map*: ``a = v_max u`` for PPO (:class:`UnitActions`), the BGPS residual for BGPS
(:class:`swimbench.rl.bgps.ResidualActions`). :class:`PhysicalPolicy` plays a trained policy
through the same map.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from swimbench.protocol import V_MAX


class UnitActions:
    """PPO's action map: joint velocities a = v_max u, rad/s, for u in [-1, 1]^2.

    :param v_max: joint speed limit, rad/s.
    """

    def __init__(self, v_max: float = V_MAX):
        self.v_max = float(v_max)

    def __call__(self, obs: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.v_max * np.clip(u, -1.0, 1.0)


class PhysicalActions(VecEnvWrapper):
    """Shows an SB3 algorithm the action box [-1, 1]^2 and sends ``action_map(obs, u)`` (rad/s),
    computed from the observation the action answers, to the wrapped swimmers.

    :param venv: a :class:`swimbench.vec_env.SwimmerVecEnv` (its action width is the box's: 2
        joints for three links, N - 1 for N).
    :param action_map: callable (obs (n, 4), u (n, 2)) -> joint velocities (n, 2), rad/s
        (obs (n, N + 1), u and the velocities (n, N - 1) for N links).
    """

    def __init__(self, venv, action_map):
        width = venv.action_space.shape
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, shape=width, dtype=np.float32))
        self.action_map = action_map
        self.last_obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self.last_obs = self.venv.reset()
        return self.last_obs

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.action_map(self.last_obs, actions))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.last_obs = obs
        return obs, rewards, dones, infos


class PhysicalPolicy:
    """A trained PPO/BGPS policy played deterministically: obs -> action_map(obs, mean action),
    in rad/s.

    The mean action comes from the policy's NumPy view of its actor (:class:`FastPolicy`, fed its
    :meth:`~swimbench.rl.fast_ppo.FastPolicy.inputs`: a protocol variant's fixed scaling if it was
    trained with one), clipped
    to [-1, 1] as SB3's ``predict(obs, deterministic=True)`` clips it; it agrees with SB3's torch
    computation to float32 rounding, at a fraction of the per-call cost, which keeps a 1000-step
    evaluation episode cheap. ``predict`` follows SB3's signature.

    :param policy: a :class:`swimbench.rl.fast_ppo.FastPolicy`.
    :param action_map: as for :class:`PhysicalActions`; it receives the raw observation.
    :param normalize: for a policy trained behind VecNormalize (the tuned PPO), the map raw
        observation -> what the policy saw (``VecNormalize.normalize_obs`` while training, the
        frozen :class:`swimbench.rl.normalize.ObsNormalizer` of its policy file afterwards);
        ``None``: raw observations. (Never together with a variant's fixed scaling: see
        :mod:`swimbench.rl.ppo`.)
    """

    def __init__(self, policy, action_map, normalize=None):
        self.policy = policy
        self.action_map = action_map
        self.normalize = normalize

    def unit_action(self, obs) -> np.ndarray:
        """The deterministic action u in [-1, 1]^2 for raw observations (4,) or (N, 4) (three
        links; an N-link swimmer's: u in [-1, 1]^(N-1) for observations (N + 1,))."""
        if self.normalize is not None:
            obs = self.normalize(np.asarray(obs, dtype=float))
        x = np.asarray(obs, dtype=np.float32)
        mean = self.policy.actor.forward(self.policy.inputs(x.reshape(-1, x.shape[-1])))[-1]
        return np.clip(mean, -1.0, 1.0).reshape(x.shape[:-1] + mean.shape[-1:])

    def __call__(self, obs) -> np.ndarray:
        return self.action_map(obs, self.unit_action(obs))

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        if not deterministic:
            raise ValueError("PhysicalPolicy plays the deterministic (mean) action only")
        return self(obs), state
