"""Dask as its users start it: ``dask scheduler --dashboard-address 127.0.0.1:0
--scheduler-file F`` and ``dask worker --nthreads 2`` as separate processes. A scheduler
with no worker is waited for a stated time, then given up with one line; two units on
one two-thread worker give what each gives alone (no shared state, no shared output);
a failed unit is a failed Dask task with its traceback kept beside its reason; a unit
over its time limit fails; progress lines come while the batch runs, also piped; the
scratch folder a killed worker left is removed."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import stop_processes
from phrii_sim_node.cli import batch, units
from phrii_sim_node.cli import gap as gap_cli
from phrii_sim_node.study.spec import parse_units

from .conftest import REPO

BIN = Path(sys.executable).parent
#: PHRII_FAULTS_SLOW=1 runs the study on a real scheduler and a two-thread worker
SLOW = os.environ.get('PHRII_FAULTS_SLOW') == '1'


def _env(tmp: Path | None = None) -> dict[str, str]:
    e = dict(os.environ)
    e.pop('PYTHONUNBUFFERED', None)  # as a user pipes it
    if tmp is not None:
        e['TMPDIR'] = str(tmp)
    return e


@pytest.fixture
def scheduler(tmp_path: Path) -> Iterator[tuple[Path, list[subprocess.Popen[bytes]]]]:
    """A ``dask scheduler`` on 127.0.0.1 only (its HTTP server too), by scheduler file."""
    f = tmp_path / 'scheduler.json'
    argv = [str(BIN / 'dask'), 'scheduler', '--host', '127.0.0.1', '--port', '0']
    argv += ['--dashboard-address', '127.0.0.1:0', '--scheduler-file', str(f)]
    procs = [subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not f.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert f.exists(), 'the scheduler never wrote its file'
        yield f, procs
    finally:
        stop_processes(procs)


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, '-c', 'pass'])
    p.wait()
    return p.pid


SHORT = """segments:
  - {kind: step, torque: 0.0, duration: 0.5, pretension: 5.0}
  - {kind: step, torque: 0.4, duration: 0.7, pretension: 5.0}
  - {kind: step, torque: 0.0, duration: 0.5, pretension: 5.0}
  - {kind: step, torque: 0.2, duration: 0.5, pretension: 5.0}
"""


def _study(tmp: Path) -> Path:
    """Two short sessions (priors perturbed and noise drawn by their seeds: one unit's
    fits could not pass for the other's), a design unit whose map is bad."""
    (tmp / 'short.yaml').write_text(SHORT)
    for name, seed in (('bag_a', 2), ('bag_b', 3)):
        argv = ['synth', '--effect', 'none', '--seed', str(seed)]
        argv += ['--out', str(tmp / name), '--truth', str(tmp / f'{name}.yaml')]
        argv += ['--protocol', str(tmp / 'short.yaml'), '--torque-rate', '200']
        assert gap_cli.main(argv) == 0
    (tmp / 'bad_map.yaml').write_text('points: []\n')
    study = tmp / 'study.yaml'
    study.write_text(
        f"""units:
  - {{id: gap-a, kind: gap_run, measured: [{tmp / 'bag_a'}], sensitivity: false}}
  - {{id: gap-b, kind: gap_run, measured: [{tmp / 'bag_b'}], sensitivity: false}}
  - {{id: map, kind: design, map: {tmp / 'bad_map.yaml'}}}
"""
    )
    return study


def _alone(bag: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> tuple[dict[str, Any], str]:
    argv = ['run', '--measured', str(bag), '--out', str(out), '--jobs', '1', '--no-sensitivity']
    capsys.readouterr()
    assert gap_cli.main(argv) == 0
    said = capsys.readouterr().out.strip()
    rep = json.loads((out / 'report.json').read_text())
    rep.pop('run_time_s')
    return rep, said


@pytest.mark.skipif(
    not SLOW, reason='a real scheduler and a two-thread worker (about 30 s): PHRII_FAULTS_SLOW=1'
)
def test_a_study_as_users_run_it(
    tmp_path: Path,
    scheduler: tuple[Path, list[subprocess.Popen[bytes]]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    sched_file, procs = scheduler
    study = _study(tmp_path)
    out = tmp_path / 'out'
    cmd = [str(BIN / 'phrii-batch'), str(study), '--out', str(out)]
    cmd += ['--scheduler-file', str(sched_file)]

    # no worker yet: said, waited for, given up with one line
    got = subprocess.run(
        [*cmd, '--wait-workers', '1.5'], env=_env(), capture_output=True, text=True, timeout=60
    )
    assert got.returncode == 1, got.stderr
    assert 'waiting up to 1.5 s for a Dask worker to join the scheduler in' in got.stdout
    assert got.stderr.strip().splitlines() == [
        f'phrii-batch: error: no Dask worker joined the scheduler in {sched_file} within '
        '1.5 s (start some: dask worker ADDRESS; or --wait-workers S)'
    ]

    # one worker process of two threads; a scratch folder a killed worker left behind
    scratch = tmp_path / 'scratch'
    scratch.mkdir()
    left = scratch / f'phrii-unit-{_dead_pid()}-x1y2'
    (left / 'run').mkdir(parents=True)
    wargv = [str(BIN / 'dask'), 'worker', '--scheduler-file', str(sched_file)]
    wargv += ['--host', '127.0.0.1', '--nthreads', '2', '--no-dashboard', '--no-nanny']
    procs.append(subprocess.Popen(wargv, env=_env(scratch), stderr=subprocess.DEVNULL))

    p = subprocess.Popen([*cmd, '--progress', '0.5'], env=_env(), stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    lines, while_running = [], []
    for line in p.stdout:
        lines.append(line.rstrip('\n'))
        while_running.append(p.poll() is None)
    assert p.wait(timeout=60) == 1
    text = '\n'.join(lines)
    i = next(k for k, ln in enumerate(lines) if ln == 'submitted 3/3 units to 1 worker(s)')
    assert while_running[i]  # shown as it happened, not when the batch ended
    assert re.search(r'^dashboard: http://127\.0\.0\.1:\d+/status$', text, re.M), text
    assert re.search(r'^\d+ running, \d+ done, \d+ failed, \d+ to go of 3 \(', text, re.M), text
    assert re.search(r'^done gap-a \(', text, re.M) and re.search(r'^done gap-b \(', text, re.M)
    assert re.search(r'^FAILED map: phrii-design: .*bad_map.yaml: k_indenter', text, re.M), text
    assert len((out / 'failed' / 'map.txt').read_text().splitlines()) == 1
    assert 'k_indenter' in (out / 'failed' / 'map.traceback.txt').read_text()
    assert not left.exists() and not list(scratch.glob('phrii-unit-*'))

    res = {u: json.loads((out / 'results' / f'{u}.json').read_text()) for u in ('gap-a', 'gap-b')}
    # both ran at once in the one worker process, on its two threads
    assert res['gap-a']['worker']['pid'] == res['gap-b']['worker']['pid']
    spans = [(r['finished_unix_s'] - r['elapsed_s'], r['finished_unix_s']) for r in res.values()]
    assert max(s for s, _ in spans) < min(e for _, e in spans), 'the units did not overlap'
    for uid, bag in (('gap-a', tmp_path / 'bag_a'), ('gap-b', tmp_path / 'bag_b')):
        got_rep = json.loads((out / 'units' / uid / 'run' / 'report.json').read_text())
        assert [s['name'] for s in got_rep['sessions']] == [bag.name], uid
        message = res[uid]['result']['message']
        assert len(message.splitlines()) == 1  # its own output only
        # and the very answer each gives run alone
        ref, said = _alone(bag, tmp_path / f'alone-{uid}', capsys)
        got_rep.pop('run_time_s')
        assert got_rep == ref, uid
        assert message.split('; report in')[0] == said.split('; report in')[0]

    # a failed unit is a failed task on the cluster (red on its dashboard), and so is a
    # unit over its time limit
    from dask.distributed import Client

    doc = {
        'units': [
            {'id': 'map', 'kind': 'design', 'map': str(tmp_path / 'bad_map.yaml')},
            {'id': 'slow', 'kind': 'gap_run', 'measured': [str(tmp_path / 'bag_a')]},
        ]
    }
    bad, slow = parse_units(doc, tmp_path, 'test')
    with Client(scheduler_file=str(sched_file), timeout='10s') as c:
        futs = [c.submit(units.execute, bad, pure=False), c.submit(units.execute, slow, 0.5)]
        for f in futs:
            with pytest.raises(units.UnitError):
                f.result(timeout=60)
            assert f.status == 'error'
        assert 'timed out after 0.5 s' in str(futs[1].exception())


def test_the_options_users_meet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [str(tmp_path / 'study.yaml'), '--out', str(tmp_path / 'o')]
    assert batch.main([*argv, '--workers', '2', '--scheduler', 'tcp://127.0.0.1:1']) == 1
    assert capsys.readouterr().err.strip() == (
        'phrii-batch: error: --workers 2: the embedded cluster only; a running scheduler has '
        'the workers started for it (dask worker --nworkers N)'
    )
    with pytest.raises(SystemExit):
        batch.main(['--help'])
    assert '`' not in capsys.readouterr().out
    # the default worker count is the cores this process may use
    code = 'from phrii_sim_node.study.runner import default_workers; print(default_workers())'
    one = subprocess.run(
        [sys.executable, '-c', code],
        preexec_fn=lambda: os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}),
        capture_output=True,
        text=True,
        check=True,
    )
    assert one.stdout.strip() == '1'
    # the documented scheduler command keeps its HTTP server on loopback
    doc = (REPO / 'docs' / 'batch.md').read_text()
    assert '--dashboard-address 127.0.0.1:0' in doc
    assert not re.search(r'dask scheduler[^`\n]*--no-dashboard', doc)
