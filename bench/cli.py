"""``swimbench bench`` (see :mod:`swimbench.cli` for the conventions)."""

from __future__ import annotations

from pathlib import Path

from swimbench.arguments import job_count, output_dir
from swimbench.bench.config import load_config


def config_and_output(args):
    """The validated config and results directory a ``bench`` command names (ValueError:
    one line)."""
    config = load_config(args.config)
    return config, output_dir(Path(args.out) if args.out else Path("results") / config.name,
                              "--out")


def cmd_bench(args) -> int:
    """The bench alone, without the ``[seeding]`` rule (which :mod:`swimbench.seeding` runs
    above this layer; ``swimbench bench`` is that one)."""
    # imported here: the runner brings the optimiser, the learners and torch, which every
    # ``swimbench --help`` would otherwise pay for
    from swimbench.bench.runner import run_bench

    config, out = config_and_output(args)
    return run_bench(config, out, workers=args.workers, backend=args.backend,
                     address=args.address, dry_run=args.dry_run)


def add_parser(subparsers, func=cmd_bench) -> None:
    """Register ``bench``, run by ``func`` (the command line gives the one with the seeding
    rule)."""
    bench = subparsers.add_parser(
        "bench", help="run every trial of an experiment config (resumable)",
        description="Run the optimisations, then every learning trial of CONFIG, in parallel "
                    "worker processes. Rerunning the same command skips finished trials and "
                    "resumes interrupted ones from their checkpoints. An estimate of the total "
                    "time is printed before the start. With a [seeding] section, the cells that "
                    "undecided verdicts read then get more seeds (up to its max_seeds), recorded "
                    "in the results directory's seeds.json, and the bench runs again, until "
                    "nothing is added.")
    bench.add_argument("config", help="experiment config, e.g. configs/quick.toml")
    bench.add_argument("--workers", type=job_count, default=None, metavar="N",
                       help="parallel trials (default: the CPUs available; with ray: the "
                            "cluster's CPUs)")
    bench.add_argument("-o", "--output", "--out", dest="out", metavar="DIR", default=None,
                       help="results directory (default: results/NAME, NAME from the "
                            "config) (--out, the old spelling, still works for one release)")
    bench.add_argument("--backend", choices=("local", "ray"), default="local",
                       help="local worker processes (default), or Ray tasks with one CPU each")
    bench.add_argument("--address", metavar="ADDR", default=None,
                       help="Ray cluster address (with --backend ray; default: start a local "
                            "Ray instance)")
    bench.add_argument("--dry-run", action="store_true",
                       help="print the plan and the time estimate (with [seeding] in the "
                            "config, also the seeds its rule would add now), then stop; "
                            "nothing is written into the results directory")
    bench.set_defaults(func=func)
