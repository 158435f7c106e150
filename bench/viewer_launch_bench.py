"""Viewer launch: `rolldeck view` to the first drawn frame, against a one-box viser app.

    python bench/viewer_launch_bench.py [--run recordings/push_3obj] [--repeats 3]

Both are started as fresh processes, interleaved; each time is taken from the process
start to (a) the server saying it serves and (b) the 3D canvas showing something (not one
flat colour) in a fresh headless Chromium. The one-box app runs with viser's defaults and,
as a second baseline, without the environment map (rolldeck turns it off: filtering it
costs ~9 s in software WebGL) (SwiftShader WebGL, browser start included),
polled the same way for both. Needs /usr/bin/chromium and playwright.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("RERUN_ANALYTICS", "off")
os.environ.setdefault("MUJOCO_GL", "egl")

from viewer import browser  # noqa: E402

ONE_BOX = (
    "import sys, time, viser\n"
    "server = viser.ViserServer(host='127.0.0.1', port=int(sys.argv[1]))\n"
    "server.scene.add_box('/box', color=(200, 40, 40), dimensions=(0.4, 0.4, 0.4))\n"
    "if len(sys.argv) > 2: server.scene.configure_environment_map(None)\n"
    "print('serving', flush=True)\n"
    "while True: time.sleep(1)\n"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _launch(argv: list[str], port: int) -> tuple[float, float, float]:
    """(serving, connected, drawn) seconds after the process start."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "serving" in line:
                break
        else:
            raise SystemExit(f"viewer_launch_bench: {argv[:4]} exited before serving")
        serving = time.perf_counter() - t0
        with browser.chromium_page() as page:
            page.goto(f"http://127.0.0.1:{port}/")
            page.locator("canvas").first.wait_for(timeout=60_000)
            connected = time.perf_counter() - t0
            deadline = time.monotonic() + 60
            while not browser.canvas_is_drawn(browser.canvas_pixels(page)):
                if time.monotonic() > deadline:
                    raise SystemExit("viewer_launch_bench: the canvas never showed the scene")
                time.sleep(0.1)
            drawn = time.perf_counter() - t0
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return serving, connected, drawn


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=ROOT / "recordings" / "push_3obj")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if not browser.available():
        print("viewer_launch_bench: needs playwright and /usr/bin/chromium")
        return 1
    rows: dict[str, list[tuple[float, float, float]]] = {"one-box viser app": [], "one-box, no env. map": [],
                                                         "rolldeck view": []}
    for _ in range(args.repeats):
        port = _free_port()
        rows["one-box viser app"].append(_launch([sys.executable, "-c", ONE_BOX, str(port)], port))
        port = _free_port()
        rows["one-box, no env. map"].append(_launch([sys.executable, "-c", ONE_BOX, str(port), "noenv"], port))
        port = _free_port()
        rows["rolldeck view"].append(_launch([sys.executable, "-m", "pipelines.cli", "view", str(args.run),
                                              "--port", str(port), "--no-token"], port))
    print(f"launch -> first frame, medians of {args.repeats} (interleaved), {args.run.name}")
    med = {k: [statistics.median(x[i] for x in v) for i in range(3)] for k, v in rows.items()}
    for name, (serving, connected, drawn) in med.items():
        print(f"  {name:<20} serving {serving:6.2f} s   page up {connected:6.2f} s   first frame {drawn:6.2f} s")
    base, ours = med["one-box viser app"][2], med["rolldeck view"][2]
    print(f"  ratio (first frame): {ours / base:.2f}x the default one-box app (goal <= 1.2x); "
          f"{ours / med['one-box, no env. map'][2]:.2f}x the one without an environment map, as rolldeck's")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
