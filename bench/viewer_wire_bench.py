"""Viewer wire: websocket bytes the browser receives per step while scrubbing, per image mode.

Run: `.venv/bin/python bench/viewer_wire_bench.py [--run RUN_DIR] [--steps 60]`.

With headless Chromium connected, every byte the viewer's websocket sends (counted at
`websockets`' `ServerConnection.send`, viser's one send path, so after its zstd framing) is
summed while the server steps through `--steps` consecutive steps, after the page
settled; the figure is bytes per step, beside the size of the recorded RGB images of those steps (the
floor: what the episode itself holds for the cameras shown).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.replay import open_episode  # noqa: E402
from viewer import browser  # noqa: E402
from viewer.app import ViewerApp  # noqa: E402

SENT: list[int] = []


def _count_sends() -> None:
    from websockets.asyncio.server import ServerConnection

    original = ServerConnection.send

    async def send(self, message, *args, **kwargs):  # type: ignore[no-untyped-def]
        SENT.append(len(message))
        return await original(self, message, *args, **kwargs)

    ServerConnection.send = send  # type: ignore[method-assign]


def recorded_bytes(path: Path, steps: range) -> float:
    """Mean bytes per step of the recorded RGB images of every camera."""
    with open_episode(path) as ep:
        total = 0
        for cam in ep.info.cameras:
            for step in steps:
                total += len(ep.encoded_rgb(cam.name, step=step)[1])
        return total / len(steps)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, default=ROOT / "recordings" / "push_3obj")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--interval", type=float, default=0.05, help="seconds between steps (0.05: scrubbing at 20 steps/s)")
    args = p.parse_args()
    if not browser.available():
        print("viewer_wire_bench: needs playwright and /usr/bin/chromium")
        return 1
    episode = sorted(args.run.glob("*.mcap"))[0]
    steps = range(10, 10 + args.steps)
    floor = recorded_bytes(episode, steps)
    _count_sends()
    received = SENT
    with ViewerApp([args.run], port=0) as app, browser.chromium_page() as page:
        page.goto(app.url)
        browser.wait_for_scene(page)
        time.sleep(2.0)
        for mode in ("rgb", "segmentation", "depth"):
            app.set_mode(mode)
            app.set_step(steps[0] - 1)
            time.sleep(1.0)
            received.clear()
            per_step = []
            for step in steps:
                before = sum(received)
                app.set_step(step)
                time.sleep(args.interval)
                per_step.append(sum(received) - before)
            time.sleep(0.5)
            total = sum(received) / len(steps)
            print(f"  {mode:<13} {total / 1e3:7.1f} KB/step (median {statistics.median(per_step) / 1e3:6.1f}), "
                  f"recorded RGB {floor / 1e3:5.1f} KB/step -> {total / floor:5.2f}x")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
