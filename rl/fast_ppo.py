"""FastPPO: Stable-Baselines3's PPO with the per-step and per-minibatch work done in NumPy.

On a 2-core machine the update, not the physics, bounds PPO's rate: per 2048 environment steps,
320 minibatch steps on two 64-unit networks, each about a hundred tiny tensor operations whose fixed
cost in torch dwarfs the arithmetic; then 1024 sequential policy steps. :class:`FastPPO` keeps
SB3's algorithm, learn loop, buffer, GAE, optimiser state, saving and policy class, and does the
per-step and per-minibatch work in NumPy on views of the same weights (:class:`FastPolicy`): the
rollout step (:meth:`FastPolicy.act`), the minibatch gradient written out by hand
(:func:`ppo_gradient`) instead of autograd, and Adam's step (:func:`adam_step`).
``tests/test_rl_ppo.py`` holds each to SB3's or torch's own code; the speed-up over stock SB3 is
measured by ``benchmarks/bench_ppo.py`` (threads only add overhead at this size, so the training
loop sets ``torch.set_num_threads(1)``).

Who edits this file: someone changing *how fast* PPO runs, never *what* it computes; the settings
and the agent are in :mod:`swimbench.rl.ppo`.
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
    """An MLP in NumPy (hidden Linear + ReLU or tanh layers, then a linear output layer), with
    the forward and the backward pass written out.

    :param weights: W_k, arrays (out, in); :param biases: b_k, arrays (out,).
    :param grad_weights: arrays the backward pass overwrites with dL/dW_k (and
        :param grad_biases: with dL/db_k); ``None`` for a forward-only network.
    :param activation: ``"relu"`` (Hu & Dear's networks) or ``"tanh"`` (SB3's default
        ``MlpPolicy``, which the RL Zoo's tuned PPO uses).
    """

    def __init__(self, weights, biases, grad_weights=None, grad_biases=None,
                 activation: str = "relu"):
        if activation not in ACTIVATIONS.values():
            raise ValueError(f"unknown activation {activation!r}")
        self.w, self.b = list(weights), list(biases)
        self.grad_w, self.grad_b = grad_weights, grad_biases
        self.activation = activation

    @classmethod
    def of_linears(cls, linears, activation: str = "relu") -> "Mlp":
        """Views of torch ``nn.Linear`` layers' weights and gradients (which must be views of a
        :class:`FlatParameters`, so that the gradients exist and stay in place)."""
        return cls([m.weight.data.numpy() for m in linears], [m.bias.data.numpy() for m in linears],
                   [m.weight.grad.numpy() for m in linears], [m.bias.grad.numpy() for m in linears],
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

    def backward(self, acts: list[np.ndarray], grad_y: np.ndarray) -> None:
        """Overwrite dL/dW_k and dL/db_k in the gradient buffers, given dL/dy (batch, out)."""
        g = grad_y
        for k in reversed(range(len(self.w))):
            np.matmul(g.T, acts[k], out=self.grad_w[k])
            np.add.reduce(g, axis=0, out=self.grad_b[k])
            if k:
                g = (g @ self.w[k]) * derivative(acts[k], self.activation)


def activate(y: np.ndarray, activation: str) -> None:
    """y <- relu(y) or tanh(y), in place."""
    if activation == "relu":
        np.maximum(y, 0, out=y)
    else:
        np.tanh(y, out=y)


def derivative(h: np.ndarray, activation: str) -> np.ndarray:
    """d act / d pre-activation, from the activation's output h: 1[h > 0] for ReLU (a boolean
    array), 1 - h^2 for tanh."""
    return h > 0 if activation == "relu" else 1 - h * h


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
    (:class:`FlatParameters`, ``self.flat``) with NumPy views of the two networks
    (``self.actor``, ``self.critic``: :class:`Mlp`), so that the rollout step (:meth:`forward`)
    and :class:`FastPPO`'s update run in NumPy. Everything else (``predict``,
    ``evaluate_actions``, ``predict_values``, saving) is SB3's own torch code on the same weights.
    ``self.optimizer`` is the policy's optimiser class over the flat tensor. The networks' input
    is :meth:`inputs` of the observation: the observation itself in float32, or with the
    :class:`ScaledInputs` extractor its normalised form (``input_scaling``: (offset, gain) in
    float32, else ``None``).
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
        self.log_std_grad_view = self.log_std.grad.numpy()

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


def ppo_gradient(policy: FastPolicy, obs, actions, old_log_prob, advantages, returns, *,
                 clip: float, vf_coef: float, ent_coef: float, losses: bool = True):
    """Write the gradient of SB3's PPO minibatch loss into ``policy.flat.grad``, by hand.

    With r = exp(log pi(a|s) - log pi_old(a|s)), A the (already normalised) advantages, R the
    returns and B the minibatch size, SB3's loss is

        L = -mean(min(A r, A clip(r, 1 - eps, 1 + eps))) + c_v mean((V(s) - R)^2) - c_e H,

    log pi(a|s) = -|z|^2 / 2 - sum(log sigma) - log(2 pi), z = (a - mu(s)) / sigma, and the
    entropy H = sum(log sigma) + const is the same for every state. Its gradient: dL/dr = -A / B
    where the unclipped term is the minimum (ties included: there clip(r) = r; autograd splits
    the tie in halves that add up to the same), 0 elsewhere; dL/dlog pi = r dL/dr;
    dlog pi/dmu = z / sigma; dlog pi/dlog sigma = z^2 - 1; dL/dV = 2 c_v (V - R) / B; then back
    through the two networks (:class:`Mlp`).

    :return: with ``losses``, the policy-gradient loss and the value loss (mean squared error),
        for logging; else ``None``.
    """
    batch = len(obs)
    log_std = policy.log_std_view
    actor, critic = policy.actor.forward(obs), policy.critic.forward(obs)
    log_prob, z = gaussian_log_prob(actions, actor[-1], log_std)
    ratio = np.exp(log_prob - old_log_prob)
    unclipped = advantages * ratio
    clipped = advantages * np.minimum(np.maximum(ratio, 1 - clip), 1 + clip)
    error = critic[-1][:, 0] - returns
    grad_log_prob = -(advantages / batch) * (unclipped <= clipped) * ratio
    policy.log_std_grad_view[:] = grad_log_prob @ (z * z - 1) - ent_coef
    policy.actor.backward(actor, grad_log_prob[:, None] * z * np.exp(-log_std))
    policy.critic.backward(critic, (2 * vf_coef / batch) * error[:, None])
    if losses:
        return float(-np.minimum(unclipped, clipped).mean()), float(np.dot(error, error) / batch)
    return None


def adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for torch's Adam over one (flat) parameter, done in NumPy.

    The update of torch's single-tensor Adam (no weight decay, AMSGrad or maximize), equal to
    float32 rounding (torch fuses some multiply-adds; ``tests/test_rl_ppo.py`` compares), on the
    optimiser's own state tensors, so ``optimizer.state_dict()`` saves and loads as torch's; a
    third of the cost of a call through ``torch.optim``:

        m <- m + (1 - b1) (g - m),  v <- b2 v + (1 - b2) g^2,
        p <- p - lr / (1 - b1^k) m / (sqrt(v) / sqrt(1 - b2^k) + eps).
    """
    (group,) = optimizer.param_groups
    (param,) = group["params"]
    if group["weight_decay"] or group["amsgrad"] or group["maximize"]:
        raise ValueError("adam_step implements plain Adam only")
    state = optimizer.state[param]
    if not state:  # torch's lazy initialisation
        state["step"] = torch.tensor(0.0)
        state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(param, memory_format=torch.preserve_format)
    state["step"] += 1
    step = float(state["step"])
    beta1, beta2 = group["betas"]
    grad, m, v = param.grad.numpy(), state["exp_avg"].numpy(), state["exp_avg_sq"].numpy()
    m += (1 - beta1) * (grad - m)
    v *= beta2
    v += (1 - beta2) * grad * grad
    denom = np.sqrt(v)
    denom /= math.sqrt(1 - beta2 ** step)
    denom += group["eps"]
    param.data.numpy()[:] += (-group["lr"] / (1 - beta1 ** step)) * m / denom


class FastPPO(PPO):
    """SB3's :class:`~stable_baselines3.PPO` with its rollout step and its update computed in NumPy.

    SB3's own: the ``learn`` loop, the rollout buffer and GAE, the policy class it extends
    (:class:`FastPolicy`), the optimiser and its state, saving and loading (load saved models with
    ``FastPPO.load``). Rewritten, each against SB3's version in ``tests/test_rl_ppo.py``:
    :meth:`collect_rollouts` (SB3's loop, with the policy step in NumPy) and :meth:`train` (SB3
    2.x ``PPO.train`` for the settings used here, with the loss's gradient derived by hand,
    :func:`ppo_gradient`, and Adam's step in NumPy, :func:`adam_step`). Value clipping and a
    target KL are not supported (``ValueError``). For networks this small each torch operation
    costs several times its NumPy equivalent in fixed overhead, and a minibatch step is about a
    hundred of them.
    """

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("FastPPO supports neither clip_range_vf nor target_kl")
        if not isinstance(self.policy, FastPolicy):
            raise ValueError("FastPPO needs a FastPolicy")

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` for a box action space without gSDE, with
        the policy step in NumPy (:meth:`FastPolicy.act`) and the buffer filled in place; the
        same buffer contents, counters and callbacks as SB3's loop, at a fraction of its
        per-step overhead. Time-limit truncations are bootstrapped with the value of the
        terminal observation (SB3 issue #633)."""
        policy = self.policy
        policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        low, high = self.action_space.low, self.action_space.high
        obs, starts = self._last_obs, self._last_episode_starts
        buf = rollout_buffer
        both = policy.actor.beside(policy.critic)  # the weights are fixed until train()
        for step in range(n_rollout_steps):
            actions, values, log_probs = policy.act(obs, both)
            new_obs, rewards, dones, infos = env.step(np.clip(actions, low, high))
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            for i in np.flatnonzero(dones) if dones.any() else ():
                if infos[i].get("terminal_observation") is not None \
                        and infos[i].get("TimeLimit.truncated", False):
                    terminal = infos[i]["terminal_observation"][None]
                    rewards[i] += self.gamma * policy.value(terminal)[0]
            buf.observations[step], buf.actions[step], buf.rewards[step] = obs, actions, rewards
            buf.episode_starts[step], buf.values[step] = starts, values
            buf.log_probs[step] = log_probs
            obs, starts = new_obs, dones
            self._last_obs, self._last_episode_starts = obs, starts
        buf.pos, buf.full = n_rollout_steps, True
        buf.compute_returns_and_advantage(last_values=torch.from_numpy(policy.value(obs)),
                                          dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def train(self) -> None:
        """One PPO update on the rollout buffer: ``n_epochs`` passes over it in shuffled
        minibatches; per minibatch the advantages are normalised, the gradient computed
        (:func:`ppo_gradient`), its norm clipped to ``max_grad_norm``, and Adam steps. The
        logged ``train/policy_gradient_loss`` and ``train/value_loss`` are means over the last
        epoch (SB3 averages all epochs; computing them costs a tenth of a minibatch step)."""
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip = self.clip_range(self._current_progress_remaining)
        buffer = self.rollout_buffer
        n = buffer.buffer_size * buffer.n_envs

        def rows(array):  # (steps, envs, ...) -> (steps * envs, ...) in SB3's order, float32
            return buffer.swap_and_flatten(array).astype(np.float32).reshape(n, *array.shape[2:])

        obs, actions = policy.inputs(rows(buffer.observations)), rows(buffer.actions)
        old_log_prob, advantages, returns = (rows(buffer.log_probs), rows(buffer.advantages),
                                             rows(buffer.returns))
        grad = policy.flat.grad
        losses = []
        for epoch in range(self.n_epochs):
            last = epoch == self.n_epochs - 1  # the logged losses are the last epoch's means
            order = np.random.permutation(n)  # as SB3's RolloutBuffer.get draws it
            for start in range(0, n, self.batch_size):
                idx = order[start:start + self.batch_size]
                adv = advantages[idx]
                if self.normalize_advantage and len(adv) > 1:  # (A - mean) / (sample std + 1e-8)
                    adv = adv - adv.mean()
                    adv /= math.sqrt(float(np.dot(adv, adv)) / (len(adv) - 1)) + 1e-8
                loss = ppo_gradient(policy, obs[idx], actions[idx], old_log_prob[idx], adv,
                                    returns[idx], clip=clip, vf_coef=self.vf_coef,
                                    ent_coef=self.ent_coef, losses=last)
                if last:
                    losses.append(loss)
                norm = math.sqrt(float(np.dot(grad, grad)))  # clip_grad_norm_(parameters, max)
                grad *= min(self.max_grad_norm / (norm + 1e-6), 1.0)
                adam_step(policy.optimizer)
            self._n_updates += 1
        pg_loss, value_loss = np.mean(losses, axis=0)
        self.logger.record("train/policy_gradient_loss", float(pg_loss))
        self.logger.record("train/value_loss", float(value_loss))
        self.logger.record("train/std", float(np.exp(policy.log_std_view).mean()))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip)
