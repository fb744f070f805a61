"""``swimbench bench`` and ``swimbench report`` (see swimbench.cli for the conventions)."""

from __future__ import annotations

import argparse
from pathlib import Path


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def cmd_bench(args) -> int:
    from swimbench.reports.bench import run_bench
    from swimbench.reports.config import load_config

    config = load_config(args.config)
    out = Path(args.out) if args.out else Path("results") / config.name
    return run_bench(config, out, workers=args.workers, backend=args.backend,
                     address=args.address, dry_run=args.dry_run)


def cmd_report(args) -> int:
    from swimbench.reports.report import write_report

    results = Path(args.results)
    output = Path(args.output) if args.output else results / "report.pdf"
    written = write_report(results, output)
    for path in written:
        print(f"wrote {path}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bench`` and ``report``."""
    bench = subparsers.add_parser(
        "bench", help="run every trial of an experiment config (resumable)",
        description="Run the optimisations, then every learning trial of CONFIG, in parallel "
                    "worker processes. Rerunning the same command skips finished trials and "
                    "resumes interrupted ones from their checkpoints. An estimate of the total "
                    "time is printed before the start.")
    bench.add_argument("config", help="experiment config, e.g. configs/quick.toml")
    bench.add_argument("--workers", type=positive_int, default=None, metavar="N",
                       help="parallel trials (default: the CPUs available; with ray: the "
                            "cluster's CPUs)")
    bench.add_argument("--out", metavar="DIR", default=None,
                       help="results directory (default: results/NAME, NAME from the config)")
    bench.add_argument("--backend", choices=("local", "ray"), default="local",
                       help="local worker processes (default), or Ray tasks with one CPU each")
    bench.add_argument("--address", metavar="ADDR", default=None,
                       help="Ray cluster address (with --backend ray; default: start a local "
                            "Ray instance)")
    bench.add_argument("--dry-run", action="store_true",
                       help="print the plan and the time estimate, then stop")
    bench.set_defaults(func=cmd_bench)

    report = subparsers.add_parser(
        "report", help="build the PDF report from a bench results directory",
        description="Write a multi-page PDF (the paper's Table 1 and figures 2-4 from our runs, "
                    "the optimisation page, rliable statistics and verdicts on the paper's "
                    "claims), and the table as JSON and CSV beside it.")
    report.add_argument("results", metavar="RESULTS_DIR",
                        help="a directory made by swimbench bench")
    report.add_argument("-o", "--output", metavar="PDF", default=None,
                        help="output file (default: RESULTS_DIR/report.pdf)")
    report.set_defaults(func=cmd_report)
