"""Phase-DDPG: DDPG with phase-parametric actor and critic, in one file.

(One file on purpose, past the project's usual length: as in CleanRL, the whole algorithm -- the
arguments, the spline, the layers, the buffer, the update and the checkpoints -- reads in one
sitting, with no library to lean on. The collection and the update are written once, for K agents
trained together with a leading agent axis on every weight; a single run is a population of one.)

Sharma & Kitani, "Phase-Parametric Policies for Reinforcement Learning in Cyclic Environments",
AAAI 2018. Every layer of the actor and of the critic holds 4 sets of weights and biases; the layer
used at phase phi = (t mod T) / T is their cyclic cubic Catmull-Rom blend, as in phase-functioned
neural networks (Holden, Komura & Saito, SIGGRAPH 2017). Everything else is DDPG (Lillicrap et al.
2016) as CleanRL writes it (``ddpg_continuous_action.py``): a deterministic tanh actor, a Q critic,
target networks tracked by Polyak averaging, Gaussian exploration noise, uniform replay, and a
delayed actor update. Two choices are this benchmark's, both for speed on 2 CPU cores and both
documented where they are made: one gradient step per 8 swimmer-steps (``update_every``), and
minibatches drawn as groups of transitions that share a phase (``phase_groups``,
:class:`ReplayBuffer`), so that each group blends its weights once.

Conventions for the swimmer (``docs/design.md``):

- Observation (alpha1, alpha2, theta, t): rad, rad, rad, s. The phase comes from t with period
  T = 2 pi s, the BFG baseline's period. The networks also see the observation itself, with t
  multiplied by ``t_scale`` (1/40 s^-1 by default) so that every input is O(1).
- The actor outputs a normalised action in [-1, 1]^2; the environment receives it times
  v_max = ``env.action_space.high`` (1.2 rad/s). The replay buffer and the critic use the
  normalised action.
- Episodes end only by truncation (1000 steps), so the critic bootstraps through every episode end
  (the stored ``terminated`` flag is always 0 for this environment; it is kept for generality).
- Step counts are swimmer-steps: one vector step of N swimmers counts N.

Read top to bottom: hyperparameters, the spline, the phase-functioned layer, actor and critic,
replay buffer, the learner (one agent's state and files), then the training: collection and
update for K agents at once (:class:`PhaseDDPGPopulation`).
"""

from __future__ import annotations

import dataclasses
import copy
import io
import math
import random
import time
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from swimbench.checks import is_int
from swimbench.evaluation import run_episode
from swimbench.io import atomic_write_bytes
from swimbench.protocol import DT, EPISODE_STEPS
from swimbench.vec_env import SwimmerVecEnv

N_SETS = 4  #: weight sets per layer: the knots of the cyclic spline sit at phi = 0, 1/4, 1/2, 3/4
CHECKPOINT_FORMAT = "swimbench.phase_ddpg.checkpoint/1"
POLICY_FORMAT = "swimbench.phase_ddpg.policy/1"
_IDENTITY = torch.eye(N_SETS)


@dataclass(frozen=True)
class PhaseDDPGArgs:
    """Hyperparameters; names and defaults follow CleanRL's DDPG unless stated."""

    hidden_sizes: tuple[int, ...] = (64, 64)
    """hidden layer widths of actor and critic (ReLU), as for PPO in this benchmark"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target smoothing coefficient: target <- (1 - tau) target + tau online"""
    batch_size: int = 256
    """transitions per gradient step, each uniformly distributed over the buffer"""
    phase_groups: int = 8
    """the minibatch comes as this many groups of batch_size / phase_groups transitions that share
    an episode step, hence a phase and one blended weight set per layer (see ReplayBuffer), for
    speed (``docs/learning.md``); each transition is still uniform over the buffer
    (phase_groups = batch_size is DDPG's i.i.d. sampling)"""
    buffer_size: int = 1_000_000
    """replay capacity in transitions, rounded down to whole episodes of all n_envs swimmers;
    FIFO: the oldest episode round is overwritten first"""
    learning_starts: int = 25_000
    """swimmer-steps of uniform random actions before the first gradient step (25 episodes)"""
    exploration_noise: float = 0.1
    """std of the Gaussian action noise as a fraction of v_max (0.1 -> 0.12 rad/s), then clipped"""
    policy_lr: float = 3e-4
    """Adam learning rate of the actor"""
    q_lr: float = 3e-4
    """Adam learning rate of the critic"""
    policy_frequency: int = 2
    """the actor and the targets are updated once every this many critic updates (as CleanRL)"""
    update_every: int = 8
    """swimmer-steps per gradient step: an update-to-data ratio of 1/8 instead of DDPG's 1, for
    speed: the updates dominate the run time (``docs/learning.md``)"""
    n_envs: int = 40
    """swimmers stepped together (the caller builds the vector env with this width): acting is
    cheap beside the updates (5 gradient steps per vector step), and 40 divides the 25 000-step
    evaluation interval, the 2.5 M budget and the 10^6 buffer (25 episode rounds) exactly"""
    period: float = 2 * math.pi
    """phase period T in s: phi = (t mod T) / T; 2 pi s is the BFG baseline's period"""
    t_scale: float = 1 / 40
    """the networks see t * t_scale (1/s) in place of t, so every input is O(1)"""

    def __post_init__(self):
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        counts = {"batch_size": 1, "phase_groups": 1, "buffer_size": 1, "policy_frequency": 1,
                  "update_every": 1, "n_envs": 1, "learning_starts": 0}
        for name, low in counts.items():
            self._require(name, f"an integer >= {low}", lambda v: is_int(v) and v >= low)
        self._require("hidden_sizes", "positive integers",
                      lambda v: v and all(is_int(h) and h >= 1 for h in v))
        self._require("batch_size", "a multiple of phase_groups",
                      lambda v: v % self.phase_groups == 0)
        finite = ("gamma", "tau", "exploration_noise", "policy_lr", "q_lr", "period", "t_scale")
        for name in finite:
            self._require(name, "a finite number >= 0",
                          lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0)
        self._require("gamma", "at most 1", lambda v: v <= 1)
        self._require("tau", "in (0, 1]", lambda v: 0 < v <= 1)
        for name in ("policy_lr", "q_lr", "period", "t_scale"):
            self._require(name, "positive", lambda v: v > 0)

    def _require(self, name: str, what: str, ok) -> None:
        value = getattr(self, name)
        if not ok(value):
            raise ValueError(f"{name} must be {what}, got {value!r}")


# ---------------------------------------------------------------------------------------------
# The cyclic Catmull-Rom spline over the 4 weight sets
# ---------------------------------------------------------------------------------------------

#: the settings by the registry's ``settings_key``: the paper's reading (the phase period BFG's,
#: 2 pi s) and the same learner given no period (its phase clock runs once per episode)
SETTINGS = {"bfg-period": PhaseDDPGArgs(),
            "episode": PhaseDDPGArgs(period=DT * EPISODE_STEPS)}


def catmull_rom(sets: torch.Tensor, phase: torch.Tensor) -> torch.Tensor:
    """The cyclic cubic Catmull-Rom blend of 4 sets at each phase (Holden et al. 2017, eq. 2).

    With p = 4 phi, k1 = floor(p) mod 4, w = p - floor(p) and k0, k2, k3 = k1 - 1, k1 + 1, k1 + 2
    (mod 4):

        W(phi) = W_k1 + w (W_k2/2 - W_k0/2) + w^2 (W_k0 - 5/2 W_k1 + 2 W_k2 - 1/2 W_k3)
                      + w^3 (3/2 W_k1 - 3/2 W_k2 + 1/2 W_k3 - 1/2 W_k0)

    so W(k/4) = W_k exactly, W has period 1 in phi and is C1 (the tangent at knot k is
    (W_{k+1} - W_{k-1}) / 2 per quarter period).

    :param sets: tensor (4, ...): the 4 sets, set k at phi = k/4.
    :param phase: tensor (B,) of phases; any real number (taken mod 1).
    :return: tensor (B, ...): the blend at each phase. The blend is linear in ``sets``, so
        ``catmull_rom(torch.eye(4), phase)`` gives, per sample, the coefficient of each set.
    """
    p = N_SETS * phase
    floor = torch.floor(p)
    k1 = floor.long() % N_SETS
    w = (p - floor).reshape(-1, *([1] * (sets.dim() - 1))).to(sets.dtype)
    w2, w3 = w * w, w * w * w
    W0, W1, W2, W3 = (sets[(k1 + shift) % N_SETS] for shift in (-1, 0, 1, 2))
    return (W1 + w * (W2 / 2 - W0 / 2) + w2 * (W0 - 5 / 2 * W1 + 2 * W2 - 1 / 2 * W3)
            + w3 * (3 / 2 * W1 - 3 / 2 * W2 + 1 / 2 * W3 - 1 / 2 * W0))


def phase_coefficients(t: torch.Tensor, period: float) -> torch.Tensor:
    """Blend coefficients (B, 4) of the 4 weight sets at times ``t`` (B,), s.

    phi = (t mod T) / T; row b holds the weight of set k in W(phi_b) (see :func:`catmull_rom`).
    """
    phase = torch.remainder(t, period) / period
    return catmull_rom(_IDENTITY.to(t.dtype), phase)


# ---------------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------------

# The forward passes as functions of the weight sets, so that one definition serves a single
# network (sets (4, in + 1, out), inputs (G, m, in)) and a population of K networks stacked on a
# leading agent axis (sets (K, 4, in + 1, out), inputs (K, G, m, in); PhaseDDPGPopulation).

def phase_linear(sets: torch.Tensor, x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
    """y = x W(phi) + b(phi) for phase groups (see :class:`PhaseLinear`).

    :param sets: (..., 4, in + 1, out): set k's weight in ``[..., k, :in, :]``, its bias in
        ``[..., k, in, :]``. :param x: (..., G, m, in): group g's m rows share phase phi_g.
    :param coeffs: (..., G, 4) blend coefficients (:func:`phase_coefficients`).
    :return: (..., G, m, out).
    """
    blended = (coeffs @ sets.flatten(-2)).unflatten(-1, sets.shape[-2:])  # (..., G, in + 1, out)
    return torch.matmul(F.pad(x, (0, 1), value=1.0), blended)  # [x, 1] [W; b] = x W + b


def phase_mlp(layers: list[torch.Tensor], x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
    """:func:`phase_linear` layers (a list of sets) with ReLU between them (none after the last)."""
    for i, sets in enumerate(layers):
        x = phase_linear(sets, x, coeffs)
        if i < len(layers) - 1:
            x = F.relu(x)
    return x


def actor_output(layers: list[torch.Tensor], x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
    """mu(s, phi) = tanh(phase MLP): inputs (..., G, m, obs_dim) -> (..., G, m, act_dim)."""
    return torch.tanh(phase_mlp(layers, x, coeffs))


def critic_value(layers: list[torch.Tensor], x: torch.Tensor, action: torch.Tensor,
                 coeffs: torch.Tensor) -> torch.Tensor:
    """Q(s, a, phi): inputs (..., G, m, obs_dim), actions (..., G, m, act_dim) -> (..., G, m)."""
    return phase_mlp(layers, torch.cat([x, action], -1), coeffs).squeeze(-1)

class PhaseLinear(nn.Module):
    """A linear layer whose weight and bias are the Catmull-Rom blend of 4 sets at the phase:
    y = x W(phi) + b(phi).

    Inputs come in phase groups: ``x`` is (G, m, in), the m rows of group g share the phase phi_g,
    and ``coeffs`` (G, 4) are the groups' blend coefficients from :func:`phase_coefficients`.
    Because the blend is linear in the sets, W(phi_g) = sum_k coeffs_gk W_k is one (G, 4) x
    (4, in out) matmul for all groups, and the layer is then one batched matmul: no loop over
    samples. Groups of one row (m = 1) give a different phase per sample; larger groups share the
    blended weights among their rows, so the cost falls from 4 times a plain layer's per row
    toward a plain layer's.

    The one parameter ``sets`` (4, in + 1, out) holds set k's weight in ``sets[k, :in]`` and its
    bias in ``sets[k, in]`` (so one matmul blends both). Each set is initialised as ``nn.Linear``
    initialises its weight and bias (uniform in +-1/sqrt(in)), independently.

    :param in_features: input width. :param out_features: output width.
    :param generator: torch generator for the initial weights.
    """

    def __init__(self, in_features: int, out_features: int, generator: torch.Generator):
        super().__init__()
        bound = 1 / math.sqrt(in_features)
        self.in_features, self.out_features = in_features, out_features
        self.sets = nn.Parameter(torch.empty(N_SETS, in_features + 1, out_features)
                                 .uniform_(-bound, bound, generator=generator))

    @property
    def weight(self) -> torch.Tensor:
        """The 4 weight sets, (4, in, out)."""
        return self.sets[:, :-1]

    @property
    def bias(self) -> torch.Tensor:
        """The 4 bias sets, (4, out)."""
        return self.sets[:, -1]

    def forward(self, x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
        """:param x: (G, m, in). :param coeffs: (G, 4). :return: (G, m, out)."""
        return phase_linear(self.sets, x, coeffs)


class PhaseMLP(nn.Module):
    """PhaseLinear layers with ReLU between them (none after the last)."""

    def __init__(self, sizes: tuple[int, ...], generator: torch.Generator):
        super().__init__()
        self.layers = nn.ModuleList(PhaseLinear(a, b, generator) for a, b in zip(sizes, sizes[1:]))

    def forward(self, x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
        return phase_mlp([layer.sets for layer in self.layers], x, coeffs)


class Actor(nn.Module):
    """mu(s, phi): inputs (G, m, obs_dim), coeffs (G, 4) -> normalised action in [-1, 1]
    (G, m, act_dim), through tanh."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], generator):
        super().__init__()
        self.net = PhaseMLP((obs_dim, *hidden, act_dim), generator)

    def forward(self, x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
        return actor_output([layer.sets for layer in self.net.layers], x, coeffs)


class Critic(nn.Module):
    """Q(s, a, phi): inputs (G, m, obs_dim), normalised action (G, m, act_dim), coeffs (G, 4)
    -> Q (G, m)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], generator):
        super().__init__()
        self.net = PhaseMLP((obs_dim + act_dim, *hidden, 1), generator)

    def forward(self, x: torch.Tensor, action: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
        return critic_value([layer.sets for layer in self.net.layers], x, action, coeffs)


def input_scale(args: PhaseDDPGArgs, obs_dim: int = 4) -> torch.Tensor:
    """The factors (obs_dim,) that turn an observation into network inputs: t (the last entry)
    times ``t_scale``, the rest as they are (4 for three links: alpha1, alpha2, theta, t; N + 1
    for N links)."""
    return torch.tensor([1.0] * (obs_dim - 1) + [args.t_scale])


def network_inputs(obs: torch.Tensor, args: PhaseDDPGArgs) -> tuple[torch.Tensor, torch.Tensor]:
    """Observations (G, m, 4) (alpha1, alpha2, theta, t; float32; the rows of a group share t;
    (G, m, N + 1) for N links) -> network inputs of the same shape and the groups' phase
    coefficients (G, 4)."""
    return (obs * input_scale(args, obs.shape[-1]),
            phase_coefficients(obs[:, 0, -1], args.period))


def group_by_phase(obs) -> torch.Tensor:
    """(N, 4) observations -> float32 (G, m, 4) phase groups: one group of N when all rows share t
    (a vector env's swimmers always do), else N groups of one. The phase is computed from the
    float32 t (the last column, whatever the link count), as in training, so acting and training
    see the same numbers."""
    obs = torch.as_tensor(obs, dtype=torch.float32)
    return obs[None] if bool((obs[:, -1] == obs[0, -1]).all()) else obs[:, None]


class PhaseDDPGPolicy:
    """The trained actor alone: ``predict(obs)`` -> (physical action in rad/s, None).

    :param actor: an :class:`Actor`. :param v_max: (act_dim,) physical action bound, rad/s.
    :param args: the hyperparameters (for the phase period and the input scaling).
    """

    def __init__(self, actor: Actor, v_max, args: PhaseDDPGArgs):
        self.actor, self.args = actor, args
        self.v_max = np.asarray(v_max, dtype=float)
        self._scale = input_scale(args, actor.net.layers[0].in_features)

    def normalised_action(self, obs: np.ndarray, coeffs: torch.Tensor | None = None) -> np.ndarray:
        """(N, 4) observations -> (N, act_dim) actor outputs in [-1, 1], float64.

        :param coeffs: optional (4,) phase coefficients shared by all rows, when the caller has
            them already (the learner's table); otherwise computed from each row's t.
        """
        with torch.inference_mode():
            if coeffs is None:
                inputs = network_inputs(group_by_phase(obs), self.args)
            else:
                inputs = torch.as_tensor(obs, dtype=torch.float32)[None] * self._scale, coeffs[None]
            action = self.actor(*inputs)
        return action.reshape(len(obs), -1).double().numpy()

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        """SB3-style: the actor's action for ``obs`` (4,) or (N, 4), in rad/s, shape (2,) or (N, 2)
        (an N-link swimmer's actor: observations of N + 1, actions of N - 1).

        DDPG's policy is deterministic; as in SB3's DDPG/TD3, ``deterministic`` is accepted and the
        action never carries exploration noise.
        """
        obs = np.asarray(obs, dtype=float)
        width = self.actor.net.layers[0].in_features
        if obs.ndim not in (1, 2) or obs.shape[-1] != width or obs.size == 0:
            raise ValueError(f"observation must have shape ({width},) or (N, {width}), got "
                             f"{obs.shape}")
        action = self.normalised_action(obs.reshape(-1, width)) * self.v_max
        return (action[0] if obs.ndim == 1 else action), None

    def __call__(self, obs) -> np.ndarray:
        """obs -> action in rad/s (the plain-callable policy convention of swimbench.evaluation)."""
        return self.predict(obs)[0]

    def save(self, path) -> None:
        """The actor with the hyperparameters and v_max, written atomically
        (:meth:`PhaseDDPG.load_policy` reads it)."""
        data = {"format": POLICY_FORMAT, "args": asdict(self.args), "v_max": self.v_max.tolist(),
                "obs_dim": self.actor.net.layers[0].in_features,
                "actor": self.actor.state_dict()}
        atomic_write_bytes(path, _to_bytes(data))


# ---------------------------------------------------------------------------------------------
# Replay buffer
# ---------------------------------------------------------------------------------------------

class ReplayBuffer:
    """Transitions (obs, action, reward, next_obs, terminated) in one preallocated float32 numpy
    array, stored by episode step so that a minibatch can be drawn in phase groups.

    The swimmers of the vector env move in step, and every episode lasts L steps. Slot
    (round r, step k, swimmer e) holds swimmer e's transition at step k of an episode; there are
    R = buffer_size // (L n) rounds, so the capacity is R L n transitions (exactly 10^6, R = 25,
    for the defaults L = 1000, n = 40). FIFO: each step k keeps its R most recent writes, i.e. the
    buffer holds the last R episodes of every swimmer.

    :meth:`sample` draws ``groups`` steps k with probability proportional to the transitions
    stored at k, then ``per_group`` transitions uniformly with replacement among those at k. Each
    transition is thus uniformly distributed over the whole buffer, as in DDPG; ``per_group = 1``
    is DDPG's i.i.d. uniform sampling exactly. Actions are the normalised ones in [-1, 1];
    ``next_obs`` is the true next observation (the terminal one at an episode end).

    :param buffer_size: requested capacity in transitions (at least L n).
    :param episode_steps: L. :param num_envs: n. :param obs_dim: observation width.
    :param act_dim: action width.
    :param agents: ``None`` for one agent's buffer; an integer K for K agents' buffers in one
        array ``data`` (K, R L n, width) that fill in step (a :class:`PhaseDDPGPopulation`):
        :meth:`add` then takes fields with leading dimensions (K, n), and each agent draws its
        own rows with :meth:`sample_rows`.
    """

    def __init__(self, buffer_size: int, episode_steps: int, num_envs: int, obs_dim: int,
                 act_dim: int, agents: int | None = None):
        self.steps, self.n = int(episode_steps), int(num_envs)
        self._lead = () if agents is None else (int(agents),)
        self.rounds = buffer_size // (self.steps * self.n)
        if self.rounds < 1:
            raise ValueError(f"buffer_size {buffer_size} must hold at least one episode of every "
                             f"swimmer ({self.steps} x {self.n} = {self.steps * self.n})")
        self.widths = {"obs": obs_dim, "action": act_dim, "reward": 1, "next_obs": obs_dim,
                       "terminated": 1}
        ends = np.cumsum(list(self.widths.values()))
        self.columns = {name: slice(end - w, end)
                        for (name, w), end in zip(self.widths.items(), ends)}
        self.data = np.zeros((*self._lead, self.rounds * self.steps * self.n, ends[-1]),
                             np.float32)
        self.writes = np.zeros(self.steps, np.int64)  # vector steps written at each step k so far
        self._update_counts()

    def _update_counts(self) -> None:
        self.filled = np.minimum(self.writes, self.rounds)  # rounds 0 .. filled[k] - 1 hold step k
        self.cumulative = np.cumsum(self.filled)

    @property
    def size(self) -> int:
        """Transitions stored."""
        return int(self.cumulative[-1]) * self.n

    def add(self, k: int, **fields) -> None:
        """Store the n swimmers' transitions at episode step ``k``: keyword arrays ``obs``,
        ``action``, ``reward``, ``next_obs``, ``terminated`` with leading dimension n
        (K, n for K agents)."""
        start = ((self.writes[k] % self.rounds) * self.steps + k) * self.n
        rows = self.data[..., start:start + self.n, :]
        for name, columns in self.columns.items():
            rows[..., columns] = np.reshape(fields[name], (*self._lead, self.n, -1))
        self.writes[k] += 1
        self._update_counts()

    def sample(self, groups: int, per_group: int, rng: np.random.Generator):
        """The groups' steps k (groups,) and a dict of float32 tensors (groups, per_group, width)
        (width 1 squeezed away for reward and terminated)."""
        k, idx = self.sample_rows(groups, per_group, rng)
        batch = torch.from_numpy(self.data[idx]).view(groups, per_group, -1)
        parts = batch.split(list(self.widths.values()), -1)
        return k, {name: part.squeeze(-1) if part.shape[-1] == 1 else part
                   for name, part in zip(self.widths, parts)}

    def sample_rows(self, groups: int, per_group: int, rng: np.random.Generator):
        """The draw behind :meth:`sample`: the groups' steps k (groups,) and the row numbers
        (groups * per_group,) into ``data`` (into one agent's ``data[i]`` for K agents)."""
        k = np.searchsorted(self.cumulative, rng.integers(0, self.cumulative[-1], groups),
                            side="right")
        rows_k = np.repeat(k, per_group)
        j = rng.integers(0, self.filled[rows_k] * self.n)  # (round, swimmer) = divmod(j, n)
        return k, ((j // self.n) * self.steps + rows_k) * self.n + j % self.n

    def state_dict(self) -> dict:
        """The filled rounds only, as a tensor, plus the write counts."""
        rows = int(self.filled.max()) * self.steps * self.n
        return {"writes": torch.from_numpy(self.writes.copy()),
                "data": torch.from_numpy(self.data[..., :rows, :].copy())}

    def load_state_dict(self, saved: dict) -> None:
        self.writes[...] = saved["writes"].numpy()
        self.data[..., :saved["data"].shape[-2], :] = saved["data"].numpy()
        self._update_counts()


# ---------------------------------------------------------------------------------------------
# The learner: one agent's state and files
# ---------------------------------------------------------------------------------------------

class PhaseDDPG:
    """One phase-DDPG agent on a :class:`swimbench.vec_env.SwimmerVecEnv` of ``args.n_envs``
    swimmers: its networks and targets, Adam states, replay buffer, random stream, counters and
    swimmers, its policy, and its checkpoint and policy files. It is what the training loop keeps
    per trial; :meth:`learn` trains it as a population of one (:class:`PhaseDDPGPopulation`, the
    one implementation of the collection and the update below), so a trial trained alone and
    one trained among others compute the same numbers the same way.

    What training does (each agent of a population alike): before ``learning_starts``
    swimmer-steps the actions are uniform in [-1, 1]; after, they are the actor's plus Gaussian
    noise of std ``exploration_noise`` (normalised units), clipped to [-1, 1], every swimmer with
    its own noise. Once ``learning_starts`` swimmer-steps have been collected, one gradient step
    per ``update_every`` swimmer-steps (the count depends only on ``num_timesteps``, so it does
    not depend on how the run is split into ``learn`` calls). A gradient step is the critic's TD
    regression on r + gamma (1 - terminated) Q'(s', mu'(s')); every ``policy_frequency``-th step
    also moves the actor up Q(s, mu(s)) and the targets toward the online networks by ``tau``.
    The swimmers move in step, so the phase coefficients of each episode step are computed once,
    on its first visit, and looked up afterwards (``_phase``, for acting and for the minibatch
    groups).

    :param env: a SwimmerVecEnv of ``args.n_envs`` swimmers. :param args: hyperparameters.
    :param seed: seeds the network initialisation (a private torch generator) and the numpy
        generator behind noise, random actions and sampling.

    Attributes: ``num_timesteps`` (swimmer-steps so far), ``n_updates`` (gradient steps so far),
    ``losses`` (latest critic and actor loss), ``time_s`` (wall seconds spent acting, stepping the
    env, storing and updating), ``policy`` (a :class:`PhaseDDPGPolicy` sharing the live actor).
    """

    def __init__(self, env, args: PhaseDDPGArgs = PhaseDDPGArgs(), seed: int = 0):
        if env.num_envs != args.n_envs:
            raise ValueError(f"the env has {env.num_envs} swimmers, not n_envs = {args.n_envs}")
        self.env, self.args, self.seed = env, args, int(seed)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.v_max = np.asarray(env.action_space.high, dtype=float)
        gen = torch.Generator().manual_seed(self.seed)
        self.actor = Actor(obs_dim, act_dim, args.hidden_sizes, gen)
        self.critic = Critic(obs_dim, act_dim, args.hidden_sizes, gen)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        for p in (*self.target_actor.parameters(), *self.target_critic.parameters()):
            p.requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=args.policy_lr,
                                                fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=args.q_lr,
                                                 fused=True)
        self.buffer = ReplayBuffer(args.buffer_size, env.max_steps, env.num_envs, obs_dim, act_dim)
        self.rng = np.random.default_rng(self.seed)
        self.policy = PhaseDDPGPolicy(self.actor, self.v_max, args)
        self.num_timesteps, self.n_updates = 0, 0
        self._losses = [torch.tensor(math.nan), torch.tensor(math.nan)]  # critic, actor
        self.time_s = {"act": 0.0, "env": 0.0, "store": 0.0, "update": 0.0}
        # phase coefficients of obs and next_obs at each episode step, filled on the first visit
        self._phase = torch.full((env.max_steps, 2, N_SETS), math.nan)
        self._obs = env.reset()

    @property
    def step_granularity(self) -> int:
        """``learn`` advances in whole vector steps of ``num_envs`` swimmer-steps."""
        return self.env.num_envs

    def learn(self, steps: int) -> None:
        """Collect and train for ``steps`` more swimmer-steps, continuing the current episodes, as
        a population of one: ceil(steps / num_envs) vector steps, so ``num_timesteps`` grows by a
        multiple of ``num_envs`` (exactly ``steps`` when it divides)."""
        if not is_int(steps) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        population = PhaseDDPGPopulation.from_agents([self])
        population.learn(int(steps))
        population.sync(0)
        for part, seconds in population.time_s.items():
            self.time_s[part] += seconds

    @property
    def losses(self) -> dict[str, float]:
        """The latest critic (TD mean squared error) and actor (-mean Q) losses; NaN before any."""
        return {"critic": float(self._losses[0]), "actor": float(self._losses[1])}

    # -- acting ----------------------------------------------------------------------------

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        """The current actor's action in rad/s; see :meth:`PhaseDDPGPolicy.predict`."""
        return self.policy.predict(obs, state, episode_start, deterministic)

    def hyperparameters(self) -> dict:
        """The arguments this agent runs with (recorded in metrics.json)."""
        return asdict(self.args)

    # -- files -----------------------------------------------------------------------------

    def save_checkpoint(self, path) -> None:
        """Everything :meth:`load_checkpoint` needs to continue bit for bit, written atomically:
        networks, targets, optimisers, the filled replay buffer, the numpy, torch and Python RNG
        states, the counters, the vector env's state and the last observation."""
        env_state = {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v
                     for k, v in self.env.get_state().items()}
        nets = ("actor", "critic", "target_actor", "target_critic", "actor_optimizer",
                "critic_optimizer")
        data = {
            "format": CHECKPOINT_FORMAT, "args": asdict(self.args), "seed": self.seed,
            "env": {"num_envs": self.env.num_envs, "fluid": self.env.swimmer.fluid,
                    "task": self.env.task, "state": env_state},
            **{name: getattr(self, name).state_dict() for name in nets},
            "buffer": self.buffer.state_dict(),
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                    "python": random.getstate()},
            "num_timesteps": self.num_timesteps, "n_updates": self.n_updates,
            "losses": torch.stack(self._losses), "time_s": dict(self.time_s),
            "last_obs": torch.from_numpy(np.array(self._obs)), "phase_table": self._phase,
        }
        atomic_write_bytes(path, _to_bytes(data))

    @classmethod
    def load_checkpoint(cls, path, env) -> "PhaseDDPG":
        """Rebuild the learner saved by :meth:`save_checkpoint` on ``env`` (a fresh SwimmerVecEnv
        of the same width, swimmer and task), restoring the env's state and the global torch and
        Python RNG states as well.

        :raises ValueError: if the file is not a phase-DDPG checkpoint or ``env`` does not match.
        """
        data = _load(path, CHECKPOINT_FORMAT)
        _check_env(path, data["env"], env)
        self = cls(env, PhaseDDPGArgs(**data["args"]), seed=data["seed"])
        for name in ("actor", "critic", "target_actor", "target_critic", "actor_optimizer",
                     "critic_optimizer"):
            getattr(self, name).load_state_dict(data[name])
        self.buffer.load_state_dict(data["buffer"])
        self.rng.bit_generator.state = data["rng"]["numpy"]
        torch.set_rng_state(data["rng"]["torch"])
        random.setstate(data["rng"]["python"])
        self.num_timesteps, self.n_updates = int(data["num_timesteps"]), int(data["n_updates"])
        self._losses, self.time_s = list(data["losses"]), dict(data["time_s"])
        env.set_state({k: v.numpy() if isinstance(v, torch.Tensor) else v
                       for k, v in data["env"]["state"].items()})
        self._obs = data["last_obs"].numpy()
        self._phase = data["phase_table"]
        return self

    def save_policy(self, path) -> None:
        """The actor alone, with the hyperparameters and v_max, written atomically."""
        self.policy.save(path)

    # -- the learner interface the registry's records name (swimbench.rl.agent.Learner) -------

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None) -> "PhaseDDPG":
        """A new learner on ``env`` (its width is ``n_envs``), with ``hyperparams`` replacing
        :class:`PhaseDDPGArgs` fields; phase-DDPG outputs rad/s itself, so it has no action
        map."""
        base = SETTINGS[method.settings_key] if method.settings_key else PhaseDDPGArgs()
        args = dataclasses.replace(base, n_envs=env.num_envs, **(hyperparams or {}))
        return cls(env, args, seed=seed)

    @classmethod
    def restore(cls, path, env, action_map, method) -> "PhaseDDPG":
        return cls.load_checkpoint(path, env)

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        return n_envs

    @classmethod
    def replay(cls, path, action_map, method) -> PhaseDDPGPolicy:
        return cls.load_policy(path)

    @classmethod
    def load_policy(cls, path) -> PhaseDDPGPolicy:
        """The :class:`PhaseDDPGPolicy` saved by :meth:`save_policy`.

        :raises ValueError: if the file is not a phase-DDPG policy.
        """
        data = _load(path, POLICY_FORMAT)
        args = PhaseDDPGArgs(**data["args"])
        actor = Actor(data["obs_dim"], len(data["v_max"]), args.hidden_sizes, torch.Generator())
        actor.load_state_dict(data["actor"])
        return PhaseDDPGPolicy(actor, data["v_max"], args)



# ---------------------------------------------------------------------------------------------
# Training: the collection and the update, for K agents at once (K = 1 for a single run)
# ---------------------------------------------------------------------------------------------

POPULATION_CHECKPOINT_FORMAT = "swimbench.phase_ddpg.population_checkpoint/1"
_NETS = ("actor", "critic", "target_actor", "target_critic")


class PhaseDDPGPopulation:
    """K phase-DDPG agents trained together on one :class:`swimbench.vec_env.SwimmerVecEnv` of
    K * n swimmers: the collection and the update of every phase-DDPG run (K = 1 for a single
    one, :meth:`PhaseDDPG.learn`; what they do: :class:`PhaseDDPG`).

    Each agent is exactly a :class:`PhaseDDPG` with the same :class:`PhaseDDPGArgs` and its own
    seed: its own networks and targets (initialised from its own torch generator, as PhaseDDPG
    does), Adam state, numpy random stream (random actions, exploration noise, minibatch draws),
    replay buffer and ``n_envs`` swimmers (with a perturbation, drawing their disturbances from
    their own generator: block i of the env). What is shared is only the work: every weight
    carries a leading agent axis (sets (K, 4, in + 1, out)), so acting, the critic and actor
    updates, Adam and the target updates are one batched computation for all K agents, through
    the forward functions above (:func:`phase_mlp` and friends) and torch autograd. The losses are
    summed over agents (each agent's loss is its own mean over its minibatch), so each agent's
    gradient is its own; Adam is elementwise and all agents step together, so each agent's Adam
    step is its own too. Torch with autograd rather than NumPy with a hand-written backward: the
    update is dominated by small batched matmuls ((32, in + 1) x (in + 1, out) per phase group)
    that both run at the same speed, and autograd keeps the update written as its losses.

    Layout: agent i owns swimmers i n .. (i + 1) n - 1 (n = ``args.n_envs``). Step counts are per
    agent: ``num_timesteps`` is each agent's swimmer-steps (the same for all), and
    ``learn(steps)`` advances every agent by ``steps``.

    Divergence: after every loss is computed, a non-finite loss of agent i marks it diverged
    (``messages[i]`` says so) before any step is taken with it. From then on its weights,
    targets and Adam state stay as they were (its gradient and Adam moments are zeroed, its
    targets are left out of the Polyak update), its swimmers receive zero actions, and the other
    agents continue exactly as they would have.

    :param env: the vector env; ``env.num_envs`` must be K * ``args.n_envs``.
    :param args: the hyperparameters, shared by all agents: one :class:`PhaseDDPGArgs` or a list of
        K equal ones (a population batches identical computations; agents differ by seed).
    :param seeds: K seeds; agent i is ``PhaseDDPG(env_i, args, seed=seeds[i])``.

    Attributes: ``num_timesteps`` (K,) (swimmer-steps of each agent so far; the agents move in
    step, so all equal), ``step_granularity`` (n: ``learn`` advances in multiples of it),
    ``n_updates`` (gradient steps per agent), ``diverged`` (K,) bool and ``messages`` (K strings,
    ``None`` for a healthy agent), ``time_s`` (wall seconds acting, stepping the env, storing and
    updating, for all agents together).

    A training loop that keeps one :class:`PhaseDDPG` per trial (for its evaluations, its
    checkpoints and its final files) builds the population with :meth:`from_agents`, writes an
    agent's state back with :meth:`sync` when it needs the trial's learner, and drops finished or
    diverged agents with :meth:`keep`, as :class:`swimbench.rl.population.PPOPopulation` does for
    PPO.
    """

    def __init__(self, env, args: PhaseDDPGArgs | Sequence[PhaseDDPGArgs], seeds: Sequence[int]):
        self.seeds = [int(s) for s in seeds]
        self.k = k = len(self.seeds)
        if k < 1:
            raise ValueError("a population needs at least one seed")
        if isinstance(args, PhaseDDPGArgs):
            args = [args] * k
        if len(args) != k:
            raise ValueError(f"{len(args)} args for {k} seeds")
        for i, other in enumerate(args):
            if other != args[0]:
                differ = [f for f, v in asdict(other).items() if asdict(args[0])[f] != v]
                raise ValueError(f"agent {i}'s hyperparameters differ from agent 0's in "
                                 f"{', '.join(differ)}; a population shares them")
        self.args = args = args[0]
        self.n = n = args.n_envs
        if env.num_envs != k * n:
            raise ValueError(f"the env has {env.num_envs} swimmers; {k} agents x n_envs={n} "
                             f"need {k * n}")
        self.env = env
        self.step_granularity = n
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.v_max = np.asarray(env.action_space.high, dtype=float)
        actors, critics = [], []
        for seed in self.seeds:  # as PhaseDDPG.__init__: actor then critic from one generator
            gen = torch.Generator().manual_seed(seed)
            actors.append(Actor(obs_dim, act_dim, args.hidden_sizes, gen))
            critics.append(Critic(obs_dim, act_dim, args.hidden_sizes, gen))
        self.actor = _stack(actors, grad=True)  # per layer: sets (K, 4, in + 1, out)
        self.critic = _stack(critics, grad=True)
        self.target_actor = [p.detach().clone() for p in self.actor]
        self.target_critic = [p.detach().clone() for p in self.critic]
        self.actor_optimizer = torch.optim.Adam(self.actor, lr=args.policy_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic, lr=args.q_lr, fused=True)
        self.buffer = ReplayBuffer(args.buffer_size, env.max_steps, n, obs_dim, act_dim, agents=k)
        self.rngs = [np.random.default_rng(seed) for seed in self.seeds]
        self._steps, self.n_updates = 0, 0  # per agent
        self._losses = torch.full((2, k), math.nan)  # critic, actor
        self.messages: list[str | None] = [None] * k
        self._live = torch.ones(k, dtype=torch.bool)
        self._healthy = True  # bool(self._live.all()), kept with it: the per-step test is this
        self.time_s = {"act": 0.0, "env": 0.0, "store": 0.0, "update": 0.0}
        self._scale = input_scale(args, obs_dim)
        self._phase = torch.full((env.max_steps, 2, N_SETS), math.nan)  # see PhaseDDPG
        self._agents = np.arange(k)[:, None]
        self._obs = env.reset()
        self.agents: list[PhaseDDPG | None] = [None] * k  # the trials' learners (see sync)

    @classmethod
    def from_agents(cls, agents: Sequence[PhaseDDPG], rng_states=None) -> "PhaseDDPGPopulation":
        """A population that continues K single agents exactly where each stands (new, or
        loaded from its checkpoint): their weights, targets, Adam states, replay buffers, random
        streams, counters and swimmers (with their disturbances' generators). They must share the
        hyperparameters, swimmer, task, protocol and perturbation, and stand at the same step
        (their swimmers share the time t). The population keeps them as ``agents``, for
        :meth:`sync`.

        :raises ValueError: naming the first agent that does not fit.
        """
        first = agents[0] if agents else None
        if first is None:
            raise ValueError("a population needs at least one agent")
        fit = {"args": lambda a: a.args, "num_timesteps": lambda a: a.num_timesteps,
               "swimmer": lambda a: a.env.swimmer.fluid, "task": lambda a: a.env.task,
               "num_envs": lambda a: a.env.num_envs, "protocol": lambda a: a.env.settings(),
               "perturbation": lambda a: a.env.perturbation}
        for i, agent in enumerate(agents):
            for what, get in fit.items():
                if get(agent) != get(first):
                    raise ValueError(f"agent {i} has {what} {get(agent)!r}, agent 0 "
                                     f"{get(first)!r}; a population's agents share it")
        if first.env.num_envs != first.args.n_envs:
            raise ValueError(f"the agents step {first.env.num_envs} swimmers, not n_envs = "
                             f"{first.args.n_envs}")
        n, k = first.args.n_envs, len(agents)
        env = SwimmerVecEnv(k * n, **first.env.settings(), perturbation=first.env.perturbation,
                            perturbation_seed=[0] * k)  # each block's generator is set below
        self = cls(env, first.args, [agent.seed for agent in agents])
        with torch.no_grad():
            for name in _NETS:
                for j, sets in enumerate(getattr(self, name)):
                    sets.copy_(torch.stack([getattr(a, name).net.layers[j].sets for a in agents]))
        for opt_name, net in (("actor_optimizer", "actor"), ("critic_optimizer", "critic")):
            for j, sets in enumerate(getattr(self, net)):
                states = [getattr(a, opt_name).state.get(getattr(a, net).net.layers[j].sets)
                          for a in agents]
                if states[0] is not None:  # equal steps, so all have stepped the same number
                    getattr(self, opt_name).state[sets] = {
                        "step": states[0]["step"].clone(),
                        **{key: torch.stack([s[key] for s in states])
                           for key in ("exp_avg", "exp_avg_sq")}}
        for i, agent in enumerate(agents):
            self.buffer.data[i] = agent.buffer.data
            self.rngs[i].bit_generator.state = agent.rng.bit_generator.state
            self._losses[:, i] = torch.stack(agent._losses)
        self.buffer.writes[...] = first.buffer.writes
        self.buffer._update_counts()
        self._steps, self.n_updates = first.num_timesteps, first.n_updates
        for i, agent in enumerate(agents):  # agent i's swimmers and disturbances: block i
            self.env.set_state(agent.env.get_state(), blocks=[i])
        self._obs = np.concatenate([agent._obs for agent in agents])
        self._phase = first._phase.clone()
        self.agents = list(agents)
        return self

    def sync(self, i: int, full: bool = True) -> PhaseDDPG:
        """Write agent i's state into its single-agent :class:`PhaseDDPG` (made on the first
        call if the population was not built :meth:`from_agents`) and return it: the networks
        and counters (enough to evaluate or save its policy), and with ``full`` also the Adam
        state, replay buffer, random stream, swimmers and last observation (what
        ``PhaseDDPG.save_checkpoint`` saves, so the trial resumes alone or in a population)."""
        agent = self.agents[i]
        if agent is None:
            env = SwimmerVecEnv(self.n, **self.env.settings())
            agent = self.agents[i] = PhaseDDPG(env, self.args, seed=self.seeds[i])
        with torch.no_grad():
            for name in _NETS:
                for layer, sets in zip(getattr(agent, name).net.layers, getattr(self, name)):
                    layer.sets.copy_(sets[i])
        agent.num_timesteps, agent.n_updates = self._steps, self.n_updates
        agent._losses = list(self._losses[:, i].clone())
        if not full:
            return agent
        for opt_name, net in (("actor_optimizer", "actor"), ("critic_optimizer", "critic")):
            for layer, sets in zip(getattr(agent, net).net.layers, getattr(self, net)):
                state = getattr(self, opt_name).state.get(sets)
                if state:
                    getattr(agent, opt_name).state[layer.sets] = {
                        "step": state["step"].clone(),
                        **{key: state[key][i].clone() for key in ("exp_avg", "exp_avg_sq")}}
        agent.buffer.data[...] = self.buffer.data[i]
        agent.buffer.writes[...] = self.buffer.writes
        agent.buffer._update_counts()
        agent.rng.bit_generator.state = self.rngs[i].bit_generator.state
        rows = slice(i * self.n, (i + 1) * self.n)
        agent.env.set_state(self._env_state([i]))
        agent._obs = self._obs[rows].copy()
        agent._phase = self._phase.clone()
        return agent

    def _env_state(self, agents: Sequence[int]) -> dict:
        """The swimmers' state of ``agents`` (indices, in order), as an env of their swimmers
        alone takes it: their blocks of the env (:meth:`from_agents` gives every agent its own
        block), or their rows of an unperturbed env of one block."""
        if self.env.blocks == self.k:
            return self.env.get_state(blocks=agents)
        if self.env.perturbation.active:
            raise ValueError("a perturbed population needs one disturbance generator per agent "
                             "(build it with from_agents)")
        state = self.env.get_state()
        rows = np.concatenate([np.arange(i * self.n, (i + 1) * self.n) for i in agents])
        return {"state": state["state"][rows], "steps": state["steps"]}

    def rng_state(self, i: int):
        """(torch, NumPy legacy) global RNG states, for a trial's checkpoint RNG file, as
        ``PPOPopulation.rng_state`` gives them. Phase-DDPG draws nothing from the global
        generators while learning (agent i's draws come from ``rngs[i]``, which :meth:`sync`
        puts into its checkpoint), so every agent gets the process's current states."""
        return torch.get_rng_state(), np.random.get_state()

    def keep(self, indices: Sequence[int]) -> None:
        """Continue with the agents ``indices`` only (in that order), e.g. without the finished
        or diverged ones; each kept agent continues exactly as it would have."""
        idx = [int(i) for i in indices]
        if not idx:
            raise ValueError("keep at least one agent")
        select = torch.tensor(idx)
        rows = np.concatenate([np.arange(i * self.n, (i + 1) * self.n) for i in idx])
        state = self._env_state(idx)
        self.env = SwimmerVecEnv(len(rows), **self.env.settings(),
                                 perturbation=self.env.perturbation,
                                 perturbation_seed=[0] * len(idx))
        self.env.set_state(state)
        self._obs = self._obs[rows]
        for opt_name, net, grad in (("actor_optimizer", "actor", True),
                                    ("critic_optimizer", "critic", True),
                                    (None, "target_actor", False), (None, "target_critic", False)):
            old = getattr(self, net)
            new = [sets.detach()[select].clone().requires_grad_(grad) for sets in old]
            setattr(self, net, new)
            if opt_name is None:
                continue
            optimizer = getattr(self, opt_name)
            replacement = torch.optim.Adam(new, **{key: optimizer.defaults[key]
                                                   for key in ("lr", "fused")})
            for before, after in zip(old, new):
                if before in optimizer.state:
                    saved = optimizer.state[before]
                    replacement.state[after] = {
                        "step": saved["step"].clone(),
                        **{key: saved[key][select].clone() for key in ("exp_avg", "exp_avg_sq")}}
            setattr(self, opt_name, replacement)
        old = self.buffer
        self.buffer = ReplayBuffer(self.args.buffer_size, old.steps, old.n, self.obs_dim,
                                   self.act_dim, agents=len(idx))
        for j, i in enumerate(idx):
            self.buffer.data[j] = old.data[i]
        self.buffer.writes[...] = old.writes
        self.buffer._update_counts()
        self.seeds = [self.seeds[i] for i in idx]
        self.rngs = [self.rngs[i] for i in idx]
        self.agents = [self.agents[i] for i in idx]
        self.messages = [self.messages[i] for i in idx]
        self._live, self._losses = self._live[select], self._losses[:, select]
        self._healthy = bool(self._live.all())
        self.k = len(idx)
        self._agents = np.arange(self.k)[:, None]

    def __len__(self) -> int:
        return self.k

    @property
    def num_timesteps(self) -> np.ndarray:
        """(K,) int64: each agent's swimmer-steps so far (all equal)."""
        return np.full(self.k, self._steps, dtype=np.int64)

    @property
    def diverged(self) -> np.ndarray:
        """(K,) bool: agent i has stopped (``messages[i]`` says why)."""
        return ~self._live.numpy()

    def hyperparameters(self) -> dict:
        """The arguments every agent runs with (recorded in metrics.json)."""
        return asdict(self.args)

    # -- collection ------------------------------------------------------------------------

    def learn(self, steps: int) -> None:
        """Collect and train every agent for ``steps`` more swimmer-steps (per agent), continuing
        the current episodes: ceil(steps / n) vector steps."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        k, n, args, clock = self.k, self.n, self.args, self.time_s
        shape = (n, self.act_dim)
        for _ in range(-(-int(steps) // n)):
            t0 = time.perf_counter()
            step = int(round(self._obs[0, -1] / self.env.dt))  # t, the last column
            first_visit = self.buffer.writes[step] == 0
            if first_visit:
                if not (self._obs[:, -1] == self._obs[0, -1]).all():
                    raise ValueError("phase-DDPG needs the swimmers of the vector env in step")
                self._phase[step, 0] = self._coefficients(self._obs[0, -1])
            obs = self._obs.reshape(k, n, -1)
            if self._steps < args.learning_starts:
                action = np.stack([rng.uniform(-1.0, 1.0, shape) for rng in self.rngs])
            else:
                noise = np.stack([rng.normal(0.0, args.exploration_noise, shape)
                                  for rng in self.rngs])
                action = np.clip(self._act(obs, self._phase[step, 0]) + noise, -1.0, 1.0)
            if not self._healthy:
                action[~self._live.numpy()] = 0.0
            t1 = time.perf_counter()
            next_obs, reward, done, infos = self.env.step(action.reshape(k * n, -1) * self.v_max)
            t2 = time.perf_counter()
            real_next, terminated = next_obs, np.zeros(k * n)
            if done.any():
                real_next = next_obs.copy()
                for j in np.flatnonzero(done):
                    real_next[j] = infos[j]["terminal_observation"]
                    terminated[j] = not infos[j].get("TimeLimit.truncated", False)
            if first_visit:
                self._phase[step, 1] = self._coefficients(real_next[0, -1])
            self.buffer.add(step, obs=obs, action=action, reward=reward.reshape(k, n),
                            next_obs=real_next.reshape(k, n, -1),
                            terminated=terminated.reshape(k, n))
            self._obs = next_obs
            self._steps += n
            t3 = time.perf_counter()
            due = max(0, self._steps - args.learning_starts) // args.update_every
            while self.n_updates < due:
                self.update()
            clock["act"] += t1 - t0
            clock["env"] += t2 - t1
            clock["store"] += t3 - t2
            clock["update"] += time.perf_counter() - t3

    def _act(self, obs: np.ndarray, coeffs: torch.Tensor) -> np.ndarray:
        """(K, n, 4) observations sharing one phase -> (K, n, act_dim) actor outputs, float64,
        as :meth:`PhaseDDPGPolicy.normalised_action` computes them for each agent."""
        with torch.inference_mode():
            x = torch.as_tensor(obs, dtype=torch.float32)[:, None] * self._scale  # (K, 1, n, 4)
            mu = actor_output(self.actor, x, coeffs.expand(self.k, 1, N_SETS))
        return mu[:, 0].double().numpy()

    def _coefficients(self, t: float) -> torch.Tensor:
        return phase_coefficients(torch.tensor([t], dtype=torch.float32), self.args.period)[0]

    # -- the update ------------------------------------------------------------------------

    def update(self) -> None:
        """One DDPG gradient step of every agent, each on its own minibatch of
        ``phase_groups`` phase groups (:class:`ReplayBuffer`): the critic's TD regression
        (each agent's F.mse_loss), and every ``policy_frequency``-th step the actor's ascent of
        Q(s, mu(s)) and the Polyak update of the targets."""
        args = self.args
        groups, per_group = args.phase_groups, args.batch_size // args.phase_groups
        draws = [self.buffer.sample_rows(groups, per_group, rng) for rng in self.rngs]
        k = torch.from_numpy(np.stack([d[0] for d in draws]))  # (K, G)
        rows = np.stack([d[1] for d in draws])  # (K, G m)
        data = torch.from_numpy(self.buffer.data[self._agents, rows])
        obs, action, reward, next_obs, terminated = data.view(self.k, groups, per_group, -1).split(
            list(self.buffer.widths.values()), -1)
        x, next_x = obs * self._scale, next_obs * self._scale
        coeffs, next_coeffs = self._phase[k].unbind(-2)  # (K, G, 4) each
        with torch.no_grad():
            next_q = critic_value(self.target_critic, next_x,
                                  actor_output(self.target_actor, next_x, next_coeffs), next_coeffs)
            target = torch.addcmul(reward[..., 0], 1.0 - terminated[..., 0], next_q,
                                   value=args.gamma)
        q = critic_value(self.critic, x, action, coeffs)
        critic_loss = (q - target).square().mean((1, 2))  # (K,): each agent's F.mse_loss
        self._check("critic", critic_loss)
        self._step(self.critic_optimizer, critic_loss, self.critic)
        self._losses[0] = critic_loss.detach()

        if self.n_updates % args.policy_frequency == 0:
            actor_loss = -critic_value(self.critic, x, actor_output(self.actor, x, coeffs),
                                       coeffs).mean((1, 2))
            self._check("actor", actor_loss)
            self._step(self.actor_optimizer, actor_loss, self.actor)
            self._losses[1] = actor_loss.detach()
            with torch.no_grad():
                online, targets = self.actor + self.critic, self.target_actor + self.target_critic
                if self._healthy:
                    torch._foreach_lerp_(targets, online, args.tau)
                else:  # a stopped agent's targets stay as they are
                    live = self._live.view(-1, 1, 1, 1)
                    for target_sets, sets in zip(targets, online):
                        target_sets.copy_(torch.where(live, target_sets.lerp(sets, args.tau),
                                                      target_sets))
        self.n_updates += 1

    def _check(self, name: str, loss: torch.Tensor) -> None:
        """Mark the healthy agents whose ``loss`` (K,) is not finite as diverged."""
        finite = torch.isfinite(loss)
        if self._healthy and bool(finite.all()):
            return
        bad = ~finite & self._live
        if not bad.any():
            return
        for i in torch.nonzero(bad).flatten().tolist():
            self.messages[i] = (f"agent {i} (seed {self.seeds[i]}) diverged: its {name} loss is "
                                f"{float(loss[i].detach())} at update {self.n_updates} "
                                f"({self._steps} steps); its training stopped there")
            self._live[i] = False
        self._healthy = False
        for optimizer in (self.actor_optimizer, self.critic_optimizer):
            for state in optimizer.state.values():  # a stopped agent's Adam moments: zero, so its
                for key in ("exp_avg", "exp_avg_sq"):  # zero gradient moves nothing
                    state[key][~self._live] = 0.0

    def _step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: list) -> None:
        """One Adam step on the sum of the agents' losses (each agent's gradient is its own),
        with stopped agents' gradients zero."""
        grads = torch.autograd.grad(loss.sum(), params)
        live = None if self._healthy else self._live.view(-1, 1, 1, 1)
        for p, g in zip(params, grads):
            p.grad = g if live is None else torch.where(live, g, 0.0)
        optimizer.step()

    def losses(self, i: int) -> dict[str, float]:
        """Agent i's latest critic and actor losses; NaN before any."""
        return {"critic": float(self._losses[0, i]), "actor": float(self._losses[1, i])}

    # -- agents ----------------------------------------------------------------------------

    def agent_policy(self, i: int) -> PhaseDDPGPolicy:
        """Agent i's deterministic policy (SB3-style ``predict``, for
        :func:`swimbench.evaluation.run_episode`). It shares the population's live weights, as
        ``PhaseDDPG.policy`` does: it follows further training."""
        actor = Actor(self.obs_dim, self.act_dim, self.args.hidden_sizes, torch.Generator())
        for layer, sets in zip(actor.net.layers, self.actor):
            layer.sets = torch.nn.Parameter(sets.detach()[i], requires_grad=False)
        return PhaseDDPGPolicy(actor, self.v_max, self.args)

    def evaluate(self, rows) -> list[dict]:
        """One deterministic evaluation episode for each agent of ``rows``: what
        :func:`swimbench.evaluation.run_episode` returns for agent i's policy (played one after
        another, under the population's protocol; the training loop of
        :mod:`swimbench.rl.train` calls it)."""
        return [run_episode(self.agent_policy(i), **self.env.settings()) for i in rows]

    def save_agent(self, i: int, path) -> None:
        """Agent i's policy in PhaseDDPG's policy format (``PhaseDDPG.load_policy`` reads it, so
        ``swimbench evaluate`` replays a run folder holding it), written atomically."""
        self.agent_policy(i).save(path)

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, path) -> None:
        """Everything :meth:`load_checkpoint` needs to continue bit for bit, written atomically
        (as :meth:`PhaseDDPG.save_checkpoint`, for all agents)."""
        env_state = {key: torch.from_numpy(v) if isinstance(v, np.ndarray) else v
                     for key, v in self.env.get_state().items()}
        data = {
            "format": POPULATION_CHECKPOINT_FORMAT, "args": asdict(self.args),
            "seeds": self.seeds,
            "env": {"num_envs": self.env.num_envs, "fluid": self.env.swimmer.fluid,
                    "task": self.env.task, "state": env_state},
            **{name: [p.detach() for p in getattr(self, name)] for name in _NETS},
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": {"numpy": [rng.bit_generator.state for rng in self.rngs],
                    "torch": torch.get_rng_state(), "python": random.getstate()},
            "num_timesteps": self._steps, "n_updates": self.n_updates,
            "losses": self._losses, "messages": list(self.messages), "time_s": dict(self.time_s),
            "last_obs": torch.from_numpy(np.array(self._obs)), "phase_table": self._phase,
        }
        atomic_write_bytes(path, _to_bytes(data))

    @classmethod
    def load_checkpoint(cls, path, env) -> "PhaseDDPGPopulation":
        """Rebuild the population saved by :meth:`save_checkpoint` on ``env`` (a fresh
        SwimmerVecEnv of the same width, swimmer and task), restoring the env's state and the
        global torch and Python RNG states as well.

        :raises ValueError: if the file is not a population checkpoint or ``env`` does not match.
        """
        data = _load(path, POPULATION_CHECKPOINT_FORMAT)
        _check_env(path, data["env"], env)
        self = cls(env, PhaseDDPGArgs(**data["args"]), data["seeds"])
        with torch.no_grad():
            for name in _NETS:
                for p, saved in zip(getattr(self, name), data[name]):
                    p.copy_(saved)
        self.actor_optimizer.load_state_dict(data["actor_optimizer"])
        self.critic_optimizer.load_state_dict(data["critic_optimizer"])
        self.buffer.load_state_dict(data["buffer"])
        for rng, state in zip(self.rngs, data["rng"]["numpy"]):
            rng.bit_generator.state = state
        torch.set_rng_state(data["rng"]["torch"])
        random.setstate(data["rng"]["python"])
        self._steps, self.n_updates = int(data["num_timesteps"]), int(data["n_updates"])
        self._losses, self.time_s = data["losses"].clone(), dict(data["time_s"])
        self.messages = list(data["messages"])
        self._live = torch.tensor([m is None for m in self.messages])
        self._healthy = bool(self._live.all())
        env.set_state({key: v.numpy() if isinstance(v, torch.Tensor) else v
                       for key, v in data["env"]["state"].items()})
        self._obs = data["last_obs"].numpy()
        self._phase = data["phase_table"]
        return self


def _stack(nets: list, grad: bool) -> list[torch.Tensor]:
    """K networks' per-layer sets (4, in + 1, out) -> per layer one (K, 4, in + 1, out) leaf."""
    layers = zip(*[[layer.sets.detach() for layer in net.net.layers] for net in nets])
    return [torch.stack(sets).requires_grad_(grad) for sets in layers]


def _to_bytes(data: dict) -> bytes:
    buffer = io.BytesIO()
    torch.save(data, buffer)
    return buffer.getvalue()


def _load(path, expected_format: str) -> dict:
    """torch.load with plain data only (``weights_only``), checking the file's format tag."""
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except OSError:  # missing or unreadable: the caller reports it
        raise
    except Exception as exc:  # a torch or pickle error: the file is not one of ours
        raise ValueError(f"{path} is not a phase-DDPG file ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != expected_format:
        raise ValueError(f"{path} is not a {expected_format} file")
    return data


def _check_env(path, saved: dict, env) -> None:
    """Raise ValueError (naming the file) unless ``env`` has the width, fluid and task the
    checkpoint ``path`` was saved with (``saved``: its record of them)."""
    found = {"num_envs": env.num_envs, "fluid": env.swimmer.fluid, "task": env.task}
    for key, value in found.items():
        if saved[key] != value:
            raise ValueError(f"checkpoint {path} was made with {key}={saved[key]!r}, "
                             f"the environment has {key}={value!r}")
