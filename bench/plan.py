"""The plan: a config's jobs, each with the file whose presence means it is finished.

With a ``[robustness]`` section the plan adds, per problem, a learn job for every robustness
learner and seed trained with domain randomisation (``perturbation`` in its params, in a ``-dr``
run folder; PPO/BGPS ones train in populations of their own, each agent drawing its single run's
disturbances), and one ``robustness`` job per method (controllers; learners nominal and DR, per
seed) and setting: its held-out episodes, in one result file.

With ``[sensitivity]`` in the config, the key cells' jobs are planned again for every protocol
variant, those it changes (:meth:`swimbench.variants.Variant.acts_on`: a learn job's method on its
problem, any other job's problem; normalised observations change only the paper's PPO and BGPS
trials, the others are the default's): the same jobs with `` [NAME]`` after their keys (and their
dependencies', but for those on a job left out, which are on the default protocol's),
``params["variant"]`` (the name: their results go under ``variants/NAME/``, :meth:`Job.root`) and
``params["protocol"]`` (the :class:`swimbench.variants.Variant` they run under). A population
holds one protocol variant and one perturbation (:func:`shares_population`).

A learning cell runs the seeds :meth:`swimbench.bench.config.BenchConfig.seeds_of` gives it (the
grid's, or more for a cell of ``learn.cell_seeds`` or of the results directory's seeds file, which
the runner merges in first); the robustness track and the variants keep the grid's seeds.

With ``links`` in the config, the grid is planned once per link count: three links as above (the
same keys and params as a config without the key), every other count N with its problem tag
``{swimmer}-{task}-links{N}`` in the keys (``learn low-distance-links4 ppo seed0``), and
``params["links"]`` = N (every job's swimmer) and ``params["links_dir"]`` (``links{N}``: its
results go under that sub-tree, :meth:`Job.root`). A population holds one link count."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from swimbench import methods as registry
from swimbench.bench import layout
from swimbench.bench.config import BenchConfig
from swimbench.io import read_json
from swimbench.protocol import LINKS, links_tag

PRIORITY = {"fourier": 0, "ceiling": 1, "evaluate": 2, "learn": 3, "ceiling-check": 4,
            "robustness": 5}


@dataclass
class Job:
    """One unit of work. ``key`` is unique and readable; ``deps`` are keys of jobs it needs."""

    key: str
    kind: str
    swimmer: str
    task: str
    params: dict = field(default_factory=dict)
    deps: tuple[str, ...] = ()

    @property
    def links(self) -> int:
        """The link count of the job's swimmer (``params["links"]``; absent: three)."""
        return self.params.get("links", LINKS)

    def root(self, out) -> Path:
        """The results directory this job writes into: ``out``, or its variant's or its link
        count's sub-tree."""
        name, tree = self.params.get("variant"), self.params.get("links_dir")
        if tree is not None:
            return Path(out) / tree
        return Path(out) if name is None else layout.variant_dir(out, name)

    def local(self) -> "Job":
        """This job as seen from :meth:`root`: the same job without ``params["variant"]`` and
        ``params["links_dir"]`` (its members too), so that its paths under ``root`` are those of
        the top-level layout (``params["links"]`` stays: the runners read it)."""
        p = {k: v for k, v in self.params.items() if k not in ("variant", "links_dir")}
        if self.kind == "population":
            p["members"] = [m.local() for m in p["members"]]
        return Job(self.key, self.kind, self.swimmer, self.task, p, self.deps)

    def output(self, out) -> Path:
        """The file whose presence means this job is finished."""
        out = self.root(out)
        p = self.params
        if self.kind == "fourier":
            return layout.fourier_path(out, self.swimmer, self.task, p["harmonics"], self.links)
        if self.kind == "ceiling":
            return layout.ceiling_path(out, self.swimmer, self.task, self.links)
        if self.kind == "ceiling-check":
            return layout.ceiling_check_path(out, self.swimmer, self.task, self.links)
        if self.kind == "evaluate":
            return layout.evaluation_path(out, p["method"], self.swimmer, self.task)
        if self.kind == "robustness":
            return layout.robustness_path(out, self.swimmer, self.task, p["method"],
                                          p["setting"], p["seed"], p["dr"])
        return layout.run_dir(out, self.swimmer, self.task, p["method_id"], p["seed"],
                              dr=bool(p.get("perturbation"))) / "metrics.json"

    def done(self, out) -> bool:
        if self.kind == "population":
            return all(m.done(out) for m in self.params["members"])
        if self.kind == "ceiling-check" and self.output(out).exists():
            # done for the methods it compared, with the seed counts of the cells that have more
            # than the grid's; added methods or added seeds check again
            record = read_json(self.output(out))
            seeds = record.get("cell_seeds", {})
            return set(self.params["methods"]) <= set(record.get("methods", [])) and all(
                seeds.get(m, 0) >= n for m, n in self.params.get("cell_seeds", {}).items())
        return self.output(out).exists()


def shares_population(job: Job) -> tuple | None:
    """The key under which learn jobs may train together in one population (one population
    class and settings, problem, budget, swimmers per agent, perturbation, protocol variant and
    link count:
    the registry's ``population_group`` and ``population_envs``; PPO/BGPS agents step two
    swimmers each, the tuned ones four), or None for a job that trains alone (a learner without
    a population, and domain-randomised trials of a learner whose population does not draw each
    agent's own disturbances)."""
    p = job.params
    method = registry.get(p["method"]) if job.kind == "learn" else None
    if method is None or method.population_group is None:
        return None
    kind = method.population_group
    perturbation = p.get("perturbation") or None
    if method.population_envs is not None and p["n_envs"] not in (None, method.population_envs):
        return None
    if perturbation and not method.perturbed_population:
        return None
    return (kind, job.swimmer, job.task, p["steps"], p["eval_every"], p["checkpoint_every"],
            p["n_envs"], None if perturbation is None else tuple(sorted(perturbation.items())),
            p.get("variant"), job.links)


def population(members: list[Job]) -> Job:
    """One job that trains ``members`` (learn jobs with one :func:`shares_population` key) as one
    batched population; it is done when every member is."""
    first = members[0]
    protocol = {k: first.params[k] for k in ("variant", "protocol", "links", "links_dir")
                if k in first.params}
    tag = f"{first.swimmer}-{first.task}{links_tag(first.links)}"
    return Job(f"population {tag} of {len(members)} ({first.key.split(' ', 2)[2]}, ...)",
               "population", first.swimmer, first.task,
               {"members": list(members), "steps": sum(m.params["steps"] for m in members),
                **protocol},
               deps=tuple(sorted({d for m in members for d in m.deps})))


def _acts_on(variant, job: Job) -> bool:
    """Whether ``variant`` changes this job of its grid: a learn job's method, any other job's
    problem (:meth:`swimbench.variants.Variant.acts_on`)."""
    return variant.acts_on(job.swimmer, job.task,
                           job.params["method"] if job.kind == "learn" else None)


def _under(job: Job, name: str, variant, kept: set[str]) -> Job:
    """A job of a variant's grid, as the plan holds it (the module docstring). A learn job runs
    under the variant as its learner takes it (:meth:`~swimbench.variants.Variant.for_learner`).
    A dependency on a job the variant leaves out (not in ``kept``) is one on the default
    protocol's, the same trials; the ceiling check compares their policies too
    (``default_methods``), as they are scored against this variant's ceiling."""
    protocol = variant.for_learner(job.params["method"]) if job.kind == "learn" else variant
    params = {**job.params, "variant": name, "protocol": protocol}
    if job.kind == "ceiling-check":
        params["default_methods"] = variant.left_to_default(job.swimmer, job.task,
                                                            job.params["methods"])
    return Job(f"{job.key} [{name}]", job.kind, job.swimmer, job.task, params,
               deps=tuple(f"{d} [{name}]" if d in kept else d for d in job.deps))


def plan(config: BenchConfig) -> list[Job]:
    """Every job of a config, optimisations first (see the module docstring); then, kind by
    kind, those of its protocol variants."""
    jobs = []
    for links in config.links:  # three links: the top level, as without the key
        jobs += _grid(config.for_links(links))
    for name, variant in config.variants.items():  # the jobs it changes (three links only)
        grid = [job for job in _grid(config.for_variant(name)) if _acts_on(variant, job)]
        kept = {job.key for job in grid}
        jobs += [_under(job, name, variant, kept) for job in grid]
    return sorted(jobs, key=lambda j: PRIORITY[j.kind])  # stable within a kind


def _grid(config: BenchConfig) -> list[Job]:
    """The jobs of one grid (one protocol, one link count), in an order the sort of :func:`plan`
    keeps."""
    jobs: list[Job] = []
    opt, learn = config.optimise, config.learn
    count = config.link_count
    links = {} if count == LINKS else {"links": count,
                                       "links_dir": layout.links_dir("", count).name}
    for swimmer, task in config.problems:
        tag = f"{swimmer}-{task}{links_tag(count)}"
        fourier_keys = {}
        previous = None
        for n in config.harmonics_needed:
            key = f"fourier {tag} h{n}"
            jobs.append(Job(key, "fourier", swimmer, task,
                            {"harmonics": n, "starts": opt.starts, "refine": opt.refine,
                             "warm_from": previous},
                            deps=(fourier_keys[previous],) if previous else ()))
            fourier_keys[n], previous = key, n
        optimal_dep = (fourier_keys[opt.harmonics],) if opt.harmonics in fourier_keys else ()
        if opt.ceiling:
            jobs.append(Job(f"ceiling {tag}", "ceiling", swimmer, task,
                            {"harmonics": list(fourier_keys)}, deps=tuple(fourier_keys.values())))
        for method in config.methods:  # the controllers: BFG, the Optimal-N gait, plug-ins
            if registry.get(method).learned:
                continue
            on_optimal = method == registry.OPTIMAL.id
            jobs.append(Job(f"evaluate {tag} {method}", "evaluate", swimmer, task,
                            {"method": method, **({"harmonics": opt.harmonics} if on_optimal
                                                  else {})},
                            deps=optimal_dep if on_optimal else ()))
        learn_keys = []
        for method_id in layout.method_ids(config):
            if not layout.is_learned(method_id):
                continue
            method = registry.get(method_id).id
            for seed in config.seeds_of(swimmer, task, method_id):
                key = f"learn {tag} {method_id} seed{seed}"
                learn_keys.append(key)
                jobs.append(Job(key, "learn", swimmer, task, {
                    "method_id": method_id, "method": method, "seed": seed,
                    "action_range": layout.action_range(method_id),
                    "harmonics": opt.harmonics, "steps": learn.steps_for(method),
                    "eval_every": learn.eval_every, "checkpoint_every": learn.checkpoint_every,
                    "n_envs": learn.n_envs},
                    deps=optimal_dep if registry.get(method).on_optimal else ()))
        if opt.ceiling and opt.ceiling_from_policies and learn_keys:
            learned = [m for m in layout.method_ids(config) if layout.is_learned(m)]
            more = {m: n for m in learned  # the cells with more seeds: checked again for them
                    if (n := len(config.seeds_of(swimmer, task, m))) > len(config.seeds)}
            jobs.append(Job(f"ceiling-check {tag}", "ceiling-check", swimmer, task,
                            {"harmonics": list(fourier_keys), "methods": learned,
                             **({"cell_seeds": more} if more else {})},
                            deps=(f"ceiling {tag}", *learn_keys)))
        if config.robustness is not None:
            jobs += _robustness_jobs(config, swimmer, task, optimal_dep,
                                     {j.key: j for j in jobs if j.kind == "learn"})
    if links:  # every job of an N-link grid: its swimmer's count and its sub-tree
        jobs = [Job(j.key, j.kind, j.swimmer, j.task, {**j.params, **links}, j.deps)
                for j in jobs]
    return jobs


def _robustness_jobs(config: BenchConfig, swimmer: str, task: str,
                     optimal_dep: tuple[str, ...], grid: dict[str, Job]) -> list[Job]:
    """The robustness track of one problem: the domain-randomised trials (each the grid's trial
    of its learner and seed, ``grid`` by key, with the track's disturbances), then one evaluation
    job per method, (trial,) and setting. The nominal setting is deterministic: one episode."""
    rob, tag = config.robustness, f"{swimmer}-{task}"
    jobs, evaluated = [], []  # evaluated: (method, seed, dr, deps)
    for method in rob.controllers:
        evaluated.append((method, None, False, () if method == registry.BFG.id else optimal_dep))
    for method_id in rob.learners:
        for seed in config.seeds:
            nominal = grid[f"learn {tag} {method_id} seed{seed}"]
            dr_job = Job(f"learn {tag} {method_id} dr seed{seed}", "learn", swimmer, task,
                         {**nominal.params, "perturbation": rob.dr_perturbation},
                         deps=nominal.deps)
            jobs.append(dr_job)
            evaluated.append((method_id, seed, False, (nominal.key,)))
            evaluated.append((method_id, seed, True, (dr_job.key,)))
    for method, seed, dr, deps in evaluated:
        trial = (" dr" if dr else "") + ("" if seed is None else f" seed{seed}")
        for setting, perturbation in rob.settings:
            seeds = rob.episode_seeds[:1] if perturbation is None else rob.episode_seeds
            jobs.append(Job(f"robustness {tag} {method}{trial} {setting}", "robustness",
                            swimmer, task, {
                                "method": method, "seed": seed, "dr": dr, "setting": setting,
                                "perturbation": perturbation, "episode_seeds": list(seeds),
                                "steps": rob.steps, "harmonics": config.optimise.harmonics,
                                "horizon": rob.mpc_horizon}, deps=deps))
    return jobs
