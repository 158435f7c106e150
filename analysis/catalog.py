"""Episode catalog (Parquet) from MCAP summaries and metadata, and `rolldeck ls`.

A row per episode file, read from the file's summary section and metadata only (replay's
`open_episode` reads no message data). Incomplete `.partial` files are listed from their
names alone (never opened: reading one means scanning its chunks); damaged files get a
row with status "damaged" and the error. The catalog is cached outside the run (a reader
never writes into data folders): `$ROLLDECK_CACHE/catalogs/<hash of the run's path>.parquet`,
`ROLLDECK_CACHE` defaulting to `$XDG_CACHE_HOME/rolldeck` or `~/.cache/rolldeck`; rows are
rebuilt only for files whose size or modification time changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from analysis.batch import find_runs
from analysis.errors import AnalysisError
from analysis.metrics.grouping import object_counts
from analysis.replay import open_episode, open_run
from analysis.where import select
from recorder import schema
from recorder.errors import RecorderError

CATALOG_VERSION = 1
DEFAULT_COLUMNS = ("run", "file", "status", "task", "seed", "success", "reward", "length")


def episode_row(path: Path) -> dict[str, Any]:
    """The catalog row of one episode file (summary and metadata only)."""
    st = path.stat()
    row: dict[str, Any] = {
        "run": path.parent.name,
        "file": path.name,
        "path": str(path),
        "size_bytes": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "status": "incomplete",
        "error": None,
    }
    if path.name.endswith(schema.PARTIAL_SUFFIX):
        return row
    try:
        with open_episode(path) as ep:
            info, s = ep.info, ep.summary
            topics = ep.topics()
            row.update(
                status="complete" if ep.complete else "incomplete",
                task=info.task,
                seed=info.seed,
                policy=info.policy,
                encoder=info.encoder or "",
                episode_index=info.episode_index,
                **object_counts(o.kind for o in info.objects),
                cameras=",".join(c.name for c in info.cameras),
                steps=ep.num_steps,
                duration_s=ep.duration_ns / 1e9,
                has_slots=schema.SLOTS_TOPIC in topics,
                has_affordances=schema.AFFORDANCES_TOPIC in topics,
                latents=",".join(ep.latent_names()),
            )
            if s is not None:
                row.update(
                    success=s.success, reward=s.reward, length=s.length, terminated=s.terminated
                )
                row.update({f"extra/{k}": float(v) for k, v in s.extra.items()})
    except (RecorderError, OSError) as err:
        row.update(status="damaged", error=str(err))
    return row


def cache_path(run_dir: Path) -> Path:
    """Where the catalog of `run_dir` is cached (see the module docstring)."""
    root = os.environ.get("ROLLDECK_CACHE") or Path(
        os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rolldeck"  # fmt: skip
    key = hashlib.sha256(os.fsencode(run_dir.resolve())).hexdigest()[:24]
    return Path(root) / "catalogs" / f"{key}.parquet"


def _cached(run_dir: Path) -> dict[str, dict[str, Any]]:
    path = cache_path(run_dir)
    if not path.exists():
        return {}
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException):
        return {}
    meta = table.schema.metadata or {}
    if meta.get(b"rolldeck_catalog_version") != str(CATALOG_VERSION).encode():
        return {}
    return {
        r["file"]: {k: v for k, v in r.items() if v is not None or k == "error"}
        for r in table.to_pylist()
    }


def build_catalog(run_dir: str | os.PathLike[str], *, cache: bool = True) -> list[dict[str, Any]]:
    """Rows of every episode file of a run folder (finished, incomplete, damaged).

    Args:
        run_dir: The run folder.
        cache: Reuse and rewrite the run's cached catalog (`cache_path`; skipped if the cache
            folder is not writable).
    """
    run = open_run(run_dir)
    old = _cached(run.path) if cache else {}
    rows = []
    paths = sorted(run.episode_paths + run.incomplete_paths)
    changed = len(paths) != len(old)
    for p in paths:
        st = p.stat()
        hit = old.get(p.name)
        if hit and hit.get("size_bytes") == st.st_size and hit.get("mtime_ns") == st.st_mtime_ns:
            rows.append(dict(hit, path=str(p), run=run.path.name))
        else:
            rows.append(episode_row(p))
            changed = True
    if cache and rows and changed:
        _write(cache_path(run.path), rows)
    return rows


def _write(path: Path, rows: list[dict[str, Any]]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
    table = table.replace_schema_metadata({"rolldeck_catalog_version": str(CATALOG_VERSION)})
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


class UnknownColumnError(AnalysisError):
    """`ls --columns` names a column the catalog does not have."""


@dataclasses.dataclass(frozen=True)
class LsOptions:
    """`rolldeck ls`.

    Attributes:
        runs: Run folders (or folders holding runs).
        where: Filter expression (`analysis.where`), e.g. "success and reward < 50".
        columns: Columns to show (default `DEFAULT_COLUMNS`).
        json: Print JSON rows.
        cache: Read and write the cached catalog (`cache_path`).
    """

    runs: tuple[Path, ...]
    where: str | None = None
    columns: tuple[str, ...] | None = None
    json: bool = False
    cache: bool = True


def run_ls(args: LsOptions) -> int:
    """`rolldeck ls`: prints the matching episodes; 0 even when none match."""
    rows = [r for d in find_runs(list(args.runs)) for r in build_catalog(d, cache=args.cache)]
    chosen = select(rows, args.where) if args.where else rows
    cols = list(args.columns) if args.columns else list(DEFAULT_COLUMNS)
    known = {k for r in rows for k in r} | set(DEFAULT_COLUMNS)  # a damaged row lacks most
    unknown = [c for c in cols if c not in known]
    if unknown:
        raise UnknownColumnError(f"--columns: unknown column(s) {unknown}; columns are {sorted(known)}")
    if args.json:
        print(json.dumps([{c: r.get(c) for c in cols} for r in chosen], indent=1))
        return 0
    table = [cols] + [[_fmt(r.get(c)) for c in cols] for r in chosen]
    widths = [max(len(row[i]) for row in table) for i in range(len(cols))]
    for row in table:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
    bad = sum(r["status"] != "complete" for r in rows)
    print(
        f"{len(chosen)} of {len(rows)} episode(s)"
        + (f"; {bad} incomplete or damaged" if bad else "")
    )
    return 0
