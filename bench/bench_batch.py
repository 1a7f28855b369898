"""Benchmark: one batch (synthetic null-suite sessions and strap-study cells) run in one
process without Dask (the baseline), then as Dask tasks on a LocalCluster of 1 and of 2
worker processes; wall time, parallel efficiency, per-task overhead of Dask.

    .venv/bin/python bench/bench_batch.py [--repeats 2] [--sessions 4] [--cells 4]

Cluster start-up is timed apart (a study pays it once). Efficiency = T(1 worker) /
(2 T(2 workers)); overhead per task = (T(1 worker) - T(in process)) / tasks.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from phrii_sim_node.cli.units import execute
from phrii_sim_node.study.runner import Cluster, connect, run_units
from phrii_sim_node.study.spec import Unit, parse_units

PROTOCOL = """segments:
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.4, duration: 0.8, pretension: 5.0}
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.2, duration: 0.8, pretension: 5.0}
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
"""


def study(d: Path, sessions: int, cells: int) -> list[Unit]:
    (d / 'mini.yaml').write_text(PROTOCOL)
    stiff = [float(k) for k in np.geomspace(2e3, 1e6, cells)]  # the strap study's span
    doc: dict[str, Any] = {
        'units': [
            {
                'id': 'null',
                'kind': 'null_session',
                'protocol': 'mini.yaml',
                'torque_rate': 200.0,
                'grid': {'seed': {'range': [1, 1 + sessions]}},
            },
            {
                'id': 'straps',
                'kind': 'strap_cell',
                'pretension': 5.0,
                'grid': {'stiffness': stiff},
            },
        ]
    }
    return parse_units(doc, d, 'bench')


def in_process(units: list[Unit]) -> float:
    t0 = time.perf_counter()
    for u in units:
        assert execute(u)['ok']
    return time.perf_counter() - t0


def on_cluster(units: list[Unit], workers: int, out: Path) -> tuple[float, float]:
    """(start-up, batch wall time) on a fresh local cluster of ``workers`` processes."""
    t0 = time.perf_counter()
    with connect(Cluster(workers=workers)) as client:
        start = time.perf_counter() - t0
        client.submit(os.getpid).result()  # workers up and importing
        addr = client.scheduler.address
        t0 = time.perf_counter()
        rep = run_units(units, out, execute, Cluster(addr), log=lambda _: None)
        wall = time.perf_counter() - t0
    assert len(rep.ran) == len(units) and not rep.failed
    return start, wall


def spread(xs: list[float]) -> str:
    mean = statistics.fmean(xs)
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f'{mean:.2f} s (sd {sd:.2f}, n {len(xs)}: {", ".join(f"{x:.2f}" for x in xs)})'


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeats', type=int, default=2)
    ap.add_argument('--sessions', type=int, default=4)
    ap.add_argument('--cells', type=int, default=4)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        units = study(Path(d), args.sessions, args.cells)
        base, w1, w2, s1, s2 = [], [], [], [], []
        for r in range(args.repeats):
            base.append(in_process(units))
            s, t = on_cluster(units, 1, Path(d) / f'w1_{r}')
            s1.append(s)
            w1.append(t)
            s, t = on_cluster(units, 2, Path(d) / f'w2_{r}')
            s2.append(s)
            w2.append(t)
    n = len(units)
    eff = [a / (2 * b) for a, b in zip(w1, w2, strict=True)]
    over = [(a - b) / n for a, b in zip(w1, base, strict=True)]
    print(f'batch: {n} units ({args.sessions} null sessions, {args.cells} strap cells)')
    print(f'cpus: {os.cpu_count()}, load average at the end: {os.getloadavg()[0]:.1f}')
    print(f'in one process, no Dask: {spread(base)}')
    print(f'1 worker:  {spread(w1)}; cluster start-up {spread(s1)}')
    print(f'2 workers: {spread(w2)}; cluster start-up {spread(s2)}')
    print(f'speed-up 1 -> 2 workers: {statistics.fmean(w1) / statistics.fmean(w2):.2f}x')
    print(f'parallel efficiency: {", ".join(f"{e:.2f}" for e in eff)}')
    print(f'Dask overhead per task (1 worker vs in process): {spread(over)}')


if __name__ == '__main__':
    main()
