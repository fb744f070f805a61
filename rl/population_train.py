"""Training loop for a population of runs (PPO/BGPS, their tuned versions, or phase-DDPG): many
trials, one batched computation (:class:`~swimbench.rl.population.PPOPopulation`,
:class:`~swimbench.rl.phase_ddpg_population.PhaseDDPGPopulation`).

Python API (the benchmark runner groups compatible trials and calls it in a worker)::

    from swimbench.rl.train import LearnConfig
    from swimbench.rl.population_train import train_population
    configs = [LearnConfig("bgps", "low", "distance", seed=s, action_range=r)
               for s in range(5) for r in (0.6, 0.3, 0.2, 0.15, 0.1)]
    results = train_population(configs, [f"results/learn/{c.run_name()}" for c in configs])

Every trial gets exactly the run folder that :func:`swimbench.rl.train.train` writes (config.json,
baseline.json, curve.csv, checkpoint/, policy.zip, actions.json, metrics.json; see
:mod:`swimbench.rl.runs`), with the same curve: each agent of the
:class:`~swimbench.rl.population.PPOPopulation` is that trial's single-agent trainer, and the
trial's own :class:`swimbench.rl.train.Session` records, checkpoints and finishes it, through
the trial's :class:`~swimbench.rl.ppo.PPOAgent` into which the population writes the agent's state
first. The evaluation episodes due at one step are played together
(:meth:`~swimbench.rl.population.PPOPopulation.evaluate`, equal to
:func:`swimbench.evaluation.run_episode`); a trial's last one, whose actions are saved, is
:func:`~swimbench.evaluation.run_episode` itself. Each trial keeps its own evaluation schedule; a checkpoint due for any trial is taken for
every trial still running, each committed by its own ``latest.json`` as in single-agent training,
so a trial folder of a population resumes alone (``swimbench learn --resume``) or in a population,
and vice versa. Trials that are finished are read, not retrained; partial trials (with
``resume``) continue from their checkpoints, grouped into populations of equal step counts (their
swimmers must share the time t; a kill while a population commits its checkpoints can leave two
groups); new trials form one population. Trials with domain randomisation (PPO/BGPS, one
``perturbation`` for the population) each keep their own disturbances
(:class:`~swimbench.rl.population.PPOPopulation`). A trial whose weights or actions stop being
finite is stopped with a message on stderr; the others go on. A population trains under one
protocol variant (:mod:`swimbench.variants`) and one perturbation.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from swimbench.io import read_json, write_json
from swimbench.rl.runs import BASELINE, CHECKPOINT_DIR, CONFIG, LATEST, METRICS, run_state
from swimbench import methods
from swimbench.rl.train import Session, check_same_config, evaluation_points, rng_bytes


def _kind(method: str) -> tuple | None:
    """Which population trains ``method`` (the registry's ``population_group``: PPO and BGPS
    together, their tuned versions together, phase-DDPG apart); ``None``: it trains alone."""
    return methods.get(method).population_group


def _levels(config) -> str:
    """A trial's perturbation levels, for messages: ``start=0.25 shove=0.1`` or ``none``."""
    levels = config.resolved().get("perturbation", {})
    return " ".join(f"{k}={v:g}" for k, v in levels.items() if v) or "none"


def check_population(configs, out_dirs, resume: bool = False) -> list[Path]:
    """Raise ``ValueError`` naming the culprit if the trials cannot be trained together by
    :func:`train_population`; return the run folders as paths. Reads the folders, writes
    nothing."""
    if not configs:
        raise ValueError("a population needs at least one trial")
    if len(configs) != len(out_dirs):
        raise ValueError(f"{len(configs)} trials but {len(out_dirs)} run folders")
    outs = [Path(o) for o in out_dirs]
    if len({o.resolve() for o in outs}) != len(outs):
        raise ValueError("two trials of the population share a run folder")
    first = configs[0]
    for c, out in zip(configs, outs):
        if _kind(c.method) is None:
            raise ValueError(f"{c.method} trains alone, not in a population (one trial per "
                             f"process)")
        if _kind(c.method) != _kind(first.method):
            raise ValueError(f"a population trains PPO/BGPS, tuned PPO/BGPS or phase-DDPG, one "
                             f"of them; got {first.method} and {c.method}")
        if (c.swimmer, c.task) != (first.swimmer, first.task):
            raise ValueError(f"a population trains one swimmer and task; got {first.swimmer} "
                             f"{first.task} and {c.swimmer} {c.task}")
        settings = c.resolved()
        if settings.get("variant") != first.resolved().get("variant"):
            raise ValueError(f"a population trains under one protocol variant; got "
                             f"{first.resolved().get('variant')} and {settings.get('variant')}")
        if settings.get("perturbation") != first.resolved().get("perturbation"):
            raise ValueError(f"a population's trials train under one perturbation; got "
                             f"{_levels(first)} and {_levels(c)}")
        if c.hyperparams:
            raise ValueError(f"{c.run_name()}: a trial with hyperparameters of its own trains "
                             f"alone (a population shares one set)")
        if "perturbation" in settings and not c.spec.perturbed_population:
            raise ValueError(f"{c.run_name()}: a {c.method} trial trained with perturbations "
                             f"trains alone (only PPO/BGPS populations draw each agent's own "
                             f"disturbances)")
        per_agent = c.spec.population_envs
        if per_agent is not None and settings["n_envs"] != per_agent:
            raise ValueError(f"a population's {c.method} agents step {per_agent} swimmers each, "
                             f"not n_envs = {settings['n_envs']}")
        if settings["n_envs"] != first.resolved()["n_envs"]:
            raise ValueError(f"a population's agents step as many swimmers each; got n_envs = "
                             f"{first.resolved()['n_envs']} and {settings['n_envs']}")
        state = run_state(out)
        if state != "new":
            check_same_config(out, settings)
        if state == "partial" and not resume:
            raise ValueError(f"{out} holds a partial run; pass --resume to continue it, or "
                             f"choose another --out")
    return outs


def train_population(configs, out_dirs, resume: bool = False, progress: bool = True,
                     tensorboard=None, sources: dict | None = None,
                     keep_final: bool = False) -> list[dict]:
    """Train (or continue, or read) trials on one swimmer and task together.

    :param configs: :class:`~swimbench.rl.train.LearnConfig` objects, all of methods ``ppo`` and
        ``bgps`` (any mix of seeds, action ranges, baselines, steps and schedules), or all
        ``ppo-tuned`` and ``bgps-tuned`` (likewise), or all ``phase-ddpg`` (any seeds, steps and
        schedules), one swimmer and task, and one ``perturbation`` (none, or domain
        randomisation; PPO/BGPS only): each agent's swimmers draw the disturbances of its
        single-agent run, from its own seed.
    :param out_dirs: one run folder per trial.
    :param resume: continue partial trials from their checkpoints (new trials start afresh).
    :param progress: show a progress bar (only on a terminal): steps of all trials, aggregate
        steps/s, time left, trials finished.
    :return: per trial, in order, its metrics (what :func:`swimbench.rl.train.train` returns)
        or, for a trial stopped by divergence, ``{"diverged": message}``.
    :raises ValueError: before any training, for trials that cannot share a population, a
        folder holding another configuration, or a partial trial without ``resume``.
    """
    outs = check_population(configs, out_dirs, resume)
    settings = [c.resolved() for c in configs]
    states = [run_state(o) for o in outs]
    torch.set_num_threads(1)
    results: list[dict | None] = [None] * len(configs)
    groups: dict[int, list[int]] = {}
    for i, (config, out, s, state) in enumerate(zip(configs, outs, settings, states)):
        if state == "finished":
            results[i] = read_json(out / METRICS)
            continue
        if state == "new":
            out.mkdir(parents=True, exist_ok=True)
            if config.spec.residual:
                config.baseline_gait[0].save(out / BASELINE)
            write_json(out / CONFIG, {**s, **({"sources": sources} if sources else {})})
            steps = 0
        else:
            steps = int(read_json(out / CHECKPOINT_DIR / LATEST)["steps"])
        groups.setdefault(steps, []).append(i)
    for steps in sorted(groups):
        members = groups[steps]
        done = _PopulationRun([settings[i] for i in members], [outs[i] for i in members],
                              resume=steps > 0, progress=progress, tensorboard=tensorboard,
                              keep_final=keep_final).run()
        for i, result in zip(members, done):
            results[i] = result
    return results


class _PopulationRun:
    """One population: its trials' sessions, from scratch or from checkpoints at one step."""

    def __init__(self, settings: list[dict], outs: list[Path], resume: bool, progress: bool,
                 tensorboard=None, keep_final: bool = False):
        self.sessions = [Session(s, out, progress=False, population_size=len(settings),
                                  tensorboard=tensorboard) for s, out in zip(settings, outs)]
        for session in self.sessions:
            session.keep_final = keep_final
        self.resume, self.progress = resume, progress

    def run(self) -> list[dict]:
        agents, rngs = [], []
        for session in self.sessions:  # new: seeds the global RNGs; resumed: restores them
            agents.append(session.open(self.resume))
            rngs.append((torch.get_rng_state(), np.random.get_state()))
        population = self.sessions[0].method.population_class().from_agents(agents, rngs)
        granularity = population.step_granularity
        points = []
        for session, agent in zip(self.sessions, agents):
            s = session.settings
            points.append([p for p in evaluation_points(s["steps"], s["eval_every"],
                                                        granularity)
                           if p > agent.num_timesteps])
        new = [row for row, session in enumerate(self.sessions) if not session.record["curve"]]
        if new:  # the untrained policies: for BGPS, the baselines
            start = time.perf_counter()
            episodes = population.evaluate(new)
            seconds = (time.perf_counter() - start) / len(new)
            for row, result in zip(new, episodes):
                self.sessions[row].add_evaluation(0, result, seconds)
        s0 = self.sessions[0].settings
        results: list[dict | None] = [None] * len(self.sessions)
        active = list(range(len(self.sessions)))  # trial of each population row
        bar = tqdm(total=sum(p[-1] for p in points), unit="step", unit_scale=True,
                   initial=int(population.num_timesteps.sum()), dynamic_ncols=True,
                   disable=None if self.progress else True,
                   desc=f"{len(active)} trials, {s0['swimmer']} {s0['task']}")
        with bar:
            while active:
                population.learn(granularity)
                bar.update(granularity * len(active))
                keep, due = [], False
                evaluations = self._evaluate_batch(population, active, points)
                for row, trial in enumerate(active):
                    session, steps = self.sessions[trial], int(population.num_timesteps[row])
                    if population.diverged[row]:
                        results[trial] = {"diverged": (
                            f"{session.out}: diverged after {steps} steps (weights or actions "
                            f"not finite); this trial stopped, the others go on")}
                        tqdm.write(results[trial]["diverged"], file=sys.stderr)
                        continue
                    if points[trial][0] == steps:
                        points[trial].pop(0)
                        if not points[trial]:  # the last: recorded, then the run's files
                            agent = population.sync(row)
                            final = session._evaluate(agent, record=True)
                            torch_state, numpy_state = population.rng_state(row)
                            results[trial] = session._finish(
                                agent, final, rng_bytes(numpy_state, torch_state))
                            continue
                        session.add_evaluation(steps, *evaluations[row])
                        due |= (steps - session.record["checkpoint_steps"]
                                >= session.settings["checkpoint_every"])
                    keep.append(row)
                if due:
                    for row in keep:
                        torch_state, numpy_state = population.rng_state(row)
                        self.sessions[active[row]]._checkpoint(population.sync(row),
                                                               rng_bytes(numpy_state, torch_state))
                if len(keep) < len(active):
                    active = [active[row] for row in keep]
                    if active:
                        population.keep(keep)
                bar.set_postfix(finished=f"{sum(r is not None for r in results)}/"
                                         f"{len(results)}")
        return results

    @staticmethod
    def _evaluate_batch(population, active, points) -> dict:
        """The evaluation episodes due now (except trials' last ones, which run_episode plays
        and records), played together: {row: (result, seconds per episode)}."""
        rows = [row for row, trial in enumerate(active)
                if not population.diverged[row] and len(points[trial]) > 1
                and points[trial][0] == population.num_timesteps[row]]
        if not rows:
            return {}
        start = time.perf_counter()
        results = population.evaluate(rows)
        seconds = (time.perf_counter() - start) / len(rows)
        return {row: (result, seconds) for row, result in zip(rows, results)}
