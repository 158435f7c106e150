"""`rerun-importer-rolldeck`: a Rerun importer that logs a rolldeck episode in full.

Rerun runs every executable named `rerun-importer-*` on PATH for each file it opens, with
the file's path and the recording's ids as arguments, and reads Rerun log messages from its
standard output. This one answers for rolldeck episodes only: any other file (not MCAP, or
MCAP without rolldeck's metadata) gets Rerun's "incompatible" exit code, 66, and nothing
is written. For an episode it logs what `export-rrd` logs (`viewer.export_rrd.log_episode`):
the Panda and objects as meshes posed by `/tf`, segmentation with class names and colours,
depth images with their pinholes, slot masks, affordance names and probabilities, latents,
scalars on `step` and `sim_time` timelines, and the blueprint.

Rerun does not run external importers for extensions it reads itself (rerun-sdk 0.41 and
0.46.1 alike: `load_file.rs` filters them out for `.mcap`, rerun-io/rerun#6530), so
`rerun EPISODE.mcap` shows only Rerun's own MCAP import (raw topics, grey images). The full
view of a `.mcap` is one pipe, `rerun-importer-rolldeck EPISODE.mcap | rerun -`; any other
name (e.g. `episode_0000.rolldeck`) opens through this importer directly.

Installed by `pip install` as a console script (`pipelines.rerun_importer`, named in
`pyproject.toml`), so a venv's `bin/` on PATH is all Rerun needs. `--entity-path-prefix`, `--static` and the time flags Rerun may
pass are accepted and ignored: an episode has its own timelines.
"""

from __future__ import annotations

import os
import sys

from analysis.errors import AnalysisError
from analysis.mcap_integrity import MAGIC
from recorder.errors import NotAnEpisodeError, RecorderError
from viewer.errors import ViewerError

INCOMPATIBLE = 66
"""Rerun's exit code for "this loader does not read this file"."""


def is_mcap_file(path: str) -> bool:
    """Whether `path` is a regular file starting with MCAP's magic (rolldeck's or not)."""
    if not os.path.isfile(path):
        return False
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def import_episode(
    path: str, *, application_id: str | None = None, recording_id: str | None = None
) -> int:
    """Logs the episode at `path` to stdout for Rerun; returns the process's exit code.

    Returns:
        0 when logged, `INCOMPATIBLE` for a file that is not a rolldeck episode, 1 for a
        damaged episode (one line on stderr says why).
    """
    if not is_mcap_file(path):
        return INCOMPATIBLE
    from analysis.replay import open_episode

    try:
        ep = open_episode(path)
    except NotAnEpisodeError:
        return INCOMPATIBLE
    except (AnalysisError, RecorderError) as err:
        print(f"rerun-importer-rolldeck: {err}", file=sys.stderr)
        return 1
    from viewer.export_rrd import log_episode, pyarrow_without_pandas

    try:
        with ep, pyarrow_without_pandas():  # the importer's process only logs the episode
            log_episode(
                ep,
                mode="stdout",
                application_id=application_id or "rolldeck",
                recording_id=recording_id,
            )
    except (AnalysisError, RecorderError, ViewerError) as err:
        print(f"rerun-importer-rolldeck: {err}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the viewer went away
        return 1
    return 0
