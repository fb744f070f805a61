"""PPO's rollout and update, for K independent PPO/BGPS agents at once (K = 1: a single trial).

This is the one implementation of PPO's training in swimbench: a trial trained alone is a
population of one, as PureJaxRL's ``make_train`` treats a seed (``swimbench.rl.train``; the
agent's own :meth:`swimbench.rl.ppo.PPOAgent.learn` builds one too). Every agent is at one of the
two settings of :mod:`swimbench.rl.ppo` (all agents of a population at the same one, with the same
overrides): the paper's (2048 steps per update over its own two swimmers, 10 epochs of
minibatches of 64, Adam 3e-4, gamma 0.99, GAE lambda 0.95, clip 0.2, gradient-norm clip 0.5,
advantages normalised per minibatch, ReLU networks) or the RL Zoo's tuned one (4 swimmers x 1024
steps, minibatches of 256, Adam 6e-4, gamma 0.9999, GAE lambda 0.98, tanh networks, and SB3's
``VecNormalize`` of observations and rewards, per agent:
:class:`~swimbench.rl.normalize.BatchedRunningMeanStd`). Each setting is read from the agent's
SB3 model, so a trial's ``hyperparams`` overrides act here. The algorithm is SB3 2.x's
``OnPolicyAlgorithm.collect_rollouts`` and ``PPO.train`` for these settings (no value clipping,
no target KL, no gSDE), with the minibatch loss's gradient written out by hand
(:meth:`PPOPopulation._gradient`) and Adam's step in NumPy (:meth:`PPOPopulation._clip_and_step`);
``tests/test_rl_ppo.py`` holds the rollout and the update of a population of one to SB3's own
code, and the gradient to autograd's.

All K agents take every step in one NumPy call instead of K: one
:class:`~swimbench.vec_env.SwimmerVecEnv` of nK swimmers (n per agent), batched networks
(:class:`BatchedMlp`, matrices (K, out, in)), SB3's GAE on (steps, nK) arrays, the minibatch
gradient with an agent axis, and Adam on the (K, P) parameter array. Nothing mixes agents: each
has its own loss (not averaged over agents), its own gradient-norm clip over its own P
parameters, its own Adam state and its own random streams, a torch generator for the exploration
noise and a NumPy ``RandomState`` for the minibatch order, holding exactly the states that
torch's and NumPy's global generators hold in a single trial of the same seed. So agent i
computes the numbers of its trial alone (``tests/test_rl_population.py`` compares agents of a
population of three with populations of one). Small networks make a single agent pay a fixed
per-call cost a hundred times per minibatch; batching pays it once for all K agents.

Agents enter as :class:`swimbench.rl.ppo.PPOAgent` objects (new, or loaded from their
checkpoints) with their generators' states, and :meth:`PPOPopulation.sync` writes agent i's state
back into its ``PPOAgent``, whose own code then evaluates, checkpoints and saves it; so a
population's files are a single trial's files (:func:`swimbench.rl.train.train_population`).

Domain-randomised agents (a ``perturbation`` on their environments, one for the whole population)
keep their disturbances too: agent i's swimmers are block i of the population's environment,
which draws from agent i's own generator, in the state its single-agent environment holds (seeded
with its seed), exactly the draws of its single-agent run (:mod:`swimbench.vec_env`).

A population holds one protocol variant (:mod:`swimbench.variants`: its limits, link density and
penalty form are the environment's settings, its fixed input scaling, for the paper's settings
only, the networks') and one perturbation: agents that differ in either train apart.

Parameters are float32 (as SB3's), physics float64; Adam's bias corrections are computed in
float64 and rounded once.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from swimbench.rl.actions import UnitActions
from swimbench.rl.bgps import ResidualActions, TabulatedGait
from swimbench.rl.fast_ppo import ACTIVATIONS, activate
from swimbench.rl.normalize import BatchedRunningMeanStd
from swimbench.rl.population_kernels import compiled
from swimbench.vec_env import SwimmerVecEnv


class Rollout(NamedTuple):
    """One rollout of every agent, (steps, nK, ...) arrays as SB3's rollout buffer holds them:
    ``observations`` (the networks' observations, float64), ``actions`` (u before clipping),
    ``log_probs``, ``advantages``, ``returns`` (advantages + values), ``rewards`` (truncations
    bootstrapped; normalised with the Zoo's settings), ``values`` and ``episode_starts``, float32.
    """

    observations: np.ndarray
    actions: np.ndarray
    log_probs: np.ndarray
    advantages: np.ndarray
    returns: np.ndarray
    rewards: np.ndarray
    values: np.ndarray
    episode_starts: np.ndarray


class BatchedMlp:
    """K MLPs of one shape evaluated together (:class:`swimbench.rl.fast_ppo.Mlp` with an agent
    axis): hidden Linear + ReLU (or tanh) layers, then a linear output layer.

    :param weights: W_k, arrays (K, out, in); :param biases: b_k, arrays (K, out).
    :param grad_weights: arrays (same shapes) the backward pass overwrites with dL/dW_k (and
        :param grad_biases: with dL/db_k); ``None`` for a forward-only network.
    :param kernels: :func:`swimbench.rl.population_kernels.compiled`, for the elementwise passes
        in C (ReLU networks); ``None``: NumPy throughout (the same numbers).
    :param activation: ``"relu"`` or ``"tanh"``.
    """

    def __init__(self, weights, biases, grad_weights=None, grad_biases=None, kernels=None,
                 activation: str = "relu"):
        self.w, self.b = list(weights), list(biases)
        self.grad_w, self.grad_b = grad_weights, grad_biases
        self.activation = activation
        self.kernels = kernels if activation == "relu" else None  # the C passes are ReLU's

    def beside(self, other: "BatchedMlp") -> "BatchedMlp":
        """Per agent, one forward-only network computing both on the same input, outputs side by
        side (:meth:`swimbench.rl.fast_ppo.Mlp.beside`). A snapshot of the current weights."""
        weights = [np.concatenate([self.w[0], other.w[0]], axis=1)]
        for a, b in zip(self.w[1:], other.w[1:]):
            k, (ra, ca), (rb, cb) = len(a), a.shape[1:], b.shape[1:]
            block = np.zeros((k, ra + rb, ca + cb), a.dtype)
            block[:, :ra, :ca], block[:, ra:, ca:] = a, b
            weights.append(block)
        return BatchedMlp(weights, [np.concatenate([a, b], axis=1)
                                    for a, b in zip(self.b, other.b)], kernels=self.kernels,
                          activation=self.activation)

    def forward(self, x: np.ndarray, copy_transposed: bool = False) -> list[np.ndarray]:
        """Activations [x, h_1, ..., y] for inputs x (K, batch, in): h_k = act(h_{k-1} W_k^T +
        b_k), y linear.

        :param copy_transposed: multiply by a contiguous copy of W^T rather than the transposed
            view: the same numbers for minibatches of 64 (``tests/test_rl_population.py``), and
            OpenBLAS's kernel for the transposed case is several times slower at that size.
        """
        acts = [x]
        last = len(self.w) - 1
        c = self.kernels
        for k, (w, b) in enumerate(zip(self.w, self.b)):
            wt = w.transpose(0, 2, 1)
            y = np.matmul(acts[-1], np.ascontiguousarray(wt) if copy_transposed else wt)
            if c is not None and c.bias_relu is not None and b.strides[1] == b.itemsize:
                c.bias_relu(*y.shape, y.ctypes.data, b.ctypes.data, b.strides[0] // b.itemsize,
                            int(k != last))  # y += b; relu unless last
            else:
                y += b[:, None, :]
                if k != last:
                    activate(y, self.activation)
            acts.append(y)
        return acts

    def backward(self, acts: list[np.ndarray], grad_y: np.ndarray) -> None:
        """Overwrite dL/dW_k and dL/db_k, given dL/dy (K, batch, out)."""
        c = self.kernels
        if c is not None and c.relu_grad_sum is not None:
            return self._backward_fused(c, acts, grad_y)
        g = grad_y
        for k in reversed(range(len(self.w))):
            np.matmul(g.transpose(0, 2, 1), acts[k], out=self.grad_w[k])
            np.add.reduce(g, axis=1, out=self.grad_b[k])
            if k:
                g = np.matmul(g, self.w[k]) * derivative(acts[k], self.activation)

    def _backward_fused(self, c, acts, grad_y) -> None:
        """:meth:`backward` with each layer's ReLU mask and bias gradient in one C pass."""

        def mask_and_sum(g, act, grad_b):  # g *= act > 0 (unless act is None); grad_b = sum g
            if g.shape[2] == 1:  # NumPy sums a contiguous axis pairwise, not row after row
                if act is not None:
                    g *= act > 0
                np.add.reduce(g, axis=1, out=grad_b)
                return
            step = grad_b.strides[0] // grad_b.itemsize
            c.relu_grad_sum(*g.shape, g.ctypes.data, None if act is None else act.ctypes.data,
                            grad_b.ctypes.data, step)

        g = np.ascontiguousarray(grad_y)
        mask_and_sum(g, None, self.grad_b[-1])
        for k in reversed(range(len(self.w))):
            np.matmul(g.transpose(0, 2, 1), acts[k], out=self.grad_w[k])
            if k:
                g = np.matmul(g, self.w[k])
                mask_and_sum(g, acts[k], self.grad_b[k - 1])


def derivative(h: np.ndarray, activation: str) -> np.ndarray:
    """d act / d pre-activation, from the activation's output h: 1[h > 0] for ReLU (a boolean
    array), 1 - h^2 for tanh."""
    return h > 0 if activation == "relu" else 1 - h * h


def _gaussian_log_prob(actions, mean, log_std):
    """:func:`swimbench.rl.fast_ppo.gaussian_log_prob` per agent: actions, mean (K, B, d), log_std
    (K, d) -> (log-probabilities (K, B), z (K, B, d))."""
    z = (actions - mean) * np.exp(-log_std)[:, None, :]
    log_prob = -0.5 * (z * z).sum(axis=2) - (log_std.sum(axis=1)[:, None]
                                            + 0.5 * math.log(2 * math.pi) * log_std.shape[1])
    return log_prob, z


def _dots(x: np.ndarray) -> np.ndarray:
    """Row-wise x_k . x_k for x (K, n), float32 (K,), as ``np.dot`` computes each."""
    return np.matmul(x[:, None, :], x[:, :, None])[:, 0, 0]


class BatchedActions:
    """The agents' action maps applied together, equal to each agent's own map on its rows:
    :class:`~swimbench.rl.actions.UnitActions` (a = v_max u) or BGPS's
    :class:`~swimbench.rl.bgps.ResidualActions` around a :class:`~swimbench.rl.bgps.TabulatedGait`
    (a = clip(pi_base + r u, -v_max, v_max)); the baselines' tables are stacked, since all
    swimmers share the time t. Other maps, and times off the tables, fall back to the maps.

    :param maps: one action map per agent; :param per_agent: swimmers per agent.
    """

    def __init__(self, maps, per_agent: int):
        self.maps, self.per_agent = list(maps), per_agent
        self.tabulated = all(isinstance(m, UnitActions) or (
            isinstance(m, ResidualActions) and isinstance(m.baseline, TabulatedGait))
            for m in self.maps)
        if not self.tabulated:
            return
        bgps = [m for m in self.maps if isinstance(m, ResidualActions)]
        steps = len(bgps[0].baseline.table) if bgps else 0
        if any(len(m.baseline.table) != steps for m in bgps):
            self.tabulated = False
            return
        joints = bgps[0].baseline.table.shape[1] if bgps else 0
        if any(m.baseline.table.shape[1] != joints for m in bgps):
            self.tabulated = False
            return
        self.table = np.zeros((len(self.maps), steps, joints))
        scale, self.dt = [], bgps[0].baseline.policy.dt if bgps else 1.0
        self.high = np.full((len(self.maps), 1, 1), np.inf)
        for i, m in enumerate(self.maps):
            if isinstance(m, ResidualActions):
                self.table[i] = m.baseline.table
                scale.append(m.action_range)
                self.high[i] = m.v_max
                if m.baseline.policy.dt != self.dt:
                    self.tabulated = False
            else:
                scale.append(m.v_max)
        # r u and v_max u are float32 products, as NumPy computes a Python float times float32
        self.scale = np.array(scale, dtype=np.float32)[:, None, None]

    def __call__(self, obs: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Joint velocities (K * per_agent, 2), rad/s, for observations (K * per_agent, 4) and
        box actions u (K * per_agent, 2) (N links: N - 1 joints, N + 1 observations)."""
        k_agents = len(self.maps)
        base = None
        if self.tabulated and not self.table.shape[1]:
            base = 0.0  # PPO agents only
        elif self.tabulated:
            t = obs[:, -1]
            step = int(np.rint(t[0] / self.dt))
            if 0 <= step < self.table.shape[1] and np.all(t == t[0]):
                base = self.table[:, step][:, None, :]
        if base is not None:
            joints = u.shape[-1]
            u = np.clip(u.reshape(k_agents, self.per_agent, joints), -1.0, 1.0)
            return np.clip(base + self.scale * u, -self.high, self.high).reshape(-1, joints)
        rows = np.arange(len(obs)).reshape(k_agents, self.per_agent)
        return np.concatenate([m(obs[r], u[r]) for m, r in zip(self.maps, rows)])


class PPOPopulation:
    """K PPO/BGPS agents on one swimmer and task, trained together.

    :param agents: :class:`~swimbench.rl.ppo.PPOAgent` objects at one of the settings of
        :mod:`swimbench.rl.ppo` (all the same hyperparameters, overrides included, and the same
        number of swimmers), all at the same step count, each with its own swimmers' state (new
        agents: all fresh). Every setting a trial may override is read from the agents' model
        (``tests/test_rl_population.py`` checks that none is left out).
    :param rng_states: per agent, (torch generator state, NumPy ``RandomState`` state): what the
        global generators would hold in that agent's single-agent run at this point.
    :param use_kernels: do the elementwise passes in C (:mod:`swimbench.rl.population_kernels`)
        where a compiler is available, for two agents or more; ``False``, and a population of
        one: NumPy only (the same numbers; for one agent's small arrays the C calls' fixed cost
        outweighs what they save).

    Observations: ``last_obs`` (nK, 4) is what the networks see (normalised, with the Zoo's
    settings), ``last_raw`` what the swimmers report (the action maps' input).
    """

    @classmethod
    def from_agents(cls, agents: list, rng_states) -> "PPOPopulation":
        """The population of ``agents`` (what the training loop calls, for every population
        class alike); ``rng_states``: each agent's (torch, NumPy) global RNG state after its
        creation or restore."""
        return cls(agents, rng_states)

    def __init__(self, agents: list, rng_states, use_kernels: bool = True):
        self.agents = list(agents)
        models = [a.model for a in self.agents]
        m0 = models[0]
        venv0 = self.agents[0].env.venv
        settings0 = self.agents[0].hyperparameters()
        for a, m in zip(self.agents, models):
            venv = a.env.venv
            # hyperparameters() holds the networks' input scaling of a protocol variant, and
            # settings() the protocol the swimmers run (limits, penalty form, link density)
            if a.hyperparameters() != settings0 or m.num_timesteps != m0.num_timesteps or (
                    venv.settings(), venv.perturbation, venv.get_state()["steps"]) != (
                    venv0.settings(), venv0.perturbation, venv0.get_state()["steps"]):
                raise ValueError("a population needs agents of the same settings, swimmer, task, "
                                 "protocol (limits, penalty, network inputs), perturbation and "
                                 "step count")
        #: swimmers per agent
        self.per_agent = int(m0.n_envs)
        #: the networks' input of network observations (nK, 4) (raw, or VecNormalize's with the
        #: Zoo's settings): FastPolicy.inputs, the same for every agent; it applies a protocol
        #: variant's fixed scaling (paper settings only, never with VecNormalize: rl/ppo.py)
        self.inputs = m0.policy.inputs
        self.n_steps, self.n_epochs, self.batch_size = m0.n_steps, m0.n_epochs, m0.batch_size
        #: ``learn`` advances every agent in whole updates of this many steps
        self.step_granularity = self.n_steps * self.per_agent
        self.gamma, self.gae_lambda = float(m0.gamma), float(m0.gae_lambda)
        self.clip = float(m0.clip_range(1.0))
        self.vf_coef, self.ent_coef = float(m0.vf_coef), float(m0.ent_coef)
        self.max_grad_norm = float(m0.max_grad_norm)
        self.normalize_advantage = bool(m0.normalize_advantage)
        self.activation = ACTIVATIONS[m0.policy.activation_fn]
        group = m0.policy.optimizer.param_groups[0]
        self.lr, (self.beta1, self.beta2), self.eps = (float(m0.learning_rate), group["betas"],
                                                        group["eps"])
        k = len(models)
        self.env = self._env(k)
        for i, a in enumerate(self.agents):  # agent i's swimmers and disturbances: block i
            self.env.set_state(a.env.venv.get_state(), blocks=[i])
        self._layout(m0.policy)
        self.params = np.stack([m.policy.flat.data for m in models])
        self.grad = np.zeros_like(self.params)
        self._adam_buffer = np.zeros_like(self.params)
        self.exp_avg, self.exp_avg_sq = np.zeros_like(self.params), np.zeros_like(self.params)
        self.adam_steps = np.zeros(k)
        for i, m in enumerate(models):
            state = m.policy.optimizer.state.get(m.policy.flat.param)
            if state:
                self.adam_steps[i] = float(state["step"])
                self.exp_avg[i], self.exp_avg_sq[i] = state["exp_avg"], state["exp_avg_sq"]
        self.num_timesteps = np.array([m.num_timesteps for m in models], dtype=np.int64)
        self._normalizers_in()
        if m0._last_obs is None:  # new agents: reset on the first update, as SB3's learn() does
            self.last_raw = self.last_obs = self.last_starts = None
        else:
            self.last_raw = np.concatenate([a.env.last_obs for a in self.agents])
            self.last_obs = np.concatenate([m._last_obs for m in models])
            self.last_starts = np.concatenate([m._last_episode_starts for m in models])
        self.generators, self.orders = [], []
        for torch_state, numpy_state in rng_states:
            g = torch.Generator()
            g.set_state(torch_state)
            rs = np.random.RandomState()
            rs.set_state(numpy_state)
            self.generators.append(g)
            self.orders.append(rs)
        self.actions = BatchedActions([a.env.action_map for a in self.agents], self.per_agent)
        self.diverged = np.zeros(k, dtype=bool)
        self.kernels = compiled() if use_kernels and k > 1 else None
        self._views()

    def __len__(self) -> int:
        return len(self.agents)

    # -- observation and reward normalisation (SB3's VecNormalize, per agent) -----------------

    def _normalizers_in(self) -> None:
        """The agents' VecNormalize statistics, stacked (``normalize`` is ``None`` without)."""
        first = self.agents[0].normalizer
        self.normalize = None
        if first is None:
            return
        k = len(self)
        self.normalize = dict(gamma=float(first.gamma), epsilon=float(first.epsilon),
                              clip_obs=float(first.clip_obs), clip_reward=float(first.clip_reward),
                              norm_obs=bool(first.norm_obs), norm_reward=bool(first.norm_reward))
        if not (first.norm_obs and first.norm_reward):
            raise ValueError("the population normalises both observations and rewards, or neither")
        self.obs_rms = BatchedRunningMeanStd(k, first.obs_rms.mean.shape)
        self.ret_rms = BatchedRunningMeanStd(k, ())
        for i, agent in enumerate(self.agents):
            self.obs_rms.set(i, agent.normalizer.obs_rms)
            self.ret_rms.set(i, agent.normalizer.ret_rms)
        self.returns = np.concatenate([a.normalizer.returns for a in self.agents])

    def _by_agent(self, array: np.ndarray) -> np.ndarray:
        """(nK, ...) -> (K, n, ...), a view."""
        return array.reshape(len(self), self.per_agent, *array.shape[1:])

    def _normalize_obs(self, raw: np.ndarray, rows=None) -> np.ndarray:
        """VecNormalize.normalize_obs per agent (of ``rows``, one swimmer each, if given) for raw
        observations (nK, 4) (or (len(rows), 4)): float32; the raw ones without normalisation."""
        if self.normalize is None:
            return raw
        if rows is None:
            mean, var = self.obs_rms.mean[:, None], self.obs_rms.var[:, None]
            x = self._by_agent(raw)
        else:
            mean, var, x = self.obs_rms.mean[rows], self.obs_rms.var[rows], raw
        clip = self.normalize["clip_obs"]
        out = np.clip((x - mean) / np.sqrt(var + self.normalize["epsilon"]), -clip, clip)
        return out.astype(np.float32).reshape(raw.shape)

    def _reset_normalizers(self, raw: np.ndarray) -> np.ndarray:
        """VecNormalize.reset after the swimmers' reset: the network observations."""
        if self.normalize is None:
            return raw
        self.returns = np.zeros(len(raw))
        self.obs_rms.update(self._by_agent(raw))
        return self._normalize_obs(raw)

    def _normalize_step(self, raw: np.ndarray, rewards: np.ndarray, dones: np.ndarray):
        """VecNormalize.step_wait's training-mode work after a step: (network observations,
        normalised rewards float32); the discounted returns of finished episodes restart."""
        self.obs_rms.update(self._by_agent(raw))
        obs = self._normalize_obs(raw)
        self.returns = self.returns * self.normalize["gamma"] + rewards
        self.ret_rms.update(self._by_agent(self.returns))
        scale = np.sqrt(self.ret_rms.var + self.normalize["epsilon"])
        clip = self.normalize["clip_reward"]
        rewards = np.clip(self._by_agent(rewards) / scale[:, None], -clip, clip)
        self.returns[dones] = 0
        return obs, rewards.astype(np.float32).reshape(-1)

    def _env(self, k: int) -> SwimmerVecEnv:
        """The training swimmers of k agents, under the agents' protocol: one block of
        ``per_agent`` swimmers per agent, each with its own disturbance generator (its state is
        set from the agent's)."""
        venv0 = self.agents[0].env.venv
        return SwimmerVecEnv(self.per_agent * k, **venv0.settings(),
                             perturbation=venv0.perturbation, perturbation_seed=[0] * k)

    # -- parameter layout ---------------------------------------------------------------------

    def _layout(self, policy) -> None:
        """Offsets and shapes of each layer in FastPolicy's flat parameter vector."""
        base = policy.flat.data.ctypes.data
        itemsize = policy.flat.data.itemsize

        def place(view):
            return (view.ctypes.data - base) // itemsize, view.shape

        self._net_layout = {name: ([place(w) for w in net.w], [place(b) for b in net.b])
                            for name, net in (("actor", policy.actor), ("critic", policy.critic))}
        self._log_std_layout = place(policy.log_std_view)

    def _view(self, array, place):
        offset, shape = place
        n = int(np.prod(shape))
        return array[:, offset:offset + n].reshape(len(array), *shape)

    def _views(self) -> None:
        """BatchedMlp views of ``params`` and ``grad`` (rebuilt whenever the arrays change)."""
        nets = {}
        for name, (w_places, b_places) in self._net_layout.items():
            nets[name] = BatchedMlp([self._view(self.params, p) for p in w_places],
                                    [self._view(self.params, p) for p in b_places],
                                    [self._view(self.grad, p) for p in w_places],
                                    [self._view(self.grad, p) for p in b_places], self.kernels,
                                    self.activation)
        self.actor, self.critic = nets["actor"], nets["critic"]
        self.log_std = self._view(self.params, self._log_std_layout)
        self.log_std_grad = self._view(self.grad, self._log_std_layout)

    # -- one update of every agent ------------------------------------------------------------

    def learn(self, steps: int) -> None:
        """``steps`` more steps per agent, a multiple of ``step_granularity`` (whole updates)."""
        if steps % self.step_granularity:
            raise ValueError(f"PPO learns in whole updates of {self.step_granularity} steps")
        for _ in range(steps // self.step_granularity):
            self.learn_update()

    def learn_update(self) -> None:
        """One rollout of ``n_steps`` per swimmer (``step_granularity`` steps per agent) and one
        PPO update, for every agent; an agent whose actions or weights stop being finite is
        flagged in ``diverged`` (and acts 0 until the caller removes it)."""
        r = self._collect_rollout()
        self._train(r.observations, r.actions, r.log_probs, r.advantages, r.returns)
        self.diverged |= ~np.isfinite(self.params).all(axis=1)

    def _values(self, obs: np.ndarray, rowwise: bool = False) -> np.ndarray:
        """V(s) per swimmer, float32 (nK,), for network observations (nK, 4). ``rowwise``: one
        swimmer at a time, as SB3's loop values a terminal observation (a one-row product may
        round differently from a two-row one)."""
        x = self.inputs(obs).reshape(len(self), self.per_agent, -1)
        if rowwise:
            return np.stack([self.critic.forward(x[:, j:j + 1])[-1][:, 0, 0]
                             for j in range(self.per_agent)], axis=1).reshape(-1)
        return self.critic.forward(x)[-1][..., 0].reshape(-1)

    def _collect_rollout(self) -> "Rollout":
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` (a box action space, no gSDE) for every
        agent: ``n_steps`` steps of each swimmer, the action u = mean + std * noise clipped to
        [-1, 1] before the action map, time-limit truncations bootstrapped with gamma V(terminal
        observation) (SB3 issue #633); then SB3's GAE. The buffers are (steps, nK, ...), as
        SB3's rollout buffer holds them with nK environments."""
        k, t_steps, per = len(self), self.n_steps, self.per_agent
        n = per * k
        if self.last_obs is None:  # SB3's _setup_learn on the first learn()
            self.last_raw = self.env.reset()
            self.last_obs = self._reset_normalizers(self.last_raw)
            self.last_starts = np.ones(n, dtype=bool)
        obs_dim, joints = self.env.observation_space.shape[0], self.env.action_space.shape[0]
        obs_buf = np.zeros((t_steps, n, obs_dim))
        act_buf = np.zeros((t_steps, n, joints), np.float32)
        rew_buf, start_buf, val_buf, logp_buf = (np.zeros((t_steps, n), np.float32)
                                                 for _ in range(4))
        both = self.actor.beside(self.critic)
        std = np.exp(self.log_std)[:, None, :]
        obs, raw, starts = self.last_obs, self.last_raw, self.last_starts
        dones = starts
        noise = np.zeros((k, per, joints), np.float32)
        noise_rows = list(torch.from_numpy(noise))
        for step in range(t_steps):
            out = both.forward(self.inputs(obs).reshape(k, per, -1))[-1]
            mean, values = out[..., :-1], out[..., -1]
            for row, g in zip(noise_rows, self.generators):  # torch.randn((n, 2), generator=g)
                row.normal_(generator=g)
            actions = mean + std * noise
            log_prob, _ = _gaussian_log_prob(actions, mean, self.log_std)
            actions, values, log_prob = (actions.reshape(n, joints), values.reshape(n),
                                         log_prob.reshape(n))
            box = np.clip(actions, -1.0, 1.0).astype(np.float32)
            bad = ~np.isfinite(box).reshape(k, -1).all(axis=1)
            if bad.any():
                self.diverged |= bad
                box[np.repeat(bad, per)] = 0.0
            self.env.step_async(self.actions(raw, box))
            new_raw, rewards, dones, infos = self.env.step_wait()
            new_obs = new_raw
            if self.normalize is not None:
                new_obs, rewards = self._normalize_step(new_raw, rewards, dones)
            if dones.any():
                idx = np.flatnonzero(dones)
                truncated = [i for i in idx if infos[i].get("TimeLimit.truncated", False)
                             and infos[i].get("terminal_observation") is not None]
                if truncated:  # bootstrap the time limit with V(terminal observation)
                    terminal = np.array([infos[i].get("terminal_observation", new_raw[i])
                                         for i in range(n)])
                    rewards[truncated] += self.gamma * self._values(
                        self._normalize_obs(terminal), rowwise=True)[truncated]
            obs_buf[step], act_buf[step], rew_buf[step] = obs, actions, rewards
            start_buf[step], val_buf[step], logp_buf[step] = starts, values, log_prob
            obs, raw, starts = new_obs, new_raw, dones
        self.last_obs, self.last_raw, self.last_starts = obs, raw, starts
        self.num_timesteps += t_steps * per
        advantages = self._gae(rew_buf, start_buf, val_buf, self._values(obs), dones)
        return Rollout(obs_buf, act_buf, logp_buf, advantages, advantages + val_buf, rew_buf,
                       val_buf, start_buf)

    def _gae(self, rewards, episode_starts, values, last_values, dones):
        """SB3's RolloutBuffer.compute_returns_and_advantage on (steps, nK) float32 arrays."""
        advantages = np.zeros_like(rewards)
        last_gae_lam = 0
        for step in reversed(range(len(rewards))):
            if step == len(rewards) - 1:
                next_non_terminal = 1.0 - dones.astype(np.float32)
                next_values = last_values
            else:
                next_non_terminal = 1.0 - episode_starts[step + 1]
                next_values = values[step + 1]
            delta = rewards[step] + self.gamma * next_values * next_non_terminal - values[step]
            last_gae_lam = delta + self.gamma * self.gae_lambda * next_non_terminal * last_gae_lam
            advantages[step] = last_gae_lam
        return advantages

    def _train(self, obs, actions, old_log_prob, advantages, returns) -> None:
        """SB3's ``PPO.train`` for every agent, on the buffers of :meth:`_collect_rollout`
        ((steps, nK, ...) each): ``n_epochs`` passes over the agent's rows in its own shuffled
        minibatches (its ``RandomState``'s permutation, as SB3's ``RolloutBuffer.get`` draws
        it from NumPy's global one); per minibatch its advantages normalised (if
        ``normalize_advantage``), its gradient (:meth:`_gradient`), its gradient-norm clip and
        its Adam step (:meth:`_clip_and_step`)."""
        k, per = len(self), self.per_agent
        n = self.n_steps * per

        def rows(array):  # (steps, nK, ...) -> (K, steps * n, ...) in SB3's swap_and_flatten order
            a = array.astype(np.float32).reshape(self.n_steps, k, per, *array.shape[2:])
            return np.ascontiguousarray(np.moveaxis(a, 0, 2)).reshape(k, n, *array.shape[2:])

        data = [rows(a) for a in (obs, actions, old_log_prob, advantages, returns)]
        data[0] = self.inputs(data[0])  # the networks' inputs (FastPolicy.inputs)
        agent = np.arange(k)[:, None]
        for _ in range(self.n_epochs):
            order = np.stack([rs.permutation(n) for rs in self.orders])
            shuffled = [a[agent, order] for a in data]
            for start in range(0, n, self.batch_size):
                batch = [a[:, start:start + self.batch_size] for a in shuffled]
                self._gradient(*batch)
                self._clip_and_step()

    def _gradient(self, obs, actions, old_log_prob, adv, returns) -> None:
        """Write the gradient of each agent's SB3 PPO minibatch loss into ``grad``, by hand; the
        arguments are (K, B, ...) minibatches, the advantages normalised first per agent over
        its minibatch, (A - mean) / (sample std + 1e-8), when ``normalize_advantage`` and B > 1.

        With r = exp(log pi(a|s) - log pi_old(a|s)), A the advantages, R the returns and B the
        minibatch size, SB3's loss is

            L = -mean(min(A r, A clip(r, 1 - eps, 1 + eps))) + c_v mean((V(s) - R)^2) - c_e H,

        log pi(a|s) = -|z|^2 / 2 - sum(log sigma) - log(2 pi), z = (a - mu(s)) / sigma, and the
        entropy H = sum(log sigma) + const is the same for every state. Its gradient: dL/dr =
        -A / B where the unclipped term is the minimum (ties included: there clip(r) = r;
        autograd splits the tie in halves that add up to the same), 0 elsewhere; dL/dlog pi =
        r dL/dr; dlog pi/dmu = z / sigma; dlog pi/dlog sigma = z^2 - 1; dL/dV = 2 c_v (V - R) / B;
        then back through the two networks (:meth:`BatchedMlp.backward`). Autograd through SB3's
        own loss would cost about a hundred torch calls per minibatch, each dwarfing its
        arithmetic at this size; ``tests/test_rl_ppo.py`` holds this to autograd's gradient.
        """
        batch = obs.shape[1]
        if self.normalize_advantage and batch > 1:
            adv = adv - adv.mean(axis=1, keepdims=True)
            sq = _dots(adv).astype(np.float64)
            adv /= (np.sqrt(sq / (batch - 1)) + 1e-8).astype(np.float32)[:, None]
        log_std = self.log_std
        actor = self.actor.forward(obs, copy_transposed=True)
        critic = self.critic.forward(obs, copy_transposed=True)
        log_prob, z = _gaussian_log_prob(actions, actor[-1], log_std)
        ratio = np.exp(log_prob - old_log_prob)
        unclipped = adv * ratio
        clipped = adv * np.minimum(np.maximum(ratio, 1 - self.clip), 1 + self.clip)
        error = critic[-1][..., 0] - returns
        grad_log_prob = -(adv / batch) * (unclipped <= clipped) * ratio
        self.log_std_grad[:] = np.matmul(grad_log_prob[:, None, :], z * z - 1)[:, 0] - self.ent_coef
        self.actor.backward(actor, grad_log_prob[..., None] * z * np.exp(-log_std)[:, None, :])
        self.critic.backward(critic, (2 * self.vf_coef / batch) * error[..., None])

    def _clip_and_step(self) -> None:
        """``clip_grad_norm_`` over each agent's own parameters (g <- g min(1, c / (|g| +
        1e-6))), then torch's single-tensor Adam step per agent (no weight decay, AMSGrad or
        maximize), on the (K, P) arrays:

            m <- m + (1 - b1) (g - m),  v <- b2 v + (1 - b2) g^2,
            p <- p - lr / (1 - b1^t) m / (sqrt(v) / sqrt(1 - b2^t) + eps),

        the bias corrections 1 - beta^t in float64, rounded to float32 once; equal to torch's
        to float32 rounding (torch fuses some multiply-adds; ``tests/test_rl_ppo.py``
        compares). Fused into one pass by :mod:`~swimbench.rl.population_kernels` when a C
        compiler is available (the same float32 operations in the same order; ``tests/``
        compares it with the NumPy path below)."""
        norm = np.sqrt(_dots(self.grad).astype(np.float64))
        scale = np.minimum(self.max_grad_norm / (norm + 1e-6), 1.0).astype(np.float32)
        self.adam_steps += 1
        # Python's float power (np.power may differ in the last bit)
        steps = self.adam_steps.tolist()
        root = np.array([math.sqrt(1 - self.beta2 ** t) for t in steps], np.float32)
        step = np.array([-self.lr / (1 - self.beta1 ** t) for t in steps], np.float32)
        kernel = None if self.kernels is None else self.kernels.adam
        if kernel is not None:
            k, n = self.params.shape
            f32 = np.float32
            kernel(k, n, *(a.ctypes.data for a in (self.params, self.grad, self.exp_avg,
                                                    self.exp_avg_sq, scale, root, step)),
                   f32(1 - self.beta1), f32(self.beta2), f32(1 - self.beta2), f32(self.eps))
            return
        g, m, v, t = self.grad, self.exp_avg, self.exp_avg_sq, self._adam_buffer
        g *= scale[:, None]
        np.subtract(g, m, out=t)  # m <- m + (1 - b1) (g - m)
        t *= 1 - self.beta1
        m += t
        v *= self.beta2  # v <- b2 v + (1 - b2) g^2
        np.multiply(g, 1 - self.beta2, out=t)
        t *= g
        v += t
        denom = np.sqrt(v, out=g)  # the gradient is spent: its buffer holds the denominator
        denom /= root[:, None]
        denom += self.eps
        np.multiply(m, step[:, None], out=t)
        t /= denom
        self.params += t

    def evaluate(self, rows) -> list[dict]:
        """One deterministic evaluation episode for each agent of ``rows``, all in one
        :class:`~swimbench.vec_env.SwimmerVecEnv`: the mean action (of the observation
        normalised with the agent's current statistics, if it normalises), clipped to [-1, 1]
        and sent through the agent's action map, as :class:`~swimbench.rl.actions.PhysicalPolicy`
        plays it. Each result is what :func:`swimbench.evaluation.run_episode` returns for the
        agent (the same numbers; ``tests/test_rl_population.py``), without the ``record``
        arrays."""
        rows = list(rows)
        actor = BatchedMlp([w[rows] for w in self.actor.w], [b[rows] for b in self.actor.b],
                           kernels=self.kernels, activation=self.activation)
        action_map = BatchedActions([self.agents[i].env.action_map for i in rows], per_agent=1)
        env = SwimmerVecEnv(len(rows), **self.env.settings())
        obs = env.reset()
        total, distance, penalty = (np.zeros(len(rows)) for _ in range(3))
        for _ in range(env.max_steps):
            seen = self._normalize_obs(obs, rows)
            mean = actor.forward(self.inputs(seen)[:, None, :])[-1][:, 0]
            env.step_async(np.asarray(action_map(obs, np.clip(mean, -1.0, 1.0)), dtype=float))
            obs, rewards, _, _ = env.step_wait()
            total += rewards
            distance += env.last_displacement_m
            penalty += env.last_penalty
        return [{"return": float(total[i]), "distance_m": float(distance[i]),
                 "penalty": float(penalty[i]), "steps": env.max_steps} for i in range(len(rows))]

    # -- agents in and out --------------------------------------------------------------------

    def sync(self, i: int, full: bool = True):
        """Write agent i's weights and observation statistics (what an evaluation needs) and, if
        ``full``, its Adam state, counters, reward statistics, last observations and swimmers'
        state (what a checkpoint holds) into its ``PPOAgent``, and return it."""
        agent = self.agents[i]
        model = agent.model
        model.policy.flat.data[:] = self.params[i]
        model.num_timesteps = int(self.num_timesteps[i])
        normalizer = agent.normalizer
        if normalizer is not None:
            normalizer.obs_rms = self.obs_rms.get(i)
        if not full or self.last_obs is None:  # (not reset yet: nothing else has changed)
            return agent
        optimizer = model.policy.optimizer
        param = model.policy.flat.param
        if self.adam_steps[i]:
            optimizer.state[param] = {
                "step": torch.tensor(float(self.adam_steps[i])),
                "exp_avg": torch.from_numpy(self.exp_avg[i].copy()),
                "exp_avg_sq": torch.from_numpy(self.exp_avg_sq[i].copy())}
        per = self.per_agent
        minibatches = -(-self.n_steps * per // self.batch_size)  # a last one may be short
        model._n_updates = int(self.adam_steps[i]) // minibatches  # epochs, as SB3 counts
        rows = slice(per * i, per * (i + 1))
        model._last_obs = self.last_obs[rows].copy()
        model._last_episode_starts = self.last_starts[rows].copy()
        agent.env.venv.set_state(self.env.get_state(blocks=[i]))
        agent.env.last_obs = self.last_raw[rows].copy()
        if normalizer is not None:
            normalizer.ret_rms = self.ret_rms.get(i)
            normalizer.returns = self.returns[rows].copy()
            normalizer.old_obs = self.last_raw[rows].copy()
        return agent

    def rng_state(self, i: int):
        """Agent i's (torch generator state, NumPy RandomState state)."""
        return self.generators[i].get_state(), self.orders[i].get_state()

    def keep(self, indices) -> None:
        """Continue with the agents ``indices`` only (in that order)."""
        indices = list(indices)
        per = self.per_agent
        rows = np.array([per * i + j for i in indices for j in range(per)], dtype=int)
        state = self.env.get_state(blocks=indices)
        self.env = self._env(len(indices))
        self.env.set_state(state)
        self.last_obs, self.last_starts = self.last_obs[rows], self.last_starts[rows]
        self.last_raw = self.last_raw[rows]
        for name in ("params", "grad", "_adam_buffer", "exp_avg", "exp_avg_sq", "adam_steps",
                     "num_timesteps", "diverged"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[indices]))
        if self.normalize is not None:
            self.obs_rms.select(indices)
            self.ret_rms.select(indices)
            self.returns = self.returns[rows]
        self.agents = [self.agents[i] for i in indices]
        self.generators = [self.generators[i] for i in indices]
        self.orders = [self.orders[i] for i in indices]
        self.actions = BatchedActions([a.env.action_map for a in self.agents], per)
        self._views()
