"""Phase-DDPG: DDPG with phase-parametric actor and critic, in one file.

(One file on purpose, past the project's usual length: as in CleanRL, the whole algorithm -- the
arguments, the spline, the layers, the buffer, the update and the checkpoints -- reads in one
sitting, with no library to lean on.)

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
replay buffer, the learner with its update.
"""

from __future__ import annotations

import dataclasses
import copy
import io
import math
import random
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from swimbench.checks import is_int
from swimbench.protocol import DT, EPISODE_STEPS
from swimbench.io import atomic_write_bytes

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
# leading agent axis (sets (K, 4, in + 1, out), inputs (K, G, m, in); rl/phase_ddpg_population.py).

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


def input_scale(args: PhaseDDPGArgs) -> torch.Tensor:
    """The factors (4,) that turn an observation into network inputs: t times ``t_scale``."""
    return torch.tensor([1.0, 1.0, 1.0, args.t_scale])


def network_inputs(obs: torch.Tensor, args: PhaseDDPGArgs) -> tuple[torch.Tensor, torch.Tensor]:
    """Observations (G, m, 4) (alpha1, alpha2, theta, t; float32; the rows of a group share t)
    -> network inputs (G, m, 4) and the groups' phase coefficients (G, 4)."""
    return obs * input_scale(args), phase_coefficients(obs[:, 0, 3], args.period)


def group_by_phase(obs) -> torch.Tensor:
    """(N, 4) observations -> float32 (G, m, 4) phase groups: one group of N when all rows share t
    (a vector env's swimmers always do), else N groups of one. The phase is computed from the
    float32 t, as in training, so acting and training see the same numbers."""
    obs = torch.as_tensor(obs, dtype=torch.float32)
    return obs[None] if bool((obs[:, 3] == obs[0, 3]).all()) else obs[:, None]


class PhaseDDPGPolicy:
    """The trained actor alone: ``predict(obs)`` -> (physical action in rad/s, None).

    :param actor: an :class:`Actor`. :param v_max: (act_dim,) physical action bound, rad/s.
    :param args: the hyperparameters (for the phase period and the input scaling).
    """

    def __init__(self, actor: Actor, v_max, args: PhaseDDPGArgs):
        self.actor, self.args = actor, args
        self.v_max = np.asarray(v_max, dtype=float)
        self._scale = input_scale(args)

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
        """SB3-style: the actor's action for ``obs`` (4,) or (N, 4), in rad/s, shape (2,) or (N, 2).

        DDPG's policy is deterministic; as in SB3's DDPG/TD3, ``deterministic`` is accepted and the
        action never carries exploration noise.
        """
        obs = np.asarray(obs, dtype=float)
        if obs.ndim not in (1, 2) or obs.shape[-1] != 4 or obs.size == 0:
            raise ValueError(f"observation must have shape (4,) or (N, 4), got {obs.shape}")
        action = self.normalised_action(obs.reshape(-1, 4)) * self.v_max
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
        array ``data`` (K, R L n, width) that fill in step (a population,
        rl/phase_ddpg_population.py): :meth:`add` then takes fields with leading dimensions
        (K, n), and each agent draws its own rows with :meth:`sample_rows`.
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
# The learner
# ---------------------------------------------------------------------------------------------

class PhaseDDPG:
    """Phase-DDPG on a :class:`swimbench.vec_env.SwimmerVecEnv`.

    Collection: before ``learning_starts`` swimmer-steps the actions are uniform in [-1, 1]; after,
    they are the actor's plus Gaussian noise of std ``exploration_noise`` (normalised units),
    clipped to [-1, 1]. Every swimmer of the vector env gets its own noise. Updates: once
    ``learning_starts`` swimmer-steps have been collected, one gradient step per ``update_every``
    swimmer-steps (the count depends only on ``num_timesteps``, so it does not depend on how the
    run is split into ``learn`` calls). A gradient step is the critic's TD regression on
    r + gamma (1 - terminated) Q'(s', mu'(s')); every ``policy_frequency``-th step also moves the
    actor up Q(s, mu(s)) and the targets toward the online networks by ``tau``. The swimmers of
    the vector env move in step, so the phase coefficients of each episode step are computed once,
    on its first visit, and looked up afterwards (for acting and for the minibatch groups).

    :param env: a SwimmerVecEnv (any ``num_envs``; ``args.n_envs`` is the suggested width).
    :param args: hyperparameters. :param seed: seeds the network initialisation (a private torch
        generator) and the numpy generator behind noise, random actions and sampling.

    Attributes: ``num_timesteps`` (swimmer-steps so far), ``n_updates`` (gradient steps so far),
    ``losses`` (latest critic and actor loss), ``time_s`` (wall seconds spent acting, stepping the
    env, storing and updating), ``policy`` (a :class:`PhaseDDPGPolicy` sharing the live actor).
    """

    def __init__(self, env, args: PhaseDDPGArgs = PhaseDDPGArgs(), seed: int = 0):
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
        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critic.parameters())
        self.actor_optimizer = torch.optim.Adam(self._actor_params, lr=args.policy_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self._critic_params, lr=args.q_lr, fused=True)
        self.buffer = ReplayBuffer(args.buffer_size, env.max_steps, env.num_envs, obs_dim, act_dim)
        self.rng = np.random.default_rng(self.seed)
        self.policy = PhaseDDPGPolicy(self.actor, self.v_max, args)
        self.num_timesteps, self.n_updates = 0, 0
        self._losses = [torch.tensor(math.nan), torch.tensor(math.nan)]  # critic, actor
        self.time_s = {"act": 0.0, "env": 0.0, "store": 0.0, "update": 0.0}
        self._online = self._actor_params + self._critic_params
        self._targets = [*self.target_actor.parameters(), *self.target_critic.parameters()]
        self._scale = input_scale(args)
        # phase coefficients of obs and next_obs at each episode step, filled on the first visit
        self._phase = torch.full((env.max_steps, 2, N_SETS), math.nan)
        self._obs = env.reset()

    @property
    def step_granularity(self) -> int:
        """``learn`` advances in whole vector steps of ``num_envs`` swimmer-steps."""
        return self.env.num_envs

    # -- collection ------------------------------------------------------------------------

    def learn(self, steps: int) -> None:
        """Collect and train for ``steps`` more swimmer-steps, continuing the current episodes.

        Runs ceil(steps / num_envs) vector steps, so ``num_timesteps`` grows by a multiple of
        ``num_envs`` (exactly ``steps`` when it divides).
        """
        if not is_int(steps) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        n, args, clock = self.env.num_envs, self.args, self.time_s
        for _ in range(-(-int(steps) // n)):
            t0 = time.perf_counter()
            step = int(round(self._obs[0, 3] / self.env.dt))  # episode step k of every swimmer
            first_visit = self.buffer.writes[step] == 0
            if first_visit:
                if not (self._obs[:, 3] == self._obs[0, 3]).all():
                    raise ValueError("phase-DDPG needs the swimmers of the vector env in step")
                self._phase[step, 0] = self._coefficients(self._obs[0, 3])
            if self.num_timesteps < args.learning_starts:
                action = self.rng.uniform(-1.0, 1.0, (n, self.v_max.size))
            else:
                noise = self.rng.normal(0.0, args.exploration_noise, (n, self.v_max.size))
                mu = self.policy.normalised_action(self._obs, self._phase[step, 0])
                action = np.clip(mu + noise, -1.0, 1.0)
            t1 = time.perf_counter()
            next_obs, reward, done, infos = self.env.step(action * self.v_max)
            t2 = time.perf_counter()
            real_next, terminated = next_obs, np.zeros(n)
            if done.any():
                real_next = next_obs.copy()
                for i in np.flatnonzero(done):
                    real_next[i] = infos[i]["terminal_observation"]
                    terminated[i] = not infos[i].get("TimeLimit.truncated", False)
            if first_visit:
                self._phase[step, 1] = self._coefficients(real_next[0, 3])
            self.buffer.add(step, obs=self._obs, action=action, reward=reward, next_obs=real_next,
                            terminated=terminated)
            self._obs = next_obs
            self.num_timesteps += n
            t3 = time.perf_counter()
            due = max(0, self.num_timesteps - args.learning_starts) // args.update_every
            while self.n_updates < due:
                self.update()
            clock["act"] += t1 - t0
            clock["env"] += t2 - t1
            clock["store"] += t3 - t2
            clock["update"] += time.perf_counter() - t3

    def _coefficients(self, t: float) -> torch.Tensor:
        """Phase coefficients (4,) at time t, from float32 t as :func:`network_inputs` does."""
        return phase_coefficients(torch.tensor([t], dtype=torch.float32), self.args.period)[0]

    # -- the update ------------------------------------------------------------------------

    def update(self) -> None:
        """One DDPG gradient step on a minibatch of ``phase_groups`` phase groups (see the class
        docstring and :class:`ReplayBuffer`)."""
        args = self.args
        k, batch = self.buffer.sample(args.phase_groups, args.batch_size // args.phase_groups,
                                      self.rng)
        x, next_x = batch["obs"] * self._scale, batch["next_obs"] * self._scale
        # the groups' phase coefficients, as network_inputs computes them (see learn)
        coeffs, next_coeffs = self._phase[torch.from_numpy(k)].unbind(1)
        with torch.no_grad():
            next_q = self.target_critic(next_x, self.target_actor(next_x, next_coeffs), next_coeffs)
            target = torch.addcmul(batch["reward"], 1.0 - batch["terminated"], next_q,
                                   value=args.gamma)  # r + gamma (1 - terminated) Q'(s', mu'(s'))
        critic_loss = F.mse_loss(self.critic(x, batch["action"], coeffs), target)
        _step(self.critic_optimizer, critic_loss, self._critic_params)
        self._losses[0] = critic_loss.detach()

        if self.n_updates % args.policy_frequency == 0:
            actor_loss = -self.critic(x, self.actor(x, coeffs), coeffs).mean()
            _step(self.actor_optimizer, actor_loss, self._actor_params)
            self._losses[1] = actor_loss.detach()
            with torch.no_grad():
                torch._foreach_lerp_(self._targets, self._online, args.tau)
        self.n_updates += 1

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
        saved_env = data["env"]
        found = {"num_envs": env.num_envs, "fluid": env.swimmer.fluid, "task": env.task}
        for key, value in found.items():
            if saved_env[key] != value:
                raise ValueError(f"checkpoint {path} was made with {key}={saved_env[key]!r}, "
                                 f"the environment has {key}={value!r}")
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
                       for k, v in saved_env["state"].items()})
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


def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: list) -> None:
    """One optimiser step on ``loss``'s gradient with respect to ``params`` only (so the actor's
    loss does not compute gradients for the critic's weights, and no zero_grad is needed)."""
    for p, g in zip(params, torch.autograd.grad(loss, params)):
        p.grad = g
    optimizer.step()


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
