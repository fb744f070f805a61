"""The ``swimbench`` command line.

Subcommands: ``evaluate`` and ``plot`` (here), ``optimise`` (:mod:`swimbench.optim.cli`), ``learn``
(:mod:`swimbench.rl.cli`), ``bench`` and ``report`` (:mod:`swimbench.reports.cli`). Each
subcommand module has ``add_parser(subparsers)``, which registers its arguments and a ``func``
taking the parsed arguments and returning an exit code; heavy imports happen inside ``func``.

Bad input never shows a traceback: a :class:`ValueError` (or :class:`UsageError`) raised by a
handler is printed as one line, ``swimbench: error: ...``, with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


class UsageError(ValueError):
    """Bad input from the command line: printed as one line, exit code 2."""


SWIMMERS = ("low", "high")
TASKS = ("distance", "energy")


def add_problem_arguments(parser: argparse.ArgumentParser, *, many: bool = False) -> None:
    """``--swimmer`` and ``--task``: one value each, or with ``many`` any subset (default: all)."""
    if many:
        parser.add_argument("--swimmer", nargs="+", choices=SWIMMERS, default=list(SWIMMERS),
                            help="swimmers to include (default: both)")
        parser.add_argument("--task", nargs="+", choices=TASKS, default=list(TASKS),
                            help="tasks to include (default: both)")
    else:
        parser.add_argument("--swimmer", choices=SWIMMERS, default="low",
                            help="fluid: low or high Reynolds number (default: low)")
        parser.add_argument("--task", choices=TASKS, default="distance",
                            help="distance, or distance minus the energy penalty (default: distance)")


def load_policy(target: str, swimmer: str, task: str):
    """Resolve an ``evaluate`` target: ``bfg``, a gait JSON file or a training run folder.

    :return: (policy, swimmer, task, label); a run folder fixes its own swimmer and task.
    """
    from swimbench.gaits import FourierGait, GaitPolicy, bfg

    if target == "bfg":
        return GaitPolicy(bfg()), swimmer, task, "bfg"
    path = Path(target)
    if path.is_dir():
        from swimbench.rl.runs import load_run_policy

        policy, run_swimmer, run_task = load_run_policy(path)
        return policy, run_swimmer, run_task, str(path)
    if not path.exists():
        raise UsageError(f"{target}: no such gait file or run folder (or use 'bfg')")
    gait = FourierGait.load(path)
    if len(gait.c0) != 2:
        raise UsageError(f"gait file {path}: a gait of {len(gait.c0)} joints; the swimmers have 2")
    return GaitPolicy(gait), swimmer, task, str(path)


def cmd_evaluate(args) -> int:
    from swimbench.dynamics import distance_scale
    from swimbench.evaluation import run_episode
    from swimbench.io import write_json

    policy, swimmer, task, label = load_policy(args.target, args.swimmer, args.task)
    result = run_episode(policy, swimmer, task)
    record = {"policy": label, "swimmer": swimmer, "task": task, **result,
              "distance_scale": distance_scale(swimmer)}
    if args.json is None:
        print(f"{label} on {swimmer} Re, {task} task: return {result['return']:.4f}, "
              f"distance {result['distance_m']:.6g} m, energy penalty {result['penalty']:.4f}")
    elif args.json == "-":
        print(json.dumps(record, indent=2))
    else:
        write_json(args.json, record)
        print(f"wrote {args.json}")
    return 0


def cmd_plot(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swimbench.gaits import bfg
    from swimbench.model import make_swimmer
    from swimbench.reports.maps import plot_connection, plot_curvature

    swimmer = make_swimmer(args.swimmer)
    if args.kind == "curvature":
        fig, ax = plt.subplots(figsize=(6.4, 5.4), constrained_layout=True)
        image = plot_curvature(ax, swimmer, component=args.component,
                               loops=[(bfg(), "BFG", "C2")], alpha_max=args.alpha_max)
        fig.colorbar(image, ax=ax, label=f"dA_{args.component}")
    else:
        fig, axes = plt.subplots(1, 3, figsize=(15, 5), constrained_layout=True)
        plot_connection(axes, swimmer, alpha_max=args.alpha_max)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    fig.savefig(tmp, dpi=args.dpi)
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return value


def build_parser() -> argparse.ArgumentParser:
    from swimbench.optim import cli as optim_cli
    from swimbench.reports import cli as reports_cli
    from swimbench.rl import cli as rl_cli

    parser = argparse.ArgumentParser(
        prog="swimbench",
        description="Trajectory optimisation against reinforcement learning on three-link "
                    "swimmers (Hu & Dear's protocol).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    ev = sub.add_parser("evaluate", help="score a gait or a trained policy in the environment",
                        description="Run one deterministic episode and print the return, the "
                                    "distance in metres and the energy penalty.")
    ev.add_argument("target", help="'bfg', a gait JSON file, or a training run folder")
    add_problem_arguments(ev)
    ev.add_argument("--json", nargs="?", const="-", metavar="FILE",
                    help="write the result as JSON to FILE (or stdout without FILE)")
    ev.set_defaults(func=cmd_evaluate)

    pl = sub.add_parser("plot", help="draw curvature or connection maps",
                        description="Draw the dA heatmap with its zero contour, the joint-limit "
                                    "box and the BFG loop (curvature), or the fields of -A "
                                    "(connection).")
    pl.add_argument("kind", choices=("curvature", "connection"))
    pl.add_argument("--swimmer", choices=SWIMMERS, default="low")
    pl.add_argument("--component", choices=("x", "y", "theta"), default="x",
                    help="curvature component (default: x)")
    pl.add_argument("--alpha-max", type=positive_float, default=1.0,
                    help="joint limit drawn as a box, rad (default: 1.0)")
    pl.add_argument("--dpi", type=positive_float, default=150)
    pl.add_argument("-o", "--output", required=True, help="image file (png, pdf, svg)")
    pl.set_defaults(func=cmd_plot)

    optim_cli.add_parser(sub)
    rl_cli.add_parser(sub)
    reports_cli.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, NotADirectoryError) as err:
        print(f"swimbench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("swimbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
