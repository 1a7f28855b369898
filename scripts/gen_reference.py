"""Write docs/reference.md from the nodes' own declarations.

Each node is built in this process as ``ros2 run`` would build it (real rclpy, DDS on
loopback, a domain of this run's own), and asked what it declared: its parameters
(type, default, description, range, read-only) and its publishers and subscriptions
(topic, type, QoS). The message fields come from the ``.msg`` files. Only what the
code cannot say, what each topic carries and how often, is written here (``NOTES``);
a topic without a note, or a note without a topic, is an error.

    .venv/bin/python scripts/gen_reference.py          # write docs/reference.md
    .venv/bin/python scripts/gen_reference.py --check  # exit 1 with a diff if it differs
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'docs' / 'reference.md'
MSG_DIR = REPO / 'src' / 'phrii_msgs' / 'msg'
# interfaces every rclpy node has: not the node's own
HIDDEN_TOPICS = {'/parameter_events', '/rosout'}

#: (node, topic) -> (content, rate): what the declarations cannot say
NOTES: dict[tuple[str, str], tuple[str, str]] = {
    ('sim_node', '/maestro/mcp_torque'): (
        '`effort` [N m] of joint `mcp_joint`; other joints ignored',
        'the controller rate (1 kHz on Maestro)',
    ),
    ('sim_node', '/maestro/strap_tension'): (
        'tension [N] per strap name of the model',
        'the sensor rate (100 Hz on Maestro)',
    ),
    ('sim_node', '/phrii/relative_displacement'): (
        'per attachment: translation [m], rotation vector [rad] in its bone frame, '
        'their standard deviations; `valid`, `reason`; the inputs used',
        'one per torque input',
    ),
    ('sim_node', '/phrii/pressure_map'): (
        'per site: position [m], pressure [Pa], normal and tangential force [N], contact '
        'state, standard deviations; `peak_pressure`',
        'one per torque input, while subscribed',
    ),
    ('sim_node', '/phrii/attachment_pose'): (
        'pose of `attachment` in its bone frame (also `/tf` where `tf2_ros` exists)',
        'one per valid estimate, while subscribed',
    ),
    ('sim_node', '/phrii/pressure_markers'): (
        'a cylinder per site, height and colour by pressure (red at `pressure_color_max`); '
        'namespace `phrii_pressure_2sd`: translucent, to mean + 2 sd',
        'at most one per `marker_period`, while subscribed',
    ),
    ('sim_node', '/diagnostics'): (
        'input rates, stamp ages, solve times, skipped inputs, invalid outputs, the last problem',
        'every `diagnostics_period`, and one at once per bad input',
    ),
    ('sim_node', '/phrii/input_ack'): (
        'each strap tension taken: its stamp; `frame_id` empty, or why it was rejected',
        'one per tension input',
    ),
    ('sim_node', '/phrii/clock_ack'): (
        'the node clock after a `/clock` message; `frame_id`: `max_stamp_lead` [s]',
        'one per `/clock` message',
    ),
    ('sim_node', '/clock'): (
        'sim time, published by `phrii-replay`',
        'one per replayed stamp',
    ),
    ('indentation_node', '/phantom/pose'): (
        'probe tip position in the Phantom base frame [m]',
        'the device rate (1 kHz in the bundled bags)',
    ),
    ('indentation_node', '/nano17/wrench'): (
        'force on the probe [N]',
        'the sensor rate (500 Hz in the bundled bags)',
    ),
    ('indentation_node', '/stiffness_map'): (
        'the dorsum stiffness map of the last session (transient local: late subscribers get it)',
        'one per session',
    ),
    ('indentation_node', '/diagnostics'): (
        'the last session: points, rejected cycles, output file, or the error',
        '1 Hz, and one at once per session',
    ),
}


@dataclass(frozen=True)
class Param:
    name: str
    type: str
    default: Any
    unit: str
    range: str
    runtime: str
    description: str


@dataclass(frozen=True)
class Topic:
    direction: str  # 'in' or 'out'
    name: str
    type: str
    qos: str
    condition: str  # '' or the parameter setting that creates it


@dataclass(frozen=True)
class NodeInterfaces:
    name: str
    executable: str  # PKG/EXE
    params: tuple[Param, ...]
    topics: tuple[Topic, ...]


def _ros_env() -> None:
    """DDS on loopback, on a domain of this run's own (unless the caller chose one)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))


def _type_name(cls: type) -> str:
    pkg = cls.__module__.split('.')[0]
    return f'{pkg}/msg/{cls.__name__}'


def _qos(q: Any) -> str:
    rel = q.reliability.name.lower().replace('_', ' ')
    dur = q.durability.name.lower().replace('_', ' ')
    return f'{rel}, {dur}, depth {q.depth}'


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return f'{v:g}'
    if isinstance(v, str):
        return f"`'{v}'`" if v else "`''`"
    if isinstance(v, list | tuple):
        return '`[' + ', '.join(_fmt(x).strip('`') for x in v) + ']`'
    return str(v)


def _unit(kind: str, description: str) -> str:
    """The unit a numeric parameter's description names in brackets."""
    if kind not in ('double', 'integer', 'double_array', 'integer_array'):
        return ''
    m = re.search(r'\[([^\]\d][^\]]*)\]', description)
    return m.group(1) if m else ''


def _introspect(
    build: Callable[[], Any], args: list[str], base: tuple[set[str], int]
) -> tuple[list[Param], list[Topic]]:
    import rclpy
    from rclpy.parameter import Parameter

    rclpy.init(args=['--ros-args', *args] if args else None)
    try:
        node = build()
        try:
            own_callback = len(node._on_set_parameters_callbacks) > base[1]
            params = []
            for name in node._parameters:
                if name in base[0]:
                    continue
                d = node.describe_parameter(name)
                prm = node.get_parameter(name)
                kind = Parameter.Type(prm.type_).name.lower()
                rng = ''
                for r in (*d.floating_point_range, *d.integer_range):
                    rng = f'[{_fmt(r.from_value)}, {_fmt(r.to_value)}]'
                if d.read_only:
                    runtime = 'read-only'
                elif own_callback:
                    runtime = 'applied when set'
                else:
                    runtime = 'read at start (a later set is not applied)'
                value = list(prm.value) if isinstance(prm.value, list | tuple) else prm.value
                params.append(
                    Param(
                        name,
                        kind,
                        value,
                        _unit(kind, d.description),
                        rng,
                        runtime,
                        d.description,
                    )
                )
            topics = [
                Topic('out', p.topic_name, _type_name(p.msg_type), _qos(p.qos_profile), '')
                for p in node.publishers
                if p.topic_name not in HIDDEN_TOPICS
            ] + [
                Topic('in', s.topic_name, _type_name(s.msg_type), _qos(s.qos_profile), '')
                for s in node.subscriptions
                if s.topic_name not in HIDDEN_TOPICS
            ]
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return params, topics


def _base() -> tuple[set[str], int]:
    """What rclpy itself declares on every node: parameters, set-parameter callbacks."""
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    try:
        node: Any = Node('phrii_reference_probe')
        base = set(node._parameters), len(node._on_set_parameters_callbacks)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return base


def _node(
    name: str,
    executable: str,
    build: Callable[[], Any],
    variants: tuple[tuple[str, ...], ...],
    base: tuple[set[str], int],
) -> NodeInterfaces:
    """One node's interfaces; ``variants``: parameter settings that add topics."""
    params, topics = _introspect(build, [], base)
    seen = {(t.direction, t.name) for t in topics}
    for setting in variants:
        args = [a for s in setting for a in ('-p', s)]
        for t in _introspect(build, args, base)[1]:
            if (t.direction, t.name) not in seen:
                seen.add((t.direction, t.name))
                topics.append(Topic(t.direction, t.name, t.type, t.qos, ', '.join(setting)))
    return NodeInterfaces(name, executable, tuple(params), tuple(topics))


def interfaces() -> list[NodeInterfaces]:
    """Every phrii node's declared parameters and topics, asked of the built nodes."""
    _ros_env()
    from phrii_indentation.indentation_node import IndentationNode
    from phrii_sim_node.live.sim_node import SimNode

    base = _base()
    return [
        _node(
            'sim_node',
            'phrii_sim_node/sim_node',
            SimNode,
            (('ack_inputs:=true',),),
            base,
        ),
        _node(
            'indentation_node',
            'phrii_indentation/indentation_node',
            IndentationNode,
            (),
            base,
        ),
    ]


# ------------------------------------------------------------------ messages


@dataclass(frozen=True)
class MsgLine:
    kind: str  # 'field', 'constant' or 'note'
    type: str
    name: str
    comment: str


def parse_msg(path: Path) -> tuple[str, list[MsgLine]]:
    """A ``.msg`` file as its leading comment and its lines (fields, constants, notes)."""
    intro: list[str] = []
    lines: list[MsgLine] = []
    for raw in path.read_text().splitlines():
        text, _, comment = raw.partition('#')
        text, comment = text.strip(), comment.strip()
        if not text:
            if comment and not lines:
                intro.append(comment)
            elif comment:
                lines.append(MsgLine('note', '', '', comment))
            continue
        kind, name = text.split(maxsplit=1)
        if '=' in name:
            cname, value = (s.strip() for s in name.split('=', 1))
            lines.append(MsgLine('constant', kind, f'{cname} = {value}', comment))
        else:
            lines.append(MsgLine('field', kind, name, comment))
    return ' '.join(intro), lines


def msg_fields(type_name: str) -> dict[str, str]:
    """Field name -> type of a phrii message, from its ``.msg`` file."""
    pkg, _, name = type_name.split('/')
    assert pkg == 'phrii_msgs', type_name
    return {ln.name: ln.type for ln in parse_msg(MSG_DIR / f'{name}.msg')[1] if ln.kind == 'field'}


# ------------------------------------------------------------------ rendering


def _cell(s: str) -> str:
    return s.replace('|', '\\|')


def render(nodes: list[NodeInterfaces]) -> str:
    out = [
        '# Reference: nodes, topics, parameters, messages',
        '',
        "<!-- Generated by scripts/gen_reference.py from the nodes' own declarations;",
        '     do not edit: run `.venv/bin/python scripts/gen_reference.py`. -->',
        '',
        'Each node below was built as `ros2 run` builds it and asked what it declared; topic',
        'names are shown in the root namespace. `sim_node` names its topics relative to its',
        'namespace except `/diagnostics` and `/clock`, so `-r __ns:=/left_hand` moves the',
        'others. QoS: reliability, durability, history depth. Units are SI (REP 103). How to',
        'run the nodes: [the tutorial](tutorial.md).',
        '',
    ]
    missing = []
    used = set()
    for n in nodes:
        out += [f'## `{n.name}` (`ros2 run {n.executable.replace("/", " ")}`)', '']
        out += ['### Topics', '']
        out += [
            '| dir | topic | type | QoS | rate | content |',
            '|---|---|---|---|---|---|',
        ]
        for t in sorted(n.topics, key=lambda t: t.direction):
            note = NOTES.get((n.name, t.name))
            if note is None:
                missing.append(f'{n.name} {t.name}')
                continue
            used.add((n.name, t.name))
            rate = note[1] + (f' (only with `{t.condition}`)' if t.condition else '')
            out.append(
                f'| {t.direction} | `{t.name}` | `{t.type}` | {t.qos} | {_cell(rate)} '
                f'| {_cell(note[0])} |'
            )
        out += ['', '### Parameters', '']
        out += [
            '| name | type | default | unit | range | at run time | description |',
            '|---|---|---|---|---|---|---|',
        ]
        for p in n.params:
            out.append(
                f'| `{p.name}` | {p.type} | {_cell(_fmt(p.default))} | {p.unit} | {p.range} '
                f'| {p.runtime} | {_cell(p.description)} |'
            )
        out.append('')
    stale = [f'{k[0]} {k[1]}' for k in NOTES if k not in used]
    if missing or stale:
        msg = (f'scripts/gen_reference.py NOTES: no note for {missing} ' if missing else '') + (
            f'notes for topics no node declares: {stale}' if stale else ''
        )
        raise SystemExit(msg)
    out += ['## Messages (`phrii_msgs`)', '']
    for path in sorted(MSG_DIR.glob('*.msg')):
        intro, lines = parse_msg(path)
        out += [f'### `phrii_msgs/msg/{path.stem}`', '', intro, '']
        out += ['| field | type | meaning |', '|---|---|---|']
        for ln in lines:
            if ln.kind == 'note':
                out.append(f'| | | *{_cell(ln.comment)}* |')
            else:
                out.append(f'| `{ln.name}` | `{ln.type}` | {_cell(ln.comment)} |')
        out.append('')
    return '\n'.join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--check', action='store_true', help='compare instead of writing')
    args = ap.parse_args(argv)
    text = render(interfaces())
    if args.check:
        old = OUT.read_text() if OUT.exists() else ''
        if old != text:
            diff = difflib.unified_diff(
                old.splitlines(), text.splitlines(), str(OUT), 'from the code', lineterm=''
            )
            print('\n'.join(diff))
            print(
                f'{OUT.relative_to(REPO)} differs from the code: '
                'run .venv/bin/python scripts/gen_reference.py',
                file=sys.stderr,
            )
            return 1
        return 0
    OUT.write_text(text)
    print(f'wrote {OUT.relative_to(REPO)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
