# rclpy's Node and QoS API is not typed; the rest of the module is checked strictly.
# mypy: disable-error-code="no-untyped-call"
"""ROS 2 node: indentation sessions (live topics or a bag) into dorsum stiffness maps.

Thin: messages become arrays, `analysis.analyse` makes the map, the node
publishes it (phrii_msgs/StiffnessMap, transient local) and writes the YAML.
A session ends when neither topic has had a message for `session_timeout`
seconds, or, with `bag_path` set, at the end of the bag. Bad input is logged
and reported on /diagnostics; the node publishes nothing then and keeps spinning.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point as PointMsg
from geometry_msgs.msg import PoseStamped, WrenchStamped
from numpy.typing import NDArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from phrii_indentation.analysis import AnalysisConfig, Result, analyse
from phrii_indentation.bag_io import read_bag
from phrii_indentation.errors import AnalysisError, BagError, ConfigError, DataError
from phrii_indentation.params import PARAMS, Param, Value, config_from, describe
from phrii_indentation.stiffness_map import write_map
from phrii_indentation.streams import Streams, make_streams
from phrii_msgs.msg import StiffnessMap

NODE_PARAMS = (
    Param('bag_path', '', '', 'bag to process at start-up instead of subscribing (empty: live)'),
    Param(
        'output_path',
        'dorsum_stiffness_map.yaml',
        '',
        'YAML map to write per session; later sessions add _2, _3 (empty: do not write)',
    ),
    Param(
        'session_timeout', 2.0, 's', 'a session ends after this long without messages', 0.1, 3600.0
    ),
    Param('map_topic', 'stiffness_map', '', 'phrii_msgs/StiffnessMap output (transient local)'),
)
ERRORS = (BagError, DataError, AnalysisError, ConfigError, OSError)


def _descriptor(p: Param) -> ParameterDescriptor:
    # every parameter is read at start-up (topics, the analysis of every session): a set at
    # run time is refused as read-only rather than accepted and not used
    d = ParameterDescriptor(description=describe(p), read_only=True)
    if isinstance(p.default, float) and p.lo is not None and p.hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=p.lo, to_value=p.hi)]
    elif isinstance(p.default, int) and p.lo is not None and p.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=1)]
    return d


def to_msg(result: Result, stamp: object) -> StiffnessMap:
    """The map as phrii_msgs/StiffnessMap (SI units)."""
    msg = StiffnessMap()
    msg.header.stamp = stamp
    msg.header.frame_id = result.streams.pose_frame
    msg.k_indenter = float(result.config.k_indenter)
    msg.id = [p.id for p in result.points]
    msg.region = [p.region for p in result.points]
    msg.position = [
        PointMsg(x=float(p.position[0]), y=float(p.position[1]), z=float(p.position[2]))
        for p in result.points
    ]
    msg.stiffness_mean = [float(p.k_mean) for p in result.points]
    msg.stiffness_std = [float(p.k_std) for p in result.points]
    msg.n_repetitions = [p.n for p in result.points]
    return msg


class IndentationNode(Node):
    """Subscribes to the probe pose and force (or reads a bag), publishes stiffness maps."""

    def __init__(self) -> None:
        super().__init__('indentation_node')
        for p in (*PARAMS, *NODE_PARAMS):
            self.declare_parameter(p.name, p.default, _descriptor(p))
        self.values: dict[str, Value] = {}
        for p in (*PARAMS, *NODE_PARAMS):
            v = self.get_parameter(p.name).value
            self.values[p.name] = list(v) if isinstance(p.default, list) else v
        self.timeout = float(self.get_parameter('session_timeout').value)
        self.config: AnalysisConfig | None = None
        try:
            self.config = config_from(self.values)
        except ConfigError as err:  # keep running: each session reports it
            self.bad_config = str(err)
            self.get_logger().error(f'bad parameter: {err}')
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.map_pub = self.create_publisher(StiffnessMap, str(self.values['map_topic']), latched)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name='indentation_node: session',
            message='waiting for a session',
            hardware_id='phantom_nano17',
        )
        self.create_timer(1.0, self._publish_status)  # diagnostics repeat at 1 Hz
        self.sessions = 0
        self.pose: list[tuple[int, float, float, float]] = []
        self.wrench: list[tuple[int, float, float, float]] = []
        self.frames = ['', '']
        self.last_rx = 0.0
        bag = str(self.values['bag_path'])
        if bag:
            self.once = self.create_timer(0.05, lambda: self._replay(bag))
            return
        # Best effort matches both device drivers (best effort) and `ros2 bag play` (reliable).
        sensor = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(PoseStamped, str(self.values['pose_topic']), self._on_pose, sensor)
        self.create_subscription(
            WrenchStamped, str(self.values['wrench_topic']), self._on_wrench, sensor
        )
        self.create_timer(0.1, self._check_session_end)
        self.get_logger().info(
            f'listening on {self.values["pose_topic"]} and {self.values["wrench_topic"]}; a '
            f'session ends after {self.values["session_timeout"]} s without messages'
        )

    def _on_pose(self, msg: PoseStamped) -> None:
        s, p = msg.header.stamp, msg.pose.position
        self.pose.append((s.sec * 1_000_000_000 + s.nanosec, p.x, p.y, p.z))
        self.frames[0] = msg.header.frame_id
        self.last_rx = time.monotonic()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        s, f = msg.header.stamp, msg.wrench.force
        self.wrench.append((s.sec * 1_000_000_000 + s.nanosec, f.x, f.y, f.z))
        self.frames[1] = msg.header.frame_id
        self.last_rx = time.monotonic()

    def _check_session_end(self) -> None:
        if not (self.pose or self.wrench):
            return
        if time.monotonic() - self.last_rx < self.timeout:
            return
        pose, wrench = np.array(self.pose), np.array(self.wrench)
        self.pose, self.wrench = [], []
        self._session(lambda: self._live_streams(pose, wrench), 'live session')

    def _live_streams(self, pose: NDArray[np.float64], wrench: NDArray[np.float64]) -> Streams:
        topics = (str(self.values['pose_topic']), str(self.values['wrench_topic']))
        for name, a in zip(topics, (pose, wrench), strict=True):
            if len(a) < 2:
                msg = f'{name}: {len(a)} messages in the session, need at least 2'
                raise DataError(msg)
        return make_streams(
            pose[:, 0].astype(np.int64),
            pose[:, 1:],
            wrench[:, 0].astype(np.int64),
            wrench[:, 1:],
            pose_topic=topics[0],
            wrench_topic=topics[1],
            pose_frame=self.frames[0],
            wrench_frame=self.frames[1],
            source='live',
        )

    def _replay(self, bag: str) -> None:
        self.destroy_timer(self.once)
        self._session(
            lambda: read_bag(bag, str(self.values['pose_topic']), str(self.values['wrench_topic'])),
            f'bag {bag}',
        )

    def _session(self, load: Callable[[], Streams], what: str) -> None:
        """Analyse one session; on bad input log, report, publish nothing."""
        self.sessions += 1
        out = None
        try:
            if self.config is None:
                raise ConfigError(self.bad_config)
            result = analyse(load(), self.config)
            out = self._output_path()
            if out is not None:
                write_map(result, out)
        except ERRORS as err:
            self.get_logger().error(f'{what}: {err}')
            self._diagnose(DiagnosticStatus.ERROR, f'{what}: {err}', [])
            return
        except Exception as err:  # a bug must not take the node down with the session
            self.get_logger().error(f'{what}: unexpected {type(err).__name__}: {err}')
            self._diagnose(DiagnosticStatus.ERROR, f'{what}: internal error: {err}', [])
            return
        self.map_pub.publish(to_msg(result, self.get_clock().now().to_msg()))
        s = result.summary
        self.get_logger().info(
            f'{what}: {len(result.points)} points, {s["n_accepted"]} cycles used, '
            f'{s["n_rejected"]} rejected; map published' + (f', written to {out}' if out else '')
        )
        self._diagnose(
            DiagnosticStatus.OK,
            f'{what}: map of {len(result.points)} points',
            [
                ('points', len(result.points)),
                ('rejected_cycles', s['n_rejected']),
                ('output', out or ''),
            ],
        )

    def _output_path(self) -> Path | None:
        out = str(self.values['output_path'])
        if not out:
            return None
        path = Path(out)
        if self.sessions > 1:
            path = path.with_name(f'{path.stem}_{self.sessions}{path.suffix}')
        return path

    def _diagnose(self, level: bytes, message: str, values: list[tuple[str, object]]) -> None:
        self.status = DiagnosticStatus(
            level=level, name=self.status.name, message=message, hardware_id=self.status.hardware_id
        )
        self.status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        self._publish_status()

    def _publish_status(self) -> None:
        arr = DiagnosticArray(status=[self.status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = IndentationNode()
    except (KeyboardInterrupt, ExternalShutdownException):
        # stopped while starting (the node is on the graph before its interfaces exist)
        rclpy.try_shutdown()
        return 0
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # the signal shut the context down while the executor built its wait set: a stop
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
