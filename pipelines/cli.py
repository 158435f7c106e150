"""The `rolldeck` command line: one entry point, the flags in `pipelines.cli_parsers`.

A subcommand runs in two phases: its flags become typed options (a `ValueError` there, e.g.
from an options dataclass's checks, is a usage error), then its entry point runs with them.
Failures map to exit codes in one table, `exit_codes()`, each as one line on stderr (an
`OSError`, a full disk or a read-only folder, as `path: reason`); an exception outside the
table is a bug and shows its traceback with exit code 70.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence

USAGE_EXIT = 2
DATA_EXIT = 1
BUG_EXIT = 70
"""EX_SOFTWARE: an internal error, not the user's."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(USAGE_EXIT)


def build_parser() -> argparse.ArgumentParser:
    """Builds the top-level parser with every subcommand registered."""
    from pipelines.cli_parsers import add_subcommands

    parser = _Parser(prog="rolldeck", description="Record, replay, score and view robot episodes.")
    subparsers = parser.add_subparsers(dest="command_name", metavar="COMMAND", parser_class=_Parser)
    subparsers.required = True
    add_subcommands(subparsers)
    return parser


def exit_codes() -> tuple[tuple[tuple[type[BaseException], ...], int], ...]:
    """The exit-code table: (exception types, exit code) rows in priority order, the first
    matching row applies (a function, so that `rolldeck --help` imports no package's errors)."""
    from analysis.errors import AnalysisError
    from pipelines.errors import PipelineError, UsageError
    from pipelines.sim.errors import ConfigError, SimError
    from recorder.errors import RecorderError
    from viewer.errors import EpisodeSelectionError, ViewerError

    return (
        ((UsageError, ConfigError, EpisodeSelectionError), USAGE_EXIT),
        ((AnalysisError, RecorderError, SimError, ViewerError, PipelineError, OSError), DATA_EXIT),
    )


def message_for(err: BaseException) -> str:
    """The one line an error is reported as: an `OSError` leads with the file it is about
    (`path: No space left on device`), whatever call raised it."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        where = f"{err.filename} -> {err.filename2}" if err.filename2 is not None else f"{err.filename}"
        return f"{where}: {err.strerror}"
    return str(err)


def _code_for(err: BaseException) -> int | None:
    for types, code in exit_codes():
        if isinstance(err, types):
            return code
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the CLI and returns the process exit code."""
    args = build_parser().parse_args(argv)
    name = args.command_name
    building = True
    try:
        options = args.command.build(args)
        building = False
        return args.command.run(options)
    except KeyboardInterrupt:
        sys.stderr.write("rolldeck: interrupted\n")
        return 130
    except BrokenPipeError:
        return 0  # the reader went away (`rolldeck ls ... | head`): exit quietly
    except Exception as err:  # noqa: BLE001 (one table; anything else is a bug)
        code = _code_for(err)
        if code is None and building and isinstance(err, ValueError):
            code = USAGE_EXIT  # an options dataclass refused a value
        if code is None:
            traceback.print_exc()
            sys.stderr.write(f"rolldeck {name}: internal error (a bug, not your input): {err!r}\n")
            return BUG_EXIT
        sys.stderr.write(f"rolldeck {name}: error: {message_for(err)}\n")
        return code


if __name__ == "__main__":
    raise SystemExit(main())
