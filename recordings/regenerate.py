"""Regenerates the committed MCAP fixtures deterministically.

    python recordings/regenerate.py            # writes recordings/<name>/ (refuses to overwrite)
    python recordings/regenerate.py --force    # replaces the current fixtures' folders
    python recordings/regenerate.py --force --only push_1obj   # one fixture (repeatable)

Fixtures are small (48 px, both cameras) real expert episodes of each task, written by the
current code. `expected.json` records what replaying each must give. Old fixtures that
a format change must keep reading live in `recordings/legacy/` and are never regenerated.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from pipelines import cli  # noqa: E402

FIXTURES: dict[str, list[str]] = {
    "pour": [
        "--task",
        "pour",
        "--episodes",
        "2",
        "--seed",
        "0",
        "--resolution",
        "48",
        "--image-format",
        "png",
    ],
    "push_1obj": [
        "--task",
        "push",
        "--objects",
        "1",
        "--episodes",
        "1",
        "--seed",
        "3",
        "--resolution",
        "48",
        "--image-format",
        "jpeg",
    ],
    "pour_perception": ["--task", "pour", "--episodes", "1", "--seed", "7", "--resolution", "64",
                        "--camera", "close", "--camera", "top", "--seconds", "6",
                        "--encoder", "slots", "--encoder", "vae"],
    "push_3obj": [
        "--task",
        "push",
        "--objects",
        "3",
        "--episodes",
        "1",
        "--seed",
        "5",
        "--resolution",
        "48",
        "--image-format",
        "jpeg",
    ],
    "act": ["--task", "act", "--episodes", "2", "--seed", "6", "--resolution", "64",
            "--camera", "close", "--image-format", "png"],
    "push_policy": ["--task", "push", "--objects", "1", "--episodes", "12", "--seed", "20",
                    "--resolution", "32", "--camera", "top", "--seconds", "4",
                    "--image-format", "jpeg"],
}
"""Fixture folder -> `rolldeck record` flags. `push_policy` is a policy fixture: 12 paired
scene seeds, enough for compare's verdicts (fewer than 10 pairs is UNDERPOWERED)."""

POLICY_REFERENCES = {
    "push_policy": {"format": "rolldeck.policy_reference", "version": 1,
                    "reference": "reference_metrics.json", "fail_on": "regressed"},
}
"""Policy fixtures' `policy_reference.json` (`analysis.regress_policy`); `make fixtures`
rewrites their reference from the new recordings (`regress --update`)."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="replace existing fixture folders")
    parser.add_argument("--only", action="append", choices=sorted(FIXTURES), default=None,
                        help="regenerate this fixture only (repeatable); the others' expected entries are kept")
    args = parser.parse_args()
    expected: dict[str, dict] = {}
    names = args.only or list(FIXTURES)
    if args.only:
        old = json.loads((HERE / "expected.json").read_text())
        expected = {k: v for k, v in old.items() if k.split("/", 1)[0] not in names}
    for name, flags in FIXTURES.items():
        if name not in names:
            continue
        out = HERE / name
        if out.exists():
            if not args.force:
                print(f"{out} exists; pass --force to regenerate it", file=sys.stderr)
                return 1
            shutil.rmtree(out)
        code = cli.main(["record", *flags, "--out", str(out)])
        if code != 0:
            return code
        if name in POLICY_REFERENCES:
            (out / "policy_reference.json").write_text(json.dumps(POLICY_REFERENCES[name]) + "\n")
        manifest = json.loads((out / "run.json").read_text())
        for entry in manifest["episodes"]:
            expected[f"{name}/{entry['file']}"] = {
                "seed": entry["seed"],
                "success": entry["success"],
                "reward": entry["reward"],
                "length": entry["length"],
            }
        expected_flags = {"flags": flags}
        expected[f"{name}/"] = expected_flags
    (HERE / "expected.json").write_text(json.dumps(expected, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
