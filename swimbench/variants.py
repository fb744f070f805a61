"""Protocol variants: one reading of the choices Hu & Dear leave unstated, in one object.

The paper states neither the joint limit nor the speed limit, nor whether the high-Re links carry
body mass besides their added mass, nor what its networks were fed, and it writes the energy
penalty as a norm where its BFG energy returns fit a squared norm. A :class:`Variant` fixes each
of these; its default is this project's protocol (:mod:`swimbench.protocol`, ``docs/design.md``):

=================  ============  ==============================================================
field              default       meaning
=================  ============  ==============================================================
``alpha_max``      1.0 rad       joint limit |alpha_i| <= alpha_max (must exceed |alpha0| = 0.6)
``v_max``          1.2 rad/s     joint speed limit |alpha_dot_i| <= v_max
``link_density``   ``None``      high-Re links: ``None`` massless (added mass only); a planar
                                 density rho_b, kg/m^2, adds body mass and inertia
                                 (:func:`swimbench.model.make_swimmer`); 1.0, the fluid's
                                 density, is neutrally buoyant. No effect at low Re
``link_length``    ``None``      low-Re links: their length l, m (``None``: 0.3 m, the paper's).
                                 No effect at high Re, whose links are the ellipses'
``drag_ratio``     ``None``      low-Re links: lateral-to-longitudinal drag ratio r (``None``: 2,
                                 slender rods). No effect at high Re
``observation``    ``"raw"``     what the PPO/BGPS networks see (:func:`takes_scaled_inputs`): the
                                 observation as it is, or ``"normalised"`` into [-1, 1]
                                 (:func:`swimbench.protocol.observation_scaling`). The
                                 environment's observation is the same either way (the gaits and
                                 the BGPS baseline read the time from it)
``penalty``        ``"squared"`` energy penalty beta ||a||^2, or ``"norm"``: beta ||a||
=================  ============  ==============================================================

Everything that must agree takes its settings from the variant: both environments
(:meth:`Variant.env_kwargs`), the optimiser's objective and limits
(``swimbench.optim.problem.Settings.of``), the gait evaluations, the learners
(``LearnConfig(variant=...)``, recorded in a run's config.json and metrics.json) and the bench
(``[sensitivity]`` in a config).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, fields, replace

from swimbench.checks import is_finite_number
from swimbench.gaits import bfg, check_playable
from swimbench import methods
from swimbench.model import Swimmer, make_swimmer
from swimbench.protocol import ALPHA0, ALPHA_MAX, LINKS, OBSERVATIONS, V_MAX, check_penalty

#: The fields that shape the swimmer (keywords of :func:`swimbench.model.make_swimmer`), and of
#: them the low-Re geometry.
SWIMMER_FIELDS = ("link_density", "link_length", "drag_ratio")
LOW_RE_FIELDS = ("link_length", "drag_ratio")

#: A variant name is a folder name: letters, digits, ``.``, ``_`` and ``-``.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def takes_scaled_inputs(method: str) -> bool:
    """Whether a learner's networks see the observation as ``observation`` shapes it (the
    registry's ``scaled_inputs``: the paper's PPO and BGPS, on BFG or on the Optimal-N gait). The
    others keep their own inputs: phase-DDPG scales its time itself, the tuned PPO and BGPS
    normalise theirs with VecNormalize (which a fixed scaling beforehand would not change), the
    other library learners are run as the RL Zoo runs them. ``method``: a learner's name or a
    bench method id such as ``bgps:0.15``."""
    return methods.get(method).scaled_inputs


@dataclass(frozen=True)
class Variant:
    """One reading of the protocol's unstated choices (the module docstring); the defaults are
    today's protocol. Invalid values raise ``ValueError`` naming the field."""

    alpha_max: float = ALPHA_MAX
    """joint limit, rad"""
    v_max: float = V_MAX
    """joint speed limit, rad/s"""
    link_density: float | None = None
    """high-Re link density rho_b, kg/m^2 (planar); ``None``: massless links"""
    link_length: float | None = None
    """low-Re link length l, m; ``None``: the paper's 0.3 m"""
    drag_ratio: float | None = None
    """low-Re lateral-to-longitudinal drag ratio r; ``None``: the paper's 2"""
    observation: str = "raw"
    """``raw`` or ``normalised``: what the PPO/BGPS networks see"""
    penalty: str = "squared"
    """``squared`` (beta ||a||^2) or ``norm`` (beta ||a||)"""

    def __post_init__(self):
        reach = max(abs(a) for a in ALPHA0)  # the serpenoid's first joint: the same for N links
        for name in ("alpha_max", "v_max"):
            value = getattr(self, name)
            if not is_finite_number(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.alpha_max <= reach:
            raise ValueError(f"alpha_max must exceed |alpha0| = {reach:g} rad (every episode "
                             f"starts there), got {self.alpha_max!r}")
        if self.alpha_max > math.pi:
            raise ValueError(f"alpha_max must be at most pi rad, got {self.alpha_max!r}")
        for name, unit, absent in (("link_density", " of kg/m^2", "massless links"),
                                   ("link_length", " of m", "the paper's"),
                                   ("drag_ratio", "", "the paper's")):
            value = getattr(self, name)
            if value is not None:
                if not is_finite_number(value) or value <= 0:
                    raise ValueError(f"{name} must be a positive number{unit} (or absent for "
                                     f"{absent}), got {value!r}")
                object.__setattr__(self, name, float(value))
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"unknown observation {self.observation!r}; choose one of "
                             f"{', '.join(OBSERVATIONS)}")
        check_penalty(self.penalty)

    @classmethod
    def make(cls, spec: "Variant | dict | None") -> "Variant":
        """A variant from itself, ``None`` (the default) or a dict of its fields; an unknown
        field raises ``ValueError`` naming it and the choices."""
        if spec is None:
            return cls()
        if isinstance(spec, cls):
            return spec
        if not isinstance(spec, dict):
            raise ValueError(f"a protocol variant is a table of settings, got {spec!r}")
        names = [f.name for f in fields(cls)]
        for key in spec:
            if key not in names:
                raise ValueError(f"unknown protocol setting {key!r} (choose from "
                                 f"{', '.join(names)})")
        return cls(**spec)

    @classmethod
    def of_record(cls, record: dict) -> "Variant":
        """The variant a result file was made under: its ``variant`` (learning runs, gait
        evaluations, actions.json) or its ``settings`` (the optimiser's files); the default if it
        names neither."""
        if isinstance(record.get("variant"), dict):
            return cls.make(record["variant"])
        s = record.get("settings")
        if isinstance(s, dict) and "alpha_max" in s:
            return cls(alpha_max=s["alpha_max"], v_max=s["v_max"],
                       penalty=s.get("penalty", "squared"),
                       **{k: s.get(k) for k in SWIMMER_FIELDS})
        return cls()

    @property
    def is_default(self) -> bool:
        return self == Variant()

    def to_dict(self) -> dict:
        """Every field, but the low-Re geometry (``link_length``, ``drag_ratio``) only when set:
        the files of the variants written before it read as before."""
        return {k: v for k, v in asdict(self).items()
                if not (k in LOW_RE_FIELDS and v is None)}

    def changes(self) -> dict:
        """The fields that differ from the default protocol."""
        default = Variant()
        return {k: v for k, v in asdict(self).items() if getattr(default, k) != v}

    def acts_on(self, fluid: str, task: str, method: str | None = None) -> bool:
        """Whether this variant changes the problem (``fluid``, ``task``), or with ``method`` (a
        learner's name or a bench method id such as ``bgps:0.15``) that learner's trials on it:
        a link density acts at high Re only, a penalty form on the energy task only, normalised
        observations on the problem (for its learners) but on the trials of
        :func:`takes_scaled_inputs` only, the other fields everywhere. A problem or trial it does
        not act on is the default protocol's, to the last bit."""
        learner = None if method is None else method.split(":")[0]
        acts = {"link_density": fluid == "high", "link_length": fluid == "low",
                "drag_ratio": fluid == "low", "penalty": task == "energy",
                "observation": learner is None or takes_scaled_inputs(learner)}
        return any(acts.get(k, True) for k in self.changes())

    def left_to_default(self, fluid: str, task: str, methods) -> list[str]:
        """Of ``methods`` (learners, as in :meth:`acts_on`), those whose trials on a problem this
        variant changes are nonetheless the default protocol's (normalised observations leave the
        learners outside :func:`takes_scaled_inputs` to the default); [] on a problem it leaves
        alone, which is the default's as a whole."""
        if not self.acts_on(fluid, task):
            return []
        return [m for m in methods if not self.acts_on(fluid, task, m)]

    def for_learner(self, method: str) -> "Variant":
        """The protocol a learner's trials run under: this variant, with raw observations for a
        learner outside :func:`takes_scaled_inputs` (which keeps its own inputs); ``method`` as in
        :meth:`acts_on`."""
        if takes_scaled_inputs(method):
            return self
        return replace(self, observation="raw")

    def label(self) -> str:
        """Human-readable, e.g. ``joint limit 0.8 rad, penalty beta ||a||``; ``the default
        protocol`` for the default."""
        words = {"alpha_max": lambda v: f"joint limit {v:g} rad",
                 "v_max": lambda v: f"speed limit {v:g} rad/s",
                 "link_density": lambda v: ("massless high-Re links" if v is None else
                                            f"high-Re links of density {v:g} kg/m^2"),
                 "link_length": lambda v: f"low-Re links {v:g} m long",
                 "drag_ratio": lambda v: f"low-Re drag ratio {v:g}",
                 "observation": lambda v: f"{v} observations",
                 "penalty": lambda v: "penalty beta ||a||" if v == "norm" else
                 "penalty beta ||a||^2"}
        return ", ".join(words[k](v) for k, v in self.changes().items()) or "the default protocol"

    def tag(self) -> str:
        """A short file-name tag of the changes, e.g. ``a0.8-pnorm`` (empty for the default)."""
        short = {"alpha_max": "a", "v_max": "v", "link_density": "rho", "link_length": "l",
                 "drag_ratio": "r", "observation": "obs", "penalty": "p"}
        return "-".join(f"{short[k]}{v if isinstance(v, str) else f'{v:g}'}"
                        for k, v in self.changes().items())

    # -- what must agree ---------------------------------------------------------------------

    def swimmer_kwargs(self, fluid: str) -> dict:
        """The keywords of :func:`swimbench.model.make_swimmer` this variant sets for ``fluid``
        (the link density at high Re, the link length and drag ratio at low Re)."""
        names = ("link_density",) if fluid == "high" else LOW_RE_FIELDS
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}

    def swimmer(self, fluid: str, links: int = LINKS) -> Swimmer:
        """The ``links``-link swimmer of ``fluid`` under this variant (the link density acts at
        high Re only, the link length and drag ratio at low Re only)."""
        return make_swimmer(fluid, n_links=links, **self.swimmer_kwargs(fluid))

    def env_kwargs(self, fluid: str, links: int = LINKS) -> dict:
        """The arguments of :class:`swimbench.env.SwimmerEnv` and
        :class:`swimbench.vec_env.SwimmerVecEnv` (and :func:`swimbench.evaluation.run_episode`)
        for ``fluid`` (with ``links`` links) under this variant: ``swimmer``, ``alpha_max``,
        ``v_max``, ``penalty``."""
        return {"swimmer": self.swimmer(fluid, links), "alpha_max": self.alpha_max,
                "v_max": self.v_max, "penalty": self.penalty}

    def check_bfg(self, links: int = LINKS) -> "Variant":
        """This variant, if the environment plays BFG (for ``links`` links, its serpenoid) under
        it as written (BFG is the baseline every score is compared with, and BGPS's baseline);
        else a ValueError saying which limit BFG crosses, how far and when."""
        check_playable(bfg(links), f"BFG under {self.label()}", **self.limits())
        return self

    def limits(self) -> dict:
        """``alpha_max`` and ``v_max``, the keywords of :func:`swimbench.gaits.check_playable`
        and :func:`swimbench.gaits.load_gait`."""
        return {"alpha_max": self.alpha_max, "v_max": self.v_max}
