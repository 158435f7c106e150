"""The README's slot-variants picture: one test episode in `rolldeck view`, its close camera
with the slots overlay, for the spatial, temporal and OAcE sets side by side.

    python docs/slot_variants_screenshot.py RUN_DIR [--episode N] [--step S] [--out docs/viewer-slot-variants.png]

RUN_DIR: an affordances experiment's `runs/video_test_view` (the test episodes as
`record --encoder solv` records them). Drives the real viewer in headless Chromium.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

from PIL import Image

from viewer import browser
from viewer.app import ViewerApp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episode", default=None, help="episode selector as `rolldeck view --episode` takes it")
    parser.add_argument("--step", type=int, default=32)
    parser.add_argument("--out", type=Path, default=Path("docs/viewer-slot-variants.png"))
    args = parser.parse_args()
    shots = []
    with ViewerApp([args.run], port=0, episode=args.episode) as app, \
            browser.chromium_page(width=1500, height=950) as page:
        page.goto(app.url)
        browser.wait_for_scene(page)
        app.set_step(args.step)
        app.set_mode("slots")
        for variant in ("spatial", "temporal", "oace"):
            app.a.set_slot_variant(variant)  # type: ignore[union-attr]
            time.sleep(2.0)
            img = page.locator("img").filter(has_not=page.locator("xpath=..//canvas"))
            best = max((img.nth(k) for k in range(img.count()) if img.nth(k).is_visible()),
                       key=lambda e: (e.bounding_box() or {"width": 0})["width"])
            shots.append(Image.open(io.BytesIO(best.screenshot())).convert("RGB"))
    w, h = sum(s.width for s in shots), max(s.height for s in shots)
    out = Image.new("RGB", (w + 8 * (len(shots) - 1), h), "white")
    x = 0
    for s in shots:
        out.paste(s, (x, 0))
        x += s.width + 8
    out.save(args.out)
    print(f"{args.out}: {out.width} x {out.height}")


if __name__ == "__main__":
    main()
