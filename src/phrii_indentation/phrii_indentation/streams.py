"""The two recorded streams of a session, validated once at the boundary."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from phrii_indentation.errors import DataError

POSE_TOPIC = '/phantom/pose'
WRENCH_TOPIC = '/nano17/wrench'


@dataclass(frozen=True)
class Streams:
    """Probe pose and force samples, stamps relative to `start_ns`.

    pose_t: (n,) [s], position: (n, 3) [m] probe tip in the Phantom base frame;
    wrench_t: (m,) [s], force: (m, 3) [N] on the probe in the sensor frame.
    """

    start_ns: int
    pose_t: NDArray[np.float64]
    position: NDArray[np.float64]
    wrench_t: NDArray[np.float64]
    force: NDArray[np.float64]
    pose_frame: str = ''
    wrench_frame: str = ''
    source: str = ''


def _check(
    topic: str, stamp_ns: NDArray[np.int64], values: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The stream in header-stamp order (the order messages were received in may jitter:
    it is not the order they were measured in); raises DataError for too few messages, a
    non-finite value or a header stamp that repeats."""
    if len(stamp_ns) < 2:
        msg = f'{topic}: {len(stamp_ns)} messages, need at least 2'
        raise DataError(msg)
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if len(bad):
        msg = f'{topic}: non-finite value (NaN or inf) in message {bad[0]} ({len(bad)} in all)'
        raise DataError(msg)
    order = np.argsort(stamp_ns, kind='stable')
    sorted_ns = stamp_ns[order]
    same = np.flatnonzero(np.diff(sorted_ns) == 0)
    if len(same):
        first, again = sorted(order[same[0] : same[0] + 2].tolist())
        msg = (
            f'{topic}: header stamp repeated at message {again} ({stamp_ns[again] * 1e-9:.6f} s, '
            f'as message {first}; {len(same)} repeats in all)'
        )
        raise DataError(msg)
    return sorted_ns, values[order]


def make_streams(
    pose_ns: NDArray[np.int64],
    position: NDArray[np.float64],
    wrench_ns: NDArray[np.int64],
    force: NDArray[np.float64],
    *,
    pose_topic: str = POSE_TOPIC,
    wrench_topic: str = WRENCH_TOPIC,
    pose_frame: str = '',
    wrench_frame: str = '',
    source: str = '',
) -> Streams:
    """Validate header stamps [ns] and values, then build the streams.

    Each stream is put in header-stamp order. Raises DataError naming the topic and
    message when a stream is too short, holds a NaN, repeats a stamp, or when the two
    streams do not overlap in time.
    """
    pose_ns = np.asarray(pose_ns, dtype=np.int64)
    wrench_ns = np.asarray(wrench_ns, dtype=np.int64)
    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    force = np.asarray(force, dtype=np.float64).reshape(-1, 3)
    pose_ns, position = _check(pose_topic, pose_ns, position)
    wrench_ns, force = _check(wrench_topic, wrench_ns, force)
    lo, hi = max(pose_ns[0], wrench_ns[0]), min(pose_ns[-1], wrench_ns[-1])
    if hi <= lo:
        msg = f'{pose_topic} and {wrench_topic} do not overlap in time (header stamps)'
        raise DataError(msg)
    start = int(min(pose_ns[0], wrench_ns[0]))
    return Streams(
        start_ns=start,
        pose_t=(pose_ns - start).astype(np.float64) * 1e-9,
        position=position,
        wrench_t=(wrench_ns - start).astype(np.float64) * 1e-9,
        force=force,
        pose_frame=pose_frame,
        wrench_frame=wrench_frame,
        source=source,
    )
