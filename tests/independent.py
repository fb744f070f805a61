"""An independent numeric model of the three-link swimmer, for tests only.

It shares no code with swimbench: link poses are written out by hand in the world frame, link
velocities come from finite differences of those poses, and the connection is found by solving the
force (or momentum) balance column by column. It agrees with swimbench to finite-difference
accuracy (about 1e-8), which is enough to catch a wrong sign, frame or Jacobian.
"""

from __future__ import annotations

import numpy as np


def link_poses(g, alpha, length):
    """World poses (x, y, heading) of the three link centres, shape (3, 3)."""
    x, y, theta = g
    headings = np.array([theta, theta + alpha[0], theta + alpha[0] + alpha[1]])
    centres = [np.array([x, y])]
    joint = centres[0] + length / 2 * np.array([np.cos(theta), np.sin(theta)])
    for h in headings[1:]:
        direction = np.array([np.cos(h), np.sin(h)])
        centres.append(joint + length / 2 * direction)
        joint = joint + length * direction
    return np.column_stack([np.array(centres), headings])


def link_body_velocities(g, alpha, xi, alpha_dot, length, eps=1e-6):
    """Each link's body velocity (in its own frame) when the body moves with xi and the shape with
    alpha_dot, by central differences of the world poses along exp(t xi), alpha + t alpha_dot."""

    def pose_at(t):
        x, y, theta = g
        # world velocity of the body frame: g_dot = R(theta) xi; first order is enough for a
        # central difference of a smooth path, so integrate the body velocity exactly:
        vx, vy, w = xi
        if abs(w) < 1e-12:
            dx, dy = vx * t, vy * t
        else:
            dx = (np.sin(w * t) * vx - (1 - np.cos(w * t)) * vy) / w
            dy = ((1 - np.cos(w * t)) * vx + np.sin(w * t) * vy) / w
        c, s = np.cos(theta), np.sin(theta)
        gt = (x + c * dx - s * dy, y + s * dx + c * dy, theta + w * t)
        return link_poses(gt, np.asarray(alpha) + t * np.asarray(alpha_dot), length)

    rates = (pose_at(eps) - pose_at(-eps)) / (2 * eps)
    poses = link_poses(g, alpha, length)
    out = np.empty((3, 3))
    for i, (pose, rate) in enumerate(zip(poses, rates)):
        c, s = np.cos(pose[2]), np.sin(pose[2])
        out[i] = [c * rate[0] + s * rate[1], -s * rate[0] + c * rate[1], rate[2]]
    return out


def body_wrench(g, alpha, xi, alpha_dot, length, tensor):
    """Sum over links of K u_i expressed as a wrench in the body frame of link 1 (the net drag
    force at low Re up to sign, the total momentum at high Re)."""
    poses = link_poses(g, alpha, length)
    u = link_body_velocities(g, alpha, xi, alpha_dot, length)
    x, y, theta = g
    total = np.zeros(3)
    for pose, ui in zip(poses, u):
        p_link = np.asarray(tensor) * ui  # K diagonal, in the link frame
        c, s = np.cos(pose[2]), np.sin(pose[2])
        f_world = np.array([c * p_link[0] - s * p_link[1], s * p_link[0] + c * p_link[1]])
        r = pose[:2] - np.array([x, y])
        torque = p_link[2] + r[0] * f_world[1] - r[1] * f_world[0]
        cb, sb = np.cos(theta), np.sin(theta)
        total += [cb * f_world[0] + sb * f_world[1], -sb * f_world[0] + cb * f_world[1], torque]
    return total


def connection(alpha, length, tensor):
    """A(alpha) (3, 2) with xi = -A alpha_dot, from the balance sum = 0 being linear in (xi, alpha_dot)."""
    g = (0.0, 0.0, 0.0)
    omega1 = np.column_stack([body_wrench(g, alpha, e, (0, 0), length, tensor) for e in np.eye(3)])
    omega2 = np.column_stack([body_wrench(g, alpha, (0, 0, 0), e, length, tensor) for e in np.eye(2)])
    return np.linalg.solve(omega1, omega2)
