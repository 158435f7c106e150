"""Report benchmark: per-episode evaluation with 1 worker vs N worker processes.

Run: `.venv/bin/python bench/report_bench.py [--episodes 100] [--workers 2] [--repeats 3]`.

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
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.batch import evaluate_runs  # noqa: E402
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--data", type=Path, default=Path("/tmp/rolldeck_bench/report"))
    parser.add_argument("--no-perception", action="store_true")
    args = parser.parse_args()
    run = prepare(args.data, args.episodes, args.workers, not args.no_perception)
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
