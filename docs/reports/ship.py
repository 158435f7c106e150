"""Copies a full run's self-contained report here, with a banner saying its recordings stay behind.

    .venv/bin/python docs/reports/ship.py runs/full/bc-pour docs/reports/bc-pour.html
    .venv/bin/python docs/reports/ship.py runs/ph_medium docs/reports/bc-pour-hard-medium.html ph_medium.json

With a config file (the run's `--config`), the banner says the run is not the full preset
and quotes the config in its regenerate command.

The report's episode links open a local viewer serving the run's folders (`rolldeck view
EXP_DIR/eval`); they work only where the run itself exists.

Only reports from committed code are shipped: one whose code version (`experiment.json`, and
a `rolldeck report`'s metrics.json: the report's and its runs') is uncommitted (`-dirty`)
or unknown is refused with one line and exit 1, and nothing is written.
"""

from __future__ import annotations

import html
import json
import sys
from pathlib import Path
from typing import Any

from analysis.code_versions import code_warnings, version_state
from analysis.stats.identity import printable


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise SystemExit(f"ship.py: {path}: unreadable ({err})") from None
    if not isinstance(doc, dict):
        raise SystemExit(f"ship.py: {path}: not a JSON object")
    return doc


def code_problems(exp: Path) -> list[str]:
    """Why the report in `exp` is not from committed code (empty: it is).

    Reads the experiment's `experiment.json` code version and, for a `rolldeck report`
    folder, metrics.json's `code` section; a folder with neither is of unknown code.
    """
    problems: list[str] = []
    sources = 0
    if (exp / "experiment.json").is_file():
        sources += 1
        version = _read_json(exp / "experiment.json").get("code_version")
        state = version_state(version)
        if state != "committed":
            problems.append(f"experiment.json: made from {state} code ({printable(str(version))})")
    if (exp / "metrics.json").is_file():
        sources += 1
        problems += [f"metrics.json: {line}" for line in code_warnings(_read_json(exp / "metrics.json").get("code"))]
    if not sources:
        problems.append("no experiment.json or metrics.json names its code version (unknown)")
    return problems


def main(exp_dir: str, out: str, config: str | None = None) -> int:
    exp = Path(exp_dir)
    problems = code_problems(exp)
    if problems:
        raise SystemExit(f"ship.py: refusing to ship {exp / 'report.html'}, not from committed code: "
                         f"{'; '.join(problems)}; commit, then regenerate the report")  # fmt: skip
    if not (exp / "experiment.json").is_file():
        raise SystemExit(f"ship.py: {exp}: no experiment.json (ship.py ships an experiment's report)")
    if not (exp / "report.html").is_file():
        raise SystemExit(f"ship.py: {exp}: no report.html to ship")
    text = (exp / "report.html").read_text(encoding="utf-8")
    manifest = _read_json(exp / "experiment.json")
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
