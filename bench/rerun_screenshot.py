"""A screenshot of a raw episode file opened in Rerun, for the README.

Run: `.venv/bin/python bench/rerun_screenshot.py [EPISODE.mcap] [-o docs/rerun.png]`.

The episode goes through `rerun-importer-rolldeck` into Rerun's own web viewer (the rerun
CLI's `--web-viewer`, WebGL), drawn by headless Chromium (software GL); the native viewer
cannot get a render context on this CPU-only machine (`rerun --headless` panics).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("episode", nargs="?", type=Path,
                   default=ROOT / "recordings" / "pour_perception" / "episode_0000.mcap")  # fmt: skip
    p.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "rerun.png")
    p.add_argument("--wait", type=float, default=45.0, help="seconds to let the viewer draw")
    args = p.parse_args()
    from playwright.sync_api import sync_playwright

    env = {**os.environ, "RERUN_ANALYTICS": "off", "BROWSER": "true"}
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "episode.rrd"
        with rrd.open("wb") as f:
            subprocess.run([str(BIN / "rerun-importer-rolldeck"), str(args.episode)], stdout=f,
                           check=True, env=env)  # fmt: skip
        log = Path(tmp) / "rerun.log"
        with log.open("w") as f:
            server = subprocess.Popen(
                [str(BIN / "rerun"), "--web-viewer", "--web-viewer-port", "9190", "--port", "0",
                 "--renderer", "webgl", str(rrd)],
                stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            )  # fmt: skip
        try:
            url = None
            for _ in range(100):
                text = re.sub(r"\x1b\[[0-9;]*m", "", log.read_text())
                found = re.search(r"connect at (http://127\.0\.0\.1:9190\S+)", text)
                if found:
                    url = found.group(1)
                    break
                time.sleep(0.2)
            if url is None:
                print("rerun_screenshot: the web viewer did not start", file=sys.stderr)
                return 1
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                             args=["--use-gl=angle", "--use-angle=swiftshader",
                                                   "--enable-unsafe-swiftshader"])  # fmt: skip
                page = browser.new_page(viewport={"width": 1400, "height": 820})
                page.goto(url, timeout=60_000)
                time.sleep(args.wait)
                page.screenshot(path=str(args.output))
                browser.close()
        finally:
            os.killpg(server.pid, signal.SIGKILL)
    print(f"rerun_screenshot: {args.episode} -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
