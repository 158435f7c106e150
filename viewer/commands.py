"""The `rolldeck view` and `rolldeck export-rrd` subcommands.

viser and rerun are imported inside the handlers, so other subcommands don't pay for them.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Adds `view` and `export-rrd` to the CLI (each sets `handler(args) -> int`)."""
    view = subparsers.add_parser("view", help="browse runs in a viser web viewer")
    view.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders to serve")
    view.add_argument("--episode", help="episode to open: index, file name, or RUN/episode_XXXX")
    view.add_argument(
        "--time", type=float, dest="time_s", metavar="T", help="jump to simulation time T (seconds)"
    )
    view.add_argument("--step", type=int, help="jump to a step (instead of --time)")
    view.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    view.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only)",
    )
    view.set_defaults(handler=run_view)
    export = subparsers.add_parser("export-rrd", help="replay a recording into a Rerun .rrd file")
    export.add_argument("path", type=Path, metavar="RUN_DIR_OR_EPISODE")
    export.add_argument("-o", "--output", type=Path, required=True, help="the .rrd file to write")
    export.add_argument("--episode", help="with a run folder: which episode (default: all)")
    export.set_defaults(handler=run_export)


def _guarded(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Turns viewer errors into one line on stderr (2 for a bad selection, else 1)."""

    @functools.wraps(fn)
    def handler(args: argparse.Namespace) -> int:
        from viewer.errors import EpisodeSelectionError, ViewerError

        try:
            return fn(args)
        except ViewerError as err:
            sys.stderr.write(f"rolldeck {args.command}: error: {err}\n")
            return 2 if isinstance(err, EpisodeSelectionError) else 1

    return handler


@_guarded
def run_view(args: argparse.Namespace) -> int:
    """Serves the runs until Ctrl-C."""
    from viewer.app import ViewerApp

    if args.time_s is not None and args.step is not None:
        raise ValueError("give --time or --step, not both")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    with ViewerApp(
        args.runs,
        host=args.host,
        port=args.port,
        episode=args.episode,
        time_s=args.time_s,
        step=args.step,
    ) as app:
        n = len(app.catalog.entries)
        damaged = sum(not e.loadable for e in app.catalog.entries)
        note = f" ({damaged} damaged, listed)" if damaged else ""
        print(
            f"rolldeck view: serving {n} episode(s){note} at {app.url}  (Ctrl-C to stop)",
            flush=True,
        )
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            sys.stderr.write("rolldeck view: stopped\n")
    return 0


@_guarded
def run_export(args: argparse.Namespace) -> int:
    """Writes one .rrd holding the episode (or every episode of the run)."""
    from viewer.export_rrd import export_rrd

    t0 = time.perf_counter()
    result = export_rrd(args.path, args.output, episode=args.episode)
    print(
        f"rolldeck export-rrd: {result.episodes} episode(s), {result.steps} steps -> "
        f"{args.output} ({args.output.stat().st_size / 1e6:.1f} MB, "
        f"{time.perf_counter() - t0:.1f} s)"
    )
    return 0
