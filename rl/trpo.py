"""TRPO from sb3-contrib at the RL Baselines3 Zoo's settings for Gymnasium's Swimmer.

TRPO (Schulman et al. 2015, "Trust Region Policy Optimization") as sb3-contrib implements it,
with the Zoo's entry ``Swimmer-v4`` of ``hyperparams/trpo.yml`` (DLR-RM/rl-baselines3-zoo at
22e3ff2, April 2026; its ``benchmark.md`` scores TRPO 365.7 on Swimmer-v3, the table's best).
The entry is ``mujoco-defaults`` (itself the PyBullet defaults: ``normalize: true``, 2 envs of
1024 steps, minibatches of 128 for the critic, gamma 0.99, GAE lambda 0.95, 25 conjugate-gradient
steps with damping 0.1, 20 critic updates of Adam 1e-3, no sub-sampling) with ``gamma: 0.9999``;
sb3-contrib's defaults for the rest (:data:`ZOO` writes them out: KL bound 0.01, line search
shrinking 0.8 over at most 10 steps, advantages normalised) and SB3's default ``MlpPolicy``
(two hidden layers of 64 with tanh, separate policy and value networks). ``normalize: true`` is
SB3's ``VecNormalize`` on observations and rewards with the algorithm's discount, as for the
tuned PPO (:mod:`swimbench.rl.normalize`). Nothing was tuned here; the budget is the config's.

It acts in the box u in [-1, 1]^2, sent to the swimmers as a = v_max u
(:class:`~swimbench.rl.actions.UnitActions`). Two swimmers of 1024 steps make each update span a
whole 1000-step episode, as for the paper's PPO. A checkpoint holds the model (networks,
optimisers, counters, the last observation), the normaliser's statistics and the swimmers'
mid-episode state; the global RNGs are the training loop's. The policy file is the model's zip
with the observation statistics inside (``obs_normalization``), so :meth:`TRPOAgent.replay`
plays it alone.
"""

from __future__ import annotations

import io

import numpy as np
import torch
from sb3_contrib import TRPO
from stable_baselines3.common.vec_env import VecNormalize

from swimbench.io import atomic_write_bytes
from swimbench.rl.actions import PhysicalActions
from swimbench.rl.agent import SB3Agent
from swimbench.rl.normalize import ObsNormalizer, normalizer_state, restore_normalizer

#: The Zoo's Swimmer-v4 entry by sb3-contrib's argument names (its defaults written out)
ZOO = dict(learning_rate=1e-3, n_steps=1024, batch_size=128, gamma=0.9999, gae_lambda=0.95,
           cg_max_steps=25, cg_damping=0.1, n_critic_updates=20, sub_sampling_factor=1,
           line_search_shrinking_factor=0.8, line_search_max_iter=10, target_kl=0.01,
           normalize_advantage=True)
#: swimmers per agent (the entry's ``n_envs``; another width keeps n_steps per swimmer, as SB3)
N_ENVS = 2
#: the Zoo's ``normalize: true``: SB3's VecNormalize defaults with the algorithm's discount
NORMALIZE = dict(norm_obs=True, norm_reward=True, clip_obs=10.0, clip_reward=10.0,
                 gamma=ZOO["gamma"], epsilon=1e-8)
#: everything the run uses, as plain values (the registry's ``hyperparameters``)
SETTINGS = {**ZOO, "n_envs": N_ENVS, "normalize": NORMALIZE, "policy": "MlpPolicy"}


class TRPOPolicy:
    """A trained TRPO policy played deterministically: obs -> action_map(obs, u), u the
    policy's mean action for the normalised observation, clipped to the box; rad/s. ``predict``
    follows SB3's signature."""

    def __init__(self, policy, action_map, normalize):
        self.policy, self.action_map, self.normalize = policy, action_map, normalize

    def __call__(self, obs) -> np.ndarray:
        raw = np.asarray(obs, dtype=float)
        u, _ = self.policy.predict(self.normalize(raw), deterministic=True)
        return self.action_map(raw, u)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        if not deterministic:
            raise ValueError("TRPOPolicy plays the deterministic action only")
        return self(obs), state


class TRPOAgent(SB3Agent):
    """The training loop's handle on an sb3-contrib TRPO model (:mod:`swimbench.rl.agent`).

    :param model: the TRPO model, whose environment is SB3's ``VecNormalize`` around a
        :class:`PhysicalActions`.
    """

    name = "TRPO"

    def __init__(self, model: TRPO):
        self.model = model
        self.normalizer: VecNormalize = model.get_vec_normalize_env()
        self.env: PhysicalActions = self.normalizer.venv
        self.policy = TRPOPolicy(model.policy, self.env.action_map, self.normalizer.normalize_obs)

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None) -> "TRPOAgent":
        settings = {**ZOO, **(hyperparams or {})}
        # the Zoo's normalisation discounts rewards with the algorithm's own gamma
        venv = VecNormalize(PhysicalActions(env, action_map),
                            **{**NORMALIZE, "gamma": settings["gamma"]})
        return cls(TRPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **settings))

    @classmethod
    def restore(cls, path, env, action_map, method) -> "TRPOAgent":
        """Rebuild the agent of :meth:`save_checkpoint` around ``env`` (same size, fresh)."""
        state = torch.load(path, weights_only=False)
        wrapped = PhysicalActions(env, action_map)
        outer = VecNormalize(wrapped, **NORMALIZE)
        restore_normalizer(outer, state["normalizer"])
        model = TRPO.load(io.BytesIO(state["model"]), env=outer, device="cpu", force_reset=False)
        outer.gamma = model.gamma  # the algorithm's own, an overridden one included
        env.set_state(state["env"])
        wrapped.last_obs = outer.old_obs  # the raw observation the next action answers
        return cls(model)

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        return ZOO["n_steps"] * n_envs

    @classmethod
    def replay(cls, path, action_map, method) -> TRPOPolicy:
        model = TRPO.load(path, device="cpu")
        return TRPOPolicy(model.policy, action_map,
                          ObsNormalizer.from_dict(model.obs_normalization))

    def hyperparameters(self) -> dict:
        """The settings the model runs with, by sb3-contrib's names (recorded in metrics.json)."""
        m, n = self.model, self.normalizer
        out = {"algorithm": "TRPO", **{k: getattr(m, k) for k in ZOO if k != "learning_rate"},
               "learning_rate": float(m.learning_rate), "n_envs": int(m.n_envs),
               "net_arch": m.policy.net_arch, "activation_fn": m.policy.activation_fn.__name__,
               "normalize": {"norm_obs": bool(n.norm_obs), "norm_reward": bool(n.norm_reward),
                             "clip_obs": float(n.clip_obs), "clip_reward": float(n.clip_reward),
                             "gamma": float(n.gamma), "epsilon": float(n.epsilon)}}
        return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in out.items()}

    def save_checkpoint(self, path) -> None:
        model = io.BytesIO()
        self.model.save(model)
        state = {"model": model.getvalue(), "env": self.env.venv.get_state(),
                 "normalizer": normalizer_state(self.normalizer)}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    def save_policy(self, path) -> None:
        """The model's zip, with the observation statistics inside as ``obs_normalization``."""
        self.model.obs_normalization = ObsNormalizer.of(self.normalizer).to_dict()
        buffer = io.BytesIO()
        try:
            self.model.save(buffer)
        finally:
            self.model.__dict__.pop("obs_normalization", None)
        atomic_write_bytes(path, buffer.getvalue())
