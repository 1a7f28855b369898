#!/usr/bin/env python3
"""Benchmark of the live node over real DDS (loopback, own domain), against a
pass-through node that only copies input to output over the same DDS (the floor).

For each input rate: input stamp -> output received latency (median, p99), inputs
skipped (inputs without an output) and the process CPU time per input. Prints the
ratios node / pass-through of the same run (latency, CPU per input), the share of
inputs answered, and the highest rate held with nothing skipped.

On a shared machine one run's ratio moves more than most changes do: ``--repeat N``
runs N node / pass-through pairs per rate, interleaved (pass-through, node, pass-through,
node, ...), prints each pair's ratios and then their median and range.
``--target NAME=CMD`` adds a node to compare (e.g. another checkout's ``sim_node``) in the
same interleaving; ``--only`` runs a subset of the targets; ``--subscribe-all`` also
subscribes to the pressure map, attachment pose and markers (the node builds those only
while someone subscribes).

    .venv/bin/python bench/bench_node.py [--rates 100 250 500 750 1000] [--seconds 3]
        [--repeat 3] [--only passthrough sim_node] [--threads] [--subscribe-all]
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def thread_seconds(pid: int) -> dict[str, float]:
    """User + system CPU time so far of each of a process's threads, summed per thread
    name [s] (Linux /proc; threads that ended are not counted)."""
    out: dict[str, float] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            stat = (task / 'stat').read_text()
        except OSError:  # the thread ended meanwhile
            continue
        name = stat[stat.index('(') + 1 : stat.rindex(')')]
        fields = stat.rsplit(')', 1)[1].split()
        t = (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
        out[name] = out.get(name, 0.0) + t
    return out


def run_one(
    cmd: list[str], rate: float, seconds: float, threads: bool = False, subscribe_all: bool = False
) -> tuple[float, float, int, int, float]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from phrii_msgs.msg import RelativeDisplacement, StrapTension

    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('phrii_bench')
    lat: list[float] = []
    got: set[int] = set()

    def on_out(data: bytes) -> None:
        # taken serialised: the arrival time is not that of this process converting the
        # message to Python, which differs between the targets (their outputs' sizes);
        # the header's stamp leads the CDR body, after the 4-byte encapsulation
        now = time.time()
        sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
        lat.append(now - (sec + 1e-9 * nanosec))
        got.add(sec * 1_000_000_000 + nanosec)

    node.create_subscription(
        RelativeDisplacement,
        '/phrii/relative_displacement',
        on_out,
        QoSProfile(depth=1000),
        raw=True,
    )
    # the node's own counters (sim_node only): what it received and what it skipped, so a
    # missing output can be told apart from an input lost before it reached the node
    diag: dict[str, int] = {}

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            vals = {kv.key: kv.value for kv in st.values}
            if 'skipped_inputs' in vals:
                diag['received'] = int(vals['torque_inputs'])
                diag['skipped'] = int(vals['skipped_inputs'])

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, QoSProfile(depth=10))
    if subscribe_all:  # a recorder or RViz beside the controller: the large outputs too
        from geometry_msgs.msg import PoseStamped
        from visualization_msgs.msg import MarkerArray

        from phrii_msgs.msg import PressureMap

        for typ, topic in (
            (PressureMap, '/phrii/pressure_map'),
            (PoseStamped, '/phrii/attachment_pose'),
            (MarkerArray, '/phrii/pressure_markers'),
        ):
            node.create_subscription(
                typ, topic, lambda _m: None, QoSProfile(depth=1000), raw=True
            )  # not converted: this process's load stays the same
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    tq = node.create_publisher(JointState, '/maestro/mcp_torque', qos)
    te = node.create_publisher(StrapTension, '/maestro/strap_tension', qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 60
        while (
            tq.get_subscription_count() == 0
            or node.count_publishers('/phrii/relative_displacement') == 0
        ):
            if time.monotonic() > deadline:
                raise RuntimeError('node did not come up')
            time.sleep(0.02)

        def stamp_now(msg) -> None:  # type: ignore[no-untyped-def]
            t = time.time()
            msg.header.stamp.sec = int(t)
            msg.header.stamp.nanosec = int((t - int(t)) * 1e9)

        def tension() -> None:
            s = StrapTension()
            stamp_now(s)
            s.name, s.tension = ['proximal_strap', 'distal_strap'], [5.0, 5.0]
            te.publish(s)

        # warm up (first solve is cold; discovery may drop the first messages)
        for _ in range(100):
            tension()
            j = JointState()
            stamp_now(j)
            j.name, j.effort = ['index_mcp'], [0.1]
            tq.publish(j)
            time.sleep(0.05)
            if len(got) > 3:
                break
        time.sleep(1.2)  # a diagnostics period: the counters before the run
        lat.clear()
        got.clear()
        before = dict(diag)
        sent: list[int] = []
        n = int(rate * seconds)
        cpu0 = cpu_seconds(proc.pid)
        per0 = thread_seconds(proc.pid) if threads else {}
        t0 = time.perf_counter()
        for i in range(n):
            due = t0 + i / rate
            # sleep, not spin: a busy loop would hold the GIL from the receiving thread
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            if i % max(1, int(rate / 100)) == 0:
                tension()
            j = JointState()
            stamp_now(j)
            j.name, j.effort = ['index_mcp'], [0.3 + 0.05 * np.sin(2 * np.pi * i / 1000.0)]
            sent.append(j.header.stamp.sec * 1_000_000_000 + j.header.stamp.nanosec)
            tq.publish(j)
        time.sleep(1.2)  # the last outputs and one more diagnostics period
        cpu = cpu_seconds(proc.pid) - cpu0
        if threads:
            per = thread_seconds(proc.pid)
            shares = sorted(((t - per0.get(k, 0.0), k) for k, t in per.items()), reverse=True)
            print(
                '    CPU per input by thread: '
                + ', '.join(f'{k} {1e6 * t / n:.0f} us' for t, k in shares if t > 0),
                flush=True,
            )
        skipped = len(set(sent) - got)
        a = np.array(lat) if lat else np.array([np.nan])
        if diag and before:
            node_sk = diag['skipped'] - before['skipped']
            # torque_inputs counts the inputs solved; a skipped one was received too
            recv = diag['received'] - before['received'] + node_sk
            print(
                f'    node counters: received {recv}/{n}, skipped by the node {node_sk}, '
                f'lost before the node {n - recv}',
                flush=True,
            )
        return float(np.median(a)), float(np.percentile(a, 99)), skipped, n, cpu / n
    finally:
        ex.shutdown()
        # the spin thread out of the executor before the node goes: destroying it while
        # a DDS listener is still being served can spin forever in Fast DDS
        th.join(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            print(f'{cmd[-1]} did not exit on SIGINT within 10 s; killed', flush=True)
            proc.kill()
            proc.wait()


def _spread(xs: list[float], fmt: str) -> str:
    """``median (min-max)`` of ``xs``."""
    return f'{np.median(xs):{fmt}} ({min(xs):{fmt}}-{max(xs):{fmt}})'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rates', type=float, nargs='+', default=[100.0, 250.0, 500.0, 750.0, 1000.0])
    ap.add_argument('--seconds', type=float, default=3.0)
    ap.add_argument(
        '--threads', action='store_true', help="also print each process's CPU per input by thread"
    )
    ap.add_argument(
        '--repeat', type=int, default=1, help='node / pass-through pairs per rate, interleaved'
    )
    ap.add_argument(
        '--target',
        action='append',
        default=[],
        metavar='NAME=CMD',
        help='another node to run in the same interleaving (CMD split on spaces)',
    )
    ap.add_argument('--only', nargs='+', metavar='NAME', help='run only these targets')
    ap.add_argument(
        '--subscribe-all',
        action='store_true',
        help='also subscribe to the pressure map, attachment pose and markers',
    )
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error('--repeat must be >= 1')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    targets = {
        'passthrough': [sys.executable, str(HERE / 'passthrough_node.py')],
        'sim_node': [str(BIN / 'sim_node')],  # uncertainty on (the default sources)
        'sim_node_nounc': [str(BIN / 'sim_node'), '--ros-args', '-p', "uncertainty:=''"],
    }
    for spec in args.target:
        name, sep, cmd = spec.partition('=')
        if not sep or not name or not cmd.split():
            ap.error(f'--target {spec!r}: expected NAME=CMD')
        targets[name] = cmd.split()
    if args.only:
        unknown = set(args.only) - set(targets)
        if unknown:
            ap.error(f'--only: unknown targets {sorted(unknown)} (known: {list(targets)})')
        targets = {k: v for k, v in targets.items() if k in args.only or k == 'passthrough'}
    Run = tuple[float, float, int, int, float]
    results: dict[str, dict[float, list[Run]]] = {k: {} for k in targets}
    for rate in args.rates:
        for rep in range(args.repeat):
            for name, cmd in targets.items():
                one = run_one(cmd, rate, args.seconds, args.threads, args.subscribe_all)
                results[name].setdefault(rate, []).append(one)
                med, p99, sk, n, cpu = one
                print(
                    f'{name:12s} {rate:6.0f} Hz: latency median {med * 1e3:6.2f} ms, '
                    f'p99 {p99 * 1e3:6.2f} ms, skipped {sk}/{n}, '
                    f'process CPU {cpu * 1e6:5.0f} us per input'
                    + (f' [run {rep + 1}/{args.repeat}]' if args.repeat > 1 else ''),
                    flush=True,
                )
    nodes = [k for k in targets if k != 'passthrough']
    for name in nodes:
        for rate in args.rates:
            pairs = list(zip(results[name][rate], results['passthrough'][rate], strict=True))
            r_med, r_p99, r_cpu, answered = [], [], [], []
            for rep, ((med, p99, sk, n, cpu), floor) in enumerate(pairs):
                r_med.append(med / floor[0])
                r_p99.append(p99 / floor[1])
                r_cpu.append(cpu / floor[4])
                answered.append(100.0 * (n - sk) / n)
                print(
                    f'ratio {name} / passthrough at {rate:.0f} Hz: latency median '
                    f'{r_med[-1]:.2f}x, p99 {r_p99[-1]:.2f}x; CPU per input '
                    f'{r_cpu[-1]:.2f}x; answered {answered[-1]:.1f}% '
                    f'(passthrough {100.0 * (floor[3] - floor[2]) / floor[3]:.1f}%)'
                    + (f' [pair {rep + 1}/{len(pairs)}]' if len(pairs) > 1 else '')
                )
            if len(pairs) > 1:
                print(
                    f'ratios {name} / passthrough at {rate:.0f} Hz over {len(pairs)} pairs, '
                    f'median (min-max): latency median {_spread(r_med, ".2f")}x, '
                    f'p99 {_spread(r_p99, ".2f")}x; CPU per input {_spread(r_cpu, ".2f")}x; '
                    f'answered {_spread(answered, ".1f")}%'
                )
    if 'sim_node' in results:
        held = [r for r in args.rates if all(x[2] == 0 for x in results['sim_node'][r])]
        print(
            f'highest rate held by sim_node with nothing skipped: '
            f'{max(held) if held else 0:.0f} Hz (of {args.rates})'
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
