"""Reading bags: both storage formats, and one clear error for each kind of bad bag."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from phrii_indentation.errors import BagError, DataError
from phrii_indentation.streams import make_streams

from phrii_indentation import bag_io, synth

from .conftest import _storage_file

SMALL = {'n_along': 1, 'n_repetitions': 1, 'lines': ('metacarpal_2',)}


@pytest.fixture(scope='module')
def small() -> synth.Session:
    return synth.simulate(synth.SynthConfig(seed=5, **SMALL))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_read_both_formats(storage: str, small: synth.Session, tmp_path: Path) -> None:
    synth.write_bag(small, tmp_path / 'b', storage)
    streams = bag_io.read_bag(tmp_path / 'b')
    ref = small.streams()
    np.testing.assert_allclose(streams.position, ref.position)
    np.testing.assert_allclose(streams.force, ref.force)
    np.testing.assert_allclose(streams.pose_t, ref.pose_t)
    assert streams.pose_frame == 'phantom_base'
    assert streams.wrench_frame == 'nano17'
    # A storage file on its own opens too.
    same = bag_io.read_bag(_storage_file(tmp_path / 'b'))
    np.testing.assert_array_equal(same.force, streams.force)


def test_receive_jitter_is_judged_by_header_stamps(small: synth.Session, tmp_path: Path) -> None:
    """Messages received up to 3 ms late (a busy recorder) land out of header-stamp order in
    the bag; the streams are taken in header-stamp order and equal the unjittered ones."""
    import dataclasses

    rng = np.random.default_rng(29)
    late = rng.integers(0, 3_000_000, len(small.pose_recv_ns))
    jittered = dataclasses.replace(small, pose_recv_ns=small.pose_recv_ns + late)
    recv_order = np.argsort(jittered.pose_recv_ns, kind='stable')
    assert (np.diff(small.pose_ns[recv_order]) < 0).any()  # the bag order is not stamp order
    synth.write_bag(jittered, tmp_path / 'b')
    streams, ref = bag_io.read_bag(tmp_path / 'b'), small.streams()
    np.testing.assert_array_equal(streams.pose_t, ref.pose_t)
    np.testing.assert_array_equal(streams.position, ref.position)


def test_custom_topic_names(small: synth.Session, tmp_path: Path) -> None:
    synth.write_bag(small, tmp_path / 'b', pose_topic='/p', wrench_topic='/w')
    assert len(bag_io.read_bag(tmp_path / 'b', '/p', '/w').force) == len(small.wrench_ns)


def test_bad_bags_give_one_clear_error(bad_bag: tuple[Path, str, str]) -> None:
    path, error, pattern = bad_bag
    with pytest.raises((BagError, DataError), match=pattern) as info:
        bag_io.read_bag(path)
    assert type(info.value).__name__ == error
    assert '\n' not in str(info.value)


def test_corrupt_message_bytes(small: synth.Session, tmp_path: Path) -> None:
    bad = [
        bytes(m[:20])
        for m in synth.cdr.encode(synth.cdr.POSE_STAMPED, small.pose_ns[:3], 'x', small.pose[:3])
    ]
    with pytest.raises(Exception, match=r'.'):
        bag_io.decode_generic(synth.cdr.POSE_STAMPED, list(bad))


@pytest.mark.parametrize(
    ('cut', 'match'),
    [
        (lambda a: a[:1], r'/phantom/pose: 1 messages, need at least 2'),
        (lambda a: a + 10**12, r'do not overlap in time'),
    ],
)
def test_stream_checks(
    small: synth.Session, cut: Callable[[np.ndarray], np.ndarray], match: str
) -> None:
    pose_ns = cut(small.pose_ns)
    with pytest.raises(DataError, match=match):
        make_streams(pose_ns, small.pose[: len(pose_ns), :3], small.wrench_ns, small.wrench[:, :3])
