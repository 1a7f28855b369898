"""Maestro-style experiment sessions: protocols, input schedules, and session bags.

A protocol is a list of segments at a strap pretension: hold a torque, step to a
torque, or ramp to it. ``schedule`` samples it at the controller's rates (torque
1 kHz, tension 100 Hz by default). ``write_session_bag``/``read_session`` move
sessions in and out of rosbag2 files (the bag contract in :mod:`bagio`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from . import bags as bagio
from . import cdr
from .errors import BagError

FloatArray = NDArray[np.float64]

TORQUE_TOPIC = '/maestro/mcp_torque'
TENSION_TOPIC = '/maestro/strap_tension'
HAND_TOPIC = '/mocap/hand'
ATTACHMENT_TOPIC = '/mocap/attachment'
PRESSURE_TOPIC = '/sensors/pressure'
JOINT = 'index_mcp'


@dataclass(frozen=True)
class Segment:
    """Go to ``torque`` [N m] by ``kind`` ('step' or 'ramp', over ``duration`` [s] for a
    ramp) and hold until the segment's end; pretension [N] for every strap."""

    kind: str
    torque: float
    duration: float
    pretension: float


@dataclass(frozen=True)
class Protocol:
    segments: tuple[Segment, ...]
    strap_names: tuple[str, ...] = ('proximal_strap', 'distal_strap')

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))


def maestro_protocol(
    pretensions: tuple[float, ...] = (2.0, 5.0, 8.0),
    torques: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5),
    hold: float = 1.0,
    ramp: float = 2.0,
) -> Protocol:
    """The paper's Experiment 1 as a session: at each pretension, extension steps
    up to 0.5 N m and back, flexion steps, then a ramp -0.5 -> +0.5 N m."""
    segs: list[Segment] = []
    for pre in pretensions:
        segs.append(Segment('step', 0.0, hold, pre))
        for tq in torques:
            segs.append(Segment('step', tq, hold, pre))
            segs.append(Segment('step', 0.0, hold * 0.5, pre))
        for tq in torques[::2]:
            segs.append(Segment('step', -tq, hold, pre))
            segs.append(Segment('step', 0.0, hold * 0.5, pre))
        segs.append(Segment('ramp', -max(torques), ramp * 0.5, pre))
        segs.append(Segment('ramp', max(torques), ramp, pre))
        segs.append(Segment('ramp', 0.0, ramp * 0.5, pre))
    return Protocol(tuple(segs))


def protocol_from_dict(doc: dict[str, object]) -> Protocol:
    """Protocol from YAML/CSV-like data: {segments: [{kind, torque, duration, pretension}]}."""
    raw = doc.get('segments')
    if not isinstance(raw, list):
        msg = 'protocol: needs a list "segments"'
        raise ConfigError(msg)
    try:
        segs = tuple(
            Segment(
                str(s.get('kind', 'step')),
                float(s['torque']),
                float(s['duration']),
                float(s['pretension']),
            )
            for s in raw
        )
    except (AttributeError, KeyError, TypeError, ValueError) as err:
        msg = f'protocol: each segment needs kind, torque, duration, pretension ({err})'
        raise ConfigError(msg) from err
    for i, s in enumerate(segs):
        if s.kind not in ('step', 'ramp') or s.duration <= 0 or s.pretension < 0:
            msg = f'protocol.segments[{i}]: kind step|ramp, duration > 0, pretension >= 0'
            raise ConfigError(msg)
    return Protocol(segs)


@dataclass
class Schedule:
    """Sampled inputs: torque at ``t_torque`` (T,) [N m], tension (K, S) at ``t_tension`` [N]."""

    t_torque: FloatArray
    torque: FloatArray
    t_tension: FloatArray
    tension: FloatArray
    strap_names: tuple[str, ...]


def schedule(
    protocol: Protocol, torque_rate: float = 1000.0, tension_rate: float = 100.0, t0: float = 0.0
) -> Schedule:
    """Sample a protocol at the given rates [Hz], starting at ``t0`` [s]."""
    knots_t = [0.0]
    knots_tq = [0.0]
    pre_t = [0.0]
    pre_v = [protocol.segments[0].pretension if protocol.segments else 0.0]
    t = 0.0
    for s in protocol.segments:
        if s.kind == 'step':
            knots_t += [t, t + 1e-9]
            knots_tq += [knots_tq[-1], s.torque]
        else:
            knots_t += [t, t + s.duration]
            knots_tq += [knots_tq[-1], s.torque]
        pre_t.append(t)
        pre_v.append(s.pretension)
        t += s.duration
        knots_t.append(t)
        knots_tq.append(s.torque)
    n_tq = round(t * torque_rate) + 1
    tt = np.arange(n_tq) / torque_rate
    tq = np.interp(tt, knots_t, knots_tq)
    n_te = round(t * tension_rate) + 1
    te = np.arange(n_te) / tension_rate
    idx = np.searchsorted(pre_t, te, side='right') - 1
    pv = np.asarray(pre_v)[np.clip(idx, 0, len(pre_v) - 1)]
    tension = np.repeat(pv[:, None], len(protocol.strap_names), axis=1)
    return Schedule(tt + t0, tq, te + t0, tension, protocol.strap_names)


@dataclass
class Mocap:
    """Poses in the world frame: position (T, 3) [m] and quaternion (T, 4) xyzw."""

    t: FloatArray
    position: FloatArray
    quat: FloatArray


@dataclass
class Session:
    schedule: Schedule
    hand: Mocap | None = None
    attachment: Mocap | None = None
    extra: dict[str, object] = field(default_factory=dict)


def write_session_bag(
    path: str | Path,
    session: Session,
    storage: str = 'mcap',
    joint: str = JOINT,
    other_joints: bool = True,
    provenance: str | None = None,
) -> None:
    """Write a session bag. Nothing in it names model effects or their parameters;
    ``provenance`` (e.g. "SYNTHETIC ...") goes on /phrii/provenance (std_msgs/String)."""
    s = session.schedule
    with bagio.BagWriter(path, storage) as w:
        if provenance is not None:
            msg = bagio.typestore().types['std_msgs/msg/String'](data=provenance)
            t_first = float(s.t_torque[0]) if len(s.t_torque) else 0.0
            w.write('/phrii/provenance', 'std_msgs/msg/String', msg, round(t_first * 1e9))
        for t, tq in zip(s.t_torque, s.torque, strict=True):
            names = [joint, 'index_pip'] if other_joints else [joint]
            eff = [float(tq), 0.0] if other_joints else [float(tq)]
            w.write(
                TORQUE_TOPIC,
                'sensor_msgs/msg/JointState',
                bagio.joint_state(t, names, eff),
                round(t * 1e9),
            )
        for t, row in zip(s.t_tension, s.tension, strict=True):
            w.write(
                TENSION_TOPIC,
                'phrii_msgs/msg/StrapTension',
                bagio.strap_tension(t, list(s.strap_names), [float(x) for x in row]),
                round(t * 1e9),
            )
        for topic, mc in ((HAND_TOPIC, session.hand), (ATTACHMENT_TOPIC, session.attachment)):
            if mc is None:
                continue
            for t, p, q in zip(mc.t, mc.position, mc.quat, strict=True):
                w.write(
                    topic,
                    'geometry_msgs/msg/PoseStamped',
                    bagio.pose_stamped(t, 'world', p, q),
                    round(t * 1e9),
                )


def read_session(
    path: str | Path,
    joint: str = JOINT,
    mocap: bool = False,
    torque_topic: str = TORQUE_TOPIC,
    tension_topic: str = TENSION_TOPIC,
    per_message: bool = False,
) -> Session:
    """Read a session bag into arrays (header stamps; out-of-order stamps are an error).
    Decoded in bulk (``per_message``: with rosbags one by one, the same arrays)."""
    topics: dict[str, str | tuple[str, ...]] = {
        torque_topic: 'sensor_msgs/msg/JointState',
        tension_topic: 'phrii_msgs/msg/StrapTension',
    }
    if mocap:
        topics[HAND_TOPIC] = 'geometry_msgs/msg/PoseStamped'
        topics[ATTACHMENT_TOPIC] = 'geometry_msgs/msg/PoseStamped'
    st = bagio.read_tables(path, topics, per_message=per_message)

    def first_bad(tab: bagio.Table, bad: Callable[[cdr.Group], str | None]) -> None:
        """Raise for the lowest-numbered message of a group that ``bad`` describes."""
        found = [(int(g.index.min()), why) for g in tab.groups if (why := bad(g)) is not None]
        if found:
            i, why = min(found)
            msg = f'bag {path}: {tab.topic} message {i} {why}'
            raise BagError(msg)

    def torque_bad(g: cdr.Group) -> str | None:
        names = list(g.text['name'])
        if joint not in names:
            return f'has no joint "{joint}" (has {names})'
        if g.num['effort'].shape[1] != len(names):
            return f'has {len(names)} names but {g.num["effort"].shape[1]} efforts'
        return None

    tq_s = st[torque_topic]
    first_bad(tq_s, torque_bad)
    torque = np.empty(tq_s.n)
    for g in tq_s.groups:
        torque[g.index] = g.num['effort'][:, list(g.text['name']).index(joint)]
    te_s = st[tension_topic]
    if not te_s.n:
        msg = f'bag {path}: {tension_topic} has no messages'
        raise BagError(msg)
    strap_names = next(tuple(g.text['name']) for g in te_s.groups if 0 in g.index)

    def tension_bad(g: cdr.Group) -> str | None:  # one strap set throughout: rows of one table
        names, n_te = tuple(g.text['name']), g.num['tension'].shape[1]
        if names != strap_names or n_te != len(strap_names):
            return (
                f'has straps {list(names)} and {n_te} tensions; message 0 has {list(strap_names)}'
            )
        return None

    first_bad(te_s, tension_bad)
    tension = np.empty((te_s.n, len(strap_names)))
    for g in te_s.groups:
        tension[g.index] = g.num['tension']
    for name, s_ in ((torque_topic, tq_s), (tension_topic, te_s)):
        if np.any(np.diff(s_.stamp) < 0):
            k = int(np.argmax(np.diff(s_.stamp) < 0))
            msg = f'bag {path}: header stamps on {name} go backwards at message {k + 1}'
            raise BagError(msg)
    sched = Schedule(tq_s.stamp, torque, te_s.stamp, tension, strap_names)
    sess = Session(sched)
    if mocap:

        def poses(s_: bagio.Table) -> Mocap:
            pos = np.stack([s_.column(f'pose.position.{c}') for c in 'xyz'], axis=1)
            q = np.stack([s_.column(f'pose.orientation.{c}') for c in 'xyzw'], axis=1)
            return Mocap(s_.stamp, pos, q)

        sess.hand = poses(st[HAND_TOPIC])
        sess.attachment = poses(st[ATTACHMENT_TOPIC])
    return sess


def inputs_at(
    model_input_names: tuple[str, ...],
    sched: Schedule,
    defaults: FloatArray,
    times: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Model input vectors at each torque stamp (or ``times``), with the latest tension
    at or before it (zero-order hold): returns (times (T,), inputs (T, n_inputs))."""
    t = sched.t_torque if times is None else np.asarray(times)
    tq = sched.torque if times is None else np.interp(t, sched.t_torque, sched.torque)
    u = np.repeat(defaults[None, :], len(t), axis=0)
    names = list(model_input_names)
    if 'mcp_torque' in names:
        u[:, names.index('mcp_torque')] = tq
    k = np.clip(np.searchsorted(sched.t_tension, t, side='right') - 1, 0, len(sched.t_tension) - 1)
    for j, s in enumerate(sched.strap_names):
        key = f'pretension:{s}'
        if key in names:
            u[:, names.index(key)] = sched.tension[k, j]
    return t, u
