#!/usr/bin/env python3
"""Benchmark of the design tool's batched path against a loop over the general solver.

    PYTHONPATH=src/phrii_sim_node .venv/bin/python bench/bench_design.py [--configs N]
        [--loop N] [--repeat R]

One sweep of fifteen-point interfaces (the synthetic example map): profiles x gradients x
bias forces x moments, at F_L = 1 N. The same configurations are solved

* batched: :func:`phrii_sim_node.design.batched.solve` on all of them at once (its C
  per-member Newton, ``core.kernel.plate_batch``, where built), and on its numpy reference
  path (``compiled=False``);
* in a loop: :func:`phrii_sim_node.core.solvers.solve_steady` on the compiled network of each
  (one compiled model per profile, warm-started in position along the sweep, with no slip
  history), on an evenly spaced
  subset of ``--loop`` configurations, whose rate stands for the whole sweep.

Reported: evaluations per second of each (batched: best and median wall time of
``--repeat`` runs, and per CPU second, which a shared machine disturbs less), their ratio
(the loop is the baseline, measured in this run), the end-to-end sweep rate in design
configurations per second (curves, loaded and bias-only solves, metrics), and the largest
difference between the two solvers on the subset.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from phrii_sim_node.core.model import Model, compile_model
from phrii_sim_node.core.network import parse_network
from phrii_sim_node.core.outputs import estimate
from phrii_sim_node.core.solvers import History, solve_steady
from phrii_sim_node.design import batched, sweep
from phrii_sim_node.design import interface as itf
from phrii_sim_node.io import stiffness_map as smio

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--configs', type=int, default=100_000, help='batched sweep size')
    ap.add_argument('--loop', type=int, default=200, help='configurations solved in the loop')
    ap.add_argument('--repeat', type=int, default=5, help='batched timings (best and median)')
    args = ap.parse_args()

    smap = smio.load_stiffness_map(REPO / 'config' / 'dorsum_map_example.yaml')
    plate = itf.plate_from_map(smap, 0.05, 0.02)
    stack = itf.Stack()
    kd = smap.k_mean
    k_mean = 0.5 * float(kd.min())
    # the sweep: 2 profiles x G gradients x B biases x 5 moments, sized to --configs
    moments = np.array([0.0, 0.01, 0.02, 0.03, 0.04])
    n_g = max(2, round((args.configs / (2 * 5 * 2)) ** 0.5))
    n_b = max(2, args.configs // (2 * 5 * n_g))
    gradients = np.linspace(0.0, 0.9, n_g)
    biases = np.linspace(0.5, 6.0, n_b)
    pads = [
        sweep.padding(sweep.target_k_eff(plate, kind, g, k_mean), kd, 2.0e4).k_phri
        for kind in sweep.PROFILES
        for g in gradients
    ]
    rows = itf.interface_curves(plate, kd, np.stack(pads), stack)
    pg, b, m = (
        a.ravel()
        for a in np.meshgrid(
            np.arange(len(pads)), np.arange(n_b), np.arange(len(moments)), indexing='ij'
        )
    )
    n = len(pg)
    models = {}

    def model(i: int) -> Model:
        if i not in models:
            models[i] = compile_model(
                parse_network(itf.interface_network_doc(plate, kd, pads[i], stack))
            )
        return models[i]

    geom = batched.geometry(model(0))
    cv = rows.take(pg)
    u = geom.inputs(bias_force=biases[b], external_force=1.0, external_moment=moments[m])

    walls, cpus = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = batched.solve(geom, cv, u)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    best = min(walls)
    rate_batched = n / best
    ref_walls, ref_cpus = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        ref = batched.solve(geom, cv, u, compiled=False)
        ref_walls.append(time.perf_counter() - t0)
        ref_cpus.append(time.process_time() - c0)
    same = bool(np.array_equal(ref.converged, res.converged))
    held_both = ref.converged & res.converged
    ref_diff = float(
        np.max(
            np.abs(ref.peak_pressure[held_both] - res.peak_pressure[held_both])
            / ref.peak_pressure[held_both]
        )
    )

    # the loop baseline over the general solver, on an evenly spaced subset of the sweep's
    # configurations that have an equilibrium (a plate tipped off its points has none; a
    # lifted point holds no shear)
    held = np.flatnonzero(res.converged)
    subset = held[np.linspace(0, len(held) - 1, min(args.loop, len(held))).round().astype(int)]
    for i in set(pg[subset].tolist()):
        model(i)  # compiling is set-up, not evaluation
    t0 = time.perf_counter()
    guess = None
    peaks = []
    last = -1
    for j in subset:
        mod = model(int(pg[j]))
        if pg[j] != last:
            guess, last = None, int(pg[j])
        # warm-started in position only: a guess's slip history (a lifted point's spring
        # returned to rest) would make it a different steady state from the batched one
        eq = solve_steady(
            mod,
            mod.inputs(bias_force=biases[b[j]], external_force=1.0, external_moment=moments[m[j]]),
            guess=guess,
            history=History.zero(mod),
        )
        guess = eq
        peaks.append(estimate(mod, eq).peak_pressure)
    t_loop = time.perf_counter() - t0
    rate_loop = len(subset) / t_loop
    ok = res.converged[subset]
    diff = np.abs(np.asarray(peaks)[ok] - res.peak_pressure[subset][ok]) / np.asarray(peaks)[ok]

    # end to end: the design sweep as the CLI runs it (curves, loaded + bias-only, metrics)
    spec = sweep.SweepSpec(biases, gradients, np.array([1.0]), moments, k_eff_mean_n_per_m=k_mean)
    t0 = time.perf_counter()
    full = sweep.run_sweep(plate, kd, spec, stack, geom)
    t_full = time.perf_counter() - t0

    print(
        f'sweep: {n} fifteen-point interface configurations '
        f'(2 profiles x {n_g} gradients x {n_b} biases x {len(moments)} moments)'
    )
    print(
        f'batched solve:        {rate_batched:12,.0f} evaluations/s  ({best:.3f} s, best of '
        f'{args.repeat}; {np.mean(res.iterations):.2f} Newton iterations on average, '
        f'{res.converged.mean():.1%} converged)'
    )
    print(
        f'  median of {args.repeat}:       {n / np.median(walls):12,.0f} evaluations/s wall, '
        f'{n / min(cpus):,.0f} per CPU second (best; the machine may be shared)'
    )
    print(
        f'  numpy reference:    {n / min(ref_walls):12,.0f} evaluations/s best wall, '
        f'{n / np.median(ref_walls):,.0f} median, {n / min(ref_cpus):,.0f} per CPU second '
        f'(same members held: {same}; peak pressure within {ref_diff:.1e})'
    )
    print(
        f'loop of solve_steady: {rate_loop:12,.1f} evaluations/s  ({len(subset)} of them in '
        f'{t_loop:.2f} s, warm-started)'
    )
    print(f'ratio batched / loop: {rate_batched / rate_loop:12,.0f} x')
    print(
        f'end-to-end sweep:     {n / t_full:12,.0f} configurations/s  ({full.evaluations} '
        f'solves, loaded and bias-only per curve and bias, in {t_full:.2f} s; '
        f'{(n / t_full) / rate_loop:,.0f} x the loop)'
    )
    print(
        f'batched vs loop on the subset: max relative difference of peak pressure '
        f'{diff.max():.2e} over {ok.sum()} converged configurations'
    )


if __name__ == '__main__':
    main()
