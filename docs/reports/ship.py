"""Copies a full run's self-contained report here, with a banner saying its recordings stay behind.

    .venv/bin/python docs/reports/ship.py runs/full/bc-pour docs/reports/bc-pour.html
    .venv/bin/python docs/reports/ship.py runs/ph_medium docs/reports/bc-pour-hard-medium.html ph_medium.json

With a config file (the run's `--config`), the banner says the run is not the full preset
and quotes the config in its regenerate command.

The report's episode links open a local viewer serving the run's folders (`rolldeck view
EXP_DIR/eval`); they work only where the run itself exists.
"""

from __future__ import annotations

import html
import json
import sys
from pathlib import Path


def main(exp_dir: str, out: str, config: str | None = None) -> int:
    exp = Path(exp_dir)
    text = (exp / "report.html").read_text(encoding="utf-8")
    manifest = json.loads((exp / "experiment.json").read_text(encoding="utf-8"))
    minutes = sum(s["seconds"] for s in manifest.get("stages", {}).values()) / 60
    size = sum(p.stat().st_size for p in exp.rglob("*.mcap")) / 1e9
    what, regenerate = "a full", ""
    if config is not None:
        overrides = json.dumps(json.loads(Path(config).read_text(encoding="utf-8")))
        what, regenerate = "a reduced (not the full preset)", f" --config CFG.json, CFG.json = {overrides}"
    banner = (
        "<p style='background:#fff4d6;border:1px solid #e0c060;padding:8px;font-size:13px'>"
        f"The report of {what} <code>{html.escape(manifest['experiment'])}</code> run (code "
        f"{html.escape(str(manifest.get('code_version')))}, {minutes:.0f} min on 2 shared cores), shipped "
        f"without its recordings ({size:.1f} GB of MCAP). Episode links open a viewer serving the run's "
        f"folders (<code>rolldeck view EXP_DIR/...</code>) and work only where they exist; to regenerate it: "
        f"<code>rolldeck experiment {html.escape(manifest['experiment'])} --out EXP_DIR{html.escape(regenerate)}</code>.</p>"
    )
    if "<body>" not in text:
        raise SystemExit(f"{exp / 'report.html'}: no <body> to put the banner in")
    Path(out).write_text(text.replace("<body>", "<body>" + banner, 1), encoding="utf-8")
    print(f"{out}: {Path(out).stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        raise SystemExit("usage: ship.py EXP_DIR OUT.html [CONFIG.json]")
    raise SystemExit(main(*sys.argv[1:]))
