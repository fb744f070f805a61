"""PPO on Stable-Baselines3 at the PPO paper's MuJoCo settings, and the agent the training loop
drives.

Settings (Schulman et al. 2017, "Proximal Policy Optimization Algorithms", Table 3, MuJoCo; they are
also SB3's PPO defaults): 2048 steps per update, 10 epochs of minibatches of 64, Adam with step
3e-4, gamma 0.99, GAE lambda 0.95, clip 0.2; SB3's value coefficient 0.5, gradient-norm clip 0.5, no
entropy bonus, advantages normalised per minibatch. Networks as in Hu & Dear: a policy and a value
network, each two hidden layers of 64 with ReLU and a linear output, no shared parameters; SB3's
state-independent log standard deviation, initialised to 0; SB3's orthogonal initialisation, whose
0.01 gain on the action layer makes the initial policy mean almost exactly zero. Observations are
fed raw, as SB3's defaults do (no normalisation wrapper), unless a protocol variant asks for
normalised ones (``observation="normalised"``: the fixed scaling of
:func:`swimbench.protocol.observation_scaling`, by the :class:`~swimbench.rl.fast_ppo.ScaledInputs`
extractor, saved with the policy). The algorithm is
:class:`swimbench.rl.fast_ppo.FastPPO` (SB3's PPO, the hot loops in NumPy); actions go through an
action map (:mod:`swimbench.rl.actions`).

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

import torch
from torch import nn

from swimbench.io import atomic_write_bytes
from swimbench.protocol import OBSERVATIONS, observation_scaling
from swimbench.rl.actions import PhysicalActions, PhysicalPolicy
from swimbench.rl.fast_ppo import FastPolicy, FastPPO, ScaledInputs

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


def policy_kwargs(env, observation: str = "raw") -> dict:
    """The networks' settings (:data:`POLICY_KWARGS`); with ``observation="normalised"`` their
    inputs scaled into [-1, 1] by the :class:`~swimbench.rl.fast_ppo.ScaledInputs` extractor
    with the scaling of ``env``'s joint limit and episode
    (:func:`swimbench.protocol.observation_scaling`)."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"unknown observation {observation!r}; choose one of "
                         f"{', '.join(OBSERVATIONS)}")
    if observation == "raw":
        return POLICY_KWARGS
    offset, gain = observation_scaling(env.dynamics.alpha_max, env.max_steps * env.dt)
    return {**POLICY_KWARGS, "features_extractor_class": ScaledInputs,
            "features_extractor_kwargs": {"offset": offset.tolist(), "gain": gain.tolist()}}


def make_ppo(env, action_map, seed: int, observation: str = "raw", **overrides) -> FastPPO:
    """A :class:`FastPPO` at the paper's settings (``overrides`` replace some, for tests) on
    ``env``, a SwimmerVecEnv whose width N divides 2048 (each update takes 2048 / N steps per
    swimmer); ``observation``: ``"raw"`` or ``"normalised"`` network inputs
    (:func:`policy_kwargs`)."""
    if STEPS_PER_UPDATE % env.num_envs:
        raise ValueError(f"n_envs must divide {STEPS_PER_UPDATE} (the steps per PPO update), "
                         f"got {env.num_envs}")
    return FastPPO(FastPolicy, PhysicalActions(env, action_map),
                   n_steps=STEPS_PER_UPDATE // env.num_envs,
                   policy_kwargs=policy_kwargs(env, observation),
                   seed=seed, device="cpu", verbose=0, **{**PAPER_SETTINGS, **overrides})


def model_bytes(model: FastPPO) -> bytes:
    """``model.save`` into memory (SB3's zip: parameters, optimiser state, counters, last obs)."""
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


class PPOAgent:
    """The training loop's handle on a PPO (or BGPS) model; phase-DDPG offers the same methods.

    ``learn`` advances in whole updates (``step_granularity`` = 2048 environment steps);
    ``predict`` returns joint velocities in rad/s; checkpoints hold the SB3 model (parameters,
    Adam state, step counters, the last observation) and the swimmers' mid-episode state. The
    global RNG states are checkpointed by the training loop.

    :param model: a :class:`FastPPO` whose environment is a :class:`PhysicalActions`.
    """

    step_granularity = STEPS_PER_UPDATE

    def __init__(self, model: FastPPO):
        self.model = model
        self.env: PhysicalActions = model.get_env()
        self.policy = PhysicalPolicy(model.policy, self.env.action_map)

    @classmethod
    def create(cls, env, action_map, seed: int, observation: str = "raw") -> "PPOAgent":
        return cls(make_ppo(env, action_map, seed, observation))

    @property
    def num_timesteps(self) -> int:
        return self.model.num_timesteps

    def learn(self, steps: int) -> None:
        """Train for ``steps`` more environment steps (a multiple of ``step_granularity``)."""
        if steps % self.step_granularity:
            raise ValueError(f"PPO learns in whole updates of {self.step_granularity} steps")
        self.model.learn(steps, reset_num_timesteps=False)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.policy.predict(obs, state, episode_start, deterministic)

    def hyperparameters(self) -> dict:
        """The settings this model actually runs with, by SB3's names (recorded in
        metrics.json, which the report's set-up page prints)."""
        m = self.model
        return {"learning_rate": float(m.learning_rate), "n_steps": int(m.n_steps),
                "n_envs": int(m.n_envs), "n_epochs": int(m.n_epochs),
                "batch_size": int(m.batch_size), "gamma": float(m.gamma),
                "gae_lambda": float(m.gae_lambda), "clip_range": float(m.clip_range(1.0)),
                "ent_coef": float(m.ent_coef), "vf_coef": float(m.vf_coef),
                "max_grad_norm": float(m.max_grad_norm),
                "normalize_advantage": bool(m.normalize_advantage),
                "net_arch": m.policy.net_arch, "activation_fn": m.policy.activation_fn.__name__,
                # only when set, so that the records of raw-input runs read as before
                **({"input_scaling": [a.tolist() for a in m.policy.input_scaling]}
                   if m.policy.input_scaling is not None else {})}

    def save_checkpoint(self, path) -> None:
        state = {"model": model_bytes(self.model), "env": self.env.venv.get_state()}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    @classmethod
    def load_checkpoint(cls, path, env, action_map) -> "PPOAgent":
        """Rebuild the agent of :meth:`save_checkpoint` around ``env`` (same size, fresh)."""
        state = torch.load(path, weights_only=False)
        wrapped = PhysicalActions(env, action_map)
        model = FastPPO.load(io.BytesIO(state["model"]), env=wrapped, device="cpu",
                             force_reset=False)
        env.set_state(state["env"])
        wrapped.last_obs = model._last_obs  # the observation the next action answers
        return cls(model)

    def save_policy(self, path) -> None:
        atomic_write_bytes(path, model_bytes(self.model))

    @staticmethod
    def load_policy(path, action_map) -> PhysicalPolicy:
        return PhysicalPolicy(FastPPO.load(path, device="cpu").policy, action_map)
