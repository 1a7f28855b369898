#!/usr/bin/env python3
"""How long an arriving torque input can wait for sim_node's callback, with the
uncertainty's three-point check in parts between inputs (as the node runs it) and, in the
same run, with the check run whole after each refreshing estimate is published.

The node runs in this process on the shipped parameters, its displacement publisher
replaced (no DDS): per input, the solve and publish (a refresh's sensitivities
included), then the check. Parts: each part of the check is timed apart (an input that
comes meanwhile waits for one part at most); whole: the check is part of the input's
stretch. Inputs: the bench's 0.3 + 0.05 sin N m at 1 kHz stamps.

    bash scripts/setup.sh && .venv/bin/python bench/bench_check_parts.py [--n 3000]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def stretches(n: int, whole: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """Per input the solve-and-publish stretch [s] (with ``whole`` the check in it), the
    check's parts [s] (empty with ``whole``), and the refreshes."""
    import rclpy
    from builtin_interfaces.msg import Time
    from phrii_sim_node.live.sim_node import SimNode
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from phrii_msgs.msg import StrapTension

    # old stamps, judged against the node clock: long timeouts
    rclpy.init(args=['--ros-args', '-p', 'torque_timeout:=60.0', '-p', 'tension_timeout:=60.0'])
    node = SimNode()
    try:
        node.pub_disp.publish = lambda _data: None  # type: ignore[method-assign]
        prop = node.propagator
        assert prop is not None, 'the shipped parameters turn the uncertainty on'
        parts: list[float] = []
        refreshes = [0]
        step, start = prop.check_step, prop._start_check

        def timed_step() -> bool:
            t = time.perf_counter()
            ran = step()
            parts.append(time.perf_counter() - t)
            return ran

        def counted_start(*args: object) -> None:
            refreshes[0] += 1
            start(*args)  # type: ignore[arg-type]

        prop.check_step = timed_step  # type: ignore[method-assign]
        prop._start_check = counted_start  # type: ignore[method-assign]
        t0 = node.get_clock().now().nanoseconds * 1e-9 - 30.0
        stamp = Time(sec=int(t0), nanosec=int(t0 % 1.0 * 1e9))
        names = ['proximal_strap', 'distal_strap']
        tension = StrapTension(name=names, tension=[5.0, 5.0])
        tension.header.stamp = stamp
        node._on_tension(tension)
        out = []
        for k in range(n):
            t = t0 + 1e-3 * (k + 1)
            js = JointState(
                name=['index_mcp'], effort=[0.3 + 0.05 * math.sin(2 * math.pi * k / 1e3)]
            )
            js.header.stamp = Time(sec=int(t), nanosec=int(t % 1.0 * 1e9))
            data = bytes(serialize_message(js))
            a = time.perf_counter()
            node._solve_and_publish(data)
            if whole:
                prop.finish_check()
            out.append(time.perf_counter() - a)
            if not whole:
                node._idle()
        assert node.live.counters.invalid == 0, node.live.counters.last_problem
        skip = n // 6  # the first inputs: warm-up
        return np.array(out[skip:]), np.array([] if whole else parts), refreshes[0]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=3000, help='inputs per variant')
    args = ap.parse_args()
    for name, whole in (('parts', False), ('whole', True)):
        s, p, refreshes = stretches(args.n, whole)
        line = (
            f'{name:5s}: solve and publish{" and check" if whole else ""}: median '
            f'{np.median(s) * 1e6:5.0f} us, p99 {np.percentile(s, 99) * 1e6:5.0f} us, max '
            f'{s.max() * 1e6:5.0f} us; {refreshes} refreshes'
        )
        if len(p):
            line += (
                f'; {len(p)} check parts: median {np.median(p) * 1e6:4.0f} us, p99 '
                f'{np.percentile(p, 99) * 1e6:4.0f} us, max {p.max() * 1e6:5.0f} us'
            )
        print(line, flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
