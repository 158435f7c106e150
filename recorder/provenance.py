"""What produced a recording: the versions of Python, the key packages and rolldeck's code.

Written into every run manifest (`run.json` `provenance`) and every episode
(`rolldeck.provenance` metadata). Package versions are read from the installed
distributions' metadata, so the recorder imports none of them.
"""

from __future__ import annotations

import functools
import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata as importlib_metadata
from pathlib import Path

PACKAGES: tuple[str, ...] = ("mujoco", "numpy", "torch", "protobuf", "mcap")
"""Distributions whose versions a recording names (the ones that change recorded bits)."""
COMPARED: tuple[str, ...] = ("python", *PACKAGES)
"""Keys two provenances must agree on for an exact comparison (code and platform excluded:
the code is what a regression check is about, and the platform string names the kernel)."""
SIMULATED: tuple[str, ...] = (*COMPARED, "cpu")
"""Keys two provenances must agree on for a bit-exact re-simulation: also the CPU. MuJoCo on
another CPU (same versions) drifts by floating-point rounding that contacts amplify:
measured 2026-12-21 on an AMD EPYC against fixtures recorded on the earlier machines,
3.0e-5 rad and a sphere event a step off (pour), 3.9e-3 rad (push, 3 objects)."""


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Returns `git describe --always --dirty` of the source tree, else the package version."""
    repo = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=repo,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return importlib_metadata.version("rolldeck")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def _version(dist: str) -> str:
    try:
        return importlib_metadata.version(dist)
    except importlib_metadata.PackageNotFoundError:
        return "absent"


def _cpu() -> str:
    """The CPU's vendor and model name (from /proc/cpuinfo; `platform.machine()` elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return platform.machine() or "unknown"
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    name = " ".join(v for v in (fields.get("vendor_id"), fields.get("model name")) if v)
    return name or platform.machine() or "unknown"


@functools.lru_cache(maxsize=1)
def _provenance() -> tuple[tuple[str, str], ...]:
    # computed once per process: every episode writer asks, and versions do not change
    return (
        ("python", platform.python_version()),
        *((dist, _version(dist)) for dist in PACKAGES),
        ("rolldeck", code_version()),
        ("platform", platform.platform()),
        ("cpu", _cpu()),
    )


def provenance() -> dict[str, str]:
    """This process's provenance: `python`, one key per `PACKAGES`, `rolldeck`, `platform`, `cpu`."""
    return dict(_provenance())


def differences(recorded: Mapping[str, str] | None, current: Mapping[str, str], *,
                keys: tuple[str, ...] = COMPARED) -> list[str]:
    """The `keys` (default `COMPARED`) on which two provenances differ, as "mujoco 4.0.1 -> 4.1.0".

    A recording without provenance (written before schema 2) differs in everything:
    every key reads "unknown -> <current>".
    """
    recorded = recorded or {}
    return [
        f"{key} {recorded.get(key, 'unknown')} -> {current.get(key, 'unknown')}"
        for key in keys
        if recorded.get(key, "unknown") != current.get(key, "unknown")
    ]
