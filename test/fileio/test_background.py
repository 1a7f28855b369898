"""io/background: a forked process that prepares at once and answers one call."""

from __future__ import annotations

import os
import time

import pytest
from conftest import alive
from phrii_sim_node.io.background import Background, BackgroundError


def _pid_and_double(x: int) -> tuple[int, int]:
    return os.getpid(), 2 * x


def _fails(x: int) -> int:
    msg = f'no figure for {x}'
    raise ValueError(msg)


def test_the_call_runs_in_another_process_after_prepare() -> None:
    with Background(lambda: time.sleep(0.2)) as bg:
        bg.submit(_pid_and_double, 21)
        pid, value = bg.result()
    assert value == 42 and pid != os.getpid()
    assert not alive(pid)


def test_a_failed_call_raises_with_its_traceback() -> None:
    with Background() as bg, pytest.raises(BackgroundError, match='ValueError: no figure for 3'):
        bg.submit(_fails, 3)
        bg.result()


def test_closed_without_a_call_it_ends_at_once() -> None:
    bg = Background(lambda: time.sleep(30))  # still preparing
    pid = bg._proc.pid
    assert pid is not None
    t0 = time.monotonic()
    bg.close()
    assert not alive(pid) and time.monotonic() - t0 < 10


def test_in_a_daemonic_process_the_call_runs_in_the_caller() -> None:
    # a Dask worker under its nanny is daemonic: it may not have children
    import multiprocessing as mp

    ctx = mp.get_context('fork')
    q = ctx.Queue()

    def worker() -> None:
        with Background() as bg:
            bg.submit(_pid_and_double, 4)
            q.put((os.getpid(), bg.result()))

    p = ctx.Process(target=worker, daemon=True)
    p.start()
    here, (pid, value) = q.get(timeout=30)
    p.join(10)
    assert p.exitcode == 0 and value == 8 and pid == here


def test_from_a_thread_the_call_runs_in_that_thread() -> None:
    import threading

    got: list[tuple[int, int]] = []

    def task() -> None:
        with Background() as bg:
            bg.submit(_pid_and_double, 5)
            got.append(bg.result())

    t = threading.Thread(target=task)
    t.start()
    t.join(30)
    assert got == [(os.getpid(), 10)]
