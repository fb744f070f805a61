"""Command-line pieces shared by every subcommand: the parser with one-line errors, the usage
error, bounded argument types, output-path checks and the ``--swimmer``/``--task`` pair.

A subcommand module (``swimbench.optim.cli``, ``swimbench.rl.cli``, ...) builds on these; the
top-level parser (:mod:`swimbench.cli`) turns a :class:`UsageError` or ``ValueError`` into one line,
``swimbench: error: ...``, and exit code 2. Every numeric option has a documented range (its
``--help`` says it), checked before any work starts; so is every output path.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import re
import tempfile
from pathlib import Path

from swimbench.io import write_json
from swimbench.protocol import LINK_COUNTS, LINKS, SWIMMERS, TASKS


class UsageError(ValueError):
    """Bad input from the command line: printed as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors, ``swimbench: error: COMMAND: MESSAGE`` and exit code 2,
    instead of the usage block (``--help`` still shows it). Subcommand parsers inherit the class."""

    def error(self, message: str):
        command = self.prog.partition(" ")[2]
        self.exit(2, f"swimbench: error: {command + ': ' if command else ''}"
                     f"{' '.join(message.split())}\n")


class HelpWithExamples(argparse.HelpFormatter):
    """argparse's help, with an epilog starting ``examples:`` kept line for line."""

    def _fill_text(self, text, width, indent):
        if text.startswith("examples:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def key_value(text: str) -> tuple[str, object]:
    """An argparse type: ``KEY=VALUE`` or ``KEY:VALUE`` (the RL Zoo's form), VALUE a Python
    literal (a bare word is a string)."""
    match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)[=:](.+)", text)
    if match is None:
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (or KEY:VALUE)")
    key, raw = match.groups()
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw
    return key, value


def add_protocol_argument(parser: argparse.ArgumentParser) -> None:
    """``--protocol KEY=VALUE ...``: a protocol variant's settings (the fields of
    :class:`swimbench.variants.Variant`), as a dict in ``args.protocol`` (``None``: the paper's
    protocol, or the one a target records)."""
    parser.add_argument("--protocol", nargs="+", type=key_value, default=None,
                        metavar="KEY=VALUE",
                        action=_DictAction,
                        help="a protocol variant: alpha_max (joint limit, rad), v_max (speed "
                             "limit, rad/s), link_density (high-Re links, kg/m^2), link_length "
                             "(low-Re links, m), drag_ratio (low-Re lateral/longitudinal drag), "
                             "observation (raw|normalised), penalty (squared|norm), e.g. "
                             "alpha_max=0.8 drag_ratio=3 (default: the paper's protocol, or the "
                             "one the target records)")


class _DictAction(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, dict(values))


def add_problem_arguments(parser: argparse.ArgumentParser, *, many: bool = False,
                          recorded: bool = False) -> None:
    """``--swimmer`` and ``--task``: one value each, or with ``many`` any subset (default: all);
    with ``recorded`` their default is ``None``: the target's own problem when it records one
    (a run folder, a result file), else low Re distance."""
    if recorded:
        parser.add_argument("--swimmer", choices=SWIMMERS, default=None,
                            help="fluid: low or high Reynolds number (default: the target's own "
                                 "if it records one, else low)")
        parser.add_argument("--task", choices=TASKS, default=None,
                            help="distance, or distance minus the energy penalty (default: the "
                                 "target's own if it records one, else distance)")
    elif many:
        parser.add_argument("--swimmer", nargs="+", choices=SWIMMERS, default=list(SWIMMERS),
                            help="swimmers to include (default: both)")
        parser.add_argument("--task", nargs="+", choices=TASKS, default=list(TASKS),
                            help="tasks to include (default: both)")
    else:
        parser.add_argument("--swimmer", choices=SWIMMERS, default="low",
                            help="fluid: low or high Reynolds number (default: low)")
        parser.add_argument("--task", choices=TASKS, default="distance",
                            help="distance, or distance minus the energy penalty (default: distance)")


def add_links_argument(parser: argparse.ArgumentParser, *, recorded: bool = False) -> None:
    """``--links N``: the swimmer's link count, a swimmer parameter like the fluid (3 to 6; the
    benchmark's is 3). With ``recorded`` its default is ``None``: the target's own when it
    records one (a result file, a gait's joints, a run folder), else three."""
    low, high = LINK_COUNTS[0], LINK_COUNTS[-1]
    parser.add_argument(
        "--links", type=integer_in(low, high), default=None if recorded else LINKS, metavar="N",
        help=f"links of the swimmer, {low} to {high} (N - 1 joints, each with the protocol's "
             f"limits; default: " + ("the target's own if it records one, else "
                                     f"{LINKS})" if recorded else f"{LINKS}, the benchmark's)"))


#: Ranges of the numeric options (inclusive), in one place so that help texts and checks agree.
MAX_STEPS = 10**9  #: swimmer-steps of one learning trial: 400x the paper's budget
MAX_SEED = 2**32 - 1  #: NumPy's seed range
MAX_STARTS = 1024  #: optimiser starts per problem
MAX_JOBS = 256  #: parallel processes or workers
MAX_ITER = 100_000  #: IPOPT iterations per solve
MAX_N_ENVS = 1024  #: swimmers stepped together in one learning trial
DPI_RANGE = (10, 1200)  #: dots per inch of a figure
MAX_ALPHA = math.pi  #: joint limit, rad
MAX_V = 10.0  #: joint speed limit, rad/s


def integer_in(least: int, most: int):
    """An argparse type: a whole number in [least, most]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not least <= value <= most:
            raise argparse.ArgumentTypeError(f"{text!r} must be an integer from {least} to "
                                             f"{most:,}")
        return value
    parse.__name__ = "integer"
    return parse


def number_in(low: float, high: float, *, closed_low: bool = False):
    """An argparse type: a finite number in (low, high] (or [low, high] with ``closed_low``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        above = value >= low if closed_low else value > low
        if not (above and value <= high):
            what = (f"a positive number, at most {high:g}" if low == 0 and not closed_low else
                    f"a number in {'[' if closed_low else '('}{low:g}, {high:g}]")
            raise argparse.ArgumentTypeError(f"{text!r} must be {what}")
        return value
    parse.__name__ = "number"
    return parse


def steps_in(least: int, most: int = MAX_STEPS):
    """An argparse type: a whole number of steps in [least, most], also written as a float such
    as 2.5e6."""
    def parse(text: str) -> int:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not value.is_integer():
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of steps")
        if not least <= value <= most:
            raise argparse.ArgumentTypeError(f"{text!r} must be a number of steps from {least:,} "
                                             f"to {most:,}")
        return int(value)
    parse.__name__ = "steps"
    return parse


seed_int = integer_in(0, MAX_SEED)
job_count = integer_in(1, MAX_JOBS)
step_count = steps_in(1)


# -- output paths, checked before any work -----------------------------------------------------

def _existing_ancestor(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _check_writable_folder(folder: Path, shown: Path) -> None:
    """``folder`` exists: it must be a folder in which a file can be created (tried, not guessed:
    permissions, a read-only file system and root's privileges all answer the same way)."""
    if not folder.is_dir():
        raise UsageError(f"{shown}: {folder} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".swimbench-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise UsageError(f"{shown}: cannot write in {folder} ({err.strerror})") from None


def output_dir(path, option: str) -> Path:
    """Check that ``path`` can be the output folder of ``option`` (it may not exist yet)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file, not a folder")
    _check_writable_folder(_existing_ancestor(path), Path(f"{option} {path}"))
    return path


def output_file(path, option: str, suffixes: tuple[str, ...] = ()) -> Path:
    """Check that ``path`` can be written as the output file of ``option``: not a folder, its
    folder writable (or creatable), and with ``suffixes`` one of them."""
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(f"{option} {path}: needs a file name ending in {' or '.join(suffixes)}")
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder, not a file")
    _check_writable_folder(_existing_ancestor(path.parent), Path(f"{option} {path}"))
    return path


def print_json(record: dict, target: str) -> None:
    """A ``--json [FILE]`` result: to stdout for ``-``, else written atomically to FILE."""
    if target == "-":
        print(json.dumps(record, indent=2))
    else:
        write_json(target, record)
        print(f"wrote {target}")
