"""`rolldeck export-rrd` vs `rerun mcap convert`, as whole processes, on the same episodes.

Run: `.venv/bin/python bench/export_rrd_bench.py [--repeats 5] [--base /tmp/rrd_base]`.

Episodes: the committed `recordings/push_3obj` fixture (281 steps, 2 cameras at 48 px) and a
2,001-step push episode recorded once with `rolldeck record` (same task, seed and cameras,
200 simulated seconds) and cached under `--cache`. Each repeat runs, interleaved, the export
of this checkout, the export of `--base` (another checkout run with `PYTHONPATH=BASE`, e.g.
`git worktree add /tmp/rrd_base HEAD~1`: before and after side by side) and
`rerun mcap convert`; medians and their ratios are printed, with the .rrd / .mcap sizes,
`rerun rrd verify` of every .rrd written, the export command's import-only start-up time and
which heavy packages an export process loads.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PYTHON = Path(sys.executable)
RERUN = PYTHON.with_name("rerun")
FIXTURE = REPO / "recordings" / "push_3obj" / "episode_0000.mcap"
HEAVY = ("torch", "pipelines.sim", "mujoco", "trimesh", "scipy", "pandas", "gymnasium")

_IMPORTS = """
import sys, time
t0 = time.perf_counter()
from pipelines.cli import build_parser
args = build_parser().parse_args(["export-rrd", "x.mcap", "-o", "x.rrd"])
import viewer.commands, viewer.export_rrd, recorder.rerun_sink, rerun
print(time.perf_counter() - t0)
"""

_LOADED = """
import sys
from pipelines.cli import main
assert main(["export-rrd", sys.argv[1], "-o", sys.argv[2]]) == 0
print(" ".join(m for m in {heavy!r} if m in sys.modules) or "none")
"""


def _env(pythonpath: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(pythonpath), "RERUN_ANALYTICS": "off",
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}  # fmt: skip


def _run(cmd: list[str], env: dict[str, str], cwd: Path) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, check=False)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"bench: {' '.join(cmd)} failed: {proc.stderr.strip()[-800:]}")
    return dt


def long_episode(cache: Path) -> Path:
    """The cached 2,001-step push episode, recorded on first use."""
    run = cache / "push_2000"
    episode = run / "episode_0000.mcap"
    if not episode.exists():
        cmd = [str(PYTHON), "-m", "pipelines.cli", "record", "--task", "push", "--objects", "3",
               "--seed", "5", "--resolution", "48", "--seconds", "200", "--out", str(run),
               "--overwrite"]  # fmt: skip
        print(f"recording the 2,000-step episode once into {run} ...", flush=True)
        subprocess.run(cmd, check=True, cwd=REPO, env=_env(REPO))
    return episode


def _verify(path: Path) -> str:
    proc = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True,
                          text=True, env=_env(REPO), check=False)  # fmt: skip
    return "ok" if proc.returncode == 0 else f"FAILED: {proc.stderr.strip()[-300:]}"


def bench_episode(episode: Path, tmp: Path, repeats: int, base: Path | None) -> None:
    """Interleaved repeats of the exports and `rerun mcap convert` on one episode."""
    sides: dict[str, tuple[list[str], dict[str, str], Path]] = {}
    out = {name: tmp / f"{episode.stem}_{name}.rrd" for name in ("export", "base", "convert")}
    export = ["-m", "pipelines.cli", "export-rrd", str(episode), "-o"]
    sides["export"] = ([str(PYTHON), *export, str(out["export"])], _env(REPO), REPO)
    if base is not None:
        sides["base"] = ([str(PYTHON), *export, str(out["base"])], _env(base), base)
    sides["convert"] = ([str(RERUN), "mcap", "convert", str(episode), "-o", str(out["convert"])],
                        _env(REPO), REPO)  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(repeats):
        for name, (cmd, env, cwd) in sides.items():
            times[name].append(_run(cmd, env, cwd))
    med = {k: statistics.median(v) for k, v in times.items()}
    mcap = episode.stat().st_size
    print(f"\n{episode} ({mcap / 1e6:.2f} MB), median of {repeats}, whole processes:")
    for name in sides:
        size = out[name].stat().st_size
        print(f"  {name:8s} {med[name]:7.3f} s  ({med[name] / med['convert']:5.2f}x convert)  "
              f".rrd {size / 1e6:6.2f} MB = {size / mcap:.3f}x the .mcap  verify: {_verify(out[name])}")  # fmt: skip
    if base is not None:
        print(f"  export / base: {med['export'] / med['base']:.3f}x")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--base", type=Path, default=None,
                        help="another checkout to time side by side (the code before a change)")  # fmt: skip
    parser.add_argument("--cache", type=Path, default=Path("/tmp/rolldeck_bench/export_rrd"))
    parser.add_argument("--skip-long", action="store_true", help="only the short fixture")
    args = parser.parse_args()
    episodes = [FIXTURE] + ([] if args.skip_long else [long_episode(args.cache)])
    with tempfile.TemporaryDirectory(prefix="rolldeck-rrd-bench-") as tmp:
        roots = {"export": REPO} | ({} if args.base is None else {"base": args.base})
        for name, root in roots.items():
            starts = [
                float(
                    subprocess.run(
                        [str(PYTHON), "-c", _IMPORTS],
                        capture_output=True,
                        text=True,
                        env=_env(root),
                        cwd=tmp,
                        check=True,
                    ).stdout
                )  # fmt: skip
                for _ in range(args.repeats)
            ]
            loaded = subprocess.run(
                [str(PYTHON), "-c", _LOADED.format(heavy=HEAVY), str(FIXTURE), str(Path(tmp) / "l.rrd")],
                capture_output=True, text=True, env=_env(root), cwd=root, check=True,
            ).stdout.strip().splitlines()[-1]  # fmt: skip
            print(f"{name}: import-only start-up of export-rrd (parser + export modules + rerun): "
                  f"median {statistics.median(starts):.3f} s; heavy packages an export loads: {loaded}")  # fmt: skip
        for episode in episodes:
            bench_episode(episode, Path(tmp), args.repeats, args.base)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
