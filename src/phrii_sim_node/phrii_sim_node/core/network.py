"""Model networks as data (paper §2.1.3, Fig. 5): validating a parsed YAML network
(:func:`parse_network`; files are read by :func:`phrii_sim_node.io.config.load_network`).

A network has point masses (nodes), bones (the human reference ground, fixed or
moving with a joint angle), PHRII units at contact sites (layered tissue and
padding in series, normal and tangential), rigid attachment links (sets of
nodes held rigid by Udwadia-Kalaba constraints), straps (tension-only
viscoelastic links with pretension), bushings (linkage compliance), loads
(moments and forces driven by named inputs) and model effects (named options).
Everything is validated here, once, into frozen dataclasses; the messages name
the offending entry.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

from .errors import ConfigError

EFFECTS: dict[str, dict[str, tuple[float, float, float]]] = {
    # name: {parameter: (default, lower bound, upper bound)}  (SI units)
    'tissue_strain_stiffening': {'onset_strain': (0.25, 0.05, 0.6), 'ratio': (3.0, 1.0, 20.0)},
    'co_contraction_thickening': {'gain_m_per_nm': (0.002, 0.0, 0.01)},
    'series_compliance': {'stiffness_n_per_m': (3000.0, 200.0, 1.0e5)},
    'interface_slip': {'mu': (0.3, 0.02, 2.0)},
    'viscoelastic_relaxation': {'stiffness_ratio': (1.0, 0.0, 10.0), 'tau_s': (0.5, 0.01, 20.0)},
    'strap_elasticity': {'stiffness_n_per_m': (2000.0, 50.0, 1.0e6)},
}


@dataclass(frozen=True)
class Material:
    name: str
    strain: tuple[float, ...]  # breakpoints [1]
    modulus_pa: tuple[float, ...]  # modulus on each segment [Pa]
    viscosity_pa_s: float  # [Pa s]
    tissue: bool  # human tissue (True) or device material (False)
    source: str


@dataclass(frozen=True)
class Layer:
    material: str
    thickness_m: float


@dataclass(frozen=True)
class TangentialLayer:
    material: str
    thickness_m: float  # cross-section thickness carrying the stretch or shear [m]
    length_m: float  # length over which the strain develops [m]
    mode: str  # 'stretch' (force = E * width * thickness * u / length) or 'shear' (G A u / h)


@dataclass(frozen=True)
class Bone:
    name: str
    parent: str | None
    joint_origin_m: tuple[float, ...]  # in the parent frame
    axis: tuple[float, float, float]
    angle_input: str | None
    angle_rad: float  # default angle (also the reference configuration's)


@dataclass(frozen=True)
class Node:
    name: str
    position_m: tuple[float, ...]
    mass_kg: float


@dataclass(frozen=True)
class Site:
    name: str
    node: str
    bone: str
    normal: tuple[float, ...]  # unit, from bone towards the node, in the world at reference
    contact_length_m: float
    width_m: float
    normal_layers: tuple[Layer, ...]
    tangential_layers: tuple[TangentialLayer, ...]
    friction_mu: float | None  # None: no slip (tangential force unbounded)
    thickens: bool  # part of the hand that thickens under co-contraction


@dataclass(frozen=True)
class Attachment:
    name: str
    nodes: tuple[str, ...]
    bone: str


@dataclass(frozen=True)
class Strap:
    name: str
    segments: tuple[tuple[str, str], ...]
    stiffness_n_per_m: float
    damping_n_s_per_m: float
    pretension_n: float


@dataclass(frozen=True)
class Bushing:
    name: str
    nodes: tuple[str, str]
    stiffness_n_per_m: float
    damping_n_s_per_m: float


@dataclass(frozen=True)
class MomentLoad:
    name: str
    input: str
    axis: tuple[float, float, float]
    attachments: tuple[tuple[str, float], ...]  # (attachment, sign)
    limit: float  # |input| limit [N m]


@dataclass(frozen=True)
class ForceLoad:
    name: str
    input: str
    node: str
    direction: tuple[float, ...]  # unit, in the frame of ``bone`` [1]
    bone: str
    limit: float  # |input| limit (in the input's unit)
    gain: float = 1.0  # force per unit of input: 1 for an input in N; N/(N m) for a torque


@dataclass(frozen=True)
class Effect:
    name: str
    enabled: bool
    params: dict[str, float]
    ci95: dict[str, tuple[float, float]] = field(default_factory=dict)


def additive(path: str) -> bool:
    """Whether a parameter path adds (a placement in m, 0 = as written) rather than scales."""
    return path.endswith('.shift_m')


@dataclass(frozen=True)
class Prior:
    """Uncertain baseline parameter: a path into the network, its range, and why."""

    name: str
    path: str  # e.g. 'materials.subcutaneous_compression.modulus_scale'
    nominal: float
    lower: float
    upper: float
    source: str

    @property
    def additive(self) -> bool:
        return additive(self.path)

    def as_dict(self) -> dict[str, Any]:
        """The config's form (an entry of ``priors:``, without its name)."""
        return {
            'path': self.path,
            'nominal': self.nominal,
            'lower': self.lower,
            'upper': self.upper,
            'source': self.source,
        }

    def span(self, factor: float) -> tuple[float, float]:
        """The range stretched by ``factor`` about the nominal, in the coordinate it is
        read in: linear for a placement, log for a scale."""
        if self.additive:
            nom = self.nominal
            return nom + factor * (self.lower - nom), nom + factor * (self.upper - nom)
        ln = math.log(self.nominal)
        return ln + factor * (math.log(self.lower) - ln), ln + factor * (math.log(self.upper) - ln)


@dataclass(frozen=True)
class Network:
    name: str
    dimension: int
    smoothing_m: float
    nodes: tuple[Node, ...]
    bones: tuple[Bone, ...]
    materials: dict[str, Material]
    sites: tuple[Site, ...]
    attachments: tuple[Attachment, ...]
    straps: tuple[Strap, ...]
    bushings: tuple[Bushing, ...]
    moments: tuple[MomentLoad, ...]
    forces: tuple[ForceLoad, ...]
    effects: dict[str, Effect]
    priors: tuple[Prior, ...]
    slip_viscosity_n_s_per_m: float
    description: str = ''

    def with_effect(self, name: str, *, enabled: bool = True, **params: float) -> Network:
        """Copy with effect ``name`` switched and its parameters set (validated)."""
        effects = dict(self.effects)
        effects[name] = _effect(name, {'enabled': enabled, **params}, f'effects.{name}')
        return replace(self, effects=effects)

    def effect_on(self, name: str) -> Effect | None:
        e = self.effects.get(name)
        return e if e is not None and e.enabled else None


# ---------------------------------------------------------------- parsing helpers


def _need(d: dict[str, Any], key: str, where: str) -> Any:
    if key not in d:
        msg = f'{where}: missing "{key}"'
        raise ConfigError(msg)
    return d[key]


def _num(
    v: Any, where: str, lo: float = -math.inf, hi: float = math.inf, open_lo: bool = False
) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        msg = f'{where}: expected a finite number, got {v!r}'
        raise ConfigError(msg)
    x = float(v)
    if x < lo or x > hi or (open_lo and x == lo):
        rng = f'({lo}, {hi}]' if open_lo else f'[{lo}, {hi}]'
        msg = f'{where}: {x} is outside {rng}'
        raise ConfigError(msg)
    return x


def _vec(v: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        msg = f'{where}: expected a list of {n} numbers, got {v!r}'
        raise ConfigError(msg)
    return tuple(_num(x, f'{where}[{i}]') for i, x in enumerate(v))


def _mapping(v: Any, where: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        msg = f'{where}: expected a mapping, got {type(v).__name__}'
        raise ConfigError(msg)
    return v


def _check_keys(d: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = set(d) - allowed
    if unknown:
        msg = f'{where}: unknown key(s) {sorted(unknown)} (allowed: {sorted(allowed)})'
        raise ConfigError(msg)


def _effect(name: str, d: Any, where: str) -> Effect:
    if name not in EFFECTS:
        msg = f'{where}: unknown effect "{name}" (catalogue: {sorted(EFFECTS)})'
        raise ConfigError(msg)
    d = _mapping(d, where)
    spec = EFFECTS[name]
    _check_keys(d, {'enabled', 'ci95', 'source', *spec}, where)
    params = {}
    for p, (default, lo, hi) in spec.items():
        params[p] = _num(d.get(p, default), f'{where}.{p}', lo, hi)
    ci = {}
    for p, pair in _mapping(d.get('ci95', {}), f'{where}.ci95').items():
        lo_hi = _vec(pair, 2, f'{where}.ci95.{p}')
        ci[p] = (lo_hi[0], lo_hi[1])
    return Effect(name, bool(d.get('enabled', False)), params, ci)


# ---------------------------------------------------------------- the parser


def parse_network(doc: Any) -> Network:
    doc = _mapping(doc, 'top level')
    _check_keys(
        doc,
        {
            'name',
            'description',
            'dimension',
            'smoothing_m',
            'sources',
            'materials',
            'bones',
            'nodes',
            'sites',
            'attachments',
            'straps',
            'bushings',
            'loads',
            'effects',
            'priors',
            'slip_viscosity_n_s_per_m',
        },
        'top level',
    )
    dim = int(_num(doc.get('dimension', 2), 'dimension', 2, 3))
    if dim not in (2, 3):
        msg = f'dimension: must be 2 or 3, got {dim}'
        raise ConfigError(msg)

    materials: dict[str, Material] = {}
    for name, m in _mapping(_need(doc, 'materials', 'top level'), 'materials').items():
        w = f'materials.{name}'
        m = _mapping(m, w)
        _check_keys(m, {'strain', 'modulus_pa', 'viscosity_pa_s', 'tissue', 'source'}, w)
        strain = tuple(
            _num(x, f'{w}.strain[{i}]', 0.0) for i, x in enumerate(_need(m, 'strain', w))
        )
        mod = tuple(
            _num(x, f'{w}.modulus_pa[{i}]', 0.0, open_lo=True)
            for i, x in enumerate(_need(m, 'modulus_pa', w))
        )
        if len(strain) != len(mod) or not strain or strain[0] != 0.0:
            msg = f'{w}: strain and modulus_pa need equal lengths and strain[0] = 0'
            raise ConfigError(msg)
        if any(b <= a for a, b in itertools.pairwise(strain)):
            msg = f'{w}.strain must ascend'
            raise ConfigError(msg)
        materials[name] = Material(
            name,
            strain,
            mod,
            _num(m.get('viscosity_pa_s', 0.0), f'{w}.viscosity_pa_s', 0.0),
            bool(m.get('tissue', False)),
            str(m.get('source', '')),
        )

    bones: list[Bone] = []
    for name, b in _mapping(_need(doc, 'bones', 'top level'), 'bones').items():
        w = f'bones.{name}'
        b = _mapping(b or {}, w)
        _check_keys(
            b, {'parent', 'joint_origin_m', 'axis', 'angle_input', 'angle_rad', 'source'}, w
        )
        parent = b.get('parent')
        if parent is not None and parent not in {x.name for x in bones}:
            msg = f'{w}.parent: unknown bone "{parent}" (list parents first)'
            raise ConfigError(msg)
        bones.append(
            Bone(
                name,
                parent,
                _vec(b.get('joint_origin_m', [0.0] * dim), dim, f'{w}.joint_origin_m'),
                tuple(_vec(b.get('axis', [0.0, 0.0, 1.0]), 3, f'{w}.axis')),  # type: ignore[arg-type]
                b.get('angle_input'),
                _num(b.get('angle_rad', 0.0), f'{w}.angle_rad', -math.pi, math.pi),
            )
        )
    if not bones or bones[0].parent is not None:
        msg = 'bones: the first bone must be the fixed ground (no parent)'
        raise ConfigError(msg)
    bone_names = {b.name for b in bones}

    nodes: list[Node] = []
    for name, n in _mapping(_need(doc, 'nodes', 'top level'), 'nodes').items():
        w = f'nodes.{name}'
        n = _mapping(n, w)
        _check_keys(n, {'position_m', 'mass_kg', 'note'}, w)
        nodes.append(
            Node(
                name,
                _vec(_need(n, 'position_m', w), dim, f'{w}.position_m'),
                _num(_need(n, 'mass_kg', w), f'{w}.mass_kg', 0.0, open_lo=True),
            )
        )
    node_names = {n.name for n in nodes}
    if not nodes:
        msg = 'nodes: the network has no free node'
        raise ConfigError(msg)

    def node_ref(v: Any, where: str) -> str:
        if v not in node_names:
            msg = f'{where}: unknown node "{v}"'
            raise ConfigError(msg)
        return str(v)

    def bone_ref(v: Any, where: str) -> str:
        if v not in bone_names:
            msg = f'{where}: unknown bone "{v}"'
            raise ConfigError(msg)
        return str(v)

    def material_ref(v: Any, where: str) -> str:
        if v not in materials:
            msg = f'{where}: unknown material "{v}"'
            raise ConfigError(msg)
        return str(v)

    sites: list[Site] = []
    for name, s in _mapping(doc.get('sites', {}), 'sites').items():
        w = f'sites.{name}'
        s = _mapping(s, w)
        _check_keys(
            s,
            {
                'node',
                'bone',
                'normal',
                'contact_length_m',
                'width_m',
                'normal_layers',
                'tangential_layers',
                'friction_mu',
                'thickens',
                'note',
            },
            w,
        )
        normal = _vec(_need(s, 'normal', w), dim, f'{w}.normal')
        norm = math.sqrt(sum(x * x for x in normal))
        if norm < 1e-12:
            msg = f'{w}.normal: zero vector'
            raise ConfigError(msg)
        layers = []
        for i, lay in enumerate(_need(s, 'normal_layers', w)):
            lw = f'{w}.normal_layers[{i}]'
            lay = _mapping(lay, lw)
            _check_keys(lay, {'material', 'thickness_m'}, lw)
            layers.append(
                Layer(
                    material_ref(_need(lay, 'material', lw), lw),
                    _num(_need(lay, 'thickness_m', lw), f'{lw}.thickness_m', 0.0, open_lo=True),
                )
            )
        if not layers:
            msg = f'{w}.normal_layers: empty'
            raise ConfigError(msg)
        tlayers = []
        for i, lay in enumerate(_need(s, 'tangential_layers', w)):
            lw = f'{w}.tangential_layers[{i}]'
            lay = _mapping(lay, lw)
            _check_keys(lay, {'material', 'thickness_m', 'length_m', 'mode'}, lw)
            mode = str(lay.get('mode', 'shear'))
            if mode not in ('stretch', 'shear'):
                msg = f'{lw}.mode: "stretch" or "shear", got "{mode}"'
                raise ConfigError(msg)
            tlayers.append(
                TangentialLayer(
                    material_ref(_need(lay, 'material', lw), lw),
                    _num(_need(lay, 'thickness_m', lw), f'{lw}.thickness_m', 0.0, open_lo=True),
                    _num(
                        lay.get('length_m', s.get('contact_length_m', 0.01)),
                        f'{lw}.length_m',
                        0.0,
                        open_lo=True,
                    ),
                    mode,
                )
            )
        if not tlayers:
            msg = f'{w}.tangential_layers: empty'
            raise ConfigError(msg)
        mu = s.get('friction_mu')
        sites.append(
            Site(
                name,
                node_ref(_need(s, 'node', w), f'{w}.node'),
                bone_ref(_need(s, 'bone', w), f'{w}.bone'),
                tuple(x / norm for x in normal),
                _num(_need(s, 'contact_length_m', w), f'{w}.contact_length_m', 0.0, open_lo=True),
                _num(_need(s, 'width_m', w), f'{w}.width_m', 0.0, open_lo=True),
                tuple(layers),
                tuple(tlayers),
                None if mu is None else _num(mu, f'{w}.friction_mu', 0.0, open_lo=True),
                bool(s.get('thickens', False)),
            )
        )
    if len({s.node for s in sites}) != len(sites):
        msg = 'sites: two sites on one node'
        raise ConfigError(msg)

    attachments: list[Attachment] = []
    for name, a in _mapping(doc.get('attachments', {}), 'attachments').items():
        w = f'attachments.{name}'
        a = _mapping(a, w)
        _check_keys(a, {'nodes', 'bone', 'note'}, w)
        ns = tuple(node_ref(x, f'{w}.nodes') for x in _need(a, 'nodes', w))
        if len(ns) < 2 or len(set(ns)) != len(ns):
            msg = f'{w}.nodes: needs two or more distinct nodes'
            raise ConfigError(msg)
        attachments.append(Attachment(name, ns, bone_ref(_need(a, 'bone', w), f'{w}.bone')))
    used: dict[str, str] = {}
    for a in attachments:
        for n in a.nodes:
            if n in used:
                msg = f'attachments.{a.name}: node "{n}" already belongs to attachment "{used[n]}"'
                raise ConfigError(msg)
            used[n] = a.name

    straps: list[Strap] = []
    for name, st in _mapping(doc.get('straps', {}), 'straps').items():
        w = f'straps.{name}'
        st = _mapping(st, w)
        _check_keys(
            st, {'segments', 'stiffness_n_per_m', 'damping_n_s_per_m', 'pretension_n', 'source'}, w
        )
        segs = []
        for i, seg in enumerate(_need(st, 'segments', w)):
            if not isinstance(seg, list) or len(seg) != 2:
                msg = f'{w}.segments[{i}]: expected [node, node]'
                raise ConfigError(msg)
            a_, b_ = (node_ref(x, f'{w}.segments[{i}]') for x in seg)
            if a_ == b_:
                msg = f'{w}.segments[{i}]: both ends on node "{a_}"'
                raise ConfigError(msg)
            segs.append((a_, b_))
        straps.append(
            Strap(
                name,
                tuple(segs),
                _num(
                    _need(st, 'stiffness_n_per_m', w), f'{w}.stiffness_n_per_m', 0.0, open_lo=True
                ),
                _num(st.get('damping_n_s_per_m', 0.0), f'{w}.damping_n_s_per_m', 0.0),
                _num(st.get('pretension_n', 0.0), f'{w}.pretension_n', 0.0),
            )
        )

    bushings: list[Bushing] = []
    for name, bu in _mapping(doc.get('bushings', {}), 'bushings').items():
        w = f'bushings.{name}'
        bu = _mapping(bu, w)
        _check_keys(bu, {'nodes', 'stiffness_n_per_m', 'damping_n_s_per_m', 'source'}, w)
        pair = _need(bu, 'nodes', w)
        if not isinstance(pair, list) or len(pair) != 2:
            msg = f'{w}.nodes: expected [node, node]'
            raise ConfigError(msg)
        bushings.append(
            Bushing(
                name,
                (node_ref(pair[0], f'{w}.nodes'), node_ref(pair[1], f'{w}.nodes')),
                _num(
                    _need(bu, 'stiffness_n_per_m', w), f'{w}.stiffness_n_per_m', 0.0, open_lo=True
                ),
                _num(bu.get('damping_n_s_per_m', 0.0), f'{w}.damping_n_s_per_m', 0.0),
            )
        )

    att_names = {a.name for a in attachments}
    moments: list[MomentLoad] = []
    forces: list[ForceLoad] = []
    gained: set[str] = set()  # force loads with a stated gain
    for name, ld in _mapping(doc.get('loads', {}), 'loads').items():
        w = f'loads.{name}'
        ld = _mapping(ld, w)
        kind = ld.get('type')
        if kind == 'force':
            _check_keys(
                ld, {'type', 'input', 'node', 'direction', 'bone', 'limit', 'gain', 'note'}, w
            )
            direction = _vec(_need(ld, 'direction', w), dim, f'{w}.direction')
            dn = math.sqrt(sum(x * x for x in direction))
            if dn < 1e-12:
                msg = f'{w}.direction: zero vector'
                raise ConfigError(msg)
            forces.append(
                ForceLoad(
                    name,
                    str(ld.get('input', name)),
                    node_ref(_need(ld, 'node', w), f'{w}.node'),
                    tuple(x / dn for x in direction),
                    bone_ref(ld.get('bone', bones[0].name), f'{w}.bone'),
                    _num(ld.get('limit', 1e3), f'{w}.limit', 0.0, open_lo=True),
                    _num(ld.get('gain', 1.0), f'{w}.gain'),
                )
            )
            if 'gain' in ld:
                gained.add(name)
                if forces[-1].gain == 0.0:
                    msg = f'{w}.gain: zero (the load would never act)'
                    raise ConfigError(msg)
            continue
        if kind != 'moment':
            msg = f'{w}.type: "moment" or "force", got {kind!r}'
            raise ConfigError(msg)
        _check_keys(ld, {'type', 'input', 'axis', 'attachments', 'limit', 'note'}, w)
        pairs = []
        for i, pr in enumerate(_need(ld, 'attachments', w)):
            pw = f'{w}.attachments[{i}]'
            pr = _mapping(pr, pw)
            if pr.get('attachment') not in att_names:
                msg = f'{pw}: unknown attachment "{pr.get("attachment")}"'
                raise ConfigError(msg)
            pairs.append(
                (str(pr['attachment']), _num(pr.get('sign', 1.0), f'{pw}.sign', -1.0, 1.0))
            )
        moments.append(
            MomentLoad(
                name,
                str(ld.get('input', name)),
                tuple(_vec(ld.get('axis', [0, 0, 1]), 3, f'{w}.axis')),  # type: ignore[arg-type]
                tuple(pairs),
                _num(ld.get('limit', 2.0), f'{w}.limit', 0.0, open_lo=True),
            )
        )
    for fl in forces:
        # a force driven by a moment's input (a linkage that turns the actuator torque
        # into a force on a link) needs its gain stated: the input is then in N m
        if fl.name not in gained and any(fl.input == mo.input for mo in moments):
            msg = (
                f'loads.{fl.name}.input: "{fl.input}" already drives a moment load; '
                'give the force a gain (N per N m) to drive it from the torque'
            )
            raise ConfigError(msg)

    effects = {
        name: _effect(name, e, f'effects.{name}')
        for name, e in _mapping(doc.get('effects', {}) or {}, 'effects').items()
    }
    for name in EFFECTS:
        effects.setdefault(name, Effect(name, False, {p: v[0] for p, v in EFFECTS[name].items()}))

    priors = parse_priors(doc.get('priors', {}))

    net = Network(
        name=str(doc.get('name', 'network')),
        dimension=dim,
        smoothing_m=_num(doc.get('smoothing_m', 2e-5), 'smoothing_m', 0.0, 1e-3, open_lo=True),
        nodes=tuple(nodes),
        bones=tuple(bones),
        materials=materials,
        sites=tuple(sites),
        attachments=tuple(attachments),
        straps=tuple(straps),
        bushings=tuple(bushings),
        moments=tuple(moments),
        forces=tuple(forces),
        effects=effects,
        priors=priors,
        slip_viscosity_n_s_per_m=_num(
            doc.get('slip_viscosity_n_s_per_m', 2.0), 'slip_viscosity_n_s_per_m', 0.0, open_lo=True
        ),
        description=str(doc.get('description', '')),
    )
    return net


def parse_priors(v: Any, where: str = 'priors') -> tuple[Prior, ...]:
    """A ``priors:`` mapping (name: path, nominal, lower, upper, source)."""
    out = []
    for name, pr in _mapping(v or {}, where).items():
        w = f'{where}.{name}'
        pr = _mapping(pr, w)
        _check_keys(pr, {'path', 'nominal', 'lower', 'upper', 'source'}, w)
        path = str(_need(pr, 'path', w))
        # a placement (an added shift in m) is 0 as written, a scale 1
        nominal = _num(pr.get('nominal', 0.0 if additive(path) else 1.0), f'{w}.nominal')
        lo = _num(_need(pr, 'lower', w), f'{w}.lower')
        hi = _num(_need(pr, 'upper', w), f'{w}.upper')
        if not lo <= nominal <= hi:
            msg = f'{w}: nominal {nominal} outside [{lo}, {hi}]'
            raise ConfigError(msg)
        out.append(Prior(name, path, nominal, lo, hi, str(pr.get('source', ''))))
    return tuple(out)
