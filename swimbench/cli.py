"""The ``swimbench`` command line.

Subcommands: ``evaluate`` and ``plot`` (here), ``optimise`` (:mod:`swimbench.optim.cli`), ``learn``
(:mod:`swimbench.rl.cli`), ``bench`` (:mod:`swimbench.bench.cli`) and ``report``
(:mod:`swimbench.reports.cli`). Each subcommand module has ``add_parser(subparsers)``, which
registers its arguments and a ``func`` taking the parsed arguments and returning an exit code.
This module sits above every package (the only one that imports them all). Imports are at the top
of files, except torch/SB3 (the learners, the runner), matplotlib's pyplot and the report, which
are imported inside the ``func`` that needs them: together they would add about 2-3 s to every
``swimbench --help``.

Bad input never shows a traceback: a :class:`ValueError` (or :class:`UsageError`) raised by a
handler is printed as one line, ``swimbench: error: ...``, with exit code 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from swimbench import __version__ as swimbench_version
from swimbench.animation import animate, record
from swimbench.arguments import (DPI_RANGE, MAX_ALPHA, HelpWithExamples, Parser, UsageError,
                                 add_links_argument, add_problem_arguments,
                                 add_protocol_argument, integer_in, number_in, output_file,
                                 print_json)
from swimbench.bench import cli as bench_cli
from swimbench.curves import draw as draw_curves
from swimbench.curves import read_runs
from swimbench.dynamics import distance_scale
from swimbench.evaluation import run_episode
from swimbench.gaits import BFG_NAME, FourierGait, bfg, check_playable
from swimbench.maps import TEX, plot_connection, plot_curvature
from swimbench.model import make_swimmer
from swimbench.optim import cli as optim_cli
from swimbench.optim import mpc_cli
from swimbench.protocol import BFG_LAG, LINK_COUNTS, LINKS, SWIMMERS
from swimbench.reports import cli as reports_cli
from swimbench.rl import cli as rl_cli
from swimbench.scoring import DEFAULT_RESULTS, format_score, problem_of, resolve, score


def load_policy(target: str, swimmer: str | None, task: str | None,
                protocol: dict | None = None, links: int | None = None):
    """Resolve an ``evaluate`` or ``animate`` target: ``bfg``, a gait JSON file, a training run
    folder, a JSON file of recorded ``"actions"`` (a ceiling file, a run's actions.json), or
    ``module:function`` (:func:`swimbench.scoring.resolve`).

    :return: (policy, swimmer, task, label, variant, links). A run folder or a result file that
        records its problem plays on it, and a flag naming another is refused
        (:func:`swimbench.scoring.problem_of`); so with its link count (a result file's
        ``links``, a gait's joints, an action sequence's columns;
        :func:`swimbench.scoring.links_of`); the variant is the protocol the target was made
        under (a run folder's config, a result file's ``variant`` or ``settings``; the default
        protocol otherwise), under which it is replayed.
    """
    policy, label, own, variant, links = resolve(target, protocol=protocol, links=links)
    swimmer, task = problem_of(own, swimmer, task, label)
    if hasattr(policy, "function"):  # a controller factory: its policy for this problem
        policy = policy.function(swimmer, task, variant)
    return policy, swimmer, task, label, variant, links


def cmd_evaluate(args) -> int:
    if args.json not in (None, "-"):
        output_file(args.json, "--json")
    policy, swimmer, task, label, variant, links = load_policy(
        args.target, args.swimmer, args.task, args.protocol, args.links)
    result = run_episode(policy, task=task, **variant.env_kwargs(swimmer, links))
    record = {"policy": label, "swimmer": swimmer, "task": task, "links": links, **result,
              "distance_scale": distance_scale(swimmer),
              **({"variant": variant.to_dict()} if not variant.is_default else {})}
    if args.json is None:
        under = "" if variant.is_default else f" under {variant.label()}"
        body = "" if links == LINKS else f", {links} links"
        print(f"{label} on {swimmer} Re{body}, {task} task{under}: return "
              f"{result['return']:.4f}, distance {result['distance_m']:.6g} m, energy penalty "
              f"{result['penalty']:.4f}")
    else:
        print_json(record, args.json)
    return 0


def cmd_gait(args) -> int:
    out = output_file(args.output, "-o", (".json",))
    amplitude, phase = _gait_joints(args)
    gait = FourierGait.from_phases(amplitude, phase, args.omega, name=args.name or out.stem)
    check_playable(gait, f"the gait (amplitudes {amplitude}, phases {phase})")
    gait.save(out)
    alpha0 = gait(0.0)
    body = "" if gait.n_joints == LINKS - 1 else f" ({gait.n_joints + 1} links)"
    print(f"wrote {out}{body}: alpha(0) = ({', '.join(f'{a:.6g}' for a in alpha0)}) rad, c0 = "
          f"({', '.join(f'{c:.6g}' for c in gait.c0)}) rad, period "
          f"{2 * math.pi / gait.omega:.4g} s")
    return 0


def _gait_joints(args) -> tuple[list[float], list[float]]:
    """``gait``'s amplitudes and phases, one per joint: the joints are ``--links`` - 1, else as
    many as the amplitudes; with ``--links`` one amplitude (or phase) serves every joint; the
    phases default to the serpenoid's, (j - 1) rad (BFG's 0 1 for three links)."""
    amplitude, phase = list(args.amplitude), args.phase
    joints = len(amplitude) if args.links is None else args.links - 1
    if args.links is None and joints < LINKS - 1:
        raise UsageError(f"--amplitude: one amplitude per joint ({LINKS - 1} for the "
                         f"{LINKS}-link swimmer), or one for every joint with --links N")
    if len(amplitude) == 1:
        amplitude = amplitude * joints
    phase = [BFG_LAG * j for j in range(joints)] if phase is None else list(phase)
    if len(phase) == 1 and joints > 1 and args.links is not None:
        phase = phase * joints
    for flag, values in (("--amplitude", amplitude), ("--phase", phase)):
        if len(values) != joints:
            raise UsageError(f"{flag}: {len(values)} value(s) for the {joints + 1}-link "
                             f"swimmer's {joints} joints; give one per joint")
    return amplitude, phase


def cmd_score(args) -> int:
    if args.json not in (None, "-"):
        output_file(args.json, "--json")
    result = score(args.target, args.swimmer, args.task, results=args.results,
                   robustness=args.robustness, method=args.method, baseline=args.baseline,
                   action_range=args.action_range, references=not args.no_references,
                   protocol=args.protocol)
    if args.json is None:
        print(format_score(result))
    else:
        print_json(result, args.json)
    return 0


def cmd_bench(args) -> int:
    """``swimbench bench``, with the config's ``[seeding]`` rule (:mod:`swimbench.seeding`)."""
    # imported here: the rule judges the report's verdicts and runs the bench (torch, scipy,
    # matplotlib), which every ``swimbench --help`` would otherwise pay for
    from swimbench.seeding import cmd_bench as bench_with_rule

    return bench_with_rule(args)


def cmd_plot(args) -> int:
    out = output_file(args.output, "-o", (".png", ".pdf", ".svg"))
    if (args.kind == "curves") != bool(args.runs):
        raise UsageError("plot curves takes one or more run folders (RUN ...); the maps take "
                         "none" if args.kind == "curves" else
                         f"plot {args.kind} takes no run folders; plot curves does")
    links = LINKS if args.links is None else args.links
    if args.kind == "curves" and (args.links is not None or args.joints is not None):
        raise UsageError("--links and --joints are for the maps (curvature, connection); plot "
                         "curves draws the run folders' own swimmers")
    pair = _slice(links, args.joints)
    import matplotlib  # pyplot: see the module docstring; after the checks of the input

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    swimmer = make_swimmer(args.swimmer, n_links=links)
    if args.kind == "curves":
        groups = read_runs(args.runs)  # bad folders first, before any drawing
        fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
        draw_curves(ax, groups)
    elif args.kind == "curvature":
        fig, ax = plt.subplots(figsize=(6.4, 5.4), constrained_layout=True)
        loop = ("BFG", "C2") if links == LINKS else ("serpenoid (projected)", "C2")
        image = plot_curvature(ax, swimmer, component=args.component,
                               loops=[(bfg(links), *loop)], alpha_max=args.alpha_max, pair=pair)
        fig.colorbar(image, ax=ax, label=f"$dA_{{{TEX[args.component]}}}$")
    else:
        fig, axes = plt.subplots(1, 3, figsize=(15, 5), constrained_layout=True)
        plot_connection(axes, swimmer, alpha_max=args.alpha_max, pair=pair)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    fig.savefig(tmp, dpi=args.dpi, bbox_inches="tight", pad_inches=0.1)  # nothing clipped
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


def _slice(links: int, joints) -> tuple[int, int] | None:
    """The 2-D slice a map of a ``links``-link swimmer shows: ``None`` (the whole shape space) for
    three links and joints 1 2, else the 0-based pair of ``--joints J K`` (1-based, default 1 2),
    checked against the swimmer's joints."""
    j, k = joints or (1, 2)
    if j == k or not (1 <= j <= links - 1 and 1 <= k <= links - 1):
        raise UsageError(f"--joints {j} {k}: name two different joints of the {links}-link "
                         f"swimmer, 1 to {links - 1}")
    return None if (links, j, k) == (LINKS, 1, 2) else (j - 1, k - 1)


def _panel_label(target: str) -> str:
    """A panel's default title: ``BFG``, a file's stem, or a run folder's method/seed."""
    path = Path(target)
    if target == BFG_NAME:
        return "BFG"
    return f"{path.parent.name}/{path.name}" if path.is_dir() else path.stem


def cmd_animate(args) -> int:
    out = output_file(args.output, "-o", (".gif",))
    if args.labels is not None and len(args.labels) != len(args.targets):
        raise UsageError(f"--labels: {len(args.labels)} label(s) for {len(args.targets)} "
                         f"target(s); give one per target")
    labels = args.labels or [_panel_label(t) for t in args.targets]
    policies, problem, links = [], (args.swimmer, args.task), args.links
    # every panel plays one swimmer: the flag's link count, or the first file's or folder's own
    # (``bfg`` and a function take any)
    recording = [t for t in args.targets if Path(t).exists()]
    if recording:
        links = load_policy(recording[0], *problem, links=links)[5]
    for target, label in zip(args.targets, labels):
        # every panel plays one problem and one swimmer: the flags', or the first target's own
        policy, swimmer, task, _, variant, links = load_policy(target, *problem, links=links)
        if not variant.is_default:
            raise UsageError(f"{target} was made under {variant.label()}; animate plays the "
                             f"default protocol only (swimbench evaluate replays it under its "
                             f"own)")
        problem = (swimmer, task)
        policies.append((label, policy))
    swimmer, task = problem
    episodes = record(policies, swimmer, task, links)
    animate(episodes, swimmer, task, out, every=args.every, fps=args.fps, dpi=args.dpi,
            links=links)
    for ep in episodes:
        print(f"{ep['label']}: return {ep['return']:.2f}")
    print(f"wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="swimbench",
        description="Trajectory optimisation against reinforcement learning on three-link "
                    "swimmers (Hu & Dear's protocol).")
    parser.add_argument("--version", action="version",
                        version=f"swimbench {swimbench_version}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    ev = sub.add_parser("evaluate", help="score a gait or a trained policy in the environment",
                        description="Run one deterministic episode and print the return, the "
                                    "distance in metres and the energy penalty.")
    ev.add_argument("target", help="'bfg' (for N links its serpenoid), a gait JSON file, or a "
                                   "training run folder")
    add_problem_arguments(ev, recorded=True)
    add_links_argument(ev, recorded=True)
    add_protocol_argument(ev)
    ev.add_argument("--json", nargs="?", const="-", metavar="FILE",
                    help="write the result as JSON to FILE (or stdout without FILE)")
    ev.set_defaults(func=cmd_evaluate)

    pl = sub.add_parser("plot", help="draw curvature or connection maps",
                        description="Draw the dA heatmap with its zero contour, the joint-limit "
                                    "box and the BFG loop (curvature), or the fields of -A "
                                    "(connection).")
    pl.add_argument("kind", choices=("curvature", "connection", "curves"))
    pl.add_argument("runs", nargs="*", metavar="RUN",
                    help="for curves: training run folders; those differing only in their seed "
                         "are one line, the mean over seeds with a lowest-to-highest band")
    pl.add_argument("--swimmer", choices=SWIMMERS, default="low",
                    help="fluid: low or high Reynolds number (default: low)")
    pl.add_argument("--links", type=integer_in(LINK_COUNTS[0], LINK_COUNTS[-1]), default=None,
                    metavar="N",
                    help=f"the maps: links of the swimmer, {LINK_COUNTS[0]} to {LINK_COUNTS[-1]} "
                         f"(default: {LINKS}); for N > 3 a map is one 2-D slice of the "
                         f"(N - 1)-D shape space (--joints), the other joints held at 0 rad, and "
                         f"the serpenoid's loop is its projection onto it")
    pl.add_argument("--joints", type=integer_in(1, LINK_COUNTS[-1] - 1), nargs=2, default=None,
                    metavar=("J", "K"),
                    help="the maps: the slice's two joints, 1-based, J horizontal (default: 1 2)")
    pl.add_argument("--component", choices=("x", "y", "theta"), default="x",
                    help="curvature component (default: x)")
    pl.add_argument("--alpha-max", type=number_in(0, MAX_ALPHA), default=1.0,
                    help="joint limit drawn as a box, rad, at most pi (default: 1.0)")
    pl.add_argument("--dpi", type=number_in(*DPI_RANGE, closed_low=True), default=150,
                    help=f"resolution, {DPI_RANGE[0]} to {DPI_RANGE[1]} dots per inch (default: 150)")
    pl.add_argument("-o", "--output", required=True, help="image file (png, pdf, svg)")
    pl.set_defaults(func=cmd_plot)

    an = sub.add_parser("animate", help="a GIF of gaits or policies swimming side by side",
                        description="Play each target for one episode and write a GIF: per "
                                    "target the links and the path in the plane, and the "
                                    "shape in the joint-limit box.")
    an.add_argument("targets", nargs="+", metavar="TARGET",
                    help="'bfg', a gait JSON file, a training run folder, or a JSON file of "
                         "recorded actions (a ceiling file, a run's actions.json)")
    add_problem_arguments(an, recorded=True)
    add_links_argument(an, recorded=True)
    an.add_argument("-o", "--output", required=True, help="the GIF file")
    an.add_argument("--labels", nargs="+", metavar="LABEL", default=None,
                    help="one panel title per target (default: BFG, the file's name, or the "
                         "run folder's method/seed)")
    an.add_argument("--every", type=integer_in(1, 100), default=5,
                    help="steps per frame, 1 to 100 (default: 5, 200 frames)")
    an.add_argument("--fps", type=integer_in(1, 60), default=25,
                    help="frames per second, 1 to 60 (default: 25)")
    an.add_argument("--dpi", type=integer_in(20, 300), default=80,
                    help="resolution, 20 to 300 dots per inch (default: 80)")
    an.set_defaults(func=cmd_animate)

    ga = sub.add_parser(
        "gait", help="write a gait file from amplitudes and phases",
        description="Write the one-harmonic gait alpha_i(t) = c_i0 + A_i cos(omega t + phi_i) "
                    "as a gait JSON file, with c0 chosen so that alpha(0) is the protocol's "
                    "start; refused if the environment would not play it as written (joint and "
                    "speed limits). docs/gaits.md describes the format for more harmonics.")
    ga.add_argument("--amplitude", type=number_in(0, MAX_ALPHA, closed_low=True), nargs="+",
                    required=True, metavar="A",
                    help="amplitudes, rad, one per joint (A1 A2 for three links; with --links "
                         "one value serves every joint)")
    ga.add_argument("--phase", type=number_in(-100, 100), nargs="+", default=None,
                    metavar="PHI",
                    help="phases, rad, one per joint (default: the serpenoid's 0 1 2 ..., "
                         "BFG's 0 1 for three links)")
    ga.add_argument("--links", type=integer_in(LINK_COUNTS[0], LINK_COUNTS[-1]), default=None,
                    metavar="N",
                    help=f"links of the swimmer the gait is for, {LINK_COUNTS[0]} to "
                         f"{LINK_COUNTS[-1]}: N - 1 joints, starting at its protocol start "
                         f"(default: one joint per amplitude)")
    ga.add_argument("--omega", type=number_in(0, 100), default=1.0,
                    help="frequency, rad/s (default: 1, BFG's)")
    ga.add_argument("--name", default=None, help="the gait's name (default: the file's stem)")
    ga.add_argument("-o", "--output", required=True, help="the gait file (.json)")
    ga.set_defaults(func=cmd_gait)

    sc = sub.add_parser(
        "score", help="score any controller on the problems, beside the published table",
        description="Play a controller for one deterministic episode per problem and print its "
                    "return, x BFG, % of the Fourier optimum, % of the ceiling and the rank it "
                    "would take among the published table's cells (report-table1.json of "
                    "--results).")
    sc.add_argument("target", help="'bfg', a gait JSON file, a JSON file of recorded actions, a "
                                   "training run folder, an SB3 policy zip (with --method), or "
                                   "module:function (observation -> joint velocities, rad/s)")
    sc.add_argument("--swimmer", choices=SWIMMERS, nargs="+", default=None,
                    help="fluids (default: both; a run folder's own)")
    sc.add_argument("--task", choices=("distance", "energy"), nargs="+", default=None,
                    help="tasks (default: both; a run folder's own)")
    sc.add_argument("--results", default=None, metavar="DIR",
                    help=f"the results directory to compare with (default: {DEFAULT_RESULTS})")
    sc.add_argument("--no-references", action="store_true",
                    help="returns only, no comparison with a results directory")
    sc.add_argument("--robustness", action="store_true",
                    help="also play the results directory's robustness settings")
    sc.add_argument("--method", default=None,
                    help="for a policy zip: the learner whose wrapper plays it")
    sc.add_argument("--baseline", default=None, metavar="bfg|GAIT.json",
                    help="for a residual method's policy zip: its baseline gait")
    sc.add_argument("--action-range", type=number_in(0, 0.6), default=None, metavar="R",
                    help="for a residual method's policy zip: its residual bound, rad/s")
    add_protocol_argument(sc)
    sc.add_argument("--json", nargs="?", const="-", metavar="FILE",
                    help="write the result as JSON to FILE (or stdout without FILE)")
    sc.set_defaults(func=cmd_score)

    optim_cli.add_parser(sub)
    mpc_cli.add_parser(sub)
    rl_cli.add_parser(sub)
    bench_cli.add_parser(sub, func=cmd_bench)
    reports_cli.add_parser(sub)
    for name, command in sub.choices.items():  # every --help ends with examples that run
        if name in EXAMPLES and not command.epilog:
            command.epilog = "examples:\n" + "\n".join(f"  {e}" for e in EXAMPLES[name])
            command.formatter_class = HelpWithExamples
    return parser


#: examples for each subcommand's --help, as written in the README's quick start
EXAMPLES = {
    "evaluate": ["swimbench evaluate bfg", "swimbench evaluate bfg --swimmer high --task energy",
                 "swimbench evaluate bfg --links 5",
                 "swimbench evaluate results/optimise/fourier-low-distance-h3.json",
                 "swimbench evaluate results/learn/ppo-low-distance-s0 --json result.json"],
    "plot": ["swimbench plot curvature --swimmer low -o curvature.png",
             "swimbench plot curvature --links 5 --joints 2 3 -o curvature5.png",
             "swimbench plot connection --swimmer high -o connection.pdf",
             "swimbench plot curves results/learn/ppo-low-distance-s0 "
             "results/learn/ppo-low-distance-s1 -o curves.png"],
    "animate": ["swimbench animate bfg results/optimise/fourier-low-distance-h3.json -o swim.gif"],
    "optimise": ["swimbench optimise --harmonics 3",
                 "swimbench optimise --links 5 --harmonics 3 --swimmer low --task distance",
                 "swimbench optimise --harmonics 1 2 3 --swimmer low --task distance",
                 "swimbench optimise --ceiling --swimmer high --task energy"],
    "mpc": ["swimbench mpc --swimmer low --task distance --horizon 10 --max-episode-steps 100"],
    "learn": ["swimbench learn --method ppo --swimmer low --task distance",
              "swimbench learn --method bgps --action-range 0.15 --steps 2e5 --seed 0 1 2",
              "swimbench learn --method ars --steps 1e5 --eval-every 10000 -o results/ars",
              "swimbench learn --method ppo --resume -o results/learn/ppo-low-distance-s0"],
    "bench": ["swimbench bench configs/quick.toml", "swimbench bench configs/paper.toml --dry-run",
              "swimbench bench configs/paper.toml -o results/paper --workers 2"],
    "report": ["swimbench report results/quick -o results/report.pdf"],
    "gait": ["swimbench gait --amplitude 0.6 0.6 --phase 0 1 -o bfg.json",
             "swimbench gait --links 5 --amplitude 0.6 -o serpenoid5.json"],
    "score": ["swimbench score bfg", "swimbench score results/learn/ppo-low-distance-s0",
              "swimbench score published/paper/optimise/fourier-low-energy-h3.json",
              "swimbench score policy.zip --method ppo --json score.json"],
}


def one_line(err: Exception) -> str:
    """An error as one line (a message may carry a library's newlines)."""
    return " ".join(str(err).split()) or type(err).__name__


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()  # reads the registry, and so loads the plug-ins
    except ValueError as err:  # a broken plug-in: named in one line
        print(f"swimbench: error: {one_line(err)}", file=sys.stderr)
        return 2
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0) or a usage error (2, its line already printed)
        return int(stop.code or 0)
    if args.command is None:  # bare swimbench: what it can do
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, NotADirectoryError) as err:  # bad input
        print(f"swimbench: error: {one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:  # the machine refused something after the checks passed
        print(f"swimbench: error: {one_line(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("swimbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
