"""Command-line pieces shared by every subcommand: the usage error, argument types and the
``--swimmer``/``--task`` pair.

A subcommand module (``swimbench.optim.cli``, ``swimbench.rl.cli``, ...) builds on these; the
top-level parser (:mod:`swimbench.cli`) turns a :class:`UsageError` or ``ValueError`` into one line,
``swimbench: error: ...``, and exit code 2.
"""

from __future__ import annotations

import argparse

from swimbench.protocol import SWIMMERS, TASKS


class UsageError(ValueError):
    """Bad input from the command line: printed as one line, exit code 2."""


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


def integer_at_least(least: int, most: int | None = None):
    """An argparse type: a whole number in [least, most]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < least or (most is not None and value > most):
            bound = f">= {least}" if most is None else f"from {least} to {most}"
            raise argparse.ArgumentTypeError(f"{text!r} must be an integer {bound}")
        return value
    parse.__name__ = "integer"
    return parse


positive_int = integer_at_least(1)
seed_int = integer_at_least(0)


def positive_float(text: str) -> float:
    """An argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return value


def step_count(text: str) -> int:
    """An argparse type: a whole number of steps, also written as a float such as 2.5e6."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value.is_integer():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of steps")
    return int(value)
