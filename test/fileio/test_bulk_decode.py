"""The bulk CDR decoder gives exactly the arrays of rosbags' message-by-message path, on
the bundled gap session (mcap), a sqlite3 copy, sessions whose layouts vary (joint and strap
names, frame ids, a big-endian message), and keeps each bad-input error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.io import session as ses
from phrii_sim_node.io.errors import BagError

from .test_old_bags import _old_bag

REPO = Path(__file__).resolve().parents[2]
JS, ST, PS = (
    'sensor_msgs/msg/JointState',
    'phrii_msgs/msg/StrapTension',
    'geometry_msgs/msg/PoseStamped',
)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def _assert_same_session(path: Path, mocap: bool = True) -> ses.Session:
    bulk = ses.read_session(path, mocap=mocap)
    one = ses.read_session(path, mocap=mocap, per_message=True)
    a, b = bulk.schedule, one.schedule
    assert a.strap_names == b.strap_names
    for f in ('t_torque', 'torque', 't_tension', 'tension'):
        assert _same(getattr(a, f), getattr(b, f)), f
    for m in ('hand', 'attachment') if mocap else ():
        for f in ('t', 'position', 'quat'):
            assert _same(getattr(getattr(bulk, m), f), getattr(getattr(one, m), f)), (m, f)
    return bulk


def test_bundled_bag_decodes_the_same() -> None:
    s = _assert_same_session(REPO / 'bags/gap/stiffening_session')
    assert s.schedule.torque.size > 1000 and s.schedule.tension.size > 100


def _pose(w: bagio.BagWriter, topic: str, t: float, frame: str) -> None:
    q = np.array([0.0, 0.0, np.sin(t / 10), np.cos(t / 10)])
    w.write(topic, PS, bagio.pose_stamped(t, frame, np.array([t, 2 * t, -t]), q), round(t * 1e9))


def _mixed(path: Path, storage: str, straps: list[list[str]] | None = None) -> None:
    """A session whose messages change layout: joint order and count, frame ids of other
    lengths, one torque message serialized big-endian."""
    ts = bagio.typestore()
    joints = [
        ['index_mcp', 'index_pip'],
        ['index_pip', 'index_mcp'],
        ['index_mcp'],
        ['a', 'index_mcp', 'bb'],
    ]
    straps = straps or [['proximal_strap', 'distal_strap']] * 6
    with bagio.BagWriter(path, storage) as w:
        for i in range(40):
            t = 1.0 + 0.01 * i
            names = joints[i % len(joints)]
            eff = [0.1 * i + k for k in range(len(names))]
            msg = bagio.joint_state(t, names, eff)
            msg.header.frame_id = 'f' * (i % 5)
            big = i == 17
            w.write_raw(
                ses.TORQUE_TOPIC,
                JS,
                ts.serialize_cdr(msg, JS, little_endian=not big),
                round(t * 1e9),
            )
        for i, names in enumerate(straps):
            t = 1.0 + 0.05 * i
            w.write(
                ses.TENSION_TOPIC,
                ST,
                bagio.strap_tension(t, names, [3.0 + i] * len(names)),
                round(t * 1e9),
            )
        for i in range(20):
            _pose(w, ses.HAND_TOPIC, 1.0 + 0.02 * i, 'world')
            _pose(w, ses.ATTACHMENT_TOPIC, 1.0 + 0.02 * i + 1e-3, 'w' * (1 + i % 9))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_varying_layouts_decode_the_same(tmp_path: Path, storage: str) -> None:
    _mixed(tmp_path / 'mixed', storage)
    s = _assert_same_session(tmp_path / 'mixed')
    # index_mcp's effort wherever it sits among the names
    k = np.arange(40)
    want = 0.1 * k + np.array([0, 1, 0, 1])[k % 4]
    assert np.allclose(s.schedule.torque, want, rtol=0, atol=1e-12)


def test_bundled_session_as_sqlite3_decodes_the_same(tmp_path: Path) -> None:
    src = ses.read_session(REPO / 'bags/gap/stiffening_session', mocap=True)
    ses.write_session_bag(tmp_path / 'copy', src, storage='sqlite3')
    copy = _assert_same_session(tmp_path / 'copy')
    assert _same(copy.schedule.tension, src.schedule.tension)


def _errors(path: Path, mocap: bool = True) -> tuple[str, str]:
    out = []
    for per_message in (False, True):
        with pytest.raises(BagError) as err:
            ses.read_session(path, mocap=mocap, per_message=per_message)
        out.append(str(err.value))
    return out[0], out[1]


def test_varying_strap_sets_give_the_same_error(tmp_path: Path) -> None:
    two = ['proximal_strap', 'distal_strap']
    straps = [two, two, two, ['proximal_strap'], two, ['distal_strap', 'proximal_strap']]
    _mixed(tmp_path / 'ragged', 'mcap', straps)
    bulk, one = _errors(tmp_path / 'ragged')
    assert bulk == one
    assert "strap_tension message 3 has straps ['proximal_strap'] and 1 tensions" in bulk


def test_truncated_message_backwards_stamps_and_missing_topic(tmp_path: Path) -> None:
    ts = bagio.typestore()
    with bagio.BagWriter(tmp_path / 'cut') as w:
        for i in range(5):
            data = ts.serialize_cdr(bagio.joint_state(1.0 + i, ['index_mcp'], [0.1]), JS)
            w.write_raw(ses.TORQUE_TOPIC, JS, data[:-6] if i == 3 else data, 10**9 * (1 + i))
        w.write(ses.TENSION_TOPIC, ST, bagio.strap_tension(1.0, ['s'], [3.0]), 10**9)
    bulk, one = _errors(tmp_path / 'cut', mocap=False)
    assert bulk == one and 'message 3 on /maestro/mcp_torque does not decode' in bulk
    with bagio.BagWriter(tmp_path / 'back') as w:
        for i, t in enumerate([1.0, 1.1, 1.05, 1.2]):
            w.write(ses.TORQUE_TOPIC, JS, bagio.joint_state(t, ['index_mcp'], [0.0]), 10**9 + i)
        w.write(ses.TENSION_TOPIC, ST, bagio.strap_tension(1.0, ['s'], [3.0]), 10**9)
    bulk, one = _errors(tmp_path / 'back', mocap=False)
    assert bulk == one and 'header stamps on /maestro/mcp_torque go backwards at message 2' in bulk
    with pytest.raises(BagError, match=r'topic /mocap/hand missing'):
        ses.read_session(tmp_path / 'back', mocap=True)


def test_nested_sequences_of_a_bags_own_definitions(tmp_path: Path) -> None:
    _old_bag(tmp_path / 'old', 'mcap')
    topic = '/phrii/relative_displacement'
    want = {topic: 'phrii_msgs/msg/RelativeDisplacement'}
    msgs = bagio.read_streams(tmp_path / 'old', want)[topic].msgs
    tab = bagio.read_tables(tmp_path / 'old', want)[topic]
    assert tab.n == len(msgs) == 30 and len(tab.groups) == 1
    g = tab.groups[0]
    assert g.text['link'] == ('metacarpal_plate', 'phalanx_plate')
    assert _same(tab.column('rotation[1].z'), np.array([m.rotation[1].z for m in msgs]))
    assert _same(g.num['strap_tension'], np.stack([m.strap_tension for m in msgs]))
    assert 'translation_std' not in g.text and not any('_std' in k for k in g.num)
