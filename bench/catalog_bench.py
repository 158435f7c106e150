"""Catalog benchmark: `ls --where` and `rolldeck sql` on a synthetic 100,000-episode catalog.

Run: `.venv/bin/python bench/catalog_bench.py [--runs 10] [--per-run 10000] [--repeats 5]`.

Makes (once, cached in --data) `--runs` run folders of `--per-run` placeholder episode
files (sparse files of realistic sizes, no MCAP content) and writes each run's catalog as
the Parquet file `analysis.catalog` caches (`cache_path`, under `$ROLLDECK_CACHE`, set to
--data/cache), with the columns real episodes give (the fixtures' schema: task, policy,
encoder, seed, success, reward, steps, extra/* figures...), their values drawn at random,
and each row's size and mtime those of its placeholder file. `ls` then answers from the
catalog: it lists and stats every file (the freshness check), reads the Parquet and runs
the filter in DuckDB, and no file is opened. Timed, interleaved, medians of --repeats:

- `ls --where` through `run_ls` in this process (output to /dev/null), split into the
  catalog load (listing, stats, Parquet) and the DuckDB filter;
- the same as a whole `python -m pipelines.cli ls` process, beside the same process on
  a 2-episode fixture run (its fixed cost: interpreter, imports);
- `rolldeck sql` aggregates, in-process and as a process;
- the catalog build of --build real episode files (hard links to the fixtures), serial
  vs `read_rows`'s automatic workers, and an incremental refresh after one new file.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WHERE = "task = 'pour' and success and reward < 50 and policy like 'bc:%'"
SQL = "SELECT task, policy, count(*) AS n, avg(reward) AS reward, avg(success::int) AS success FROM episodes GROUP BY ALL ORDER BY ALL"
POLICIES = ("expert", "bc:slots_pour.pt", "bc:vae_pour.pt", "bc:cnn_pour.pt", "random")


def _rows(rng: np.random.Generator, run: Path, n: int, stats: list[os.stat_result]) -> pa.Table:
    """A synthetic catalog of `n` episodes with the columns `analysis.catalog` writes."""
    task = np.where(rng.random(n) < 0.5, "pour", "push")
    pour = task == "pour"
    status = rng.choice(["complete", "incomplete", "damaged"], n, p=[0.98, 0.01, 0.01])
    done = status == "complete"
    reward = np.round(np.clip(rng.normal(70, 25, n), 0, 100), 2)
    steps = np.where(pour, 101, rng.choice([41, 121, 281], n))
    files = [f"episode_{i:06d}.mcap" for i in range(n)]

    def maybe(values: np.ndarray, mask: np.ndarray) -> pa.Array:
        return pa.array(values, mask=~mask)

    n_obj = np.where(pour, 2, rng.integers(1, 4, n))
    cols = {
        "run": [run.name] * n,
        "file": files,
        "path": [str(run / f) for f in files],
        "size_bytes": [s.st_size for s in stats],
        "mtime_ns": [s.st_mtime_ns for s in stats],
        "status": status,
        "error": pa.array([("CRC mismatch in chunk 3" if s == "damaged" else None) for s in status], pa.string()),
        "task": maybe(task, status != "incomplete"),
        "seed": maybe(np.arange(n), status != "incomplete"),
        "policy": maybe(rng.choice(POLICIES, n), status != "incomplete"),
        "encoder": maybe(rng.choice(["", "slots+affordance", "slots+affordance+conv_vae"], n), status != "incomplete"),
        "episode_index": maybe(np.arange(n), status != "incomplete"),
        "n_objects": maybe(n_obj, status != "incomplete"),
        "n_spheres": maybe(np.where(pour, 12, 0), status != "incomplete"),
        "cameras": maybe(rng.choice(["front,top", "close,top", "front,top,close"], n), status != "incomplete"),
        "steps": maybe(steps, status != "incomplete"),
        "duration_s": maybe(steps / 10.0, status != "incomplete"),
        "has_slots": maybe(rng.random(n) < 0.3, status != "incomplete"),
        "has_affordances": maybe(rng.random(n) < 0.3, status != "incomplete"),
        "latents": maybe(rng.choice(["", "conv_vae"], n), status != "incomplete"),
        "success": maybe(rng.random(n) < 0.7, done),
        "reward": maybe(reward, done),
        "length": maybe(steps, done),
        "terminated": maybe(rng.random(n) < 0.1, done),
        "extra/initial_reward": maybe(np.zeros(n), done),
        "extra/spheres_in_target": maybe(rng.integers(0, 13, n).astype(float), done & pour),
        "extra/spheres_spilled": maybe(rng.integers(0, 13, n).astype(float), done & pour),
    }
    for obj in ("cube_0", "can_1", "bottle_2"):
        cols[f"extra/distance:{obj}"] = maybe(rng.random(n) * 0.3, done & ~pour)
        cols[f"extra/score:{obj}"] = maybe(rng.random(n), done & ~pour)
    return pa.table(cols)


def prepare(data: Path, runs: int, per_run: int) -> Path:
    """`runs` run folders of placeholder files under data/runs, their catalogs cached."""
    from analysis.catalog import CATALOG_VERSION, cache_path

    root = data / f"runs_{runs}x{per_run}"
    rng = np.random.default_rng(0)
    for r in range(runs):
        run = root / f"run_{r:03d}"
        cached = cache_path(run)
        if cached.exists() and len(list(run.glob("*.mcap"))) == per_run:
            continue
        run.mkdir(parents=True, exist_ok=True)
        stats = []
        for i in range(per_run):
            p = run / f"episode_{i:06d}.mcap"
            with open(p, "wb") as f:
                f.truncate(int(rng.integers(200_000, 3_000_000)))  # sparse: no blocks written
            stats.append(p.stat())
        table = _rows(rng, run.resolve(), per_run, stats)
        cached.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table.replace_schema_metadata({"rolldeck_catalog_version": str(CATALOG_VERSION)}), cached)
    return root


def _median(f: Callable[[], object], times: list[float]) -> None:
    t0 = time.perf_counter()
    f()
    times.append(time.perf_counter() - t0)


def _process(*args: str) -> Callable[[], None]:
    cmd = [sys.executable, "-m", "pipelines.cli", *args]
    env = {**os.environ, "PYTHONPATH": str(REPO)}

    def run() -> None:
        subprocess.run(cmd, check=True, cwd=REPO, env=env, stdout=subprocess.DEVNULL)

    return run


def _quiet(f: Callable[[], object]) -> Callable[[], None]:
    def run() -> None:
        with contextlib.redirect_stdout(io.StringIO()):
            f()

    return run


def _report(name: str, times: list[float]) -> float:
    m = statistics.median(times)
    print(f"  {name:<44} median {1000 * m:8.1f} ms  runs {[round(1000 * t) for t in times]}")
    return m


def bench_queries(root: Path, repeats: int) -> None:
    from analysis.catalog import LsOptions, SqlOptions, catalog_of, run_ls, run_sql
    from analysis.where import filter_table, query

    table = catalog_of((root,))
    chosen = filter_table(table, WHERE).num_rows
    print(f"catalog: {table.num_rows} episodes in {len(list(root.iterdir()))} runs, {table.num_columns} columns; "
          f"--where {WHERE!r} selects {chosen}")  # fmt: skip
    cases: dict[str, Callable[[], object]] = {
        "catalog load (list + stat + Parquet)": lambda: catalog_of((root,)),
        "DuckDB filter on the loaded table": lambda: filter_table(table, WHERE),
        "ls --where, run_ls in process": _quiet(lambda: run_ls(LsOptions((root,), where=WHERE))),
        "sql GROUP BY, run_sql in process": _quiet(lambda: run_sql(SqlOptions(SQL, (root,)))),
        "DuckDB GROUP BY on the loaded table": lambda: query(table, SQL),
        f"process: ls --where ({table.num_rows})": _process("ls", str(root), "--where", WHERE),
        f"process: sql GROUP BY ({table.num_rows})": _process("sql", SQL, str(root)),
        "process: ls on recordings/pour (2 episodes)": _process("ls", str(REPO / "recordings" / "pour")),
        "process: python -c pass": lambda: subprocess.run([sys.executable, "-c", "pass"], check=True),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for f in cases.values():
        f()  # warm: page cache, the catalogs of the fixture run
    for _ in range(repeats):
        for name, f in cases.items():
            _median(f, times[name])
    m = {name: _report(name, t) for name, t in times.items()}
    fixed = m["process: ls on recordings/pour (2 episodes)"]
    big = [f"process: ls --where ({table.num_rows})", f"process: sql GROUP BY ({table.num_rows})"]
    for name in big:
        print(f"  {name}: {m[name]:.3f} s = fixed cost {fixed:.3f} s + {m[name] - fixed:.3f} s "
              f"(fixed cost {100 * fixed / m[name]:.0f}% of it)")  # fmt: skip
    target = m["ls --where, run_ls in process"]
    print(f"  target ls --where from the catalog <= 1 s: {target:.3f} s in process "
          f"({'met' if target <= 1 else 'NOT met'}); whole process {m[big[0]]:.3f} s")  # fmt: skip


def bench_build(data: Path, files: int, repeats: int) -> None:
    from analysis.catalog import catalog_table, read_rows

    run = data / f"build_{files}"
    sources = sorted((REPO / "recordings").glob("push*/*.mcap")) + sorted((REPO / "recordings").glob("pour/*.mcap"))
    if len(list(run.glob("*.mcap"))) != files:
        shutil.rmtree(run, ignore_errors=True)
        run.mkdir(parents=True)
        for i in range(files):
            os.link(sources[i % len(sources)], run / f"episode_{i:06d}.mcap")
    paths = sorted(run.glob("*.mcap"))
    serial: list[float] = []
    auto: list[float] = []
    read_rows(paths[:20])  # warm
    for _ in range(repeats):
        _median(lambda: read_rows(paths, workers=1), serial)
        _median(lambda: read_rows(paths), auto)
    print(f"build: {files} new episode files (hard links to {len(sources)} fixtures), {os.cpu_count()} CPUs")
    s = _report("serial (workers=1)", serial)
    a = _report(f"automatic ({min(os.cpu_count() or 1, 8)} workers)", auto)
    print(f"  speed-up {s / a:.2f}x ({1000 * s / files:.2f} vs {1000 * a / files:.2f} ms/file)")
    catalog_table(run)  # cached
    extra = run / "episode_999999.mcap"
    incr: list[float] = []
    for _ in range(repeats):
        os.link(sources[0], extra)
        _median(lambda: catalog_table(run), incr)
        extra.unlink()
        catalog_table(run)
    _report(f"refresh after 1 new file (of {files + 1})", incr)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--per-run", type=int, default=10_000)
    parser.add_argument("--build", type=int, default=1024, help="real files for the build timing (0: skip)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--data", type=Path, default=Path("/tmp/rolldeck_bench/catalog"))
    args = parser.parse_args()
    os.environ["ROLLDECK_CACHE"] = str(args.data / "cache")
    t0 = time.perf_counter()
    root = prepare(args.data, args.runs, args.per_run)
    print(f"prepared {root} in {time.perf_counter() - t0:.1f} s")
    bench_queries(root, args.repeats)
    if args.build:
        bench_build(args.data, args.build, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
