"""PPO on Stable-Baselines3, at two settings, and the agent the training loop drives.

**The paper's settings** (:data:`PAPER`; methods ``ppo`` and ``bgps``): Schulman et al. 2017,
"Proximal Policy Optimization Algorithms", Table 3, MuJoCo; they are also SB3's PPO defaults: 2048
steps per update, 10 epochs of minibatches of 64, Adam with step 3e-4, gamma 0.99, GAE lambda 0.95,
clip 0.2; SB3's value coefficient 0.5, gradient-norm clip 0.5, no entropy bonus, advantages
normalised per minibatch. Networks as in Hu & Dear: a policy and a value network, each two hidden
layers of 64 with ReLU and a linear output, no shared parameters; SB3's state-independent log
standard deviation, initialised to 0; SB3's orthogonal initialisation, whose 0.01 gain on the action
layer makes the initial policy mean almost exactly zero. Observations are fed raw, as SB3's
defaults do (no normalisation wrapper), unless a protocol variant asks for normalised ones
(``observation="normalised"``: the fixed scaling of :func:`swimbench.protocol.observation_scaling`,
by the :class:`~swimbench.rl.fast_ppo.ScaledInputs` extractor, saved with the policy).

**The RL Baselines3 Zoo's tuned settings for Gymnasium's Swimmer** (:data:`ZOO`; methods
``ppo-tuned`` and ``bgps-tuned``), from DLR-RM/rl-baselines3-zoo ``hyperparams/ppo.yml``, entry
``Swimmer-v4`` (tuned for Swimmer-v3 in the Zoo's commit 5fe9a5d, "Tune PPO for Swimmer-v3
(#335)", 2023; unchanged at 22e3ff2, April 2026): ``normalize: true``, gamma 0.9999, 4 envs of
1024 steps (4096 per update), minibatches of 256, learning rate 6e-4, GAE lambda 0.98; the rest
are the entry's ``mujoco-defaults`` and SB3's PPO defaults (10 epochs, clip 0.2, value coefficient
0.5, gradient-norm clip 0.5, no entropy bonus) and SB3's default ``MlpPolicy`` (two hidden layers
of 64 with tanh, separate policy and value networks). The Zoo's ``normalize: true`` is SB3's
``VecNormalize`` on observations and rewards with its discount set to the algorithm's
(``rl_zoo3/exp_manager.py``, "Use the same discount factor as for the algorithm"); see
:mod:`swimbench.rl.normalize`. Tuned there, not here: nothing of it was refitted to this
project's swimmers, and the budget is the paper's 2.5 M steps, not the Zoo's 1 M. 4 x 1024 steps
still span a whole 1000-step episode per swimmer (see below).

The two normalisations are different things and do not compose: a protocol variant's
``observation="normalised"`` is a *fixed* affine map into [-1, 1] (the joint limit and the episode
length), a question about the paper's PPO, which feeds raw observations (t as 0-40 s) into ReLU
networks; the tuned PPO answers that question itself, with VecNormalize's *running* statistics.
Put before VecNormalize, a fixed affine map would be undone by it (up to its epsilon and its
initial count); put after, it would rescale already normalised inputs by the raw ranges. So the
variant's scaling is for the paper's settings only: :func:`make_ppo` refuses it at the Zoo's
(and ``LearnConfig`` and the bench config refuse it for every learner but ``ppo`` and ``bgps``).
The variant's other settings (limits, link density, penalty form) are the environment's and act
on every learner alike.

An agent's model is a :class:`swimbench.rl.fast_ppo.FastPPO` (SB3's PPO: its settings, policy,
optimiser state and files); it is trained by :class:`swimbench.rl.population.PPOPopulation`, the
one implementation of PPO's rollout and update, a single agent as a population of one
(:meth:`PPOAgent.learn`). Actions go through an action map (:mod:`swimbench.rl.actions`).

Swimmers per rollout: ``N_ENVS = 2``, 1024 steps each (2048 per update, as the paper's one actor
with horizon 2048). The swimmers of a :class:`~swimbench.vec_env.SwimmerVecEnv` all start from the
same state and truncate together, so they always share the same time t, and an update sees only
2048 / N consecutive steps of the 1000-step episode. At N = 16 that is a 5 s window of the 40 s
episode; each update fits the policy (t is an input) to a different window, and BGPS at r = 0.15
on the low-Re distance task falls from the baseline's 109.5 to ~60 within 27 000 steps and stays
near there for the 275 000 steps we ran (stock SB3 PPO at N = 16 does the same). With N <= 2 every
update spans a whole episode, as in the paper's setting: the same run rises to 118, dips (as stock
SB3 at N = 1 does too) and ends at 125.8 after 2.5 M steps (``docs/examples/``). N = 2 halves the
sequential policy steps of N = 1.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

from swimbench.io import atomic_write_bytes
from swimbench.protocol import OBSERVATIONS, observation_scaling
from swimbench.rl.actions import PhysicalActions, PhysicalPolicy
from swimbench.rl.agent import SB3Agent
from swimbench.rl.fast_ppo import FastPolicy, FastPPO, ScaledInputs
from swimbench.rl.normalize import ObsNormalizer, normalizer_state, restore_normalizer
from swimbench.rl.population import PPOPopulation

#: The PPO paper's MuJoCo hyperparameters (SB3's defaults), by SB3's argument names.
PAPER_SETTINGS = dict(learning_rate=3e-4, n_epochs=10, batch_size=64, gamma=0.99, gae_lambda=0.95,
                      clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                      normalize_advantage=True)
#: Environment steps per update (the paper's horizon T = 2048 with one actor): n_steps * n_envs.
STEPS_PER_UPDATE = 2048
#: Swimmers stepped together in a rollout, each contributing 2048 / N_ENVS steps per update; at
#: most 2, so that every update covers a whole 1000-step episode (see the module docstring).
N_ENVS = 2
#: Two hidden layers of 64, ReLU, separate policy and value networks (Hu & Dear, "Network");
#: SB3's Adam with epsilon 1e-5.
POLICY_KWARGS = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)

#: The RL Zoo's tuned PPO for Swimmer (hyperparams/ppo.yml, Swimmer-v4), by SB3's names; the
#: keys it does not set are SB3's defaults, written out.
ZOO_SETTINGS = dict(learning_rate=6e-4, n_epochs=10, batch_size=256, gamma=0.9999,
                    gae_lambda=0.98, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                    normalize_advantage=True)
#: SB3's default MlpPolicy, which the Zoo's entry uses: two hidden layers of 64, tanh.
ZOO_POLICY_KWARGS = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
#: The Zoo's ``normalize: true``: SB3's VecNormalize defaults, with the algorithm's discount.
ZOO_NORMALIZE = dict(norm_obs=True, norm_reward=True, clip_obs=10.0, clip_reward=10.0,
                     gamma=ZOO_SETTINGS["gamma"], epsilon=1e-8)

def policy_kwargs(env, observation: str = "raw", base: dict = POLICY_KWARGS) -> dict:
    """The networks' settings (``base``: :data:`POLICY_KWARGS`, the paper's); with
    ``observation="normalised"`` their inputs scaled into [-1, 1] by the
    :class:`~swimbench.rl.fast_ppo.ScaledInputs` extractor with the scaling of ``env``'s joint
    limit and episode (:func:`swimbench.protocol.observation_scaling`)."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"unknown observation {observation!r}; choose one of "
                         f"{', '.join(OBSERVATIONS)}")
    if observation == "raw":
        return base
    offset, gain = observation_scaling(env.dynamics.alpha_max, env.max_steps * env.dt,
                                       env.swimmer.n_joints)
    return {**base, "features_extractor_class": ScaledInputs,
            "features_extractor_kwargs": {"offset": offset.tolist(), "gain": gain.tolist()}}


@dataclass(frozen=True)
class PPOSettings:
    """One way to run PPO: SB3's arguments, swimmers per agent, steps per update, networks and
    the normalisation wrapper (``None``: raw observations and rewards)."""

    name: str
    sb3: dict
    n_envs: int
    steps_per_update: int
    policy_kwargs: dict
    normalize: dict | None = None


#: Hu & Dear's PPO (methods ``ppo``, ``bgps``).
PAPER = PPOSettings("paper", PAPER_SETTINGS, N_ENVS, STEPS_PER_UPDATE, POLICY_KWARGS)
#: The RL Zoo's tuned PPO for Swimmer (methods ``ppo-tuned``, ``bgps-tuned``): 4 envs x 1024.
ZOO = PPOSettings("zoo", ZOO_SETTINGS, 4, 4096, ZOO_POLICY_KWARGS, ZOO_NORMALIZE)
#: the settings by the registry's ``settings_key`` (:mod:`swimbench.methods`)
SETTINGS = {s.name: s for s in (PAPER, ZOO)}


def make_ppo(env, action_map, seed: int, settings: PPOSettings = PAPER, observation: str = "raw",
             **overrides) -> FastPPO:
    """A :class:`FastPPO` at ``settings`` (``overrides`` replace some SB3 arguments, for tests) on
    ``env``, a SwimmerVecEnv whose width N divides the steps per update (each update takes
    ``steps_per_update / N`` steps per swimmer), behind the action map and, for the Zoo's
    settings, SB3's ``VecNormalize``; ``observation``: ``"raw"`` or a protocol variant's
    ``"normalised"`` network inputs (:func:`policy_kwargs`; the paper's settings only, see the
    module docstring)."""
    if settings.steps_per_update % env.num_envs:
        raise ValueError(f"n_envs must divide {settings.steps_per_update} (the steps per PPO "
                         f"update), got {env.num_envs}")
    if observation != "raw" and settings.normalize is not None:
        raise ValueError(f"PPO at the {settings.name} settings normalises its observations "
                         f"itself (VecNormalize); a protocol variant's {observation!r} "
                         f"observations are for the paper's PPO")
    venv = PhysicalActions(env, action_map)
    if settings.normalize is not None:
        venv = VecNormalize(venv, **settings.normalize)
    return FastPPO(FastPolicy, venv, n_steps=settings.steps_per_update // env.num_envs,
                   policy_kwargs=policy_kwargs(env, observation, settings.policy_kwargs),
                   seed=seed, device="cpu", verbose=0, **{**settings.sb3, **overrides})


def model_bytes(model: FastPPO) -> bytes:
    """``model.save`` into memory (SB3's zip: parameters, optimiser state, counters, last obs)."""
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


class PPOAgent(SB3Agent):
    """The training loop's handle on a PPO (or BGPS) model; phase-DDPG offers the same methods.

    ``learn`` advances in whole updates (``step_granularity``: 2048 environment steps at the
    paper's settings, 4096 at the Zoo's); ``predict`` returns joint velocities in rad/s;
    checkpoints hold the SB3 model (parameters, Adam state, step counters, the last observation),
    the swimmers' mid-episode state and, with normalisation, the running statistics. The global
    RNG states are checkpointed by the training loop.

    :param model: a :class:`FastPPO` whose environment is a :class:`PhysicalActions`, or SB3's
        ``VecNormalize`` around one (``env`` is the :class:`PhysicalActions` either way,
        ``normalizer`` the ``VecNormalize`` or ``None``).
    :param settings: the settings it was made with (how a checkpoint is rebuilt).
    """

    name = "PPO"

    def __init__(self, model: FastPPO, settings: PPOSettings = PAPER):
        self.model, self.settings = model, settings
        self.normalizer: VecNormalize | None = model.get_vec_normalize_env()
        self.env: PhysicalActions = (model.get_env() if self.normalizer is None
                                     else self.normalizer.venv)
        self.policy = PhysicalPolicy(model.policy, self.env.action_map,
                                     None if self.normalizer is None
                                     else self.normalizer.normalize_obs)

    @classmethod
    def create(cls, env, action_map, seed: int, settings: PPOSettings = PAPER,
               observation: str = "raw") -> "PPOAgent":
        return cls(make_ppo(env, action_map, seed, settings, observation), settings)

    def learn(self, steps: int) -> None:
        """Train for ``steps`` more environment steps (a multiple of ``step_granularity``) as a
        population of one (:class:`~swimbench.rl.population.PPOPopulation`): the exploration
        noise and the minibatch order come from torch's and NumPy's global generators, which
        hold the population's generator states afterwards, so consecutive calls, and a call
        after a checkpoint's RNG states are restored, continue one run."""
        population = PPOPopulation([self], [(torch.get_rng_state(), np.random.get_state())])
        population.learn(steps)
        population.sync(0)
        torch_state, numpy_state = population.rng_state(0)
        torch.set_rng_state(torch_state)
        np.random.set_state(numpy_state)

    def hyperparameters(self) -> dict:
        """The settings this model actually runs with, by SB3's names (recorded in
        metrics.json, which the report's set-up page prints); with normalisation also
        ``normalize``, the VecNormalize settings."""
        m = self.model
        n = self.normalizer
        settings = {"learning_rate": float(m.learning_rate), "n_steps": int(m.n_steps),
                    "n_envs": int(m.n_envs), "n_epochs": int(m.n_epochs),
                    "batch_size": int(m.batch_size), "gamma": float(m.gamma),
                    "gae_lambda": float(m.gae_lambda), "clip_range": float(m.clip_range(1.0)),
                    "ent_coef": float(m.ent_coef), "vf_coef": float(m.vf_coef),
                    "max_grad_norm": float(m.max_grad_norm),
                    "normalize_advantage": bool(m.normalize_advantage),
                    "net_arch": m.policy.net_arch, "activation_fn": m.policy.activation_fn.__name__}
        # only when set, so that the records of raw-input runs read as before
        if m.policy.input_scaling is not None:
            settings["input_scaling"] = [a.tolist() for a in m.policy.input_scaling]
        if n is not None:
            settings["normalize"] = {
                "norm_obs": bool(n.norm_obs), "norm_reward": bool(n.norm_reward),
                "clip_obs": float(n.clip_obs), "clip_reward": float(n.clip_reward),
                "gamma": float(n.gamma), "epsilon": float(n.epsilon)}
        return settings

    def save_checkpoint(self, path) -> None:
        state = {"model": model_bytes(self.model), "env": self.env.venv.get_state()}
        if self.normalizer is not None:
            state["normalizer"] = normalizer_state(self.normalizer)
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    @classmethod
    def load_checkpoint(cls, path, env, action_map,
                        settings: PPOSettings = PAPER) -> "PPOAgent":
        """Rebuild the agent of :meth:`save_checkpoint` around ``env`` (same size, fresh)."""
        state = torch.load(path, weights_only=False)
        wrapped = PhysicalActions(env, action_map)
        outer = wrapped
        if settings.normalize is not None:
            outer = VecNormalize(wrapped, **settings.normalize)
            restore_normalizer(outer, state["normalizer"])
        model = FastPPO.load(io.BytesIO(state["model"]), env=outer, device="cpu",
                             force_reset=False)
        env.set_state(state["env"])
        # the raw observation the next action answers (the model's is the normalised one)
        wrapped.last_obs = model._last_obs if outer is wrapped else outer.old_obs
        return cls(model, settings)

    def save_policy(self, path) -> None:
        """The model's zip; with normalisation, the observation statistics inside it as
        ``obs_normalization`` (:class:`~swimbench.rl.normalize.ObsNormalizer`)."""
        if self.normalizer is not None:
            self.model.obs_normalization = ObsNormalizer.of(self.normalizer).to_dict()
        try:
            atomic_write_bytes(path, model_bytes(self.model))
        finally:
            self.model.__dict__.pop("obs_normalization", None)

    # -- the learner interface the registry's records name (swimbench.rl.agent.Learner) -------

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None) -> "PPOAgent":
        settings = SETTINGS[method.settings_key]
        return cls(make_ppo(env, action_map, seed, settings, observation, **(hyperparams or {})),
                   settings)

    @classmethod
    def restore(cls, path, env, action_map, method) -> "PPOAgent":
        return cls.load_checkpoint(path, env, action_map, SETTINGS[method.settings_key])

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        return SETTINGS[method.settings_key].steps_per_update

    @classmethod
    def replay(cls, path, action_map, method) -> PhysicalPolicy:
        return cls.load_policy(path, action_map)

    @staticmethod
    def load_policy(path, action_map) -> PhysicalPolicy:
        model = FastPPO.load(path, device="cpu")
        saved = getattr(model, "obs_normalization", None)
        return PhysicalPolicy(model.policy, action_map,
                              None if saved is None else ObsNormalizer.from_dict(saved))
