"""Shared test set-up: DDS stays on loopback, on a domain of this run's own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# shared/ (contract checkers) lies beside the repository; CI lays a copy there too
SHARED = next(
    (p for p in (REPO.parent / 'shared', Path('/work/shared')) if p.is_dir()),
    REPO.parent / 'shared',
)
CONTRACTS = SHARED / 'contracts'
VENV = Path(sys.prefix)

# One ROS domain per test run (pid-derived, 1..100) and per pytest-xdist worker (gw0,
# gw1, gw2 offset by 77, within Fast DDS's 0..232), loopback-only discovery, so parallel
# runs and workers on this machine never see each other's nodes.
_BASE = int(os.environ.get('PHRII_TEST_DOMAIN_ID') or 1 + os.getpid() % 100)
_WORKER = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
_DOMAIN = str(1 + (_BASE - 1 + 77 * int(_WORKER[2:] or 0)) % 231)
ROS_ENV = {
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    'ROS_DOMAIN_ID': _DOMAIN,
    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
    'AMENT_PREFIX_PATH': str(VENV),
}
os.environ.update(ROS_ENV)


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for child processes that start ROS nodes."""
    env = dict(os.environ)
    env.update(ROS_ENV)
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture(scope='session')
def repo() -> Path:
    return REPO


def children(pid: int) -> list[int]:
    """The process ids of ``pid``'s children (every thread's), from /proc."""
    kids: list[int] = []
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            kids += [int(k) for k in (task / 'children').read_text().split()]
        except OSError:
            continue
    return kids


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def stop_processes(procs: list[subprocess.Popen[bytes]]) -> None:
    """Terminate ``procs`` last first (Dask workers before their scheduler, which is
    there to take their goodbye), killing any that do not end within 10 s."""
    for p in procs[::-1]:
        p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
