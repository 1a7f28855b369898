"""The one-pass MCAP read (phrii_sim_node.io.mcap) gives exactly the messages, in exactly
the order, of rosbags' message generator: on the bundled MCAP bags and on a bag whose log
times go back and repeat across topics and chunks; zstd chunks (the indentation demo)
too. A file it does not read (a chunk's own size field wrong) is read by rosbags."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.io import mcap
from phrii_sim_node.io import session as ses
from rosbags.rosbag2 import Reader

REPO = Path(__file__).resolve().parents[2]
JS, ST = 'sensor_msgs/msg/JointState', 'phrii_msgs/msg/StrapTension'
BUNDLED = [
    'bags/gap/stiffening_session',
    'bags/session/maestro_session',
    'bags/indentation/demo_mcap',
]


def _rosbags(path: Path) -> tuple[list, dict[str, list[tuple[int, bytes]]]]:
    with Reader(path) as r:
        conns = list(r.connections)
        out: dict[str, list[tuple[int, bytes]]] = {c.topic: [] for c in conns}
        for c, t, data in r.messages(connections=conns):
            out[c.topic].append((t, bytes(data)))
    return conns, out


@pytest.mark.parametrize('bag', BUNDLED)
def test_the_bundled_bags_read_as_rosbags_reads_them(bag: str) -> None:
    conns, want = _rosbags(REPO / bag)
    got = bagio.read_mcap(REPO / bag, conns)
    assert got is not None  # read by the pass, not handed back to rosbags
    assert got == want


def _shuffled(path: Path, n: int) -> None:
    """Log times that go back, repeat within a topic and across topics, over several
    chunks (rosbags' writer closes a chunk every 1 MiB: large messages fill several)."""
    rng = np.random.default_rng(5)
    ts = bagio.typestore()
    with bagio.BagWriter(path) as w:
        for i in range(n):
            t_ns = 10**9 + int(rng.integers(0, 50)) * 10**6
            names = [f'j{k}' for k in range(int(rng.integers(1, 400)))]  # up to 4 kB each
            data = ts.serialize_cdr(bagio.joint_state(1.0, names, [0.1 * i] * len(names)), JS)
            w.write_raw(ses.TORQUE_TOPIC, JS, data, t_ns)
            if i % 3 == 0:
                w.write(ses.TENSION_TOPIC, ST, bagio.strap_tension(1.0, ['s'], [i]), t_ns)


def test_log_times_that_go_back_and_repeat_keep_rosbags_order(tmp_path: Path) -> None:
    _shuffled(tmp_path / 'b', 1500)
    conns, want = _rosbags(tmp_path / 'b')
    (file,) = (tmp_path / 'b').glob('*.mcap')
    assert file.stat().st_size > 3 * 2**20  # several chunks of 1 MiB
    got = bagio.read_mcap(tmp_path / 'b', conns)
    assert got is not None and got == want
    assert [t for t, _ in want[ses.TORQUE_TOPIC]] != sorted(
        {t for t, _ in want[ses.TORQUE_TOPIC]}
    )  # ties present


def _first_chunk(raw: bytes) -> int:
    """Where the file's first chunk record starts."""
    pos = 8
    while raw[pos] != 0x06:
        pos += 9 + struct.unpack_from('<Q', raw, pos + 1)[0]
    return pos


def test_a_file_the_pass_does_not_read_is_read_by_rosbags(tmp_path: Path) -> None:
    _shuffled(tmp_path / 'b', 60)
    (file,) = (tmp_path / 'b').glob('*.mcap')
    raw = bytearray(file.read_bytes())
    at = _first_chunk(raw) + 9 + 16  # its uncompressed size
    struct.pack_into('<Q', raw, at, struct.unpack_from('<Q', raw, at)[0] + 1)
    file.write_bytes(bytes(raw))
    with pytest.raises(mcap.UnreadError, match='size'):
        mcap.read_topics(file, {ses.TORQUE_TOPIC})
    # rosbags sizes chunks from the summary's index: it reads the file as written
    conns, want = _rosbags(tmp_path / 'b')
    got = bagio.read_streams(tmp_path / 'b', {ses.TORQUE_TOPIC: JS})[ses.TORQUE_TOPIC]
    assert got.recv.tolist() == [t * 1e-9 for t, _ in want[ses.TORQUE_TOPIC]]
    assert bagio.read_mcap(tmp_path / 'b', conns) is None
