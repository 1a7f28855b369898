"""rosbag2 I/O of phrii sessions with rosbags (no ROS needed), mcap or sqlite3.

The phrii_msgs types are registered from the same ``.msg`` text that rosidl
builds, so bags of phrii types need no build to read or write.

Session bag contract (names are defaults; every tool takes others):

| topic | type |
|---|---|
| /maestro/mcp_torque | sensor_msgs/msg/JointState (effort of joint ``index_mcp``) [N m] |
| /maestro/strap_tension | phrii_msgs/msg/StrapTension [N] |
| /mocap/hand, /mocap/attachment | geometry_msgs/msg/PoseStamped (world frame) [m] |
| /sensors/pressure (optional) | phrii_msgs/msg/PressureMap [Pa] |
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import cdr, mcap
from .errors import BagError

FloatArray = NDArray[np.float64]

PHRII_TYPES = ('StrapTension', 'PressureMap', 'RelativeDisplacement', 'StiffnessMap')


def msg_dir() -> Path:
    """Directory holding phrii_msgs/msg/*.msg (installed share/, or the source tree)."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        d = Path(prefix) / 'share' / 'phrii_msgs' / 'msg'
        if (d / 'StrapTension.msg').is_file():
            return d
    src = Path(__file__).resolve().parents[2] / 'phrii_msgs' / 'msg'
    if (src / 'StrapTension.msg').is_file():
        return src
    msg = 'phrii_msgs/msg/*.msg not found (install phrii_msgs, or run from the source tree)'
    raise BagError(msg)


def typestore() -> Any:
    """rosbags typestore of ROS 2 Jazzy with the phrii_msgs types registered (as now)."""
    return _store(())


def bag_typestore(connections: Iterable[Any]) -> Any:
    """The typestore to decode a bag's messages with: Jazzy's, and the phrii_msgs types as
    the bag itself defines them where it carries their definitions (a bag recorded before
    a message gained fields decodes with the fields it has), else as defined now."""
    from rosbags.interfaces import MessageDefinitionFormat

    own = {
        c.msgtype: c.msgdef.data
        for c in connections
        if c.msgtype.startswith('phrii_msgs/') and c.msgdef.format == MessageDefinitionFormat.MSG
    }
    return _store(tuple(sorted(own.items())))


@lru_cache(maxsize=8)
def _store(own: tuple[tuple[str, str], ...]) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    d = msg_dir()
    types: dict[str, Any] = {}
    for name in PHRII_TYPES:
        types.update(get_types_from_msg((d / f'{name}.msg').read_text(), f'phrii_msgs/msg/{name}'))
    for msgtype, text in own:
        types.update(get_types_from_msg(text, msgtype))
    ts.register(types)
    return ts


def storage_of(path: Path) -> str:
    meta = path / 'metadata.yaml'
    if meta.is_file():
        text = meta.read_text(errors='replace')
        return 'mcap' if 'mcap' in text else 'sqlite3'
    return 'unknown'


@dataclass
class Stream:
    """Messages of one topic: stamps (header, else receive time) [s] and decoded messages."""

    topic: str
    msgtype: str
    stamp: FloatArray
    recv: FloatArray
    msgs: list[Any] = field(repr=False)


def _stamp(msg: Any, recv_ns: int) -> float:
    h = getattr(msg, 'header', None)
    if h is not None:
        return float(h.stamp.sec) + 1e-9 * float(h.stamp.nanosec)
    return recv_ns * 1e-9


def _read_raw(
    p: Path, topics: dict[str, str | tuple[str, ...]], optional: Iterable[str]
) -> tuple[Any, list[Any], dict[str, list[tuple[int, bytes]]]]:
    """(typestore, chosen connections, {topic: [(receive time [ns], bytes)]})."""
    from rosbags.rosbag2 import Reader

    if not p.exists():
        msg = f'bag {p} does not exist'
        raise BagError(msg)
    optional = set(optional)
    try:
        with Reader(p) as reader:
            ts = bag_typestore(reader.connections)
            conns = {c.topic: c for c in reader.connections}
            for topic, want in topics.items():
                wants = (want,) if isinstance(want, str) else want
                if topic not in conns:
                    if topic in optional:
                        continue
                    msg = f'bag {p}: topic {topic} missing (has: {sorted(conns)})'
                    raise BagError(msg)
                if conns[topic].msgtype not in wants:
                    msg = (
                        f'bag {p}: topic {topic} has type {conns[topic].msgtype}, '
                        f'expected {" or ".join(wants)}'
                    )
                    raise BagError(msg)
            chosen = [conns[t] for t in topics if t in conns]
            raw = read_mcap(p, chosen)
            if raw is None:
                raw = {c.topic: [] for c in chosen}
                for conn, t_ns, data in reader.messages(connections=chosen):
                    raw[conn.topic].append((t_ns, bytes(data)))
    except BagError:
        raise
    except Exception as err:  # rosbags raises many kinds on corrupt or truncated files
        msg = f'Could not read bag {p}: {type(err).__name__}: {err}'
        raise BagError(msg) from err
    return ts, chosen, raw


def read_mcap(p: Path, chosen: list[Any]) -> dict[str, list[tuple[int, bytes]]] | None:
    """The chosen connections' messages of a one-file MCAP bag read in one pass
    (:mod:`.mcap`), when that pass reads the file and finds every message rosbags counts;
    else None (rosbags reads them)."""
    files = sorted(p.glob('*.mcap'))
    if storage_of(p) != 'mcap' or len(files) != 1:
        return None
    try:
        got = mcap.read_topics(files[0], {c.topic for c in chosen})
    except (mcap.UnreadError, OSError):
        return None
    if any(len(got[c.topic]) != c.msgcount for c in chosen):
        return None
    return got


def _decode(p: Path, ts: Any, conn: Any, i: int, data: bytes) -> Any:
    try:
        return ts.deserialize_cdr(data, conn.msgtype)
    except Exception as err:
        msg = f'bag {p}: message {i} on {conn.topic} does not decode as {conn.msgtype}: {err}'
        raise BagError(msg) from err


def read_streams(
    path: str | Path, topics: dict[str, str | tuple[str, ...]], optional: Iterable[str] = ()
) -> dict[str, Stream]:
    """Read ``topics`` ({topic: expected msgtype(s)}) from a bag; one BagError per problem."""
    p = Path(path)
    ts, chosen, raw = _read_raw(p, topics, optional)
    out: dict[str, Stream] = {}
    for conn in chosen:
        items = raw[conn.topic]
        msgs = [_decode(p, ts, conn, i, data) for i, (_, data) in enumerate(items)]
        recv = np.array([t for t, _ in items], dtype=float) * 1e-9
        stamp = np.array([_stamp(m, t) for m, (t, _) in zip(msgs, items, strict=True)], dtype=float)
        out[conn.topic] = Stream(conn.topic, conn.msgtype, stamp, recv, msgs)
    return out


@dataclass
class Table:
    """Messages of one topic decoded into arrays: ``groups`` of one layout each (see
    :mod:`cdr`), ``n`` messages, ``recv`` (n,) receive times [s], ``stamp`` (n,) header
    stamps (receive time for a type without a header) [s]."""

    topic: str
    msgtype: str
    n: int
    recv: FloatArray
    stamp: FloatArray
    groups: list[cdr.Group] = field(repr=False)

    def column(self, path: str) -> FloatArray:
        """(n,) the scalar ``path`` of every message, as float."""
        out = np.empty(self.n)
        for g in self.groups:
            out[g.index] = g.num[path]
        return out


def read_tables(
    path: str | Path,
    topics: dict[str, str | tuple[str, ...]],
    optional: Iterable[str] = (),
    per_message: bool = False,
) -> dict[str, Table]:
    """Like :func:`read_streams`, into arrays: decoded in bulk where a topic's layouts
    repeat, else (or with ``per_message``) message by message with rosbags, with the
    same values and the same errors."""
    p = Path(path)
    ts, chosen, raw = _read_raw(p, topics, optional)
    out: dict[str, Table] = {}
    for conn in chosen:
        items = raw[conn.topic]
        datas = [d for _, d in items]
        try:
            if per_message:
                raise cdr.Unsupported(conn.msgtype)
            groups = cdr.decode_bulk(datas, conn.msgtype, ts.fielddefs)
        except cdr.Unsupported:
            groups = [
                cdr.group_of(_decode(p, ts, conn, i, d), i, conn.msgtype, ts.fielddefs)
                for i, d in enumerate(datas)
            ]
        recv = np.array([t for t, _ in items], dtype=float) * 1e-9
        tab = Table(conn.topic, conn.msgtype, len(items), recv, recv, groups)
        if groups and 'header.stamp.sec' in groups[0].num:
            # the same arithmetic as _stamp, so the same float
            tab.stamp = tab.column('header.stamp.sec') + 1e-9 * tab.column('header.stamp.nanosec')
        out[conn.topic] = tab
    return out


class BagWriter:
    """Write a new bag (refuses to overwrite an existing path)."""

    def __init__(self, path: str | Path, storage: str = 'mcap') -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            msg = f'output bag {self.path} already exists; not overwriting'
            raise BagError(msg)
        plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            msg = f'storage must be mcap or sqlite3, got {storage!r}'
            raise BagError(msg)
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._ts = typestore()
        self._conns: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self._writer.close()

    def write(self, topic: str, msgtype: str, msg: Any, t_ns: int) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._ts)
            self._conns[topic] = conn
        self._writer.write(conn, int(t_ns), self._ts.serialize_cdr(msg, msgtype))

    def write_raw(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._ts)
            self._conns[topic] = conn
        self._writer.write(conn, int(t_ns), data)


# ------------------------------------------------------------------ message builders


def _types() -> Any:
    return typestore().types


def stamp_of(t: float) -> Any:
    T = _types()
    sec = int(np.floor(t))
    return T['builtin_interfaces/msg/Time'](sec=sec, nanosec=round((t - sec) * 1e9) % 1_000_000_000)


def header(t: float, frame_id: str = '') -> Any:
    return _types()['std_msgs/msg/Header'](stamp=stamp_of(t), frame_id=frame_id)


def joint_state(t: float, names: list[str], effort: list[float]) -> Any:
    T = _types()
    z = np.zeros(0)
    return T['sensor_msgs/msg/JointState'](
        header=header(t),
        name=names,
        position=z,
        velocity=z,
        effort=np.asarray(effort, dtype=np.float64),
    )


def strap_tension(t: float, names: list[str], tension: list[float]) -> Any:
    T = _types()
    return T['phrii_msgs/msg/StrapTension'](
        header=header(t), name=names, tension=np.asarray(tension, dtype=np.float64)
    )


def pose_stamped(t: float, frame: str, position: FloatArray, quat_xyzw: FloatArray) -> Any:
    T = _types()
    g = 'geometry_msgs/msg/'
    pose = T[g + 'Pose'](
        position=T[g + 'Point'](x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=T[g + 'Quaternion'](
            x=float(quat_xyzw[0]),
            y=float(quat_xyzw[1]),
            z=float(quat_xyzw[2]),
            w=float(quat_xyzw[3]),
        ),
    )
    return T[g + 'PoseStamped'](header=header(t, frame), pose=pose)
