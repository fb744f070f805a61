"""Command-line subcommands of this subpackage (see swimbench.cli)."""


def add_parser(subparsers) -> None:
    """Register this subpackage's subcommands (none yet)."""
