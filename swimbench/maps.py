"""Shape-space maps: the curvature dA_x with gait loops (the paper's figure 2) and the connection's
vector fields.

Axes are alpha_1 (horizontal) and alpha_2 (vertical), in rad. Loops are drawn with arrows in their
direction of travel; by Stokes' theorem a loop's net body-x displacement is the integral of -dA_x
over the area it encloses, counter-clockwise positive.

An N-link swimmer's shape space has N - 1 dimensions; a map shows one 2-D slice of it, the plane of
joints ``pair`` = (j, k) (0-based) with every other joint held at 0 rad (straight). A gait's loop
drawn on it is its projection onto that plane: Stokes' theorem holds for it only when the gait
moves those two joints alone.
"""

from __future__ import annotations

import numpy as np

from swimbench.geometry import shape_grid, tabulate_connection, tabulate_curvature

COMPONENTS = {"x": 0, "y": 1, "theta": 2}
#: each component's name as mathtext (theta as the Greek letter, not the word)
TEX = {"x": "x", "y": "y", "theta": r"\theta"}


def draw_loop(ax, gait, label: str, color: str, samples: int = 400, pair=(0, 1)) -> None:
    """A gait's loop in shape space over one period (in the plane of joints ``pair``), with arrows
    along its direction of travel."""
    t = np.linspace(0, gait.period, samples)
    loop = gait(t)[:, list(pair)]
    ax.plot(loop[:, 0], loop[:, 1], color=color, lw=2, label=label)
    for k in range(0, samples - 1, samples // 4):
        ax.annotate("", xy=loop[k + 4], xytext=loop[k],
                    arrowprops=dict(arrowstyle="-|>", color=color, lw=2, mutation_scale=18))


def draw_limit_box(ax, alpha_max: float) -> None:
    box = alpha_max * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]])
    ax.plot(box[:, 0], box[:, 1], color="k", ls="--", lw=1.2, label=f"joint limit ±{alpha_max:g}")


def _axes(ax, swimmer, pair) -> str:
    """Label the axes with the slice's joints; the title's note on the slice ('' for two
    joints)."""
    j, k = pair
    ax.set_xlabel(rf"$\alpha_{j + 1}$ (rad)")
    ax.set_ylabel(rf"$\alpha_{k + 1}$ (rad)")
    ax.set_aspect("equal")
    if swimmer.n_joints == 2:
        return ""
    return f", {swimmer.n_links} links, other joints at 0"


def plot_curvature(ax, swimmer, *, component: str = "x", loops=(), alpha_max: float = 1.0,
                   extent: float = np.pi, resolution: int = 161, pair=None):
    """Heatmap of dA_component over [-extent, extent]^2, its zero contour, the joint-limit box and
    the given loops, a sequence of (gait, label, color). Returns the image for a colour bar.
    ``pair`` = (j, k): an N-link swimmer's 2-D slice of joints j and k (0-based; see the module
    docstring); ``None``: the three-link swimmer's whole shape space."""
    a1, a2 = shape_grid(extent, resolution)
    values = tabulate_curvature(swimmer, a1, a2, pair)[..., COMPONENTS[component]]
    bound = np.max(np.abs(values))
    image = ax.pcolormesh(a1, a2, values, cmap="RdBu_r", vmin=-bound, vmax=bound, shading="auto")
    ax.contour(a1, a2, values, levels=[0.0], colors="k", linewidths=0.8)
    draw_limit_box(ax, alpha_max)
    for gait, label, color in loops:
        draw_loop(ax, gait, label, color, pair=pair or (0, 1))
    note = _axes(ax, swimmer, pair or (0, 1))
    ax.set_title(f"{swimmer.fluid} Re{note}: curvature $dA_{{{TEX[component]}}}$\n(zero contour "
                 f"in black)", fontsize=10)
    if loops:
        ax.legend(loc="lower left", fontsize=8)
    return image


def plot_connection(axes, swimmer, *, alpha_max: float = 1.0, extent: float = np.pi,
                    resolution: int = 17, pair=None) -> None:
    """Vector fields of -A_x, -A_y and -A_theta (rows of -A) on three axes: at each shape the arrow
    is the shape velocity direction that drives the body fastest along that body direction.
    ``pair``: as for :func:`plot_curvature` (the columns of joints j and k)."""
    a1, a2 = shape_grid(extent, resolution)
    conn = -tabulate_connection(swimmer, a1, a2, pair)
    for ax, (name, row) in zip(axes, COMPONENTS.items()):
        ax.quiver(a1, a2, conn[..., row, 0], conn[..., row, 1], color="C0")
        draw_limit_box(ax, alpha_max)
        note = _axes(ax, swimmer, pair or (0, 1))
        ax.set_title(f"{swimmer.fluid} Re{note}: $-A_{{{TEX[name]}}}$", fontsize=11)
