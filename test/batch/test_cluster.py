"""A batch on a real LocalCluster of worker processes gives the answers of each unit run
alone, also when the worker running a unit is killed mid-run (Dask runs it again)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from phrii_sim_node.cli import design as design_cli
from phrii_sim_node.cli import gap as gap_cli
from phrii_sim_node.cli import units
from phrii_sim_node.io.yamlio import load_yaml
from phrii_sim_node.study.runner import Cluster, run_units
from phrii_sim_node.study.spec import parse_units

from .conftest import MAP


def _without_time(rep: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in rep.items() if k != 'run_time_s'}


def _killer(client: Any, prefix: str, pids: dict[str, int], seen: dict[str, Any]) -> None:
    """Kill (SIGKILL, by PID) the worker that is running the task whose key starts with
    ``prefix``, shortly after it starts."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for addr, keys in client.processing().items():
            if any(str(k).startswith(prefix) for k in keys):
                time.sleep(0.3)
                seen['pid'] = pids[addr]
                os.kill(pids[addr], signal.SIGKILL)
                return
        time.sleep(0.05)


def test_batch_equals_units_alone_with_a_worker_killed(
    tmp_path: Path, inputs: dict[str, Path], cluster: Any
) -> None:
    doc = {
        'units': [
            {
                'id': 'gap',
                'kind': 'gap_run',
                'measured': [str(inputs['bag'])],
                'sensitivity': False,
            },
            {'id': 'map', 'kind': 'design', 'map': str(MAP), 'config': str(inputs['design'])},
            {'id': 'plan', 'kind': 'power_plan', 'protocol': str(inputs['protocol'])},
        ]
    }
    doc['units'][0]['sensitivity'] = False
    doc['units'][2]['effects'] = ['interface_slip']
    study = parse_units(doc, tmp_path, 'test')
    pids = cluster.run(os.getpid)
    seen: dict[str, Any] = {}
    kill = threading.Thread(target=_killer, args=(cluster, 'phrii-gap-', pids, seen))
    kill.start()
    out = tmp_path / 'batch'
    rep = run_units(study, out, units.execute, Cluster(cluster.scheduler.address), log=print)
    kill.join()
    assert sorted(rep.ran) == ['gap', 'map', 'plan'] and not rep.failed
    res = {u.id: json.loads((out / 'results' / f'{u.id}.json').read_text()) for u in study}
    # the gap unit was running on the killed worker and was run again elsewhere
    assert 'pid' in seen and res['gap']['worker']['pid'] != seen['pid']
    assert seen['pid'] not in cluster.run(os.getpid).values()  # the nanny started a new one

    alone = tmp_path / 'alone'
    argv = ['run', '--measured', str(inputs['bag']), '--out', str(alone / 'gap'), '--jobs', '1']
    assert gap_cli.main([*argv, '--no-sensitivity']) == 0
    got = json.loads((out / 'units' / 'gap' / 'run' / 'report.json').read_text())
    ref = json.loads((alone / 'gap' / 'report.json').read_text())
    assert _without_time(got) == _without_time(ref)

    argv = [str(MAP), '-o', str(alone / 'design.yaml'), '-c', str(inputs['design'])]
    assert design_cli.main(argv) == 0
    got = load_yaml((out / 'units' / 'map' / 'design.yaml').read_text())
    assert got == load_yaml((alone / 'design.yaml').read_text())

    argv = ['plan', '--protocol', str(inputs['protocol']), '--effect', 'interface_slip']
    assert gap_cli.main([*argv, '--out', str(alone / 'plan')]) == 0
    got = json.loads((out / 'units' / 'plan' / 'power.json').read_text())
    assert got == json.loads((alone / 'plan' / 'power.json').read_text())
