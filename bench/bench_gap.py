"""Benchmark: the whole `phrii-gap run` (wall time, CPU time, and the same as warm model
runs and per session-second) on the bundled synthetic session and on the 136 s 'full'
protocol of issue 13 written from a mismatched truth (a Winkler-foundation plate model
of another subject, nothing hidden; SYNTHETIC, in a temporary directory).

    .venv/bin/python bench/bench_gap.py [--jobs 2] [--only bundled|full] [--seed 12]
        [--bag PATH]  (a session already written, e.g. the full one kept for before/after)
        [--anatomy FILE]  (run --anatomy: with --bag, that file; otherwise the full
                           session's own, written by synth --anatomy)

Also times the session read alone, and prints the load average around each run (the
machine is shared: compare before/after only from the same, interleaved run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.io.config import load_network

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'gap' / 'stiffening_session'
GAP = [sys.executable, '-m', 'phrii_sim_node.cli.gap']


def warm_run(bag: Path) -> tuple[float, int, float]:
    """(one warm baseline model run over the session's points [s], points, duration [s])."""
    net = load_network(REPO / 'config' / 'maestro_index.yaml')
    sessions = cli.load_sessions(net, [str(bag)])
    model = compile_model(net)
    # x only decides the warm start (within WARM_RADIUS) and the re-use of a run at equal x:
    # a new x each time is a warm-started run, as inside a fit
    sessions[0].runner.run(model, np.zeros(1))  # cold
    times = []
    for k in range(1, 4):
        t0 = time.perf_counter()
        sessions[0].runner.run(model, np.full(1, 1e-6 * k))
        times.append(time.perf_counter() - t0)
    p = sessions[0].points
    return float(np.median(times)), p.n, float(p.mocap_t[-1] - p.mocap_t[0])


def read_time(bag: Path) -> float:
    """Wall time [s] of reading and checking the session bag (io and gap/data)."""
    from phrii_sim_node.gap.data import read_measured

    t0 = time.perf_counter()
    read_measured(bag)
    return time.perf_counter() - t0


def bench(label: str, bag: Path, jobs: int, anatomy: Path | None = None) -> None:
    one, n, duration = warm_run(bag)
    read = read_time(bag)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        cmd = [*GAP, 'run', '--measured', str(bag), '--out', d, '--jobs', str(jobs)]
        cmd += ['--anatomy', str(anatomy)] if anatomy else []
        subprocess.run(cmd, check=True, capture_output=True)
        total = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        rep = json.loads((Path(d) / 'report.json').read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    found = [s['effect'] for s in rep['selected']] or rep['ambiguous_effects'] or ['-']
    load1 = os.getloadavg()[0]
    print(f'{label}: {duration:.1f} s session, {n} points; one warm model run {one:.3f} s')
    print(f'  read {read:.2f} s; load {load0:.1f} -> {load1:.1f}')
    print(
        f'  phrii-gap run --jobs {jobs}: {total:.1f} s wall, {cpu:.1f} s CPU '
        f'(= {total / one:.0f} warm model runs; {total / duration:.2f} s per session-second)'
    )
    print(f'  outcome {rep["outcome"]}: {", ".join(found)}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--only', choices=('bundled', 'full'))
    ap.add_argument('--seed', type=int, default=12, help='subject and noise of the full session')
    ap.add_argument('--bag', type=Path, help='bench this session bag (instead of writing one)')
    ap.add_argument('--anatomy', nargs='?', const='own', help='run --anatomy (see above)')
    args = ap.parse_args()
    if args.bag is not None:
        anat = Path(args.anatomy) if args.anatomy not in (None, 'own') else None
        bench(f'session {args.bag}', args.bag, args.jobs, anat)
        return
    if args.only != 'full':
        bench('bundled session', BAG, args.jobs)
    if args.only != 'bundled':
        with tempfile.TemporaryDirectory() as d:
            bag, truth = Path(d) / 'full', Path(d) / 'TRUTH.yaml'
            synth = [*GAP, 'synth', '--effect', 'none', '--engine', 'winkler', '--protocol']
            synth += ['full', '--subject', str(args.seed), '--seed', str(args.seed)]
            synth += ['--mocap-rate', '120', '--out', str(bag), '--truth', str(truth)]
            anat = Path(d) / 'ANATOMY.yaml' if args.anatomy else None
            synth += ['--anatomy', str(anat)] if anat else []
            subprocess.run(synth, check=True, capture_output=True)
            truth.unlink()
            with_anat = ', its anatomy given' if anat else ''
            bench(
                f'full protocol, Winkler truth, subject {args.seed}{with_anat}',
                bag,
                args.jobs,
                anat,
            )


if __name__ == '__main__':
    main()
