"""FastPPO and FastPolicy: Stable-Baselines3's PPO and its MLP policy, the policy's networks also
readable from NumPy.

:class:`FastPPO` is the SB3 model a PPO or BGPS agent is kept in: its settings (the
hyperparameters, overrides included), its policy, the optimiser's state, its counters and last
observations, and SB3's saving and loading (``FastPPO.load``; the policy files of every PPO/BGPS
run folder are its zips). It does not train itself: PPO's rollout and update are written once, in
:class:`swimbench.rl.population.PPOPopulation`, which trains K agents at once and a single agent
as a population of one (:meth:`swimbench.rl.ppo.PPOAgent.learn`); SB3's own ``learn`` is refused
rather than run as a second, slower implementation on the same weights.

:class:`FastPolicy` is SB3's ``ActorCriticPolicy`` with its parameters in one flat tensor
(:class:`FlatParameters`) and NumPy views of the two networks (:class:`Mlp`), which is the
parameter layout the population stacks on its agent axis, and a NumPy forward pass for SB3's
``forward`` (on networks this small each torch operation costs several times its NumPy
equivalent in fixed overhead). ``tests/test_rl_ppo.py`` holds the NumPy forward to SB3's torch
code. The settings and the agent are in :mod:`swimbench.rl.ppo`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn


class FlatParameters:
    """Every parameter of a module moved into one contiguous tensor, and its gradient into another.

    Afterwards each parameter's ``.data`` and ``.grad`` are views into ``param`` and ``param.grad``,
    so the module computes as before, an optimiser over ``[param]`` updates every layer in one
    step, and NumPy can read the weights and write the gradients in place (``data``, ``grad``).
    Gradients must be overwritten in place, never set to ``None``, or the views would detach.
    """

    def __init__(self, module: nn.Module):
        params = list(module.parameters())
        self.param = nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
        self.param.grad = torch.zeros_like(self.param)
        offset = 0
        for p in params:
            n = p.numel()
            p.data = self.param.data[offset:offset + n].view_as(p)
            p.grad = self.param.grad[offset:offset + n].view_as(p)
            offset += n
        self.data = self.param.data.numpy()
        self.grad = self.param.grad.numpy()


#: the hidden-layer activations :class:`Mlp` writes out, by SB3's ``activation_fn``
ACTIVATIONS = {nn.ReLU: "relu", nn.Tanh: "tanh"}


class Mlp:
    """An MLP in NumPy (hidden Linear + ReLU or tanh layers, then a linear output layer), its
    forward pass written out.

    :param weights: W_k, arrays (out, in); :param biases: b_k, arrays (out,).
    :param activation: ``"relu"`` (Hu & Dear's networks) or ``"tanh"`` (SB3's default
        ``MlpPolicy``, which the RL Zoo's tuned PPO uses).
    """

    def __init__(self, weights, biases, activation: str = "relu"):
        if activation not in ACTIVATIONS.values():
            raise ValueError(f"unknown activation {activation!r}")
        self.w, self.b = list(weights), list(biases)
        self.activation = activation

    @classmethod
    def of_linears(cls, linears, activation: str = "relu") -> "Mlp":
        """Views of torch ``nn.Linear`` layers' weights (views of a :class:`FlatParameters`, so
        that they follow the flat tensor)."""
        return cls([m.weight.data.numpy() for m in linears], [m.bias.data.numpy() for m in linears],
                   activation)

    def beside(self, other: "Mlp") -> "Mlp":
        """One forward-only network computing both on the same input, outputs side by side: the
        first layers stacked, the others block-diagonal. A snapshot of the current weights."""
        weights = [np.vstack([self.w[0], other.w[0]])]
        for a, b in zip(self.w[1:], other.w[1:]):
            block = np.zeros((a.shape[0] + b.shape[0], a.shape[1] + b.shape[1]), a.dtype)
            block[:a.shape[0], :a.shape[1]], block[a.shape[0]:, a.shape[1]:] = a, b
            weights.append(block)
        return Mlp(weights, [np.concatenate([a, b]) for a, b in zip(self.b, other.b)],
                   activation=self.activation)

    def forward(self, x: np.ndarray) -> list[np.ndarray]:
        """Activations [x, h_1, ..., h_L, y]: h_k = act(h_{k-1} W_k^T + b_k), y linear."""
        acts = [x]
        last = len(self.w) - 1
        for k, (w, b) in enumerate(zip(self.w, self.b)):
            y = acts[-1] @ w.T
            y += b
            if k != last:
                activate(y, self.activation)
            acts.append(y)
        return acts


def activate(y: np.ndarray, activation: str) -> None:
    """y <- relu(y) or tanh(y), in place."""
    if activation == "relu":
        np.maximum(y, 0, out=y)
    else:
        np.tanh(y, out=y)


def gaussian_log_prob(actions: np.ndarray, mean: np.ndarray, log_std: np.ndarray):
    """log N(a; mean, diag(exp(log_std))^2), summed over the action dimensions; also returns
    z = (a - mean) / std, from which its gradient follows."""
    z = (actions - mean) * np.exp(-log_std)
    log_prob = -0.5 * (z * z).sum(axis=1) - (log_std.sum()
                                            + 0.5 * math.log(2 * math.pi) * len(log_std))
    return log_prob, z


class ScaledInputs(FlattenExtractor):
    """SB3's flatten feature extractor followed by a fixed affine map, x -> (x - offset) * gain
    (float32, elementwise): the normalised observations of a protocol variant
    (:func:`swimbench.protocol.observation_scaling`). It has no parameters; ``offset`` and
    ``gain`` are saved with the policy (its ``policy_kwargs``), so a loaded policy scales its
    inputs as it was trained to.

    :param offset: (obs_dim,) numbers. :param gain: (obs_dim,) numbers.
    """

    def __init__(self, observation_space, offset, gain):
        super().__init__(observation_space)
        self.register_buffer("offset", torch.tensor(list(offset), dtype=torch.float32),
                             persistent=False)
        self.register_buffer("gain", torch.tensor(list(gain), dtype=torch.float32),
                             persistent=False)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return (super().forward(observations) - self.offset) * self.gain


class FastPolicy(ActorCriticPolicy):
    """SB3's MLP actor-critic policy whose parameters live in one flat tensor
    (:class:`FlatParameters`, ``self.flat``: the layout of a row of the population's (K, P)
    parameter array) with NumPy views of the two networks (``self.actor``, ``self.critic``:
    :class:`Mlp`), so that SB3's rollout step (:meth:`forward`) runs in NumPy. Everything else
    (``predict``, ``evaluate_actions``, ``predict_values``, saving) is SB3's own torch code on the
    same weights. ``self.optimizer`` is the policy's optimiser class over the flat tensor (its
    state is the Adam state a checkpoint saves). The networks' input is :meth:`inputs` of the
    observation: the observation itself in float32, or with the :class:`ScaledInputs` extractor
    its normalised form (``input_scaling``: (offset, gain) in float32, else ``None``).
    """

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        if not isinstance(self.features_extractor, FlattenExtractor):
            raise ValueError("FastPolicy expects SB3's default flatten feature extractor")
        self.input_scaling = None
        if isinstance(self.features_extractor, ScaledInputs):
            self.input_scaling = (self.features_extractor.offset.numpy(),
                                  self.features_extractor.gain.numpy())
        if self.activation_fn not in ACTIVATIONS or self.use_sde:
            raise ValueError("FastPolicy's hand-written networks are ReLU or tanh MLPs without "
                             "gSDE")
        activation = ACTIVATIONS[self.activation_fn]
        self.flat = FlatParameters(self)
        self.optimizer = self.optimizer_class([self.flat.param], lr=lr_schedule(1),
                                              **self.optimizer_kwargs)

        def linears(mlp, head):
            return [m for m in mlp if isinstance(m, nn.Linear)] + [head]

        self.actor = Mlp.of_linears(linears(self.mlp_extractor.policy_net, self.action_net),
                                    activation)
        self.critic = Mlp.of_linears(linears(self.mlp_extractor.value_net, self.value_net),
                                     activation)
        self.log_std_view = self.log_std.data.numpy()

    def inputs(self, obs: np.ndarray) -> np.ndarray:
        """The networks' input for observations (N, 4): float32, scaled by the
        :class:`ScaledInputs` extractor's (offset, gain) when the policy has one (the same
        float32 operations as its torch forward)."""
        x = obs.astype(np.float32, copy=False)
        if self.input_scaling is None:
            return x
        offset, gain = self.input_scaling
        return (x - offset) * gain

    def act(self, obs: np.ndarray, both: Mlp | None = None):
        """The rollout step in NumPy: (actions, values, log-probabilities), float32, for
        observations (N, 4); the Gaussian noise comes from torch's global generator, as in SB3.

        :param both: ``actor.beside(critic)``, if the caller made that snapshot of the current
            weights (one network call instead of two; equal to float32 rounding).
        """
        x = self.inputs(obs)
        if both is None:
            mean, values = self.actor.forward(x)[-1], self.critic.forward(x)[-1][:, 0]
        else:
            out = both.forward(x)[-1]
            mean, values = out[:, :-1], out[:, -1]
        log_std = self.log_std_view
        actions = mean + np.exp(log_std) * torch.randn(mean.shape).numpy()
        log_prob, _ = gaussian_log_prob(actions, mean, log_std)
        return actions, values, log_prob

    def value(self, obs: np.ndarray) -> np.ndarray:
        """V(s) for observations (N, 4), float32 (N,)."""
        return self.critic.forward(self.inputs(obs))[-1][:, 0]

    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        """SB3's interface to :meth:`act`: tensors (actions, values (N, 1), log-probabilities);
        the deterministic variant returns the mean action."""
        x = obs.numpy()
        if deterministic:
            actions = self.actor.forward(self.inputs(x))[-1]
            values = self.value(x)
            log_prob, _ = gaussian_log_prob(actions, actions, self.log_std_view)
        else:
            actions, values, log_prob = self.act(x)
        return (torch.from_numpy(actions), torch.from_numpy(values)[:, None],
                torch.from_numpy(log_prob))

    def predict_values(self, obs: torch.Tensor) -> torch.Tensor:
        """SB3's interface to :meth:`value`: shape (N, 1)."""
        return torch.from_numpy(self.value(obs.numpy()))[:, None]


class FastPPO(PPO):
    """SB3's :class:`~stable_baselines3.PPO` as the keeper of a PPO/BGPS agent's model: its
    settings, its :class:`FastPolicy`, the optimiser and its state, counters and last
    observations, and saving and loading (load saved models with ``FastPPO.load``). Training is
    :class:`swimbench.rl.population.PPOPopulation`'s (a single agent: a population of one, through
    :meth:`swimbench.rl.ppo.PPOAgent.learn`), which reads every setting from this model; value
    clipping and a target KL, which it does not implement, are refused here (``ValueError``).
    """

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("FastPPO supports neither clip_range_vf nor target_kl")
        if not isinstance(self.policy, FastPolicy):
            raise ValueError("FastPPO needs a FastPolicy")

    def learn(self, *args, **kwargs):
        """Refused: SB3's loop would train these weights with a second implementation of PPO.
        Train the agent with :meth:`swimbench.rl.ppo.PPOAgent.learn` (a population of one) or
        in a :class:`swimbench.rl.population.PPOPopulation`."""
        raise NotImplementedError("FastPPO does not train itself: use PPOAgent.learn or "
                                  "swimbench.rl.population.PPOPopulation")
