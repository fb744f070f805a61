"""Geometry of the reconstruction: body-velocity integrals and grids of A and dA.

Conventions follow :mod:`swimbench.mechanism` (which also holds the SE(2) step): xi = -A(alpha)
alpha_dot is the body velocity of link 1's centre frame.
"""

from __future__ import annotations

import numpy as np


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


def _slice_points(swimmer, a1, a2, pair) -> np.ndarray:
    """Shapes (M, n_joints) of a grid in the 2-D slice of joints ``pair`` = (j, k) (0-based):
    alpha_j = a1, alpha_k = a2, every other joint held at 0 rad (straight)."""
    j, k = pair
    points = np.zeros((a1.size, swimmer.n_joints))
    points[:, j], points[:, k] = a1.ravel(), a2.ravel()
    return points


def tabulate_connection(swimmer, a1, a2, pair=None) -> np.ndarray:
    """A on a grid: array of shape a1.shape + (3, 2). With ``pair`` = (j, k) (an N-link
    swimmer's 2-D slice, :func:`_slice_points`): the columns of joints j and k."""
    if pair is None:
        points = np.stack([a1.ravel(), a2.ravel()], axis=1)
        return swimmer.connection(points).reshape(a1.shape + (3, 2))
    conn = swimmer.connection(_slice_points(swimmer, a1, a2, pair))[..., list(pair)]
    return conn.reshape(a1.shape + (3, 2))


def tabulate_curvature(swimmer, a1, a2, pair=None) -> np.ndarray:
    """dA on a grid: array of shape a1.shape + (3,). With ``pair`` = (j, k): the curvature of
    an N-link swimmer's 2-D slice of joints j and k, the others held at 0
    (:meth:`swimbench.model.Swimmer.curvature`)."""
    if pair is None:
        points = np.stack([a1.ravel(), a2.ravel()], axis=1)
        return swimmer.curvature(points).reshape(a1.shape + (3,))
    points = _slice_points(swimmer, a1, a2, pair)
    return swimmer.curvature(points, tuple(pair)).reshape(a1.shape + (3,))
