"""The `rolldeck view`, `rolldeck export-rrd` and `rolldeck export-video` subcommands.

viser and rerun are imported inside the entry points, so other subcommands don't pay for them.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from viewer.export_video import VideoOptions


@dataclasses.dataclass(frozen=True)
class ViewOptions:
    """`rolldeck view`.

    Attributes:
        runs: Run folders (or folders of runs) to serve.
        episode: Episode to open: index, file name, or RUN/episode_XXXX.
        time_s: Jump to this simulation time, seconds.
        step: Jump to this step (instead of `time_s`).
        port: TCP port, 0..65535.
        host: Interface to bind (127.0.0.1: this machine only).
        token: Require the random token the printed URL carries (`--no-token`: don't, for
            tests and scripts; requests must name this server either way).
    """

    runs: tuple[Path, ...]
    episode: str | None = None
    time_s: float | None = None
    step: int | None = None
    port: int = 8080
    host: str = "127.0.0.1"
    token: bool = True

    def __post_init__(self) -> None:
        if self.time_s is not None and self.step is not None:
            raise ValueError("give --time or --step, not both")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--port must be in 0..65535, got {self.port}")


@dataclasses.dataclass(frozen=True)
class ExportOptions:
    """`rolldeck export-rrd PATH -o OUT.rrd`: a run folder or an episode; with a run,
    `episode` picks one (default: all)."""

    path: Path
    output: Path
    episode: str | None = None


def run_view(args: ViewOptions) -> int:
    """Serves the runs until Ctrl-C (which stops it at once, even with a filter query running)."""
    from viewer.app import ViewerApp

    with ViewerApp(
        list(args.runs),
        host=args.host,
        port=args.port,
        episode=args.episode,
        time_s=args.time_s,
        step=args.step,
        token=args.token,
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
    if app.table.busy:
        # The server and the episode files are closed. A filter's DuckDB query still running
        # on its daemon thread would be unwound through C++ when the interpreter finalizes
        # (and abort the process) if it returned meanwhile: end here, without finalizing.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0


def run_export(args: ExportOptions) -> int:
    """Writes one .rrd holding the episode (or every episode of the run)."""
    from viewer.export_rrd import export_rrd, pyarrow_without_pandas

    t0 = time.perf_counter()
    with pyarrow_without_pandas():  # this process only exports
        result = export_rrd(args.path, args.output, episode=args.episode)
    print(
        f"rolldeck export-rrd: {result.episodes} episode(s), {result.steps} steps -> "
        f"{args.output} ({args.output.stat().st_size / 1e6:.1f} MB, "
        f"{time.perf_counter() - t0:.1f} s)"
    )
    return 0


def run_export_video(args: VideoOptions) -> int:
    """Writes one camera of an episode as a video."""
    from viewer.export_video import export_video

    t0 = time.perf_counter()
    frames, path = export_video(args)
    print(f"rolldeck export-video: {frames} frames -> {path} ({path.stat().st_size / 1e6:.2f} MB, "
          f"{time.perf_counter() - t0:.1f} s)")  # fmt: skip
    return 0
