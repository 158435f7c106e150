"""Four episodes on one timeline: server-side step update and steps drawn per second in Chromium.

Run: `.venv/bin/python bench/viewer_multi_bench.py [--run RUN_DIR] [--screenshot docs/viewer4.png]`.

* step update: `ViewerApp.set_step` with 1 episode and with 4 (three ghosts over A),
  interleaved call by call on the same random steps, medians and p95, and their ratio;
* steps drawn: the server sets steps at `--rate` per second for `--seconds`; the page
  counts, on every animation frame, the distinct step texts it shows (the timeline's time
  field, updated in the same batch as the scene) and its animation frames per second.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from viewer import browser  # noqa: E402
from viewer.app import ViewerApp  # noqa: E402

COUNTER = """() => {
  window.__seen = new Set(); window.__frames = 0;
  const tick = () => {
    window.__frames++;
    for (const el of document.querySelectorAll('input')) {
      if (/ s +\\(step \\d+\\)/.test(el.value)) { window.__seen.add(el.value); break; }
    }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""


def _open(run: Path, episodes: list[str]) -> ViewerApp:
    app = ViewerApp([run], port=0, episode=episodes[0])
    for slot, key in enumerate(episodes[1:]):
        app.compare(f"{run.name}/{key}", slot=slot)
    return app


def bench_updates(run: Path, episodes: list[str], n: int) -> None:
    with _open(run, episodes[:1]) as one, _open(run, episodes) as four:
        assert one.a is not None
        rng = np.random.default_rng(0)
        t1, t4 = [], []
        for s in rng.integers(0, one.a.num_steps, n).tolist():
            for app, out in ((one, t1), (four, t4)):
                t0 = time.perf_counter()
                app.set_step(int(s))
                out.append(time.perf_counter() - t0)
        m1, m4 = statistics.median(t1), statistics.median(t4)
        print(f"  step update, 1 episode : median {m1 * 1e3:6.2f} ms  p95 {np.percentile(t1, 95) * 1e3:6.2f} ms")
        print(f"  step update, 4 episodes: median {m4 * 1e3:6.2f} ms  p95 {np.percentile(t4, 95) * 1e3:6.2f} ms"
              f"  ({m4 / m1:.2f}x; server-side ceiling {1 / m4:.0f} steps/s)")  # fmt: skip


def _scrub(app: ViewerApp, stop: float, rate: float, sent: list[int]) -> None:
    assert app.a is not None
    while time.monotonic() < stop:
        app.set_step(sent[0] % app.a.num_steps)
        sent[0] += 1
        time.sleep(1.0 / rate)


def bench_browser(run: Path, episodes: list[str], rate: float, seconds: float) -> None:
    if not browser.available():
        print("  steps drawn: skipped (needs playwright and /usr/bin/chromium)")
        return
    for count in (1, 4):
        with _open(run, episodes[:count]) as app, browser.chromium_page() as page:
            assert app.a is not None
            page.goto(app.url)
            browser.wait_for_scene(page)
            time.sleep(2.0)
            page.evaluate(COUNTER)
            sent = [0]
            worker = threading.Thread(target=_scrub, args=(app, time.monotonic() + seconds, rate, sent))
            t0 = time.monotonic()
            worker.start()
            worker.join()
            time.sleep(0.5)
            seen, frames = page.evaluate("() => [window.__seen.size, window.__frames]")
            wall = time.monotonic() - t0
            print(f"  {count} episode(s): {sent[0] / seconds:5.1f} steps/s sent, {seen / seconds:5.1f} steps/s "
                  f"drawn, {frames / wall:5.1f} animation frames/s (headless Chromium, SwiftShader)")  # fmt: skip


def screenshot(run: Path, episodes: list[str], path: Path, step: int) -> None:
    with _open(run, episodes) as app, browser.chromium_page(width=1600, height=1000) as page:
        app.set_step(step)
        page.goto(app.url)
        browser.wait_for_scene(page)
        time.sleep(3.0)
        close = page.locator(".mantine-Notification-root button")
        if close.count():
            close.first.click()
        time.sleep(0.5)
        page.screenshot(path=str(path))
    print(f"screenshot -> {path}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, default=ROOT / "recordings" / "push_policy")
    p.add_argument("--episodes", nargs=4, default=["episode_0003", "episode_0005", "episode_0011", "episode_0007"])
    p.add_argument("--steps", type=int, default=200, help="random steps per server figure")
    p.add_argument("--rate", type=float, default=30.0, help="steps per second the server sends")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--screenshot", type=Path)
    p.add_argument("--screenshot-step", type=int, default=25)
    args = p.parse_args()
    print(f"run {args.run}, episodes {', '.join(args.episodes)}")
    bench_updates(args.run, args.episodes, args.steps)
    bench_browser(args.run, args.episodes, args.rate, args.seconds)
    if args.screenshot:
        screenshot(args.run, args.episodes, args.screenshot, args.screenshot_step)
    return 0


if __name__ == "__main__":
    sys.exit(main())
