"""ARS from sb3-contrib at the RL Baselines3 Zoo's settings for Gymnasium's Swimmer.

Augmented Random Search (Mania et al. 2018, "Simple random search provides a competitive approach
to reinforcement learning") as sb3-contrib implements it, with the Zoo's entry ``Swimmer-v4`` of
``hyperparams/ars.yml`` (DLR-RM/rl-baselines3-zoo at 22e3ff2, April 2026, marked "Params closest
to original paper"; its ``benchmark.md`` scores ARS 355.3 on Swimmer-v3): a linear policy
(``LinearPolicy``: u = W obs + b, clipped to the box), one direction per update
(``n_delta: 1``, ``n_top: 1``), step 0.02, exploration std 0.01, no alive-bonus offset, no
normalisation, one swimmer; sb3-contrib's defaults for the rest (:data:`ZOO`: the policy starts
at zero, one episode per candidate).

Each update plays the current weights plus and minus one random direction for one whole episode
each, from the protocol's fixed start (the environment is deterministic, so one episode is a
candidate's exact return): 2 x 1000 swimmer-steps per update. The direction is drawn from torch's
global generator, which the training loop checkpoints. It acts in the box u in [-1, 1]^2, sent to
the swimmer as a = v_max u (:class:`~swimbench.rl.actions.UnitActions`). A checkpoint holds the
model (its weights and counters) and the swimmer's state; the policy file is the model's zip.
"""

from __future__ import annotations

import io

import numpy as np
import torch
from sb3_contrib import ARS

from swimbench.io import atomic_write_bytes
from swimbench.protocol import EPISODE_STEPS
from swimbench.rl.actions import PhysicalActions
from swimbench.rl.agent import SB3Agent

#: The Zoo's Swimmer-v4 entry by sb3-contrib's argument names (its defaults written out)
ZOO = dict(n_delta=1, n_top=1, learning_rate=0.02, delta_std=0.01, alive_bonus_offset=0,
           zero_policy=True, n_eval_episodes=1)
#: everything the run uses, as plain values (the registry's ``hyperparameters``)
SETTINGS = {**ZOO, "n_envs": 1, "policy": "LinearPolicy", "normalize": False}


class ARSPolicy:
    """A trained ARS policy played deterministically: obs -> action_map(obs, u), u the linear
    policy's output clipped to the box; rad/s. ``predict`` follows SB3's signature."""

    def __init__(self, policy, action_map):
        self.policy, self.action_map = policy, action_map

    def __call__(self, obs) -> np.ndarray:
        raw = np.asarray(obs, dtype=float)
        u, _ = self.policy.predict(raw, deterministic=True)
        return self.action_map(raw, u)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self(obs), state


class ARSAgent(SB3Agent):
    """The training loop's handle on an sb3-contrib ARS model (:mod:`swimbench.rl.agent`).

    :param model: the ARS model, whose environment is a :class:`PhysicalActions` around one
        swimmer.
    """

    name = "ARS"

    def __init__(self, model: ARS):
        self.model = model
        self.env: PhysicalActions = model.get_env()
        self.policy = ARSPolicy(model.policy, self.env.action_map)

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None) -> "ARSAgent":
        if env.num_envs != 1:
            raise ValueError(f"ARS at the Zoo's settings steps one swimmer, not {env.num_envs}")
        return cls(ARS("LinearPolicy", PhysicalActions(env, action_map), seed=seed,
                       device="cpu", verbose=0, **{**ZOO, **(hyperparams or {})}))

    @classmethod
    def restore(cls, path, env, action_map, method) -> "ARSAgent":
        """Rebuild the agent of :meth:`save_checkpoint` around ``env`` (one fresh swimmer)."""
        state = torch.load(path, weights_only=False)
        wrapped = PhysicalActions(env, action_map)
        model = ARS.load(io.BytesIO(state["model"]), env=wrapped, device="cpu")
        env.set_state(state["env"])
        return cls(model)

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        return 2 * ZOO["n_delta"] * ZOO["n_eval_episodes"] * EPISODE_STEPS

    @classmethod
    def replay(cls, path, action_map, method) -> ARSPolicy:
        return ARSPolicy(ARS.load(path, device="cpu").policy, action_map)

    @property
    def step_granularity(self) -> int:
        """One update: an episode for each of the 2 n_delta candidates."""
        return 2 * self.model.n_delta * self.model.n_eval_episodes * self.env.venv.max_steps

    def hyperparameters(self) -> dict:
        """The settings the model runs with, by sb3-contrib's names (recorded in metrics.json)."""
        m = self.model
        return {"algorithm": "ARS", "n_delta": int(m.n_delta), "n_top": int(m.n_top),
                "learning_rate": float(m.lr_schedule(1.0)),
                "delta_std": float(m.delta_std_schedule(1.0)),
                "alive_bonus_offset": float(m.alive_bonus_offset),
                "zero_policy": bool(m.zero_policy), "n_eval_episodes": int(m.n_eval_episodes),
                "n_envs": int(m.n_envs), "policy": type(m.policy).__name__}

    def save_checkpoint(self, path) -> None:
        model = io.BytesIO()
        self.model.save(model)
        state = {"model": model.getvalue(), "env": self.env.venv.get_state()}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    def save_policy(self, path) -> None:
        buffer = io.BytesIO()
        self.model.save(buffer)
        atomic_write_bytes(path, buffer.getvalue())
