"""Live interface estimation node beside the Maestro controller.

``ros2 run phrii_sim_node sim_node``

Subscribes to the commanded MCP torque and the strap tension, publishes one
estimate per torque message: relative displacement of the attachments, the
pressure map, the attachment pose and pressure markers, and diagnostics. The
physics and every input check live in the ROS-free core (:mod:`.live`); this
module only converts messages.

Rates: ``phrii/relative_displacement`` one per torque input (first, as serialized
bytes of a template filled in place); ``phrii/pressure_map`` and
``phrii/attachment_pose`` (and TF) per input while subscribed, thinned to
``pressure_map_period`` and ``pose_period`` of input stamps (0: every estimate);
``phrii/pressure_markers`` at most every ``marker_period`` (wall clock);
``/diagnostics`` a summary every ``diagnostics_period`` and a problem status per bad
input, the same problem at most every ``PROBLEM_PERIOD``. An estimate that refreshed
the uncertainty's sensitivities is published with ``uncertainty_trusted`` false
(``untrusted_because``: ``check_pending``), and so is each estimate after it until the
nonlinearity check of those sensitivities has run: in parts (a source's two solves each,
then the verdict), one whenever no torque input is waiting (:meth:`SimNode._idle`).
``untrusted_because`` is the last field of both estimate messages, so an untrusted
estimate is its template's bytes with that field's strings appended
(:meth:`Template.data_with`).
"""

from __future__ import annotations

import gc
import math
import os
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped, Vector3
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from phrii_msgs.msg import PressureMap, RelativeDisplacement, StrapTension

from ..core.errors import ConfigError, InputError, SolverError
from ..core.estimator import Mode
from ..core.model import compile_model
from ..core.uncertainty import (
    Propagator,
    Settings,
    Uncertainty,
    build_sources,
    nominal_overrides,
)
from ..io.bags import typestore
from ..io.cdr import Reader, Template, Unsupported
from ..io.config import default_model_config, load_network
from ..io.errors import one_line
from ..io.stiffness_map import read_map_mean, read_map_spread
from .logic import LiveConfig, LiveEstimator, Result, check_joint_state, rate

RCLError = _rclpy.RCLError

PARAMS: dict[str, tuple[Any, str, tuple[Any, Any] | None]] = {
    # name: (default, description with unit, range)
    'model_config': ('', 'network YAML file; empty: the shipped config/maestro_index.yaml', None),
    'dorsum_map': (
        '',
        'stiffness map YAML (phrii-indentation) to calibrate the dorsal tissue; empty: none',
        None,
    ),
    'mode': (
        'quasi_static',
        'quasi_static (warm-started steady state) or dynamic (implicit steps)',
        None,
    ),
    'mcp_joint': ('index_mcp', 'joint name whose effort [N m] is the MCP torque', None),
    'torque_input': ('mcp_torque', 'model input driven by the MCP torque', None),
    'max_torque': (
        1.0,
        '|MCP torque| accepted [N m]; larger inputs give an invalid estimate',
        (0.0, 10.0),
    ),
    'max_tension': (200.0, 'largest plausible strap tension [N]', (0.0, 1000.0)),
    'max_rotation_deg': (
        30.0,
        'an attachment rotated further than this [deg] was not held: invalid estimate',
        (0.0, 180.0),
    ),
    'tension_timeout': (
        0.5,
        'strap tension older than this (node clock, sim time under use_sim_time) is stale [s]',
        (0.0, 60.0),
    ),
    'torque_timeout': (
        0.5,
        'torque input older than this (node clock) when taken is stale [s]',
        (0.0, 60.0),
    ),
    'max_stamp_lead': (
        1.0,
        'an input stamped further ahead of the node clock is implausible and rejected [s]',
        (0.0, 3600.0),
    ),
    'frame_id': ('metacarpal', 'frame of the pressure map and markers (the ground bone)', None),
    'attachment': ('metacarpal_plate', 'attachment whose pose is published', None),
    'diagnostics_period': (1.0, 'period of the diagnostics summary [s]', (0.01, 60.0)),
    'pressure_color_max': (1.5e5, 'pressure shown red in the markers [Pa]', (1.0, 1e7)),
    'marker_period': (
        0.033,
        'shortest interval between pressure-marker arrays [s] (RViz/Foxglove; 0: every estimate)',
        (0.0, 10.0),
    ),
    'pressure_map_period': (
        0.0,
        'shortest interval of input stamps between pressure maps [s] (0: every estimate)',
        (0.0, 10.0),
    ),
    'pose_period': (
        0.0,
        'shortest interval of input stamps between attachment poses and their TF [s] '
        '(0: every estimate)',
        (0.0, 10.0),
    ),
    'input_depth': (10, 'queue depth of the input subscriptions (sensor-data QoS)', (1, 1000)),
    'max_backlog': (
        3,
        'torque inputs that may wait while one is solved and are still solved in arrival '
        'order; with more waiting the node goes to the newest and counts the others as '
        'skipped (0: always the newest)',
        (0, 1000),
    ),
    'uncertainty': (
        'priors,effects,map,inputs',
        "sources propagated to each estimate's standard deviations, comma separated: priors "
        "(the network's priors), effects (an augmented effect's ci95), map (the dorsum map's "
        'standard error), inputs (torque_std, tension_std); empty: off',
        None,
    ),
    'torque_std': (0.0, 'standard deviation of the MCP torque input [N m]', (0.0, 10.0)),
    'tension_std': (0.0, 'standard deviation of each strap tension input [N]', (0.0, 100.0)),
    'ack_inputs': (
        False,
        'publish each strap tension input taken on /phrii/input_ack and the node clock after '
        'each /clock on /phrii/clock_ack (phrii-replay --lockstep)',
        None,
    ),
}


#: parameters applied when set at run time (``ros2 param set``); the others are read-only
RUNTIME = (
    'max_torque',
    'max_tension',
    'max_rotation_deg',
    'tension_timeout',
    'torque_timeout',
    'max_stamp_lead',
    'pressure_color_max',
    'marker_period',
    'pressure_map_period',
    'pose_period',
    'max_backlog',
)
#: of those, the ones the live logic's config holds
_LIVE_FIELDS = RUNTIME[:6]


#: shortest interval between two /diagnostics statuses of the same problem [s]
PROBLEM_PERIOD = 0.1
#: how long the node goes by what it last learned of the large outputs' subscribers [s]
#: (asking the middleware costs microseconds per topic and input)
LISTENERS_PERIOD = 0.05
_DISP_TYPE = 'phrii_msgs/msg/RelativeDisplacement'
_PRESS_TYPE = 'phrii_msgs/msg/PressureMap'
#: the estimates' field of reasons a band is not trusted (Uncertainty.untrusted_because),
#: and its entry for a valid estimate without standard deviations while uncertainty is on
UNTRUSTED = 'untrusted_because'
PROPAGATION_FAILED = 'propagation_failed'


@dataclass(frozen=True)
class _Layout:
    """A torque input's layout, and where its stamp and MCP effort are [bytes]."""

    reader: Reader
    stamp_at: int
    effort_at: int


@dataclass
class _Out:
    """A serialized output message and writable views of its numbers."""

    template: Template
    sec: np.ndarray  # (1,) header.stamp.sec
    nanosec: np.ndarray  # (1,) header.stamp.nanosec
    views: dict[str, np.ndarray]

    def data(self, why: tuple[str, ...]) -> bytes:
        """The message to publish, with ``why`` as its ``untrusted_because`` (empty: the
        template's own)."""
        return self.template.data_with(UNTRUSTED, why) if why else self.template.data()


def _vectors(t: Template, name: str, n: int) -> np.ndarray:
    """(n, 3) view of a sequence of Vector3 or Point in ``t``."""
    if n == 0:
        return np.zeros((0, 3))
    return t.view(f'{name}[0].x', 3 * n).reshape(n, 3)


def _due(last: float, t: float, period: float) -> bool:
    """An output thinned to ``period`` [s] of input stamps is due at stamp ``t`` (also
    when the stamps went back: a rolled-back step)."""
    return period <= 0.0 or not 0.0 <= t - last < period


def _quat_from_rotvec(r: np.ndarray) -> tuple[float, float, float, float]:
    angle = float(np.linalg.norm(r))
    if angle < 1e-15:
        return 0.0, 0.0, 0.0, 1.0
    ax = r / angle
    s = math.sin(angle / 2.0)
    return float(ax[0] * s), float(ax[1] * s), float(ax[2] * s), math.cos(angle / 2.0)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__('sim_node')
        p = {name: self._declare(name, *spec) for name, spec in PARAMS.items()}
        path = Path(p['model_config']) if p['model_config'] else default_model_config()
        mode = str(p['mode'])
        if mode not in ('quasi_static', 'dynamic'):
            msg = f'parameter mode: quasi_static or dynamic, got {mode!r}'
            raise ConfigError(msg)
        net = load_network(path)
        # the priors' nominals, and the map's calibration where a map is given
        k_map = read_map_mean(str(p['dorsum_map'])) if p['dorsum_map'] else None
        overrides = nominal_overrides(net, k_map)
        self.model = compile_model(net, overrides)
        self.propagator = self._propagator(p)
        if p['torque_input'] not in self.model.input_names:
            names = list(self.model.input_names)
            msg = f'parameter torque_input: {p["torque_input"]!r} not in {names}'
            raise ConfigError(msg)
        cfg = LiveConfig(
            mode=Mode(mode),
            max_torque=float(p['max_torque']),
            tension_timeout=float(p['tension_timeout']),
            max_tension=float(p['max_tension']),
            torque_input=str(p['torque_input']),
            max_rotation_deg=float(p['max_rotation_deg']),
            torque_timeout=float(p['torque_timeout']),
            max_stamp_lead=float(p['max_stamp_lead']),
            mcp_joint=str(p['mcp_joint']),
        )
        self.live = LiveEstimator(self.model, cfg)
        self.frame = str(p['frame_id'])
        if p['attachment'] not in self.model.attachment_names:
            names = list(self.model.attachment_names)
            msg = f'parameter attachment: "{p["attachment"]}" not in {names}'
            raise ConfigError(msg)
        self.att = self.model.attachment_names.index(str(p['attachment']))
        self.color_max = float(p['pressure_color_max'])
        self.marker_period = float(p['marker_period'])
        self._last_marker = -math.inf
        self._last_warning = -math.inf
        self._last_problem, self._last_problem_t = '', -math.inf
        self._reference_frames = [self.model.bone_names[b] for b in self.model.attachment_bone]
        self.press_period = float(p['pressure_map_period'])
        self.pose_period = float(p['pose_period'])
        self._last_press = self._last_pose = -math.inf
        self.max_backlog = int(p['max_backlog'])
        self._listeners_until = -math.inf
        self._listeners = (False, False, False)
        self._fielddefs = typestore().fielddefs
        self._torque_layout: _Layout | None = None
        self._templates()
        self._last_valid_stamp: float | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f'model {path} ({self.model.network.name}), mode {mode}'
            + (f', dorsum calibrated to {p["dorsum_map"]}' if k_map is not None else '')
        )

        in_qos = QoSProfile(depth=int(p['input_depth']))
        in_qos.reliability = qos_profile_sensor_data.reliability
        in_qos.history = qos_profile_sensor_data.history
        in_qos.durability = qos_profile_sensor_data.durability
        if in_qos.reliability != ReliabilityPolicy.BEST_EFFORT:
            in_qos.reliability = ReliabilityPolicy.BEST_EFFORT
        out_qos = QoSProfile(depth=100)
        self.pub_disp = self.create_publisher(
            RelativeDisplacement, 'phrii/relative_displacement', out_qos
        )
        self.pub_press = self.create_publisher(PressureMap, 'phrii/pressure_map', out_qos)
        self.pub_pose = self.create_publisher(PoseStamped, 'phrii/attachment_pose', out_qos)
        self.pub_mark = self.create_publisher(MarkerArray, 'phrii/pressure_markers', out_qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', out_qos)
        self.tf = self._tf_broadcaster()
        # lockstep replay: a strap tension gives no estimate, so it is answered here
        # (frame_id: '' when taken, else why it was rejected)
        self.pub_ack = (
            self.create_publisher(Header, 'phrii/input_ack', out_qos) if p['ack_inputs'] else None
        )
        if p['ack_inputs']:
            # and each /clock message with the node clock once it came (stamp) and
            # max_stamp_lead (frame_id, [s]): the replay publishes an input stamped ahead
            # of the clock by more than that only once the node runs at the input's time
            self.pub_clock_ack = self.create_publisher(Header, 'phrii/clock_ack', out_qos)
            self.create_subscription(ClockMsg, '/clock', self._ack_clock, QoSProfile(depth=10))

        # One thread. The executor hands over the inputs in arrival order (the events
        # executor: one queue; the classic one: tensions first, as created first). A
        # torque callback takes every torque message already waiting and solves them in
        # arrival order while at most max_backlog wait; with more, it goes to the newest
        # and counts the others as skipped. Before solving a torque it took itself, it
        # takes the waiting tensions (applied). So the node never queues without bound
        # and never falls behind by more than max_backlog inputs, without a second thread
        # competing for the GIL.
        self._tension_sub = self.create_subscription(
            StrapTension, 'maestro/strap_tension', self._on_tension, in_qos
        )
        self._torque_sub = self.create_subscription(
            JointState, 'maestro/mcp_torque', self._on_torque, in_qos, raw=True
        )
        # health reports keep coming on the steady clock, also under use_sim_time while
        # no /clock is published (a paused replay)
        self.create_timer(
            float(p['diagnostics_period']),
            self._diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )

    def _declare(self, name: str, default: Any, desc: str, rng: tuple[Any, Any] | None) -> Any:
        """Declare one parameter with its range; a bad value is one ConfigError line."""
        # thresholds are applied when set at run time; the rest shape the node as built
        d = ParameterDescriptor(description=desc, read_only=name not in RUNTIME)
        if rng is not None and isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=rng[0], to_value=rng[1])]
        elif rng is not None and isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=rng[0], to_value=rng[1], step=1)]
        kind = {bool: 'true or false', int: 'an integer', float: 'a number like 1.0', str: 'text'}
        want = kind[type(default)] + (f' in [{rng[0]:g}, {rng[1]:g}]' if rng else '')
        try:
            return self.declare_parameter(name, default, d).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            msg = f'parameter {name}: expected {want} ({desc}); {err.args[0]}'
            raise ConfigError(msg) from err

    def _propagator(self, p: dict[str, Any]) -> Propagator | None:
        """The uncertainty propagation the ``uncertainty`` parameter asks for (None: off)."""
        names = {s.strip() for s in str(p['uncertainty']).split(',') if s.strip()}
        unknown = names - {'priors', 'effects', 'map', 'inputs'}
        if unknown:
            known = 'priors, effects, map, inputs'
            msg = f'parameter uncertainty: unknown sources {sorted(unknown)} ({known})'
            raise ConfigError(msg)
        if not names:
            return None
        spread = (
            read_map_spread(str(p['dorsum_map'])) if 'map' in names and p['dorsum_map'] else None
        )
        inputs = 'inputs' in names
        settings = Settings(
            priors='priors' in names,
            effects='effects' in names,
            map=spread,
            torque_std_nm=float(p['torque_std']) if inputs else 0.0,
            tension_std_n=float(p['tension_std']) if inputs else 0.0,
        )
        sources = build_sources(self.model, settings)
        # the nonlinearity check (two solves per source) runs in parts between inputs
        # (_idle), after the estimate that refreshed the sensitivities is published; the
        # estimates until it is done are not trusted
        return Propagator(self.model, sources, defer_check=True) if sources.sources else None

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Apply run-time thresholds (their ranges are checked by rclpy before this;
        read-only parameters never reach here)."""
        live: dict[str, Any] = {p.name: float(p.value) for p in params if p.name in _LIVE_FIELDS}
        if live:
            self.live.config = replace(self.live.config, **live)
        for prm in params:
            if prm.name == 'pressure_color_max':
                self.color_max = float(prm.value)
            elif prm.name == 'marker_period':
                self.marker_period = float(prm.value)
            elif prm.name == 'pressure_map_period':
                self.press_period = float(prm.value)
            elif prm.name == 'pose_period':
                self.pose_period = float(prm.value)
            elif prm.name == 'max_backlog':
                self.max_backlog = int(prm.value)
        return SetParametersResult(successful=True)

    def _now(self) -> float | None:
        """The node clock [s]; None under use_sim_time until a /clock message came."""
        clock = self.get_clock()
        handle = clock.handle  # the clock's own reading, without building a Time per input
        with handle:
            ns = handle.get_now().nanoseconds
        if ns == 0 and isinstance(clock, ROSClock) and clock.ros_time_is_active:
            return None
        return ns * 1e-9

    def _warn_throttled(self, text: str) -> None:
        """At most one warning a second. rclpy's own throttle inspects the caller's frame
        on every call (about 0.1 ms), too slow for a stream of bad inputs at 1 kHz."""
        now = time.monotonic()
        if now - self._last_warning >= 1.0:
            self._last_warning = now
            self.get_logger().warning(text)

    def _tf_broadcaster(self) -> Any:
        try:
            from tf2_ros import TransformBroadcaster  # stock Jazzy; not in the PyPI wheels
        except ImportError:
            return None
        return TransformBroadcaster(self)

    # ------------------------------------------------------------ inputs

    @staticmethod
    def _take_one(sub: Any, raw: bool = False) -> Any:
        """The oldest message received by ``sub`` and not yet taken (None: none);
        ``raw``: as serialised bytes (cheap to take: only the one kept is deserialised)."""
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, raw)
        return None if got is None else got[0]

    @classmethod
    def _take_waiting(cls, sub: Any, raw: bool = False) -> list[Any]:
        """Messages already received by ``sub`` and not yet taken, oldest first."""
        out: list[Any] = []
        while (got := cls._take_one(sub, raw)) is not None:
            out.append(got)
        return out

    def _on_torque(self, data: bytes) -> None:
        # Inputs waiting while one is solved (a controller's jitter, a pause of the
        # machine) are solved in arrival order while at most max_backlog wait; with more,
        # the node is behind, so it goes straight to the newest and counts the rest.
        # Torques are taken serialised: the ones skipped cost no conversion, and one laid
        # out as the last good one is read at its offsets (_solve_and_publish). Once none
        # waits, the uncertainty check runs in parts until one comes (_idle).
        pending: deque[bytes] = deque((data,))
        handed = True  # the executor's: the tensions that came before it are applied
        while pending:
            pending.extend(self._take_waiting(self._torque_sub, raw=True))
            if not handed or len(pending) > 1:
                for t_msg in self._take_waiting(self._tension_sub):
                    self._on_tension(t_msg)
            handed = False
            if len(pending) > 1 + self.max_backlog:
                self.live.counters.skipped += len(pending) - 1
                newest = pending.pop()
                pending.clear()
                pending.append(newest)
            self._solve_and_publish(pending.popleft())
            if not pending and (waiting := self._idle()) is not None:
                pending.append(waiting)

    def _idle(self) -> bytes | None:
        """While no torque input waits: the parts of a deferred uncertainty check, one at a
        time (``Propagator.check_step``: a source's two solves, or the verdict), so that
        an input that comes meanwhile waits for one part at most. Returns that input
        (None: the check is done, or there is none). Under a lockstep replay
        (``ack_inputs``) the parts all run at once, as an input there is published only
        once the last is answered: so which estimates say ``check_pending`` does not
        depend on the machine's timing, and two runs give the same bag."""
        prop = self.propagator
        lockstep = self.pub_ack is not None
        while prop is not None and prop.check_pending:
            waiting: bytes | None = None if lockstep else self._take_one(self._torque_sub, True)
            if waiting is not None:
                return waiting
            try:
                prop.check_step()
            except Exception as err:  # a part that raises drops the check, never the node
                self._warn_throttled(f'uncertainty check failed: {err}')
        return None

    def _solve_and_publish(self, data: bytes) -> None:
        fast = self._torque_layout
        if fast is not None and fast.reader.same(data):
            # the names, and the lengths of position, velocity and effort, are those of
            # an input already checked: only its stamp and the MCP effort are new
            sec, nanosec = struct.unpack_from('<iI', data, fast.stamp_at)
            (torque,) = struct.unpack_from('<d', data, fast.effort_at)
            stamp = Time(sec=sec, nanosec=nanosec)
            result = self.live.torque(sec + 1e-9 * nanosec, torque, self._now())
        else:
            msg = deserialize_message(data, JointState)
            stamp = msg.header.stamp
            result = self.live.joint_state(
                stamp.sec + 1e-9 * stamp.nanosec,
                msg.name,
                msg.effort,
                self._now(),
                msg.position,
                msg.velocity,
            )
            self._learn_layout(data, msg)
        try:
            self._publish(result, stamp)
        except Exception as err:
            if rclpy.ok():
                self.get_logger().error(f'publishing failed: {err}')

    def _learn_layout(self, data: bytes, msg: JointState) -> None:
        """Keep the layout of a well-formed torque input that carries the MCP joint, so
        that the next ones laid out alike are read without decoding."""
        j = self.live.config.mcp_joint
        names = list(msg.name)
        if check_joint_state(names, msg.effort, msg.position, msg.velocity) or j not in names:
            return
        try:
            reader = Reader(data, 'sensor_msgs/msg/JointState', self._fielddefs)
            _, effort_at = reader.offset('effort', names.index(j))
            _, stamp_at = reader.offset('header.stamp.sec')
        except (Unsupported, KeyError, IndexError):
            return
        self._torque_layout = _Layout(reader, stamp_at, effort_at)

    def _on_tension(self, msg: StrapTension) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        reason = self.live.tension(stamp, msg.name, msg.tension.tolist(), self._now())
        if self.pub_ack is not None:
            self.pub_ack.publish(Header(stamp=msg.header.stamp, frame_id=reason))
        if reason:
            self._warn_throttled(f'strap tension rejected: {reason}')
            self._problem_diagnostic(reason)

    def _ack_clock(self, _msg: ClockMsg) -> None:
        # rclpy's time source has its own /clock subscription, which may take the message
        # after this one: the replay then sends the clock again
        lead = repr(self.live.config.max_stamp_lead)
        self.pub_clock_ack.publish(Header(stamp=self.get_clock().now().to_msg(), frame_id=lead))

    # ------------------------------------------------------------ outputs

    def _templates(self) -> None:
        """The valid outputs as serialized messages, built once with the fields that never
        change (names, frames, sequence lengths); each estimate only writes its numbers
        into them, through numpy views, and publishes the bytes (rclpy publishes a
        ``bytes`` as serialized CDR). Two of each: with the standard deviations, and
        with them empty (uncertainty off, or not propagated for this estimate)."""
        m = self.model
        a, u = len(m.attachment_names), m.n_sites
        defs = self._fielddefs
        sources = [] if self.propagator is None else list(self.propagator.sources.names)
        # no standard deviations while uncertainty is on: the propagation failed
        failed = [PROPAGATION_FAILED] if sources else []

        def disp_template(std: bool) -> _Out:
            msg = RelativeDisplacement()
            msg.header.frame_id = self.frame
            msg.valid = True
            msg.strap_name = list(m.strap_names)
            msg.strap_tension = [0.0] * len(m.strap_names)
            msg.link = list(m.attachment_names)
            msg.reference_frame = self._reference_frames
            msg.translation = [Vector3() for _ in range(a)]
            msg.rotation = [Vector3() for _ in range(a)]
            msg.uncertainty_sources = sources
            msg.untrusted_because = [] if std else failed
            if std:
                msg.translation_std = [Vector3() for _ in range(a)]
                msg.rotation_std = [Vector3() for _ in range(a)]
            t = Template(serialize_message(msg), _DISP_TYPE, defs)
            views = {
                'translation': _vectors(t, 'translation', a),
                'rotation': _vectors(t, 'rotation', a),
                'input_torque': t.view('input_torque'),
                'strap_tension': t.view('strap_tension'),
                'uncertainty_trusted': t.view('uncertainty_trusted'),
            }
            if std:
                views['translation_std'] = _vectors(t, 'translation_std', a)
                views['rotation_std'] = _vectors(t, 'rotation_std', a)
            return _Out(t, t.view('header.stamp.sec'), t.view('header.stamp.nanosec'), views)

        def press_template(std: bool) -> _Out:
            msg = PressureMap()
            msg.header.frame_id = self.frame
            msg.valid = True
            msg.name = list(m.site_names)
            msg.position = [Point() for _ in range(u)]
            msg.pressure = msg.normal_force = msg.tangential_force = [0.0] * u
            msg.state = bytes(u)
            msg.uncertainty_sources = sources
            msg.untrusted_because = [] if std else failed
            if std:
                msg.pressure_std = msg.normal_force_std = [0.0] * u
                msg.first_order = bytes(u)
            t = Template(serialize_message(msg), _PRESS_TYPE, defs)
            keys = ['pressure', 'normal_force', 'tangential_force', 'state', 'peak_pressure']
            keys += ['uncertainty_trusted']
            if std:
                keys += ['pressure_std', 'normal_force_std', 'peak_pressure_std', 'first_order']
                keys += ['peak_ambiguous']
            views = {k: t.view(k) for k in keys}
            views['position'] = _vectors(t, 'position', u)
            return _Out(t, t.view('header.stamp.sec'), t.view('header.stamp.nanosec'), views)

        self._disp_out = disp_template(False)
        self._press_out = press_template(False)
        self._disp_out_std = disp_template(True) if self.propagator is not None else None
        self._press_out_std = press_template(True) if self.propagator is not None else None

    def _publish(self, r: Result, stamp: Any) -> None:
        if r.estimate is not None:
            self._publish_valid(r, stamp)
            return
        disp = RelativeDisplacement()
        disp.header.stamp = stamp  # exactly the input's stamp
        disp.header.frame_id = self.frame
        disp.input_torque = float(r.torque)
        disp.strap_name = list(self.model.strap_names)
        disp.strap_tension = [float(x) for x in r.tension]
        press = PressureMap()
        press.header = disp.header
        disp.valid = press.valid = False
        disp.reason = press.reason = r.reason
        self.pub_disp.publish(disp)
        if self.pub_press.get_subscription_count():
            self.pub_press.publish(press)
        self._warn_throttled(f'no estimate: {r.reason}')
        self._problem_diagnostic(r.reason)

    def _publish_valid(self, r: Result, stamp: Any) -> None:
        # the displacement goes out first: it is what the controller side waits for
        e = r.estimate
        assert e is not None
        unc = self._uncertainty(r)
        out = self._disp_out if unc is None or self._disp_out_std is None else self._disp_out_std
        v = out.views
        out.sec[0], out.nanosec[0] = stamp.sec, stamp.nanosec  # exactly the input's stamp
        v['translation'][:] = e.translation
        v['rotation'][:] = e.rotation
        v['input_torque'][0] = r.torque
        v['strap_tension'][:] = r.tension
        why = () if unc is None else unc.untrusted_because
        if unc is not None and 'translation_std' in v:
            v['translation_std'][:] = unc.translation_std
            v['rotation_std'][:] = unc.rotation_std
            v['uncertainty_trusted'][0] = not why
        self.pub_disp.publish(out.data(why))
        # the other outputs are built only while someone subscribes (a recorder, RViz),
        # and at most once per their period of input stamps
        now = time.monotonic()
        press, pose, mark = self._listening(now)
        t = r.stamp
        if press and _due(self._last_press, t, self.press_period):
            self._last_press = t
            self._publish_pressure(e, unc, stamp)
        if pose and _due(self._last_pose, t, self.pose_period):
            self._last_pose = t
            self._publish_pose(e, stamp)
        if mark and now - self._last_marker >= self.marker_period:
            self._last_marker = now
            self._publish_markers(stamp, e, unc)

    def _listening(self, now: float) -> tuple[bool, bool, bool]:
        """Whether the pressure map, the pose (or TF) and the markers have subscribers,
        asked of the middleware at most every ``LISTENERS_PERIOD`` [s] of ``now``
        (monotonic)."""
        if now >= self._listeners_until:
            self._listeners_until = now + LISTENERS_PERIOD
            self._listeners = (
                self.pub_press.get_subscription_count() > 0,
                self.tf is not None or self.pub_pose.get_subscription_count() > 0,
                self.pub_mark.get_subscription_count() > 0,
            )
        return self._listeners

    def _publish_pressure(self, e: Any, unc: Uncertainty | None, stamp: Any) -> None:
        out = self._press_out if unc is None or self._press_out_std is None else self._press_out_std
        v = out.views
        out.sec[0], out.nanosec[0] = stamp.sec, stamp.nanosec
        v['position'][:] = e.site_position
        v['pressure'][:] = e.pressure
        v['normal_force'][:] = e.normal_force
        v['tangential_force'][:] = e.tangential_force
        v['state'][:] = e.state
        v['peak_pressure'][0] = e.peak_pressure
        why = () if unc is None else unc.untrusted_because
        if unc is not None and 'pressure_std' in v:
            v['pressure_std'][:] = unc.pressure_std
            v['normal_force_std'][:] = unc.normal_force_std
            v['peak_pressure_std'][0] = unc.peak_pressure_std
            v['first_order'][:] = unc.site_first_order
            v['peak_ambiguous'][0] = unc.peak_ambiguous
            v['uncertainty_trusted'][0] = not why
        self.pub_press.publish(out.data(why))

    def _publish_pose(self, e: Any, stamp: Any) -> None:
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self._reference_frames[self.att]
        t = e.translation[self.att]
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in t)
        q = _quat_from_rotvec(e.rotation[self.att])
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        self.pub_pose.publish(pose)
        if self.tf is not None:
            from geometry_msgs.msg import TransformStamped

            tfm = TransformStamped()
            tfm.header = pose.header
            tfm.child_frame_id = f'{self.model.attachment_names[self.att]}_estimate'
            (
                tfm.transform.translation.x,
                tfm.transform.translation.y,
                tfm.transform.translation.z,
            ) = (float(v) for v in t)
            tfm.transform.rotation = pose.pose.orientation
            self.tf.sendTransform(tfm)

    def _uncertainty(self, r: Result) -> Uncertainty | None:
        """First-order standard deviations of the estimate just made (None: off, or the
        propagation failed, which is reported and leaves the estimate itself valid)."""
        if self.propagator is None or r.estimate is None:
            return None
        eq = self.live.est.last
        if eq is None:
            return None
        dt = None if self._last_valid_stamp is None else r.stamp - self._last_valid_stamp
        self._last_valid_stamp = r.stamp
        try:
            return self.propagator.update(eq, r.estimate, dt if dt and dt > 0 else None)
        except (InputError, SolverError, ConfigError) as err:
            self._warn_throttled(f'uncertainty not propagated: {err}')
            return None

    def _publish_markers(self, stamp: Any, e: Any, unc: Uncertainty | None = None) -> None:
        # markers are for people: at controller rates they are thinned to marker_period
        header = Header(stamp=stamp, frame_id=self.frame)
        arr = self._markers(header, e.site_position, e.pressure)
        if unc is not None:  # the band: a translucent cylinder to mean + 2 sd
            band = self._markers(
                header,
                e.site_position,
                e.pressure + 2.0 * unc.pressure_std,
                'phrii_pressure_2sd',
            )
            for mk in band.markers:
                mk.scale.x = mk.scale.y = 0.011
                mk.color.a = 0.25
            arr.markers += band.markers
        self.pub_mark.publish(arr)

    def _markers(
        self, header: Any, pos: np.ndarray, pressure: np.ndarray, ns: str = 'phrii_pressure'
    ) -> MarkerArray:
        arr = MarkerArray()
        for i, (p, pr) in enumerate(zip(pos, pressure, strict=True)):
            mk = Marker()
            mk.header = header
            mk.header.frame_id = self.frame
            mk.ns = ns
            mk.id = i
            mk.type = Marker.CYLINDER
            mk.action = Marker.ADD
            mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = (float(v) for v in p)
            mk.pose.orientation.w = 1.0
            mk.scale.x = mk.scale.y = 0.008
            mk.scale.z = 0.001 + 0.01 * min(1.0, float(pr) / self.color_max)
            c = min(1.0, max(0.0, float(pr) / self.color_max))
            mk.color = ColorRGBA(r=c, g=0.2, b=1.0 - c, a=0.9)
            arr.markers.append(mk)
        return arr

    def _status(self, level: bytes, message: str, values: dict[str, str]) -> DiagnosticArray:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus()
        st.level = level
        st.name = 'phrii/sim_node'
        st.hardware_id = self.model.network.name
        st.message = message
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr.status = [st]
        return arr

    def _problem_diagnostic(self, reason: str) -> None:
        # a stream of bad inputs gives at most PROBLEM_PERIOD's rate of statuses; a new
        # reason goes out at once (the counts say how many there were)
        now = time.monotonic()
        if reason == self._last_problem and now - self._last_problem_t < PROBLEM_PERIOD:
            return
        self._last_problem, self._last_problem_t = reason, now
        c = self.live.counters
        self.pub_diag.publish(
            self._status(
                DiagnosticStatus.WARN,
                reason,
                {
                    'cause': reason,
                    'invalid_outputs': str(c.invalid),
                    'rejected_tension': str(c.rejected_tension),
                },
            )
        )

    def _diagnostics(self) -> None:
        c = self.live.counters
        now = self._now()
        ages = self.live.ages(now) if now is not None else (None, None)
        st = np.array(c.solve_times) * 1e3 if c.solve_times else np.zeros(1)
        ok, message = c.end_period()
        if now is None:
            ok, message = False, 'node clock not running: use_sim_time without /clock'
        values = {
            'torque_rate_hz': f'{rate(c.torque_arrivals):.1f}',
            'tension_rate_hz': f'{rate(c.tension_arrivals):.1f}',
            'torque_stamp_age_s': 'none' if ages[0] is None else f'{ages[0]:.3f}',
            'tension_stamp_age_s': 'none' if ages[1] is None else f'{ages[1]:.3f}',
            'solve_time_median_ms': f'{float(np.median(st)):.3f}',
            'solve_time_max_ms': f'{float(st.max()):.3f}',
            'torque_inputs': str(c.torque_inputs),
            'tension_inputs': str(c.tension_inputs),
            'estimates': str(c.estimates),
            'invalid_outputs': str(c.invalid),
            'skipped_inputs': str(c.skipped),
            'rejected_tension': str(c.rejected_tension),
            'last_problem': '' if ok else message,
            'problems_total': str(c.problems_total),
        }
        values.update({f'problems_{k}': str(v) for k, v in c.problems.items()})
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        self.pub_diag.publish(self._status(level, message, values))


def make_executor() -> Any:
    """rclpy's events executor (C++ event queue, several times less overhead per callback
    than the Python wait-set loop) where available, as in Jazzy's rclpy >= 7.1;
    PHRII_EXECUTOR=single selects the classic SingleThreadedExecutor."""
    if os.environ.get('PHRII_EXECUTOR', 'events') != 'single':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def spin(node: Node) -> None:
    """Spin ``node`` on :func:`make_executor` until shutdown, then destroy it and shut
    rclpy down. Short spins, so SIGINT/SIGTERM (rclpy's handlers shut the context down)
    end the loop with either executor."""
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
        # the signal shut the context down while the executor built its wait set: a stop
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()


def main(args: list[str] | None = None) -> int:
    try:
        rclpy.init(args=args)
    except RCLError as err:  # a malformed --ros-args rule or params file
        print(f'sim_node: cannot start: {one_line(err)}', file=sys.stderr, flush=True)
        return 2
    try:
        node = SimNode()
    except ConfigError as err:
        print(f'sim_node: {one_line(err)}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        # stopped while starting (the node is on the graph before its publishers exist)
        rclpy.try_shutdown()
        return 0
    except RCLError:
        if rclpy.ok():
            raise
        # a signal shut the context down while the node was being built: a stop, not a
        # failure (rclpy's handler invalidates the context; the next create_* raises)
        rclpy.try_shutdown()
        return 0
    # what was built so far (the model, rclpy, numpy, the message templates) lives as
    # long as the node: out of the collector's reach, so a collection at 1 kHz only
    # walks what the inputs allocate (a full one otherwise walks every object built)
    gc.freeze()
    spin(node)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
