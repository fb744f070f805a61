"""``swimbench report`` (see :mod:`swimbench.cli` for the conventions)."""

from __future__ import annotations

import sys
from pathlib import Path

from swimbench.arguments import output_file
from swimbench.bench.layout import bench_running


def cmd_report(args) -> int:
    # imported here: matplotlib and the report's modules take about a second, which every
    # ``swimbench --help`` would otherwise pay
    from swimbench.reports.report import write_report

    results = Path(args.results)
    if not results.is_dir():
        raise ValueError(f"{results}: no such results directory")
    output = output_file(args.output or results / "report.pdf", "-o", (".pdf",))
    if args.convergence is not None and not Path(args.convergence).is_file():
        raise ValueError(f"--convergence {args.convergence}: no such file")
    written = write_report(results, output, convergence=args.convergence)
    if bench_running(results):
        print(f"swimbench: warning: a bench is still writing {results}; the report is partial "
              f"(the trials finished so far)", file=sys.stderr)
    for path in written:
        print(f"wrote {path}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``report``."""
    report = subparsers.add_parser(
        "report", help="build the PDF report from a bench results directory",
        description="Write a multi-page PDF (the paper's Table 1 and figures 2-4 from our runs, "
                    "the optimisation page, rliable statistics and verdicts on the paper's "
                    "claims), and the table as JSON and CSV beside it.")
    report.add_argument("results", metavar="RESULTS_DIR",
                        help="a directory made by swimbench bench")
    report.add_argument("-o", "--output", metavar="PDF", default=None,
                        help="output file (default: RESULTS_DIR/report.pdf)")
    report.add_argument("--convergence", metavar="FILE", default=None,
                        help="the convergence study of the reference optima to show beside them "
                             "(benchmarks/results/optim_convergence.json in the repository; "
                             "default: not shown)")
    report.set_defaults(func=cmd_report)
