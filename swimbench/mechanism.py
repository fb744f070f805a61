"""The mechanism, symbolically: every CasADi expression the physics is built from.

Pure CasADi, no numbers and no other swimbench module: the compiled kernels
(:mod:`swimbench.kernels`), the swimmer objects (:mod:`swimbench.model`) and the optimiser
(:mod:`swimbench.optim`) all build on these functions, so the physics is written exactly once.

Conventions (``docs/design.md``):

* A chain of identical links, link 1 -- joint 1 -- link 2 -- joint 2 -- link 3 for the benchmark.
* Body frame g = (x, y, theta) in SE(2) at the centre of **link 1**, x-axis along link 1 pointing
  toward joint 1, which sits at +l/2. Lengths in metres, angles in radians, counter-clockwise
  positive.
* Shape alpha = (alpha_1, ..., alpha_{n-1}): alpha_j is the angle of link j+1 relative to link j.
* Body velocity xi = (xi_x, xi_y, xi_theta); g_dot = T_e L_g xi, i.e.
  x_dot = cos(theta) xi_x - sin(theta) xi_y, y_dot = sin(theta) xi_x + cos(theta) xi_y,
  theta_dot = xi_theta; local connection xi = -A(alpha) alpha_dot.
* Curvature dA_i = dA_{i,2}/d alpha_1 - dA_{i,1}/d alpha_2, by automatic differentiation; with
  more joints, that of each 2-D slice of the shape space, joints (j, k) with j < k (the other
  joints held): dA^{jk}_i = dA_{i,k}/d alpha_j - dA_{i,j}/d alpha_k (:func:`joint_pairs`).

Each link i has a constant 3x3 tensor K_i in its own frame and a Jacobian J_i(alpha) that maps
(xi, alpha_dot) to the link's own body velocity. Zero net drag (low Re) or zero momentum from rest
(high Re) is the same linear constraint

    sum_i J_{i,xi}^T K_i (J_{i,xi} xi + J_{i,alpha} alpha_dot) = 0   ->   A = omega_1^{-1} omega_2.

The swimmer parameters enter as one vector ``params`` = (l, K_xx, K_yy, K_thetatheta)
(:data:`N_PARAMS` numbers; :func:`swimbench.model.make_swimmer` computes them per fluid).

The protocol step (:func:`protocol_step_expr`), in order: the action alpha_dot (rad/s) is clipped
to [-v_max, v_max]; it is cut so that no joint crosses its limit (a_i clipped to
[(-alpha_max - alpha_i) / dt, (alpha_max - alpha_i) / dt], so a joint driven into a limit stops
exactly at it and a joint held against it does not move); the swimmer is advanced with that action
held (:func:`step_expr`: alpha moves linearly, g by RK4). The optimiser uses :func:`step_expr`
directly, with the limits as constraints instead of clips, so that its objective is smooth.
"""

from __future__ import annotations

import functools

import casadi as ca

N_PARAMS = 4  #: length of the parameter vector (l, K_xx, K_yy, K_thetatheta)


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


def joint_pairs(n_joints: int) -> list[tuple[int, int]]:
    """The 2-D coordinate slices of an ``n_joints``-dimensional shape space, as pairs (j, k) of
    joint indices (0-based, j < k), in the order of :func:`curvature_expr`'s columns; one pair,
    (0, 1), for the three-link swimmer."""
    return [(j, k) for j in range(n_joints) for k in range(j + 1, n_joints)]


@functools.lru_cache(maxsize=None)
def _symbolic(n_joints: int) -> dict[str, ca.Function]:
    """Connection, curvature (one column per joint pair) and, for two joints, total curvature as
    SX functions of (alpha, params)."""
    alpha = ca.SX.sym("alpha", n_joints)
    params = ca.SX.sym("params", N_PARAMS)
    conn = _build_connection(alpha, params)
    funcs = {"connection": ca.Function("connection", [alpha, params], [conn])}
    if n_joints >= 2:
        d_conn = ca.horzcat(*[ca.jacobian(conn[:, k], alpha)[:, j]
                              - ca.jacobian(conn[:, j], alpha)[:, k]
                              for j, k in joint_pairs(n_joints)])
        funcs["curvature"] = ca.Function("curvature", [alpha, params], [d_conn])
    if n_joints == 2:
        u, v = -conn[:, 0], -conn[:, 1]
        bracket = ca.vertcat(u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], 0)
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
    """Exterior derivative of the connection, by automatic differentiation: for two joints dA
    (3 x 1), dA_i = dA_{i,2}/d alpha_1 - dA_{i,1}/d alpha_2; for n joints one column per 2-D
    slice (j, k) of :func:`joint_pairs`, dA_{i,k}/d alpha_j - dA_{i,j}/d alpha_k (3 x pairs)."""
    return _symbolic(alpha.shape[0])["curvature"](alpha, params)


def total_curvature_expr(alpha, params):
    """Lie-bracket-corrected total curvature DA = d(-A) + [-A_1, -A_2] (3,), in se(2).

    The se(2) bracket of body velocities u, v (the matrix commutator of their hat forms) is
    [u, v] = (u_y v_theta - u_theta v_y, u_theta v_x - u_x v_theta, 0). The bracket term is what
    makes the body-velocity integral approximate the true net displacement better.
    """
    return _symbolic(2)["total_curvature"](alpha, params)


#: RK4 sub-steps per environment step. One classical RK4 step per dt = 0.04 s agrees with a
#: 64-sub-step reference to 2e-11 m (low Re, of 0.12 m travelled) and 2.5e-8 m (high Re, of 30 m)
#: over the whole BFG episode: about 1e-9 of the distance, a thousand times below the 1e-6 to which
#: scores are compared. A second sub-step would cost 60 % more per step for accuracy nothing sees.
RK4_SUBSTEPS = 1


def step_expr(connection, state, action, dt, substeps: int = RK4_SUBSTEPS):
    """One environment step, symbolically: the action is held, the shape moves linearly.

    :param connection: callable alpha -> A(alpha) (3 x n_joints CasADi expression).
    :param state: CasADi column (x, y, theta, alpha_1, ..., alpha_{n-1}); metres and radians.
    :param action: joint velocities alpha_dot (rad/s), held constant over the step.
    :param dt: step length in seconds (number or symbol).
    :param substeps: classical RK4 sub-steps for g; alpha(t) = alpha_0 + t alpha_dot is exact.
    :return: the next state, same layout.
    """
    g, alpha = state[0:3], state[3:]
    h = dt / substeps
    # A depends on time only through alpha(t), so the body velocity is needed at the half-sub-step
    # points t_j = j h / 2 alone; each is computed once and shared by the RK4 stages.
    xi = [-connection(alpha + (j * h / 2) * action) @ action for j in range(2 * substeps + 1)]

    def g_dot(g_now, xi_now):
        c, s = ca.cos(g_now[2]), ca.sin(g_now[2])
        return ca.vertcat(c * xi_now[0] - s * xi_now[1], s * xi_now[0] + c * xi_now[1], xi_now[2])

    for k in range(substeps):
        k1 = g_dot(g, xi[2 * k])
        k2 = g_dot(g + h / 2 * k1, xi[2 * k + 1])
        k3 = g_dot(g + h / 2 * k2, xi[2 * k + 1])
        k4 = g_dot(g + h * k3, xi[2 * k + 2])
        g = g + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.vertcat(g, alpha + dt * action)


def protocol_step_expr(connection, state, action, dt, alpha_max, v_max):
    """Steps 1-3 above, symbolically: returns (next state, applied action).

    The final clip of alpha only removes rounding: after the cut a joint lands on its limit up to
    one unit in the last place.
    """
    alpha = state[3:]
    applied = ca.fmin(ca.fmax(action, -v_max), v_max)
    applied = ca.fmin(ca.fmax(applied, (-alpha_max - alpha) / dt), (alpha_max - alpha) / dt)
    nxt = step_expr(connection, state, applied, dt)
    nxt = ca.vertcat(nxt[:3], ca.fmin(ca.fmax(nxt[3:], -alpha_max), alpha_max))
    return nxt, applied
