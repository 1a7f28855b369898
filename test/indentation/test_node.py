"""The node as a real process over DDS on loopback: bag replay, live topics, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from phrii_indentation import synth

from .conftest import match_points
from .test_cli import check_contract

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from phrii_msgs.msg import StiffnessMap  # noqa: E402

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
DISCOVERY = 20.0  # [s] ample; loopback discovery takes about 2.5 s


@pytest.fixture(scope='module')
def node() -> Iterator[Any]:
    """An rclpy node in this test process, to talk to the node under test."""
    rclpy.init()
    n = rclpy.create_node('indentation_test_probe')
    yield n
    n.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture
def child_env(ros_env: dict[str, str]) -> dict[str, str]:
    env = dict(ros_env)
    # As after sourcing the venv: `ros2 run` executables use the python3 on PATH.
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    return env


def start(
    cmd: list[str], env: dict[str, str], tmp_path: Path, **params: object
) -> subprocess.Popen[str]:
    args = [f'{k}:={v}' for k, v in params.items()]
    ros_args = ['--ros-args'] + [x for a in args for x in ('-p', a)]
    log = (tmp_path / 'node.log').open('w')
    return subprocess.Popen(
        [*cmd, *ros_args], env=env, stdout=log, stderr=subprocess.STDOUT, text=True, cwd=tmp_path
    )


def stop(proc: subprocess.Popen[str]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


def wait_for(node: Any, done: Callable[[], bool], timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not done():
        if time.monotonic() > end:
            pytest.fail(f'timed out after {timeout} s waiting for {what}')
        rclpy.spin_once(node, timeout_sec=0.05)


def listen(node: Any, topic: str = '/stiffness_map') -> tuple[list[Any], list[Any], Any, Any]:
    maps: list[Any] = []
    diags: list[Any] = []
    s1 = node.create_subscription(StiffnessMap, topic, maps.append, LATCHED)
    s2 = node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    return maps, diags, s1, s2


def _check_msg(msg: Any, truth: dict[str, Any], doc: dict[str, Any]) -> None:
    assert msg.k_indenter == 2670.0
    assert list(msg.id) == [p['id'] for p in doc['points']]
    assert list(msg.region) == [p['region'] for p in doc['points']]
    np.testing.assert_allclose(
        msg.stiffness_mean, [p['k_dorsum_n_per_m']['mean'] for p in doc['points']], atol=0.01
    )
    assert list(msg.n_repetitions) == [p['k_dorsum_n_per_m']['n'] for p in doc['points']]
    for got, want in match_points(doc['points'], truth):
        assert got['k_dorsum_n_per_m']['mean'] == pytest.approx(
            want['k_dorsum_n_per_m']['mean'], rel=0.05
        )
        assert got['region'] == want['region']


def test_package_is_in_the_ament_index() -> None:
    from ament_index_python import get_package_prefix

    exe = Path(get_package_prefix('phrii_indentation')) / 'lib/phrii_indentation/indentation_node'
    assert exe.is_file() and os.access(exe, os.X_OK)


def test_bag_replay(
    node: Any, bag_factory: Callable[..., Path], child_env: dict[str, str], tmp_path: Path
) -> None:
    from ament_index_python import get_package_prefix

    bag = bag_factory('sqlite3', seed=21, n_along=2, n_repetitions=2)
    exe = Path(get_package_prefix('phrii_indentation')) / 'lib/phrii_indentation/indentation_node'
    out = tmp_path / 'map.yaml'
    maps, diags, *subs = listen(node, '/replay_map')
    proc = start(
        [str(exe)], child_env, tmp_path, bag_path=bag, output_path=out, map_topic='/replay_map'
    )
    try:
        wait_for(
            node,
            lambda: node.count_publishers('/replay_map') > 0 or proc.poll() is not None,
            DISCOVERY,
            'the node to come up',
        )
        wait_for(node, lambda: bool(maps) or proc.poll() is not None, 60.0, 'the map')
        assert proc.poll() is None, (tmp_path / 'node.log').read_text()
        check_contract(out)
        truth = yaml.safe_load(synth.truth_path(bag).read_text())
        _check_msg(maps[0], truth, yaml.safe_load(out.read_text()))
        wait_for(
            node,
            lambda: any(d.status[0].level == DiagnosticStatus.OK for d in diags),
            10.0,
            'an OK diagnostic',
        )
        # parameters are read at start: a set at run time is refused, not silently ignored
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = node.create_client(SetParameters, '/indentation_node/set_parameters')
        assert client.wait_for_service(timeout_sec=20)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=3000.0)
        fut = client.call_async(
            SetParameters.Request(parameters=[Parameter(name='k_indenter', value=value)])
        )
        wait_for(node, fut.done, 20.0, 'the parameter service')
        (res,) = fut.result().results
        assert not res.successful and 'read-only' in res.reason
        node.destroy_client(client)
    finally:
        assert stop(proc) == 0, (tmp_path / 'node.log').read_text()
        for s in subs:
            node.destroy_subscription(s)


def _publish(node: Any, pubs: tuple[Any, Any], session: synth.Session) -> None:
    """Publish a session in stamp order, about 5000 messages/s (the node keeps up)."""
    msgs = []
    for ns, v in zip(session.pose_ns.tolist(), session.pose.tolist(), strict=True):
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
        m.header.frame_id = 'phantom_base'
        m.pose.position.x, m.pose.position.y, m.pose.position.z = v[:3]
        m.pose.orientation.w = 1.0
        msgs.append((ns, 0, m))
    for ns, v in zip(session.wrench_ns.tolist(), session.wrench.tolist(), strict=True):
        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = divmod(ns, 10**9)
        w.header.frame_id = 'nano17'
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = v[:3]
        msgs.append((ns, 1, w))
    msgs.sort(key=lambda x: x[0])
    for i, (_, which, m) in enumerate(msgs):
        pubs[which].publish(m)
        if i % 100 == 99:
            time.sleep(0.02)


def test_live_sessions(node: Any, child_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / 'live.yaml'
    maps, diags, *subs = listen(node, '/live_map')
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = (
        node.create_publisher(PoseStamped, '/live/pose', reliable),
        node.create_publisher(WrenchStamped, '/live/wrench', reliable),
    )
    proc = start(
        [sys.executable, '-m', 'phrii_indentation.indentation_node'],
        child_env,
        tmp_path,
        pose_topic='/live/pose',
        wrench_topic='/live/wrench',
        output_path=out,
        session_timeout=1.0,
        map_topic='/live_map',
    )
    cfg = synth.SynthConfig(
        seed=22, n_along=1, n_repetitions=2, pose_rate=250.0, wrench_rate=250.0, move_time=0.5
    )
    session = synth.simulate(cfg)
    try:
        wait_for(
            node,
            lambda: all(p.get_subscription_count() > 0 for p in pubs) or proc.poll() is not None,
            DISCOVERY,
            'the node to subscribe',
        )
        wait_for(node, lambda: node.count_publishers('/live_map') > 0, DISCOVERY, 'map publisher')
        _publish(node, pubs, session)
        wait_for(node, lambda: bool(maps) or proc.poll() is not None, 30.0, 'the first map')
        assert proc.poll() is None, (tmp_path / 'node.log').read_text()
        check_contract(out)
        doc = yaml.safe_load(out.read_text())
        assert doc['source'] == 'live'
        _check_msg(maps[0], session.truth, doc)

        # A bad session (a NaN): logged and reported, nothing published, still running.
        short = {k: v[:500] for k, v in session.__dict__.items() if k != 'truth'}
        short['wrench'] = short['wrench'].copy()
        short['wrench'][10, 0] = np.nan
        diags.clear()
        _publish(node, pubs, synth.Session(**short, truth={}))
        wait_for(
            node,
            lambda: (
                any(d.status[0].level == DiagnosticStatus.ERROR for d in diags)
                or proc.poll() is not None
            ),
            30.0,
            'an ERROR diagnostic',
        )
        assert proc.poll() is None
        err = next(d.status[0] for d in diags if d.status[0].level == DiagnosticStatus.ERROR)
        assert 'non-finite value' in err.message and '/live/wrench' in err.message
        assert len(maps) == 1
        assert not (tmp_path / 'live_2.yaml').exists()

        # And the next good session gets a map of its own.
        _publish(node, pubs, session)
        wait_for(node, lambda: len(maps) == 2 or proc.poll() is not None, 30.0, 'the second map')
        check_contract(tmp_path / 'live_3.yaml')
    finally:
        assert stop(proc) == 0, (tmp_path / 'node.log').read_text()
        for p in pubs:
            node.destroy_publisher(p)
        for s in subs:
            node.destroy_subscription(s)


def test_bad_bag_keeps_the_node_running(
    node: Any, child_env: dict[str, str], tmp_path: Path
) -> None:
    out = tmp_path / 'map.yaml'
    maps, diags, *subs = listen(node, '/bad_map')
    proc = start(
        [sys.executable, '-m', 'phrii_indentation.indentation_node'],
        child_env,
        tmp_path,
        bag_path=tmp_path / 'missing',
        output_path=out,
        map_topic='/bad_map',
    )
    try:
        wait_for(
            node,
            lambda: (
                any(d.status[0].level == DiagnosticStatus.ERROR for d in diags)
                or proc.poll() is not None
            ),
            DISCOVERY + 10,
            'an ERROR diagnostic',
        )
        assert proc.poll() is None
        err = next(d.status[0] for d in diags if d.status[0].level == DiagnosticStatus.ERROR)
        assert 'no such file or directory' in err.message
        assert not maps and not out.exists()
        assert 'no such file or directory' in (tmp_path / 'node.log').read_text()
    finally:
        assert stop(proc) == 0
        for s in subs:
            node.destroy_subscription(s)
