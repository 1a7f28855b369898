#!/usr/bin/env python3
"""Benchmark of the model core on the shipped Maestro network (ratios in one run).

* warm-started steady-state solve, as the live node does at 1 kHz (torque changes
  a little between inputs): median and p99 per solve;
* baseline: reaching the same steady state by integrating from rest with
  scipy.integrate.solve_ivp(RK45) (the explicit dynamics of Eq. 1), and the ratio;
* one backward-Euler dynamic step of 1 ms (dynamic mode): median;
* ``--uncertainty``: the estimator step with and without first-order uncertainty
  (core/uncertainty.py, the map, priors and input noise on), interleaved in one run,
  and the ratio.

    bash scripts/setup.sh && .venv/bin/python bench/bench_core.py [--n 2000] [--uncertainty]

(run against the installed package, which carries the compiled kernel; from the source
tree without it, the numpy reference backend is timed and the header says so)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.calibration import overrides_from_map
from phrii_sim_node.core.estimator import Estimator
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.solvers import implicit_step, pack, simulate, solve_steady, unpack
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.stiffness_map import read_map_spread

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=2000, help='warm-started solves to time')
    ap.add_argument('--uncertainty', action='store_true', help='time the uncertainty mode')
    args = ap.parse_args()
    if args.uncertainty:
        return bench_uncertainty(args.n)
    m = compile_model(load_network(ROOT / 'config' / 'maestro_index.yaml'))
    pre = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}
    rest = solve_steady(m, m.inputs(pre))
    eq = solve_steady(m, m.inputs({**pre, 'mcp_torque': 0.3}), guess=rest)
    # 1 kHz-like input: a slow sine around 0.3 N m
    times = []
    for i in range(args.n):
        u = m.inputs({**pre, 'mcp_torque': 0.3 + 0.05 * np.sin(2 * np.pi * i / 1000.0)})
        t0 = time.perf_counter()
        eq = solve_steady(m, u, guess=eq)
        times.append(time.perf_counter() - t0)
    t = np.array(times)
    med, p99 = float(np.median(t)), float(np.percentile(t, 99))
    # the live node's path: Estimator (secant-predicted warm start, history, outputs)
    est = Estimator(m)
    est.step(0.0, m.inputs({**pre, 'mcp_torque': 0.3}))
    est_times, iters = [], []
    for i in range(1, args.n):
        u = m.inputs({**pre, 'mcp_torque': 0.3 + 0.05 * np.sin(2 * np.pi * i / 1000.0)})
        t0 = time.perf_counter()
        st_ = est.step(i * 1e-3, u)
        est_times.append(time.perf_counter() - t0)
        iters.append(st_.equilibrium.iterations)
    te = np.array(est_times)

    u = m.inputs({**pre, 'mcp_torque': 0.3})
    target = solve_steady(m, u, guess=eq)
    x0 = pack(m, rest.q, np.zeros_like(rest.q), rest.history)
    t0 = time.perf_counter()
    tr = simulate(m, x0, 1.0, u, method='RK45', rtol=1e-6, atol=1e-9)
    t_ivp = time.perf_counter() - t0
    err = float(np.abs(unpack(m, tr.x[-1])[0] - target.q).max())

    st = solve_steady(m, u, guess=eq)
    st.v = np.zeros_like(st.q)
    steps = []
    for i in range(300):
        uu = m.inputs({**pre, 'mcp_torque': 0.3 + 0.05 * np.sin(2 * np.pi * i / 1000.0)})
        t0 = time.perf_counter()
        st = implicit_step(m, uu, st, 1e-3)
        steps.append(time.perf_counter() - t0)
    step_med = float(np.median(steps))

    path = f'{m.backend.value} backend'
    print(f'phrii core benchmark (Maestro network, 16 DOF, 6 rigid constraints; {path})')
    print(
        f'  warm-started steady state: median {med * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us '
        f'(targets 200 / 500 us)'
    )
    print(
        f'  estimator step as in sim_node (predicted warm start + outputs): median '
        f'{np.median(te) * 1e6:.0f} us, p99 {np.percentile(te, 99) * 1e6:.0f} us, '
        f'{np.mean(iters):.2f} Newton iterations'
    )
    print(
        f'  baseline solve_ivp(RK45) from rest, 1 s: {t_ivp:.2f} s, {tr.n_steps} steps, '
        f'final |q - q_steady| = {err:.1e} m'
    )
    print(f'  ratio baseline / steady solve: {t_ivp / med:.0f}x (target >= 1000x)')
    print(f'  implicit dynamic step (1 ms): median {step_med * 1e6:.0f} us (target 200 us)')
    return 0


def bench_uncertainty(n: int) -> int:
    """Estimator steps on the calibrated model, alone and followed by the propagator's
    update, alternating per input in the same run (same machine load for both)."""
    net = load_network(ROOT / 'config' / 'maestro_index.yaml')
    spread = read_map_spread(ROOT / 'config' / 'dorsum_map_example.yaml')
    m = compile_model(net, overrides_from_map(net, spread.k_mean_n_per_m))
    srcs = un.build_sources(m, un.Settings(map=spread, torque_std_nm=0.02, tension_std_n=0.3))
    prop = un.Propagator(m, srcs)
    pre = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}
    plain, with_unc = Estimator(m), Estimator(m)
    for e in (plain, with_unc):
        e.step(0.0, m.inputs({**pre, 'mcp_torque': 0.3}))
    # wall time per input, and the thread's CPU time (on a shared machine the wall clock
    # also counts time the process waited for a core; the CPU time does not)
    t_plain, t_unc, c_plain, c_unc, t_refresh = [], [], [], [], []
    for i in range(1, n):
        u = m.inputs({**pre, 'mcp_torque': 0.3 + 0.05 * np.sin(2 * np.pi * i / 1000.0)})
        c0, t0 = time.thread_time(), time.perf_counter()
        plain.step(i * 1e-3, u)
        t_plain.append(time.perf_counter() - t0)
        c_plain.append(time.thread_time() - c0)
        before = prop.sensitivity
        c0, t0 = time.thread_time(), time.perf_counter()
        st = with_unc.step(i * 1e-3, u)
        prop.update(st.equilibrium, st.estimate, 1e-3)
        t_unc.append(time.perf_counter() - t0)
        c_unc.append(time.thread_time() - c0)
        if prop.sensitivity is not before:
            t_refresh.append(c_unc[-1] - c_plain[-1])
    print(f'phrii uncertainty benchmark ({m.backend.value} backend, sources {list(srcs.names)})')
    for clock, a, b in (('wall', t_plain, t_unc), ('cpu', c_plain, c_unc)):
        ta, tb = np.array(a), np.array(b)
        for name, t in (('estimator step', ta), ('step + uncertainty', tb)):
            print(
                f'  {clock} {name}: median {np.median(t) * 1e6:.1f} us, mean '
                f'{t.mean() * 1e6:.1f} us, p99 {np.percentile(t, 99) * 1e6:.1f} us'
            )
        print(
            f'  {clock} ratio median {np.median(tb) / np.median(ta):.3f}, mean '
            f'{tb.mean() / ta.mean():.3f} (target <= 1.25)'
        )
    extra = f', ~{np.median(t_refresh) * 1e6:.0f} us CPU each (median)' if t_refresh else ''
    print(f'  {len(t_refresh)} refreshes in {n - 1} inputs{extra}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
