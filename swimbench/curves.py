"""Learning curves of training run folders, drawn together: ``swimbench plot curves RUN...``.

Runs that differ only in their seed are one group, drawn as the mean over seeds of the
deterministic evaluation return, with the band from the lowest to the highest seed, on the
evaluation steps every seed of the group has. Each group's label is its method (and BGPS's action
range and baseline), problem and protocol variant.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swimbench import methods
from swimbench.io import read_columns, read_json
from swimbench.protocol import LINKS
from swimbench.run_folder import CONFIG, CURVE


def read_runs(folders) -> dict[str, list[dict]]:
    """Group label -> the runs (``{"path", "seed", "steps", "return"}``) of that group, in the
    order first met. A folder that is not a run folder (no config.json or no curve.csv with a
    row) raises ValueError naming it."""
    groups: dict[str, list[dict]] = {}
    for folder in folders:
        folder = Path(folder)
        if not (folder / CONFIG).is_file():
            raise ValueError(f"{folder}: not a training run folder (no {CONFIG})")
        curve = read_columns(folder / CURVE)
        if curve is None:
            raise ValueError(f"{folder}: its {CURVE} has no evaluation yet")
        config = read_json(folder / CONFIG)
        groups.setdefault(label(config), []).append(
            {"path": str(folder), "seed": config.get("seed"), "steps": curve["steps"],
             "return": curve["return"]})
    return groups


def label(config: dict) -> str:
    """``PPO, low Re distance``, ``BGPS (0.15) on bfg, low Re distance``, ``PPO-tuned, low Re,
    5 links, distance`` (a count other than three named, as ``learn`` prints it), ..."""
    method = methods.get(config["method"])
    name = method.display()
    if config.get("action_range") is not None:
        name = methods.label(method.column(config["action_range"]))
        name += f" on {config.get('baseline_name') or config.get('baseline')}"
    extras = [f"{k}={v}" for k, v in sorted((config.get("variant") or {}).items())]
    if config.get("perturbation"):
        extras.append("domain randomisation")
    if config.get("hyperparams"):
        extras += [f"{k}={v}" for k, v in sorted(config["hyperparams"].items())]
    links = config.get("links", LINKS)
    body = "" if links == LINKS else f", {links} links,"
    return f"{name}, {config['swimmer']} Re{body} {config['task']}" + (
        f" [{', '.join(extras)}]" if extras else "")


def band(runs: list[dict]):
    """(steps, mean, low, high) over the runs' common evaluation steps."""
    common = runs[0]["steps"]
    for run in runs[1:]:
        common = np.intersect1d(common, run["steps"])
    values = np.stack([run["return"][np.searchsorted(run["steps"], common)] for run in runs])
    return common, values.mean(axis=0), values.min(axis=0), values.max(axis=0)


def draw(ax, groups: dict[str, list[dict]]) -> None:
    """Each group on ``ax``: its mean line and, with several seeds, its min-max band."""
    for k, (name, runs) in enumerate(groups.items()):
        steps, mean, low, high = band(runs)
        colour = f"C{k % 10}"
        ax.plot(steps, mean, color=colour, lw=1.4, label=f"{name} (n={len(runs)})")
        if len(runs) > 1:
            ax.fill_between(steps, low, high, color=colour, alpha=0.2, lw=0)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (mean over seeds; band: min to max)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
