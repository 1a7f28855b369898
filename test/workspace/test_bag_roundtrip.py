"""Every phrii type through a rosbag2 file (mcap and sqlite3) and rclpy (de)serialisation.

The bag side uses rosbags with the types registered from the .msg text; the ROS side
uses the rosidl-built phrii_msgs. Values are compared, not bytes (Fast-CDR leaves
padding uninitialised)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.io import bags as bagio
from rclpy.serialization import deserialize_message, serialize_message


def _rosbags_samples() -> dict[str, Any]:
    T = bagio.typestore().types
    g = 'geometry_msgs/msg/'
    pt = [T[g + 'Point'](x=0.01 * i, y=-0.02, z=0.5) for i in range(3)]
    v3 = [T[g + 'Vector3'](x=1e-3, y=2e-3 * i, z=-0.1) for i in range(2)]
    h = bagio.header(12.345678901, 'metacarpal')
    return {
        'StrapTension': T['phrii_msgs/msg/StrapTension'](
            header=h, name=['proximal_strap', 'distal_strap'], tension=np.array([2.5, 8.0])
        ),
        'PressureMap': T['phrii_msgs/msg/PressureMap'](
            header=h,
            name=['mc_far', 'mc_near', 'palm'],
            position=pt,
            pressure=np.array([0.0, 5.4e4, 1.2e5]),
            normal_force=np.array([0.0, 13.5, 24.0]),
            tangential_force=np.array([0.0, -0.5, 2.25]),
            state=np.array([1, 0, 2], dtype=np.uint8),
            peak_pressure=1.2e5,
            valid=True,
            reason='',
            pressure_std=np.array([0.0, 3.1e3, 8.0e3]),
            normal_force_std=np.array([0.0, 0.8, 1.6]),
            peak_pressure_std=8.0e3,
            first_order=np.array([1, 0, 2], dtype=np.uint8),
            peak_ambiguous=False,
            uncertainty_sources=['prior:palmar_modulus', 'input:mcp_torque'],
            uncertainty_trusted=False,
            untrusted_because=['contact_transition:mc_far', 'slip_transition:palm'],
        ),
        'RelativeDisplacement': T['phrii_msgs/msg/RelativeDisplacement'](
            header=h,
            link=['metacarpal_plate', 'phalanx_plate'],
            reference_frame=['metacarpal', 'proximal_phalanx'],
            translation=v3,
            rotation=v3[::-1],
            valid=False,
            reason='strap tension stale (0.6 s)',
            input_torque=-0.25,
            strap_name=['proximal_strap', 'distal_strap'],
            strap_tension=np.array([2.0, 2.5]),
            translation_std=v3,
            rotation_std=v3,
            uncertainty_sources=['map:k_dorsum'],
            uncertainty_trusted=True,
            untrusted_because=[],
        ),
        'StiffnessMap': T['phrii_msgs/msg/StiffnessMap'](
            header=h,
            k_indenter=2670.0,
            id=np.array([0, 1, 2], dtype=np.uint32),
            region=['metacarpal_2', 'metacarpal_3', 'intermetacarpal'],
            position=pt,
            stiffness_mean=np.array([1100.0, 1250.0, 980.0]),
            stiffness_std=np.array([40.0, 55.0, 30.0]),
            n_repetitions=np.array([5, 5, 4], dtype=np.uint32),
        ),
    }


def _plain(v: Any) -> Any:
    """Comparable plain value of a rosbags or rclpy message (recursively)."""
    if isinstance(v, (str, bool, int, float)):
        return v
    if isinstance(v, (list, tuple, np.ndarray)) or type(v).__name__ == 'array':
        return [_plain(x) for x in list(v)]
    if isinstance(v, np.generic):
        return v.item()
    fields = getattr(v, '__dataclass_fields__', None)
    if fields is not None:
        # rosbags dataclasses list the constants (STATE_*) as fields too
        return {k: _plain(getattr(v, k)) for k in fields if k != '__msgtype__' and not k.isupper()}
    slots = v.get_fields_and_field_types()
    return {k: _plain(getattr(v, k)) for k in slots}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_every_phrii_type_round_trips(tmp_path: Path, storage: str) -> None:
    import phrii_msgs.msg as pm

    samples = _rosbags_samples()
    bag = tmp_path / f'types_{storage}'
    with bagio.BagWriter(bag, storage) as w:
        for i, (name, msg) in enumerate(samples.items()):
            w.write(f'/t/{name}', f'phrii_msgs/msg/{name}', msg, 1000 + i)
    assert bagio.storage_of(bag) == storage
    streams = bagio.read_streams(bag, {f'/t/{n}': f'phrii_msgs/msg/{n}' for n in samples})
    ts = bagio.typestore()
    for name, sent in samples.items():
        got = streams[f'/t/{name}'].msgs[0]
        assert _plain(got) == _plain(sent)
        # rosbags CDR bytes decode in rclpy ...
        ros_cls = getattr(pm, name)
        ros_msg = deserialize_message(
            bytes(ts.serialize_cdr(sent, f'phrii_msgs/msg/{name}')), ros_cls
        )
        assert _plain(ros_msg) == _plain(sent)
        # ... and rclpy's bytes decode in rosbags
        back = ts.deserialize_cdr(serialize_message(ros_msg), f'phrii_msgs/msg/{name}')
        assert _plain(back) == _plain(sent)
