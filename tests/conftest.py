"""Shared pytest setup: headless rendering, no analytics, a private cache, one thread per
parallel worker, the repo root."""

import os
import pathlib
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "off")
os.environ["ROLLDECK_CACHE"] = tempfile.mkdtemp(prefix="rolldeck-test-cache-")  # not the user's ~/.cache
if os.environ.get("PYTEST_XDIST_WORKER"):  # one of `make test`'s workers, a core each: no oversubscription
    os.environ.setdefault("OMP_NUM_THREADS", os.environ.get("ROLLDECK_TEST_THREADS", "1"))

import pytest  # noqa: E402

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDINGS = REPO_ROOT / "recordings"


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def recordings_dir() -> pathlib.Path:
    return RECORDINGS
