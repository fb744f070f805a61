"""Experiment configs: the TOML files in ``configs/`` that say which trials ``swimbench bench``
runs.

A config names the grid (swimmers x tasks x methods x seeds) and the budgets. Every key is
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

    [optimise]
    harmonics = 3                         # N of the Optimal-N gait (a method and a BGPS baseline)
    sweep = [1, 2, 3, 4, 5]               # harmonics for the report's optimisation page ([] none)
    starts = 32                           # starts per Fourier solve (the optimiser's default)
    ceiling = true                        # solve the free-form optimal-control ceiling
    ceiling_from_policies = true          # re-solve the ceiling from a policy that beats it

    [learn]
    steps = 2_500_000                     # environment steps per learning trial
    eval_every = 25_000                   # steps between deterministic evaluations (curve.csv)
    checkpoint_every = 250_000            # steps between checkpoints (resume points)
    action_ranges = [0.6, 0.3, 0.2, 0.15, 0.1]   # BGPS residual bound |pi_RL| <= r, rad/s
    n_envs = 16                           # optional: swimmers per trial (the learner's default)
    population_size = 32                  # optional: PPO/BGPS trials trained together (1: alone)

Methods: ``bfg`` (the paper's gait, no learning), ``optimal`` (the Fourier-N optimum, no learning),
``ppo`` and ``phase-ddpg`` (from scratch), ``bgps`` (residual on BFG, one trial per action range)
and ``bgps-optimal`` (residual on the Optimal-N gait); and the fair fight's library learners at the
RL Baselines3 Zoo's Swimmer settings (:mod:`swimbench.rl.train`): ``ppo-tuned``, ``bgps-tuned``
(residual on BFG on that PPO, one trial per action range), ``sac`` and ``td3``
(``configs/fairfight.toml`` adds them to the paper's grid, in the same results directory).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from swimbench.checks import is_finite_number, is_int
from swimbench.gaits import MAX_HARMONICS
from swimbench.protocol import LEARN_STEPS, MAX_ACTION_RANGE, SWIMMERS, TASKS

METHODS = ("bfg", "optimal", "ppo", "phase-ddpg", "bgps", "bgps-optimal", "ppo-tuned",
           "bgps-tuned", "sac", "td3")
#: methods that learn (one trial per seed, and per action range for BGPS)
LEARNED = ("ppo", "phase-ddpg", "bgps", "bgps-optimal", "ppo-tuned", "bgps-tuned", "sac",
           "td3")
#: what ``learn.n_envs`` must divide for each method's learner (its steps per PPO update; 1: one
#: swimmer only), as :class:`swimbench.rl.train.LearnConfig` checks it (a test holds them equal;
#: this module may not import the learners)
N_ENVS_DIVIDES = {"ppo": 2048, "bgps": 2048, "bgps-optimal": 2048, "ppo-tuned": 4096,
                  "bgps-tuned": 4096, "sac": 1, "td3": 1}


class ConfigError(ValueError):
    """A config file that cannot be used; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class OptimiseSettings:
    harmonics: int = 3
    sweep: tuple[int, ...] = (1, 2, 3, 4, 5)
    starts: int = 32  # the optimiser's default, swimbench.optim.fourier.STARTS (a test holds it)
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


@dataclass(frozen=True)
class BenchConfig:
    """A validated experiment config. ``source`` is the file it came from (for messages)."""

    name: str
    swimmers: tuple[str, ...]
    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    optimise: OptimiseSettings = field(default_factory=OptimiseSettings)
    learn: LearnSettings = field(default_factory=LearnSettings)
    source: str = "<config>"

    @property
    def problems(self) -> list[tuple[str, str]]:
        """(swimmer, task) pairs, swimmers outermost."""
        return [(s, t) for s in self.swimmers for t in self.tasks]

    @property
    def harmonics_needed(self) -> tuple[int, ...]:
        """Every N for which a Fourier-N optimum is solved: the sweep plus the Optimal-N gait."""
        wanted = set(self.optimise.sweep)
        if {"optimal", "bgps-optimal"} & set(self.methods) or self.optimise.ceiling:
            wanted.add(self.optimise.harmonics)
        return tuple(sorted(wanted))

    def to_dict(self) -> dict:
        """Plain form written beside the results (``bench.json``); :func:`from_dict` inverts it."""
        return {"name": self.name, "swimmers": list(self.swimmers), "tasks": list(self.tasks),
                "seeds": list(self.seeds), "methods": list(self.methods),
                "optimise": {"harmonics": self.optimise.harmonics,
                             "sweep": list(self.optimise.sweep), "starts": self.optimise.starts,
                             "ceiling": self.optimise.ceiling,
                             "ceiling_from_policies": self.optimise.ceiling_from_policies},
                "learn": {k: v for k, v in {
                    "steps": self.learn.steps, "eval_every": self.learn.eval_every,
                    "checkpoint_every": self.learn.checkpoint_every,
                    "action_ranges": list(self.learn.action_ranges),
                    "n_envs": self.learn.n_envs,
                    "population_size": self.learn.population_size}.items() if v is not None}}


#: What a config file must say (a file is complete by itself, or through ``extends``); the
#: optional keys (``learn.checkpoint_every``, ``learn.n_envs``, ``learn.population_size``) change
#: how trials run, not which.
REQUIRED = {"": ("name", "swimmers", "tasks", "seeds", "methods", "optimise"),
            "optimise": ("harmonics", "sweep", "starts", "ceiling", "ceiling_from_policies"),
            "learn": ("steps", "eval_every", "action_ranges")}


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
    learns = any(m in LEARNED for m in data.get("methods", ()) if isinstance(m, str))
    for table, keys in REQUIRED.items():
        if table == "learn" and not learns:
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
    check.keys(data, "", ("name", "swimmers", "tasks", "seeds", "methods", "optimise", "learn"))
    opt = check.table(data, "optimise")
    check.keys(opt, "optimise.", ("harmonics", "sweep", "starts", "ceiling",
                                  "ceiling_from_policies"))
    learn = check.table(data, "learn")
    check.keys(learn, "learn.", ("steps", "eval_every", "checkpoint_every", "action_ranges",
                                 "n_envs", "population_size"))
    d_opt, d_learn = OptimiseSettings(), LearnSettings()

    methods = check.choices(data, "methods", METHODS, default=METHODS)
    optimise = OptimiseSettings(
        harmonics=check.integer(opt, "optimise.harmonics", d_opt.harmonics, 1, MAX_HARMONICS),
        sweep=tuple(sorted(check.integers(opt, "optimise.sweep", d_opt.sweep, 1, MAX_HARMONICS,
                                             empty=True))),
        starts=check.integer(opt, "optimise.starts", d_opt.starts, 1, 1000),
        ceiling=check.boolean(opt, "optimise.ceiling", d_opt.ceiling),
        ceiling_from_policies=check.boolean(opt, "optimise.ceiling_from_policies",
                                            d_opt.ceiling_from_policies))
    steps = check.integer(learn, "learn.steps", d_learn.steps, 1, 10**10)
    settings = LearnSettings(
        steps=steps,
        eval_every=check.integer(learn, "learn.eval_every", min(d_learn.eval_every, steps), 1,
                                 steps),
        checkpoint_every=check.integer(learn, "learn.checkpoint_every", None, 1, 10**10),
        action_ranges=check.ranges(learn, "learn.action_ranges", d_learn.action_ranges),
        n_envs=check.integer(learn, "learn.n_envs", None, 1, 65536),
        population_size=check.integer(learn, "learn.population_size", d_learn.population_size,
                                      1, 256))
    for method in methods:  # a width a learner cannot take: named now, not when its trial starts
        divides = N_ENVS_DIVIDES.get(method)
        if settings.n_envs is not None and divides is not None and divides % settings.n_envs:
            check.fail("learn.n_envs", f"{method} needs a divisor of {divides} swimmers "
                                       f"(1 = one swimmer only), got {settings.n_envs}")
    seeds = data.get("seeds", 5)
    if is_int(seeds):
        if not 1 <= seeds <= 1000:
            raise ConfigError(f"{source}: seeds must be a count from 1 to 1000 or a list of "
                              f"seeds, got {seeds!r}")
        seeds = tuple(range(seeds))
    else:
        seeds = tuple(check.integers(data, "seeds", None, 0, 2**31 - 1))
    return BenchConfig(
        name=check.string(data, "name", Path(source).stem),
        swimmers=tuple(check.choices(data, "swimmers", SWIMMERS, default=SWIMMERS)),
        tasks=tuple(check.choices(data, "tasks", TASKS, default=TASKS)),
        seeds=seeds, methods=tuple(methods), optimise=optimise, learn=settings, source=source)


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
            self.fail(key, f"must be a non-empty list, got {value!r}")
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

    def choices(self, data: dict, key: str, allowed: tuple[str, ...], default) -> list[str]:
        values = self._list(data, key, default)
        for v in values:
            if v not in allowed:
                self.fail(key, f"unknown entry {v!r} (choose from {', '.join(allowed)})")
        return values

    def ranges(self, data: dict, key: str, default) -> tuple[float, ...]:
        values = self._list(data, key, default)
        for v in values:
            if not is_finite_number(v) or not 0 < v <= MAX_ACTION_RANGE:
                self.fail(key, f"entries must be action ranges in (0, {MAX_ACTION_RANGE}] "
                               f"rad/s, got {v!r}")
        return tuple(float(v) for v in values)
