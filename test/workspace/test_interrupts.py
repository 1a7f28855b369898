"""Ctrl-C and ``kill`` on the tools, as real signals to real processes: one line, status
130 (SIGINT) or 143 (SIGTERM), no pool worker left behind, and the output folder of an
earlier run left exactly as it was (nothing half-written, no hidden folder)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import alive, children
from phrii_sim_node.cli import gap as gap_cli

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
PROTOCOL = """segments:
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.4, duration: 0.8, pretension: 5.0}
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.2, duration: 0.8, pretension: 5.0}
"""


@pytest.fixture(scope='module')
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp('interrupt_session')
    (d / 'mini.yaml').write_text(PROTOCOL)
    argv = ['synth', '--effect', 'interface_slip', '--seed', '4', '--out', str(d / 'bag')]
    argv += ['--truth', str(d / 'TRUTH.yaml'), '--protocol', str(d / 'mini.yaml')]
    assert gap_cli.main([*argv, '--torque-rate', '200']) == 0
    return d / 'bag'


def _earlier(out: Path) -> dict[str, bytes]:
    """An earlier run's folder: what it holds, to compare after."""
    out.mkdir()
    (out / 'report.json').write_text('{"earlier": true}\n')
    (out / 'augmented_model.yaml').write_text('# earlier\n')
    return {p.name: p.read_bytes() for p in out.iterdir()}


def _interrupt(
    argv: list[str], sig: int, ready: Callable[[subprocess.Popen[str]], bool]
) -> tuple[subprocess.Popen[str], str, list[int]]:
    """Start ``argv``, send ``sig`` once ``ready(proc)``; (proc, stderr, its children then)."""
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not ready(p):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline, 'never became ready'
        time.sleep(0.02)
    kids = children(p.pid)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    return p, err, kids


#: PHRII_FAULTS_SLOW=1 also sends SIGINT to the pool run (SIGTERM is what orphaned the
#: workers; SIGINT's one line and status are also checked on phrii-indentation)
SLOW = os.environ.get('PHRII_FAULTS_SLOW') == '1'
SIGNALS = [(signal.SIGTERM, 143)] + ([(signal.SIGINT, 130)] if SLOW else [])


@pytest.mark.parametrize(('sig', 'code'), SIGNALS)
def test_gap_run_with_a_pool_ends_whole(
    session: Path, tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    out = tmp_path / 'gap'
    before = _earlier(out)
    argv = [str(BIN / 'phrii-gap'), 'run', '--measured', str(session), '--out', str(out)]
    argv += ['--jobs', '2', '--no-sensitivity']
    p, err, kids = _interrupt(argv, sig, lambda p: len(children(p.pid)) >= 2)
    assert p.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'phrii-gap: interrupted ({sig.name})'), err
    assert len(kids) >= 2
    deadline = time.monotonic() + 10
    while any(alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [k for k in kids if alive(k)], 'pool workers left running'
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ['gap']  # no hidden folder left


UNREGISTERED = """
import os, sys, time
from phrii_sim_node.io.interrupt import end_children
pid = os.fork()  # as a pool worker forked the instant before the handler ran
if pid == 0:
    while True:
        time.sleep(1)
print(pid, flush=True)
end_children(timeout=2.0)
"""


def test_a_child_multiprocessing_has_not_registered_is_ended_too() -> None:
    # left running, it holds the tool's stderr open and waits for its pool for ever
    p = subprocess.run(
        [sys.executable, '-c', UNREGISTERED], capture_output=True, text=True, timeout=30
    )
    assert p.returncode == 0, p.stderr
    assert not alive(int(p.stdout.split()[0]))


LOST = """
import os, signal, sys
from phrii_sim_node.io.interrupt import tool_main

@tool_main('lost')
def main() -> int:
    # SIGTERM while a fork's at-fork callback runs (a pool forking its next worker): the
    # Interrupted raised there is lost, and what ends the tool is the pool it broke
    os.register_at_fork(after_in_parent=lambda: os.kill(os.getpid(), signal.SIGTERM))
    if os.fork() == 0:
        os._exit(0)
    raise RuntimeError('a process pool was broken')

sys.exit(main())
"""


def test_an_interrupt_python_loses_still_ends_the_tool_in_one_line() -> None:
    p = subprocess.run([sys.executable, '-c', LOST], capture_output=True, text=True, timeout=30)
    assert p.returncode == 143, p.stderr
    assert p.stderr.strip().splitlines() == [
        'lost: interrupted (SIGTERM); earlier outputs are left as they were'
    ]


def test_sim_sweep_ends_whole_on_sigterm(tmp_path: Path) -> None:
    out = tmp_path / 'sweep'
    out.mkdir()
    (out / 'sweep.csv').write_text('earlier\n')
    argv = [str(BIN / 'phrii-sim'), 'sweep', '--out', str(out)]
    argv += ['--moments', *[str(0.01 * k) for k in range(-50, 51)]]
    p, err, _ = _interrupt(argv, signal.SIGTERM, lambda p: any(tmp_path.glob('.sweep.new-*')))
    assert p.returncode == 143, err
    assert err.strip().splitlines() == [
        'phrii-sim: interrupted (SIGTERM); earlier outputs are left as they were'
    ]
    assert (out / 'sweep.csv').read_text() == 'earlier\n'
    assert sorted(q.name for q in tmp_path.iterdir()) == ['sweep']


def test_indentation_ends_on_ctrl_c(tmp_path: Path) -> None:
    # a bag on a pipe that stays empty: the tool waits reading it, inside its main
    fifo = tmp_path / 'session.mcap'
    os.mkfifo(fifo)
    argv = [str(BIN / 'phrii-indentation'), str(fifo), '-o', str(tmp_path / 'map.yaml')]

    def reading(p: subprocess.Popen[str]) -> bool:
        # an fd listed here may close before it is read: the tool is starting
        for f in Path(f'/proc/{p.pid}/fd').iterdir():
            try:
                if os.readlink(f) == str(fifo):
                    return True
            except OSError:
                continue
        return False

    keep = os.open(fifo, os.O_RDWR)  # a writer that writes nothing: its reader waits
    try:
        p, err, _ = _interrupt(argv, signal.SIGINT, reading)
    finally:
        os.close(keep)
    assert p.returncode == 130, err
    assert err.strip().splitlines() == [
        'phrii-indentation: interrupted (SIGINT); earlier outputs are left as they were'
    ]
    assert sorted(q.name for q in tmp_path.iterdir()) == ['session.mcap']
