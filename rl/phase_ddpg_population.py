"""A population of K independent phase-DDPG agents trained together in one process.

Each agent is exactly the single-agent :class:`swimbench.rl.phase_ddpg.PhaseDDPG` with the same
:class:`PhaseDDPGArgs` and its own seed: its own networks and targets (initialised from its own
torch generator, as PhaseDDPG does), Adam state, numpy random stream (random actions, exploration
noise, minibatch draws, in PhaseDDPG's order), replay buffer and ``n_envs`` swimmers. What is
shared is only the work: every weight carries a leading agent axis (sets (K, 4, in + 1, out)), so
acting, the critic and actor updates, Adam and the target updates are one batched computation for
all K agents, through the same forward functions as the single agent (:func:`phase_mlp` and
friends) and torch autograd. The losses are summed over agents (each agent's loss is its own mean
over its minibatch, as PhaseDDPG's), so each agent's gradient is its own; Adam is elementwise and
all agents step together, so each agent's Adam step is its own too.

Why torch with autograd rather than NumPy with a hand-written backward: the update is dominated
by small batched matmuls ((32, in + 1) x (in + 1, out) per phase group) that both libraries run
at the same speed, and torch reuses the single agent's definitions (forward functions, fused
Adam, the float32 arithmetic) unchanged, so there is one definition of the algorithm; the
benchmark (benchmarks/bench_phase_ddpg_population.py) records the throughput.

Layout: the vector env has K * n swimmers (n = ``args.n_envs``); agent i owns swimmers
i n .. (i + 1) n - 1. Step counts are per agent: ``num_timesteps`` is each agent's swimmer-steps
(the same for all), and ``learn(steps)`` advances every agent by ``steps``.

Divergence: after every loss is computed, a non-finite loss of agent i marks it diverged
(``messages[i]`` says so) before any step is taken with it. From then on its weights,
targets and Adam state stay as they were (its gradient and Adam moments are zeroed, its targets
are left out of the Polyak update), its swimmers receive zero actions, and the other agents
continue exactly as they would have.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import asdict
from typing import Sequence

import numpy as np
import torch

from swimbench.evaluation import run_episode
from swimbench.io import atomic_write_bytes
from swimbench.rl.phase_ddpg import (N_SETS, Actor, Critic, PhaseDDPG, PhaseDDPGArgs,
                                     PhaseDDPGPolicy, ReplayBuffer, _load, _to_bytes, actor_output,
                                     critic_value, input_scale, phase_coefficients)
from swimbench.vec_env import SwimmerVecEnv

CHECKPOINT_FORMAT = "swimbench.phase_ddpg.population_checkpoint/1"
_NETS = ("actor", "critic", "target_actor", "target_critic")


class PhaseDDPGPopulation:
    """K phase-DDPG agents on one :class:`swimbench.vec_env.SwimmerVecEnv` of K * n swimmers.

    :param env: the vector env; ``env.num_envs`` must be K * ``args.n_envs``.
    :param args: the hyperparameters, shared by all agents: one :class:`PhaseDDPGArgs` or a list of
        K equal ones (a population batches identical computations; agents differ by seed).
    :param seeds: K seeds; agent i is ``PhaseDDPG(env_i, args, seed=seeds[i])``.

    Attributes: ``num_timesteps`` (K,) (swimmer-steps of each agent so far; the agents move in
    step, so all equal), ``step_granularity`` (n: ``learn`` advances in multiples of it),
    ``n_updates`` (gradient steps per agent), ``diverged`` (K,) bool and ``messages`` (K strings,
    ``None`` for a healthy agent), ``time_s`` (wall seconds acting, stepping the env, storing and
    updating, for all agents together).

    A training loop that keeps one single-agent :class:`PhaseDDPG` per trial (for its
    evaluations, its checkpoints in today's format and its final files) builds the population
    with :meth:`from_agents`, writes an agent's state back with :meth:`sync` when it needs the
    trial's learner, and drops finished or diverged agents with :meth:`keep`, as
    :class:`swimbench.rl.population.PPOPopulation` does for PPO.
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
        self.time_s = {"act": 0.0, "env": 0.0, "store": 0.0, "update": 0.0}
        self._scale = input_scale(args)
        self._phase = torch.full((env.max_steps, 2, N_SETS), math.nan)  # as PhaseDDPG._phase
        self._agents = np.arange(k)[:, None]
        self._obs = env.reset()
        self.agents: list[PhaseDDPG | None] = [None] * k  # the trials' learners (see sync)

    @classmethod
    def from_agents(cls, agents: Sequence[PhaseDDPG], rng_states=None) -> "PhaseDDPGPopulation":
        """A population that continues K single agents exactly where each stands (new, or
        loaded from its checkpoint): their weights, targets, Adam states, replay buffers, random
        streams, counters and swimmers. They must share the hyperparameters, swimmer and task,
        and stand at the same step (their swimmers share the time t). The population keeps them
        as ``agents``, for :meth:`sync`.

        :raises ValueError: naming the first agent that does not fit.
        """
        first = agents[0] if agents else None
        if first is None:
            raise ValueError("a population needs at least one agent")
        fit = {"args": lambda a: a.args, "num_timesteps": lambda a: a.num_timesteps,
               "swimmer": lambda a: a.env.swimmer.fluid, "task": lambda a: a.env.task,
               "num_envs": lambda a: a.env.num_envs, "protocol": lambda a: a.env.settings()}
        for i, agent in enumerate(agents):
            for what, get in fit.items():
                if get(agent) != get(first):
                    raise ValueError(f"agent {i} has {what} {get(agent)!r}, agent 0 "
                                     f"{get(first)!r}; a population's agents share it")
        if first.env.num_envs != first.args.n_envs:
            raise ValueError(f"the agents step {first.env.num_envs} swimmers, not n_envs = "
                             f"{first.args.n_envs}")
        n = first.args.n_envs
        self = cls(SwimmerVecEnv(len(agents) * n, **first.env.settings()), first.args,
                   [agent.seed for agent in agents])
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
        self.env.set_state({"state": np.concatenate([a.env.get_state()["state"] for a in agents]),
                            "steps": first.env.get_state()["steps"]})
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
        agent.env.set_state({"state": self.env.get_state()["state"][rows],
                             "steps": self.env.get_state()["steps"]})
        agent._obs = self._obs[rows].copy()
        agent._phase = self._phase.clone()
        return agent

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
        state = self.env.get_state()
        self.env = SwimmerVecEnv(len(rows), **self.env.settings())
        self.env.set_state({"state": state["state"][rows], "steps": state["steps"]})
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
        the current episodes: ceil(steps / n) vector steps, as PhaseDDPG.learn for each agent."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        k, n, args, clock = self.k, self.n, self.args, self.time_s
        shape = (n, self.act_dim)
        for _ in range(-(-int(steps) // n)):
            t0 = time.perf_counter()
            step = int(round(self._obs[0, 3] / self.env.dt))
            first_visit = self.buffer.writes[step] == 0
            if first_visit:
                if not (self._obs[:, 3] == self._obs[0, 3]).all():
                    raise ValueError("phase-DDPG needs the swimmers of the vector env in step")
                self._phase[step, 0] = self._coefficients(self._obs[0, 3])
            obs = self._obs.reshape(k, n, -1)
            if self._steps < args.learning_starts:
                action = np.stack([rng.uniform(-1.0, 1.0, shape) for rng in self.rngs])
            else:
                noise = np.stack([rng.normal(0.0, args.exploration_noise, shape)
                                  for rng in self.rngs])
                action = np.clip(self._act(obs, self._phase[step, 0]) + noise, -1.0, 1.0)
            if not self._live.all():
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
                self._phase[step, 1] = self._coefficients(real_next[0, 3])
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
        as PhaseDDPGPolicy.normalised_action computes them for each agent."""
        with torch.inference_mode():
            x = torch.as_tensor(obs, dtype=torch.float32)[:, None] * self._scale  # (K, 1, n, 4)
            mu = actor_output(self.actor, x, coeffs.expand(self.k, 1, N_SETS))
        return mu[:, 0].double().numpy()

    def _coefficients(self, t: float) -> torch.Tensor:
        return phase_coefficients(torch.tensor([t], dtype=torch.float32), self.args.period)[0]

    # -- the update ------------------------------------------------------------------------

    def update(self) -> None:
        """One gradient step of every agent, each on its own minibatch (PhaseDDPG.update)."""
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
                if self._live.all():
                    torch._foreach_lerp_(targets, online, args.tau)
                else:  # a stopped agent's targets stay as they are
                    live = self._live.view(-1, 1, 1, 1)
                    for target_sets, sets in zip(targets, online):
                        target_sets.copy_(torch.where(live, target_sets.lerp(sets, args.tau),
                                                      target_sets))
        self.n_updates += 1

    def _check(self, name: str, loss: torch.Tensor) -> None:
        """Mark the healthy agents whose ``loss`` (K,) is not finite as diverged."""
        bad = ~torch.isfinite(loss) & self._live
        if not bad.any():
            return
        for i in torch.nonzero(bad).flatten().tolist():
            self.messages[i] = (f"agent {i} (seed {self.seeds[i]}) diverged: its {name} loss is "
                                f"{float(loss[i].detach())} at update {self.n_updates} "
                                f"({self._steps} steps); its training stopped there")
            self._live[i] = False
        for optimizer in (self.actor_optimizer, self.critic_optimizer):
            for state in optimizer.state.values():  # a stopped agent's Adam moments: zero, so its
                for key in ("exp_avg", "exp_avg_sq"):  # zero gradient moves nothing
                    state[key][~self._live] = 0.0

    def _step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: list) -> None:
        """One Adam step on the sum of the agents' losses (each agent's gradient is its own),
        with stopped agents' gradients zero."""
        grads = torch.autograd.grad(loss.sum(), params)
        live = None if self._live.all() else self._live.view(-1, 1, 1, 1)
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
        another, under the population's protocol; the population loop of
        :mod:`swimbench.rl.population_train` calls it)."""
        return [run_episode(self.agent_policy(i), **self.env.settings()) for i in rows]

    def save_agent(self, i: int, path) -> None:
        """Agent i's policy in PhaseDDPG's policy format (``PhaseDDPG.load_policy`` reads it, so
        ``swimbench evaluate`` replays a run folder holding it), written atomically."""
        self.agent_policy(i).save(path)

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, path) -> None:
        """Everything :meth:`load_checkpoint` needs to continue bit for bit, written atomically
        (as PhaseDDPG.save_checkpoint, for all agents)."""
        env_state = {key: torch.from_numpy(v) if isinstance(v, np.ndarray) else v
                     for key, v in self.env.get_state().items()}
        data = {
            "format": CHECKPOINT_FORMAT, "args": asdict(self.args), "seeds": self.seeds,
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
        data = _load(path, CHECKPOINT_FORMAT)
        saved_env = data["env"]
        found = {"num_envs": env.num_envs, "fluid": env.swimmer.fluid, "task": env.task}
        for key, value in found.items():
            if saved_env[key] != value:
                raise ValueError(f"checkpoint {path} was made with {key}={saved_env[key]!r}, "
                                 f"the environment has {key}={value!r}")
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
        env.set_state({key: v.numpy() if isinstance(v, torch.Tensor) else v
                       for key, v in saved_env["state"].items()})
        self._obs = data["last_obs"].numpy()
        self._phase = data["phase_table"]
        return self


def _stack(nets: list, grad: bool) -> list[torch.Tensor]:
    """K networks' per-layer sets (4, in + 1, out) -> per layer one (K, 4, in + 1, out) leaf."""
    layers = zip(*[[layer.sets.detach() for layer in net.net.layers] for net in nets])
    return [torch.stack(sets).requires_grad_(grad) for sets in layers]
