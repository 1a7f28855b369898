"""Fixtures of the indentation tests: synthetic sessions and bags, written once per run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from phrii_indentation import synth


def match_points(doc_points: list[dict[str, Any]], truth: dict[str, Any]) -> list[tuple[Any, Any]]:
    """Pairs (map point, truth point) matched by nearest position."""
    pairs = []
    for t in truth['points']:
        d = [np.linalg.norm(np.subtract(p['position_m'], t['position_m'])) for p in doc_points]
        pairs.append((doc_points[int(np.argmin(d))], t))
    return pairs


@pytest.fixture(scope='session')
def bag_factory(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """make(storage='mcap', **SynthConfig fields) -> bag path, cached per settings."""
    cache: dict[str, Path] = {}

    def make(storage: str = 'mcap', **kw: Any) -> Path:
        key = f'{storage}-{sorted(kw.items())}'
        if key not in cache:
            path = tmp_path_factory.mktemp('bags') / f'session_{storage}'
            session = synth.simulate(synth.SynthConfig(**kw))
            synth.write_bag(session, path, storage)
            synth.write_truth(session, synth.truth_path(path))
            cache[key] = path
        return cache[key]

    return make


@pytest.fixture(scope='session')
def full_bag(bag_factory: Callable[..., Path]) -> Path:
    """The paper's grid: 15 points x 5 repetitions, mcap."""
    return bag_factory('mcap', seed=3)


def _small() -> synth.Session:
    return synth.simulate(
        synth.SynthConfig(seed=5, n_along=1, n_repetitions=1, lines=('metacarpal_2',))
    )


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))


def _empty(path: Path, storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    from phrii_indentation import bag_io

    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        w.add_connection('/phantom/pose', synth.cdr.POSE_STAMPED, typestore=bag_io.typestore())


def _wrong_type(path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    from phrii_indentation import bag_io

    store = bag_io.typestore()
    t = store.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/phantom/pose', 'geometry_msgs/msg/PointStamped', typestore=store)
        w.add_connection('/nano17/wrench', synth.cdr.WRENCH_STAMPED, typestore=store)
        header = t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id=''
        )
        msg = t['geometry_msgs/msg/PointStamped'](
            header=header, point=t['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0)
        )
        w.write(c, 1, store.serialize_cdr(msg, 'geometry_msgs/msg/PointStamped'))


def _truncated(path: Path, storage: str) -> None:
    synth.write_bag(_small(), path, storage)
    f = _storage_file(path)
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])


def _corrupt(path: Path, suffix: str) -> Path:
    path.mkdir()
    f = path / f'junk{suffix}'
    f.write_bytes(np.random.default_rng(0).bytes(5000))
    return f


def _bad_values(path: Path, what: str) -> None:
    import dataclasses

    s = _small()
    if what == 'nan':
        wrench = s.wrench.copy()
        wrench[100, 2] = np.nan
        s = dataclasses.replace(s, wrench=wrench)
    else:
        stamps = s.pose_ns.copy()
        stamps[51] = stamps[50]
        s = dataclasses.replace(s, pose_ns=stamps)
    synth.write_bag(s, path)


# kind -> (make(path) -> bag to open (None: path), error class name, message pattern)
BAD_BAGS: dict[str, tuple[Callable[[Path], Path | None], str, str]] = {
    'missing': (lambda p: None, 'BagError', r'Could not read bag .*: no such file or directory'),
    'empty_mcap': (lambda p: _empty(p, 'mcap'), 'BagError', r'is empty \(no messages\)'),
    'empty_sqlite3': (lambda p: _empty(p, 'sqlite3'), 'BagError', r'is empty \(no messages\)'),
    'truncated_mcap': (lambda p: _truncated(p, 'mcap'), 'BagError', r'Could not read bag .*: '),
    'truncated_sqlite3': (
        lambda p: _truncated(p, 'sqlite3'),
        'BagError',
        r'Could not read bag .*: ',
    ),
    'corrupt_mcap': (lambda p: _corrupt(p, '.mcap'), 'BagError', r'Could not read bag .*junk'),
    'corrupt_db3': (lambda p: _corrupt(p, '.db3'), 'BagError', r'Could not read bag .*junk'),
    'missing_topic': (
        lambda p: synth.write_bag(_small(), p, wrench_topic='/ati/wrench'),
        'BagError',
        r'has no topic /nano17/wrench \(topics: /ati/wrench, /phantom/pose\)',
    ),
    'wrong_type': (
        _wrong_type,
        'BagError',
        r'topic /phantom/pose has type geometry_msgs/msg/PointStamped, '
        r'expected geometry_msgs/msg/PoseStamped',
    ),
    'nan': (
        lambda p: _bad_values(p, 'nan'),
        'DataError',
        r'/nano17/wrench: non-finite value \(NaN or inf\) in message 100',
    ),
    'repeated_stamp': (
        lambda p: _bad_values(p, 'repeat'),
        'DataError',
        r'/phantom/pose: header stamp repeated at message 51 \([0-9.]+ s, as message 50; 1 ',
    ),
}


@pytest.fixture(params=sorted(BAD_BAGS))
def bad_bag(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, str, str]:
    """(bag path, error class name, message pattern) for each kind of bad bag."""
    make, error, pattern = BAD_BAGS[request.param]
    path = tmp_path / 'bad'
    opened = make(path)
    return (opened or path), error, pattern
