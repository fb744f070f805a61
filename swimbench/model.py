"""Articulated swimmers: one mechanism, two fluids.

A swimmer is a chain of identical links, link 1 -- joint 1 -- link 2 -- joint 2 -- link 3 for the
three-link benchmark. Conventions (``shared/DESIGN.md``):

* Body frame g = (x, y, theta) in SE(2) at the centre of **link 1**, x-axis along link 1 pointing
  toward joint 1, which sits at +l/2. Lengths in metres, angles in radians, counter-clockwise
  positive.
* Shape alpha = (alpha_1, ..., alpha_{n-1}): alpha_j is the angle of link j+1 relative to link j.
* Body velocity xi = (xi_x, xi_y, xi_theta); g_dot = T_e L_g xi; local connection xi = -A(alpha) alpha_dot.
* Curvature dA_i = dA_{i,2}/d alpha_1 - dA_{i,1}/d alpha_2, by automatic differentiation.

The mechanism: each link i has a constant 3x3 tensor K_i in its own frame and a Jacobian J_i(alpha)
that maps (xi, alpha_dot) to the link's own body velocity. Zero net drag (low Re) or zero momentum
from rest (high Re) is the same linear constraint

    sum_i J_{i,xi}^T K_i (J_{i,xi} xi + J_{i,alpha} alpha_dot) = 0   ->   A = omega_1^{-1} omega_2.

Only K differs between the fluids (:func:`make_swimmer` holds the two parameter sets). The
mechanism is written once, symbolically, in CasADi (:func:`connection_expr`); every numeric
evaluation goes through CasADi-generated C code (:mod:`swimbench.kernels`), so the optimiser, the
maps and the environment all use the same definition.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

FLUIDS = ("low", "high")


def link_frames(alpha, length):
    """Pose of each link's centre frame in the body frame (link 1's centre frame).

    :param alpha: shape, a CasADi column of n-1 joint angles (rad).
    :param length: link length l (m), the same for every link.
    :return: list of (position (2,), heading, unit direction (2,)) per link, link 1 first.
    """
    frames = [(ca.vertcat(0, 0), ca.SX(0), ca.vertcat(1, 0))]
    joint = ca.vertcat(length / 2, 0)
    heading = ca.SX(0)
    for j in range(alpha.shape[0]):
        heading = heading + alpha[j]
        direction = ca.vertcat(ca.cos(heading), ca.sin(heading))
        frames.append((joint + length / 2 * direction, heading, direction))
        joint = joint + length * direction
    return frames


def link_jacobians(alpha, length):
    """J_{i,xi} (3x3) and J_{i,alpha} (3x(n-1)) for every link.

    The link's body velocity is J_{i,xi} xi + J_{i,alpha} alpha_dot: the velocity of the link's
    centre frame, expressed in that frame.
    """
    jacobians = []
    for position, heading, (c, s) in ((p, h, (d[0], d[1])) for p, h, d in link_frames(alpha, length)):
        to_link = ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))  # R(heading)^T
        px, py = position[0], position[1]
        rigid = ca.vertcat(ca.horzcat(1, 0, -py), ca.horzcat(0, 1, px))  # v + w x p
        j_xi = ca.vertcat(to_link @ rigid, ca.horzcat(0, 0, 1))
        j_alpha = ca.vertcat(to_link @ ca.jacobian(position, alpha), ca.jacobian(heading, alpha))
        jacobians.append((j_xi, j_alpha))
    return jacobians


def _build_connection(alpha, params):
    """omega_1^{-1} omega_2 for purely symbolic ``alpha`` and ``params`` (see :func:`connection_expr`)."""
    length = params[0]
    tensor = ca.diag(params[1:4])
    omega1 = ca.SX.zeros(3, 3)
    omega2 = ca.SX.zeros(3, alpha.shape[0])
    for j_xi, j_alpha in link_jacobians(alpha, length):
        omega1 += j_xi.T @ tensor @ j_xi
        omega2 += j_xi.T @ tensor @ j_alpha
    return ca.solve(omega1, omega2)


@functools.lru_cache(maxsize=None)
def _symbolic(n_joints: int) -> dict[str, ca.Function]:
    """Connection, curvature and total curvature as SX functions of (alpha, params)."""
    alpha = ca.SX.sym("alpha", n_joints)
    params = ca.SX.sym("params", 4)
    conn = _build_connection(alpha, params)
    funcs = {"connection": ca.Function("connection", [alpha, params], [conn])}
    if n_joints == 2:
        d_conn = ca.jacobian(conn[:, 1], alpha)[:, 0] - ca.jacobian(conn[:, 0], alpha)[:, 1]
        u, v = -conn[:, 0], -conn[:, 1]
        bracket = ca.vertcat(u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], 0)
        funcs["curvature"] = ca.Function("curvature", [alpha, params], [d_conn])
        funcs["total_curvature"] = ca.Function("total_curvature", [alpha, params],
                                               [-d_conn + bracket])
    return funcs


def connection_expr(alpha, params):
    """Local connection A(alpha), shape (3, n-1), as a CasADi expression (or DM for numbers).

    :param alpha: n-1 joint angles (rad): CasADi SX/MX expression, DM or array.
    :param params: (l, K_xx, K_yy, K_thetatheta): link length (m) and the diagonal of the per-link
        tensor in the link frame (drag coefficients, or added mass plus body inertia).
    """
    return _symbolic(alpha.shape[0])["connection"](alpha, params)


def curvature_expr(alpha, params):
    """Exterior derivative dA (3,) of a two-joint connection, by automatic differentiation:
    dA_i = dA_{i,2}/d alpha_1 - dA_{i,1}/d alpha_2."""
    return _symbolic(2)["curvature"](alpha, params)


def total_curvature_expr(alpha, params):
    """Lie-bracket-corrected total curvature DA = d(-A) + [-A_1, -A_2] (3,), in se(2).

    The se(2) bracket of body velocities u, v (the matrix commutator of their hat forms) is
    [u, v] = (u_y v_theta - u_theta v_y, u_theta v_x - u_x v_theta, 0). The bracket term is what
    makes the body-velocity integral approximate the true net displacement better.
    """
    return _symbolic(2)["total_curvature"](alpha, params)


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
        """``casadi.Function('curvature', [alpha], [dA])``, dA of shape (3, 1)."""
        alpha = ca.SX.sym("alpha", self.n_joints)
        return ca.Function("curvature", [alpha], [curvature_expr(alpha, ca.DM(self.params))],
                           ["alpha"], ["dA"])

    # -- numeric: compiled from the same expressions ---------------------------------------------
    def connection(self, alpha) -> np.ndarray:
        """A(alpha): (2,) -> (3, 2); a leading batch shape is kept, (N, 2) -> (N, 3, 2)."""
        from swimbench import kernels

        return kernels.for_swimmer(self).connection(alpha)

    def curvature(self, alpha) -> np.ndarray:
        """dA(alpha) per body direction: (2,) -> (3,), (N, 2) -> (N, 3)."""
        from swimbench import kernels

        return kernels.for_swimmer(self).curvature(alpha)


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
    :param n_links: number of links; the benchmark uses 3 (curvature needs exactly 2 joints).
    """
    if fluid not in FLUIDS:
        raise ValueError(f"unknown swimmer {fluid!r}; choose one of {', '.join(FLUIDS)}")
    if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)) or n_links < 2:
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
