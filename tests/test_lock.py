"""The environment running the tests is the one `requirements.lock` describes.

`make` installs exactly the locked versions; this checks every locked distribution is
installed at its locked version, so a fresh clone's green run is the lock's green run.
"""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            name, sep, version = line.partition("==")
            assert sep, f"requirements.lock: {line!r} is not pinned with =="
            pins[_norm(name)] = version
    return pins


def test_every_locked_distribution_is_installed_at_its_locked_version() -> None:
    installed = {_norm(d.metadata["Name"]): d.version for d in metadata.distributions()}
    locked = _locked()
    assert {"mujoco", "numpy", "torch", "protobuf", "mcap", "rerun-sdk", "viser"} <= set(locked)
    wrong = {n: (v, installed.get(n, "absent")) for n, v in locked.items() if installed.get(n) != v}
    assert not wrong, f"locked -> installed: {wrong}"


def test_every_direct_dependency_is_locked() -> None:
    requires = metadata.requires("rolldeck") or []
    names = {_norm(re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0]) for r in requires}
    assert names - set(_locked()) == set()
