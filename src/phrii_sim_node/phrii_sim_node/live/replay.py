"""``phrii-replay BAG``: play a recorded session onto the live topics, run (or attach
to) the live node, and record every output into a new bag.

The session is read with rosbags (mcap or sqlite3); messages go out in bag order
with their recorded header stamps, and the node runs on sim time that the replay
publishes on ``/clock`` (the newest input stamp). ``--rate`` plays at that factor of
real time (the node skips what it cannot keep up with, and the counts are printed);
``--lockstep`` publishes each input once the previous one is answered (and, after a
stamp jump, once the node says its clock reached the input's stamp), so every input is
answered once and in order and two runs give the same estimates on any machine under
any load. ``phrii-replay compare OUT GOLDEN`` checks an output against
a golden bag within stated tolerances. The node runs in its own process, which never
outlives the replay; the output bag is written under a temporary name beside the
output and renamed when complete, and an existing path is never overwritten.

The recording is flushed to disk in small chunks as it goes (every 64 KiB or 0.5 s), so a
replay killed outright (SIGKILL, the OOM killer, a power loss) leaves its hidden folder
``.OUT.rec-PID-*`` beside the output with what was written; the next replay into the same
output names it, and ``phrii-replay recover FOLDER`` makes a complete bag of it (rosbags
and ``ros2 bag`` open it). A write error (a full disk) stops the replay at once, naming
the file.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import functools
import os
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError
from ..io.config import load_network
from ..io.errors import BagError, one_line
from ..io.interrupt import tool_main
from ..io.outdir import sibling, stale_siblings
from ..io.session import TENSION_TOPIC, TORQUE_TOPIC
from ..io.stiffness_map import read_map_mean
from ..io.yamlio import check_output_dir
from .compare import TOLERANCES, compare_bags

OUTPUTS = {
    '/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement',
    '/phrii/pressure_map': 'phrii_msgs/msg/PressureMap',
    '/phrii/attachment_pose': 'geometry_msgs/msg/PoseStamped',
    '/phrii/pressure_markers': 'visualization_msgs/msg/MarkerArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
INPUTS = {TORQUE_TOPIC: 'sensor_msgs/msg/JointState', TENSION_TOPIC: 'phrii_msgs/msg/StrapTension'}
ACK_TOPIC = '/phrii/input_ack'  # the node's answer to a strap tension (ack_inputs)
CLOCK_ACK_TOPIC = '/phrii/clock_ack'  # its clock after each /clock, and max_stamp_lead
ACK_TOPICS = (ACK_TOPIC, CLOCK_ACK_TOPIC)
FLUSH_BYTES = 64 * 1024  # a chunk is written out at this size ...
FLUSH_S = 0.5  # [s] ... or this age, whichever comes first
ANSWER_TIMEOUT = 30.0  # [s] lockstep: longest wait for one answer before giving up
# warm-up probes are stamped 1 ns after 0 s: their answers are told apart and not recorded
PROBE_NS = 1


def _ros_class(msgtype: str) -> Any:
    import importlib

    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _read_inputs(bag: Path) -> list[tuple[int, str, bytes]]:
    """(receive time [ns], topic, CDR bytes) of the input topics, in bag order; every
    message is checked to deserialise here, so the timed replay can publish the bytes
    as they are (and a corrupt message is named before anything is played)."""
    from rosbags.rosbag2 import Reader

    from ..io.bags import typestore

    if not bag.exists():
        msg = f'bag {bag} does not exist'
        raise BagError(msg)
    try:
        with Reader(bag) as reader:
            conns = {c.topic: c for c in reader.connections}
            for topic, want in INPUTS.items():
                if topic not in conns:
                    msg = f'bag {bag}: topic {topic} missing (has: {sorted(conns)})'
                    raise BagError(msg)
                if conns[topic].msgtype != want:
                    msg = (
                        f'bag {bag}: topic {topic} has type {conns[topic].msgtype}, expected {want}'
                    )
                    raise BagError(msg)
            items = [
                (t, c.topic, bytes(d))
                for c, t, d in reader.messages(connections=[conns[t] for t in INPUTS])
            ]
    except BagError:
        raise
    except Exception as err:
        msg = f'Could not read bag {bag}: {type(err).__name__}: {err}'
        raise BagError(msg) from err
    for topic in INPUTS:
        if not any(tp == topic for _, tp, _ in items):
            msg = f'bag {bag}: no messages on {topic}: no estimate could be valid'
            raise BagError(msg)
    ts = typestore()
    for i, (t_ns, topic, data) in enumerate(items):
        try:
            ts.deserialize_cdr(data, INPUTS[topic])
        except Exception as err:
            msg = (
                f'bag {bag}: message {i} on {topic} (t = {t_ns * 1e-9:.6f} s) does not '
                f'deserialise as {INPUTS[topic]}: {type(err).__name__}: {err}'
            )
            raise BagError(msg) from err
    return items


def _stamp_ns(data: bytes) -> int:
    """Header stamp [ns] of a serialised message that starts with a std_msgs/Header."""
    fmt = '<iI' if data[1] == 1 else '>iI'  # CDR encapsulation: little or big endian
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def _to_time(ns: int) -> Any:
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the replay process dies, even by SIGKILL."""
    with contextlib.suppress(Exception):
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class _Child:
    """sim_node in its own process, its output in a log file (named when it fails)."""

    def __init__(self, cmd: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        with log.open('w') as f:
            self.proc = subprocess.Popen(
                cmd, env=env, stdout=f, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent
            )

    def check(self, what: str) -> None:
        code = self.proc.poll()
        if code is None:
            return
        # ended from outside (a signal, or rclpy's own handler for one: status 0), not by
        # an error of its own: its last log line is no cause
        if code <= 0:
            how = f'by {signal.Signals(-code).name}' if code < 0 else 'with status 0'
            msg = f'sim_node was ended from outside the replay ({how}) while {what}'
            raise ConfigError(msg)
        lines = [ln for ln in self.log.read_text(errors='replace').splitlines() if ln.strip()]
        said = [ln for ln in lines if ln.startswith('sim_node:')] or lines[-1:] or ['no output']
        msg = f'sim_node exited ({code}) while {what}: {one_line(said[-1])[:500]}'
        raise ConfigError(msg)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@dataclass
class Report:
    torque_inputs: int  # published
    estimates: int  # outputs recorded on /phrii/relative_displacement
    valid: int
    skipped: int  # taken by the node but not solved (it was behind); -1: not reported
    lost: int  # published but never taken by the node; -1: not known
    first_reason: str  # of the first invalid estimate
    counts: dict[str, int]


class _Recorder:
    """Subscribes to the outputs on its own thread and writes them to the bag as they
    come; the replay thread waits on it for answers."""

    def __init__(self, node: Any, writer: Any, lockstep: bool, path: Path) -> None:
        from rclpy.qos import QoSProfile
        from rclpy.serialization import deserialize_message

        from ..io.bags import typestore

        self.writer = writer
        self.path = path  # of the recording, for the error a write meets
        self.error: OSError | None = None  # the write error that ended the recording
        self.flushed = time.monotonic()
        self.lockstep = lockstep
        self.cond = threading.Condition()
        self.counts = {k: 0 for k in OUTPUTS}
        self.answers: list[int] = []  # displacement stamps [ns], in arrival order
        self.acks: list[int] = []  # strap tension stamps [ns] answered, in arrival order
        self.probed = {'torque': False, 'tension': False}
        self.node_clock = -1  # [ns] the node clock in its last clock answer
        self.clock_acks = 0
        self.lead = 0.0  # [s] the node's max_stamp_lead, as it last said
        self.valid = 0
        self.first_reason = ''
        self.summary: dict[str, str] = {}  # the last periodic diagnostics
        self.summaries = 0
        self.recording = False
        self._deserialize = deserialize_message
        ts = typestore()
        self.conns = {t: writer.add_connection(t, mt, typestore=ts) for t, mt in OUTPUTS.items()}
        self.disp_cls = _ros_class(OUTPUTS['/phrii/relative_displacement'])
        self.diag_cls = _ros_class(OUTPUTS['/diagnostics'])
        for t, mt in OUTPUTS.items():
            node.create_subscription(
                _ros_class(mt), t, self._callback(t), QoSProfile(depth=1000), raw=True
            )
        from std_msgs.msg import Header

        for topic, cb in ((ACK_TOPIC, self._on_ack), (CLOCK_ACK_TOPIC, self._on_clock_ack)):
            node.create_subscription(Header, topic, cb, QoSProfile(depth=1000))

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        def cb(data: bytes) -> None:
            self._on_output(topic, data)

        return cb

    def _on_ack(self, msg: Any) -> None:
        stamp = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
        with self.cond:
            if stamp != PROBE_NS:
                self.acks.append(stamp)
            self.cond.notify_all()

    def _on_clock_ack(self, msg: Any) -> None:
        with self.cond:
            self.node_clock = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
            with contextlib.suppress(ValueError):
                self.lead = float(msg.frame_id)
            self.clock_acks += 1
            self.cond.notify_all()

    def more_clock_acks(self, seen: int) -> bool:
        return self.clock_acks > seen

    def _on_output(self, topic: str, data: bytes) -> None:
        header_first = topic != '/phrii/pressure_markers'
        if header_first and _stamp_ns(data) == PROBE_NS and topic != '/diagnostics':
            with self.cond:
                self.probed['torque'] = True
                self.cond.notify_all()
            return
        disp = None
        if topic == '/phrii/relative_displacement':
            disp = self._deserialize(data, self.disp_cls)
        elif topic == '/diagnostics':
            d = self._deserialize(data, self.diag_cls)
            kv = {v.key: v.value for st in d.status for v in st.values}
            with self.cond:
                if 'skipped_inputs' in kv:
                    self.summary, self.summaries = kv, self.summaries + 1
                # the tension probe's rejection: taken, and on our clock
                if any('names no strap' in st.message for st in d.status):
                    self.probed['tension'] = True
                self.cond.notify_all()
        with self.cond:
            if disp is not None:
                self.answers.append(_stamp_ns(data))
            if not self.recording:
                self.cond.notify_all()
                return
            if disp is not None:
                self.valid += bool(disp.valid)
                if not disp.valid and not self.first_reason:
                    self.first_reason = disp.reason
            # lockstep: logged at the output's own stamp, so two runs give the same bag
            t_ns = _stamp_ns(data) if self.lockstep and header_first else time.time_ns()
            try:
                self.writer.write(self.conns[topic], t_ns, data)
                self._flush()
            except OSError as err:  # a full disk: the replay stops, naming the file
                self.error, self.recording = err, False
                self.cond.notify_all()
                return
            self.counts[topic] += 1
            self.cond.notify_all()

    def _flush(self) -> None:
        """Write the pending MCAP chunk out once it is FLUSH_BYTES or FLUSH_S old, so a
        killed replay loses at most that (sqlite3 commits on its own)."""
        st = getattr(self.writer, 'storage', None)
        chunk = getattr(st, 'chunk', None)
        if st is None or chunk is None or not chunk.bio.tell():
            return
        now = time.monotonic()
        if chunk.bio.tell() >= FLUSH_BYTES or now - self.flushed >= FLUSH_S:
            st.close_chunk()
            st.bio.flush()
            self.flushed = now

    def check(self) -> None:
        """Raise BagError once a write of the recording has failed."""
        if self.error is not None:
            err = self.error
            msg = f'could not write the recording {self.path}: {err.strerror or err}'
            raise BagError(msg) from err

    def wait(
        self, cond: Callable[[], bool], timeout: float, child: _Child | None, what: str
    ) -> bool:
        """Wait until ``cond()`` (checked under the lock); False on timeout. Raises when
        the node process ended."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not cond():
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return False
                self.cond.wait(min(left, 0.2))
                self.check()
                if child is not None:
                    child.check(what)
        return True


def replay(
    bag: Path,
    out: Path,
    rate: float = 1.0,
    model: str = '',
    mode: str = 'quasi_static',
    dorsum_map: str = '',
    attach: bool = False,
    storage: str = 'mcap',
    settle_timeout: float = 10.0,
    log: Any = print,
    duration: float | None = None,
    lockstep: bool = False,
) -> Report:
    """Replay ``bag`` through the live node and record its outputs into ``out``
    (only its first ``duration`` seconds from the first torque input, if given)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosgraph_msgs.msg import Clock

    for old in stale_siblings(out, 'rec'):
        log(f'phrii-replay: an interrupted recording is kept in {old}: phrii-replay recover {old}')
    if not rate > 0.0:
        msg = f'--rate must be positive, got {rate}'
        raise ConfigError(msg)
    if duration is not None and not duration > 0.0:
        msg = f'--duration must be positive, got {duration}'
        raise ConfigError(msg)
    check_output_dir(out)
    if not attach:  # the node's files read here first: an error names the file at once
        if model:
            load_network(model)
        if dorsum_map:
            read_map_mean(dorsum_map)
    # a strap tension received at the same instant as a torque is there for that torque
    items = sorted(_read_inputs(bag), key=lambda it: (it[0], it[1] != TENSION_TOPIC))
    if duration is not None:
        t_first = next(t for t, topic, _ in items if topic == TORQUE_TOPIC)
        items = [it for it in items if it[0] <= t_first + duration * 1e9]
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    tmp = sibling(out, 'rec')
    try:
        (tmp / 'target').write_text(f'{Path(os.path.abspath(out))}\n')  # for recover
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        msg = f'could not write in {out.parent}: {err.strerror or err}'
        raise BagError(msg) from err
    tmp_bag = tmp / 'bag'
    child = None
    if not attach:
        cmd = [sys.executable, '-m', 'phrii_sim_node.live.sim_node', '--ros-args']
        # a short diagnostics period: the final counts come soon after the last input
        params = {'mode': mode, 'use_sim_time': 'true', 'diagnostics_period': '0.25'}
        if lockstep:  # answers for tensions; a marker array for every estimate
            params.update({'ack_inputs': 'true', 'marker_period': '0.0'})
        if model:
            params['model_config'] = model
        if dorsum_map:
            params['dorsum_map'] = dorsum_map
        for k, v in params.items():
            cmd += ['-p', f'{k}:={v}']
        child = _Child(cmd, env, tmp / 'sim_node.log')
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: our cleanup
    writer = None
    rec = None
    node = executor = spinner = None
    try:
        node = rclpy.create_node('phrii_replay')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        writer = Writer(tmp_bag, version=9, storage_plugin=plugin)
        writer.open()
        rec = _Recorder(node, writer, lockstep, tmp_bag)
        in_qos = QoSProfile(depth=1000)
        in_qos.reliability = qos_profile_sensor_data.reliability
        pubs = {t: node.create_publisher(_ros_class(mt), t, in_qos) for t, mt in INPUTS.items()}
        classes = {t: _ros_class(mt) for t, mt in INPUTS.items()}
        clock_pub = node.create_publisher(Clock, '/clock', 10)
        executor = SingleThreadedExecutor()
        executor.add_node(node)

        def spin() -> None:
            with contextlib.suppress(ExternalShutdownException):
                executor.spin()

        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        now = [0]
        synced = [-1]  # [ns] the latest clock the node is known to run at (lockstep)

        def clock(stamp_ns: int) -> None:
            now[0] = max(now[0], stamp_ns)
            clock_pub.publish(Clock(clock=_to_time(now[0])))

        def sync_clock(stamp_ns: int, what: str) -> None:
            """Lockstep: /clock to ``stamp_ns``; if that is ahead of the clock the node is
            known to run at by more than half its max_stamp_lead (a stamp jump), wait until
            the node says it runs at the new time, sending it again (/clock and an input are
            two topics, which may arrive in either order): the input is then never taken as
            stamped implausibly far ahead of the node clock."""
            with rec.cond:
                seen = rec.clock_acks
            clock(stamp_ns)
            with rec.cond:
                if now[0] - synced[0] <= rec.lead * 5e8:  # half the lead: a margin
                    return
            deadline = time.monotonic() + ANSWER_TIMEOUT
            while True:
                rec.wait(functools.partial(rec.more_clock_acks, seen), 0.5, child, what)
                with rec.cond:
                    if rec.node_clock == now[0]:
                        synced[0] = now[0]
                        return
                    seen = rec.clock_acks
                if time.monotonic() > deadline:
                    msg = f'timed out after {ANSWER_TIMEOUT:g} s {what} (use_sim_time:=true?)'
                    raise ConfigError(msg)
                clock_pub.publish(Clock(clock=_to_time(now[0])))

        def must(cond: Callable[[], bool], timeout: float, what: str) -> None:
            if not rec.wait(cond, timeout, child, what):
                msg = f'timed out after {timeout:g} s {what}'
                raise ConfigError(msg)

        must(
            lambda: (
                all(p.get_subscription_count() > 0 for p in pubs.values())
                and all(node.count_publishers(t) > 0 for t in OUTPUTS)
                and (not lockstep or all(node.count_publishers(t) > 0 for t in ACK_TOPICS))
            ),
            60.0,
            'waiting for the live node to match the replay topics'
            + (' (lockstep: is it running with ack_inputs:=true?)' if lockstep and attach else ''),
        )
        _warm_up(rec, pubs, classes, clock, _stamp_ns(items[0][2]), child)
        log(
            f'replaying {len(items)} messages from {bag} '
            + ('in lockstep' if lockstep else f'at {rate:g}x')
        )
        with rec.cond:
            rec.recording = True
        n_torque = 0
        if lockstep:
            for i, (_, topic, data) in enumerate(items):
                stamp = _stamp_ns(data)
                sync_clock(stamp, f'waiting for the node clock to reach input {i} ({topic})')
                answers = rec.answers if topic == TORQUE_TOPIC else rec.acks
                with rec.cond:
                    n = len(answers)
                pubs[topic].publish(data)
                n_torque += topic == TORQUE_TOPIC
                what = f'waiting for the answer to input {i} ({topic}, stamp {stamp * 1e-9:.9f} s)'

                def answered(a: list[int] = answers, k: int = n) -> bool:
                    return len(a) > k

                must(answered, ANSWER_TIMEOUT, what)
                with rec.cond:
                    got = answers[n]
                if got != stamp or len(answers) > n + 1:
                    msg = f'lockstep: input {i} ({topic}) answered out of order (stamp {got} ns)'
                    raise ConfigError(msg)
            # the other outputs of the last estimates follow the displacement
            own = child is not None
            must(
                lambda: (
                    rec.counts['/phrii/pressure_map'] >= n_torque
                    and (not own or rec.counts['/phrii/attachment_pose'] >= rec.valid)
                    and (not own or rec.counts['/phrii/pressure_markers'] >= rec.valid)
                ),
                settle_timeout * 10,
                'waiting for the last outputs',
            )
        else:
            n_torque = _timed(items, rec, pubs, clock, rate, child, must)
            last = [rec.counts['/phrii/relative_displacement'], time.monotonic()]

            def settled() -> bool:
                c = rec.counts['/phrii/relative_displacement']
                if c != last[0]:
                    last[0], last[1] = c, time.monotonic()
                return c >= n_torque or time.monotonic() - last[1] > settle_timeout

            must(settled, settle_timeout * 10 + 60.0, 'waiting for the last outputs')
        # the node's counts after the last input: the next periodic summary
        seen = rec.summaries
        rec.wait(lambda: rec.summaries > seen, 5.0, child, 'waiting for the final diagnostics')
    except BaseException as err:
        _abandon(err, tmp, tmp_bag, writer, rec)
        raise
    finally:
        # the spinning thread ends before the process does, also on errors (a thread
        # left in rclpy's C++ executor aborts the interpreter at exit)
        if executor is not None:
            executor.shutdown(timeout_sec=5.0)
        if spinner is not None:
            spinner.join(timeout=5.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if child is not None:
            child.stop()
    with rec.cond:
        writer.close()
    try:
        os.replace(tmp_bag, out)
    except OSError as err:
        msg = f'could not move the recording to {out}: {err}; it is kept in {tmp_bag}'
        raise BagError(msg) from err
    shutil.rmtree(tmp, ignore_errors=True)
    n_out = rec.counts['/phrii/relative_displacement']
    skipped = int(rec.summary.get('skipped_inputs', -1))
    report = Report(
        n_torque,
        n_out,
        rec.valid,
        skipped,
        n_torque - n_out - skipped if skipped >= 0 else -1,
        rec.first_reason,
        dict(rec.counts),
    )
    if n_out and not report.valid:
        msg = f'all {n_out} estimates are invalid (first: {report.first_reason}); recorded in {out}'
        raise BagError(msg)
    return report


def _abandon(err: BaseException, tmp: Path, tmp_bag: Path, writer: Any, rec: Any) -> None:
    """After a failure: keep what was recorded (closed, and said where), else tidy up (also
    a recording that cannot be closed, as on a full disk: nothing of it is usable)."""
    kept = False
    if writer is not None and rec is not None:
        with contextlib.suppress(Exception), rec.cond:
            rec.recording = False
            writer.close()
            kept = sum(rec.counts.values()) > 0
    if not kept:
        shutil.rmtree(tmp, ignore_errors=True)
    note = f'the partial recording is kept in {tmp_bag}' if kept else ''
    if not kept and rec is not None and rec.error is not None:
        note = f'the incomplete recording {tmp_bag} was removed'
    if not note:
        return
    if err.args and isinstance(err.args[0], str):
        err.args = (f'{err.args[0]}; {note}', *err.args[1:])
    else:
        err.args = (note,)


def _warm_up(
    rec: _Recorder,
    pubs: dict[str, Any],
    classes: dict[str, Any],
    clock: Callable[[int], None],
    t0: int,
    child: _Child | None,
) -> None:
    """Until the node is known to take both inputs and to run on our clock: the first
    messages can be lost while discovery completes on its side. The probes change no
    state: a JointState and a StrapTension that name nothing (each answered invalid)."""
    tq, te = classes[TORQUE_TOPIC](), classes[TENSION_TOPIC]()
    for m in (tq, te):
        m.header.stamp = _to_time(PROBE_NS)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        clock(t0)
        pubs[TORQUE_TOPIC].publish(tq)
        pubs[TENSION_TOPIC].publish(te)
        if rec.wait(lambda: all(rec.probed.values()), 0.5, child, 'warming up'):
            return
    msg = 'the live node never answered the warm-up probes'
    raise ConfigError(msg)


def _timed(
    items: list[tuple[int, str, bytes]],
    rec: _Recorder,
    pubs: dict[str, Any],
    clock: Callable[[int], None],
    rate: float,
    child: _Child | None,
    must: Callable[[Callable[[], bool], float, str], None],
) -> int:
    """Real-time replay at ``rate``: the first torque (a cold solve) is answered before
    the clock starts; returns the number of torque inputs published."""
    first = next(i for i, it in enumerate(items) if it[1] == TORQUE_TOPIC)
    for _, topic, data in items[: first + 1]:
        clock(_stamp_ns(data))
        pubs[topic].publish(data)
    must(lambda: rec.counts['/phrii/relative_displacement'] >= 1, 30.0, 'warming up')
    n_torque = 1
    t0_bag = items[first][0]
    t0 = time.monotonic()
    for t_ns, topic, data in items[first + 1 :]:
        due = t0 + (t_ns - t0_bag) * 1e-9 / rate
        delay = due - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        clock(_stamp_ns(data))
        pubs[topic].publish(data)  # checked CDR bytes, as recorded
        n_torque += topic == TORQUE_TOPIC
        rec.check()
        if child is not None and n_torque % 1000 == 0:
            child.check('replaying')
    return n_torque


def recover(folder: Path, out: Path | None = None) -> tuple[Path, int, int]:
    """A complete bag from the hidden folder a killed replay left (see the module
    docstring), at ``out`` (default: the output that replay was writing); the folder is
    removed once the bag is written. Returns (bag, messages, bytes dropped)."""
    from ..io.salvage import recover_mcap

    src = folder / 'bag' if (folder / 'bag').is_dir() else folder
    if out is None:
        target = folder / 'target'
        if not target.is_file():
            msg = f'{folder}: no target file; give the output with -o'
            raise ConfigError(msg)
        out = Path(target.read_text().strip())
    check_output_dir(out)
    if (src / 'metadata.yaml').is_file():  # closed before it was moved: complete as it is
        os.replace(src, out)
        n, dropped = -1, 0
    else:
        files = sorted(src.glob('*.mcap'))
        if len(files) != 1:
            what = (
                'an sqlite3 recording (not recoverable here)'
                if list(src.glob('*.db3'))
                else (f'{len(files)} mcap files')
            )
            msg = f'{src}: expected one .mcap file, found {what}'
            raise BagError(msg)
        try:
            n, dropped = recover_mcap(files[0], out)
        except BaseException:
            shutil.rmtree(out, ignore_errors=True)
            raise
    if folder != src or not src.exists():
        shutil.rmtree(folder, ignore_errors=True)
    return out, n, dropped


def _recover_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog='phrii-replay recover',
        description='make a complete bag of the hidden folder (.OUT.rec-PID-*) a killed '
        'replay left: what was flushed (all but the last 0.5 s or 64 KiB) is kept',
    )
    ap.add_argument('folder', type=Path, help='the folder the replay named, or its bag/')
    ap.add_argument('-o', '--out', type=Path, help='bag to write (default: the replay output)')
    args = ap.parse_args(argv)
    folder = args.folder.parent if args.folder.name == 'bag' else args.folder
    try:
        bag, n, dropped = recover(folder, args.out)
    except (BagError, ConfigError, OSError) as err:
        print(f'phrii-replay recover: {one_line(err)}', file=sys.stderr)
        return 1
    said = 'complete already' if n < 0 else f'{n} messages, {dropped} bytes of a cut record dropped'
    print(f'phrii-replay recover: wrote {bag} ({said})')
    return 0


def _compare_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog='phrii-replay compare',
        description='compare the estimates of OUT with GOLDEN; exit 1 naming the first '
        'difference. Tolerances [SI]: '
        + ', '.join(f'{k} {v:g}' for k, v in TOLERANCES.items())
        + '; other fields exactly.',
    )
    ap.add_argument('out', type=Path)
    ap.add_argument('golden', type=Path)
    ap.add_argument(
        '--tol', action='append', default=[], metavar='FIELD=ATOL', help='override a tolerance'
    )
    args = ap.parse_args(argv)
    try:
        tol = {}
        for item in args.tol:
            k, sep, v = item.partition('=')
            if not sep or k not in TOLERANCES:
                msg = f'--tol {item}: expected FIELD=ATOL with FIELD one of {list(TOLERANCES)}'
                raise ConfigError(msg)
            try:
                tol[k] = float(v)
            except ValueError as err:
                msg = f'--tol {item}: {v!r} is not a number'
                raise ConfigError(msg) from err
        diff = compare_bags(args.out, args.golden, tol)
    except (BagError, ConfigError) as err:
        print(f'phrii-replay compare: {one_line(err)}', file=sys.stderr)
        return 2
    if diff:
        print(
            f'phrii-replay compare: {args.out} differs from {args.golden}: {diff}', file=sys.stderr
        )
        return 1
    print(f'phrii-replay compare: {args.out} matches {args.golden}')
    return 0


@tool_main('phrii-replay', 'nothing recorded', children=False)
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['compare']:
        return _compare_main(argv[1:])
    if argv[:1] == ['recover']:
        return _recover_main(argv[1:])
    ap = argparse.ArgumentParser(
        prog='phrii-replay',
        description=__doc__.split('\n\n')[0]
        + ' (phrii-replay compare -h: the comparison; phrii-replay recover -h: a killed '
        "replay's recording)",
    )
    ap.add_argument('bag', type=Path, help='session bag (rosbag2 directory, mcap or sqlite3)')
    ap.add_argument('-o', '--out', type=Path, help='output bag (default: BAG_estimates)')
    ap.add_argument('--rate', type=float, default=1.0, help='playback rate factor (1 = real time)')
    ap.add_argument(
        '--lockstep',
        action='store_true',
        help='publish each input once the previous one is answered (repeatable output)',
    )
    ap.add_argument(
        '--model', default='', help='network YAML for the node (default: shipped Maestro)'
    )
    ap.add_argument('--mode', default='quasi_static', choices=['quasi_static', 'dynamic'])
    ap.add_argument('--dorsum-map', default='', help='stiffness map to calibrate the dorsal tissue')
    ap.add_argument(
        '--attach',
        action='store_true',
        help='use a running sim_node (use_sim_time:=true; with --lockstep also ack_inputs:=true; '
        'it keeps the stamps it took: a second bag must be stamped after the first)',
    )
    ap.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    ap.add_argument(
        '--duration',
        type=float,
        default=None,
        help='replay only the first DURATION s of the session [s]',
    )
    ap.add_argument('--compare', type=Path, metavar='GOLDEN', help='then compare with GOLDEN')
    args = ap.parse_args(argv)
    out = args.out or args.bag.with_name(args.bag.name + '_estimates')
    try:
        r = replay(
            args.bag,
            out,
            args.rate,
            args.model,
            args.mode,
            args.dorsum_map,
            args.attach,
            args.storage,
            duration=args.duration,
            lockstep=args.lockstep,
        )
    except (BagError, ConfigError, OSError) as err:
        print(f'phrii-replay: {one_line(err)}', file=sys.stderr)
        return 1
    lost = 'not known' if r.lost < 0 else str(r.lost)
    skipped = 'not reported' if r.skipped < 0 else str(r.skipped)
    print(
        f'phrii-replay: {r.torque_inputs} torque inputs, {r.estimates} estimates '
        f'({r.valid} valid) recorded in {out}; {skipped} skipped by the node, {lost} lost'
    )
    if args.compare is not None:
        return _compare_main([str(out), str(args.compare)])
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
