"""The training loop behind ``swimbench learn`` and ``swimbench bench``: one learner (a learned
method of the registry, :mod:`swimbench.methods`) on one swimmer and task, one trial or a
population of trials trained together.

Python API (the benchmark runner calls it from worker processes)::

    from swimbench.rl.train import LearnConfig, train, train_population
    metrics = train(LearnConfig("bgps", "low", "distance", steps=200_000), "results/learn/demo")
    configs = [LearnConfig("bgps", "low", "distance", seed=s, action_range=r)
               for s in range(5) for r in (0.6, 0.3, 0.2, 0.15, 0.1)]
    results = train_population(configs, [f"results/learn/{c.run_name()}" for c in configs])

The loop is the same for every method. It evaluates the untrained policy (step 0), then, until
``steps``: learn up to the next evaluation point, play one deterministic evaluation episode
(:func:`swimbench.evaluation.run_episode`, the function ``swimbench evaluate`` uses; the
environment is deterministic, so one episode is the exact score), append it to the curve, and
checkpoint when due. At the end it saves the policy, the final policy's action sequence and the
metrics (the folder layout is in :mod:`swimbench.rl.runs`).

A learner whose registry record names a population (PPO and BGPS at either setting,
phase-DDPG: ``Method.population``) is trained by that population class, which holds the one
implementation of its update: :func:`train_population` trains many trials as one batched
computation, and :func:`train` trains a single trial as a population of one, through the same
loop (as PureJaxRL's ``make_train`` treats a seed), so a trial gives the same curve alone or
among others. Every other learner (the library learners, plug-ins) is driven through its own
``Agent.learn`` by :class:`Session`.

Steps are swimmer-steps. PPO learns in whole updates (2048 steps at the paper's settings, 4096 at
the RL Zoo's), phase-DDPG, SAC and TD3 in vector steps of ``n_envs`` swimmers, so every evaluation
point (each multiple of ``eval_every``, and ``steps``)
is rounded up to a whole number of them; the curve's ``steps`` column is the exact count. A
checkpoint holds the agent (networks, optimiser state, phase-DDPG's replay buffer, the swimmers'
mid-episode state), the global Python, NumPy and torch RNG states (a population's agent: its own
generators' states, which are what the globals hold in the trial alone) and the curve so far; it
is committed by an atomic rename of ``checkpoint/latest.json``, so a kill at any moment leaves the
previous checkpoint whole. A resumed run repeats the work since its last checkpoint and, on the
same machine, produces the same curve as an uninterrupted one; a trial folder of a population
resumes alone or in a population, and vice versa. ``torch.set_num_threads(1)`` is set for the
process and the BLAS/OpenMP pools are held to one thread while a trial trains (as in every bench
worker): the networks are far too small to gain from threads, and another thread count sums in
another order, so a trial's numbers would depend on the caller's environment.
"""

from __future__ import annotations

import csv
import io
import os
import random
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from swimbench.checks import is_finite_number, require_int
from swimbench.evaluation import run_episode
from swimbench.gaits import BFG_NAME, FourierGait, GaitPolicy, bfg
from swimbench.io import atomic_write_bytes, atomic_write_text, read_json, versions, write_json
from swimbench.perturbations import Perturbation
from swimbench.protocol import (DT, LEARN_STEPS, LINKS, check_links, check_swimmer, check_task,
                                links_tag)
from swimbench import methods
from swimbench.rl.agent import Agent
from swimbench.rl.bgps import DEFAULT_ACTION_RANGE, load_baseline
from swimbench.rl.runs import (ACTIONS, BASELINE, CHECKPOINT_DIR, CONFIG, CURVE, CURVE_COLUMNS,
                               LATEST, METRICS, action_map, run_state, run_variant)
from swimbench.variants import Variant
from swimbench.vec_env import SwimmerVecEnv

DEFAULT_OUT_DIR = Path("results/learn")
#: Where ``swimbench optimise`` writes its gaits; the Fourier optimum of a problem is the file
#: ``fourier-{swimmer}-{task}-h3.json`` there (``fourier-{swimmer}-{task}-links{N}-h3.json`` for
#: an N-link swimmer: :func:`optimum_name`).
DEFAULT_OPTIMUM_DIR = Path("results/optimise")
OPTIMUM_HARMONICS = 3
#: ``last_mean_return`` in metrics.json: the mean over the last this many evaluations (the final
#: one included), the second way of scoring a run beside its final deterministic episode
LAST_EVALUATIONS = 10


@dataclass(frozen=True)
class LearnConfig:
    """One training run; the defaults are the paper's. Invalid values raise ``ValueError``.

    Residual-only fields (``action_range``, ``baseline``; the registry's ``residual`` methods)
    are ignored by the other methods and recorded as ``None``; ``None`` for the optional fields
    means the default shown. The fields are parsed once, here: :attr:`spec` (the method's
    registry record), :attr:`protocol` (the :class:`~swimbench.variants.Variant`),
    :attr:`disturbance` (the :class:`~swimbench.perturbations.Perturbation`) and
    :attr:`baseline_gait` (the gait and its name, residual methods only).
    """

    method: str
    """a learner of the registry (:func:`swimbench.methods.learners`)"""
    swimmer: str
    """``low`` or ``high`` Reynolds number"""
    task: str
    """``distance`` or ``energy``"""
    steps: int = LEARN_STEPS
    """swimmer-steps of training (the paper's 2.5 M)"""
    seed: int = 0
    """seeds the networks, the exploration and the minibatch order"""
    action_range: float = DEFAULT_ACTION_RANGE
    """BGPS residual bound r, rad/s (the paper's five: 0.6, 0.3, 0.2, 0.15, 0.1)"""
    baseline: str = BFG_NAME
    """BGPS baseline: ``bfg`` or a gait JSON file from ``swimbench optimise``"""
    eval_every: int = 25_000
    """swimmer-steps between evaluations"""
    checkpoint_every: int | None = None
    """swimmer-steps between checkpoints (taken at evaluation points); default ``eval_every``"""
    n_envs: int | None = None
    """swimmers stepped together; default and what it must divide: the method's registry record
    (``n_envs``, ``n_envs_divides``; 2 dividing 2048 for PPO/BGPS, see ``swimbench.rl.ppo.N_ENVS``,
    4 dividing 4096 for the tuned ones, 1 only for SAC and TD3)"""
    optimum_dir: str | None = None
    """folder searched for the Fourier optimum ``fourier-{swimmer}-{task}-h3.json``; default
    ``results/optimise``"""
    perturbation: dict | None = None
    """domain randomisation: the training swimmers draw these disturbances
    (:class:`swimbench.perturbations.Perturbation` levels, seeded by ``seed``); the evaluation
    episodes of the curve stay the paper's unperturbed protocol. ``None``: the paper's training"""
    variant: dict | None = None
    """a protocol variant: the fields of :class:`swimbench.variants.Variant` that differ from
    the default (e.g. ``{"alpha_max": 0.8}``); training, every evaluation, the BFG and optimum
    references and the saved policy all run under it. ``None``: the default protocol"""
    links: int = LINKS
    """links of the swimmer, 3 to 6 (:data:`swimbench.protocol.LINK_COUNTS`): observations of
    N + 1 numbers (the N - 1 joint angles, theta, t), actions of N - 1 joint velocities; a
    residual method's baseline is the N-link one (``bfg``: the serpenoid)"""
    hyperparams: dict | None = None
    """overrides of the learner's own settings by their names (its registry record's
    :meth:`~swimbench.methods.Method.settings`, e.g. ``{"learning_rate": 1e-4}``); a trial with
    any trains alone (in a population of one, for a learner with a population). ``None``: the
    learner's settings as they are"""
    spec: methods.Method = field(init=False, repr=False, compare=False)
    """the method's registry record"""
    protocol: Variant = field(init=False, repr=False, compare=False)
    """``variant``, parsed"""
    disturbance: Perturbation = field(init=False, repr=False, compare=False)
    """``perturbation``, parsed"""
    baseline_gait: tuple | None = field(init=False, repr=False, compare=False)
    """(gait, name) of ``baseline`` for a residual method (``None`` otherwise)"""

    def __post_init__(self):
        if self.method not in methods.learners():
            raise ValueError(f"unknown method {self.method!r}; choose one of "
                             f"{', '.join(methods.learners())}")
        spec = methods.get(self.method)
        check_swimmer(self.swimmer)
        check_task(self.task)
        check_links(self.links)
        steps = require_int("steps", self.steps)
        every = require_int("eval_every", self.eval_every)
        if steps < every:
            raise ValueError(f"steps ({steps}) is below one evaluation interval "
                             f"(eval_every = {every})")
        require_int("seed", self.seed, least=0)
        if self.checkpoint_every is not None:
            require_int("checkpoint_every", self.checkpoint_every)
        if self.n_envs is not None:
            require_int("n_envs", self.n_envs)
            divides = spec.n_envs_divides
            if divides == 1 and self.n_envs != 1:
                raise ValueError(f"{self.method} steps one swimmer (the RL Zoo's setting), not "
                                 f"n_envs = {self.n_envs}")
            if divides is not None and divides % self.n_envs:
                raise ValueError(f"n_envs must divide {divides} (the steps per "
                                 f"{self.method} update), got {self.n_envs}")
        variant = Variant.make(self.variant)  # raises ValueError for a bad setting
        # the learners whose networks take them (the registry's scaled_inputs); any other
        # learner refuses such a variant rather than ignore it
        if variant.observation != "raw" and not spec.scaled_inputs:
            raise ValueError(f"{self.method} has its own inputs (phase-DDPG scales t by "
                             f"t_scale, the tuned PPO normalises them with VecNormalize, the "
                             f"other library learners run as the RL Zoo runs them); the "
                             f"normalised observations of a protocol variant are for the "
                             f"paper's PPO and BGPS")
        gait = None
        if spec.residual:
            r = self.action_range
            if not is_finite_number(r) or r <= 0:
                raise ValueError(f"action range must be a positive number of rad/s, got {r!r}")
            # raises ValueError for a missing or bad gait file, or one beyond the limits
            gait = load_baseline(self.baseline, self.links, **variant.limits())
        disturbance = Perturbation.make(self.perturbation)  # raises ValueError for a bad level
        check_hyperparams(spec, self.hyperparams)
        for name, value in (("spec", spec), ("protocol", variant), ("disturbance", disturbance),
                            ("baseline_gait", gait)):
            object.__setattr__(self, name, value)

    def resolved(self) -> dict:
        """The configuration as recorded in ``config.json`` and ``metrics.json``: defaults filled
        in, residual-only fields ``None`` for the other methods."""
        residual = self.spec.residual
        n_envs = int(self.n_envs) if self.n_envs is not None else self.spec.default_n_envs()
        return {
            "method": self.method, "swimmer": self.swimmer, "task": self.task,
            "steps": int(self.steps), "seed": int(self.seed),
            "action_range": float(self.action_range) if residual else None,
            "baseline": str(self.baseline) if residual else None,
            "baseline_name": self.baseline_gait[1] if residual else None,
            "eval_every": int(self.eval_every),
            "checkpoint_every": int(self.checkpoint_every or self.eval_every),
            "n_envs": n_envs,
            "optimum_dir": str(self.optimum_dir or DEFAULT_OPTIMUM_DIR),
            # only when set, so that the folders of runs made before it still resume
            **({"perturbation": asdict(self.disturbance)} if self.disturbance.active else {}),
            **({"variant": self.protocol.to_dict()} if not self.protocol.is_default else {}),
            **({"hyperparams": dict(self.hyperparams)} if self.hyperparams else {}),
            # only for N != 3, so that three-link records (and their folders) are as before
            **({"links": int(self.links)} if self.links != LINKS else {}),
        }

    def run_name(self) -> str:
        """``{method}-{swimmer}-{task}[-links{N}][-r{range}-{baseline name}][-dr][-{variant
        tag}]-s{seed}`` (``-links{N}`` for N != 3: :func:`swimbench.protocol.links_tag`; the tag of
        a protocol variant: :meth:`swimbench.variants.Variant.tag`)."""
        name = f"{self.method}-{self.swimmer}-{self.task}{links_tag(self.links)}"
        if self.spec.residual:
            name += f"-r{self.action_range:g}-{self.baseline_gait[1]}"
        if self.disturbance.active:
            name += "-dr"
        if not self.protocol.is_default:
            name += f"-{self.protocol.tag()}"
        return f"{name}-s{self.seed}"


#: settings a learner's record lists that ``hyperparams`` may not override: the swimmers and the
#: structure they fix have options of their own (``n_envs``) or are the method itself
NOT_OVERRIDDEN = ("n_envs", "policy", "normalize", "policy_kwargs")


def check_hyperparams(method: methods.Method, hyperparams: dict | None) -> None:
    """Refuse (ValueError, one line) an override a learner does not take: a name its settings do
    not have, or a value of another type than the setting's (an integer may stand for a float;
    a setting whose default is a word, such as SAC's ``ent_coef="auto"``, may also take a
    number)."""
    if not hyperparams:
        return
    settings = method.settings() or {}
    allowed = {k: v for k, v in settings.items() if k not in NOT_OVERRIDDEN
               and isinstance(v, (bool, int, float, str, tuple, list)) and v is not None}
    for key, value in hyperparams.items():
        if key not in allowed:
            raise ValueError(f"{method.id} has no hyperparameter {key!r} to override (its "
                             f"settings: {', '.join(sorted(allowed)) or 'none'})")
        default = allowed[key]
        numbers = (int, float)
        ok = (isinstance(value, bool) if isinstance(default, bool) else
              isinstance(value, numbers) and not isinstance(value, bool)
              if isinstance(default, numbers) else
              isinstance(value, (str, *numbers)) and not isinstance(value, bool)
              if isinstance(default, str) else isinstance(value, (tuple, list)))
        if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float):
            ok = value.is_integer()
        if not ok:
            raise ValueError(f"hyperparameter {key} of {method.id} must be of the type of its "
                             f"default {default!r}, got {value!r}")


def train(config: LearnConfig, out_dir, resume: bool = False, progress: bool = True,
          tensorboard=None, sources: dict | None = None, keep_final: bool = False) -> dict:
    """Run (or continue, or just read) one training run in ``out_dir``.

    :param config: the run.
    :param out_dir: its folder (created if needed); see :mod:`swimbench.rl.runs` for the files.
    :param resume: continue the partial run in ``out_dir`` from its last checkpoint.
    :param progress: show a progress bar (only on a terminal).
    :param tensorboard: a folder to write TensorBoard event files into (``{run name}/``): each
        evaluation's return, distance and penalty, and the steps per second.
    :param sources: where each setting came from (``default``, ``config``, ``flag``), recorded
        in ``config.json`` as ``sources``.
    :param keep_final: keep the final checkpoint in the finished run folder, so that the run can
        be extended (``swimbench learn`` keeps it; the bench, whose folders are published,
        does not).

    A finished run whose final checkpoint was kept is *extended* by ``resume`` with a larger
    ``steps`` and otherwise the same configuration: its config.json takes the new budget, its
    metrics.json becomes ``metrics-{steps}.json`` (the record of the shorter run) and training
    continues from the final checkpoint, so the run equals one trained with the larger budget
    from the start (up to an extra evaluation at the old final step, when it was not on the
    ``eval_every`` grid).
    :return: the metrics (the contents of ``metrics.json``): ``final_return``,
        ``final_distance_m``, ``final_penalty``, ``best_return`` (and ``best_return_steps``),
        ``bfg_return`` and ``ratio_to_bfg`` (final / BFG's return on the same problem),
        ``optimal_return`` and ``ratio_to_optimal`` (the 3-harmonic Fourier optimum of the same
        problem, when its file exists, else ``None``) and ``optimum_file``, ``steps``,
        ``steps_per_second`` (over the whole wall time, evaluations and checkpoints included),
        ``wall_time_s``, ``eval_time_s``, ``checkpoint_time_s``, ``n_evaluations``,
        ``policy_file``, ``config`` (:meth:`LearnConfig.resolved`), ``seed``, ``versions``.

    A finished run folder with the same configuration returns its metrics without training.
    A learner with a population (``Method.population``) trains as a population of one
    (:func:`train_population`'s loop); any other through its agent's ``learn``.
    :raises ValueError: ``resume`` without a checkpoint; a partial run without ``resume``; a
        folder holding a run of another configuration.
    :raises Diverged: a trial of a population's learner whose weights or actions stopped being
        finite (a population's other trials go on; alone, there is nothing to go on with).
    """
    out = Path(out_dir)
    settings = config.resolved()
    state = run_state(out)
    if state == "finished" and resume and (out / CONFIG).is_file() \
            and read_json(out / CONFIG).get("steps", settings["steps"]) < settings["steps"]:
        check_same_config(out, {k: v for k, v in settings.items() if k != "steps"})
        state = _extend(out, settings)
    if state != "new":
        check_same_config(out, settings)
    if state == "finished":
        return read_json(out / METRICS)
    if resume and state != "partial":
        raise ValueError(f"{out}: no checkpoint to resume from")
    if not resume and state == "partial":
        raise ValueError(f"{out} holds a partial run; pass --resume to continue it, or choose "
                         f"another --out")

    torch.set_num_threads(1)
    threadpool_limits(1)  # the BLAS/OpenMP pools, as a bench worker holds them
    if not resume:
        out.mkdir(parents=True, exist_ok=True)
        if config.spec.residual:
            config.baseline_gait[0].save(out / BASELINE)
        write_json(out / CONFIG, {**settings, **({"sources": sources} if sources else {})})
    if config.spec.population_group is not None:  # a population of one
        (result,) = _PopulationRun([settings], [out], resume=resume, progress=progress,
                                   tensorboard=tensorboard, keep_final=keep_final).run()
        if "diverged" in result:
            raise Diverged(result["diverged"])
        return result
    session = Session(settings, out, progress, tensorboard=tensorboard)
    session.keep_final = keep_final
    return session.run(resume)


class Diverged(RuntimeError):
    """A trial trained alone whose weights or actions stopped being finite: it was stopped
    there, its folder left partial at its last checkpoint; the message names it."""


def _kind(method: str) -> tuple | None:
    """Which population trains ``method`` (the registry's ``population_group``: PPO and BGPS
    together, their tuned versions together, phase-DDPG apart); ``None``: none (each of its
    trials learns through its own agent)."""
    return methods.get(method).population_group


def _levels(config) -> str:
    """A trial's perturbation levels, for messages: ``start=0.25 shove=0.1`` or ``none``."""
    levels = config.resolved().get("perturbation", {})
    return " ".join(f"{k}={v:g}" for k, v in levels.items() if v) or "none"


def check_population(configs, out_dirs, resume: bool = False) -> list[Path]:
    """Raise ``ValueError`` naming the culprit if the trials cannot be trained together by
    :func:`train_population`; return the run folders as paths. Reads the folders, writes
    nothing. (A trial refused here trains alone, by :func:`train`: for a learner with a
    population, as a population of one with its own hyperparameters, width and perturbation.)"""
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
        if c.links != first.links:
            raise ValueError(f"a population trains one swimmer of one link count; got "
                             f"{first.links} and {c.links} links")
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

    Every trial gets exactly the run folder that :func:`train` writes (config.json,
    baseline.json, curve.csv, checkpoint/, policy.zip, actions.json, metrics.json; see
    :mod:`swimbench.rl.runs`), with the same curve: each agent of the population (the registry's
    ``Method.population``: :class:`~swimbench.rl.population.PPOPopulation`,
    :class:`~swimbench.rl.phase_ddpg.PhaseDDPGPopulation`) computes what it would alone, and the
    trial's own :class:`Session` records, checkpoints and finishes it, through the trial's agent
    into which the population writes the agent's state first. The evaluation episodes due at
    one step are played together (the population's ``evaluate``, equal to
    :func:`swimbench.evaluation.run_episode`); a trial's last one, whose actions are saved, is
    :func:`~swimbench.evaluation.run_episode` itself. Each trial keeps its own evaluation
    schedule; a checkpoint due for any trial is taken for every trial still running, each
    committed by its own ``latest.json``. Trials that are finished are read, not retrained;
    partial trials (with ``resume``) continue from their checkpoints, grouped into populations of
    equal step counts (their swimmers must share the time t; a kill while a population commits
    its checkpoints can leave two groups); new trials form one population. A trial whose weights
    or actions stop being finite is stopped with a message on stderr; the others go on. A
    population trains under one protocol variant (:mod:`swimbench.variants`) and one
    perturbation; domain-randomised trials (PPO/BGPS) each keep their own disturbances.

    :param configs: :class:`LearnConfig` objects, all of methods ``ppo`` and
        ``bgps`` (any mix of seeds, action ranges, baselines, steps and schedules), or all
        ``ppo-tuned`` and ``bgps-tuned`` (likewise), or all ``phase-ddpg`` (any seeds, steps and
        schedules), one swimmer and task, and one ``perturbation`` (none, or domain
        randomisation; PPO/BGPS only): each agent's swimmers draw the disturbances of its
        single-agent run, from its own seed.
    :param out_dirs: one run folder per trial.
    :param resume: continue partial trials from their checkpoints (new trials start afresh).
    :param progress: show a progress bar (only on a terminal): steps of all trials, aggregate
        steps/s, time left, trials finished.
    :return: per trial, in order, its metrics (what :func:`train` returns) or, for a trial
        stopped by divergence, ``{"diverged": message}``.
    :raises ValueError: before any training, for trials that cannot share a population, a
        folder holding another configuration, or a partial trial without ``resume``.
    """
    outs = check_population(configs, out_dirs, resume)
    settings = [c.resolved() for c in configs]
    states = [run_state(o) for o in outs]
    torch.set_num_threads(1)
    threadpool_limits(1)  # the BLAS/OpenMP pools, as a bench worker holds them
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


def _extend(out: Path, settings: dict) -> str:
    """Turn a finished run with a kept final checkpoint into a partial one of the larger budget
    ``settings["steps"]`` (config.json first, then metrics.json renamed: a kill in between
    leaves a partial run that ``--resume`` continues); the new state, ``"partial"``."""
    if not (out / CHECKPOINT_DIR / LATEST).is_file():
        raise ValueError(f"{out} is finished and kept no final checkpoint (runs of swimbench "
                         f"bench, and runs made before runs could be extended, keep none): it "
                         f"cannot be extended; train a new run with the larger --steps")
    saved = read_json(out / CONFIG)
    old = saved["steps"]
    write_json(out / CONFIG, {**saved, "steps": settings["steps"]})
    os.replace(out / METRICS, out / f"metrics-{old}.json")
    return "partial"


def run_links(config: dict) -> int:
    """The link count of a run's resolved configuration (its ``links``; absent: three)."""
    return int(config.get("links", LINKS))


def optimum_name(swimmer: str, task: str, links: int = LINKS) -> str:
    """The file name of a problem's 3-harmonic Fourier optimum, as ``swimbench optimise`` writes
    it: ``fourier-{swimmer}-{task}[-links{N}]-h3.json``."""
    return f"fourier-{swimmer}-{task}{links_tag(links)}-h{OPTIMUM_HARMONICS}.json"


def check_same_config(out: Path, settings: dict) -> None:
    """Refuse (ValueError) a run folder whose config.json differs from ``settings`` in any of
    their keys, or in its link count (recorded only for N != 3, so compared as
    :func:`run_links`) (the population's training loop checks its trials with it too)."""
    if not (out / CONFIG).is_file():
        raise ValueError(f"{out} has a checkpoint or metrics but no {CONFIG}; not a run folder")
    saved = read_json(out / CONFIG)
    if run_links(saved) != run_links(settings):
        raise ValueError(f"{out} holds a run of a {run_links(saved)}-link swimmer, not "
                         f"{run_links(settings)} links; train {run_links(saved)} links there, or "
                         f"choose another --out")
    for key, value in settings.items():
        if saved.get(key) != value:
            raise ValueError(f"{out} holds a run with {key} = {saved.get(key)!r}, not {value!r}; "
                             f"choose another --out")


def evaluation_points(steps: int, eval_every: int, granularity: int) -> list[int]:
    """The step counts after which the loop evaluates: every multiple of ``eval_every`` up to
    ``steps`` and ``steps`` itself, each rounded up to a multiple of ``granularity``."""
    targets = [k * eval_every for k in range(1, steps // eval_every + 1)] + [steps]
    return sorted({-(-t // granularity) * granularity for t in targets})


def rng_bytes(numpy_state=None, torch_state=None) -> bytes:
    """A checkpoint's RNG file: the global Python, NumPy and torch RNG states (or the NumPy and
    torch states given, as ``np.random.get_state()`` and ``torch.get_rng_state()`` return)."""
    buffer = io.BytesIO()
    torch.save({"python": random.getstate(),
                "numpy": np.random.get_state() if numpy_state is None else numpy_state,
                "torch": torch.get_rng_state() if torch_state is None else torch_state}, buffer)
    return buffer.getvalue()


def _restore_rng(path: Path) -> None:
    saved = torch.load(path, weights_only=False)
    random.setstate(saved["python"])
    np.random.set_state(saved["numpy"])
    torch.set_rng_state(saved["torch"])


class Session:
    """One process's part of a run: from scratch or from the last checkpoint to the end. The
    population loop (:func:`train_population`, and :func:`train` for a population of one) drives
    one per trial, through its agent file and its records; :meth:`run` drives an agent that
    learns by itself."""

    def __init__(self, settings: dict, out: Path, progress: bool, population_size: int = 1,
                 tensorboard=None):
        self.settings, self.out, self.progress = settings, out, progress
        #: TensorBoard events of the evaluations (``None``: none), opened with the run
        self.tensorboard = None if tensorboard is None else Path(tensorboard) / out.name
        self._writer = None
        self.checkpoints = out / CHECKPOINT_DIR
        #: the trials trained together with this one (1: alone); recorded in metrics.json, as
        #: the run's wall time is shared with the others (its speed estimate divides by it)
        self.population_size = population_size
        #: the protocol variant every episode of the run is played under
        self.variant = run_variant(settings)
        #: the swimmer's link count (:func:`run_links`)
        self.links = run_links(settings)
        #: the method's registry record
        self.method = methods.get(settings["method"])

    # -- the agent ---------------------------------------------------------------------------

    def _env(self):
        s = self.settings
        return SwimmerVecEnv(s["n_envs"], task=s["task"], perturbation=s.get("perturbation"),
                             perturbation_seed=s["seed"],
                             **self.variant.env_kwargs(s["swimmer"], self.links))

    def _episode(self, policy, record: bool = False) -> dict:
        """One deterministic episode of ``policy`` on the run's problem (its swimmer of
        :attr:`links` links), under its variant."""
        return run_episode(policy, task=self.settings["task"], record=record,
                           **self.variant.env_kwargs(self.settings["swimmer"], self.links))

    def _new_agent(self) -> Agent:
        s = self.settings
        extra = {"hyperparams": s["hyperparams"]} if s.get("hyperparams") else {}
        return self.method.agent_class().start(self._env(), action_map(s, self.out), s["seed"],
                                               self.method, self.variant.observation, **extra)

    def _load_agent(self, path: Path) -> Agent:
        return self.method.agent_class().restore(path, self._env(),
                                                 action_map(self.settings, self.out), self.method)

    # -- the loop ----------------------------------------------------------------------------

    def open(self, resume: bool):
        """The agent, new or from the last checkpoint (with the global RNGs restored), and the
        run's record so far; starts the run's clock."""
        if resume:
            latest = read_json(self.checkpoints / LATEST)
            agent = self._load_agent(self.checkpoints / latest["agent"])
            _restore_rng(self.checkpoints / latest["rng"])  # after the load, which draws weights
            if agent.num_timesteps != latest["steps"]:
                raise ValueError(f"{self.checkpoints}: the agent file does not match latest.json")
            self.record = {k: latest[k] for k in ("curve", "wall_time_s", "eval_time_s",
                                                  "checkpoint_time_s", "checkpoint_steps")}
        else:
            agent = self._new_agent()
            self.record = {"curve": [], "wall_time_s": 0.0, "eval_time_s": 0.0,
                           "checkpoint_time_s": 0.0, "checkpoint_steps": 0}
        self._clock = time.perf_counter() - self.record["wall_time_s"]
        return agent

    def run(self, resume: bool) -> dict:
        s = self.settings
        agent = self.open(resume)
        granularity = agent.step_granularity
        points = evaluation_points(s["steps"], s["eval_every"], granularity)
        if not self.record["curve"]:
            self._evaluate(agent)  # the untrained policy: for BGPS, the baseline

        bar = tqdm(total=points[-1], initial=agent.num_timesteps, unit="step", unit_scale=True,
                   dynamic_ncols=True, disable=None if self.progress else True,
                   desc=f"{s['method']} {s['swimmer']} {s['task']}")
        bar.set_postfix(eval_return=f"{self.record['curve'][-1]['return']:.2f}")
        final = None
        with bar:
            for target in points:
                if target <= agent.num_timesteps:
                    continue
                before = agent.num_timesteps
                agent.learn(target - before)
                last = target == points[-1]
                final = self._evaluate(agent, record=last)
                bar.update(agent.num_timesteps - before)
                bar.set_postfix(eval_return=f"{final['return']:.2f}")
                due = agent.num_timesteps - self.record["checkpoint_steps"] >= s["checkpoint_every"]
                if due and not last:
                    self._checkpoint(agent)
        if final is None:  # nothing left to learn (cannot happen from a checkpoint): replay only

            final = self._episode(agent, record=True)
        return self._finish(agent, final)

    def _elapsed(self) -> float:
        return time.perf_counter() - self._clock

    def _evaluate(self, agent, record: bool = False) -> dict:
        """One deterministic episode; appended to the curve, which is rewritten atomically."""
        start = time.perf_counter()
        result = self._episode(agent, record=record)
        self.add_evaluation(agent.num_timesteps, result, time.perf_counter() - start)
        return result

    def add_evaluation(self, steps: int, result: dict, seconds: float) -> None:
        """Append an evaluation episode's ``result`` (as :func:`run_episode` returns it) after
        ``steps`` steps, which took ``seconds``, to the curve; the curve is rewritten
        atomically."""
        self.record["eval_time_s"] += seconds
        if self.tensorboard is not None:
            self._log_scalars(steps, result)
        self.record["curve"].append({
            "steps": int(steps), "wall_time_s": round(self._elapsed(), 3),
            "return": result["return"], "distance_m": result["distance_m"],
            "penalty": result["penalty"]})
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=CURVE_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.record["curve"])
        atomic_write_text(self.out / CURVE, text.getvalue())

    def _log_scalars(self, steps: int, result: dict) -> None:
        """One evaluation in TensorBoard (SB3's and CleanRL's tags: ``eval/mean_reward``,
        ``charts/SPS``), flushed at once so that a killed run keeps what it logged."""
        from torch.utils.tensorboard import SummaryWriter  # tensorboard: only when asked for

        if self._writer is None:
            self._writer = SummaryWriter(str(self.tensorboard))
        w = self._writer
        w.add_scalar("eval/mean_reward", result["return"], steps)
        w.add_scalar("eval/distance_m", result["distance_m"], steps)
        w.add_scalar("eval/penalty", result["penalty"], steps)
        elapsed = self._elapsed()
        if steps and elapsed > 0:
            w.add_scalar("charts/SPS", steps / elapsed, steps)
        w.flush()

    def _checkpoint(self, agent, rng: bytes | None = None) -> None:
        """Agent and RNG files first, then ``latest.json`` naming them (the commit), then the
        older files are removed. ``rng``: the RNG file's content, if not the global RNGs'
        (:func:`rng_bytes`)."""
        start = time.perf_counter()
        self.checkpoints.mkdir(exist_ok=True)
        steps = int(agent.num_timesteps)
        names = {"agent": f"agent-{steps:010d}.ckpt", "rng": f"rng-{steps:010d}.pt"}
        agent.save_checkpoint(self.checkpoints / names["agent"])
        atomic_write_bytes(self.checkpoints / names["rng"], rng or rng_bytes())
        self.record["checkpoint_steps"] = steps
        self.record["checkpoint_time_s"] += time.perf_counter() - start
        self.record["wall_time_s"] = self._elapsed()
        write_json(self.checkpoints / LATEST, {"steps": steps, **names, **self.record})
        for path in self.checkpoints.iterdir():
            if path.name not in (LATEST, *names.values()):
                shutil.rmtree(path) if path.is_dir() else path.unlink()

    #: keep the final checkpoint (the run can be extended) instead of removing the checkpoints
    keep_final = False

    def _finish(self, agent, final: dict, rng: bytes | None = None) -> dict:
        """Policy, action sequence, the final checkpoint when kept (``rng``: its RNG file, if
        not the global RNGs', as for :meth:`_checkpoint`), then metrics.json (last), then the
        checkpoints go (unless kept)."""
        s, curve = self.settings, self.record["curve"]
        policy_file = self.method.policy_file
        agent.save_policy(self.out / policy_file)
        write_json(self.out / ACTIONS, {
            "actions": final["actions"].tolist(), "return": final["return"],
            "distance_m": final["distance_m"], "penalty": final["penalty"],
            "swimmer": s["swimmer"], "task": s["task"], "dt": DT, "steps": int(agent.num_timesteps),
            "units": "joint velocities (rad/s) as applied by the environment, one row per step",
            **({"variant": self.variant.to_dict()} if not self.variant.is_default else {}),
            **({"links": self.links} if self.links != LINKS else {})})
        bfg_return = self._episode(GaitPolicy(bfg(self.links)))["return"]
        optimum = Path(s["optimum_dir"]) / optimum_name(s["swimmer"], s["task"], self.links)
        optimal_return = None
        if optimum.is_file():
            optimal_return = self._episode(GaitPolicy(FourierGait.load(optimum)))["return"]
        best = max(curve, key=lambda row: row["return"])
        last = curve[-LAST_EVALUATIONS:]
        wall = self._elapsed()
        metrics = {
            "method": s["method"], "swimmer": s["swimmer"], "task": s["task"], "seed": s["seed"],
            **({"links": self.links} if self.links != LINKS else {}),
            "steps": int(agent.num_timesteps),
            "final_return": final["return"], "final_distance_m": final["distance_m"],
            "final_penalty": final["penalty"],
            "best_return": best["return"], "best_return_steps": best["steps"],
            "last_mean_return": sum(row["return"] for row in last) / len(last),
            "last_mean_evaluations": len(last),
            "bfg_return": bfg_return, "ratio_to_bfg": final["return"] / bfg_return,
            "optimal_return": optimal_return,
            "ratio_to_optimal": (None if optimal_return is None
                                 else final["return"] / optimal_return),
            "optimum_file": str(optimum) if optimal_return is not None else None,
            "steps_per_second": agent.num_timesteps / wall, "wall_time_s": wall,
            "eval_time_s": self.record["eval_time_s"],
            "checkpoint_time_s": self.record["checkpoint_time_s"],
            "n_evaluations": len(curve), "policy_file": policy_file,
            "population_size": self.population_size,
            "config": s, "hyperparameters": agent.hyperparameters(), "versions": versions(),
        }
        if self.keep_final:  # before metrics.json: a finished run always has its checkpoint
            self._checkpoint(agent, rng)
        write_json(self.out / METRICS, metrics)
        if not self.keep_final:
            shutil.rmtree(self.checkpoints, ignore_errors=True)
        if self._writer is not None:
            self._writer.close()
        return metrics


class _PopulationRun:
    """One population (one trial, for :func:`train`): its trials' sessions, from scratch or from
    checkpoints at one step."""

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
        done = [row for row in active if not points[row]]
        for row in done:  # killed after its final checkpoint, before metrics.json: replay only
            session, agent = self.sessions[row], population.sync(row)
            torch_state, numpy_state = population.rng_state(row)
            results[row] = session._finish(agent, session._episode(agent, record=True),
                                           rng_bytes(numpy_state, torch_state))
        if done:
            active = [row for row in active if points[row]]
            if not active:
                return results
            population.keep(active)
        alone = len(self.sessions) == 1
        bar = tqdm(total=sum(points[t][-1] for t in active), unit="step", unit_scale=True,
                   initial=int(population.num_timesteps.sum()), dynamic_ncols=True,
                   disable=None if self.progress else True,
                   desc=(f"{s0['method']} {s0['swimmer']} {s0['task']}" if alone else
                         f"{len(active)} trials, {s0['swimmer']} {s0['task']}"))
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
                            f"not finite); this trial stopped"
                            + ("" if alone else ", the others go on"))}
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
                if alone:
                    last = self.sessions[0].record["curve"][-1]["return"]
                    bar.set_postfix(eval_return=f"{last:.2f}")
                else:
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
