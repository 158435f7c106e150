"""`analysis.where` queries run in a warm worker process with hard limits (`analysis.sql_process`)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import psutil
import pyarrow as pa
import pytest
from conftest import REPO_ROOT

from analysis import sql_process, sql_worker, where
from analysis.where import FilterSyntaxError, QueryError, filter_table, query, query_rows, select

TWO = pa.table({"reward": [1.0, 2.0], "task": ["pour", "push"]})
MEMORY = r"query refused: it needed more than 1 GiB of memory$"
CPU_BOMB = "length(list_distinct(range(3000000 + reward::int))) > 0"
"""Seconds of work (some 5 s here) in one function call, which DuckDB's interrupt waits for."""


def _catalog(n: int = 1000) -> list[dict[str, object]]:
    rng = random.Random(0)
    return [{"episode": f"episode_{i:04d}", "task": rng.choice(["pour", "push", "stack"]),
             "policy": rng.choice(["bc:a", "bc:b", None]), "reward": rng.uniform(0, 100) if i % 9 else None,
             "success": rng.random() < 0.5, "seed": i} for i in range(n)]  # fmt: skip


def _gone(pid: int) -> bool:
    """Ended and reaped (a zombie is not gone)."""
    return not psutil.pid_exists(pid)


def _dead(pid: int) -> bool:
    """Ended (a zombie whose new parent has yet to reap it is dead)."""
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.fixture(autouse=True)
def no_child_left() -> Iterator[None]:
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    yield
    sql_process.shutdown()
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in before]
    assert left == [], "no worker (and no zombie) outlives the test"


def _rss() -> int:
    return psutil.Process().memory_info().rss


@pytest.mark.parametrize("condition", ["list_sum(range(100000000)) > 0", "length(repeat('x', 2000000000)) > 0"])
def test_an_expression_too_big_for_memory_is_refused_at_once(condition: str) -> None:
    select([{"reward": 1.0}], "reward > 0")  # the worker is warm
    before = _rss()
    start = time.monotonic()
    with pytest.raises(FilterSyntaxError, match=MEMORY) as err:
        filter_table(TWO, condition, timeout_s=5.0)
    assert time.monotonic() - start < 5.0 + 3.0
    assert len(str(err.value).splitlines()) == 1 and str(err.value).startswith("--where")
    assert _rss() - before < 100 << 20, "the memory was the worker's, not ours"
    assert filter_table(TWO, "reward > 1").column("task").to_pylist() == ["push"], "a fresh worker took over"


def test_sql_too_big_for_memory_is_refused() -> None:
    with pytest.raises(QueryError, match="^" + MEMORY):
        query(TWO, "SELECT list_sum(range(100000000))")
    with pytest.raises(QueryError, match="^" + MEMORY):
        query_rows(TWO, "SELECT length(repeat('x', 2000000000))")


def test_an_expression_duckdb_cannot_interrupt_is_killed_at_the_limit() -> None:
    select([{"reward": 1.0}], "reward > 0")
    pid, before = sql_process.worker_pid(), _rss()
    assert pid is not None
    start = time.monotonic()
    with pytest.raises(FilterSyntaxError, match=r"query stopped after 0\.3 s$"):
        filter_table(TWO, CPU_BOMB, timeout_s=0.3)
    took = time.monotonic() - start
    assert took < 0.3 + sql_process.GRACE_S + 1.0, took
    assert _gone(pid), "the worker was killed and reaped"
    assert _rss() - before < 100 << 20
    assert filter_table(TWO, "reward > 1").num_rows == 1
    assert sql_process.worker_pid() not in (None, pid), "replaced by a new one"


def test_a_normal_filter_selects_what_duckdb_selects_in_process() -> None:
    rows = _catalog()
    table = pa.Table.from_pylist(rows)
    indexed = table.append_column(where._ROW, pa.array(range(table.num_rows), pa.int64()))
    for condition in ["reward > 50 and success", "task = 'pour' and not (reward >= 40)", "policy like 'bc:%'",
                      "reward is null or seed % 7 = 0", "false"]:  # fmt: skip
        con = where._connect(indexed)
        try:
            expected = sorted(r for (r,) in con.sql(f"SELECT {where._ROW} FROM episodes WHERE {condition}").fetchall())
        finally:
            con.close()
        assert [r["seed"] for r in select(rows, condition)] == expected, condition
        assert filter_table(table, condition).column("seed").to_pylist() == expected


def test_the_worker_is_started_once_and_reused() -> None:
    sql_process.shutdown()
    assert sql_process.worker_pid() is None
    rows = _catalog()
    t0 = time.perf_counter()
    first = select(rows, "reward > 50")
    t1 = time.perf_counter()
    pid = sql_process.worker_pid()
    again = select(rows, "reward > 50")
    t2 = time.perf_counter()
    assert first == again and pid is not None and sql_process.worker_pid() == pid
    assert t2 - t1 < t1 - t0, (t1 - t0, t2 - t1)
    with pytest.raises(FilterSyntaxError, match="Binder Error"):
        select(rows, "rewrd > 1")
    with pytest.raises(QueryError, match="more than 2 rows"):
        query_rows(pa.Table.from_pylist(rows), "SELECT * FROM episodes", max_rows=2)
    assert sql_process.worker_pid() == pid, "a refused query keeps the worker"


def test_a_worker_killed_from_outside_is_replaced() -> None:
    select([{"reward": 1.0}], "reward > 0")
    pid = sql_process.worker_pid()
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 5
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _gone(pid), "reaped at once (its keeper thread waits for it)"
    assert select([{"reward": 1.0}, {"reward": 2.0}], "reward > 1") == [{"reward": 2.0}]
    assert sql_process.worker_pid() not in (None, pid)


def test_concurrent_callers_queue_for_the_one_worker() -> None:
    rows = _catalog(200)
    want = {n: [r["seed"] for r in rows if r["reward"] is not None and r["reward"] > n] for n in range(0, 100, 10)}
    got: dict[int, list[object]] = {}

    def run(n: int) -> None:
        got[n] = [r["seed"] for r in select(rows, f"reward > {n}")]

    threads = [threading.Thread(target=run, args=(n,)) for n in want]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert got == want
    assert len(psutil.Process().children()) == 1, "one worker"


def test_a_result_too_large_is_refused_and_the_worker_kept() -> None:
    select([{"reward": 1.0}], "reward > 0")
    pid = sql_process.worker_pid()
    limit = sql_worker.MAX_RESULT_BYTES >> 20
    with pytest.raises(QueryError, match=f"^result refused: more than {limit} MiB$"):
        query(TWO, "SELECT repeat('x', 1000000) AS s FROM range(100)")
    assert sql_process.worker_pid() == pid


def test_ctrl_c_during_a_query_kills_the_worker() -> None:
    select([{"reward": 1.0}], "reward > 0")
    pid = sql_process.worker_pid()
    assert pid is not None
    main = threading.main_thread().ident
    assert main == threading.get_ident()
    timer = threading.Timer(0.5, signal.pthread_kill, args=(main, signal.SIGINT))
    timer.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        query(TWO, "SELECT count(*) FROM range(10000000000000)", timeout_s=30.0)
    assert time.monotonic() - start < 3.0
    timer.join()
    assert _gone(pid)
    assert filter_table(TWO, "reward > 1").num_rows == 1


@pytest.mark.parametrize("end", ["sys.exit(3)", "os.kill(os.getpid(), 9)"])
def test_the_worker_ends_with_its_parent(end: str) -> None:
    """At exit (`atexit`), or when killed (`PR_SET_PDEATHSIG`), with a query in flight."""
    code = f"""
import os, sys, threading
from analysis import sql_process, where
def bomb():
    try:
        where.select([{{'a': 1}}], {CPU_BOMB.replace('reward', 'a')!r})
    except where.FilterSyntaxError as err:
        assert str(err).endswith("query failed: the process is exiting"), err
where.select([{{'a': 1}}], 'a > 0')
print(sql_process.worker_pid(), flush=True)
threading.Thread(target=bomb, daemon=True).start()
{end}
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode in (3, -signal.SIGKILL) and done.stderr == "", done.stderr[-2000:]
    pid = int(done.stdout)
    deadline = time.monotonic() + 10
    while not _dead(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _dead(pid), "the worker outlived its parent"


def test_the_worker_is_capped_and_confined() -> None:
    select([{"reward": 1.0}], "reward > 0")
    pid = sql_process.worker_pid()
    assert pid is not None
    worker = psutil.Process(pid)
    soft, hard = worker.rlimit(psutil.RLIMIT_AS)
    assert soft == hard and sql_worker.QUERY_MEMORY < soft < sql_worker.QUERY_MEMORY + (1 << 30)
    assert worker.rlimit(psutil.RLIMIT_CORE) == (0, 0)
    assert worker.rlimit(psutil.RLIMIT_CPU)[0] != psutil.RLIM_INFINITY
    assert worker.cwd() == "/"
