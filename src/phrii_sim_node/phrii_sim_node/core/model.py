"""The compiled PHRII model: arrays built once from a :class:`Network`, and the
element library evaluated on them (paper §2.1.2, Figs. 3-4).

``evaluate`` returns the non-constraint forces Q (Eq. 1) on every node and, on
request, their Jacobians with respect to positions (K) and velocities (C). The
same function serves the steady-state solver, the implicit step, the explicit
integrators and every tool built on them (one engine).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .backend import Backend, choose
from .curves import PiecewiseLinear, ramp, ramp_both, ramp_slope, series, series_damping
from .errors import ConfigError, InputError
from .network import Material, Network, Site

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
T = TypeVar('T')

#: smoothing half-width of force clips (friction bound, strap slack) [N]
FORCE_SMOOTHING_N = 1e-4
#: blend of the friction clip, as a fraction of the bound mu*Fn
FRICTION_BLEND = 0.1
#: fraction of the elastic tangential slope kept beyond the friction bound (quasi-static)
FRICTION_HARDENING = 0.02


class ContactState(IntEnum):
    """Contact state of a site; values match phrii_msgs/PressureMap STATE_*."""

    IN_CONTACT = 0
    LIFTED_OFF = 1
    SLIPPING = 2


# ------------------------------------------------------------------ compile


def _material_curve(m: Material, scale: float) -> PiecewiseLinear:
    """Stress-strain curve of a material (modulus per strain segment)."""
    return PiecewiseLinear(m.strain, tuple(scale * e for e in m.modulus_pa))


def _stiffened(c: PiecewiseLinear, onset: float, ratio: float) -> PiecewiseLinear:
    """Effect tissue_strain_stiffening: slopes beyond ``onset`` strain times ``ratio``."""
    xs = list(c.x)
    ks = list(c.k)
    if onset not in xs:
        j = int(np.searchsorted(xs, onset))
        xs.insert(j, onset)
        ks.insert(j, ks[j - 1])
    return PiecewiseLinear(
        tuple(xs), tuple(k * ratio if x >= onset else k for x, k in zip(xs, ks, strict=True))
    )


def _pad(curves: list[PiecewiseLinear]) -> tuple[FloatArray, FloatArray]:
    """Breakpoints and slope increments of several curves, padded to one width."""
    width = max(len(c.x) for c in curves)
    xs, dks = [], []
    for c in curves:
        pad = width - len(c.x)
        xs.append([*c.x, *([1e9] * pad)])
        dks.append([b - a for a, b in zip((0.0, *c.k), c.k, strict=False)] + [0.0] * pad)
    return np.array(xs, dtype=float), np.array(dks, dtype=float)


def _rot(dim: int, axis: tuple[float, float, float], angle: float) -> FloatArray:
    if dim == 2:
        a = angle * (1.0 if axis[2] >= 0 else -1.0)
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s], [s, c]])
    ax = np.asarray(axis, dtype=float)
    ax = ax / np.linalg.norm(ax)
    kx = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    out: FloatArray = np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx
    return out


def _tangents(n: FloatArray) -> FloatArray:
    """(d-1, d) unit tangents orthogonal to unit normal n."""
    if n.size == 2:
        return np.array([[n[1], -n[0]]])
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    return np.array([t1, np.cross(n, t1)])


def _triangulate(pos: FloatArray, dim: int, name: str) -> tuple[tuple[int, int], ...]:
    """Distance pairs (local indices) that make a node set rigid, or raise if degenerate
    (found once per geometry: a fit compiles the same attachments at every evaluation)."""
    pos = np.ascontiguousarray(pos, dtype=float)
    return _triangulated(pos.tobytes(), pos.shape, dim, name)


@functools.lru_cache(maxsize=256)
def _triangulated(
    raw: bytes, shape: tuple[int, ...], dim: int, name: str
) -> tuple[tuple[int, int], ...]:
    pos = np.frombuffer(raw).reshape(shape)
    m = len(pos)
    pairs: list[tuple[int, int]] = []
    need = dim  # each new node is tied to `dim` earlier ones (2 in 2D, 3 in 3D; fewer at start)
    for k in range(1, m):
        ref = list(range(min(k, need)))
        if k > need:
            # pick earlier nodes in general position with the new one
            ref = _general_position(pos, k, dim)
        pairs.extend((r, k) for r in ref)
    jac = np.zeros((len(pairs), m * dim))
    for row, (i, j) in enumerate(pairs):
        d = pos[j] - pos[i]
        jac[row, j * dim : (j + 1) * dim] = d
        jac[row, i * dim : (i + 1) * dim] = -d
    rank = np.linalg.matrix_rank(jac, tol=1e-9 * max(1.0, np.abs(jac).max()))
    if rank < len(pairs):
        msg = (
            f'attachments.{name}: its nodes are degenerate for a rigid link (collinear'
            f'{" or coplanar" if dim == 3 else ""}): the constraints would be redundant'
        )
        raise ConfigError(msg)
    return tuple(pairs)


def _general_position(pos: FloatArray, k: int, dim: int) -> list[int]:
    import itertools

    best: list[int] = []
    best_vol = -1.0
    for combo in itertools.combinations(range(k), dim):
        mat = np.array([pos[c] - pos[k] for c in combo])
        vol = abs(float(np.linalg.det(mat)))
        if vol > best_vol:
            best, best_vol = list(combo), vol
    return best


@dataclass(frozen=True)
class Model:
    """Arrays of a compiled network. Positions are (n_nodes, dim) flattened to q (N,) [m]."""

    network: Network
    dim: int
    n_nodes: int
    node_names: tuple[str, ...]
    mass: FloatArray  # (N,) [kg]
    q_ref: FloatArray  # (N,) reference (unloaded) positions [m]
    smoothing: float  # [m]
    # bones
    bone_names: tuple[str, ...]
    bone_parent: tuple[int, ...]
    bone_origin: FloatArray  # (B, d) joint origin in parent frame
    bone_axis: tuple[tuple[float, float, float], ...]
    bone_angle_input: tuple[int, ...]  # input index or -1
    bone_angle_default: FloatArray
    # sites (U)
    site_names: tuple[str, ...]
    site_node: IntArray
    site_bone: IntArray
    site_anchor: FloatArray  # (U, d) node reference position in bone frame
    site_normal: FloatArray  # (U, d) in bone frame
    site_tangent: FloatArray  # (U, d-1, d) in bone frame
    site_area: FloatArray  # (U,) [m^2]
    nx: FloatArray  # (U, J) normal curve breakpoints [m]
    ndk: FloatArray  # (U, J) normal slope increments [N/m]
    tx: FloatArray  # tangential curve breakpoints (odd) [m]
    tdk: FloatArray
    tk0: FloatArray  # (U,) initial tangential slope [N/m]
    cn: FloatArray  # (U,) normal damping [N s/m]
    ct: FloatArray  # (U,) tangential damping [N s/m]
    mu: FloatArray  # (U,) friction coefficient (inf: no slip)
    km: FloatArray  # (U,) Maxwell branch stiffness [N/m] (0: no relaxation)
    tau: FloatArray  # (U,) Maxwell relaxation time [s]
    thicken_gain: FloatArray  # (U,) thickening per |torque| [m / (N m)]
    normal_curves: tuple[PiecewiseLinear, ...]
    # strap segments (S)
    strap_names: tuple[str, ...]
    seg_i: IntArray
    seg_j: IntArray
    seg_l0: FloatArray
    seg_k: FloatArray
    seg_c: FloatArray
    seg_strap: IntArray
    strap_default_pretension: FloatArray
    # bushings (Bu)
    bush_names: tuple[str, ...]
    bush_i: IntArray
    bush_j: IntArray
    bush_r0: FloatArray  # (Bu, d)
    bush_k: FloatArray
    bush_c: FloatArray
    # rigid constraints (m)
    con_i: IntArray
    con_j: IntArray
    con_len: FloatArray
    # attachments
    attachment_names: tuple[str, ...]
    attachment_nodes: tuple[IntArray, ...]
    attachment_bone: IntArray
    # moment loads: per (load, attachment) entry
    moment_names: tuple[str, ...]
    moment_input: IntArray  # per entry
    moment_sign: FloatArray
    moment_att: IntArray
    moment_axis: FloatArray  # (entries, 3)
    moment_limit: FloatArray  # per load
    # force loads
    force_names: tuple[str, ...]
    force_input: IntArray
    force_node: IntArray
    force_dir: FloatArray  # (Fl, d) force per unit input in the bone frame (direction x gain)
    force_bone: IntArray
    force_limit: FloatArray
    # inputs
    input_names: tuple[str, ...]
    thickening_inputs: IntArray  # torque inputs driving co-contraction
    slip_viscosity: float
    # scatter indices for K (flat into N*N)
    site_kidx: IntArray
    seg_kidx: IntArray
    bush_kidx: IntArray
    backend: Backend  # the implementation the solvers use for this model (chosen once)
    cache: dict[bytes, FloatArray] = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_dof(self) -> int:
        return self.n_nodes * self.dim

    @property
    def n_sites(self) -> int:
        return len(self.site_names)

    def input_index(self, name: str) -> int:
        try:
            return self.input_names.index(name)
        except ValueError:
            msg = f'unknown input "{name}" (inputs: {list(self.input_names)})'
            raise InputError(msg) from None

    def inputs(self, values: dict[str, float] | None = None, **kw: float) -> FloatArray:
        """Input vector from names: moment inputs (e.g. ``mcp_torque`` [N m]),
        ``pretension:<strap>`` [N] and ``angle:<input>`` [rad]; others keep defaults."""
        u = self.default_inputs().copy()
        for k, v in {**(values or {}), **kw}.items():
            u[self.input_index(k)] = float(v)
        return u

    @property
    def pretension_index(self) -> IntArray:
        """Input index of each strap's pretension, in strap order (computed once)."""
        hit = self.cache.get(b'pretension_index')
        if hit is None:
            names = [f'pretension:{s}' for s in self.strap_names]
            hit = np.array([self.input_index(n) for n in names], dtype=np.int64)
            self.cache[b'pretension_index'] = hit
        return np.asarray(hit, dtype=np.int64)

    def default_inputs(self) -> FloatArray:
        u = np.zeros(len(self.input_names))
        u[self.pretension_index] = self.strap_default_pretension
        for b, idx in enumerate(self.bone_angle_input):
            if idx >= 0:
                u[idx] = self.bone_angle_default[b]
        return u


def compile_model(
    net: Network, overrides: dict[str, float] | None = None, backend: str | Backend = 'auto'
) -> Model:
    """Build the arrays of ``net``; ``overrides`` scale uncertain parameters by path
    (``materials.<name>.modulus_scale``, ``straps.<name|*>.stiffness_scale``,
    ``bushings.<name|*>.stiffness_scale``, ``sites.<name|*>.thickness_scale``; additive:
    ``attachments.<name|*>.shift_m``, the attachment's contact sites moved along its bone).

    ``backend`` picks the implementation every solver uses for this model (see
    :mod:`.backend`): ``'auto'`` (compiled where it applies), ``'reference'``, ``'compiled'``.
    """
    ov = dict(overrides or {})
    known = _override_paths(net)
    for k in ov:
        if k not in known:
            msg = f'unknown parameter override "{k}" (known: {sorted(known)})'
            raise ConfigError(msg)

    def scale(path: str, name: str) -> float:
        return ov.get(path.replace('*', name), 1.0) * ov.get(path, 1.0)

    moment_nodes = [len(a.nodes) for a in net.attachments]
    try:
        chosen = choose(backend, net.dimension, moment_nodes)
    except ValueError as err:
        raise ConfigError(str(err)) from None

    dim = net.dimension
    names = tuple(n.name for n in net.nodes)
    idx = {n: i for i, n in enumerate(names)}
    q_ref = np.array([c for n in net.nodes for c in n.position_m], dtype=float)
    mass = np.repeat([n.mass_kg for n in net.nodes], dim).astype(float)
    pos = q_ref.reshape(-1, dim)

    # inputs
    input_names: list[str] = []
    for mo in net.moments:
        if mo.input not in input_names:
            input_names.append(mo.input)
    for fl in net.forces:
        if fl.input not in input_names:
            input_names.append(fl.input)
    input_names += [f'pretension:{s.name}' for s in net.straps]
    for b in net.bones:
        if b.angle_input is not None:
            if f'angle:{b.angle_input}' in input_names:
                msg = f'bones.{b.name}.angle_input: "{b.angle_input}" drives two bones'
                raise ConfigError(msg)
            input_names.append(f'angle:{b.angle_input}')

    bone_names = tuple(b.name for b in net.bones)
    bidx = {b: i for i, b in enumerate(bone_names)}
    bone_parent = tuple(-1 if b.parent is None else bidx[b.parent] for b in net.bones)
    bone_angle_input = tuple(
        -1 if b.angle_input is None else input_names.index(f'angle:{b.angle_input}')
        for b in net.bones
    )
    bone_origin = np.array([b.joint_origin_m for b in net.bones], dtype=float).reshape(-1, dim)
    bone_axis = tuple(b.axis for b in net.bones)
    bone_default = np.array([b.angle_rad for b in net.bones])
    ref_R, ref_o = _bone_poses(dim, bone_parent, bone_origin, bone_axis, bone_default)
    # placement: an attachment's contact sites moved along its bone's x axis (a subject's
    # fit of the device; the linkage joints stay), additive in m
    site_nodes = {s.node for s in net.sites}
    for att in net.attachments:
        dx = ov.get(f'attachments.{att.name}.shift_m', 0.0) + ov.get('attachments.*.shift_m', 0.0)
        if dx:
            along = ref_R[bidx[att.bone]][:, 0]
            for node in att.nodes:
                if node in site_nodes:
                    pos[idx[node]] += dx * along

    # effects
    stiff = net.effect_on('tissue_strain_stiffening')
    scomp = net.effect_on('series_compliance')
    slip = net.effect_on('interface_slip')
    relax = net.effect_on('viscoelastic_relaxation')
    thick = net.effect_on('co_contraction_thickening')
    strap_el = net.effect_on('strap_elasticity')

    sites = net.sites
    normal_curves: list[PiecewiseLinear] = []
    tang_curves: list[PiecewiseLinear] = []
    cn, ct, area, mu, km, tau, gain = [], [], [], [], [], [], []
    anchors, normals, tangents = [], [], []
    for s in sites:
        a = s.contact_length_m * s.width_m
        area.append(a)
        ncurve, c_n = _normal_chain(net, s, a, scale, stiff.params if stiff else None)
        if scomp is not None:
            kser = scomp.params['stiffness_n_per_m']
            ncurve = series([ncurve, PiecewiseLinear((0.0,), (kser,))])
        normal_curves.append(ncurve)
        cn.append(c_n)
        tcurve, c_t = _tangential_chain(net, s, scale)
        tang_curves.append(tcurve)
        ct.append(c_t)
        if slip is not None:
            mu.append(slip.params['mu'])
        else:
            mu.append(math.inf if s.friction_mu is None else s.friction_mu)
        if relax is not None:
            km.append(relax.params['stiffness_ratio'] * ncurve.k[0])
            tau.append(relax.params['tau_s'])
        else:
            km.append(0.0)
            tau.append(1.0)
        gain.append(thick.params['gain_m_per_nm'] if (thick is not None and s.thickens) else 0.0)
        bi = bidx[s.bone]
        R, o = ref_R[bi], ref_o[bi]
        p = pos[idx[s.node]]
        anchors.append(R.T @ (p - o))
        n_local = R.T @ np.asarray(s.normal)
        normals.append(n_local)
        tangents.append(_tangents(n_local))
    nx, ndk = _pad(normal_curves) if sites else (np.zeros((0, 1)), np.zeros((0, 1)))
    tx, tdk = _pad(tang_curves) if sites else (np.zeros((0, 1)), np.zeros((0, 1)))
    tk0 = np.array([c.k[0] for c in tang_curves])
    tdk[:, 0] = 0.0  # the first (linear) slope is tk0 for odd curves

    # straps
    seg_i, seg_j, seg_l0, seg_k, seg_c, seg_s = [], [], [], [], [], []
    for si, st in enumerate(net.straps):
        ks = strap_el.params['stiffness_n_per_m'] if strap_el is not None else st.stiffness_n_per_m
        ks *= scale('straps.*.stiffness_scale', st.name)
        for a_, b_ in st.segments:
            seg_i.append(idx[a_])
            seg_j.append(idx[b_])
            seg_l0.append(float(np.linalg.norm(pos[idx[b_]] - pos[idx[a_]])))
            seg_k.append(ks)
            seg_c.append(st.damping_n_s_per_m)
            seg_s.append(si)

    bush = net.bushings
    bush_i = np.array([idx[b.nodes[0]] for b in bush], dtype=np.int64)
    bush_j = np.array([idx[b.nodes[1]] for b in bush], dtype=np.int64)
    bush_r0 = (pos[bush_j] - pos[bush_i]) if bush else np.zeros((0, dim))
    bush_k = np.array(
        [b.stiffness_n_per_m * scale('bushings.*.stiffness_scale', b.name) for b in bush]
    )

    con_i, con_j, con_len = [], [], []
    att_nodes = []
    for att in net.attachments:
        nids = [idx[n] for n in att.nodes]
        att_nodes.append(np.array(nids, dtype=np.int64))
        for ia, ib in _triangulate(pos[nids], dim, att.name):
            con_i.append(nids[ia])
            con_j.append(nids[ib])
            con_len.append(float(np.linalg.norm(pos[nids[ib]] - pos[nids[ia]])))
    att_names = tuple(a.name for a in net.attachments)

    m_in, m_sign, m_att, m_axis, m_lim = [], [], [], [], []
    for mo in net.moments:
        m_lim.append(mo.limit)
        for att_name, sign in mo.attachments:
            m_in.append(input_names.index(mo.input))
            m_sign.append(sign)
            m_att.append(att_names.index(att_name))
            m_axis.append(mo.axis)

    n = len(names)
    thick_inputs = np.array(
        sorted({input_names.index(mo.input) for mo in net.moments}), dtype=np.int64
    )

    def kidx(rows: IntArray, cols: IntArray) -> IntArray:
        """Flat indices of the (d x d) blocks at node pairs (rows[e], cols[e])."""
        r = rows[:, None, None] * dim + np.arange(dim)[None, :, None]
        c = cols[:, None, None] * dim + np.arange(dim)[None, None, :]
        return np.asarray(r * (n * dim) + c, dtype=np.int64)

    site_node = np.array([idx[s.node] for s in sites], dtype=np.int64)
    si_ = np.array(seg_i, dtype=np.int64)
    sj_ = np.array(seg_j, dtype=np.int64)
    seg_kidx = (
        np.stack([kidx(si_, si_), kidx(si_, sj_), kidx(sj_, si_), kidx(sj_, sj_)])
        if len(si_)
        else np.zeros((4, 0, dim, dim), dtype=np.int64)
    )
    bush_kidx = (
        np.stack(
            [kidx(bush_i, bush_i), kidx(bush_i, bush_j), kidx(bush_j, bush_i), kidx(bush_j, bush_j)]
        )
        if len(bush_i)
        else np.zeros((4, 0, dim, dim), dtype=np.int64)
    )

    return Model(
        network=net,
        dim=dim,
        n_nodes=n,
        node_names=names,
        mass=mass,
        q_ref=q_ref,
        smoothing=net.smoothing_m,
        bone_names=bone_names,
        bone_parent=bone_parent,
        bone_origin=bone_origin,
        bone_axis=bone_axis,
        bone_angle_input=bone_angle_input,
        bone_angle_default=bone_default,
        site_names=tuple(s.name for s in sites),
        site_node=site_node,
        site_bone=np.array([bidx[s.bone] for s in sites], dtype=np.int64),
        site_anchor=np.array(anchors).reshape(-1, dim),
        site_normal=np.array(normals).reshape(-1, dim),
        site_tangent=np.array(tangents).reshape(-1, dim - 1, dim),
        site_area=np.array(area),
        nx=nx,
        ndk=ndk,
        tx=tx,
        tdk=tdk,
        tk0=tk0,
        cn=np.array(cn),
        ct=np.array(ct),
        mu=np.array(mu),
        km=np.array(km),
        tau=np.array(tau),
        thicken_gain=np.array(gain),
        normal_curves=tuple(normal_curves),
        strap_names=tuple(s.name for s in net.straps),
        seg_i=si_,
        seg_j=sj_,
        seg_l0=np.array(seg_l0),
        seg_k=np.array(seg_k),
        seg_c=np.array(seg_c),
        seg_strap=np.array(seg_s, dtype=np.int64),
        strap_default_pretension=np.array([s.pretension_n for s in net.straps]),
        bush_names=tuple(b.name for b in bush),
        bush_i=bush_i,
        bush_j=bush_j,
        bush_r0=bush_r0,
        bush_k=bush_k,
        bush_c=np.array([b.damping_n_s_per_m for b in bush]),
        con_i=np.array(con_i, dtype=np.int64),
        con_j=np.array(con_j, dtype=np.int64),
        con_len=np.array(con_len),
        attachment_names=att_names,
        attachment_nodes=tuple(att_nodes),
        attachment_bone=np.array([bidx[a.bone] for a in net.attachments], dtype=np.int64),
        moment_names=tuple(mo.name for mo in net.moments),
        moment_input=np.array(m_in, dtype=np.int64),
        moment_sign=np.array(m_sign),
        moment_att=np.array(m_att, dtype=np.int64),
        moment_axis=np.array(m_axis, dtype=float).reshape(-1, 3),
        moment_limit=np.array(m_lim),
        force_names=tuple(f.name for f in net.forces),
        force_input=np.array([input_names.index(f.input) for f in net.forces], dtype=np.int64),
        force_node=np.array([idx[f.node] for f in net.forces], dtype=np.int64),
        force_dir=np.array(
            [[c * f.gain for c in f.direction] for f in net.forces], dtype=float
        ).reshape(-1, dim),
        force_bone=np.array([bidx[f.bone] for f in net.forces], dtype=np.int64),
        force_limit=np.array([f.limit for f in net.forces]),
        input_names=tuple(input_names),
        thickening_inputs=thick_inputs,
        slip_viscosity=net.slip_viscosity_n_s_per_m,
        site_kidx=kidx(site_node, site_node),
        seg_kidx=seg_kidx,
        bush_kidx=bush_kidx,
        backend=chosen,
    )


def with_backend(model: Model, backend: str | Backend) -> Model:
    """The same compiled model on another backend (a fresh cache), e.g. to compare them."""
    moment_nodes = [len(a) for a in model.attachment_nodes]
    try:
        chosen = choose(backend, model.dim, moment_nodes)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return replace(model, backend=chosen, cache={})


def _override_paths(net: Network) -> set[str]:
    paths = {f'materials.{m}.modulus_scale' for m in net.materials}
    paths |= {f'straps.{s.name}.stiffness_scale' for s in net.straps} | {'straps.*.stiffness_scale'}
    paths |= {f'bushings.{b.name}.stiffness_scale' for b in net.bushings} | {
        'bushings.*.stiffness_scale'
    }
    paths |= {f'sites.{s.name}.thickness_scale' for s in net.sites} | {'sites.*.thickness_scale'}
    paths |= {f'attachments.{a.name}.shift_m' for a in net.attachments} | {'attachments.*.shift_m'}
    return paths


def _normal_chain(
    net: Network, s: Site, area: float, scale: object, stiff: dict[str, float] | None
) -> tuple[PiecewiseLinear, float]:
    """Series force-deflection curve [N, m] and damping [N s/m] of a site's normal layers."""
    sc = scale  # callable(path, name) -> float
    elements, dampers = [], []
    for lay in s.normal_layers:
        m = net.materials[lay.material]
        curve = _material_curve(m, sc('materials.*.modulus_scale', m.name))  # type: ignore[operator]
        if stiff is not None and m.tissue:
            curve = _stiffened(curve, stiff['onset_strain'], stiff['ratio'])
        h = lay.thickness_m * (sc('sites.*.thickness_scale', s.name) if m.tissue else 1.0)  # type: ignore[operator]
        elements.append(curve.scaled(h, area))  # strain -> deflection, stress -> force
        dampers.append(m.viscosity_pa_s * area / h)
    return series(elements), series_damping(dampers)


def _tangential_chain(net: Network, s: Site, scale: object) -> tuple[PiecewiseLinear, float]:
    sc = scale
    elements, dampers = [], []
    for lay in s.tangential_layers:
        m = net.materials[lay.material]
        curve = _material_curve(m, sc('materials.*.modulus_scale', m.name))  # type: ignore[operator]
        if lay.mode == 'stretch':  # skin stretched over fascia: F = sigma(u / L) * (width * t)
            length, section = lay.length_m, s.width_m * lay.thickness_m
        else:  # padding shear: F = tau(u / h) * area
            length, section = lay.thickness_m, s.width_m * s.contact_length_m
        elements.append(curve.scaled(length, section))
        dampers.append(m.viscosity_pa_s * section / length)
    return series(elements), series_damping(dampers)


# ------------------------------------------------------------------ kinematics


def reference_bone_poses(net: Network) -> tuple[FloatArray, FloatArray, dict[str, int]]:
    """World rotation (B, d, d) and origin (B, d) of each bone in the reference
    configuration (the default angles), and each bone's index by name."""
    dim = net.dimension
    bidx = {b.name: i for i, b in enumerate(net.bones)}
    parent = tuple(-1 if b.parent is None else bidx[b.parent] for b in net.bones)
    origin = np.array([b.joint_origin_m for b in net.bones], dtype=float).reshape(-1, dim)
    axis = tuple(b.axis for b in net.bones)
    R, o = _bone_poses(dim, parent, origin, axis, np.array([b.angle_rad for b in net.bones]))
    return R, o, bidx


def _bone_poses(
    dim: int,
    parent: tuple[int, ...],
    origin: FloatArray,
    axis: tuple[tuple[float, float, float], ...],
    angle: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """World rotation (B, d, d) and origin (B, d) of each bone for joint angles ``angle``."""
    nb = len(parent)
    R = np.zeros((nb, dim, dim))
    o = np.zeros((nb, dim))
    for b in range(nb):
        if parent[b] < 0:
            R[b] = np.eye(dim)
            continue
        p = parent[b]
        # child frame: rotate about the joint origin (given in the parent frame)
        Rj = _rot(dim, axis[b], float(angle[b]))
        R[b] = R[p] @ Rj
        o[b] = o[p] + R[p] @ (origin[b] - Rj @ origin[b])
    return R, o


@dataclass(frozen=True)
class Prepared:
    """Everything that depends on the inputs but not on the state (once per solve)."""

    u: FloatArray
    bone_R: FloatArray  # noqa: N815 - rotation matrices, as in the paper
    bone_o: FloatArray
    anchor: FloatArray  # (U, d) world
    normal: FloatArray  # (U, d) world
    tangent: FloatArray  # (U, d-1, d) world
    thickening: FloatArray  # (U,) [m]
    seg_pretension: FloatArray  # (S,) [N]
    moment_tau: FloatArray  # (entries,) signed [N m]
    seg_fastened: FloatArray  # (S,) strap segment length where its tension is the pretension [m]
    seg_k: FloatArray  # (S,) strap stiffness in use [N/m] (0 while fastening)
    force_vec: FloatArray  # (Fl, d) external force vectors in the world [N]


def prepare_inputs(
    model: Model, u: FloatArray, fastened: Callable[..., FloatArray] | FloatArray
) -> Prepared:
    """Validate inputs and compute bone poses and input-driven quantities.

    Strap pretension is the tension when the strap is fastened, with no torque
    applied (as measured with the load cell in the paper's §2.2.2). The strap
    length in that state comes from an equilibrium with the straps as constant
    forces, which the solvers compute (:func:`phrii_sim_node.core.solvers.prepare`):
    ``fastened`` is those lengths, or the function that computes them from
    ``(model, u, R, o, anchor, normal, tangent, seg_pre)``.
    """
    u = np.asarray(u, dtype=float)
    if u.shape != (len(model.input_names),):
        names = list(model.input_names)
        msg = f'inputs need shape ({len(names)},) for {names}, got {u.shape}'
        raise InputError(msg)
    ul = u.tolist()
    if not all(map(math.isfinite, ul)):
        bad = [n for n, v in zip(model.input_names, ul, strict=True) if not math.isfinite(v)]
        msg = f'input(s) not finite: {bad}'
        raise InputError(msg)
    pretension = u[model.pretension_index]
    if len(pretension) and min(pretension.tolist()) < 0.0:
        for name, t in zip(model.strap_names, pretension.tolist(), strict=True):
            if t < 0.0:
                msg = f'strap "{name}" pretension {t} N is negative'
                raise InputError(msg)
    R, o, anchor, normal, tangent, fdir = _geometry(model, u)
    thickening, tau = input_loads(model, u)
    seg_pre = pretension[model.seg_strap]
    fvec = fdir * u[model.force_input][:, None]
    if callable(fastened):
        fastened = fastened(model, u, R, o, anchor, normal, tangent, seg_pre)
    return Prepared(
        u,
        R,
        o,
        anchor,
        normal,
        tangent,
        thickening,
        seg_pre,
        tau,
        fastened,
        model.seg_k,
        fvec,
    )


def input_loads(model: Model, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The torque-driven terms of :class:`Prepared` for inputs ``u`` (n_inputs,) or rows of
    them (n, n_inputs): co-contraction thickening (..., U) [m] and signed moments
    (..., entries) [N m]."""
    if u.ndim == 1:  # one input (per live input): the same sums, without the ellipsis
        torque = np.abs(u[model.thickening_inputs]).sum()
        return model.thicken_gain * torque, model.moment_sign * u[model.moment_input]
    torque = np.abs(u[..., model.thickening_inputs]).sum(axis=-1)
    return model.thicken_gain * torque[..., None], model.moment_sign * u[..., model.moment_input]


def cached(model: Model, key: bytes, build: Callable[[], T]) -> T:
    """``build()``, computed once per model and kept in ``model.cache`` under ``key``."""
    hit = model.cache.get(key)
    if hit is None:
        hit = build()  # type: ignore[assignment]
        model.cache[key] = hit  # type: ignore[assignment]
    return hit  # type: ignore[return-value]


def reference_in_bone(model: Model) -> tuple[FloatArray, ...]:
    """Each attachment's reference node positions in its bone frame (B-frame at default
    angles); computed once per model."""
    return cached(model, b'reference_in_bone', lambda: _reference_in_bone(model))


def _reference_in_bone(model: Model) -> tuple[FloatArray, ...]:
    R, o = _bone_poses(
        model.dim, model.bone_parent, model.bone_origin, model.bone_axis, model.bone_angle_default
    )
    P = model.q_ref.reshape(-1, model.dim)
    out = []
    for a, ids in enumerate(model.attachment_nodes):
        b = model.attachment_bone[a]
        out.append((P[ids] - o[b]) @ R[b])
    return tuple(out)


def angle_inputs(model: Model) -> IntArray:
    """Indices of the bone-angle inputs (computed once per model)."""
    return cached(
        model,
        b'angle_inputs',
        lambda: np.array([i for i in model.bone_angle_input if i >= 0], dtype=np.int64),
    )


def _geometry(model: Model, u: FloatArray) -> tuple[FloatArray, ...]:
    """Bone poses and the world-frame site anchors, normals, tangents and force
    directions for the angle inputs in ``u``; the last result is kept (a node at a
    fixed angle, or a sweep over torque, computes it once)."""
    key = u[angle_inputs(model)].tobytes()
    last: list[Any] = cached(model, b'geometry', lambda: [None, ()])
    if last[0] == key:
        return tuple(last[1])
    angles = model.bone_angle_default.copy()
    for b, i in enumerate(model.bone_angle_input):
        if i >= 0:
            angles[b] = u[i]
    R, o = _bone_poses(model.dim, model.bone_parent, model.bone_origin, model.bone_axis, angles)
    sb = model.site_bone
    anchor = np.einsum('uij,uj->ui', R[sb], model.site_anchor) + o[sb]
    normal = np.einsum('uij,uj->ui', R[sb], model.site_normal)
    tangent = np.einsum('uij,ukj->uki', R[sb], model.site_tangent)
    fdir = np.einsum('fij,fj->fi', R[model.force_bone], model.force_dir)
    for a in (R, o, anchor, normal, tangent, fdir):
        a.setflags(write=False)  # shared by every Prepared at these angles
    out = (R, o, anchor, normal, tangent, fdir)
    last[:] = [key, out]
    return out


# ------------------------------------------------------------------ forces


@dataclass
class Forces:
    """Result of :func:`evaluate`. Arrays per site (U) unless noted."""

    f: FloatArray  # (N,) non-constraint nodal forces Q [N]
    K: FloatArray | None  # (N, N) dQ/dq [N/m]
    C: FloatArray | None  # (N, N) dQ/dv [N s/m]
    delta: FloatArray  # normal compression [m]
    fn: FloatArray  # normal force [N], >= 0
    ft: FloatArray  # (U, d-1) tangential force on the skin along tangents [N]
    f_trial: FloatArray  # (U, d-1) elastic tangential force before the friction bound [N]
    ut: FloatArray  # (U, d-1) tangential displacement minus slip [m]
    tension: FloatArray  # (S,) strap segment tension [N]


def shear_gate(delta: FloatArray, on: NDArray[np.bool_], w: float) -> tuple[FloatArray, FloatArray]:
    """The tangential unit's share of contact (U,): 0 at a lifted site (``on`` false), the
    C1 ramp's slope in the compression ``delta`` [m] over the smoothing band ±w, 1 in firm
    contact; and its derivative d/d delta [1/m]."""
    g = np.where(on, ramp_slope(delta, w), 0.0)
    dg = np.where(on & (np.abs(delta) < w), 0.5 / w, 0.0)
    return g, dg


def lift_off(
    f_raw: FloatArray, k_raw: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Paper §2.1.2 condition check, on any batch shape: the normal force [N] is never
    negative (a site that would pull has lifted off: force and slope [N/m] zero); and where
    the site is on (``f_raw > 0``, what :func:`shear_gate` takes)."""
    on = f_raw > 0.0
    return np.where(on, f_raw, 0.0), np.where(on, k_raw, 0.0), on


def normal_curve(
    x: FloatArray, xs: FloatArray, dks: FloatArray, w: float, axis: int = -1
) -> tuple[FloatArray, FloatArray]:
    """The normal force-deflection curves, sum_j dk_j ramp(x - x_j) [N], and their slopes
    [N/m], at compressions ``x`` [m]: breakpoints ``xs`` [m] and slope increments ``dks``
    [N/m] along ``axis`` (the sites' (U, J) here; a batch's (J, U, B) with ``axis=0``),
    ``x`` shaped as they are without it."""
    r, s = ramp_both(np.expand_dims(x, axis) - xs, w)
    return (dks * r).sum(axis=axis), (dks * s).sum(axis=axis)


def odd_curve(
    x: FloatArray, k0: FloatArray, xs: FloatArray, dks: FloatArray, w: float
) -> tuple[FloatArray, FloatArray]:
    """Odd curve on (U, k) displacements; xs/dks are (U, J)."""
    ra, sa = ramp_both(x[..., None] - xs[:, None, :], w)
    rb, sb = ramp_both(-x[..., None] - xs[:, None, :], w)
    d = dks[:, None, :]
    return k0[:, None] * x + (d * (ra - rb)).sum(axis=-1), k0[:, None] + (d * (sa + sb)).sum(
        axis=-1
    )


def evaluate(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    v: FloatArray | None,
    slip: FloatArray,
    relax: FloatArray,
    relax_factor: FloatArray,
    friction: str = 'clip',
    jacobian: bool = False,
) -> Forces:
    """Non-constraint forces at positions ``q`` (N,) and velocities ``v`` (N,) or None.

    ``slip`` (U, d-1) are the slip offsets of the tangential springs [m], ``relax``
    (U,) the Maxwell dashpot states [m]; the Maxwell force is
    ``km * (delta - relax) * relax_factor`` (factor 1 in dynamics, 1/(1+dt/tau)
    for a backward-Euler quasi-static step, 0 fully relaxed). ``friction='clip'``
    bounds the tangential force by mu*Fn (return mapping); ``'none'`` leaves it
    unbounded (the viscoplastic slip rate then carries the bound, in dynamics).
    """
    dim, n = model.dim, model.n_nodes
    N = n * dim
    P = q.reshape(n, dim)
    w = model.smoothing
    F = np.zeros((n, dim))
    K = np.zeros(N * N) if jacobian else None
    C = np.zeros(N * N) if (jacobian and v is not None) else None
    V = v.reshape(n, dim) if v is not None else None

    # --- PHRII units: normal (Fig. 4 right half) and tangential (left half)
    sn = model.site_node
    nrm, tng = prep.normal, prep.tangent
    rel = P[sn] - prep.anchor
    delta = -(nrm * rel).sum(axis=1) + prep.thickening
    f_el, k_el = normal_curve(delta, model.nx, model.ndk, w)
    gate = ramp_slope(delta, w)
    f_m = model.km * (delta - relax) * relax_factor
    fn_raw = f_el + gate * f_m
    kn = k_el + gate * model.km * relax_factor
    f_gated = f_m  # what the gate scales: the Maxwell branch and the normal damping
    vdelta = vt = None
    if V is not None:
        vs = V[sn]
        vdelta = -(nrm * vs).sum(axis=1)
        f_gated = f_m + model.cn * vdelta
        fn_raw = fn_raw + gate * model.cn * vdelta
        vt = np.einsum('ukd,ud->uk', tng, vs)
    # inside the smoothing band the gate itself moves with the compression
    kn = kn + np.where(np.abs(delta) < w, 0.5 / w, 0.0) * f_gated
    # paper §2.1.2 condition check: the normal force is never negative (lift-off)
    fn, kn, on = lift_off(fn_raw, kn)
    # the tangential unit acts only in contact: a lifted site carries no shear, with or
    # without a friction limit; the gate follows the normal curve's smoothing band so the
    # force stays continuous where the skin leaves the pad
    g, dg = shear_gate(delta, on, w)

    ut = np.einsum('ukd,ud->uk', tng, rel) - slip
    f_tr, k_tr = odd_curve(ut, model.tk0, model.tx, model.tdk, w)
    if friction == 'clip':
        finite = np.isfinite(model.mu)[:, None]
        bnd = np.where(
            finite, np.where(np.isfinite(model.mu), model.mu, 0.0)[:, None] * fn[:, None], 0.0
        )
        # smooth clip to [-bound, bound]; the blend widens with the bound so that the
        # stick-slip transition stays resolvable by Newton at small normal force
        wf = FRICTION_BLEND * bnd + FORCE_SMOOTHING_N
        ua, ub = f_tr - bnd, -f_tr - bnd
        ra, rb = ramp(ua, wf), ramp(ub, wf)
        ft = np.where(finite, f_tr - ra + rb, f_tr)
        sa_p, sb_p = ramp_slope(ua, wf), ramp_slope(ub, wf)
        # d ramp(u, w)/d w inside the blend (w depends on the bound)
        dwa = np.where(np.abs(ua) < wf, (ua + wf) / (2 * wf) - (ua + wf) ** 2 / (4 * wf**2), 0.0)
        dwb = np.where(np.abs(ub) < wf, (ub + wf) / (2 * wf) - (ub + wf) ** 2 / (4 * wf**2), 0.0)
        s_x = np.where(finite, 1.0 - sa_p - sb_p, 1.0)
        s_a = np.where(finite, sa_p - sb_p - FRICTION_BLEND * (dwa - dwb), 0.0)  # d ft / d bound
        # regularised Coulomb: past the bound the force keeps a small fraction of the
        # elastic slope, so a quasi-static solve with sliding sites stays unique; the
        # slip update after the solve returns the force to the bound
        ft = ft + FRICTION_HARDENING * (f_tr - ft)
        s_x = s_x + FRICTION_HARDENING * (1.0 - s_x)
        s_a = s_a * (1.0 - FRICTION_HARDENING)
    else:
        ft, s_x, s_a = f_tr, np.ones_like(f_tr), np.zeros_like(f_tr)
    if vt is not None:
        ft = ft + model.ct[:, None] * vt
    ft_law = ft
    ft = g[:, None] * ft_law
    # node force: +fn along the normal (pushed off the bone), -ft along tangents (restoring)
    f_site = fn[:, None] * nrm - np.einsum('uk,ukd->ud', ft, tng)
    np.add.at(F, sn, f_site)
    if K is not None:
        mu_fin = np.where(np.isfinite(model.mu), model.mu, 0.0)
        blk = -kn[:, None, None] * nrm[:, :, None] * nrm[:, None, :]
        kt_eff = g[:, None] * s_x * k_tr  # (U, k)
        blk -= np.einsum('uk,ukd,uke->ude', kt_eff, tng, tng)
        # ft depends on fn through the friction bound (d ft/d p = s_a mu kn (-nrm)) and
        # on the compression through the contact gate (d ft/d p = ft_law dg (-nrm))
        coup = g[:, None] * s_a * (mu_fin * kn)[:, None] + ft_law * dg[:, None]
        blk += np.einsum('uk,ukd,ue->ude', coup, tng, nrm)
        K += np.bincount(model.site_kidx.ravel(), blk.ravel(), N * N)
        if C is not None:
            cn_on = gate * model.cn * on
            cblk = -cn_on[:, None, None] * nrm[:, :, None] * nrm[:, None, :]
            cblk -= np.einsum('u,ukd,uke->ude', g * model.ct, tng, tng)
            # the friction bound mu Fn moves with the normal damping force: d ft/d v
            cpl_v = g[:, None] * s_a * (mu_fin * cn_on)[:, None]
            cblk += np.einsum('uk,ukd,ue->ude', cpl_v, tng, nrm)
            C += np.bincount(model.site_kidx.ravel(), cblk.ravel(), N * N)

    # --- straps: tension-only viscoelastic links with pretension
    tension = np.zeros(len(model.seg_i))
    if len(model.seg_i):
        d = P[model.seg_j] - P[model.seg_i]
        ln = np.sqrt((d * d).sum(axis=1))
        e = d / ln[:, None]
        t_raw = prep.seg_pretension + prep.seg_k * (ln - prep.seg_fastened)
        if V is not None:
            t_raw = t_raw + model.seg_c * ((V[model.seg_j] - V[model.seg_i]) * e).sum(axis=1)
        tension = ramp(t_raw, FORCE_SMOOTHING_N)
        fe = tension[:, None] * e
        np.add.at(F, model.seg_i, fe)
        np.add.at(F, model.seg_j, -fe)
        if K is not None:
            slope = ramp_slope(t_raw, FORCE_SMOOTHING_N)
            eye = np.eye(dim)[None]
            ee = e[:, :, None] * e[:, None, :]
            kb = (slope * prep.seg_k)[:, None, None] * ee + (tension / ln)[:, None, None] * (
                eye - ee
            )
            # F_i = T e: dF_i/dp_i = -kb, dF_i/dp_j = +kb, F_j = -F_i
            vals = np.stack([-kb, kb, kb, -kb])
            K += np.bincount(model.seg_kidx.ravel(), vals.ravel(), N * N)
            if C is not None:
                cb = (slope * model.seg_c)[:, None, None] * ee
                C += np.bincount(
                    model.seg_kidx.ravel(), np.stack([-cb, cb, cb, -cb]).ravel(), N * N
                )

    # --- bushings (linkage compliance): linear vector springs
    if len(model.bush_i):
        d = P[model.bush_j] - P[model.bush_i] - model.bush_r0
        fb = model.bush_k[:, None] * d
        if V is not None:
            fb = fb + model.bush_c[:, None] * (V[model.bush_j] - V[model.bush_i])
        np.add.at(F, model.bush_i, fb)
        np.add.at(F, model.bush_j, -fb)
        if K is not None:
            kb = model.bush_k[:, None, None] * np.eye(dim)[None]
            K += np.bincount(model.bush_kidx.ravel(), np.stack([-kb, kb, kb, -kb]).ravel(), N * N)
            if C is not None:
                cb = model.bush_c[:, None, None] * np.eye(dim)[None]
                C += np.bincount(
                    model.bush_kidx.ravel(), np.stack([-cb, cb, cb, -cb]).ravel(), N * N
                )

    # --- force loads
    if len(model.force_node):
        np.add.at(F, model.force_node, prep.force_vec)

    # --- moment loads: a pure couple on an attachment, as nodal forces about its centroid:
    # F_k = tau * (a x r_k) / S, S = sum_l |a x r_l|^2, r_k = p_k - centroid
    for e_i, att in enumerate(model.moment_att):
        tau = prep.moment_tau[e_i]
        if tau == 0.0:
            continue
        ids = model.attachment_nodes[att]
        r = P[ids] - P[ids].mean(axis=0)
        if dim == 2:
            cx = np.array([[0.0, -1.0], [1.0, 0.0]])
            proj = np.eye(2)
        else:
            ax = model.moment_axis[e_i] / np.linalg.norm(model.moment_axis[e_i])
            cx = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
            proj = np.eye(3) - np.outer(ax, ax)
        perp = r @ cx.T
        s_ = float((perp * perp).sum())
        F[ids] += tau * perp / s_
        if K is not None:
            m_ = len(ids)
            ds = 2.0 * r @ proj  # dS/dp_j (the centroid terms cancel)
            centre = np.eye(m_) - 1.0 / m_
            blk = (tau / s_) * (centre[:, None, :, None] * cx[None, :, None, :])
            blk -= (tau / s_**2) * (perp[:, :, None, None] * ds[None, None, :, :])
            dofs = (ids[:, None] * dim + np.arange(dim)[None, :]).ravel()
            Kf = K.reshape(N, N)
            Kf[np.ix_(dofs, dofs)] += blk.reshape(m_ * dim, m_ * dim)

    return Forces(
        f=F.reshape(-1),
        K=None if K is None else K.reshape(N, N),
        C=None if C is None else C.reshape(N, N),
        delta=delta,
        fn=fn,
        ft=ft,
        f_trial=f_tr,
        ut=ut,
        tension=tension,
    )


def friction_bound(model: Model, fn: FloatArray) -> FloatArray:
    """mu * Fn per site [N]; inf where the site has no friction limit (no slip) and is in
    contact; 0 at a lifted site (Fn = 0), whose tangential spring then returns to rest."""
    finite = np.isfinite(model.mu)
    bound = np.where(finite, np.where(finite, model.mu, 0.0) * fn, np.inf)
    return np.where(fn > 0.0, bound, 0.0)


def friction_bound_list(model: Model, fn: list[float]) -> list[float]:
    """:func:`friction_bound` in Python floats, for the per-solve hot paths."""
    mu = cached(model, b'mu_list', lambda: model.mu.tolist())
    return [
        (m * f if math.isfinite(m) else math.inf) if f > 0.0 else 0.0
        for m, f in zip(mu, fn, strict=True)
    ]


def contact_states(model: Model, forces: Forces) -> NDArray[np.int64]:
    """Per-site :class:`ContactState` from evaluated forces."""
    fns = forces.fn.tolist()
    out = []
    for bound, fn, d, trial in zip(
        friction_bound_list(model, fns),
        fns,
        forces.delta.tolist(),
        forces.f_trial.tolist(),
        strict=True,
    ):
        if fn <= 0.0 or d < 0.0:
            out.append(int(ContactState.LIFTED_OFF))
        elif max(abs(x) for x in trial) > bound + 1e-12:
            out.append(int(ContactState.SLIPPING))
        else:
            out.append(int(ContactState.IN_CONTACT))
    return np.array(out, dtype=np.int64)
