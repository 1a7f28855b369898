"""The live node in its own process over real DDS: bag replay, exact agreement with the
offline model, and every bad input named on /diagnostics with the node still answering."""

from __future__ import annotations

import itertools
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.cli import sim as sim_cli
from phrii_sim_node.core.estimator import run
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.session import Protocol, Segment, Session, schedule, write_session_bag

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def small_session(path: Path, storage: str) -> int:
    proto = Protocol(
        (
            Segment('step', 0.2, 0.5, 3.0),
            Segment('ramp', -0.3, 1.0, 3.0),
            Segment('step', 0.0, 0.3, 6.0),
            Segment('ramp', 0.4, 0.5, 6.0),
        )
    )
    sched = schedule(proto, torque_rate=100.0, tension_rate=25.0, t0=100.0)
    write_session_bag(path, Session(sched), storage)
    return len(sched.t_torque)


@pytest.mark.parametrize('storage', ['bundled', 'sqlite3'])
def test_replay_gives_one_estimate_per_input_equal_to_offline(
    tmp_path: Path, storage: str, ros_env: dict[str, str]
) -> None:
    lockstep = storage == 'bundled'
    if lockstep:
        # the bundled (synthetic, mcap) session: its first 0.8 s, 1 kHz torque, in lockstep
        bag, n, rate, extra, t0, hz = (
            REPO / 'bags' / 'session' / 'maestro_session',
            801,
            '1.0',
            ['--duration', '0.8', '--lockstep'],
            1000.0,
            1000.0,
        )
    else:
        bag = tmp_path / 'session'
        n, rate, extra, t0, hz = small_session(bag, storage), '1.0', [], 100.0, 100.0
    out = tmp_path / 'estimates'
    env = dict(ros_env)
    env['PATH'] = f'{BIN}{os.pathsep}{env.get("PATH", "")}'
    proc = subprocess.run(
        [str(BIN / 'phrii-replay'), str(bag), '-o', str(out), '--rate', rate, *extra],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    # in lockstep every input is solved; in real time the node answers the newest when
    # inputs bunch up (an OS stall of the replayer or the node) and counts the rest as
    # skipped, so there every input is accounted for instead (a zero-skip check would be
    # a wall-clock assertion: it failed 2 runs in 8 on a quiet machine)
    got = re.search(r'(\d+) torque inputs, (\d+) estimates', proc.stdout)
    assert got is not None, proc.stdout
    assert int(got[1]) == n
    n_est = n if lockstep else int(got[2])
    assert int(got[2]) == n_est and n_est >= 0.95 * n, proc.stdout
    assert f'{n - n_est} skipped by the node, 0 lost' in proc.stdout
    st = bagio.read_streams(
        out,
        {
            '/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement',
            '/phrii/pressure_map': 'phrii_msgs/msg/PressureMap',
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
        },
    )
    disp = st['/phrii/relative_displacement'].msgs
    press = st['/phrii/pressure_map'].msgs
    assert len(disp) == n_est and len(press) == n_est
    assert all(m.valid for m in disp)
    # outputs carry the input stamps, in order, each input at most once (all in lockstep)
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in disp])
    k = np.rint((stamps - t0) * hz)
    np.testing.assert_allclose(stamps, t0 + k / hz, atol=1e-6)
    assert np.all(np.diff(k) >= 1) and k[0] >= 0 and k[-1] <= n - 1
    if lockstep:
        np.testing.assert_array_equal(k, np.arange(n))
    # the offline model on the same inputs
    m = compile_model(load_network(REPO / 'config' / 'maestro_index.yaml'))
    u = np.repeat(m.default_inputs()[None], n_est, axis=0)
    u[:, m.input_index('mcp_torque')] = [d.input_torque for d in disp]
    for j, s in enumerate(disp[0].strap_name):
        u[:, m.input_index(f'pretension:{s}')] = [d.strap_tension[j] for d in disp]
    offline = run(m, stamps, u)
    rot = np.array([[r.z for r in d.rotation] for d in disp])
    trans = np.array([[[t.x, t.y] for t in d.translation] for d in disp])
    np.testing.assert_allclose(rot, [o.estimate.rotation[:, 2] for o in offline], atol=1e-9)
    np.testing.assert_allclose(trans, [o.estimate.translation[:, :2] for o in offline], atol=1e-9)
    np.testing.assert_allclose(
        [p.pressure for p in press], [o.estimate.pressure for o in offline], rtol=1e-9, atol=1e-6
    )
    diag = st['/diagnostics'].msgs[-1].status[0]
    kv = {v.key: v.value for v in diag.values}
    assert kv['skipped_inputs'] == str(n - n_est) and kv['estimates'] == str(n_est)
    assert not (tmp_path / 'estimates').with_name('.estimates').exists()
    # phrii-sim summary on the recorded bag: the counts are the bag's
    text = sim_cli.summary(out, tmp_path / 'summary')
    assert f'{n_est} estimates (0 invalid), {n - n_est} inputs skipped by the node' in text
    assert (tmp_path / 'summary' / 'summary.md').read_text() == text
    assert (tmp_path / 'summary' / 'summary.png').read_bytes()[:4] == b'\x89PNG'


class LiveNode:
    """sim_node in a child process, and a probe node in this process."""

    def __init__(self, env: dict[str, str], ns: str = '') -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from phrii_msgs.msg import PressureMap, RelativeDisplacement, StrapTension

        self.proc = subprocess.Popen(
            [
                str(BIN / 'sim_node'),
                '--ros-args',
                '--params-file',
                str(REPO / 'config' / 'sim_node.yaml'),
                '-p',
                'tension_timeout:=1.0',
                '-p',
                'use_sim_time:=true',  # the probe publishes /clock: the latest input stamp
                '-p',
                # the stamps jump by seconds: /clock and an input, on two topics, may arrive
                # in either order, so a generous lead keeps each case's cause the same
                'max_stamp_lead:=100.0',
                '-p',
                'attachment:=phalanx_plate',  # its pose frame differs from the map's
                *(['-r', f'__ns:={ns}'] if ns else []),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        rclpy.init()
        self.node = rclpy.create_node('phrii_probe')
        self.disp: list[Any] = []
        self.press: list[Any] = []
        self.diag: list[Any] = []
        self.markers: list[Any] = []
        self.poses: list[Any] = []
        self.ns = ns
        self.node.create_subscription(
            RelativeDisplacement, f'{ns}/phrii/relative_displacement', self.disp.append, 100
        )
        self.node.create_subscription(
            PressureMap, f'{ns}/phrii/pressure_map', self.press.append, 100
        )
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 100)
        from geometry_msgs.msg import PoseStamped
        from visualization_msgs.msg import MarkerArray

        self.node.create_subscription(
            MarkerArray, f'{ns}/phrii/pressure_markers', self.markers.append, 10
        )
        self.node.create_subscription(
            PoseStamped, f'{ns}/phrii/attachment_pose', self.poses.append, 10
        )
        from rosgraph_msgs.msg import Clock

        self.clock_pub = self.node.create_publisher(Clock, '/clock', 10)
        self.Clock = Clock
        self.now = 0.0
        self.tq = self.node.create_publisher(JointState, f'{ns}/maestro/mcp_torque', 10)
        self.te = self.node.create_publisher(StrapTension, f'{ns}/maestro/strap_tension', 10)
        self.JointState, self.StrapTension = JointState, StrapTension
        ok = self.spin_until(
            lambda: (
                self.tq.get_subscription_count() > 0
                and self.te.get_subscription_count() > 0
                and self.node.count_publishers(f'{ns}/phrii/relative_displacement') > 0
            ),
            60,
        )
        assert ok, 'sim_node did not come up'

    def spin_until(self, cond: Any, timeout: float) -> bool:
        import rclpy

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.02)
        return bool(cond())

    def _stamp(self, msg: Any, t: float, clock: bool = True) -> None:
        """Stamp ``msg`` at ``t`` [s]; the node's sim clock follows the newest input (as in
        a replay) unless ``clock`` is false (an absurd stamp must not move it)."""
        msg.header.stamp.sec = math.floor(t)
        msg.header.stamp.nanosec = round((t - math.floor(t)) * 1e9)
        if clock and t > self.now:
            self.now = t
        self.publish_clock()

    def publish_clock(self) -> None:
        c = self.Clock()
        c.clock.sec = math.floor(self.now)
        c.clock.nanosec = round((self.now - math.floor(self.now)) * 1e9)
        self.clock_pub.publish(c)

    def tension(self, t: float, names: list[str], values: list[float]) -> None:
        m = self.StrapTension()
        self._stamp(m, t)
        m.name, m.tension = names, values
        self.te.publish(m)

    def torque(
        self,
        t: float,
        value: float,
        joint: str = 'index_mcp',
        retry: bool = False,
        clock: bool = True,
    ) -> Any:
        m = self.JointState()
        self._stamp(m, t, clock)
        m.name, m.effort = [joint, 'index_pip'], [value, 0.0]
        n = len(self.disp)
        for _ in range(10 if retry else 1):
            self.publish_clock()  # the first ones may be lost while discovery completes
            self.tq.publish(m)
            if self.spin_until(lambda: len(self.disp) > n, 2.0 if retry else 20.0):
                return self.disp[-1]
        raise AssertionError('no output for a torque input')

    def close(self) -> str:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()
        alive = self.proc.poll() is None
        self.proc.send_signal(signal.SIGINT)
        _, err = self.proc.communicate(timeout=20)
        assert alive, f'sim_node died: {err[-2000:]}'
        return err


def test_bad_inputs_are_named_and_the_node_keeps_answering(ros_env: dict[str, str]) -> None:
    live = LiveNode(ros_env)
    try:
        straps = ['proximal_strap', 'distal_strap']
        # the very first input may be lost while discovery completes: repeat it
        r = live.torque(1.0, 0.1, retry=True)
        assert not r.valid and 'no strap tension' in r.reason
        live.tension(1.0, straps, [3.0, 3.0])
        live.spin_until(lambda: False, 0.3)
        assert live.torque(1.01, 0.2).valid
        cases = [
            (lambda: live.torque(1.02, math.nan), 'not finite'),
            (lambda: live.torque(1.03, math.inf), 'not finite'),
            (lambda: live.torque(1.04, 3.0), 'beyond the limit'),
            (lambda: live.torque(1.00, 0.1), 'went backwards'),
            (lambda: live.torque(1.05, 0.1, joint='thumb_mcp'), 'does not carry the MCP joint'),
            (lambda: live.torque(9.0, 0.1), 'stale'),
            (lambda: live.torque(2.0**31 - 1, 0.1, clock=False), 'ahead of the node clock'),
        ]
        for act, reason in cases:
            out = act()
            assert not out.valid and reason in out.reason, (reason, out.reason)
            assert all(math.isfinite(x) for x in out.strap_tension) and math.isfinite(
                out.input_torque
            )
            assert len(out.translation) == 0  # no numbers in an invalid estimate
            assert list(out.untrusted_because) == [] and not out.uncertainty_trusted
            assert live.spin_until(
                lambda r=reason: any(r in st.message for d in live.diag for st in d.status), 5
            ), reason
        for names, values, reason in [
            (straps, [math.nan, 1.0], 'not finite'),
            (straps, [-2.0, 1.0], 'negative strap tension'),
            (['thumb_strap'], [2.0], 'unknown strap name'),
        ]:
            live.tension(9.5, names, values)
            assert live.spin_until(
                lambda r=reason: any(r in st.message for d in live.diag for st in d.status), 5
            ), reason
        live.tension(9.6, straps, [4.0, 4.0])
        live.spin_until(lambda: False, 0.3)
        good = live.torque(9.7, 0.3)
        assert good.valid and list(good.strap_tension) == [4.0, 4.0]
        assert (good.header.stamp.sec, good.header.stamp.nanosec) == (9, 700_000_000)  # exact
        assert live.spin_until(
            lambda: (
                bool(live.press)
                and live.press[-1].header.stamp.sec == 9
                and live.press[-1].header.stamp.nanosec == good.header.stamp.nanosec
            ),
            10,
        )
        press = live.press[-1]
        assert live.spin_until(lambda: bool(live.markers) and bool(live.poses), 10)
        marks = live.markers[-1].markers
        assert sum(mk.ns == 'phrii_pressure' for mk in marks) == len(press.name)  # one per site
        band = [mk for mk in marks if mk.ns == 'phrii_pressure_2sd']  # mean + 2 sd, translucent
        assert len(band) == len(press.name) and all(mk.color.a < 0.5 for mk in band)
        # the estimate carries its uncertainty (config/sim_node.yaml: priors, effects, map)
        assert len(good.translation_std) == len(good.translation) == 2
        assert all(v.x > 0.0 and v.y > 0.0 for v in good.translation_std)
        assert any(s.startswith('prior:') for s in good.uncertainty_sources)
        assert len(press.pressure_std) == len(press.name) == len(press.first_order)
        in_contact = [i for i, s in enumerate(press.state) if s == 0]
        assert all(press.pressure_std[i] > 0.0 for i in in_contact)
        assert press.peak_pressure_std > 0.0
        assert live.poses[-1].header.frame_id == 'proximal_phalanx'
        assert press.valid and all(math.isfinite(p) for p in press.pressure)
        assert all(np.isfinite([v.z for v in good.rotation]))
        # the next outputs keep their own frames (the valid messages are reused)
        again = live.torque(9.8, 0.2)
        assert again.valid and again.header.frame_id == 'metacarpal'
        assert list(again.reference_frame) == ['metacarpal', 'proximal_phalanx']
        assert live.spin_until(lambda: live.press[-1].header.stamp.nanosec == 800_000_000, 10)
        assert live.press[-1].header.frame_id == 'metacarpal'
        assert live.press[-1].peak_pressure != press.peak_pressure
        # why a band is not trusted (docs/live.md), the same in both messages: at the
        # operating point of 9.8 again its three-point check has run, and with the shipped
        # priors it names a skewed prior (the check runs in parts while no input waits:
        # the node is given the moment it takes)
        live.spin_until(lambda: False, 0.3)
        third = live.torque(9.9, 0.2)
        assert live.spin_until(lambda: live.press[-1].header.stamp.nanosec == 900_000_000, 10)
        p3 = live.press[-1]
        for m in (good, again, third, press, p3):
            assert m.uncertainty_trusted == (len(m.untrusted_because) == 0)
        assert list(p3.untrusted_because) == list(third.untrusted_because)
        why = list(third.untrusted_because)
        assert 'check_pending' not in why, why
        assert any(w.startswith('skewed:prior:') for w in why), why
        flags = {1: 'contact_transition', 2: 'slip_transition', 3: 'curve_kink'}
        for w in why:
            kind, _, name = w.partition(':')
            if kind in ('skewed', 'spread', 'solve_failed'):
                assert name in third.uncertainty_sources, w
            else:
                assert (kind in flags.values() and name in p3.name) or w == 'peak_ambiguous', w
        named = [f'{flags[f]}:{p3.name[i]}' for i, f in enumerate(p3.first_order) if f]
        assert named == [w for w in why if w.partition(':')[0] in flags.values()]
    finally:
        live.close()


def test_namespace_moves_every_topic_and_parameters_apply_or_refuse(
    ros_env: dict[str, str],
) -> None:
    """Topics are relative (``__ns`` moves them); a threshold set at run time is applied,
    a parameter that shapes the node as built is refused as read-only."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    live = LiveNode(ros_env, ns='/lab_a')
    try:
        straps = ['proximal_strap', 'distal_strap']
        live.torque(1.0, 0.1, retry=True)
        live.tension(1.0, straps, [3.0, 3.0])
        live.spin_until(lambda: False, 0.3)
        assert live.torque(1.01, 0.2).valid
        assert live.node.count_publishers('/phrii/relative_displacement') == 0
        client = live.node.create_client(SetParameters, '/lab_a/sim_node/set_parameters')
        assert client.wait_for_service(timeout_sec=20)

        def set_param(name: str, value: ParameterValue) -> Any:
            fut = client.call_async(
                SetParameters.Request(parameters=[Parameter(name=name, value=value)])
            )
            assert live.spin_until(fut.done, 20)
            return fut.result().results[0]

        ok = set_param(
            'max_torque', ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.15)
        )
        assert ok.successful
        out = live.torque(1.02, 0.2)
        assert not out.valid and 'beyond the limit' in out.reason
        refused = set_param(
            'mode', ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='dynamic')
        )
        assert not refused.successful and 'read-only' in refused.reason
        out_of_range = set_param(
            'max_torque', ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0)
        )
        assert not out_of_range.successful
        assert live.torque(1.03, 0.1).valid  # 0.15 N m still the limit, the node answering
    finally:
        live.close()


def test_burst_faster_than_solving_answers_newest_and_counts_skipped(
    ros_env: dict[str, str],
) -> None:
    """Inputs published back to back: bursts of ``max_backlog`` + 1 (the shipped 3) are
    answered in full and in order, none skipped; a longer burst, faster than the node
    solves, gives outputs each for a newer input than the one before (it never works
    through more than ``max_backlog``), the newest input is answered, and what was taken
    but not solved is counted as skipped."""
    live = LiveNode(ros_env)
    try:
        straps = ['proximal_strap', 'distal_strap']
        live.tension(1.0, straps, [3.0, 3.0])
        live.spin_until(lambda: False, 0.3)
        live.tension(1.0, straps, [3.0, 3.0])
        assert live.torque(1.001, 0.1, retry=True).valid
        live.tension(1.9, straps, [3.0, 3.0])
        live.spin_until(lambda: False, 0.3)
        # two inputs back to back (a controller's jitter): both answered, none skipped
        pair = [1.95, 1.9501]
        for t in pair:
            m = live.JointState()
            live._stamp(m, t)
            m.name, m.effort = ['index_mcp'], [0.2]
            live.tq.publish(m)
        want = {(1, round((t - 1.0) * 1e9)) for t in pair}
        assert live.spin_until(
            lambda: want <= {(d.header.stamp.sec, d.header.stamp.nanosec) for d in live.disp},
            20,
        ), 'an input of a back-to-back pair was skipped'
        # bursts of max_backlog + 1 back to back: the node has at most max_backlog
        # waiting when it takes the first, so all are solved, in order
        for k in range(3):
            burst = [1.96 + 0.005 * k + 1e-5 * i for i in range(4)]
            start = len(live.disp)
            for i, t in enumerate(burst):
                m = live.JointState()
                live._stamp(m, t)
                m.name, m.effort = ['index_mcp'], [0.2 + 0.01 * i]
                live.tq.publish(m)
            want = [(1, round((t - 1.0) * 1e9)) for t in burst]
            end = start + len(burst)
            assert live.spin_until(lambda e=end: len(live.disp) >= e, 20), (
                f'burst {k}: {len(live.disp) - start} of {len(burst)} answered'
            )
            got_b = [(d.header.stamp.sec, d.header.stamp.nanosec) for d in live.disp[start:]]
            assert got_b == want, f'burst {k} answered as {got_b}'
        # and none counted as skipped: the next periodic diagnostics after them
        seen0 = len(live.diag)

        def skipped_after(seen: int) -> int | None:
            for d in live.diag[seen:]:
                kv = {v.key: v.value for v in d.status[0].values}
                if 'skipped_inputs' in kv:
                    return int(kv['skipped_inputs'])
            return None

        assert live.spin_until(lambda: skipped_after(seen0) is not None, 10)
        assert skipped_after(seen0) == 0, skipped_after(seen0)
        first = len(live.disp)
        n = 300
        stamps = [2.0 + 1e-4 * i for i in range(n)]
        for i, t in enumerate(stamps):
            m = live.JointState()
            live._stamp(m, t)
            m.name, m.effort = ['index_mcp'], [0.1 + 0.3 * i / n]
            live.tq.publish(m)  # no spinning in between: as fast as Python publishes
        last = (2, round((stamps[-1] - 2.0) * 1e9))
        assert live.spin_until(
            lambda: any((d.header.stamp.sec, d.header.stamp.nanosec) == last for d in live.disp),
            20,
        ), 'the newest input was not answered'
        outs = live.disp[first:]
        got = [d.header.stamp.sec + 1e-9 * d.header.stamp.nanosec for d in outs]
        assert all(b > a for a, b in itertools.pairwise(got)), 'answered out of order'
        assert all(d.valid for d in outs)

        # the next periodic diagnostics after the newest input was answered
        seen = len(live.diag)

        def counters() -> dict[str, str] | None:
            for d in live.diag[seen:]:
                kv = {v.key: v.value for v in d.status[0].values}
                if 'skipped_inputs' in kv:
                    return kv
            return None

        assert live.spin_until(lambda: counters() is not None, 10)
        kv = counters()
        assert kv is not None
        skipped = int(kv['skipped_inputs'])
        # every burst input the node took was either answered or counted as skipped
        assert len(outs) + skipped <= n
        assert skipped > 0 and len(outs) < n, (skipped, len(outs))
    finally:
        live.close()


def test_hundreds_of_malformed_messages_leave_the_node_answering(
    ros_env: dict[str, str],
) -> None:
    """300 malformed inputs over real DDS (empty, duplicated and mismatched names, ragged
    lengths, non-finite values, absurd stamps): no output is valid on them, none carries
    a non-finite number, and a good input afterwards is answered valid."""
    live = LiveNode(ros_env)
    rng = np.random.default_rng(15)
    try:
        straps = ['proximal_strap', 'distal_strap']
        live.torque(1.0, 0.1, retry=True)  # the first inputs may be lost to discovery
        for _ in range(10):
            live.tension(1.0, straps, [3.0, 3.0])
            live.spin_until(lambda: False, 0.2)
            if live.torque(1.0, 0.1).valid:
                break
        assert live.disp[-1].valid
        first = len(live.disp)
        values = [math.nan, math.inf, -1.0, 1e9, 0.2]
        for i in range(300):
            t = 1.0 + 1e-3 * i + float(rng.choice([0.0, 1e7, -1e5]))
            names = list(rng.choice(['index_mcp', 'index_mcp', '', 'proximal_strap'], i % 4))
            # never as many values as names: each message is malformed, whatever else
            vals = [float(rng.choice(values)) for _ in range(len(names) + int(rng.integers(1, 3)))]
            if i % 2:
                m = live.StrapTension()
                m.name, m.tension = names, vals
                live._stamp(m, t, clock=False)
                live.te.publish(m)
            else:
                m = live.JointState()
                m.name, m.effort = names, vals
                live._stamp(m, t, clock=False)
                live.tq.publish(m)
        live.spin_until(lambda: False, 1.0)
        bad = live.disp[first:]
        assert bad and not any(d.valid for d in bad)
        assert all(math.isfinite(d.input_torque) for d in bad)
        assert all(math.isfinite(x) for d in bad for x in d.strap_tension)
        live.tension(1.5, straps, [3.0, 3.0])
        live.spin_until(lambda: False, 0.3)
        good = live.torque(1.5, 0.2)
        assert good.valid and list(good.strap_tension) == [3.0, 3.0]
    finally:
        live.close()


def test_a_tension_with_thousands_of_unknown_names_gives_short_throttled_reasons(
    ros_env: dict[str, str],
) -> None:
    """Through the real node: 50 StrapTension messages with 10 000 unknown names each, as
    fast as they go. Each reason names the first few and counts the rest (a status of a
    few hundred bytes, not 280 kB), and the same problem is reported at most every
    PROBLEM_PERIOD, so /diagnostics is not flooded."""
    live = LiveNode(ros_env)
    try:
        live.torque(1.0, 0.1, retry=True)
        live.spin_until(lambda: False, 1.1)  # past the log throttle of that warning
        names = [f'strap_{i}' for i in range(10_000)]
        for _ in range(50):
            live.tension(1.5, names, [1.0] * len(names))
        assert live.spin_until(
            lambda: any('unknown strap name' in st.message for d in live.diag for st in d.status),
            10,
        )
        live.spin_until(lambda: False, 0.5)
        problems = [st for d in live.diag for st in d.status if 'unknown strap name' in st.message]
        assert all(len(st.message) < 400 for st in problems), len(problems[0].message)
        assert 'and 9995 more' in problems[0].message, problems[0].message
        assert len(problems) <= 10, len(problems)  # one per PROBLEM_PERIOD at the most
    finally:
        log = live.close()
    lines = [ln for ln in log.splitlines() if 'unknown strap name' in ln]
    assert lines and max(len(ln) for ln in lines) < 500, max(len(ln) for ln in lines)
