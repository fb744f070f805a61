"""The figure of one reference optimum (a Fourier gait or the ceiling), beside its JSON.

Three panels: the shape-space loop over the dA_x curvature map with the BFG loop and the joint
limits (with more than two joints: the loop in each plane of neighbouring joints (alpha_j,
alpha_{j+1}), in the joint box, beside the serpenoid's); the joint angles against time over the
episode; the path of link 1's centre in the plane, with the swimmer drawn at a few instants.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from swimbench.drawing import link_segments
from swimbench.dynamics import rollout
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.maps import plot_curvature
from swimbench.protocol import LINKS
from swimbench.variants import Variant


def _trajectory(result: dict):
    """(swimmer, label, gait or None, states (T + 1, 3 + n_joints)) of a result, replayed in the
    protocol (a record without ``links`` is a three-link swimmer's)."""
    s = result["settings"]
    # the swimmer its settings record (a link density, a low-Re geometry), not the nominal one
    swimmer = Variant.of_record(result).swimmer(result["swimmer"], result.get("links", LINKS))
    if result["kind"] == "fourier":
        gait = FourierGait.from_dict(result["gait"])
        actions = GaitPolicy(gait, s["dt"]).actions(s["steps"])
        label = f"Fourier-{result['harmonics']} optimum"
    else:
        gait, actions, label = None, np.asarray(result["actions"]), "ceiling"
    run = rollout(swimmer, actions, alpha0=s["alpha0"], dt=s["dt"], alpha_max=s["alpha_max"],
                  v_max=s["v_max"])
    return swimmer, label, gait, run["states"]


def plot_optimum(fig, result: dict) -> None:
    """Draw the three panels of ``result`` (a ``fourier-*`` or ``ceiling-*`` record) on ``fig``."""
    swimmer, label, gait, states = _trajectory(result)
    s = result["settings"]
    amax = s["alpha_max"]
    ax_map, ax_t, ax_xy = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.1, 1.3, 1.3]})
    nj = swimmer.n_joints
    if nj == 2:
        loops = [(bfg(), "BFG", "C2")] + ([(gait, label, "C1")] if gait is not None else [])
        plot_curvature(ax_map, swimmer, loops=loops, alpha_max=amax, extent=1.3 * amax,
                       resolution=121)
        if gait is None:
            ax_map.plot(states[:, 3], states[:, 4], color="C1", lw=1.2, label=label)
            ax_map.legend(loc="lower left", fontsize=8)
    else:
        _plot_joint_planes(ax_map, swimmer, states, label, amax)

    t = np.arange(len(states)) * s["dt"]
    for j in range(nj):
        ax_t.plot(t, states[:, 3 + j], label=rf"$\alpha_{j + 1}$")
    for sign in (1, -1):
        ax_t.axhline(sign * amax, color="k", ls="--", lw=0.8)
    ax_t.set_xlabel("t (s)")
    ax_t.set_ylabel("joint angle (rad)")
    ax_t.set_title(f"{label}: return {result['return']:.2f} "
                   f"({result['ratio_to_bfg']:.2f} x BFG)")
    ax_t.legend(loc="upper right", fontsize=8)

    ax_xy.plot(states[:, 0], states[:, 1], color="0.3", lw=1, label="centre of link 1")
    for k, (shade, when) in enumerate(((0.35, "start"), (1.0, "end"))):
        for j, seg in enumerate(link_segments(swimmer, states[-k])):
            ax_xy.plot(seg[:, 0], seg[:, 1], color="C3" if j == 0 else "C0", lw=1.5,
                       alpha=shade, solid_capstyle="round",
                       label=f"swimmer at the {when} (link 1 red)" if j == 0 else None)
    ax_xy.legend(loc="best", fontsize=8)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title(f"path: {result['distance_m']:.4g} m along x in {t[-1]:g} s")
    links = "" if swimmer.n_links == LINKS else f", {swimmer.n_links} links"
    fig.suptitle(f"{result['swimmer']} Re, {result['task']} task{links}")


def _plot_joint_planes(ax, swimmer, states, label: str, amax: float) -> None:
    """The shape loop of a swimmer of more than two joints, in each plane of neighbouring joints
    (alpha_j, alpha_{j+1}), with the serpenoid's loop (the same in every such plane: one lag) and
    the joint box."""
    wave = bfg(swimmer.n_links)
    serpenoid = wave(np.linspace(0, wave.period, 200))
    ax.plot(serpenoid[:, 0], serpenoid[:, 1], color="0.4", lw=1, ls="--",
            label="serpenoid (every plane)")
    for j in range(swimmer.n_joints - 1):
        ax.plot(states[:, 3 + j], states[:, 4 + j], color=f"C{j}", lw=1.2,
                label=rf"$(\alpha_{j + 1}, \alpha_{j + 2})$")
    ax.plot([-amax, amax, amax, -amax, -amax], [-amax, -amax, amax, amax, -amax], color="k",
            lw=0.8, ls=":")
    ax.set_xlim(-1.3 * amax, 1.3 * amax)
    ax.set_ylim(-1.3 * amax, 1.3 * amax)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\alpha_j$ (rad)")
    ax.set_ylabel(r"$\alpha_{j+1}$ (rad)")
    ax.set_title(f"{label} in the planes of neighbouring joints", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)


def save_optimum_figure(result: dict, path) -> Path:
    """Render :func:`plot_optimum` to ``path`` atomically (temporary name, then rename)."""
    # imported here: matplotlib takes about 0.7 s, which every ``swimbench --help`` would
    # otherwise pay (the optimiser is imported by the command line)
    from matplotlib.figure import Figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(16, 5), layout="constrained")
    plot_optimum(fig, result)
    tmp = path.with_name(f".{path.name}.part{path.suffix}")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
