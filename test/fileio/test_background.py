"""io/background: a forked process that prepares at once and answers one call; where no
process may be forked (a daemonic process, other threads running), the caller."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest
from conftest import alive
from phrii_sim_node.io.background import Background, BackgroundError

# run in a fresh interpreter: the test runner itself has threads (then nothing is forked)
FORKED = """
import json, os, sys, time
from phrii_sim_node.io.background import Background, BackgroundError
sys.path[:0] = [{here!r}, {root!r}]
from test_background import _pid_and_double, _fails

out = {{'me': os.getpid()}}
with Background(lambda: time.sleep(0.2)) as bg:
    bg.submit(_pid_and_double, 21)
    out['pid'], out['value'] = bg.result()
with Background() as bg:
    bg.submit(_fails, 3)
    try:
        bg.result()
    except BackgroundError as err:
        out['error'] = str(err).strip().splitlines()[-1]
bg = Background(lambda: time.sleep(30))  # still preparing when closed
out['preparing'] = bg._proc.pid
t0 = time.monotonic()
bg.close()
out['closed_in'] = time.monotonic() - t0
print(json.dumps(out))
"""


def _pid_and_double(x: int) -> tuple[int, int]:
    return os.getpid(), 2 * x


def _fails(x: int) -> int:
    msg = f'no figure for {x}'
    raise ValueError(msg)


def test_forked_it_prepares_answers_reports_and_ends() -> None:
    here = os.path.dirname(os.path.abspath(__file__))
    script = FORKED.format(here=here, root=os.path.dirname(here))
    p = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out['value'] == 42 and out['pid'] != out['me'] and not alive(out['pid'])
    assert out['error'] == 'ValueError: no figure for 3'
    assert not alive(out['preparing']) and out['closed_in'] < 5.0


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


def test_beside_other_threads_the_call_runs_in_the_caller() -> None:
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)  # as a Dask worker's or a test runner's
    other.start()
    try:
        with Background(lambda: time.sleep(30)) as bg:
            bg.submit(_pid_and_double, 5)
            assert bg.result() == (os.getpid(), 10)
        with Background() as bg, pytest.raises(BackgroundError, match='no figure for 2'):
            bg.submit(_fails, 2)
            bg.result()
    finally:
        stop.set()
        other.join()
