"""Episode catalog (Parquet) from MCAP summaries and metadata: `rolldeck ls` and `rolldeck sql`.

A row per episode file, read from the file's summary section and metadata only (replay's
`open_episode` reads no message data). Incomplete `.partial` files are listed from their
names alone (never opened: reading one means scanning its chunks); damaged files get a
row with status "damaged" and the error. The catalog is cached outside the run (a reader
never writes into data folders): `$ROLLDECK_CACHE/catalogs/<hash of the run's path>.parquet`,
`ROLLDECK_CACHE` defaulting to `$XDG_CACHE_HOME/rolldeck` or `~/.cache/rolldeck`; rows are
rebuilt only for files whose size or modification time changed (the others are never
reopened), on worker processes when there are many (`read_rows`). The catalog stays an Arrow
table from the Parquet file to DuckDB: `ls --where` (`analysis.where.filter_table`) and
`rolldeck sql` (`analysis.where.query_rows`, one `SELECT` over the table `episodes`).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from analysis.batch import find_runs, worker_context
from analysis.errors import AnalysisError
from analysis.replay import open_episode, open_run, run_manifest
from analysis.terminal_text import terminal_text
from analysis.where import filter_table, query_rows
from recorder import schema
from recorder.errors import RecorderError
from recorder.processes import worker_pool
from recorder.run import MANIFEST_NAME

CATALOG_VERSION = 1
DEFAULT_COLUMNS = ("run", "file", "status", "task", "seed", "success", "reward", "length")
PARALLEL_MIN_FILES = 256
"""`read_rows` forks workers (when not told how many) only for at least this many files."""
_SUFFIXES = (".mcap", ".mcap" + schema.PARTIAL_SUFFIX)


def episode_row(path: Path) -> dict[str, Any]:
    """The catalog row of one episode file (summary and metadata only)."""
    from analysis.metrics.grouping import object_counts  # the metrics import scipy: not for `ls`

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


def _cached(run_dir: Path) -> pa.Table | None:
    path = cache_path(run_dir)
    if not path.exists():
        return None
    try:
        table = pq.ParquetFile(path).read()  # not `read_table`: it imports pyarrow.dataset and pandas
    except (OSError, pa.ArrowException):
        return None
    meta = table.schema.metadata or {}
    if meta.get(b"rolldeck_catalog_version") != str(CATALOG_VERSION).encode():
        return None
    if not {"file", "size_bytes", "mtime_ns"} <= set(table.column_names):
        return None
    return table.replace_schema_metadata(None)


def _listing(run_dir: Path) -> dict[str, os.stat_result]:
    """The run's episode files (finished and `.partial`), name -> stat, in name order."""
    with os.scandir(run_dir) as it:
        names = sorted(e.name for e in it if e.name.endswith(_SUFFIXES) and e.is_file())
    prefix = f"{run_dir}{os.sep}"
    return {name: os.stat(prefix + name) for name in names}


def read_rows(paths: list[Path], *, workers: int | None = None) -> list[dict[str, Any]]:
    """`episode_row` of each path, in order: on worker processes only when it pays.

    Args:
        paths: Episode files to read.
        workers: Worker processes; None: up to `os.cpu_count()` (at most 8), and only for
            at least `PARALLEL_MIN_FILES` files (a file takes ~1 ms, a fork pool ~50 ms).
    """
    n = min(workers or os.cpu_count() or 1, 8, len(paths))
    if n < 2 or (workers is None and len(paths) < PARALLEL_MIN_FILES):
        return [episode_row(p) for p in paths]
    with worker_pool(n, worker_context()) as pool:
        return list(pool.map(episode_row, paths, chunksize=max(1, len(paths) // (4 * n))))


def _with_location(table: pa.Table, run: Path) -> pa.Table:
    """Sets `run` and `path` from where the run is now (the cache key is its resolved path)."""
    files = table.column("file")
    columns = {
        "run": pa.array([run.name] * table.num_rows, pa.string()),
        "path": pc.binary_join_element_wise(f"{run}{os.sep}", files, ""),
    }
    for name, values in columns.items():
        if name in table.column_names:
            table = table.set_column(table.column_names.index(name), name, values)
        else:
            table = table.append_column(name, values)
    return table


def _unchanged(
    old: pa.Table | None, names: pa.Array, stats: list[os.stat_result]
) -> tuple[pa.Array | None, list[bool]]:
    """(indices of `old`'s rows still current, in `names` order; per name, whether current).

    A row is current when its file has the size and modification time it was read at.
    """
    if old is None:
        return None, [False] * len(names)
    idx = pc.index_in(names, value_set=old.column("file"))  # null: not in the catalog
    size = pa.array([st.st_size for st in stats], pa.int64())
    mtime = pa.array([st.st_mtime_ns for st in stats], pa.int64())
    same = pc.fill_null(pc.and_(pc.equal(pc.take(old.column("size_bytes"), idx), size),
                                pc.equal(pc.take(old.column("mtime_ns"), idx), mtime)), False)  # fmt: skip
    kept = pc.filter(idx, same).cast(pa.int64())
    return (kept.combine_chunks() if isinstance(kept, pa.ChunkedArray) else kept), same.to_pylist()


def catalog_table(
    run_dir: str | os.PathLike[str], *, cache: bool = True, workers: int | None = None
) -> pa.Table:
    """The catalog of a run folder as an Arrow table, a row per episode file in name order.

    Only files whose size or modification time differ from the cached catalog's row (or
    that it lacks) are opened (`read_rows`).

    Args:
        run_dir: The run folder.
        cache: Reuse and rewrite the run's cached catalog (`cache_path`; skipped if the cache
            folder is not writable).
        workers: See `read_rows`.

    Raises:
        PathNotFoundError, NotARunError, ManifestError: Not a usable run folder.
    """
    path = Path(run_dir)
    if not path.is_dir():
        open_run(path)  # raises the reason
    files = _listing(path)
    if (path / MANIFEST_NAME).exists():  # a bad run.json is an error; listed files gone, a warning
        run_manifest(path, {n for n in files if not n.endswith(schema.PARTIAL_SUFFIX)})
    if not files:
        open_run(path)  # raises unless the run has a manifest (and no episode yet)
        return pa.table({c: pa.array([], pa.string()) for c in DEFAULT_COLUMNS})
    old = _cached(path) if cache else None
    names = pa.array(list(files), pa.string())
    keep, fresh = _unchanged(old, names, list(files.values()))
    new = [path / n for n, ok in zip(files, fresh, strict=True) if not ok]
    parts = []
    if old is not None and keep is not None:
        parts.append(old if keep.equals(pa.array(range(old.num_rows), pa.int64())) else old.take(keep))
    if new:
        rows = read_rows(new, workers=workers)
        keys = list(dict.fromkeys(k for r in rows for k in r))
        parts.append(pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows]))
    table = pa.concat_tables(parts, promote_options="permissive") if len(parts) > 1 else parts[0]
    if len(parts) > 1:
        table = table.take(pc.sort_indices(table, [("file", "ascending")]))
    table = _with_location(table, path)
    if cache and (new or old is None or len(keep) != old.num_rows):
        _write(cache_path(path), table)
    return table


def build_catalog(run_dir: str | os.PathLike[str], *, cache: bool = True) -> list[dict[str, Any]]:
    """`catalog_table` as rows (a damaged or incomplete row lacks the keys it has no value for)."""
    return [
        {k: v for k, v in r.items() if v is not None or k == "error"}
        for r in catalog_table(run_dir, cache=cache).to_pylist()
    ]


def _write(path: Path, table: pa.Table) -> None:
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
    return terminal_text(v)  # recorded text: no terminal escapes


class UnknownColumnError(AnalysisError):
    """`ls --columns` names a column the catalog does not have."""


def catalog_of(runs: tuple[Path, ...], *, cache: bool = True) -> pa.Table:
    """The catalogs of every run folder in or among `runs`, as one table (run, then file)."""
    tables = [catalog_table(d, cache=cache) for d in find_runs(list(runs))]
    return pa.concat_tables(tables, promote_options="permissive") if len(tables) > 1 else tables[0]


@dataclasses.dataclass(frozen=True)
class LsOptions:
    """`rolldeck ls`.

    Attributes:
        runs: Run folders (or folders holding runs).
        where: SQL condition over the catalog's columns (`analysis.where`), e.g.
            "success and reward < 50".
        columns: Columns to show (default `DEFAULT_COLUMNS`).
        json: Print JSON rows.
        cache: Read and write the cached catalog (`cache_path`).
    """

    runs: tuple[Path, ...]
    where: str | None = None
    columns: tuple[str, ...] | None = None
    json: bool = False
    cache: bool = True


def _column(table: pa.Table, name: str) -> list[Any]:
    if name in table.column_names:
        return table.column(name).to_pylist()
    return [None] * table.num_rows


def run_ls(args: LsOptions) -> int:
    """`rolldeck ls`: prints the matching episodes; 0 even when none match."""
    table = catalog_of(args.runs, cache=args.cache)
    chosen = filter_table(table, args.where) if args.where else table
    cols = list(args.columns) if args.columns else list(DEFAULT_COLUMNS)
    known = set(table.column_names) | set(DEFAULT_COLUMNS)  # a damaged row lacks most
    unknown = [c for c in cols if c not in known]
    if unknown:
        raise UnknownColumnError(terminal_text(f"--columns: unknown column(s) {unknown}; columns are {sorted(known)}"))
    values = [_column(chosen, c) for c in cols]
    if args.json:
        print(json.dumps([dict(zip(cols, r, strict=True)) for r in zip(*values, strict=True)], indent=1))
        return 0
    lines = [[terminal_text(c) for c in cols]] + [[_fmt(v) for v in r] for r in zip(*values, strict=True)]
    widths = [max(len(row[i]) for row in lines) for i in range(len(cols))]
    print("\n".join("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip() for row in lines))
    bad = table.num_rows - _column(table, "status").count("complete")
    print(
        f"{chosen.num_rows} of {table.num_rows} episode(s)"
        + (f"; {bad} incomplete or damaged" if bad else "")
    )
    return 0


@dataclasses.dataclass(frozen=True)
class SqlOptions:
    """`rolldeck sql QUERY [RUN...]`.

    Attributes:
        query: One `SELECT` (or `WITH ... SELECT`) over the table `episodes`.
        runs: Run folders (or folders holding runs) whose catalogs make up `episodes`.
        format: "table" (a rich table), "json" (a list of row objects) or "csv". Text in
            "table" and "csv" has control characters escaped (`analysis.terminal_text`: a
            CSV file is read in a terminal too); JSON escapes them itself.
        cache: Read and write the cached catalogs (`cache_path`).
    """

    query: str
    runs: tuple[Path, ...] = (Path("."),)
    format: str = "table"
    cache: bool = True

    def __post_init__(self) -> None:
        if self.format not in SQL_FORMATS:
            raise ValueError(f"format must be one of {SQL_FORMATS}, got {self.format!r}")


SQL_FORMATS: tuple[str, ...] = ("table", "json", "csv")


def _sql_cell(v: Any) -> str:
    if v is None:
        return "NULL"
    return f"{v:.6g}" if isinstance(v, float) else terminal_text(v)


def run_sql(args: SqlOptions) -> int:
    """`rolldeck sql`: runs the query over the runs' catalogs and prints the result.

    The result is at most `analysis.where.MAX_ROWS` rows (a larger one is refused).
    """
    cols, rows = query_rows(catalog_of(args.runs, cache=args.cache), args.query)
    if args.format == "json":
        print(json.dumps([dict(zip(cols, r, strict=True)) for r in rows], indent=1, default=str))
        return 0
    if args.format == "csv":
        out = csv.writer(sys.stdout, lineterminator="\n")
        out.writerow([terminal_text(c) for c in cols])
        out.writerows(["" if v is None else terminal_text(v) for v in r] for r in rows)
        return 0
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    cells = [[_sql_cell(v) for v in r] for r in rows]
    heads = [terminal_text(c) for c in cols]
    view = Table(show_edge=False, header_style="bold")
    for head in heads:
        view.add_column(Text(head))  # Text, not str: recorded "[link=...]" is not rich markup
    for r in cells:
        view.add_row(*(Text(c) for c in r))
    width = sum(max([len(c), *(len(r[i]) for r in cells)]) + 3 for i, c in enumerate(heads))
    Console(width=max(width, 80), soft_wrap=True).print(view)
    print(f"{len(rows)} row(s)")
    return 0
