"""Compare the estimates of a replay with a golden bag, field by field, within stated
tolerances: what a CI regression test calls (``phrii-replay compare OUT GOLDEN``).

ROS-free (rosbags). The estimate topics are compared message by message in bag order;
``/diagnostics`` (timings, periodic) and the markers (thinned for people) are not. Each
bag is read with the definitions it was recorded with; a field that only one of them has
(a golden recorded before the message gained it) is not compared.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..io.bags import read_streams

COMPARED = {
    '/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement',
    '/phrii/pressure_map': 'phrii_msgs/msg/PressureMap',
    '/phrii/attachment_pose': 'geometry_msgs/msg/PoseStamped',
}
# absolute tolerance per field name (SI units); every field not named here (stamps, names,
# frames, valid, reason, contact states) must be equal
TOLERANCES: dict[str, float] = {
    'input_torque': 1e-12,  # [N m] copied from the input
    'strap_tension': 1e-12,  # [N] copied from the input
    'translation': 1e-9,  # [m]
    'rotation': 1e-9,  # [rad]
    'position': 1e-9,  # [m] pressure sites, attachment pose
    'orientation': 1e-9,  # quaternion components
    'pressure': 1e-3,  # [Pa]
    'peak_pressure': 1e-3,  # [Pa]
    'normal_force': 1e-9,  # [N]
    'tangential_force': 1e-9,  # [N]
}


def _fields(msg: Any) -> list[str]:
    return [f for f in getattr(msg, '__dataclass_fields__', {}) if f != '__msgtype__']


def _differ(path: str, a: Any, b: Any, tol: float, tolerances: dict[str, float]) -> str:
    """'' or the first difference between ``a`` (output) and ``b`` (golden) under ``path``."""
    if _fields(a) or _fields(b):
        if type(a).__name__ != type(b).__name__:
            return f'{path}: type {type(a).__name__} != {type(b).__name__}'
        shared = set(_fields(b))
        for f in (f for f in _fields(a) if f in shared):
            d = _differ(
                f'{path}.{f}', getattr(a, f), getattr(b, f), tolerances.get(f, tol), tolerances
            )
            if d:
                return d
        return ''
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        x, y = np.asarray(a), np.asarray(b)
        if x.shape != y.shape:
            return f'{path}: shape {x.shape} != golden {y.shape}'
        if x.dtype.kind in 'fc' or y.dtype.kind in 'fc':
            bad = ~np.isclose(x, y, rtol=0.0, atol=tol, equal_nan=True)
        else:
            bad = x != y
        if bad.any():
            i = int(np.flatnonzero(bad.ravel())[0])
            return f'{path}[{i}]: {x.ravel()[i]!r} != golden {y.ravel()[i]!r} (tolerance {tol:g})'
        return ''
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        if len(a) != len(b):
            return f'{path}: {len(a)} items != golden {len(b)}'
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _differ(f'{path}[{i}]', x, y, tol, tolerances)
            if d:
                return d
        return ''
    if isinstance(a, float) or isinstance(b, float):
        same = (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol
        return '' if same else f'{path}: {a!r} != golden {b!r} (tolerance {tol:g})'
    return '' if a == b else f'{path}: {a!r} != golden {b!r}'


def compare_bags(out: Path, golden: Path, tolerances: dict[str, float] | None = None) -> str:
    """'' when ``out`` matches ``golden`` on the estimate topics, else the first difference
    (topic, message index, field). Raises BagError when either bag cannot be read."""
    tol = {**TOLERANCES, **(tolerances or {})}
    topics: dict[str, str | tuple[str, ...]] = dict(COMPARED)
    a = read_streams(out, topics, optional=topics)
    b = read_streams(golden, topics, optional=topics)
    for topic in COMPARED:
        ma = a[topic].msgs if topic in a else []
        mb = b[topic].msgs if topic in b else []
        for i, (x, y) in enumerate(zip(ma, mb, strict=False)):
            d = _differ(f'{topic}[{i}]', x, y, 0.0, tol)
            if d:
                return d
        if len(ma) != len(mb):
            return f'{topic}: {len(ma)} messages, golden has {len(mb)}'
    return ''
