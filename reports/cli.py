"""``swimbench report`` (see :mod:`swimbench.cli` for the conventions)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from swimbench.arguments import output_file
from swimbench.bench.layout import bench_running


def cmd_report(args) -> int:
    # imported here: matplotlib and the report's modules take about a second, which every
    # ``swimbench --help`` would otherwise pay
    from swimbench.reports.markdown import animation_argv, check_block
    from swimbench.reports.report import LayoutWarning, load_results, write_report

    results = Path(args.results)
    if not results.is_dir():
        raise ValueError(f"{results}: no such results directory")
    output = None if args.no_pdf else output_file(args.output or results / "report.pdf", "-o",
                                                   (".pdf",))
    if args.no_pdf and args.markdown is None and args.headline is None and args.animation is None:
        raise ValueError("--no-pdf: nothing left to write; give --markdown, --headline or "
                         "--animation too")
    if args.no_pdf and args.output is not None:
        raise ValueError(f"-o {args.output} and --no-pdf: choose one")
    if args.convergence is not None and not Path(args.convergence).is_file():
        raise ValueError(f"--convergence {args.convergence}: no such file")
    markdown = None if args.markdown is None else output_file(args.markdown, "--markdown",
                                                              (".md",))
    headline = image = None
    if args.headline is not None:
        headline = Path(args.headline)
        if not headline.is_file():
            raise ValueError(f"--headline {headline}: no such file (the block is replaced "
                             f"inside an existing Markdown file)")
        check_block(headline, "headline")
        image = output_file(args.headline_image or headline.with_name("headline.png"),
                            "--headline-image", (".png",))
    elif args.headline_image is not None:
        raise ValueError(f"--headline-image {args.headline_image}: needs --headline")
    animation = animation_image = None
    if args.animation is not None:
        animation = Path(args.animation)
        if args.animation_image is None:
            raise ValueError("--animation: give --animation-image GIF, where the GIF goes")
        animation_image = output_file(args.animation_image, "--animation-image", (".gif",))
        if not animation.is_file():
            raise ValueError(f"--animation {animation}: no such file (the block is replaced "
                             f"inside an existing Markdown file)")
        check_block(animation, "animation")
        if animation_argv(load_results(results), animation_image) is None:
            raise ValueError(f"--animation: {results} lacks one of its targets (the low-Re "
                             f"distance optimal gait, a finished BGPS trial, the ceiling)")
    elif args.animation_image is not None:
        raise ValueError(f"--animation-image {args.animation_image}: needs --animation")
    if args.reference is not None and not Path(args.reference, "bench.json").is_file():
        raise ValueError(f"--reference {args.reference}: not a results directory of swimbench "
                         "bench (no bench.json)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LayoutWarning)
        written = write_report(results, output, convergence=args.convergence,
                               markdown=markdown, headline=headline, headline_image=image,
                               reference=args.reference, animation=animation,
                               animation_image=animation_image)
    for warning in caught:
        if issubclass(warning.category, LayoutWarning):
            print(f"swimbench: warning: {warning.message}", file=sys.stderr)
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename,
                                 warning.lineno)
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
    report.add_argument("--reference", metavar="DIR", default=None,
                        help="for a sensitivity study: the results directory its default rerun "
                             "is measured against (e.g. published/paper); a flip must move a "
                             "verdict's probability by more than that rerun moves it")
    report.add_argument("--markdown", metavar="MD", default=None,
                        help="also write the results page (Table 1 per problem, the verdicts "
                             "with their evidence, the robustness track, the sensitivity study) "
                             "as Markdown, e.g. docs/results/paper.md")
    report.add_argument("--headline", metavar="MD", default=None,
                        help="also replace the generated headline block (between its two "
                             "marker comments) inside this Markdown file, e.g. README.md")
    report.add_argument("--headline-image", metavar="PNG", default=None,
                        help="where the headline's figure goes (default: headline.png beside "
                             "--headline's file)")
    report.add_argument("--animation", metavar="MD", default=None,
                        help="also replace the generated animation block inside this Markdown "
                             "file with the swimbench animate command of BFG, the optimal gait, "
                             "the best BGPS trial and the ceiling (low-Re distance), and run it")
    report.add_argument("--animation-image", metavar="GIF", default=None,
                        help="where --animation's GIF goes")
    report.add_argument("--no-pdf", action="store_true",
                        help="write only --markdown/--headline/--animation (no PDF, no table "
                             "files)")
    report.set_defaults(func=cmd_report)
