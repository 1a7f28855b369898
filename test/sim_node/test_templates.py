"""The estimate messages as the node publishes them (io/cdr.py ``Template``): a template
serialised by rclpy, its numbers written in place and its last field, the reasons a band
is not trusted, set by :meth:`Template.data_with`, read back by rclpy's own deserialiser
and by rosbags."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import Point, Vector3
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.io.cdr import Template, Unsupported
from phrii_sim_node.live.sim_node import UNTRUSTED
from rclpy.serialization import deserialize_message, serialize_message

from phrii_msgs.msg import PressureMap, RelativeDisplacement

#: string lengths 0 to 4 after one another (every alignment of the next length field),
#: a multi-byte character, and the node's own kinds of entry
REASONS = [
    ('check_pending',),
    ('', 'a', 'ab', 'abc', 'abcd', 'µ'),
    ('skewed:prior:subcutaneous_modulus', 'spread:prior:palmar_modulus', 'curve_kink:pp_near'),
]


def _displacement() -> RelativeDisplacement:
    msg = RelativeDisplacement()
    msg.header.frame_id = 'metacarpal'
    msg.link = ['metacarpal_plate', 'phalanx_plate']
    msg.reference_frame = ['metacarpal', 'proximal_phalanx']
    msg.translation = [Vector3() for _ in range(2)]
    msg.rotation = [Vector3() for _ in range(2)]
    msg.valid = True
    msg.strap_name = ['proximal_strap', 'distal_strap']
    msg.strap_tension = [0.0, 0.0]
    msg.translation_std = [Vector3() for _ in range(2)]
    msg.rotation_std = [Vector3() for _ in range(2)]
    msg.uncertainty_sources = ['prior:subcutaneous_modulus']
    return msg


def _pressure() -> PressureMap:
    msg = PressureMap()
    msg.header.frame_id = 'metacarpal'
    msg.name = ['mc_far', 'mc_near', 'palm']
    msg.position = [Point() for _ in range(3)]
    msg.pressure = msg.normal_force = msg.tangential_force = [0.0] * 3
    msg.state = bytes(3)
    msg.valid = True
    msg.pressure_std = msg.normal_force_std = [0.0] * 3
    msg.first_order = bytes(3)
    msg.uncertainty_sources = ['prior:palmar_modulus', 'input:mcp_torque']
    return msg


def _fill(t: Template, cls: Any) -> None:
    """Numbers written in place, as the node writes them."""
    t.view('header.stamp.sec')[0] = 12
    t.view('header.stamp.nanosec')[0] = 345_678_901
    if cls is RelativeDisplacement:
        t.view('translation[0].x', 6)[:] = np.arange(6) * 1e-3
        t.view('rotation_std[0].x', 6)[:] = 0.01
        t.view('strap_tension')[:] = [4.0, 5.5]
    else:
        t.view('pressure')[:] = [1e4, 2e4, 0.0]
        t.view('first_order')[:] = [0, 3, 1]
        t.view('peak_pressure')[0] = 2e4


@pytest.mark.parametrize('cls', [RelativeDisplacement, PressureMap])
@pytest.mark.parametrize('reasons', REASONS)
def test_reasons_appended_to_a_template_read_back_by_rclpy_and_rosbags(
    cls: Any, reasons: tuple[str, ...]
) -> None:
    msgtype = f'phrii_msgs/msg/{cls.__name__}'
    store = bagio.typestore()
    t = Template(serialize_message(_displacement() if cls is RelativeDisplacement else _pressure()),
                 msgtype, store.fielddefs)  # fmt: skip
    _fill(t, cls)
    plain = deserialize_message(t.data(), cls)
    assert list(plain.untrusted_because) == []
    got = deserialize_message(t.data_with(UNTRUSTED, reasons), cls)
    assert list(got.untrusted_because) == list(reasons)
    # every other field as the template has it
    plain.untrusted_because = list(reasons)
    assert got == plain
    assert got.header.stamp.nanosec == 345_678_901
    back = store.deserialize_cdr(t.data_with(UNTRUSTED, reasons), msgtype)
    assert list(back.untrusted_because) == list(reasons)
    # the template itself is unchanged, and is written again as before
    assert list(deserialize_message(t.data(), cls).untrusted_because) == []
    t.view('header.stamp.sec')[0] = 13
    assert deserialize_message(t.data_with(UNTRUSTED, reasons), cls).header.stamp.sec == 13


def test_only_a_string_sequence_ending_the_message_is_appended() -> None:
    t = Template(
        serialize_message(_displacement()),
        'phrii_msgs/msg/RelativeDisplacement',
        bagio.typestore().fielddefs,
    )
    with pytest.raises(Unsupported, match='uncertainty_sources: not a string sequence ending'):
        t.data_with('uncertainty_sources', ('x',))
    with pytest.raises(Unsupported, match='input_torque: not a string sequence ending'):
        t.data_with('input_torque', ('x',))


def joint_state(node: Any, torque: float) -> bytes:
    """A fresh torque input for the node in this process, serialised (its strap tensions
    given just before)."""
    from sensor_msgs.msg import JointState

    from phrii_msgs.msg import StrapTension

    stamp = node.get_clock().now().to_msg()  # the node clock: fresh inputs
    tension = StrapTension(name=['proximal_strap', 'distal_strap'], tension=[5.0, 5.0])
    tension.header.stamp = stamp
    node._on_tension(tension)
    js = JointState(name=['index_mcp'], effort=[torque])
    js.header.stamp = stamp
    return bytes(serialize_message(js))


@pytest.mark.parametrize('uncertainty', ['priors', ''])
def test_a_valid_estimate_without_standard_deviations_says_why(uncertainty: str) -> None:
    """The node in this process, its displacement publisher read where it is called.
    With the uncertainty off a valid estimate has no standard deviations and no reasons;
    with it on, the first estimate's check is pending, and a propagation that fails
    leaves the estimate valid, without standard deviations, and says so."""
    import rclpy
    from phrii_sim_node.core.errors import SolverError
    from phrii_sim_node.live.sim_node import SimNode

    rclpy.init(args=['--ros-args', '-p', f'uncertainty:={uncertainty!r}'])
    node = None
    try:
        node = SimNode()
        sent: list[bytes] = []
        node.pub_disp.publish = sent.append  # type: ignore[method-assign]

        def estimate_now(torque: float) -> RelativeDisplacement:
            node._solve_and_publish(joint_state(node, torque))
            assert isinstance(sent[-1], bytes), sent[-1]  # a valid estimate: the template's
            out = deserialize_message(sent[-1], RelativeDisplacement)
            assert out.valid, out.reason
            return out

        ok = estimate_now(-0.5)
        prop = node.propagator
        if prop is None:
            assert uncertainty == '' and not ok.uncertainty_trusted
            assert list(ok.untrusted_because) == [] and len(ok.rotation_std) == 0
            return
        assert len(ok.rotation_std) == 2 and not ok.uncertainty_trusted
        assert ok.untrusted_because[0] == 'check_pending'

        def fail(*_: Any) -> Any:
            msg = 'no convergence'
            raise SolverError(msg)

        prop.update = fail  # type: ignore[method-assign]
        failed = estimate_now(-0.4)
        assert list(failed.untrusted_because) == ['propagation_failed']
        assert not failed.uncertainty_trusted and len(failed.rotation_std) == 0
        assert list(failed.uncertainty_sources) == list(ok.uncertainty_sources)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def test_reader_same_is_the_layout_of_the_reference() -> None:
    """``Reader.same`` (runs of structural bytes) answers as the byte-by-byte definition
    does (the reference's structural bytes at their positions, and its length), on
    JointState inputs that differ from the reference in numbers only, in a name's
    characters or length, or in a sequence's length."""
    from phrii_sim_node.io.cdr import Reader
    from sensor_msgs.msg import JointState

    def joint(names: list[str], effort: list[float], position: tuple[float, ...] = ()) -> bytes:
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = 17, 5
        m.header.frame_id = 'hand'
        m.name, m.effort, m.position = names, effort, list(position)
        return bytes(serialize_message(m))

    ref = joint(['index_mcp', 'thumb_cmc'], [0.1, 0.2])
    reader = Reader(ref, 'sensor_msgs/msg/JointState', bagio.typestore().fielddefs)
    lay_bytes = np.frombuffer(ref, dtype=np.uint8)
    rng = np.random.default_rng(3)
    cases = [joint(['index_mcp', 'thumb_cmc'], rng.normal(size=2).tolist()) for _ in range(20)]
    cases += [
        joint(['index_mcq', 'thumb_cmc'], [0.1, 0.2]),
        joint(['index_mcp', 'thumb_cmd'], [0.1, 0.2]),
        joint(['index_mcp', 'thumb_cm'], [0.1, 0.2, 0.3]),
        joint(['index_mcp'], [0.1]),
        joint(['index_mcp', 'thumb_cmc'], [0.1, 0.2], [0.0, 0.0]),
        joint(['thumb_cmc', 'index_mcp'], [0.1, 0.2]),
        ref[:-1],
        ref + b'\0',
    ]
    want = {True: 0, False: 0}
    for data in cases:
        same = len(data) == len(ref) and bool(
            (np.frombuffer(data, dtype=np.uint8)[reader._structural_positions] ==
             lay_bytes[reader._structural_positions]).all()
        )  # fmt: skip
        assert reader.same(data) is same
        want[same] += 1
    assert want[True] == 20 and want[False] == 8
