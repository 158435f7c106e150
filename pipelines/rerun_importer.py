"""The `rerun-importer-rolldeck` console script: Rerun's importer arguments, then
`viewer.rerun_loader.import_episode`.

Rerun passes the file's path and `--application-id`, `--recording-id` and more (opened ids,
`--entity-path-prefix`, `--static`, time flags); the ones an episode has no use for are
accepted and ignored, and unknown future ones too.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rerun-importer-rolldeck")
    p.add_argument("filepath")
    p.add_argument("--application-id")
    p.add_argument("--opened-application-id")
    p.add_argument("--recording-id")
    p.add_argument("--opened-recording-id")
    p.add_argument("--entity-path-prefix")
    p.add_argument("--static", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Logs a rolldeck episode to stdout for Rerun; 66 for any other file."""
    args, _unknown = _parser().parse_known_args(argv)
    from viewer.rerun_loader import import_episode

    return import_episode(
        args.filepath, application_id=args.application_id, recording_id=args.recording_id
    )


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
