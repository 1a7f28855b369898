"""phrii-replay --lockstep answers every input once and in order, so two runs (one under
CPU load) give the same output bags message by message; ``phrii-replay compare`` passes
them and names the first difference of a changed golden. And the replay's failure paths:
each one line, nothing left running, nothing recorded lost."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.live import replay
from phrii_sim_node.live.compare import COMPARED, TOLERANCES, compare_bags

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
SESSION = REPO / 'bags' / 'session' / 'maestro_session'
JS, ST = 'sensor_msgs/msg/JointState', 'phrii_msgs/msg/StrapTension'


def _run(args: list[str], env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess:  # type: ignore[type-arg]
    return subprocess.run(
        [str(BIN / 'phrii-replay'), *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def _log_times(bag: Path) -> dict[str, list[int]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic in COMPARED]
        out: dict[str, list[int]] = {c.topic: [] for c in conns}
        for c, t, _ in r.messages(connections=conns):
            out[c.topic].append(t)
    return out


def _burn() -> list[subprocess.Popen]:  # type: ignore[type-arg]
    """A busy process beside the other pytest worker (this machine has two cores): the
    replay runs under load."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass'])]


#: PHRII_FAULTS_SLOW=1 also runs the replay under CPU load (two lockstep runs, about 15 s)
SLOW = os.environ.get('PHRII_FAULTS_SLOW') == '1'


@pytest.mark.skipif(not SLOW, reason='two lockstep runs, one under load: PHRII_FAULTS_SLOW=1')
def test_two_lockstep_runs_one_under_load_give_the_same_bag(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    a, b = tmp_path / 'a', tmp_path / 'b'
    args = [str(SESSION), '--lockstep', '--duration', '0.05']
    first = _run([*args, '-o', str(a)], ros_env)
    assert first.returncode == 0, first.stderr
    # 51 torques at 1 kHz and their tensions, each answered: none skipped or lost
    assert '51 torque inputs, 51 estimates (51 valid)' in first.stdout, first.stdout
    assert '0 skipped by the node, 0 lost' in first.stdout
    burners = _burn()
    try:
        second = _run([*args, '-o', str(b), '--compare', str(a)], ros_env)
    finally:
        for p in burners:
            p.kill()
            p.wait()
    assert second.returncode == 0, second.stderr
    assert f'{b} matches {a}' in second.stdout
    # not merely within tolerance: every field equal (the CDR bytes are not compared, as
    # their alignment padding is whatever the serialiser's buffer held), logged at the
    # same (sim) times
    assert compare_bags(b, a, {k: 0.0 for k in TOLERANCES}) == ''
    ra, rb = _log_times(a), _log_times(b)
    assert set(ra) == set(COMPARED) and ra == rb
    assert all(len(ra[t]) > 0 for t in COMPARED)
    stamps = ra['/phrii/relative_displacement']
    assert stamps == sorted(stamps) and len(set(stamps)) == 51  # in order, each once
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')]

    # a golden that differs in one pressure: named, exit 1
    golden = tmp_path / 'golden'
    st = bagio.read_streams(a, dict(COMPARED))
    with bagio.BagWriter(golden) as w:
        for topic, mt in COMPARED.items():
            for k, (m, t) in enumerate(zip(st[topic].msgs, st[topic].recv, strict=True)):
                if topic == '/phrii/pressure_map' and k == 7:
                    m.pressure = m.pressure.copy()
                    m.pressure[2] += 0.01  # [Pa], above the 1e-3 Pa tolerance
                w.write(topic, mt, m, round(t * 1e9))
    diff = compare_bags(a, golden)
    assert diff.startswith('/phrii/pressure_map[7].pressure[2]: '), diff
    proc = _run(['compare', str(a), str(golden)], ros_env)
    assert proc.returncode == 1 and 'pressure_map[7].pressure[2]' in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # within a stated tolerance it passes; a tolerance for no field is refused
    assert replay.main(['compare', str(a), str(golden), '--tol', 'pressure=0.1']) == 0
    assert replay.main(['compare', str(a), str(golden), '--tol', 'speed=1']) == 2


def test_a_node_that_cannot_start_is_named_and_nothing_is_left(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    out = tmp_path / 'out'
    proc = _run([str(SESSION), '-o', str(out), '--duration', '0.1', '--model', str(bad)], ros_env)
    assert proc.returncode == 1
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err
    # read by the replay before the node starts: named at once
    assert err.startswith(f'phrii-replay: Model config {bad} is not valid YAML'), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bad.yaml']


@pytest.mark.parametrize(
    ('out', 'match'),
    [
        ('{tmp}/missing/out', r'output folder .*/missing does not exist'),
        ('{tmp}/file/out', r'output folder .*/file is not a folder'),
        ('/sys/out', r'cannot write in output folder /sys: Operation not permitted'),
        ('{tmp}', r'output .* already exists; not overwriting'),
    ],
)
def test_output_location_is_checked_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], out: str, match: str
) -> None:
    import re

    (tmp_path / 'file').write_text('')
    assert replay.main([str(SESSION), '-o', out.format(tmp=tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(match, err), err


def test_empty_tension_topic_is_refused_before_playing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / 'empty'  # the tension topic is there, with no message
    with bagio.BagWriter(empty) as w:
        w.write(replay.TORQUE_TOPIC, JS, bagio.joint_state(1.0, ['index_mcp'], [0.1]), 10**9)
        w._writer.add_connection(replay.TENSION_TOPIC, ST, typestore=w._ts)
    assert replay.main([str(empty), '-o', str(tmp_path / 'o')]) == 1
    err = capsys.readouterr().err
    assert 'no messages on /maestro/strap_tension: no estimate could be valid' in err, err


def _children(pid: int) -> list[int]:
    text = Path(f'/proc/{pid}/task/{pid}/children').read_text()
    return [int(x) for x in text.split()]


def test_sigint_stops_the_node_and_keeps_the_partial_recording(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / 'out'
    proc = subprocess.Popen(
        [str(BIN / 'phrii-replay'), str(SESSION), '-o', str(out), '--rate', '0.5'],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # printed once the node answered the warm-up
        assert line.startswith('replaying'), line + (proc.stderr.read() if proc.stderr else '')
        kids = _children(proc.pid)
        assert kids, 'no sim_node child'
        time.sleep(1.0)  # let it record a little
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    assert 'interrupted (SIGINT); the partial recording is kept in ' in err
    kept = Path(err.strip().rsplit(' ', 1)[-1])
    assert kept.is_dir() and kept.parent.parent == tmp_path
    assert bagio.read_streams(
        kept, {'/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement'}
    )['/phrii/relative_displacement'].msgs
    assert not out.exists()
    for pid in kids:  # the node is gone (stopped and reaped by the replay)
        assert not Path(f'/proc/{pid}').exists(), f'sim_node {pid} outlived phrii-replay'


def _segments(path: Path, starts: tuple[float, ...], tension_lag: float = 0.0, n: int = 5) -> Path:
    """Segments of a strap tension (stamped ``tension_lag`` [s] before the segment) and
    ``n`` torques 10 ms apart at each start [s]: the stamps jump by seconds between
    segments (a bag cut from several recordings)."""
    with bagio.BagWriter(path) as w:
        for t0 in starts:
            te = bagio.strap_tension(
                t0 - tension_lag, ['proximal_strap', 'distal_strap'], [3.0, 4.0]
            )
            w.write(replay.TENSION_TOPIC, ST, te, int(t0 * 1e9))
            for i in range(n):
                t = t0 + 0.001 + 0.01 * i
                js = bagio.joint_state(t, ['index_mcp'], [0.05 + 0.01 * i])
                w.write(replay.TORQUE_TOPIC, JS, js, int(t * 1e9))
    return path


def test_lockstep_attached_to_a_node_on_a_late_sim_clock_across_stamp_jumps(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """--attach to a running sim_node on use_sim_time, whose /clock comes through a relay
    that holds it 50 ms, for two replays in a row. A session whose tension is stale:
    every estimate invalid, the replay fails and keeps the bag, the node runs on. Then
    a session whose stamps jump by 15 s (> max_stamp_lead 1 s): an input right after a
    jump would reach the node before its clock does and be rejected as far-future; the
    replay waits for the node to say it runs at the new time, so every input is
    answered once, in order, and every estimate is valid."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    late = '/phrii_test/clock_late'
    node_cmd = [str(BIN / 'sim_node'), '--ros-args', '-r', f'/clock:={late}']
    params = {'use_sim_time': 'true', 'ack_inputs': 'true', 'diagnostics_period': '0.25'}
    for k, v in params.items():  # as phrii-replay runs its own node
        node_cmd += ['-p', f'{k}:={v}']
    sim = subprocess.Popen(node_cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    rclpy.init()
    relay = rclpy.create_node('phrii_test_clock_relay')
    pub = relay.create_publisher(Clock, late, 10)
    relay.create_subscription(
        Clock, '/clock', lambda m: threading.Timer(0.05, pub.publish, [m]).start(), 10
    )
    ex = SingleThreadedExecutor()
    ex.add_node(relay)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    starts = (20.0, 35.0, 50.0, 65.0)
    try:
        stale = _segments(tmp_path / 'stale', (10.0,), tension_lag=9.0)
        proc = _run(
            [str(stale), '-o', str(tmp_path / 'stale_out'), '--lockstep', '--attach'], ros_env
        )
        assert proc.returncode == 1
        err = proc.stderr.strip()
        assert len(err.splitlines()) == 1 and 'Traceback' not in err
        assert 'all 5 estimates are invalid (first: strap tension stale' in err, err
        assert (tmp_path / 'stale_out').is_dir()  # the evidence is kept
        assert sim.poll() is None  # an attached node is not the replay's to stop

        bag = _segments(tmp_path / 'jumps', starts)
        proc = _run([str(bag), '-o', str(tmp_path / 'out'), '--lockstep', '--attach'], ros_env)
        assert proc.returncode == 0, proc.stderr
        n = len(starts) * 5
        assert f'{n} torque inputs, {n} estimates ({n} valid)' in proc.stdout, proc.stdout
        assert sim.poll() is None
    finally:
        ex.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        relay.destroy_node()
        rclpy.try_shutdown()
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=20)
    disp = bagio.read_streams(
        tmp_path / 'out', {'/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement'}
    )['/phrii/relative_displacement'].msgs
    stamps = [round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 6) for m in disp]
    assert stamps == [round(t0 + 0.001 + 0.01 * i, 6) for t0 in starts for i in range(5)]
    assert all(m.valid for m in disp), [m.reason for m in disp if not m.valid][:1]
