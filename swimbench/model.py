"""Articulated swimmers: one mechanism (:mod:`swimbench.mechanism`), two fluids.

A :class:`Swimmer` is a parameter set over the shared mechanism, as in sysplotter's ``sysf_*``
files: :func:`make_swimmer` turns the physical parameters of one fluid (link length and drag at low
Reynolds number; ellipse semi-axes and densities at high Reynolds number) into the per-link tensor
K_i, and everything else comes from the one symbolic definition. Numeric evaluations go through
CasADi-generated C code (:mod:`swimbench.kernels`), so the optimiser, the maps and the environment
all use the same expressions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from swimbench import kernels
from swimbench.checks import is_int
from swimbench.mechanism import connection_expr, curvature_expr
from swimbench.protocol import check_swimmer


@dataclass(frozen=True)
class Swimmer:
    """A three-link (or n-link) swimmer: a parameter set over the shared mechanism.

    Build it with :func:`make_swimmer`. ``params`` is the numeric vector (l, K_xx, K_yy, K_tt)
    consumed by the symbolic functions and the compiled kernels.

    :ivar fluid: ``"low"`` or ``"high"``.
    :ivar n_links: number of links (3 for the benchmark).
    :ivar link_length: l in metres.
    :ivar tensor: diagonal of K_i in the link frame.
    :ivar settings: the keyword parameters that built it, with defaults filled in.
    """

    fluid: str
    n_links: int
    link_length: float
    tensor: tuple[float, float, float]
    settings: dict = field(default_factory=dict, compare=False)

    @property
    def params(self) -> np.ndarray:
        return np.array([self.link_length, *self.tensor], dtype=float)

    @property
    def n_joints(self) -> int:
        return self.n_links - 1

    # -- symbolic: the one source of truth -------------------------------------------------------
    def connection_sx(self, alpha):
        """A(alpha) as a CasADi expression in ``alpha`` with this swimmer's parameters."""
        return connection_expr(alpha, ca.DM(self.params))

    def connection_function(self) -> ca.Function:
        """``casadi.Function('connection', [alpha], [A])`` with the parameters baked in."""
        alpha = ca.SX.sym("alpha", self.n_joints)
        return ca.Function("connection", [alpha], [self.connection_sx(alpha)], ["alpha"], ["A"])

    def curvature_function(self) -> ca.Function:
        """``casadi.Function('curvature', [alpha], [dA])``, dA of shape (3, 1); with more joints
        (3, pairs), one column per 2-D slice of :func:`swimbench.mechanism.joint_pairs`."""
        alpha = ca.SX.sym("alpha", self.n_joints)
        return ca.Function("curvature", [alpha], [curvature_expr(alpha, ca.DM(self.params))],
                           ["alpha"], ["dA"])

    # -- numeric: compiled from the same expressions ---------------------------------------------
    def connection(self, alpha) -> np.ndarray:
        """A(alpha): (2,) -> (3, 2); a leading batch shape is kept, (N, 2) -> (N, 3, 2); with
        n_joints joints (n_joints,) -> (3, n_joints)."""
        return kernels.for_swimmer(self).connection(alpha)

    def curvature(self, alpha, pair=None) -> np.ndarray:
        """dA(alpha) per body direction: (2,) -> (3,), (N, 2) -> (N, 3). With more joints,
        that of the 2-D slice ``pair`` = (j, k) of joints j and k (0-based, the others held):
        dA_{:,k}/d alpha_j - dA_{:,j}/d alpha_k, (n_joints,) -> (3,)."""
        return kernels.for_swimmer(self).curvature(alpha, pair)


def _positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


def make_swimmer(fluid: str = "low", *, n_links: int = 3, link_length: float = 0.3,
                 drag_coefficient: float = 1.0, drag_ratio: float = 2.0,
                 semi_major: float = 4.0, semi_minor: float = 1.0, fluid_density: float = 1.0,
                 link_density: float | None = None) -> Swimmer:
    """Build a swimmer for one fluid.

    Low Reynolds number (resistive force theory, slender rods), K = k diag(l, r l, r l^3 / 12):

    :param link_length: l in m (low Re only; at high Re l = 2a).
    :param drag_coefficient: k, drag per unit length per unit speed (low Re).
    :param drag_ratio: r, lateral-to-longitudinal drag ratio (low Re).

    High Reynolds number (ideal fluid, added mass of an ellipse; joints at the tips, l = 2a),
    K = diag(rho pi b^2, rho pi a^2, rho pi (a^2 - b^2)^2 / 8) + body inertia:

    :param semi_major: a in m.
    :param semi_minor: b in m.
    :param fluid_density: rho in kg/m^3.
    :param link_density: optional rho_b in kg/m^2 (planar); adds m = rho_b pi a b and
        I = m (a^2 + b^2) / 4. ``None`` (default): massless links, added mass only.
    :param n_links: number of links; the benchmark uses 3 (the protocol takes 3 to 6).
    """
    check_swimmer(fluid)
    if not is_int(n_links) or n_links < 2:
        raise ValueError(f"n_links must be an integer >= 2, got {n_links!r}")
    if fluid == "low":
        length = _positive("link_length", link_length)
        k = _positive("drag_coefficient", drag_coefficient)
        r = _positive("drag_ratio", drag_ratio)
        tensor = (k * length, k * r * length, k * r * length**3 / 12)
        settings = dict(link_length=length, drag_coefficient=k, drag_ratio=r)
    else:
        a = _positive("semi_major", semi_major)
        b = _positive("semi_minor", semi_minor)
        rho = _positive("fluid_density", fluid_density)
        if b > a:
            raise ValueError(f"semi_minor ({b}) must not exceed semi_major ({a})")
        length = 2 * a
        tensor = [rho * math.pi * b**2, rho * math.pi * a**2, rho * math.pi * (a**2 - b**2) ** 2 / 8]
        settings = dict(semi_major=a, semi_minor=b, fluid_density=rho, link_density=None)
        if link_density is not None:
            rho_b = _positive("link_density", link_density)
            mass = rho_b * math.pi * a * b
            tensor = [tensor[0] + mass, tensor[1] + mass, tensor[2] + mass * (a**2 + b**2) / 4]
            settings["link_density"] = rho_b
        if tensor[2] <= 0:
            raise ValueError("a circular massless link (a == b) has no rotational added mass; "
                             "give link_density or make semi_major > semi_minor")
        tensor = tuple(tensor)
    return Swimmer(fluid=fluid, n_links=int(n_links), link_length=length, tensor=tensor,
                   settings=dict(fluid=fluid, n_links=int(n_links), **settings))
