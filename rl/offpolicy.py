"""SAC and TD3 from Stable-Baselines3 at the RL Baselines3 Zoo's settings for Gymnasium's Swimmer.

SAC (Haarnoja et al. 2018) and TD3 (Fujimoto et al. 2018) as SB3 implements them, with the Zoo's
entries ``Swimmer-v4`` of ``hyperparams/sac.yml`` and ``hyperparams/td3.yml``
(DLR-RM/rl-baselines3-zoo at 22e3ff2, April 2026; the Zoo's ``benchmark.md`` scores TD3 359, SAC
346 and PPO 282 on Swimmer-v3, the PPO row from before its entry's tuning). What each entry sets,
and what it leaves to SB3's defaults (:data:`ZOO`, written out so that metrics.json records them):

* **SAC**: the entry's ``mujoco-defaults`` (``learning_starts: 10000``) and ``gamma: 0.999``
  (the older Swimmer-v3 entry had 0.9999). SB3's SAC defaults for the rest: Adam 3e-4, a replay
  buffer of 10^6 transitions, minibatches of 256, target smoothing tau 0.005, one gradient step per
  environment step, the entropy coefficient learned (``"auto"``, target entropy -dim(A) = -2),
  actor and two critics of two hidden layers of 256 with ReLU.
* **TD3** (entry marked "Tuned"): ``mujoco-defaults`` (learning_starts 10000, Gaussian action noise
  of std 0.1, one gradient step per environment step, Adam 1e-3, minibatches of 256, networks
  400-300) and ``gamma: 0.9999``. SB3's TD3 defaults for the rest: buffer 10^6, tau 0.005, policy
  delay 2, target policy noise 0.2 clipped at 0.5, ReLU.

Neither entry normalises observations or rewards. Like PPO they act in the box u in [-1, 1]^2,
sent to the swimmer as a = v_max u (:class:`~swimbench.rl.actions.UnitActions`); one swimmer, as
the Zoo runs them; the first ``learning_starts`` steps are uniform random actions (SB3's warm-up).
They are SB3's torch code, one environment step and one gradient step at a time, so they train
alone, one process per trial (no population), at a small fraction of PPO's rate. Nothing was tuned
here; the budget is the paper's 2.5 M steps (the Zoo's is 1 M).

A checkpoint holds the SB3 model (networks, optimisers, counters, the last observation), its
replay buffer, the state of its action space's generator (the warm-up's random actions) and the
swimmer's mid-episode state; the global RNGs are the training loop's. The policy file is the SB3
model's zip (``SAC.load`` / ``TD3.load``).
"""

from __future__ import annotations

import io

import numpy as np
import torch
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise

from swimbench.io import atomic_write_bytes
from swimbench.rl.actions import PhysicalActions

#: the SB3 classes by name (the registry's ``settings_key``)
ALGORITHMS = {cls.__name__: cls for cls in (SAC, TD3)}
#: The Zoo's Swimmer-v4 settings by SB3's argument names (defaults written out); TD3's action
#: noise is :data:`TD3_NOISE_STD`.
ZOO = {
    "SAC": dict(learning_rate=3e-4, buffer_size=1_000_000, learning_starts=10_000, batch_size=256,
                tau=0.005, gamma=0.999, train_freq=1, gradient_steps=1, ent_coef="auto",
                target_entropy="auto", policy_kwargs=dict(net_arch=[256, 256])),
    "TD3": dict(learning_rate=1e-3, buffer_size=1_000_000, learning_starts=10_000, batch_size=256,
                tau=0.005, gamma=0.9999, train_freq=1, gradient_steps=1, policy_delay=2,
                target_policy_noise=0.2, target_noise_clip=0.5,
                policy_kwargs=dict(net_arch=[400, 300])),
}
#: TD3's exploration: Gaussian noise of this std on the box action (the Zoo's noise_std).
TD3_NOISE_STD = 0.1


def make_offpolicy(algo: str, env, action_map, seed: int, **overrides):
    """SB3's SAC or TD3 at the Zoo's settings (``overrides`` replace some, for tests) on ``env``,
    a one-swimmer :class:`~swimbench.vec_env.SwimmerVecEnv`, behind the action map."""
    kwargs = {**ZOO[algo], **overrides}
    if algo == TD3.__name__:
        kwargs["action_noise"] = NormalActionNoise(np.zeros(2), np.full(2, TD3_NOISE_STD))
    return ALGORITHMS[algo]("MlpPolicy", PhysicalActions(env, action_map), seed=seed,
                            device="cpu", verbose=0, **kwargs)


class OffPolicyPolicy:
    """A trained SAC/TD3 policy played deterministically: obs -> action_map(obs, u), u the
    policy's deterministic box action (SAC: the squashed mean; TD3: the actor's output), rad/s.
    ``predict`` follows SB3's signature."""

    def __init__(self, policy, action_map):
        self.policy = policy
        self.action_map = action_map

    def __call__(self, obs) -> np.ndarray:
        u, _ = self.policy.predict(np.asarray(obs, dtype=float), deterministic=True)
        return self.action_map(obs, u)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        if not deterministic:
            raise ValueError("OffPolicyPolicy plays the deterministic action only")
        return self(obs), state


class OffPolicyAgent:
    """The training loop's handle on an SB3 SAC or TD3 model (the methods of
    :class:`swimbench.rl.agent.Agent`).

    :param model: the SB3 model, whose environment is a :class:`PhysicalActions`.
    :param algo: ``"SAC"`` or ``"TD3"`` (:data:`ALGORITHMS`).
    """

    def __init__(self, model, algo: str):
        self.model, self.algo = model, algo
        self.env: PhysicalActions = model.get_env()
        self.policy = OffPolicyPolicy(model.policy, self.env.action_map)

    @classmethod
    def create(cls, env, action_map, seed: int, algo: str) -> "OffPolicyAgent":
        return cls(make_offpolicy(algo, env, action_map, seed), algo)

    @property
    def step_granularity(self) -> int:
        """One vector step of the swimmers."""
        return int(self.model.n_envs)

    @property
    def num_timesteps(self) -> int:
        return self.model.num_timesteps

    def learn(self, steps: int) -> None:
        """``steps`` more environment steps, each followed by SB3's gradient step once past
        ``learning_starts``."""
        self.model.learn(steps, reset_num_timesteps=False)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.policy.predict(obs, state, episode_start, deterministic)

    def hyperparameters(self) -> dict:
        """The settings the model runs with, by SB3's names (recorded in metrics.json)."""
        m = self.model
        out = {"algorithm": self.algo, "learning_rate": float(m.learning_rate),
               "buffer_size": int(m.buffer_size), "learning_starts": int(m.learning_starts),
               "batch_size": int(m.batch_size), "tau": float(m.tau), "gamma": float(m.gamma),
               "train_freq": int(m.train_freq.frequency),
               "gradient_steps": int(m.gradient_steps), "n_envs": int(m.n_envs),
               "net_arch": m.policy.net_arch, "activation_fn": m.policy.activation_fn.__name__}
        if self.algo == SAC.__name__:
            out.update(ent_coef=m.ent_coef, target_entropy=float(m.target_entropy))
        else:
            out.update(policy_delay=int(m.policy_delay),
                       target_policy_noise=float(m.target_policy_noise),
                       target_noise_clip=float(m.target_noise_clip),
                       action_noise_std=float(m.action_noise._sigma[0]))
        return out

    def save_checkpoint(self, path) -> None:
        model, replay = io.BytesIO(), io.BytesIO()
        self.model.save(model)
        self.model.save_replay_buffer(replay)
        state = {"model": model.getvalue(), "replay_buffer": replay.getvalue(),
                 "action_space_rng": self.model.action_space.np_random.bit_generator.state,
                 "env": self.env.venv.get_state()}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    @classmethod
    def load_checkpoint(cls, path, env, action_map, algo: str) -> "OffPolicyAgent":
        """Rebuild the agent of :meth:`save_checkpoint` around ``env`` (same size, fresh)."""
        state = torch.load(path, weights_only=False)
        wrapped = PhysicalActions(env, action_map)
        model = ALGORITHMS[algo].load(io.BytesIO(state["model"]), env=wrapped, device="cpu",
                                      force_reset=False)
        model.load_replay_buffer(io.BytesIO(state["replay_buffer"]))
        # loading reseeded the action space (SB3's set_random_seed); put its generator back
        model.action_space.np_random.bit_generator.state = state["action_space_rng"]
        env.set_state(state["env"])
        wrapped.last_obs = model._last_obs  # the observation the next action answers
        return cls(model, algo)

    def save_policy(self, path) -> None:
        buffer = io.BytesIO()
        self.model.save(buffer)
        atomic_write_bytes(path, buffer.getvalue())

    # -- the learner interface the registry's records name (swimbench.rl.agent.Learner) -------

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None):
        algo = method.settings_key
        return cls(make_offpolicy(algo, env, action_map, seed, **(hyperparams or {})), algo)

    @classmethod
    def restore(cls, path, env, action_map, method) -> "OffPolicyAgent":
        return cls.load_checkpoint(path, env, action_map, method.settings_key)

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        return n_envs

    @classmethod
    def replay(cls, path, action_map, method) -> OffPolicyPolicy:
        return cls.load_policy(path, action_map, method.settings_key)

    @staticmethod
    def load_policy(path, action_map, algo: str) -> OffPolicyPolicy:
        return OffPolicyPolicy(ALGORITHMS[algo].load(path, device="cpu").policy, action_map)
