"""Geometry of the reconstruction: SE(2) integration, body-velocity integrals, grids of A and dA.

Conventions follow :mod:`swimbench.model`: xi = -A(alpha) alpha_dot is the body velocity of link 1's
centre frame; g = (x, y, theta) is integrated in world coordinates with g_dot = T_e L_g xi, i.e.
x_dot = cos(theta) xi_x - sin(theta) xi_y, y_dot = sin(theta) xi_x + cos(theta) xi_y,
theta_dot = xi_theta.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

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


def body_velocity_integral(swimmer, loop, samples: int = 512) -> np.ndarray:
    """The body-velocity integral of a closed loop in shape space, int -A(alpha) d alpha.

    It is exact in theta and approximates the net translation for small loops (Hatton & Choset).

    :param swimmer: a :class:`swimbench.model.Swimmer`.
    :param loop: callable s -> alpha(s) of shape (N, 2) for s in [0, 1), periodic with period 1;
        or an (M, 2) array of points of a closed polygon (the last point joins the first).
    :param samples: number of points for a callable loop; the periodic trapezoid rule converges
        spectrally for smooth loops.
    :return: (3,) in (m, m, rad).
    """
    if callable(loop):
        s = np.arange(samples) / samples
        points = np.asarray(loop(s), dtype=float)
        # spectral derivative of the periodic samples
        freq = np.fft.fftfreq(samples, d=1.0 / samples) * 2j * np.pi
        tangent = np.real(np.fft.ifft(freq[:, None] * np.fft.fft(points, axis=0), axis=0))
        conn = swimmer.connection(points)
        return -np.einsum("nij,nj->i", conn, tangent) / samples
    points = np.asarray(loop, dtype=float)
    nxt = np.roll(points, -1, axis=0)
    mid = (points + nxt) / 2
    conn = swimmer.connection(mid)
    return -np.einsum("nij,nj->i", conn, nxt - points)


def shape_grid(limit: float = np.pi, resolution: int = 101):
    """A square grid of shapes: returns (a1, a2) meshgrid arrays of shape (resolution, resolution),
    indexed [i2, i1] as matplotlib expects (rows vary with alpha_2)."""
    values = np.linspace(-limit, limit, resolution)
    return np.meshgrid(values, values)


def tabulate_connection(swimmer, a1, a2) -> np.ndarray:
    """A on a grid: array of shape a1.shape + (3, 2)."""
    points = np.stack([a1.ravel(), a2.ravel()], axis=1)
    return swimmer.connection(points).reshape(a1.shape + (3, 2))


def tabulate_curvature(swimmer, a1, a2) -> np.ndarray:
    """dA on a grid: array of shape a1.shape + (3,)."""
    points = np.stack([a1.ravel(), a2.ravel()], axis=1)
    return swimmer.curvature(points).reshape(a1.shape + (3,))
