"""Animations of swimmers: several policies side by side, as a GIF (``swimbench animate``).

Each policy is played for one episode (:func:`swimbench.evaluation.run_episode` with ``record``),
and every ``every``-th step becomes a frame: per policy, the links in the plane with the path of
link 1's centre so far, and below it the shape in the joint-limit box with its trace (for more
than three links, its first two joints). The GIF is
written by matplotlib's Pillow writer to a temporary name and renamed into place.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swimbench.drawing import link_segments
from swimbench.evaluation import run_episode
from swimbench.model import make_swimmer
from swimbench.protocol import ALPHA_MAX, DT, LINKS

COLOURS = ("tab:green", "tab:brown", "tab:red", "tab:blue", "tab:purple", "tab:orange")


def record(policies, swimmer: str, task: str, links: int = LINKS) -> list[dict]:
    """One recorded episode per (label, policy) of the ``links``-link swimmer: label, return,
    poses (T+1, 3), shapes (T+1, links - 1)."""
    model = make_swimmer(swimmer, n_links=links)
    episodes = []
    for label, policy in policies:
        ep = run_episode(policy, model, task, record=True)
        episodes.append({"label": label, "return": ep["return"], "poses": ep["poses"],
                         "shapes": ep["observations"][:, :model.n_joints]})
    return episodes


def animate(episodes: list[dict], swimmer: str, task: str, path, *, every: int = 5,
            fps: int = 25, dpi: int = 80, links: int = LINKS) -> Path:
    """Write the GIF of ``episodes`` (from :func:`record`, of ``links``-link swimmers) to
    ``path``; returns the path.

    :param every: steps per frame (5: 200 frames for the 1000-step episode, 8 s at 25 fps).
    """
    import matplotlib  # imported here: about 0.7 s that only an animation needs

    matplotlib.use("Agg")
    from matplotlib.animation import PillowWriter
    from matplotlib.figure import Figure

    model = make_swimmer(swimmer, n_links=links)
    n = len(episodes)
    fig = Figure(figsize=(3.2 * n, 5.4), dpi=dpi)
    grid = fig.add_gridspec(2, n, height_ratios=(1.4, 1))
    steps = range(0, len(episodes[0]["poses"]), every)
    # one square frame for all panels, holding every link at every frame
    ends = np.vstack([link_segments(model, np.r_[ep["poses"][k], ep["shapes"][k]]).reshape(-1, 2)
                      for ep in episodes for k in steps if k < len(ep["poses"])])
    centre = (ends.min(axis=0) + ends.max(axis=0)) / 2
    half = 0.55 * float(np.max(ends.max(axis=0) - ends.min(axis=0)))
    (x_lo, y_lo), (x_hi, y_hi) = centre - half, centre + half
    artists = []
    for i, ep in enumerate(episodes):
        colour = COLOURS[i % len(COLOURS)]
        plane = fig.add_subplot(grid[0, i])
        plane.set_xlim(x_lo, x_hi)
        plane.set_ylim(y_lo, y_hi)
        plane.set_aspect("equal", adjustable="box")
        plane.set_title(f"{ep['label']}\nreturn {ep['return']:.1f}", fontsize=8)
        plane.tick_params(labelsize=6)
        plane.set_xlabel("x (m)", fontsize=6)
        trail, = plane.plot([], [], color=colour, lw=0.8, alpha=0.6)
        segments = [plane.plot([], [], color=colour, lw=2.5, solid_capstyle="round")[0]
                    for _ in range(model.n_links)]
        box = fig.add_subplot(grid[1, i])
        box.plot([-ALPHA_MAX, ALPHA_MAX, ALPHA_MAX, -ALPHA_MAX, -ALPHA_MAX],
                 [-ALPHA_MAX, -ALPHA_MAX, ALPHA_MAX, ALPHA_MAX, -ALPHA_MAX], color="0.4", lw=0.8)
        box.set_xlim(-1.15 * ALPHA_MAX, 1.15 * ALPHA_MAX)
        box.set_ylim(-1.15 * ALPHA_MAX, 1.15 * ALPHA_MAX)
        box.set_aspect("equal")
        box.set_xlabel(r"$\alpha_1$ (rad)", fontsize=6)
        box.set_ylabel(r"$\alpha_2$ (rad)", fontsize=6)
        box.tick_params(labelsize=6)
        shape_trail, = box.plot([], [], color=colour, lw=0.8)
        point, = box.plot([], [], "o", color=colour, ms=4)
        artists.append((ep, trail, segments, shape_trail, point))
    title = fig.suptitle("", fontsize=9)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part.gif")
    writer = PillowWriter(fps=fps)
    try:
        with writer.saving(fig, str(tmp), dpi):
            for k in steps:
                for ep, trail, segments, shape_trail, point in artists:
                    k_ep = min(k, len(ep["poses"]) - 1)
                    state = np.r_[ep["poses"][k_ep], ep["shapes"][k_ep]]
                    trail.set_data(ep["poses"][:k_ep + 1, 0], ep["poses"][:k_ep + 1, 1])
                    for line, seg in zip(segments, link_segments(model, state)):
                        line.set_data(seg[:, 0], seg[:, 1])
                    shape_trail.set_data(ep["shapes"][:k_ep + 1, 0], ep["shapes"][:k_ep + 1, 1])
                    point.set_data([ep["shapes"][k_ep, 0]], [ep["shapes"][k_ep, 1]])
                body = "" if links == LINKS else f", {links} links"
                title.set_text(f"{swimmer} Re{body}, {task} task: t = {k * DT:4.1f} s")
                writer.grab_frame()
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
