"""Viewer benchmark: per-step server update, `rolldeck view` to first rendered frame, rrd export.

Run: `.venv/bin/python bench/viewer_bench.py [--run RUN_DIR] [--screenshot docs/viewer.png]`.
Without --run it records a 1,000-step pour episode at 96 px into runs/bench/pour1000
(~1-2 min, once). Figures:

* step update: server-side time of `ViewerApp.set_step` (body poses, frustum images, camera
  panels, plot cursors, all queued to the websocket), random steps, per image mode, alone
  and with a second episode side by side; slot overlays on a copy with synthetic slots;
* first frame: wall time from starting `rolldeck view` (a subprocess) to the 3D canvas
  being drawn in headless Chromium (needs /usr/bin/chromium and playwright);
* export: `rolldeck export-rrd` of the episode, and `rerun rrd verify` on the result.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "viewer"))
os.environ.setdefault("RERUN_ANALYTICS", "off")

from viewer import browser  # noqa: E402
from viewer.app import ViewerApp  # noqa: E402

DEFAULT_RUN = ROOT / "runs" / "bench" / "pour1000"


def _ensure_run(run: Path) -> Path:
    if run.exists() and list(run.glob("*.mcap")):
        return run
    print(f"recording a 1,000-step pour episode (96 px) into {run} ...", flush=True)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pipelines.cli",
            "record",
            "--task",
            "pour",
            "--episodes",
            "1",
            "--seconds",
            "100",
            "--resolution",
            "96",
            "--out",
            str(run),
        ],
        check=True,
        cwd=ROOT,
    )
    return run


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _step_times(app: ViewerApp, n: int, seed: int = 0) -> list[float]:
    rng = np.random.default_rng(seed)
    assert app.a is not None
    out = []
    for s in rng.integers(0, app.a.num_steps, n):
        t0 = time.perf_counter()
        app.set_step(int(s))
        out.append(time.perf_counter() - t0)
    return out


def _fmt(ts: list[float]) -> str:
    return (
        f"median {statistics.median(ts) * 1e3:6.2f} ms   p95 {np.percentile(ts, 95) * 1e3:6.2f} ms"
    )


def bench_steps(run: Path, n: int) -> None:
    from perception_copy import write_perception_copy

    ep_path = sorted(run.glob("*.mcap"))[0]
    with tempfile.TemporaryDirectory(prefix="rolldeck-bench-") as tmp:
        perc = Path(tmp) / "with_slots"
        perc.mkdir()
        write_perception_copy(ep_path, perc / "episode_0000.mcap")
        with ViewerApp([run], port=0) as app:
            assert app.a is not None
            cam = app.a.ep.info.cameras[0]
            print(
                f"episode {ep_path.name}: {app.a.num_steps} steps, "
                f"{len(app.a.ep.info.cameras)} cameras at {cam.width} px"
            )
            for mode in ("rgb", "segmentation", "depth"):
                app.set_mode(mode)
                print(f"  step update, {mode:<13} {_fmt(_step_times(app, n))}")
            app.set_mode("rgb")
            app.compare(app.catalog.entries[0].key)
            print(f"  step update, side by side {_fmt(_step_times(app, n))}")
        with ViewerApp([perc], port=0) as app:
            app.set_mode("slots")
            print(f"  step update, slots+labels {_fmt(_step_times(app, n))}  (synthetic slots)")


def bench_first_frame(run: Path, repeats: int) -> None:
    if not browser.available():
        print("  first frame: skipped (needs playwright and /usr/bin/chromium)")
        return
    ready, drawn = [], []
    for _ in range(repeats):
        port = _free_port()
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "pipelines.cli", "view", str(run), "--port", str(port), "--no-token"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                if "serving" in line:
                    break
            ready.append(time.perf_counter() - t0)
            with browser.chromium_page() as page:
                page.goto(f"http://127.0.0.1:{port}/")
                pixels = browser.wait_for_scene(page)
                if not browser.canvas_is_drawn(pixels):
                    raise SystemExit("viewer_bench: the canvas never showed the scene")
                drawn.append(time.perf_counter() - t0)
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    print(f"  `rolldeck view` -> serving        median {statistics.median(ready):6.2f} s")
    print(
        f"  `rolldeck view` -> first frame    median {statistics.median(drawn):6.2f} s "
        f"(headless Chromium, SwiftShader WebGL, browser start included)"
    )


def bench_export(run: Path) -> None:
    ep_path = sorted(run.glob("*.mcap"))[0]
    with tempfile.TemporaryDirectory(prefix="rolldeck-bench-") as tmp:
        out = Path(tmp) / "ep.rrd"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "pipelines.cli", "export-rrd", str(ep_path), "-o", str(out)],
            check=True,
            cwd=ROOT,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
        rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        ok = subprocess.run([rerun, "rrd", "verify", str(out)], capture_output=True).returncode == 0
        print(
            f"  export-rrd (CLI, process start included) {wall:6.2f} s, "
            f"{out.stat().st_size / 1e6:.1f} MB, rrd verify {'ok' if ok else 'FAILED'}"
        )


def screenshot(run: Path, path: Path, step: int) -> None:
    """Saves a browser screenshot of the viewer on `run` at `step` (the README's image)."""
    with (
        ViewerApp([run], port=0, step=step) as app,
        browser.chromium_page(width=1600, height=1000) as page,
    ):
        page.goto(app.url)
        browser.wait_for_scene(page)
        time.sleep(2.0)
        close = page.locator(".mantine-Notification-root button")  # software-WebGL notice
        if close.count():
            close.first.click()
        time.sleep(0.5)
        path.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(path))
    print(f"screenshot -> {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=DEFAULT_RUN, help="run with a long episode")
    parser.add_argument("--steps", type=int, default=300, help="random steps per figure")
    parser.add_argument("--repeats", type=int, default=3, help="first-frame repeats")
    parser.add_argument("--screenshot", type=Path, help="also save a viewer screenshot here")
    parser.add_argument("--screenshot-step", type=int, default=450)
    args = parser.parse_args()
    run = _ensure_run(args.run)
    print("viewer_bench (server-side times; the browser renders asynchronously)")
    bench_steps(run, args.steps)
    bench_first_frame(run, args.repeats)
    bench_export(run)
    if args.screenshot is not None:
        screenshot(run, args.screenshot, args.screenshot_step)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
