"""An independent numeric model of the N-link swimmer, for tests only.

It shares no code with swimbench, nor with ``independent.py`` (the three-link check): the chain is
walked link by link in the world frame, each link's velocity propagated from the one before it
(the velocity of a point of a rigid link, v_B = v_A + phi_dot e_perp (B - A), across every joint),
the fluid's force on a link written in the world frame, F_i = -R_i K R_i^T v_i, and its moment
about link 1's centre added up. Zero net force and moment is linear in (xi, alpha_dot); it is
solved column by column for A(alpha), xi = -A alpha_dot. The trajectory is integrated by many small
classical RK4 steps with the shape moving linearly, as the environment holds an action.
Everything is NumPy; nothing is symbolic or differentiated.
"""

from __future__ import annotations

import numpy as np


def _perp(angle: float) -> np.ndarray:
    return np.array([-np.sin(angle), np.cos(angle)])


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


def net_wrench(alpha, xi, alpha_dot, length, tensor) -> np.ndarray:
    """Net fluid force (world x, y) and moment about link 1's centre on the swimmer at g = 0
    (the world frame is link 1's frame), for body velocity ``xi`` and shape velocity
    ``alpha_dot``; ``tensor`` = (K_xx, K_yy, K_thetatheta) of each link in its own frame."""
    kx, ky, kt = tensor
    heading, rate = 0.0, xi[2]
    centre, velocity = np.zeros(2), np.array(xi[:2], dtype=float)
    force, moment = np.zeros(2), 0.0
    for i in range(len(alpha) + 1):
        if i > 0:  # across joint i: from link i's centre to the joint, then to link i+1's centre
            joint = centre + length / 2 * _unit(heading)
            joint_velocity = velocity + length / 2 * rate * _perp(heading)
            heading, rate = heading + alpha[i - 1], rate + alpha_dot[i - 1]
            centre = joint + length / 2 * _unit(heading)
            velocity = joint_velocity + length / 2 * rate * _perp(heading)
        along, across = _unit(heading), _perp(heading)
        f = -(kx * (along @ velocity) * along + ky * (across @ velocity) * across)
        force += f
        moment += centre[0] * f[1] - centre[1] * f[0] - kt * rate
    return np.array([force[0], force[1], moment])


def connection(alpha, length, tensor) -> np.ndarray:
    """A(alpha), (3, n_joints), with xi = -A alpha_dot: the wrench is linear in (xi, alpha_dot),
    W = M_xi xi + M_alpha alpha_dot = 0, so A = M_xi^-1 M_alpha."""
    alpha = np.asarray(alpha, dtype=float)
    n = len(alpha)
    m_xi = np.column_stack([net_wrench(alpha, e, np.zeros(n), length, tensor) for e in np.eye(3)])
    m_alpha = np.column_stack([net_wrench(alpha, np.zeros(3), e, length, tensor)
                               for e in np.eye(n)])
    return np.linalg.solve(m_xi, m_alpha)


def rollout(alpha0, actions, dt, length, tensor, substeps: int = 8) -> np.ndarray:
    """Final pose (x, y, theta) after holding each action (rad/s) for ``dt`` s from g = 0,
    alpha = alpha0 (no limits: pass actions inside them), by ``substeps`` RK4 steps per action."""
    g = np.zeros(3)
    alpha = np.asarray(alpha0, dtype=float)
    h = dt / substeps

    def g_dot(pose, shape, rate):
        body = -connection(shape, length, tensor) @ rate
        c, s = np.cos(pose[2]), np.sin(pose[2])
        return np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])

    for a in np.asarray(actions, dtype=float):
        for k in range(substeps):
            start = alpha + k * h * a
            k1 = g_dot(g, start, a)
            k2 = g_dot(g + h / 2 * k1, start + h / 2 * a, a)
            k3 = g_dot(g + h / 2 * k2, start + h / 2 * a, a)
            k4 = g_dot(g + h * k3, start + h * a, a)
            g = g + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        alpha = alpha + dt * a
    return g
