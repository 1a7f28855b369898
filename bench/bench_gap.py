"""Benchmark: the whole `phrii-gap run` (wall time, CPU time, and the same as warm model
runs and per session-second) on the bundled synthetic session and on the 136 s 'full'
protocol of issue 13 written from a mismatched truth (a Winkler-foundation plate model
of another subject, nothing hidden; SYNTHETIC, in a temporary directory).

    .venv/bin/python bench/bench_gap.py [--jobs 2] [--only bundled|full] [--seed 12]
        [--sessions N]  (the full session and N - 1 more of the same truth, written by
                         synth --like, analysed together as in a deciding round)
        [--keep DIR]  (write the full sessions (and anatomy) there and keep them)
        [--bag PATH ...]  (sessions already written, e.g. kept for before/after; repeatable)
        [--anatomy FILE]  (run --anatomy: with --bag, that file; otherwise the full
                           session's own, written by synth --anatomy)
        [--repeat N]  (time the run N times)
        [--report FILE]  (keep the last run's report.json there)
        [--vs=--no-creep]  (each run followed by one with that run option, e.g. relaxation
                            fitted whatever the holds show: before/after in the same run)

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


def bench(
    label: str,
    bags: list[Path],
    jobs: int,
    anatomy: Path | None = None,
    repeat: int = 1,
    report: Path | None = None,
    vs: str | None = None,
) -> None:
    one, n, duration = warm_run(bags[0])
    read = read_time(bags[0])
    print(f'{label}: {duration:.1f} s session, {n} points; one warm model run {one:.3f} s')
    print(f'  read {read:.2f} s (one session)')
    walls: dict[str, list[float]] = {}
    for option in [o for _ in range(repeat) for o in ('', *([vs] if vs else []))]:
        load0 = os.getloadavg()[0]
        with tempfile.TemporaryDirectory() as d:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            cmd = [*GAP, 'run', '--out', d, '--jobs', str(jobs)]
            cmd += [a for b in bags for a in ('--measured', str(b))]
            cmd += ['--anatomy', str(anatomy)] if anatomy else []
            cmd += [option] if option else []
            subprocess.run(cmd, check=True, capture_output=True)
            total = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            text = (Path(d) / 'report.json').read_text()
            rep = json.loads(text)
        if report is not None:
            report.write_text(text)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        found = [s['effect'] for s in rep['selected']] or rep['ambiguous_effects'] or ['-']
        load1 = os.getloadavg()[0]
        walls.setdefault(option, []).append(total)
        print(
            f'  phrii-gap run {option + " " if option else ""}--jobs {jobs} on {len(bags)} '
            f'session(s): {total:.1f} s wall, '
            f'{cpu:.1f} s CPU (= {total / one:.0f} warm model runs; '
            f'{total / (duration * len(bags)):.2f} s per session-second); '
            f'load {load0:.1f} -> {load1:.1f}'
        )
        print(f'  outcome {rep["outcome"]}: {", ".join(found)}')
    for option, w in walls.items():
        if repeat > 1:
            name = f' {option}' if option else ''
            print(f'  wall{name} {min(w):.1f}-{max(w):.1f} s over {repeat} runs')


def write_full(d: Path, seed: int, sessions: int, anatomy: bool) -> tuple[list[Path], Path | None]:
    """The 'full' session of the Winkler truth of subject ``seed`` and ``sessions`` - 1
    more of the same truth (synth --like), written in ``d``; and the subject's anatomy."""
    bag, truth = d / 'full', d / 'TRUTH.yaml'
    synth = [*GAP, 'synth', '--effect', 'none', '--engine', 'winkler', '--protocol']
    synth += ['full', '--subject', str(seed), '--seed', str(seed)]
    synth += ['--mocap-rate', '120', '--out', str(bag), '--truth', str(truth)]
    anat = d / 'ANATOMY.yaml' if anatomy else None
    synth += ['--anatomy', str(anat)] if anat else []
    subprocess.run(synth, check=True, capture_output=True)
    bags = [bag]
    for k in range(1, sessions):
        more = d / f'full{k + 1}'
        like = [*GAP, 'synth', '--like', str(truth), '--protocol', 'full', '--seed']
        like += [str(seed + k), '--mocap-rate', '120', '--out', str(more)]
        like += ['--truth', str(d / f'TRUTH{k + 1}.yaml')]
        subprocess.run(like, check=True, capture_output=True)
        bags.append(more)
    return bags, anat


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--only', choices=('bundled', 'full'))
    ap.add_argument('--seed', type=int, default=12, help='subject and noise of the full session')
    ap.add_argument('--sessions', type=int, default=1, help='full sessions analysed together')
    ap.add_argument('--keep', type=Path, help='write the full sessions here and keep them')
    ap.add_argument('--bag', type=Path, action='append', help='bench this session bag (repeatable)')
    ap.add_argument('--anatomy', nargs='?', const='own', help='run --anatomy (see above)')
    ap.add_argument('--repeat', type=int, default=1, help='runs of each case')
    ap.add_argument('--report', type=Path, help="keep the last run's report.json here")
    ap.add_argument('--vs', help='each run followed by one with this run option (e.g. --no-creep)')
    args = ap.parse_args()
    if args.bag:
        anat = Path(args.anatomy) if args.anatomy not in (None, 'own') else None
        names = ', '.join(str(b) for b in args.bag)
        bench(f'session(s) {names}', args.bag, args.jobs, anat, args.repeat, args.report, args.vs)
        return
    if args.only != 'full':
        bench('bundled session', [BAG], args.jobs, None, args.repeat, args.report, args.vs)
    if args.only != 'bundled':
        with tempfile.TemporaryDirectory() as tmp:
            d = args.keep or Path(tmp)
            d.mkdir(parents=True, exist_ok=True)
            bags, anat = write_full(d, args.seed, args.sessions, bool(args.anatomy))
            with_anat = ', its anatomy given' if anat else ''
            label = f'full protocol, Winkler truth, subject {args.seed}{with_anat}'
            bench(label, bags, args.jobs, anat, args.repeat, args.report, args.vs)


if __name__ == '__main__':
    main()
