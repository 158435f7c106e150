"""The `rolldeck` command line: one entry point, one subcommand per job.

Each subcommand lives in the module that owns it and exposes `register(subparsers)`,
which adds its parser and sets `handler(args) -> int`. Every user-facing failure is one
line on stderr and a non-zero exit code: 2 for usage errors, 1 for bad data.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Builds the top-level parser with every subcommand registered."""
    from analysis import commands as analysis_commands
    from pipelines import annotate as annotate_command
    from pipelines import record as record_command
    from pipelines import train as train_command
    from pipelines.experiments import commands as experiment_commands

    parser = _Parser(prog="rolldeck", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    subparsers.required = True
    record_command.register(subparsers)
    train_command.register(subparsers)
    annotate_command.register(subparsers)
    experiment_commands.register(subparsers)
    analysis_commands.register(subparsers)
    __import__("viewer.commands").commands.register(subparsers)
    return parser


def _user_errors() -> tuple[type[BaseException], ...]:
    from analysis.errors import AnalysisError
    from pipelines.sim.errors import SimError
    from recorder.errors import RecorderError

    return (AnalysisError, SimError, RecorderError, OSError, ValueError)


def _usage_errors() -> tuple[type[BaseException], ...]:
    from pipelines.sim.errors import ConfigError

    return (ConfigError,)


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the CLI and returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        sys.stderr.write("rolldeck: interrupted\n")
        return 130
    except _usage_errors() as err:
        sys.stderr.write(f"rolldeck {args.command}: error: {err}\n")
        return 2
    except _user_errors() as err:
        sys.stderr.write(f"rolldeck {args.command}: error: {err}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
