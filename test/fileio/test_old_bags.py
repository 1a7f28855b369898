"""Bags recorded before the estimate messages gained fields stay readable: the readers
decode each bag with the message definitions it carries."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.cli import sim as sim_cli
from phrii_sim_node.io import bags as bagio
from phrii_sim_node.live.compare import compare_bags

#: the definitions of the two estimate messages in older bags: the current files cut
#: where the uncertainty block begins, or where the reasons a band is not trusted begin
CUTS = {'before_uncertainty': '# uncertainty', 'before_reasons': 'string[] untrusted_because'}
NAMES = ('RelativeDisplacement', 'PressureMap')


def _definitions(cut: str | None) -> dict[str, str]:
    d = bagio.msg_dir()
    out = {}
    for name in NAMES:
        text = (d / f'{name}.msg').read_text()
        if cut is not None:
            assert CUTS[cut] in text  # the block this test cuts off is there
            text = text[: text.index(CUTS[cut])]
        out[name] = text
    return out


def _old_bag(
    path: Path, storage: str, cut: str | None = 'before_uncertainty', n: int = 30, rot: float = 0.05
) -> None:
    """``n`` estimates written with the definitions of ``cut`` (None: the current ones)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in _definitions(cut).items():
        types.update(get_types_from_msg(text, f'phrii_msgs/msg/{name}'))
    ts.register(types)
    Disp = ts.types['phrii_msgs/msg/RelativeDisplacement']
    Press = ts.types['phrii_msgs/msg/PressureMap']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    V3 = ts.types['geometry_msgs/msg/Vector3']
    P = ts.types['geometry_msgs/msg/Point']

    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        cd = w.add_connection('/phrii/relative_displacement', Disp.__msgtype__, typestore=ts)
        cp = w.add_connection('/phrii/pressure_map', Press.__msgtype__, typestore=ts)
        for i in range(n):
            h = Header(stamp=Time(sec=100 + i // 10, nanosec=(i % 10) * 100_000_000), frame_id='m')
            d: dict[str, Any] = {
                'header': h,
                'link': ['metacarpal_plate', 'phalanx_plate'],
                'reference_frame': ['metacarpal', 'proximal_phalanx'],
                'translation': [V3(x=0.0, y=0.0, z=0.0)] * 2,
                'rotation': [V3(x=0.0, y=0.0, z=rot), V3(x=0.0, y=0.0, z=0.02)],
                'valid': True,
                'reason': '',
                'input_torque': 0.3,
                'strap_name': ['proximal_strap', 'distal_strap'],
                'strap_tension': np.array([5.0, 5.0]),
            }
            p: dict[str, Any] = {
                'header': h,
                'name': ['a', 'b'],
                'position': [P(x=0.0, y=0.0, z=0.0)] * 2,
                'pressure': np.array([40e3, 30e3]),
                'normal_force': np.array([5.0, 4.0]),
                'tangential_force': np.array([0.1, 0.2]),
                'state': np.array([0, 0], dtype=np.uint8),
                'peak_pressure': 40e3,
                'valid': True,
                'reason': '',
            }
            if cut != 'before_uncertainty':
                trusted = i % 2 == 0
                d |= {
                    'translation_std': [V3(x=0.0, y=0.0, z=0.0)] * 2,
                    'rotation_std': [V3(x=0.0, y=0.0, z=0.001), V3(x=0.0, y=0.0, z=0.002)],
                    'uncertainty_sources': ['prior:subcutaneous_modulus'],
                    'uncertainty_trusted': trusted,
                }
                p |= {
                    'pressure_std': np.array([2e3, 1e3]),
                    'normal_force_std': np.array([0.25, 0.1]),
                    'peak_pressure_std': 2e3,
                    'first_order': np.array([0, 0], dtype=np.uint8),
                    'peak_ambiguous': False,
                    'uncertainty_sources': ['prior:subcutaneous_modulus'],
                    'uncertainty_trusted': trusted,
                }
            if cut is None:
                why = [] if i % 2 == 0 else ['skewed:prior:subcutaneous_modulus']
                d['untrusted_because'] = p['untrusted_because'] = why
            t_ns = (100 + i // 10) * 10**9 + (i % 10) * 100_000_000
            w.write(cd, t_ns, ts.serialize_cdr(Disp(**d), Disp.__msgtype__))
            w.write(cp, t_ns, ts.serialize_cdr(Press(**p), Press.__msgtype__))


#: the summary's row of the bag each definition wrote (no standard deviations before
#: the uncertainty fields)
ROWS = {
    'before_uncertainty': '| 5 | +0.30 | 30 | +2.86 | - | 40.0 | - | - | - | - |',
    'before_reasons': '| 5 | +0.30 | 30 | +2.86 | 0.057 | 40.0 | 2.00 | 50% | - | - |',
}


@pytest.mark.parametrize('cut', list(CUTS))
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_of_the_old_definitions_reads(tmp_path: Path, storage: str, cut: str) -> None:
    bag = tmp_path / 'old'
    _old_bag(bag, storage, cut)
    st = bagio.read_streams(
        bag,
        {
            '/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement',
            '/phrii/pressure_map': 'phrii_msgs/msg/PressureMap',
        },
    )
    disp = st['/phrii/relative_displacement'].msgs
    assert len(disp) == 30 and disp[0].rotation[0].z == 0.05
    # decoded as recorded
    assert not hasattr(disp[0], 'untrusted_because')
    assert hasattr(disp[0], 'rotation_std') == (cut == 'before_reasons')
    assert st['/phrii/pressure_map'].msgs[-1].peak_pressure == 40e3
    # and the summary tool reads it
    text = sim_cli.summary(bag, tmp_path / 'summary')
    assert ROWS[cut] in text, text


def test_the_summary_says_why_bands_were_not_trusted(tmp_path: Path) -> None:
    bag = tmp_path / 'now'
    _old_bag(bag, 'mcap', None)  # the current definitions: every second band skewed
    text = sim_cli.summary(bag, tmp_path / 'summary')
    row = '| 5 | +0.30 | 30 | +2.86 | 0.057 | 40.0 | 2.00 | 50% | - | '
    assert row + 'skewed:prior:subcutaneous_modulus 50% |' in text, text


def test_estimates_compare_with_a_golden_of_an_older_definition(tmp_path: Path) -> None:
    """A replay's output (the current definitions) against a golden recorded before the
    reasons existed: the fields both have are compared, and a difference in one is found."""
    _old_bag(tmp_path / 'golden', 'mcap', 'before_reasons')
    _old_bag(tmp_path / 'same', 'mcap', None)
    _old_bag(tmp_path / 'moved', 'mcap', None, rot=0.051)
    assert compare_bags(tmp_path / 'same', tmp_path / 'golden') == ''
    diff = compare_bags(tmp_path / 'moved', tmp_path / 'golden')
    assert diff.startswith('/phrii/relative_displacement[0].rotation[0].z: 0.051'), diff
