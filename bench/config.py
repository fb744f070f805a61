"""Experiment configs: the TOML files in ``configs/`` that say which trials ``swimbench bench``
runs.

A config names the grid (swimmers x tasks x links x methods x seeds) and the budgets. Every key is
checked: an unknown key, an unknown method or a bad value raises :class:`ConfigError` with one line
naming the file and the key, which the CLI prints as ``swimbench: error: ...`` (exit code 2).

A file names everything it runs: an empty or truncated file is an error, not the default grid.
A file may instead build on another with ``extends = "paper.toml"`` (a path relative to it): the
other file's keys first, its own on top, table by table. :data:`REQUIRED` lists what must be named;
``learn.checkpoint_every``, ``learn.n_envs`` and ``learn.population_size`` may be left out.
(:func:`from_dict`, the Python API, fills the defaults below for any key not given.)

Schema (``configs/paper.toml`` is the paper's grid)::

    name = "paper"                        # a label for the report
    swimmers = ["low", "high"]            # fluids
    tasks = ["distance", "energy"]
    seeds = 5                             # seeds 0..4, or an explicit list [0, 3, 7]
    methods = ["bfg", "optimal", "ppo", "phase-ddpg", "bgps", "bgps-optimal"]
    links = 3                             # optional: the swimmers' link count, 3 to 6, or a list
                                          # [3, 4, 5] (default: 3, the benchmark's)

    [optimise]
    harmonics = 3                         # N of the Optimal-N gait (a method and a BGPS baseline)
    sweep = [1, 2, 3, 4, 5]               # harmonics for the report's optimisation page ([] none)
    starts = 32                           # starts per Fourier solve (default: the optimiser's, 32)
    refine = 3                            # optional: best optima copied and swept in omega per
                                          # round (default: the optimiser's, 3; 0: none)
    ceiling = true                        # solve the free-form optimal-control ceiling
    ceiling_from_policies = true          # re-solve the ceiling from a policy that beats it

    [learn]
    steps = 2_500_000                     # environment steps per learning trial
    eval_every = 25_000                   # steps between deterministic evaluations (curve.csv)
    checkpoint_every = 250_000            # steps between checkpoints (resume points)
    action_ranges = [0.6, 0.3, 0.2, 0.15, 0.1]   # BGPS residual bound |pi_RL| <= r, rad/s
    n_envs = 16                           # optional: swimmers per trial (the learner's default)
    population_size = 32                  # optional: PPO/BGPS trials trained together (1: alone)
    budgets = { trpo = 1_000_000 }        # optional: steps per trial of these learners instead
                                          # of `steps` (a grid too costly for the machine at the
                                          # common budget runs at the one its settings were
                                          # tuned for; the table's column says so)
    cell_seeds = { "low-distance ppo" = 10 }  # optional: cells with more seeds than `seeds`
                                          # ("PROBLEM METHOD-ID" = their seed count)

    [seeding]                             # optional: more seeds where a verdict is undecided
    max_seeds = 10                        # a cell's seeds at most, the grid's included (<= 10)
    step = 5                              # seeds added to such a cell per round
    methods = ["ppo", "bgps"]             # optional: the learners whose cells it may extend
                                          # (default: every learning method of `methods`)

    [sensitivity]                         # optional: the key cells again under protocol variants
    methods = ["bfg", "optimal", "ppo", "bgps"]   # optional: which of `methods` (default: all)
    action_ranges = [0.6, 0.15]           # optional: which of learn.action_ranges (default: all)
    ceiling = true                        # optional: each variant's own ceiling (default:
                                          # optimise.ceiling)
    [sensitivity.variants]                # named variants (swimbench.variants.Variant fields)
    "joint-0.8" = { alpha_max = 0.8 }     # a name with a dot is quoted (TOML nests bare dots)
    buoyant = { link_density = 1.0 }

Under ``[sensitivity]`` every variant runs the key cells (those methods and action ranges, the same
seeds and budgets) in its own sub-tree of the results (``variants/NAME/``,
:mod:`swimbench.bench.layout`), with its own Optimal-N gait and ceiling: the references every score
is divided by are solved again under each variant. It runs them on the problems it changes
(:meth:`swimbench.variants.Variant.acts_on`: a link density only the high-Re ones, a penalty form
only the energy task), and of the learners those it changes (normalised observations: the paper's
PPO and BGPS, whose networks take them; the other learners keep their own inputs); elsewhere its
results are the default protocol's, bit for bit, and are read from there. The harmonic sweep is not
run again (it is the optimisation page's, not a key cell), so a variant's ceiling is warm-started
from its Optimal-N optima and the box loops. A variant must change something in the grid (a link
density needs the high-Re swimmer, a penalty form the energy task, normalised observations a
PPO/BGPS learner) and must leave BFG playable (BFG is every verdict's reference and BGPS's
baseline): otherwise the config is refused before any work, naming the variant and the limit BFG
would cross.

With ``links`` naming counts other than three, the whole grid (optima, ceiling, gaits, learners)
is run again for each N on an N-link swimmer (:mod:`swimbench.bench.plan`), in its own sub-tree
``links{N}/`` of the results (:func:`swimbench.bench.layout.links_dir`), laid out as the top level;
the three-link grid is the top level itself, as in every config without the key. ``bfg`` is the
N-link serpenoid, ``optimal`` the Fourier-N optimum in every joint, a BGPS baseline the N-link one.
The robustness track, the sensitivity study, the seeding rule, ``learn.cell_seeds`` and plug-in
controllers are three-link only: a config that combines them with another link count is refused
(one line).

Methods: any id of the registry (:mod:`swimbench.methods`, plug-ins included): ``bfg`` (the
paper's gait, no learning), ``optimal`` (the Fourier-N optimum, no learning), ``ppo`` and
``phase-ddpg`` (from scratch), ``bgps`` (residual on BFG, one trial per action range) and
``bgps-optimal`` (residual on the Optimal-N gait); and the fair fight's library learners at the
RL Baselines3 Zoo's Swimmer settings (``configs/fairfight.toml`` adds them to the paper's grid, in
the same results directory). A ranged method (the registry's ``ranged``) has one trial and column
per action range.

**Seeds per cell.** A cell (one problem, one learning method id) runs the grid's ``seeds``; one
named in ``learn.cell_seeds`` runs more: the grid's seeds, then the smallest seeds not among them,
up to its count (5 seeds ``0..4`` and a count of 8: ``0..7``). The ``[seeding]`` rule adds seeds
the same way, to the cells whose verdicts are undecided, and writes them into the results
directory (:data:`swimbench.bench.layout.SEEDS_FILE`), not into the config: every bench on that
directory plans them (:meth:`BenchConfig.with_added_seeds`), and the report reads them.
The rule itself is :mod:`swimbench.seeding` (it judges the verdicts, which this layer does not
read). The robustness track and the sensitivity study's protocol variants keep the grid's seeds
(their comparisons are seed for seed). ``[seeding]`` decides what a bench adds, not what a
finished trial is, so a directory made without it takes a config with it.

The robustness track is an optional section (``configs/robustness.toml``; every key required when
the section is there)::

    [robustness]
    perturbations = ["start", "action_noise", "mismatch", "shove"]  # swimbench.perturbations
    levels = [0.1, 0.25, 0.5]             # each perturbation alone at each level; the nominal
                                          # (unperturbed) setting is always evaluated too
    episodes = 20                         # held-out episodes per method, training seed and setting
    first_seed = 1_000_000                # their reset seeds: first_seed .. first_seed + episodes - 1
    steps = 1000                          # episode length of every robustness evaluation
    controllers = ["bfg", "optimal", "tracking", "mpc"]
    mpc_horizon = 10                      # MPC plans over this many steps
    learners = ["ppo", "bgps:0.15", "bgps-optimal:0.15"]  # method ids of the grid
    dr_level = 0.25                       # domain randomisation: every perturbation at this level

Controllers: ``bfg`` and ``optimal`` (the BFG and Optimal-N gaits replayed open loop by time),
``tracking`` (the Optimal-N gait tracked by shape feedback, :class:`swimbench.tracking.ShapeTracker`)
and ``mpc`` (receding-horizon IPOPT on the nominal model, :mod:`swimbench.optim.mpc`, the
Optimal-N gait as reference). Each learner is scored twice: the grid's own trials (trained
nominally) and trials of the same method and seeds trained with domain randomisation (every listed
perturbation at ``dr_level`` at once). Training draws its disturbances from generators seeded by
the trial's seed, so the held-out evaluation seeds must differ from every training seed (checked).
The nominal setting is deterministic: it is played once (one episode), not ``episodes`` times.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from swimbench import methods as registry
from swimbench.checks import is_finite_number, is_int
from swimbench.gaits import MAX_HARMONICS
from swimbench.perturbations import LEVELS, Perturbation
from swimbench.protocol import (EPISODE_STEPS, LEARN_STEPS, LINK_COUNTS, LINKS, MAX_ACTION_RANGE,
                                SWIMMERS, TASKS)
from swimbench.variants import NAME, Variant


#: the robustness track's disturbances (:class:`swimbench.perturbations.Perturbation`'s fields)
PERTURBATIONS = tuple(f.name for f in fields(Perturbation))
#: the robustness track's controllers (optimisation side; see the module docstring): the two
#: replayed gaits of the registry, the shape tracker and MPC
CONTROLLERS = (registry.BFG.id, registry.OPTIMAL.id, "tracking", "mpc")
#: the robustness controllers that play or track the Optimal-N gait
OPTIMAL_CONTROLLERS = CONTROLLERS[1:]
#: the ``[seeding]`` rule's cap: no cell gets more seeds than this from it (issue 28: "up to 10
#: per cell"; a bound on the compute and on how far the rule's adaptive looks can go)
MAX_CELL_SEEDS = 10
#: the largest seed count of the grid (``seeds``) and of one cell (``learn.cell_seeds``)
MAX_SEEDS = 1000
#: the largest MPC horizon, swimbench.optim.mpc.MAX_HORIZON (written out: this module imports the
#: core only; a test holds the two equal)
MAX_MPC_HORIZON = 200


class ConfigError(ValueError):
    """A config file that cannot be used; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class OptimiseSettings:
    harmonics: int = 3
    sweep: tuple[int, ...] = (1, 2, 3, 4, 5)
    starts: int = 32  # the optimiser's default, swimbench.optim.fourier.STARTS (a test holds it)
    refine: int = 3   # the optimiser's default, swimbench.optim.fourier.REFINE (a test holds it)
    ceiling: bool = True
    ceiling_from_policies: bool = True


@dataclass(frozen=True)
class LearnSettings:
    steps: int = LEARN_STEPS
    eval_every: int = 25_000
    checkpoint_every: int | None = None
    action_ranges: tuple[float, ...] = (0.6, 0.3, 0.2, 0.15, 0.1)
    n_envs: int | None = None
    population_size: int = 32
    budgets: tuple[tuple[str, int], ...] = ()
    #: ("PROBLEM METHOD-ID", seed count) of the cells with more seeds than the grid's
    cell_seeds: tuple[tuple[str, int], ...] = ()

    def steps_for(self, method: str) -> int:
        """Steps per trial of a method (its entry of ``budgets``, else ``steps``)."""
        return dict(self.budgets).get(registry.get(method).id, self.steps)


@dataclass(frozen=True)
class RobustnessSettings:
    """The robustness track (see the module docstring)."""

    perturbations: tuple[str, ...] = PERTURBATIONS
    levels: tuple[float, ...] = LEVELS[1:]
    episodes: int = 20
    first_seed: int = 1_000_000
    steps: int = EPISODE_STEPS
    controllers: tuple[str, ...] = CONTROLLERS
    mpc_horizon: int = 10
    learners: tuple[str, ...] = (registry.PPO.id, registry.BGPS.column(0.15),
                                 registry.BGPS_OPTIMAL.column(0.15))
    dr_level: float = 0.25

    @property
    def episode_seeds(self) -> tuple[int, ...]:
        """The held-out reset seeds, one per episode."""
        return tuple(range(self.first_seed, self.first_seed + self.episodes))

    @property
    def settings(self) -> list[tuple[str, dict | None]]:
        """(name, perturbation) of every evaluated setting: ``("nominal", None)`` first, then
        each perturbation alone at each level, ``("shove-0.25", {"shove": 0.25})``."""
        return [("nominal", None)] + [(f"{p}-{level:g}", {p: level})
                                      for p in self.perturbations for level in self.levels]

    @property
    def dr_perturbation(self) -> dict:
        """The domain-randomised learners' training disturbances."""
        return {p: self.dr_level for p in self.perturbations}

    def to_dict(self) -> dict:
        return {"perturbations": list(self.perturbations), "levels": list(self.levels),
                "episodes": self.episodes, "first_seed": self.first_seed, "steps": self.steps,
                "controllers": list(self.controllers), "mpc_horizon": self.mpc_horizon,
                "learners": list(self.learners), "dr_level": self.dr_level}


@dataclass(frozen=True)
class SensitivitySettings:
    """``[sensitivity]``: the key cells (``methods`` with BGPS at ``action_ranges``, and the
    ceiling if ``ceiling``) run again under each of ``variants``, (name, variant) pairs in the
    file's order."""

    variants: tuple[tuple[str, Variant], ...]
    methods: tuple[str, ...]
    action_ranges: tuple[float, ...]
    ceiling: bool

    def to_dict(self) -> dict:
        return {"methods": list(self.methods), "action_ranges": list(self.action_ranges),
                "ceiling": self.ceiling,
                "variants": {name: v.changes() for name, v in self.variants}}


@dataclass(frozen=True)
class SeedingSettings:
    """``[seeding]``: after a bench, every cell of ``methods`` read by an undecided verdict gets
    ``step`` more seeds, up to ``max_seeds`` (:data:`MAX_CELL_SEEDS` at most), and the bench runs
    again, until a round adds nothing (:mod:`swimbench.seeding`)."""

    max_seeds: int = MAX_CELL_SEEDS
    step: int = 5
    #: the learning methods (registry ids) whose cells it may extend; default: the config's
    methods: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"max_seeds": self.max_seeds, "step": self.step, "methods": list(self.methods)}


def cell_key(swimmer: str, task: str, method_id: str) -> str:
    """A cell's name in ``learn.cell_seeds`` and the seeds file: ``"low-distance bgps:0.15"``."""
    return f"{swimmer}-{task} {method_id}"


def parse_cell_key(key: str) -> tuple[str, str, str]:
    """(swimmer, task, method id) of a cell's name (:func:`cell_key`; swimmer names hold no
    dash)."""
    problem, _, method_id = key.partition(" ")
    swimmer, _, task = problem.partition("-")
    return swimmer, task, method_id


def extend_seeds(seeds: tuple[int, ...], count: int) -> tuple[int, ...]:
    """``seeds``, then the smallest non-negative seeds not among them, ``count`` in all."""
    out, k = list(seeds[:count]), 0
    while len(out) < count:
        if k not in seeds:
            out.append(k)
        k += 1
    return tuple(out)


@dataclass(frozen=True)
class BenchConfig:
    """A validated experiment config. ``source`` is the file it came from (for messages).
    ``variant`` is the protocol its grid runs under (``None``: the default; set only on the
    grids :meth:`for_variant` derives)."""

    name: str
    swimmers: tuple[str, ...]
    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    optimise: OptimiseSettings = field(default_factory=OptimiseSettings)
    learn: LearnSettings = field(default_factory=LearnSettings)
    robustness: RobustnessSettings | None = None
    source: str = "<config>"
    sensitivity: SensitivitySettings | None = None
    variant: Variant | None = None
    seeding: SeedingSettings | None = None
    #: ("PROBLEM METHOD-ID", seed count) that the ``[seeding]`` rule added in the results
    #: directory (its seeds file; set by :meth:`with_added_seeds`, never in ``to_dict``)
    added_seeds: tuple[tuple[str, int], ...] = ()
    links: tuple[int, ...] = (LINKS,)
    """the swimmers' link counts, each a grid of its own (three: the top level of the results)"""

    def seeds_of(self, swimmer: str, task: str, method_id: str) -> tuple[int, ...]:
        """The seeds of one learning cell: the grid's, or more (``learn.cell_seeds`` and the
        seeds the rule added, the larger count; :func:`extend_seeds`)."""
        key = cell_key(swimmer, task, method_id)
        count = max(len(self.seeds), dict(self.learn.cell_seeds).get(key, 0),
                    dict(self.added_seeds).get(key, 0))
        return extend_seeds(self.seeds, count)

    def learn_cells(self) -> list[str]:
        """The names (:func:`cell_key`) of every learning cell of the grid."""
        columns = [registry.get(m).column(r) for m in self.methods if registry.get(m).learned
                   for r in (self.learn.action_ranges if registry.get(m).ranged else (None,))]
        return [cell_key(s, t, m) for s, t in self.problems for m in columns]

    def with_added_seeds(self, added: dict, source: str) -> "BenchConfig":
        """This grid with the seed counts ``added`` ({"PROBLEM METHOD-ID": count}, the seeds
        file ``source``) on top (a cell keeps the larger of its counts). Raises
        :class:`ConfigError` for a cell that is not a learning cell of the grid or a count that
        is not more than its seeds."""
        if not isinstance(added, dict):
            raise ConfigError(f"{source}: cells must be a table of cell = seed count")
        cells = set(self.learn_cells())
        for key, count in added.items():
            if key not in cells:
                raise ConfigError(f"{source}: {key!r} is not a learning cell of the grid "
                                  f"(\"PROBLEM METHOD-ID\", e.g. \"low-distance ppo\")")
            if not is_int(count) or not len(self.seeds) < count <= MAX_SEEDS:
                raise ConfigError(f"{source}: {key}: the seed count must be an integer from "
                                  f"{len(self.seeds) + 1} to {MAX_SEEDS}, got {count!r}")
        merged = dict(self.added_seeds)
        for key, count in added.items():
            merged[key] = max(merged.get(key, 0), count)
        return replace(self, added_seeds=tuple(sorted(merged.items())))

    def for_links(self, links: int) -> "BenchConfig":
        """The grid of one link count: this config with ``links`` alone."""
        if links not in self.links:
            raise ValueError(f"{self.source}: links = {links} is not in links {list(self.links)}")
        return replace(self, links=(links,))

    @property
    def link_count(self) -> int:
        """The link count of a one-count grid (:meth:`for_links`)."""
        if len(self.links) != 1:
            raise ValueError(f"{self.source}: a grid of links {list(self.links)}, not one count")
        return self.links[0]

    @property
    def variants(self) -> dict[str, Variant]:
        """The ``[sensitivity]`` variants by name ({} without one)."""
        return dict(self.sensitivity.variants) if self.sensitivity else {}

    def key_cells(self) -> "BenchConfig":
        """The grid of the ``[sensitivity]`` key cells under the default protocol: its methods
        and action ranges, its ceiling setting, no harmonic sweep and no robustness track (what
        every variant runs)."""
        sens = self.sensitivity
        if sens is None:
            raise ValueError(f"{self.source}: no [sensitivity] section")
        return replace(self, methods=sens.methods, sensitivity=None, robustness=None,
                       seeding=None, added_seeds=(),  # protocols compared on the grid's seeds
                       learn=replace(self.learn, action_ranges=sens.action_ranges,
                                     cell_seeds=()),
                       optimise=replace(self.optimise, sweep=(), ceiling=sens.ceiling))

    def for_variant(self, name: str) -> "BenchConfig":
        """The grid one variant runs: :meth:`key_cells` under that variant."""
        if name not in self.variants:
            raise ValueError(f"{self.source}: no variant {name!r} in [sensitivity.variants]")
        return replace(self.key_cells(), name=f"{self.name} [{name}]",
                       variant=self.variants[name])

    @property
    def problems(self) -> list[tuple[str, str]]:
        """(swimmer, task) pairs, swimmers outermost."""
        return [(s, t) for s in self.swimmers for t in self.tasks]

    @property
    def harmonics_needed(self) -> tuple[int, ...]:
        """Every N for which a Fourier-N optimum is solved: the sweep plus the Optimal-N gait."""
        wanted = set(self.optimise.sweep)
        gait_controllers = set(OPTIMAL_CONTROLLERS) & set(
            self.robustness.controllers if self.robustness else ())
        on_optimal = any(m == registry.OPTIMAL.id or registry.get(m).on_optimal
                         for m in self.methods)
        if on_optimal or self.optimise.ceiling or gait_controllers:
            wanted.add(self.optimise.harmonics)
        return tuple(sorted(wanted))

    def to_dict(self) -> dict:
        """Plain form written beside the results (``bench.json``); :func:`from_dict` inverts it."""
        return {"name": self.name, "swimmers": list(self.swimmers), "tasks": list(self.tasks),
                "seeds": list(self.seeds), "methods": list(self.methods),
                "optimise": {"harmonics": self.optimise.harmonics,
                             "sweep": list(self.optimise.sweep), "starts": self.optimise.starts,
                             "refine": self.optimise.refine,
                             "ceiling": self.optimise.ceiling,
                             "ceiling_from_policies": self.optimise.ceiling_from_policies},
                "learn": {k: v for k, v in {
                    "steps": self.learn.steps, "eval_every": self.learn.eval_every,
                    "checkpoint_every": self.learn.checkpoint_every,
                    "action_ranges": list(self.learn.action_ranges),
                    "n_envs": self.learn.n_envs,
                    "population_size": self.learn.population_size,
                    "budgets": dict(self.learn.budgets) or None,
                    "cell_seeds": dict(self.learn.cell_seeds) or None}.items()
                    if v is not None},
                # only when set, so that the bench.json of a grid without it is unchanged
                **({"robustness": self.robustness.to_dict()} if self.robustness else {}),
                **({"sensitivity": self.sensitivity.to_dict()} if self.sensitivity else {}),
                **({"seeding": self.seeding.to_dict()} if self.seeding else {}),
                **({"links": list(self.links)} if self.links != (LINKS,) else {})}


#: What a config file must say (a file is complete by itself, or through ``extends``); the
#: optional keys (``learn.checkpoint_every``, ``learn.n_envs``, ``learn.population_size``) change
#: how trials run, not which.
REQUIRED = {"": ("name", "swimmers", "tasks", "seeds", "methods", "optimise"),
            "optimise": ("harmonics", "sweep", "starts", "ceiling", "ceiling_from_policies"),
            "learn": ("steps", "eval_every", "action_ranges"),
            "robustness": ("perturbations", "levels", "episodes", "first_seed", "steps",
                           "controllers", "mpc_horizon", "learners", "dr_level")}


def _read_toml(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """A config file's tables, with ``extends = "OTHER.toml"`` (relative to the file) resolved:
    the other file's keys first, this file's on top (table by table)."""
    if path.resolve() in chain:
        raise ConfigError(f"{path}: extends itself (through {' -> '.join(map(str, chain))})")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read config: {err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(f"{path}: extends must name a config file, got {base!r}")
    merged = _read_toml(path.parent / base, chain + (path.resolve(),))
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _require_complete(data: dict, source: str) -> None:
    """An empty or truncated file must not run a default grid: every key of :data:`REQUIRED`
    is named (``[learn]`` only when a method learns)."""
    learns = any(registry.get(m).learned for m in data.get("methods", ()) if isinstance(m, str))
    for table, keys in REQUIRED.items():
        if table == "learn" and not learns or table == "robustness" and table not in data:
            continue
        where = data if not table else data.get(table)
        if table and not isinstance(where, dict):
            raise ConfigError(f"{source}: missing section [{table}] (a config names everything "
                              f"it runs, or extends another: extends = \"paper.toml\")")
        for key in keys:
            if key not in where:
                name = f"{table}.{key}" if table else key
                raise ConfigError(f"{source}: missing key {name!r} (a config names everything it "
                                  f"runs, or extends another: extends = \"paper.toml\")")


def load_config(path) -> BenchConfig:
    """Read and validate a TOML config file, which must name everything it runs (or extend a
    file that does). Raises :class:`ConfigError` (one line)."""
    path = Path(path)
    data = _read_toml(path)
    config = from_dict(data, source=str(path))  # unknown keys and bad values first
    _require_complete(data, str(path))
    return config


def from_dict(data: dict, source: str = "<config>") -> BenchConfig:
    """Validate a parsed config (the TOML's tables as dicts). Raises :class:`ConfigError`."""
    check = _Checker(source)
    check.keys(data, "", ("name", "swimmers", "tasks", "seeds", "methods", "optimise", "learn",
                          "robustness", "sensitivity", "seeding", "links"))
    opt = check.table(data, "optimise")
    check.keys(opt, "optimise.", ("harmonics", "sweep", "starts", "refine", "ceiling",
                                  "ceiling_from_policies"))
    learn = check.table(data, "learn")
    check.keys(learn, "learn.", ("steps", "eval_every", "checkpoint_every", "action_ranges",
                                 "n_envs", "population_size", "budgets", "cell_seeds"))
    d_opt, d_learn = OptimiseSettings(), LearnSettings()

    known = registry.ids()
    methods = check.choices(data, "methods", known, default=known)
    optimise = OptimiseSettings(
        harmonics=check.integer(opt, "optimise.harmonics", d_opt.harmonics, 1, MAX_HARMONICS),
        sweep=tuple(sorted(check.integers(opt, "optimise.sweep", d_opt.sweep, 1, MAX_HARMONICS,
                                             empty=True))),
        starts=check.integer(opt, "optimise.starts", d_opt.starts, 1, 1000),
        refine=check.integer(opt, "optimise.refine", d_opt.refine, 0, 1000),
        ceiling=check.boolean(opt, "optimise.ceiling", d_opt.ceiling),
        ceiling_from_policies=check.boolean(opt, "optimise.ceiling_from_policies",
                                            d_opt.ceiling_from_policies))
    steps = check.integer(learn, "learn.steps", d_learn.steps, 1, 10**10)
    eval_every = check.integer(learn, "learn.eval_every", min(d_learn.eval_every, steps), 1,
                               steps)
    settings = LearnSettings(
        steps=steps,
        eval_every=eval_every,
        checkpoint_every=check.integer(learn, "learn.checkpoint_every", None, 1, 10**10),
        action_ranges=check.ranges(learn, "learn.action_ranges", d_learn.action_ranges),
        n_envs=check.integer(learn, "learn.n_envs", None, 1, 65536),
        population_size=check.integer(learn, "learn.population_size", d_learn.population_size,
                                      1, 256),
        budgets=check.budgets(learn, "learn.budgets", methods, eval_every))
    for method in methods:  # a width a learner cannot take: named now, not when its trial starts
        divides = registry.get(method).n_envs_divides
        if settings.n_envs is not None and divides is not None and divides % settings.n_envs:
            check.fail("learn.n_envs", f"{method} needs a divisor of {divides} swimmers "
                                       f"(1 = one swimmer only), got {settings.n_envs}")
    seeds = data.get("seeds", 5)
    if is_int(seeds):
        if not 1 <= seeds <= MAX_SEEDS:
            raise ConfigError(f"{source}: seeds must be a count from 1 to {MAX_SEEDS} or a list "
                              f"of seeds, got {seeds!r}")
        seeds = tuple(range(seeds))
    else:
        seeds = tuple(check.integers(data, "seeds", None, 0, 2**31 - 1))
    robustness = None
    if "robustness" in data:
        robustness = _robustness(check, check.table(data, "robustness"), seeds, methods,
                                 settings.action_ranges)
    config = BenchConfig(
        name=check.string(data, "name", Path(source).stem),
        swimmers=tuple(check.choices(data, "swimmers", SWIMMERS, default=SWIMMERS)),
        tasks=tuple(check.choices(data, "tasks", TASKS, default=TASKS)),
        seeds=seeds, methods=tuple(methods), optimise=optimise, learn=settings,
        robustness=robustness, source=source, links=_links(check, data, methods))
    config = replace(config, learn=replace(settings, cell_seeds=check.cell_seeds(
        learn, "learn.cell_seeds", config)))
    if "seeding" in data:
        config = replace(config, seeding=_seeding(check, check.table(data, "seeding"), config))
    if config.links != (LINKS,):
        for section in ("robustness", "sensitivity", "seeding"):
            if section in data:
                check.fail("links", f"the [{section}] section is for three links only; run "
                                    f"other link counts in a config of their own")
        if config.learn.cell_seeds:
            check.fail("links", "learn.cell_seeds names three-link cells; run other link counts "
                                "in a config of their own")
    if "sensitivity" not in data:
        return config
    return replace(config, sensitivity=_sensitivity(check, check.table(data, "sensitivity"),
                                                    config))


def _links(check: "_Checker", data: dict, methods: list[str]) -> tuple[int, ...]:
    """``links``: one count or a list of distinct counts of :data:`LINK_COUNTS`, ascending; a
    plug-in controller (whose factory takes no link count) only with three."""
    value = data.get("links", LINKS)
    low, high = LINK_COUNTS[0], LINK_COUNTS[-1]
    counts = check.integers(data, "links", None, low, high) if isinstance(value, list) else [value]
    if not all(is_int(n) and low <= n <= high for n in counts):
        check.fail("links", f"must be a link count from {low} to {high} or a list of them, got "
                            f"{value!r}")
    counts = tuple(sorted(int(n) for n in counts))
    for method in methods:
        if counts != (LINKS,) and registry.get(method).controller is not None:
            check.fail("links", f"{method} is a plug-in controller, whose factory takes no link "
                                f"count: it plays three links only")
    return counts


def _seeding(check: "_Checker", table: dict, config: BenchConfig) -> SeedingSettings:
    """The ``[seeding]`` rule, checked against the grid: it can add a seed to a cell."""
    check.keys(table, "seeding.", tuple(f.name for f in fields(SeedingSettings)))
    d, n = SeedingSettings(), len(config.seeds)
    if n >= MAX_CELL_SEEDS:
        check.fail("seeding", f"the grid already runs {n} seeds per cell, the rule's cap "
                              f"({MAX_CELL_SEEDS}): it could add none")
    if not any(registry.get(m).learned for m in config.methods):
        check.fail("seeding", "the grid has no learning method: there are no seeds to add")
    most = check.integer(table, "seeding.max_seeds", d.max_seeds, n + 1, MAX_CELL_SEEDS)
    learners = tuple(m for m in config.methods if registry.get(m).learned)
    return SeedingSettings(max_seeds=most,
                           step=check.integer(table, "seeding.step", min(d.step, most - n), 1,
                                              most - n),
                           methods=tuple(check.choices(table, "seeding.methods", learners,
                                                       learners)))


def _robustness(check: "_Checker", table: dict, seeds: tuple[int, ...], methods: list[str],
                action_ranges: tuple[float, ...]) -> RobustnessSettings:
    """The ``[robustness]`` section, checked against the grid: its learners are the grid's
    methods (the nominal trials are the grid's own) and its held-out seeds are not training
    seeds."""
    check.keys(table, "robustness.", tuple(f.name for f in fields(RobustnessSettings)))
    d = RobustnessSettings()
    episodes = check.integer(table, "robustness.episodes", d.episodes, 1, 1000)
    first = check.integer(table, "robustness.first_seed", d.first_seed, 0, 2**31 - 1)
    seen = sorted(set(seeds) & set(range(first, first + episodes)))
    if seen:
        check.fail("robustness.first_seed", f"the held-out seeds {first}..{first + episodes - 1} "
                                            f"include training seed(s) {seen}; start them past "
                                            f"every training seed")
    levels = check.levels(table, "robustness.levels", d.levels)
    learners = check.learners(table, "robustness.learners", d.learners, methods, action_ranges)
    controllers = check.choices(table, "robustness.controllers", CONTROLLERS, d.controllers,
                                empty=True)
    if not controllers and not learners:
        check.fail("robustness", "names no controller and no learner: nothing to evaluate")
    return RobustnessSettings(
        perturbations=tuple(check.choices(table, "robustness.perturbations", PERTURBATIONS,
                                          d.perturbations)),
        levels=tuple(levels), episodes=episodes, first_seed=first,
        steps=check.integer(table, "robustness.steps", d.steps, 1, EPISODE_STEPS),
        controllers=tuple(controllers),
        mpc_horizon=check.integer(table, "robustness.mpc_horizon", d.mpc_horizon, 1,
                                  MAX_MPC_HORIZON),
        learners=tuple(learners),
        dr_level=check.level(table, "robustness.dr_level", d.dr_level))


def _sensitivity(check: "_Checker", sens: dict, config: BenchConfig) -> SensitivitySettings:
    """Validate ``[sensitivity]`` (the module docstring) against the rest of the config."""
    check.keys(sens, "sensitivity.", ("methods", "action_ranges", "ceiling", "variants"))
    methods = tuple(check.choices(sens, "sensitivity.methods", registry.ids(),
                                  default=config.methods))
    for m in methods:
        if m not in config.methods:
            check.fail("sensitivity.methods", f"{m!r} is not in methods (the key cells are also "
                                              f"run under the default protocol, for comparison)")
    ranges = check.ranges(sens, "sensitivity.action_ranges", config.learn.action_ranges)
    for r in ranges:
        if r not in config.learn.action_ranges:
            check.fail("sensitivity.action_ranges", f"{r:g} is not in learn.action_ranges")
    ceiling = check.boolean(sens, "sensitivity.ceiling", config.optimise.ceiling)
    table = sens.get("variants")
    if not isinstance(table, dict) or not table:
        check.fail("sensitivity.variants", "must be a table of named protocol variants, e.g. "
                                           "joint-0.8 = { alpha_max = 0.8 }")
    variants = []
    for name, spec in table.items():
        key = f"sensitivity.variants.{name}"
        if not NAME.fullmatch(name):
            check.fail(key, "a variant's name is a folder name: letters, digits, '.', '_' and '-'")
        if isinstance(spec, dict) and any(isinstance(v, dict) for v in spec.values()):
            check.fail(key, "is a table of tables: TOML reads a dot in a bare key as nesting, so "
                            "quote a name with a dot: \"joint-0.8\" = { alpha_max = 0.8 }")
        try:
            variant = Variant.make(spec).check_bfg()
        except ValueError as err:
            check.fail(key, str(err))
        if variant.is_default:
            check.fail(key, "is the default protocol, which the results folder itself runs")
        twin = [other for other, v in variants if v == variant]
        if twin:
            check.fail(key, f"is the same protocol as variant {twin[0]!r}")
        physics = replace(variant, observation="raw")  # what acts on gaits and every learner
        acts = [p for p in config.problems if physics.acts_on(*p)]
        if not acts and not (variant.observation != "raw"
                             and any(registry.get(m).scaled_inputs for m in methods)):
            check.fail(key, "changes nothing in this grid (a link density acts on the high-Re "
                            "swimmer only, a penalty form on the energy task, normalised "
                            "observations on the paper's PPO and BGPS)")
        variants.append((name, variant))
    return SensitivitySettings(tuple(variants), methods, ranges, ceiling)


class _Checker:
    """Type and range checks that raise one-line :class:`ConfigError` messages."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str):
        raise ConfigError(f"{self.source}: {key}: {message}")

    def keys(self, table: dict, prefix: str, allowed: tuple[str, ...]) -> None:
        for key in table:
            if key not in allowed:
                raise ConfigError(f"{self.source}: unknown key {prefix + key!r} "
                                  f"(allowed{' in [' + prefix[:-1] + ']' if prefix else ''}: "
                                  f"{', '.join(allowed)})")

    def table(self, data: dict, key: str) -> dict:
        value = data.get(key, {})
        if not isinstance(value, dict):
            self.fail(key, f"must be a table [{key}], got {value!r}")
        return value

    def string(self, data: dict, key: str, default: str) -> str:
        value = data.get(key, default)
        if not isinstance(value, str) or not value.strip():
            self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def boolean(self, data: dict, key: str, default: bool) -> bool:
        value = data.get(key.rsplit(".", 1)[-1], default)
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false, got {value!r}")
        return value

    def integer(self, data: dict, key: str, default, low: int, high: int):
        value = data.get(key.rsplit(".", 1)[-1], default)
        if value is None and default is None:
            return None
        if not is_int(value) or not low <= value <= high:
            self.fail(key, f"must be an integer from {low} to {high}, got {value!r}")
        return value

    def _list(self, data: dict, key: str, default, empty: bool = False):
        value = data.get(key.rsplit(".", 1)[-1], default)
        if not isinstance(value, (list, tuple)) or not (value or empty):
            self.fail(key, f"must be a {'' if empty else 'non-empty '}list, got {value!r}")
        if any(isinstance(v, (list, dict)) for v in value):
            self.fail(key, f"entries must be single values, got {list(value)!r}")
        if len(set(value)) != len(value):
            self.fail(key, f"has repeated entries: {list(value)!r}")
        return list(value)

    def integers(self, data: dict, key: str, default, low: int, high: int,
                 empty: bool = False) -> list[int]:
        values = self._list(data, key, default, empty)
        for v in values:
            if not is_int(v) or not low <= v <= high:
                self.fail(key, f"entries must be integers from {low} to {high}, got {v!r}")
        return values

    def choices(self, data: dict, key: str, allowed: tuple[str, ...], default,
                empty: bool = False) -> list[str]:
        values = self._list(data, key, default, empty)
        for v in values:
            if v not in allowed:
                self.fail(key, f"unknown entry {v!r} (choose from {', '.join(allowed)})")
        return values

    def level(self, data: dict, key: str, default) -> float:
        """A perturbation level in (0, 1] (level 0 is the unperturbed protocol)."""
        value = data.get(key.rsplit(".", 1)[-1], default)
        if not is_finite_number(value) or not 0 < value <= 1:
            self.fail(key, f"must be a perturbation level in (0, 1], got {value!r}")
        return float(value)

    def levels(self, data: dict, key: str, default) -> list[float]:
        """Distinct perturbation levels in (0, 1], ascending (the nominal setting, level 0, is
        always evaluated and is not listed)."""
        values = self._list(data, key, default)
        for v in values:
            if not is_finite_number(v) or not 0 < v <= 1:
                self.fail(key, f"entries must be perturbation levels in (0, 1] (the nominal "
                               f"setting is always evaluated), got {v!r}")
        return sorted(float(v) for v in values)

    def learners(self, data: dict, key: str, default, methods: list[str],
                 action_ranges: tuple[float, ...]) -> list[str]:
        """Method ids of the grid's learners: ``ppo``, ``phase-ddpg``, or ``bgps:R`` /
        ``bgps-optimal:R`` (any ranged method) with R one of the grid's action ranges."""
        values = self._list(data, key, default, empty=True)
        grid = [m for m in methods if registry.get(m).learned]
        for v in values:
            base, sep, r = v.partition(":") if isinstance(v, str) else ("", "", "")
            if base not in grid:
                self.fail(key, f"unknown entry {v!r} (a learning method of the grid: "
                               f"{', '.join(grid) or 'none'})")
            ranged = registry.get(base).ranged
            if ranged and r not in {f"{x:g}" for x in action_ranges}:
                self.fail(key, f"{v!r}: name one of the grid's action ranges, e.g. "
                               f"{base}:{action_ranges[0]:g} (learn.action_ranges)")
            if not ranged and sep:
                self.fail(key, f"{v!r}: {base} has no action range")
        return values

    def budgets(self, data: dict, key: str, methods, eval_every: int) -> tuple:
        """``{method = steps}`` for learners of the grid, each at least one evaluation interval,
        in the file's order."""
        table = data.get("budgets", {})
        if not isinstance(table, dict):
            self.fail(key, f"must be a table of method = steps, got {table!r}")
        out = []
        for method, steps in table.items():
            if method not in methods or not registry.get(method).learned:
                grid = ", ".join(m for m in methods if registry.get(m).learned) or "none"
                self.fail(f"{key}.{method}", f"is not a learning method of the grid ({grid})")
            if not is_int(steps) or not eval_every <= steps <= 10**10:
                self.fail(f"{key}.{method}", f"must be an integer from learn.eval_every "
                                             f"({eval_every}) to {10**10}, got {steps!r}")
            out.append((method, steps))
        return tuple(out)

    def cell_seeds(self, data: dict, key: str, config: BenchConfig) -> tuple:
        """``{"PROBLEM METHOD-ID" = count}`` for learning cells of the grid, each count more
        than the grid's seeds, in the file's order."""
        table = data.get("cell_seeds", {})
        if not isinstance(table, dict):
            self.fail(key, f"must be a table of \"PROBLEM METHOD-ID\" = seed count, got "
                           f"{table!r}")
        config.with_added_seeds(table, f"{self.source}: {key}")  # raises ConfigError
        return tuple(table.items())

    def ranges(self, data: dict, key: str, default) -> tuple[float, ...]:
        values = self._list(data, key, default)
        for v in values:
            if not is_finite_number(v) or not 0 < v <= MAX_ACTION_RANGE:
                self.fail(key, f"entries must be action ranges in (0, {MAX_ACTION_RANGE}] "
                               f"rad/s, got {v!r}")
        return tuple(float(v) for v in values)
