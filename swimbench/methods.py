"""The registry of methods: one frozen :class:`Method` record per method that every layer reads.

A method is anything a results table has a column for: a controller that is replayed (BFG, the
Optimal-N gait, a user's own) or a learner that is trained (PPO, BGPS, phase-DDPG, the fair
fight's library learners, a user's own). Its record says everything the command line, the bench,
the training loop, the replay and the report need to know about it, so no other module lists
method names. A user's package adds methods through the entry point groups
:data:`LEARNER_GROUP` and :data:`CONTROLLER_GROUP` (``docs/plugins.md``): each entry point names
a :class:`Method` (or a function returning one), which is registered the first time the registry
is read.

The core imports no layer, so a record names the code that trains or plays it by a
``"module:attribute"`` path, imported only when it is used (:meth:`Method.agent_class`,
:meth:`Method.controller_function`, :meth:`Method.settings`).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from importlib import metadata

from swimbench.gaits import BFG_NAME

#: entry point group of out-of-tree learners (each names a :class:`Method` with ``learned=True``)
LEARNER_GROUP = "swimbench.learners"
#: entry point group of out-of-tree controllers (each names a :class:`Method`, ``learned=False``)
CONTROLLER_GROUP = "swimbench.controllers"
#: how a learner's box action u in [-1, 1]^2 reaches the swimmer: ``unit`` (a = v_max u),
#: ``residual`` (BGPS: a = clip(pi_base + r u)), ``own`` (the agent outputs rad/s itself)
ACTIONS = ("unit", "residual", "own")
#: the id of the method replaying the grid's Optimal-N gait
OPTIMAL_ID = "optimal"
#: a residual method's baseline gait in a bench grid: BFG, or the grid's Optimal-N gait (the ids
#: of the methods replaying them)
BASELINES = (BFG_NAME, OPTIMAL_ID)


class RegistryError(ValueError):
    """A method record or method id that cannot be used; the message is one line."""


def _load(path: str):
    module, _, attribute = path.partition(":")
    target = importlib.import_module(module)
    for part in attribute.split("."):
        target = target[part] if isinstance(target, dict) else getattr(target, part)
    return target


@dataclass(frozen=True)
class Method:
    """One method and every fact about it that a layer needs.

    Learners (``learned=True``) are trained by ``swimbench learn`` and the bench through
    ``agent``; controllers are played: the built-in gaits by the bench's evaluation jobs, a
    plug-in's by ``controller``.
    """

    id: str
    """the method's id in configs, on the command line and in result folders"""
    label: str
    """the report's column label; ``{harmonics}`` is filled with the grid's Optimal-N"""
    order: int
    """position in the report's columns (the paper's methods first)"""
    description: str = ""
    """one line for ``--help`` and the report's settings appendix"""
    learned: bool = True
    """trained (one trial per seed) rather than replayed"""
    ranged: bool = False
    """one trial and column per BGPS action range (its ids read ``id:R``)"""
    residual: bool = False
    """adds a bounded residual r u to a baseline gait (takes ``action_range`` and ``baseline``)"""
    baseline: str = BFG_NAME
    """a residual method's baseline gait in a bench grid (:data:`BASELINES`)"""
    learner: str | None = None
    """the learner a bench trial runs (``swimbench learn --method``); default: the id itself
    (BGPS-opt is the ``bgps`` learner on the Optimal-N gait)"""
    agent: str | None = None
    """``module:Class`` of the agent the training loop drives (:mod:`swimbench.rl.agent`)"""
    settings_key: str | None = None
    """which of the agent class's settings it runs at (PPO: ``paper`` or ``zoo``)"""
    action: str = "unit"
    """how its box action reaches the swimmer (:data:`ACTIONS`)"""
    population: str | None = None
    """``module:Class`` of the batched population that trains its trials together, and a single
    trial as a population of one (its update's one implementation; ``None``: each trial learns
    through its agent, one per process); trials of one population class and settings train
    together"""
    population_envs: int | None = None
    """swimmers per agent in that population (a trial with another ``n_envs`` trains alone)"""
    n_envs: int | None = 1
    """swimmers a trial steps together by default (``None``: the agent's own setting,
    ``n_envs`` of :meth:`settings`)"""
    n_envs_divides: int | None = None
    """what ``n_envs`` must divide (a PPO update's steps; 1: one swimmer only; ``None``: any)"""
    perturbed_population: bool = False
    """its population draws each agent's own training disturbances (domain randomisation)"""
    policy_file: str = "policy.zip"
    """the final policy's file in a run folder"""
    scaled_inputs: bool = False
    """takes a protocol variant's fixed normalised observations (its networks feed them raw)"""
    scratch: bool = False
    """learns from scratch (no baseline gait)"""
    paper: bool = False
    """one of the methods Hu & Dear ran"""
    library: bool = False
    """a library learner at the RL Zoo's settings (the fair fight)"""
    hyperparameters: str | None = None
    """``module:ATTRIBUTE`` of its hyperparameters as plain values (:meth:`settings`)"""
    source: str = ""
    """where those hyperparameters come from"""
    controller: str | None = None
    """a plug-in controller's ``module:function``: ``(swimmer, task, variant) -> policy``, the
    policy mapping an observation (4,) to joint velocities (2,) in rad/s"""
    colour: str = "0.4"
    """its colour in the report's figures"""
    plugin: str | None = field(default=None, compare=False)
    """the entry point it came from (``None``: built in)"""

    def __post_init__(self):
        if not isinstance(self.id, str) or not self.id or ":" in self.id or "/" in self.id:
            raise RegistryError(f"a method id is a non-empty name without ':' or '/', "
                                f"got {self.id!r}")
        if self.action not in ACTIONS:
            raise RegistryError(f"method {self.id}: action must be one of {', '.join(ACTIONS)}, "
                                f"got {self.action!r}")
        if self.baseline not in BASELINES:
            raise RegistryError(f"method {self.id}: baseline must be one of "
                                f"{', '.join(BASELINES)}, got {self.baseline!r}")
        if self.ranged and not self.residual:
            raise RegistryError(f"method {self.id}: only a residual method has action ranges")
        if self.residual and self.action != "residual":
            raise RegistryError(f"method {self.id}: a residual method acts through the residual")
        if self.learned and self.agent is None and self.learner in (None, self.id):
            raise RegistryError(f"method {self.id}: a learner needs agent = 'module:Class'")

    @property
    def on_optimal(self) -> bool:
        """A residual method whose baseline in a grid is the Optimal-N gait (BGPS-opt)."""
        return self.residual and self.baseline == OPTIMAL_ID

    @property
    def trains_as(self) -> str:
        """The learner id a bench trial of this method runs."""
        return self.learner or self.id

    def column(self, action_range: float | None = None) -> str:
        """The method id of one column: ``bgps:0.15`` for a ranged method, else the id."""
        if self.ranged != (action_range is not None):
            raise RegistryError(f"{self.id} {'needs' if self.ranged else 'has no'} action range")
        return f"{self.id}:{action_range:g}" if self.ranged else self.id

    def display(self, harmonics: int = 3) -> str:
        return self.label.format(harmonics=harmonics)

    @property
    def population_group(self) -> tuple | None:
        """Which of its trials may train in one population: (population class, settings) of the
        learner it trains as, or ``None`` for a learner that trains alone."""
        trains = get(self.trains_as)
        return None if trains.population is None else (trains.population, trains.settings_key)

    def population_class(self):
        """The population class that trains it (imported now)."""
        return _load(get(self.trains_as).population)

    def agent_class(self):
        """The agent class the training loop drives (imported now)."""
        return _load(get(self.trains_as).agent)

    def controller_function(self):
        """A plug-in controller's factory ``(swimmer, task, variant) -> policy`` (imported now)."""
        if self.controller is None:
            raise RegistryError(f"{self.id} is not a plug-in controller")
        return _load(self.controller)

    def default_n_envs(self) -> int:
        """Swimmers a trial steps together unless configured otherwise."""
        return self.n_envs if self.n_envs is not None else int(self.settings()["n_envs"])

    def warm_up(self) -> int:
        """Steps of random actions before it learns (``learning_starts`` of its settings; the
        speed calibration skips them)."""
        return int((self.settings() or {}).get("learning_starts", 0)) if self.learned else 0

    def settings(self) -> dict | None:
        """Its hyperparameters as plain values (imported now), or ``None``."""
        if self.hyperparameters is None:
            return None
        value = _load(self.hyperparameters)
        if isinstance(value, type) and dataclasses.is_dataclass(value):  # an arguments class
            value = dataclasses.asdict(value())
        elif dataclasses.is_dataclass(value):  # an arguments instance
            value = dataclasses.asdict(value)
        return dict(value)


_PPO = "swimbench.rl.ppo:PPOAgent"
_PPO_POPULATION = "swimbench.rl.population:PPOPopulation"
_ZOO = "rl-baselines3-zoo {file}, entry {entry}, at commit {commit}"

_BUILT_IN = (
    Method(BFG_NAME, "BFG", 0, "the paper's baseline gait from geometry, replayed", learned=False,
           paper=True, colour="tab:green"),
    Method(OPTIMAL_ID, "Optimal-{harmonics}", 1, "the Fourier-N optimal gait, replayed",
           learned=False, colour="tab:brown"),
    Method("ppo", "PPO", 2, "PPO (SB3 PPO)", agent=_PPO, settings_key="paper",
           population=_PPO_POPULATION, population_envs=2, n_envs=2, n_envs_divides=2048,
           perturbed_population=True, scaled_inputs=True, scratch=True, paper=True,
           hyperparameters="swimbench.rl.ppo:PAPER_SETTINGS",
           source="Schulman et al. 2017, Table 3 (MuJoCo); SB3's PPO defaults",
           colour="tab:gray"),
    Method("phase-ddpg", "phase-DDPG", 3, "phase-DDPG (its phase period BFG's)",
           agent="swimbench.rl.phase_ddpg:PhaseDDPG", settings_key="bfg-period",
           action="own", population="swimbench.rl.phase_ddpg:PhaseDDPGPopulation",
           n_envs=None, policy_file="policy.pt",
           scratch=True, paper=True,
           hyperparameters="swimbench.rl.phase_ddpg:SETTINGS.bfg-period",
           source="Sharma & Kitani 2018; Lillicrap et al. 2016", colour="tab:olive"),
    # the same learner given no period: its phase clock runs once per episode, so it learns
    # from scratch without BFG's period (issue 28: the paper's phase-DDPG is given no settings)
    Method("phase-ddpg-free", "phase-DDPG (T = episode)", 3,
           "phase-DDPG, its phase period the episode's length (no period taken from BFG)",
           agent="swimbench.rl.phase_ddpg:PhaseDDPG", settings_key="episode",
           action="own", population="swimbench.rl.phase_ddpg:PhaseDDPGPopulation",
           n_envs=None, policy_file="policy.pt", scratch=True,
           hyperparameters="swimbench.rl.phase_ddpg:SETTINGS.episode",
           source="Sharma & Kitani 2018; Lillicrap et al. 2016", colour="darkolivegreen"),
    Method("bgps", "BGPS", 4, "BGPS (SB3 PPO)", agent=_PPO, settings_key="paper",
           ranged=True, residual=True, action="residual", population=_PPO_POPULATION,
           population_envs=2,
           n_envs=2, n_envs_divides=2048, perturbed_population=True, scaled_inputs=True,
           paper=True, hyperparameters="swimbench.rl.ppo:PAPER_SETTINGS",
           source="Schulman et al. 2017, Table 3 (MuJoCo); SB3's PPO defaults",
           colour="tab:red"),
    Method("bgps-optimal", "BGPS-opt", 5, "BGPS on the Optimal-N gait (SB3 PPO)",
           learner="bgps", ranged=True, residual=True, baseline=OPTIMAL_ID, action="residual",
           population=_PPO_POPULATION, population_envs=2, n_envs=2, n_envs_divides=2048,
           perturbed_population=True, scaled_inputs=True, colour="tab:purple"),
    Method("ppo-tuned", "PPO-tuned", 6, "PPO-tuned (SB3 PPO, RL Zoo settings)", agent=_PPO,
           settings_key="zoo", population=_PPO_POPULATION, population_envs=4, n_envs=4,
           n_envs_divides=4096, scratch=True, library=True,
           hyperparameters="swimbench.rl.ppo:ZOO_SETTINGS",
           source=_ZOO.format(file="hyperparams/ppo.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="tab:blue"),
    Method("bgps-tuned", "BGPS-tuned", 7, "BGPS-tuned (SB3 PPO, RL Zoo settings)", agent=_PPO,
           settings_key="zoo", ranged=True, residual=True, action="residual",
           population=_PPO_POPULATION, population_envs=4, n_envs=4, n_envs_divides=4096,
           library=True, hyperparameters="swimbench.rl.ppo:ZOO_SETTINGS",
           source=_ZOO.format(file="hyperparams/ppo.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="tab:orange"),
    Method("bgps-tuned-optimal", "BGPS-tuned-opt", 7,
           "BGPS-tuned on the Optimal-N gait (SB3 PPO, RL Zoo settings)", learner="bgps-tuned",
           ranged=True, residual=True, baseline=OPTIMAL_ID, action="residual",
           population=_PPO_POPULATION, population_envs=4, n_envs=4, n_envs_divides=4096,
           library=True, colour="slateblue"),
    Method("sac", "SAC", 8, "SAC (SB3, RL Zoo settings)",
           agent="swimbench.rl.offpolicy:OffPolicyAgent", settings_key="SAC", n_envs_divides=1,
           scratch=True, library=True,
           hyperparameters="swimbench.rl.offpolicy:ZOO.SAC",
           source=_ZOO.format(file="hyperparams/sac.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="tab:cyan"),
    Method("td3", "TD3", 9, "TD3 (SB3, RL Zoo settings)",
           agent="swimbench.rl.offpolicy:OffPolicyAgent", settings_key="TD3", n_envs_divides=1,
           scratch=True, library=True,
           hyperparameters="swimbench.rl.offpolicy:ZOO.TD3",
           source=_ZOO.format(file="hyperparams/td3.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="tab:pink"),
    Method("trpo", "TRPO", 10, "TRPO (sb3-contrib, RL Zoo settings)",
           agent="swimbench.rl.trpo:TRPOAgent", n_envs=None, scratch=True,
           library=True, hyperparameters="swimbench.rl.trpo:SETTINGS",
           source=_ZOO.format(file="hyperparams/trpo.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="darkgoldenrod"),
    Method("ars", "ARS", 11, "ARS (sb3-contrib, RL Zoo settings)",
           agent="swimbench.rl.ars:ARSAgent", n_envs_divides=1, scratch=True, library=True,
           hyperparameters="swimbench.rl.ars:SETTINGS",
           source=_ZOO.format(file="hyperparams/ars.yml", entry="Swimmer-v4", commit="22e3ff2"),
           colour="teal"),
)

_REGISTRY: dict[str, Method] = {}
_plugins_loaded = False


def register(method: Method, replace: bool = False) -> Method:
    """Add ``method`` to the registry and return it. A second method with the same id is
    refused (``replace=True`` overwrites it: for tests)."""
    if not isinstance(method, Method):
        raise RegistryError(f"register() takes a swimbench.methods.Method, got "
                            f"{type(method).__name__}")
    if method.id in _REGISTRY and not replace:
        raise RegistryError(f"a method {method.id!r} is already registered"
                            + (f" (by {_REGISTRY[method.id].plugin})"
                               if _REGISTRY[method.id].plugin else " (built in)"))
    _REGISTRY[method.id] = method
    return method


def unregister(method_id: str) -> None:
    """Remove a method (for tests)."""
    _REGISTRY.pop(method_id, None)


for _m in _BUILT_IN:
    register(_m)


def load_plugins() -> list[Method]:
    """Register the methods of every installed entry point of :data:`LEARNER_GROUP` and
    :data:`CONTROLLER_GROUP` (once per process) and return them. A broken plug-in raises
    :class:`RegistryError` naming its entry point."""
    global _plugins_loaded
    if _plugins_loaded:
        return [m for m in _REGISTRY.values() if m.plugin]
    _plugins_loaded = True
    found = []
    for group, learned in ((LEARNER_GROUP, True), (CONTROLLER_GROUP, False)):
        for point in metadata.entry_points(group=group):
            where = f"entry point {point.name!r} of {group} ({point.value})"
            try:
                target = point.load()
                method = target() if callable(target) and not isinstance(target, Method) \
                    else target
            except Exception as err:  # a user's code: any failure is theirs, named in one line
                raise RegistryError(f"{where} failed to load: {type(err).__name__}: {err}") \
                    from None
            if not isinstance(method, Method):
                raise RegistryError(f"{where} gives {type(method).__name__}, not a "
                                    f"swimbench.methods.Method")
            if method.learned != learned:
                raise RegistryError(f"{where}: method {method.id!r} has learned="
                                    f"{method.learned}, but the group is for "
                                    f"{'learners' if learned else 'controllers'}")
            if not learned and method.controller is None:
                raise RegistryError(f"{where}: a plug-in controller needs controller = "
                                    f"'module:function'")
            try:
                found.append(register(Method(**{**method.__dict__, "plugin": where})))
            except RegistryError as err:
                raise RegistryError(f"{where}: {err}") from None
    return found


def all_methods() -> list[Method]:
    """Every registered method (plug-ins included), in report order."""
    load_plugins()
    return sorted(_REGISTRY.values(), key=lambda m: (m.order, m.id))


def ids(**where) -> tuple[str, ...]:
    """The ids of the methods whose fields equal ``where`` (``ids(learned=True)``), in order."""
    return tuple(m.id for m in all_methods()
                 if all(getattr(m, k) == v for k, v in where.items()))


def get(method_id: str) -> Method:
    """The record of a method id (``bgps:0.15`` gives BGPS's); :class:`RegistryError` (one line,
    naming the choices) for an unknown one."""
    base = str(method_id).partition(":")[0]
    load_plugins()
    if base not in _REGISTRY:
        raise RegistryError(f"unknown method {base!r}; choose one of {', '.join(ids())}")
    return _REGISTRY[base]


def learners() -> tuple[str, ...]:
    """What ``swimbench learn --method`` takes: every learner a trial runs as itself."""
    return tuple(m.id for m in all_methods() if m.learned and m.trains_as == m.id)


def split(method_id: str) -> tuple[Method, float | None]:
    """``bgps:0.15`` -> (BGPS's record, 0.15); ``ppo`` -> (PPO's, None)."""
    method = get(method_id)
    _, sep, r = str(method_id).partition(":")
    return method, (float(r) if sep else None)


def label(method_id: str, harmonics: int = 3) -> str:
    """``BFG``, ``Optimal-3``, ``PPO``, ``BGPS (0.15)``, ...: a column's label."""
    method = get(method_id)
    _, _, r = str(method_id).partition(":")
    return f"{method.display(harmonics)} ({r})" if r else method.display(harmonics)


def is_learned(method_id: str) -> bool:
    return get(method_id).learned


def order(method_id: str) -> int:
    return get(method_id).order


# the records the paper's claims are about, by name (the verdict pages judge these methods)
# (read from the built-in table, not through get(): plug-ins load on first use, not on import)
BFG, OPTIMAL, PPO, PHASE_DDPG, PHASE_DDPG_FREE, BGPS, BGPS_OPTIMAL, PPO_TUNED, BGPS_TUNED = (
    _REGISTRY[m] for m in (BFG_NAME, OPTIMAL_ID, "ppo", "phase-ddpg", "phase-ddpg-free", "bgps",
                           "bgps-optimal", "ppo-tuned", "bgps-tuned"))
