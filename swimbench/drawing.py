"""Drawing the swimmer in the plane: link end points in world coordinates and an RGB frame."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from swimbench.mechanism import link_frames


@functools.lru_cache(maxsize=None)
def _frames_function(n_joints: int) -> ca.Function:
    alpha = ca.SX.sym("alpha", n_joints)
    length = ca.SX.sym("l")
    frames = link_frames(alpha, length)
    out = ca.horzcat(*[ca.vertcat(p, h) for p, h, _ in frames])  # 3 x n_links: x, y, heading
    return ca.Function("link_frames", [alpha, length], [out])


def link_segments(swimmer, state) -> np.ndarray:
    """End points of every link in the world frame, shape (n_links, 2, 2): [link, end, xy] in m.

    :param state: (x, y, theta, alpha_1, ..., alpha_{n-1}).
    """
    state = np.asarray(state, dtype=float)
    x, y, theta = state[:3]
    local = np.array(_frames_function(swimmer.n_joints)(state[3:], swimmer.link_length))
    c, s = np.cos(theta), np.sin(theta)
    centres = np.stack([x + c * local[0] - s * local[1], y + s * local[0] + c * local[1]], axis=1)
    heading = theta + local[2]
    half = swimmer.link_length / 2 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return np.stack([centres - half, centres + half], axis=1)


def _others(n_links: int) -> str:
    """The legend's name of links 2 to n_links."""
    return "links 2, 3" if n_links == 3 else f"links 2-{n_links}"


def swimmer_figure(swimmer, state, path, size: int = 400):
    """The frame of :func:`draw_swimmer` as a matplotlib Figure (with its Agg canvas), before it
    is rasterised."""
    # imported here: matplotlib takes about 0.7 s, which every environment (and so every
    # ``swimbench`` command) would otherwise pay for a frame it rarely draws
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 4), dpi=size / 4)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.17, 0.14, 0.78, 0.78])
    segments = link_segments(swimmer, state)
    if len(path) > 1:
        ax.plot(path[:, 0], path[:, 1], color="0.6", lw=1)
    for k, seg in enumerate(segments):
        ax.plot(seg[:, 0], seg[:, 1], lw=3, color="C0" if k else "C3", solid_capstyle="round",
                label=None if k > 1 else ("link 1 (body frame)" if k == 0
                                          else _others(len(segments))))
    span = 2.2 * swimmer.link_length * swimmer.n_links / 2
    cx, cy = state[0], state[1]
    ax.set_xlim(cx - span, cx + span)
    ax.set_ylim(cy - span, cy + span)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.tick_params(labelsize=7)
    ax.legend(loc="upper right", fontsize=7)
    return fig


def draw_swimmer(swimmer, state, path, size: int = 400) -> np.ndarray:
    """An RGB frame (size, size, 3) of the links (link 1, which carries the body frame, in red;
    the others in blue, named in a legend) and the path of link 1's centre (grey)."""
    fig = swimmer_figure(swimmer, state, path, size)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
