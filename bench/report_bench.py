"""Report benchmark: the report process's fixed cost, and 1 worker vs N worker processes.

Run: `.venv/bin/python bench/report_bench.py [--episodes 100] [--workers 2] [--repeats 3]
[--sizes 8,16,32,64] [--no-fixed-cost]`.

Fixed cost: `rolldeck report recordings/pour` (2 episodes) as a whole process beside
`python -c pass` and `rolldeck --help`, interleaved, and the same report in this process
once its imports are loaded (the work alone); then `-X importtime` of the report process,
its total and its heaviest packages.

Workers:
Makes (once, cached in --data) short pour episodes with `rolldeck record` (48 px, top
camera, 3 s), then rewrites each with synthetic perception outputs (slot masks from the
true segmentation plus noise, affordances, a VAE latent; `tests.fakes.perception`)
so that the evaluation does the report's real per-episode work: segmentation, affordance
and latent metrics. Times `analysis.batch.evaluate_runs` end to end, worker start-up
included, and prints the medians and their ratio. `--no-perception` times plain episodes
(episode metrics only: a few ms each, so process start-up dominates).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis import batch  # noqa: E402
from analysis.batch import evaluate_paths, evaluate_runs  # noqa: E402
from analysis.episode_eval import EvalOptions  # noqa: E402
from tests.fakes.perception import copy_with_perception  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _record(out: Path, episodes: int, workers: int) -> None:
    cmd = [sys.executable, "-m", "pipelines.cli", "record", "--task", "pour", "--episodes",
           str(episodes), "--out", str(out), "--resolution", "48", "--camera", "top",
           "--seconds", "3", "--workers", str(workers)]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})


def prepare(data: Path, episodes: int, workers: int, perception: bool) -> Path:
    """Returns a run folder of `episodes` episodes (with perception if asked), making it once."""
    plain = data / f"plain_{episodes}"
    if not plain.exists():
        _record(plain, episodes, workers)
    if not perception:
        return plain
    run = data / f"perception_{episodes}"
    run.mkdir(parents=True, exist_ok=True)
    for src in sorted(plain.glob("*.mcap")):
        dst = run / src.name
        if not dst.exists():
            copy_with_perception(src, dst, seed=int(src.stem.split("_")[-1]))
    return run


def _time(run: Path, workers: int, options: EvalOptions) -> float:
    t0 = time.perf_counter()
    (res,) = evaluate_runs([run], options, workers=workers)
    dt = time.perf_counter() - t0
    if res.damaged or not res.episodes:
        raise SystemExit(f"bench: unexpected results in {run}: {res.damaged}")
    return dt


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipelines.cli", *args]


def _timed(cmd: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(REPO), "RERUN_ANALYTICS": "off"}
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def fixed_cost(out: Path, repeats: int) -> None:
    """Prints the report process's fixed cost (see the module docstring)."""
    from analysis.report import BatchOptions, ReportOptions, run_report

    fixture = REPO / "recordings" / "pour"
    report = _cli("report", str(fixture), "-o", str(out / "process"), "--no-progress")
    cases = {"python -c pass": [sys.executable, "-c", "pass"], "rolldeck --help": _cli("--help"),
             "rolldeck report (process)": report}  # fmt: skip
    options = ReportOptions((fixture,), out / "inproc", BatchOptions(progress=False))
    times: dict[str, list[float]] = {k: [] for k in [*cases, "run_report in process (imports loaded)"]}
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
        run_report(options)  # warm: imports, page cache
    for _ in range(repeats):
        for name, cmd in cases.items():
            times[name].append(_timed(cmd))
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
            t0 = time.perf_counter()
            run_report(options)
            times["run_report in process (imports loaded)"].append(time.perf_counter() - t0)
    m = {k: statistics.median(v) for k, v in times.items()}
    print(f"fixed cost: report of {fixture.relative_to(REPO)} (2 episodes), medians of {repeats}, interleaved")
    for k, v in times.items():
        print(f"  {k:<40} median {m[k]:6.3f} s  runs {[round(x, 2) for x in v]}")
    fixed = m["rolldeck report (process)"] - m["run_report in process (imports loaded)"]
    print(f"  fixed cost (process - work in process): {fixed:.3f} s (target < 1.5 s: {'met' if fixed < 1.5 else 'NOT met'})")
    env = {**os.environ, "PYTHONPATH": str(REPO), "RERUN_ANALYTICS": "off"}
    res = subprocess.run([sys.executable, "-X", "importtime", *report[1:]], cwd=REPO, env=env,
                         capture_output=True, text=True, check=True)  # fmt: skip
    total, by_root = 0, {}
    for line in res.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        head, cum, name = line.split("|")
        own = head.split(":")[1]
        if not name.startswith("  "):  # a top-level import: its cumulative time counts once
            total += int(cum)
        root = name.strip().split(".")[0]
        by_root[root] = by_root.get(root, 0) + int(own)  # each module's own time, by package
    heavy = sorted(((v, k) for k, v in by_root.items()), reverse=True)[:8]
    print(f"  -X importtime: {total / 1e6:.3f} s of imports; own time by package: "
          + ", ".join(f"{k} {v / 1e6:.3f} s" for v, k in heavy))  # fmt: skip


def sweep(run: Path, sizes: list[int], workers: int, repeats: int) -> None:
    """Serial vs `workers` forced processes on the first N episodes, for each N in `sizes`."""
    paths = sorted(run.glob("*.mcap"))
    options = EvalOptions()
    print(f"workers pay? first N episodes of {run.name}, 1 vs {workers} processes (forced), medians of {repeats}")
    min_per = batch.MIN_EPISODES_PER_WORKER
    for n in sizes:
        serial, par = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            evaluate_paths(paths[:n], options, workers=1)
            serial.append(time.perf_counter() - t0)
            batch.MIN_EPISODES_PER_WORKER = 1
            try:
                t0 = time.perf_counter()
                evaluate_paths(paths[:n], options, workers=workers)
                par.append(time.perf_counter() - t0)
            finally:
                batch.MIN_EPISODES_PER_WORKER = min_per
        s, p = statistics.median(serial), statistics.median(par)
        print(f"  N={n:<4} 1: {s:6.2f} s  {workers}: {p:6.2f} s  speed-up {s / p:.2f}x  "
              f"(useful_workers({workers}, {n}) = {batch.useful_workers(workers, n)})")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--data", type=Path, default=Path("/tmp/rolldeck_bench/report"))
    parser.add_argument("--no-perception", action="store_true")
    parser.add_argument("--sizes", default="", help="comma-separated N: serial vs forced workers on N episodes")
    parser.add_argument("--no-fixed-cost", action="store_true")
    parser.add_argument("--no-full", action="store_true", help="skip the full 1 vs N run")
    args = parser.parse_args()
    if not args.no_fixed_cost:
        fixed_cost(args.data / "fixed_cost_out", args.repeats)
    run = prepare(args.data, args.episodes, args.workers, not args.no_perception)
    if args.sizes:
        sweep(run, [int(x) for x in args.sizes.split(",")], args.workers, args.repeats)
    if args.no_full:
        return 0
    n = len(list(run.glob("*.mcap")))
    options = EvalOptions()
    serial, parallel = [], []
    for _ in range(args.repeats):  # interleaved, so load changes hit both alike
        serial.append(_time(run, 1, options))
        parallel.append(_time(run, args.workers, options))
    s, p = statistics.median(serial), statistics.median(parallel)
    print(f"episodes {n} ({'plain' if args.no_perception else 'with perception'}), {os.cpu_count()} CPUs")
    print(f"1 worker : median {s:7.2f} s  ({1000 * s / n:6.1f} ms/episode)  runs {[round(x, 2) for x in serial]}")
    print(f"{args.workers} workers: median {p:7.2f} s  ({1000 * p / n:6.1f} ms/episode)  runs {[round(x, 2) for x in parallel]}")
    print(f"speed-up {s / p:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
