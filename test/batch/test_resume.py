"""Resume, failure and the multi-machine commands: the default embedded cluster writes what
succeeded and names what failed; a re-run on a cluster of ``dask scheduler`` and two
``dask worker`` processes (loopback) runs only what is missing."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import stop_processes
from phrii_sim_node.cli import batch

from .conftest import MAP, env

DASK = str(Path(sys.executable).parent / 'dask')


@pytest.fixture
def dask_cli_cluster(tmp_path: Path) -> Iterator[str]:
    """A scheduler and two workers, each its own process, on 127.0.0.1 only (the
    scheduler's HTTP server too: ``--no-dashboard`` would still open one on 0.0.0.0)."""
    sched_file = tmp_path / 'scheduler.json'
    procs = [
        subprocess.Popen(
            [
                DASK,
                'scheduler',
                '--host',
                '127.0.0.1',
                '--port',
                '0',
                '--dashboard-address',
                '127.0.0.1:0',
                '--scheduler-file',
                str(sched_file),
            ],
            env=env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        DASK,
                        'worker',
                        '--scheduler-file',
                        str(sched_file),
                        '--host',
                        '127.0.0.1',
                        '--nthreads',
                        '1',
                        '--no-dashboard',
                        '--no-nanny',
                    ],
                    env=env(),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from dask.distributed import Client

        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        with Client(address) as c:
            c.wait_for_workers(2, timeout=60)
        yield address
    finally:
        # workers first (all at once, a worker waits ~10 s for a scheduler that is gone)
        stop_processes(procs)


def test_failed_unit_is_named_and_a_rerun_runs_only_what_is_missing(
    tmp_path: Path, dask_cli_cluster: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / 'bad_map.yaml'
    bad.write_text('points: []\n')
    study = tmp_path / 'study.yaml'
    study.write_text(
        f"""units:
  - {{id: straps, kind: strap_cell, grid: {{stiffness: [2.0e+3, 1.0e+6]}}, pretension: 5}}
  - {{id: map, kind: design, subject: s01, map: {bad}}}
"""
    )
    out = tmp_path / 'out'
    # the default: an embedded cluster (one worker here, its dashboard asked for on
    # loopback), nothing started beforehand
    assert batch.main([str(study), '--out', str(out), '--workers', '1', '--dashboard']) == 1
    said = capsys.readouterr()
    assert re.search(r'^dashboard: http://127\.0\.0\.1:\d+/status$', said.out, re.M), said.out
    err = said.err
    assert err.count('\n') == 1 and '1 unit(s) failed, e.g. map:' in err
    done = sorted(p.name for p in (out / 'results').iterdir())
    assert done == ['straps_stiffness=1e+06.json', 'straps_stiffness=2000.json']
    assert (out / 'failed' / 'map.txt').read_text().strip()
    before = {p.name: p.stat().st_mtime_ns for p in (out / 'results').iterdir()}
    summary = (out / 'summary.csv').read_text()
    assert 'straps_stiffness=2000,strap_cell' in summary and (out / 'summary.png').exists()

    study.write_text(study.read_text().replace(str(bad), str(MAP)))
    argv = [str(study), '--out', str(out), '--scheduler', dask_cli_cluster]
    assert batch.main(argv) == 0
    outp = capsys.readouterr().out
    assert '2 of 3 units already done' in outp and '1 units run' in outp
    after = {p.name: p.stat().st_mtime_ns for p in (out / 'results').iterdir()}
    assert {k: after[k] for k in before} == before  # the done units were not touched
    assert not (out / 'failed' / 'map.txt').exists()
    res = json.loads((out / 'results' / 'map.json').read_text())
    assert res['unit']['labels'] == {'subject': 's01'} and 'gradient' in res['result']['outcome']
    assert 'map,design,s01' in (out / 'summary.csv').read_text()
