"""`record --rerun connect|spawn`: an episode streamed live arrives whole at a real Rerun.

The receiving end is the rerun CLI's headless form, `rerun --save FILE --port P`: a gRPC
server that writes what it receives, no window. For `spawn`, the SDK starts `rerun` from
PATH; a two-line shim first on PATH adds `--save` to the arguments the SDK passes, so the
spawned process is the same real CLI. The server keeps listening after a client leaves, so
the test stops it (SIGINT) once the recording returned; the file then lacks the footer
`rrd verify` wants, and is read with `rrd print` instead.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from analysis.replay import open_episode, open_run

BIN = Path(sys.executable).parent
RERUN = str(BIN / "rerun")
CHEAP = ["--task", "push", "--objects", "1", "--resolution", "32", "--camera", "top",
         "--seconds", "1.0"]  # fmt: skip
ENV = {**os.environ, "RERUN_ANALYTICS": "off"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_listening(port: int, server: subprocess.Popen[bytes], timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert server.poll() is None, "the rerun server exited"
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on {port}")


def _record(out: Path, *args: str, env: dict[str, str]) -> None:
    # stdout/stderr to files, not pipes: a spawned viewer inherits them and outlives us
    log = out.parent / "record.log"
    with log.open("wb") as f:
        proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", *CHEAP,
                               "--out", str(out), *args], stdout=f, stderr=f, timeout=300,
                              env=env, check=False)  # fmt: skip
    assert proc.returncode == 0, log.read_text()[-2000:]


def _stop(server: subprocess.Popen[bytes]) -> None:
    if server.poll() is None:
        os.killpg(server.pid, signal.SIGINT)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)


def _arrived(rrd: Path, run: Path) -> None:
    """The saved stream holds the recorded episode: every step's reward and poses, images."""
    text = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True,
                          timeout=120, env=ENV).stdout  # fmt: skip
    with open_episode(open_run(run).episode_paths[0]) as ep:
        steps = ep.num_steps

    def rows(entity: str) -> int:
        lines = [ln for ln in text.splitlines() if f" - {entity} - data columns" in ln]
        return sum(int(ln.split(" with ")[1].split(" rows")[0]) for ln in lines)

    assert rows("/reward") == steps > 0
    assert rows("/world/bodies/panda0_link7") == steps
    assert rows("/world/cameras/top/rgb") >= steps  # the image rows, plus the static format
    assert "/world/bodies/panda0_link7/mesh_0 - data columns: [Mesh3D:" in text
    assert "/viewport - data columns: [ViewportBlueprint:" in text


def test_record_streams_an_episode_to_a_running_rerun_server(tmp_path: Path) -> None:
    port, rrd = _free_port(), tmp_path / "live.rrd"
    with (tmp_path / "server.log").open("wb") as log:
        server = subprocess.Popen([RERUN, "--save", str(rrd), "--port", str(port)], stdout=log,
                                  stderr=log, env=ENV, start_new_session=True)  # fmt: skip
    try:
        _wait_listening(port, server)
        _record(tmp_path / "run", "--rerun", "connect", "--rerun-target",
                f"rerun+http://127.0.0.1:{port}/proxy", env=ENV)  # fmt: skip
    finally:
        _stop(server)
    _arrived(rrd, tmp_path / "run")


def test_record_spawns_rerun_and_streams_to_it(tmp_path: Path) -> None:
    shim_dir, rrd = tmp_path / "bin", tmp_path / "spawned.rrd"
    shim_dir.mkdir()
    shim = shim_dir / "rerun"
    shim.write_text(f'#!/bin/sh\nexec "{RERUN}" "$@" --save "{rrd}"\n')
    shim.chmod(0o755)
    env = {**ENV, "PATH": f"{shim_dir}{os.pathsep}{ENV.get('PATH', '')}"}
    try:
        _record(tmp_path / "run", "--rerun", "spawn", env=env)
        time.sleep(1.0)  # let it write what it received
    finally:  # the SDK started the viewer detached: find it by the file it saves to
        pids = _saving_to(rrd)
        for pid in pids:
            os.kill(pid, signal.SIGINT)
        deadline = time.monotonic() + 30
        while _saving_to(rrd) and time.monotonic() < deadline:
            time.sleep(0.2)
        for pid in _saving_to(rrd):  # never leave a viewer holding the port for the next run
            os.kill(pid, signal.SIGKILL)
    assert pids, "no spawned rerun process"
    _arrived(rrd, tmp_path / "run")


def _saving_to(rrd: Path) -> list[int]:
    found = subprocess.run(["pgrep", "-f", "--", f"--save {rrd}"], capture_output=True, text=True)
    return [int(p) for p in found.stdout.split()]
