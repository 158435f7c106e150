"""The episode filter as browsers use it: a refused filter is explained to its typist only,
and a slow SQL filter neither blocks viser's threads nor Ctrl-C."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
from conftest import POUR, REPO_ROOT, until
from viser_wire import CAMERA, connect, gui_uuid, receive, send, set_value

from viewer.app import ViewerApp
from viewer.table import REFUSED

SLOW_FILTER = "reward > 0 and length(list_distinct(list_transform(range(3000000), lambda x: hash(x + seed)))) > 0"
"""A filter DuckDB spends seconds on per episode, with no subquery (`analysis.where` refuses
those); its time limit stops it only once the list being built is done, seconds later still."""


@pytest.fixture()
def app() -> Iterator[ViewerApp]:
    with ViewerApp([POUR], port=0) as viewer:
        yield viewer


def test_a_refused_filter_is_explained_to_its_typist_only(app: ViewerApp) -> None:
    url = f"ws://127.0.0.1:{app.port}/?token={app.access.token}"
    with connect(url) as typist, connect(url) as other:
        send(typist, CAMERA)
        send(other, CAMERA)
        backlog = receive(typist, 3.0)
        receive(other, 0.5)
        assert until(lambda: len(app.server.get_clients()) == 2)
        set_value(typist, gui_uuid(backlog, "GuiTextMessage", "filter"), "rewrd > 1 and '<b>x</b>' = ''")
        assert until(lambda: REFUSED in app.controls.table.content)
        to_typist, to_other = receive(typist, 2.0), receive(other, 2.0)
    notes = [m["props"] for m in to_typist if m["type"] == "NotificationShowMessage"]
    assert len(notes) == 1 and notes[0]["title"] == "filter refused", to_typist
    assert "rewrd" in notes[0]["body"] and "Binder Error" in notes[0]["body"]
    assert "Binder Error" not in repr(to_other) and "NotificationShowMessage" not in repr(to_other)
    assert "Binder Error" not in app.controls.table.content  # the shared table says only that it was refused
    assert "(no episode matches)" in app.controls.table.content


def test_a_slow_filter_runs_off_the_callers_thread_and_a_newer_one_wins(app: ViewerApp) -> None:
    app.controls.filter_text.value = SLOW_FILTER
    t0 = time.monotonic()
    app.refresh_table()
    assert time.monotonic() - t0 < 0.5  # queued, not run on the caller's (viser's) thread
    app.controls.filter_text.value = "seed = 1"
    app.refresh_table()
    app.controls.filter_text.value = "episode_0000"
    app.refresh_table()  # plain words: drawn at once; what the SQL ones find is never drawn
    assert "pour/episode\\_0000" in app.controls.table.content and "episode\\_0001" not in app.controls.table.content
    assert app.table.busy  # the slow one still runs
    assert until(lambda: not app.table.busy, 60)  # waited for: a query must not outlive pytest
    assert "episode\\_0001" not in app.controls.table.content


def test_ctrl_c_stops_the_viewer_while_a_slow_filter_runs() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "pipelines.cli", "view", str(POUR), "--port", "0", "--no-token"],
                            cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})  # fmt: skip
    try:
        assert proc.stdout is not None
        line = ""
        deadline = time.monotonic() + 120
        while "serving" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        found = re.search(r"http://127\.0\.0\.1:(\d+)/\s", line)
        assert found is not None, line
        with connect(f"ws://127.0.0.1:{found.group(1)}/") as ws:
            send(ws, CAMERA)
            set_value(ws, gui_uuid(receive(ws, 3.0), "GuiTextMessage", "filter"), SLOW_FILTER)
            time.sleep(1.5)  # the query is running now (it takes several seconds)
            proc.send_signal(signal.SIGINT)
            t0 = time.monotonic()
            code = proc.wait(timeout=60)
            took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = proc.stderr.read() if proc.stderr else ""
    assert code == 0 and "stopped" in err, err[-2000:]
    assert took < 4.0, f"Ctrl-C took {took:.1f} s to stop the viewer (waited for the query?)"


def test_the_slow_filter_is_still_running_when_ctrl_c_is_sent() -> None:
    """What the Ctrl-C test relies on: the filter takes longer than the 1.5 s it waits."""
    from viewer.catalog import Catalog

    t0 = time.monotonic()
    Catalog([POUR]).filtered(filter_text=SLOW_FILTER)
    assert time.monotonic() - t0 > 2.0
