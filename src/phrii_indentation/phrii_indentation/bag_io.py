"""Read the pose and wrench topics of a rosbag2 (mcap or sqlite3) into arrays."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from phrii_sim_node.io.bags import read_mcap
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from phrii_indentation import cdr
from phrii_indentation.errors import BagError
from phrii_indentation.streams import POSE_TOPIC, WRENCH_TOPIC, Streams, make_streams

Decoded = tuple[NDArray[np.int64], str, NDArray[np.float64]]
_TYPESTORE: list[Typestore] = []


def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore (built once)."""
    if not _TYPESTORE:
        _TYPESTORE.append(get_typestore(Stores.ROS2_JAZZY))
    return _TYPESTORE[0]


def decode_generic(msgtype: str, raw: list[bytes | memoryview]) -> Decoded:
    """Stamps [ns], frame_id and values of each message, with the rosbags deserializer."""
    store = typestore()
    stamps = np.empty(len(raw), dtype=np.int64)
    values = np.empty((len(raw), cdr.N_VALUES[msgtype]), dtype=np.float64)
    frame = ''
    for i, data in enumerate(raw):
        msg: Any = store.deserialize_cdr(bytes(data), msgtype)
        stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        frame = msg.header.frame_id
        if msgtype == cdr.POSE_STAMPED:
            p, q = msg.pose.position, msg.pose.orientation
            values[i] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        else:
            f, t = msg.wrench.force, msg.wrench.torque
            values[i] = (f.x, f.y, f.z, t.x, t.y, t.z)
    return stamps, frame, values


def decode(msgtype: str, raw: list[bytes | memoryview]) -> Decoded:
    """Fixed-layout numpy decoding where it applies, the generic deserializer otherwise."""
    return cdr.decode(msgtype, raw) or decode_generic(msgtype, raw)


def read_raw(path: Path, topics: dict[str, str]) -> dict[str, list[bytes | memoryview]]:
    """Raw CDR of every message on each topic (topic -> expected type), in bag order."""
    try:
        reader = Reader(path)
        reader.open()
    except FileNotFoundError as err:
        what = (
            'a folder with no rosbag2 bag in it (no metadata.yaml, no .mcap or .db3)'
            if Path(path).is_dir()
            else 'no such file or directory'
        )
        msg = f'Could not read bag {path}: {what}'
        raise BagError(msg) from err
    except Exception as err:  # rosbags and its storage libraries raise many kinds
        msg = f'Could not read bag {path}: {err or type(err).__name__}'
        raise BagError(msg) from err
    try:
        if reader.message_count == 0:
            msg = f'Bag {path} is empty (no messages)'
            raise BagError(msg)
        found = {c.topic: c.msgtype for c in reader.connections}
        for topic, msgtype in topics.items():
            if topic not in found:
                have = ', '.join(sorted(found)) or 'none'
                msg = f'Bag {path} has no topic {topic} (topics: {have})'
                raise BagError(msg)
            if found[topic] != msgtype:
                msg = f'Bag {path}: topic {topic} has type {found[topic]}, expected {msgtype}'
                raise BagError(msg)
        conns = [c for c in reader.connections if c.topic in topics]
        raw: dict[str, list[bytes | memoryview]] = {t: [] for t in topics}
        once = read_mcap(path, conns)  # one pass over an MCAP bag's file
        if once is not None:
            for topic, items in once.items():
                raw[topic] = [data for _, data in items]
        else:
            by_id = {c.id: raw[c.topic] for c in conns}
            for conn, _, data in reader.messages(connections=conns):
                by_id[conn.id].append(data)
    except BagError:
        raise
    except Exception as err:  # a corrupt or truncated file fails while iterating
        msg = f'Could not read bag {path}: {err or type(err).__name__}'
        raise BagError(msg) from err
    finally:
        reader.close()
    return raw


def read_bag(
    path: str | Path, pose_topic: str = POSE_TOPIC, wrench_topic: str = WRENCH_TOPIC
) -> Streams:
    """Probe positions [m] and forces [N] of a bag, validated (see `make_streams`)."""
    path = Path(path)
    raw = read_raw(path, {pose_topic: cdr.POSE_STAMPED, wrench_topic: cdr.WRENCH_STAMPED})
    try:
        pose_ns, pose_frame, pose = decode(cdr.POSE_STAMPED, raw[pose_topic])
        wrench_ns, wrench_frame, wrench = decode(cdr.WRENCH_STAMPED, raw[wrench_topic])
    except Exception as err:  # the generic deserializer fails on garbage bytes
        msg = f'Could not decode messages in bag {path}: {err or type(err).__name__}'
        raise BagError(msg) from err
    return make_streams(
        pose_ns,
        pose[:, :3],
        wrench_ns,
        wrench[:, :3],
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        pose_frame=pose_frame,
        wrench_frame=wrench_frame,
        source=str(path),
    )
