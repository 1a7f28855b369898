"""docs/reference.md is what the nodes declare, and the shipped display configurations
(RViz2, Foxglove) name only topics, types and fields the node publishes.

The nodes are built once per module (real rclpy, DDS on loopback) and asked for their
parameters and topics by ``scripts/gen_reference.py``, the script that writes the file."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
RVIZ = REPO / 'config' / 'rviz' / 'phrii.rviz'
FOXGLOVE = REPO / 'config' / 'foxglove' / 'phrii.json'

# what each display subscribes to
RVIZ_TYPES = {
    'rviz_default_plugins/MarkerArray': 'visualization_msgs/msg/MarkerArray',
    'rviz_default_plugins/Marker': 'visualization_msgs/msg/Marker',
    'rviz_default_plugins/Pose': 'geometry_msgs/msg/PoseStamped',
}
RVIZ_TOPICLESS = {'rviz_default_plugins/Grid', 'rviz_default_plugins/Axes'}
FOXGLOVE_3D_TYPES = {
    'visualization_msgs/msg/MarkerArray',
    'visualization_msgs/msg/Marker',
    'geometry_msgs/msg/PoseStamped',
}


def _load_generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        'gen_reference', REPO / 'scripts' / 'gen_reference.py'
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules['gen_reference'] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope='module')
def gen() -> ModuleType:
    return _load_generator()


@pytest.fixture(scope='module')
def nodes(gen: ModuleType) -> Any:
    return gen.interfaces()


@pytest.fixture(scope='module')
def published(nodes: Any) -> dict[str, Any]:
    """sim_node's output topics by name (its default configuration)."""
    sim = next(n for n in nodes if n.name == 'sim_node')
    return {t.name: t for t in sim.topics if t.direction == 'out' and not t.condition}


def test_reference_is_what_the_nodes_declare(gen: ModuleType, nodes: Any) -> None:
    text = gen.render(nodes)
    assert gen.OUT.read_text() == text, (
        'docs/reference.md differs from the code: run .venv/bin/python scripts/gen_reference.py'
    )


def test_reference_names_every_parameter_and_topic(nodes: Any) -> None:
    """Against the declarations read another way: sim_node's PARAMS and RUNTIME, the
    indentation node's Param tuples."""
    from phrii_indentation.indentation_node import NODE_PARAMS
    from phrii_indentation.params import PARAMS as ANALYSIS
    from phrii_sim_node.live.sim_node import PARAMS, RUNTIME

    sim, ind = (next(n for n in nodes if n.name == k) for k in ('sim_node', 'indentation_node'))
    assert [p.name for p in sim.params] == list(PARAMS)
    for p in sim.params:
        assert p.default == PARAMS[p.name][0]
        assert (p.runtime == 'read-only') == (p.name not in RUNTIME), p.name
    assert [p.name for p in ind.params] == [p.name for p in (*ANALYSIS, *NODE_PARAMS)]
    units = {p.name: p.unit for p in (*ANALYSIS, *NODE_PARAMS)}
    for p in ind.params:
        if p.type in ('double', 'integer'):
            assert p.unit == units[p.name], p.name
    topics = {t.name for t in sim.topics}
    assert {'/maestro/mcp_torque', '/phrii/relative_displacement', '/diagnostics'} <= topics


MSGS = ['PressureMap', 'RelativeDisplacement', 'StiffnessMap', 'StrapTension']


@pytest.mark.parametrize('msg', MSGS)
def test_message_fields_parsed_as_rosidl_builds_them(gen: ModuleType, msg: str) -> None:
    import phrii_msgs.msg

    cls = getattr(phrii_msgs.msg, msg)
    assert list(gen.msg_fields(f'phrii_msgs/msg/{msg}')) == list(cls.get_fields_and_field_types())


def _msg_class(type_name: str) -> Any:
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _resolve(type_name: str, fields: str) -> str:
    """The type a message path's fields (``rotation[0].z``) reach; AssertionError naming
    the first field the message does not have."""
    cls = _msg_class(type_name)
    kind = type_name
    for part in fields.split('.'):
        m = re.fullmatch(r'(\w+)(\[\d*\])?', part)
        assert m, f'{type_name}: bad path element {part!r}'
        table = cls.get_fields_and_field_types()
        assert m.group(1) in table, f'{type_name} has no field {m.group(1)!r} ({list(table)})'
        kind = table[m.group(1)]
        seq = re.fullmatch(r'sequence<(.+?)(, \d+)?>', kind)
        if m.group(2):
            assert seq or kind.endswith(']'), f'{type_name}.{m.group(1)} is not an array'
            kind = seq.group(1) if seq else kind.split('[')[0]
        if '/' in kind:
            pkg, name = kind.split('/')
            cls = _msg_class(f'{pkg}/msg/{name}')
            type_name = f'{pkg}/msg/{name}'
    return kind


def _check_subscription(display: str, qos: dict[str, str], pub_qos: str) -> None:
    """A subscriber stricter than the publisher receives nothing."""
    if qos.get('Reliability Policy') == 'Reliable':
        assert pub_qos.startswith('reliable'), f'{display}: reliable display, {pub_qos} topic'
    if qos.get('Durability Policy') == 'Transient Local':
        assert 'transient local' in pub_qos, f'{display}: transient local display, {pub_qos} topic'


def rviz_problems(text: str, published: dict[str, Any], frame: str) -> list[str]:
    cfg = yaml.safe_load(text)
    vm = cfg['Visualization Manager']
    problems = []
    fixed = vm['Global Options']['Fixed Frame']
    if fixed != frame:
        problems.append(f'fixed frame {fixed!r}, node frame {frame!r}')
    seen = 0
    for d in vm['Displays']:
        cls = d['Class']
        if cls in RVIZ_TOPICLESS:
            continue
        if cls not in RVIZ_TYPES:
            problems.append(f'{d["Name"]}: display class {cls} not checked here')
            continue
        topic = d['Topic']['Value']
        t = published.get(topic)
        if t is None:
            problems.append(f'{d["Name"]}: {topic} is not a sim_node topic ({sorted(published)})')
        elif t.type != RVIZ_TYPES[cls]:
            problems.append(f'{d["Name"]}: {cls} wants {RVIZ_TYPES[cls]}, {topic} is {t.type}')
        else:
            try:
                _check_subscription(d['Name'], d['Topic'], t.qos)
            except AssertionError as err:
                problems.append(str(err))
            seen += 1
        if cls.endswith('MarkerArray'):
            problems += [
                f'{d["Name"]}: namespace {ns} not published'
                for ns in d.get('Namespaces', {})
                if ns not in ('phrii_pressure', 'phrii_pressure_2sd')
            ]
    if not seen:
        problems.append('no display shows a sim_node topic')
    return problems


def foxglove_problems(text: str, published: dict[str, Any]) -> list[str]:
    layout = json.loads(text)
    problems = []
    paths: list[str] = []
    for pid, cfg in layout['configById'].items():
        kind = pid.split('!')[0]
        if kind == '3D':
            for topic in cfg['topics']:
                t = published.get(topic)
                if t is None:
                    problems.append(f'{pid}: {topic} is not a sim_node topic')
                elif t.type not in FOXGLOVE_3D_TYPES:
                    problems.append(f'{pid}: {topic} ({t.type}) is not drawn by the 3D panel')
            if cfg.get('followTf') is not None:
                paths.append('')  # checked below with the frame
        elif kind == 'Plot':
            paths += [p['value'] for p in cfg['paths']]
            if cfg.get('xAxisVal') == 'custom':
                paths.append(cfg['xAxisPath']['value'])
        elif kind == 'DiagnosticSummary':
            t = published.get(cfg['topicToRender'])
            if t is None or t.type != 'diagnostic_msgs/msg/DiagnosticArray':
                problems.append(f"{pid}: {cfg['topicToRender']} is not the node's diagnostics")
        else:
            problems.append(f'{pid}: panel type {kind} not checked here')
    for path in filter(None, paths):
        topic, _, fields = path.partition('.')
        t = published.get(topic)
        if t is None:
            problems.append(f'{path}: {topic} is not a sim_node topic')
            continue
        try:
            kind = _resolve(t.type, fields)
        except AssertionError as err:
            problems.append(f'{path}: {err}')
            continue
        if kind not in ('double', 'float', 'int32', 'uint32', 'uint8', 'boolean'):
            problems.append(f'{path}: plots a {kind}, not a number')
    return problems


def _frame(nodes: Any) -> str:
    sim = next(n for n in nodes if n.name == 'sim_node')
    return str(next(p.default for p in sim.params if p.name == 'frame_id'))


def test_rviz_config_shows_what_the_node_publishes(nodes: Any, published: dict[str, Any]) -> None:
    assert rviz_problems(RVIZ.read_text(), published, _frame(nodes)) == []


def test_foxglove_layout_shows_what_the_node_publishes(published: dict[str, Any]) -> None:
    layout = json.loads(FOXGLOVE.read_text())
    assert layout['configById']['3D!phrii']['followTf'] == 'metacarpal'
    assert foxglove_problems(FOXGLOVE.read_text(), published) == []


def test_a_drifted_display_is_named(nodes: Any, published: dict[str, Any]) -> None:
    """The checks find a renamed topic, a wrong type, a field the message lacks."""
    rviz = RVIZ.read_text()
    frame = _frame(nodes)
    renamed = rviz.replace('/phrii/attachment_pose', '/phrii/pose')
    assert any('is not a sim_node topic' in p for p in rviz_problems(renamed, published, frame))
    swapped = rviz.replace('Value: /phrii/attachment_pose', 'Value: /phrii/pressure_map')
    bad = rviz_problems(swapped, published, frame)
    assert any('wants geometry_msgs/msg/PoseStamped' in p for p in bad), bad
    assert rviz_problems(rviz, published, 'world')
    fox = FOXGLOVE.read_text()
    bad = foxglove_problems(fox.replace('.peak_pressure_std', '.peak_std'), published)
    assert any("has no field 'peak_std'" in p for p in bad), bad
    bad = foxglove_problems(fox.replace('rotation[0].z', 'rotation[0]'), published)
    assert any('not a number' in p for p in bad), bad


def test_readme_topic_table_is_what_sim_node_publishes_and_takes(nodes: Any) -> None:
    sim = next(n for n in nodes if n.name == 'sim_node')
    declared = {(t.direction, t.name, t.type) for t in sim.topics if not t.condition}
    text = (REPO / 'README.md').read_text()
    rows = re.findall(r'^\| (in|out) \| `(/[\w/]+)` \| `([\w/]+)` \|', text, flags=re.M)
    assert set(rows) == declared, 'README.md topic table differs from sim_node'
