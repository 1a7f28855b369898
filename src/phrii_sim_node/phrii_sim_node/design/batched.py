"""A batched steady-state solver for dorsum interfaces: many configurations at once.

A second solver over the same compiled :class:`~phrii_sim_node.core.model.Model` (one engine):
for a network made of PHRII units under one rigid plate on a fixed bone (what
:mod:`.interface` builds), the equilibrium that :func:`~phrii_sim_node.core.solvers.solve_steady`
finds with constraints and multipliers is that of a single rigid body. Here the body's
six coordinates (centroid translation and rotation) are solved by Newton with the exact
kinematics, the sites' own smoothed piecewise-linear normal curves (unilateral: no
tension, lift-off), linear tangential springs released where a site lifts off (the core's
shear gate), the force loads at their nodes and the
core's moment load (a couple ``tau I a / (a^T I a)`` from the plate nodes' inertia-like
tensor ``I``), vectorised over a batch of configurations (different curves and inputs).
Inside, the batch is the last axis of every array (see the SoA section below); the
residual and Jacobian are closed forms in a few sums over sites. Tests hold it equal to
``solve_steady`` on random cases and its Jacobian equal to central differences.

This numpy path is the reference; where the extension is built, :func:`solve` runs the
same iteration per configuration in C (:func:`~phrii_sim_node.core.kernel.plate_batch`,
about 2-3x faster per CPU second), held equal to it member by member (the same members
held and given up on, after the same iterations) by ``test/design/test_batched.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core import kernel
from ..core.curves import PiecewiseLinear, ramp, ramp_slope
from ..core.errors import ConfigError, InputError, SolverError
from ..core.model import Model, lift_off, normal_curve, shear_gate

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Geometry:
    """What the batch shares: the plate's points and loads, relative to its centroid.
    Every site's normal is +y (from the bone towards the plate) and its tangents span x, z.

    Shapes: U sites, L force loads, E moment entries, I inputs.
    """

    input_names: tuple[str, ...]
    site_names: tuple[str, ...]
    centroid_m: FloatArray  # (3,) reference centroid of the plate nodes [m]
    site_r: FloatArray  # (U, 3) site nodes about the centroid at reference [m]
    area: FloatArray  # (U,) [m^2]
    inertia: FloatArray  # (3, 3) sum over plate nodes of |r|^2 I - r r^T [m^2]
    force_r: FloatArray  # (L, 3) force-load nodes about the centroid [m]
    force_dir: FloatArray  # (L, 3) unit
    force_input: NDArray[np.int64]  # (L,)
    moment_axis: FloatArray  # (E, 3) unit
    moment_sign: FloatArray  # (E,)
    moment_input: NDArray[np.int64]  # (E,)
    smoothing_m: float

    @property
    def n_sites(self) -> int:
        return len(self.site_names)

    def inputs(self, **values: float | FloatArray) -> FloatArray:
        """(B, I) input rows from named values (scalars or (B,) arrays; others zero)."""
        unknown = set(values) - set(self.input_names)
        if unknown:
            msg = f'unknown input(s) {sorted(unknown)} (inputs: {list(self.input_names)})'
            raise InputError(msg)
        cols = [np.asarray(values.get(n, 0.0), dtype=float) for n in self.input_names]
        shape = np.broadcast_shapes(*(c.shape for c in cols), (1,))
        return np.stack([np.broadcast_to(c, shape) for c in cols], axis=-1).reshape(-1, len(cols))


@dataclass(frozen=True)
class Curves:
    """Per configuration and site: the normal curve (breakpoints ``x`` [m], slope
    increments ``dk`` [N/m], padded as the core pads them) and the tangential stiffness.
    Shapes (B, U, J) and (B, U)."""

    x: FloatArray
    dk: FloatArray
    kt: FloatArray

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, index: NDArray[np.int64] | slice) -> Curves:
        return Curves(self.x[index], self.dk[index], self.kt[index])

    @staticmethod
    def from_sites(
        normal: Sequence[Sequence[PiecewiseLinear]], tangential_n_per_m: ArrayLike
    ) -> Curves:
        """Curves of B configurations from each site's own curves, without compiling a
        network: ``normal[b][u]`` the force-deflection curve [N, m] of site u (as the core
        holds a site: its layers in series, e.g. :func:`~phrii_sim_node.core.curves.series` of
        layer curves scaled by thickness and area, first breakpoint at zero deflection),
        ``tangential_n_per_m`` (B, U) the linear tangential stiffness [N/m]. Padded as the
        core pads its compiled curves (breakpoints at 1e9 m with no slope change)."""
        kt = np.asarray(tangential_n_per_m, dtype=float)
        n_b = len(normal)
        n_u = len(normal[0]) if n_b else 0
        if n_b == 0 or kt.shape != (n_b, n_u) or any(len(row) != n_u for row in normal):
            msg = (
                f'Curves.from_sites: {n_b} configurations of {n_u} sites need tangential '
                f'stiffnesses of shape ({n_b}, {n_u}), got {kt.shape}'
            )
            raise ConfigError(msg)
        if not (np.all(np.isfinite(kt)) and np.all(kt > 0.0)):
            msg = 'Curves.from_sites: tangential stiffnesses must be positive and finite [N/m]'
            raise ConfigError(msg)
        width = max(len(c.x) for row in normal for c in row)
        x = np.full((n_b, n_u, width), 1e9)
        dk = np.zeros((n_b, n_u, width))
        for b, row in enumerate(normal):
            for i, c in enumerate(row):
                if c.x[0] != 0.0 or c.k[0] <= 0.0:
                    msg = (
                        f'Curves.from_sites: configuration {b} site {i}: a normal curve starts '
                        f'at zero deflection with a positive slope, got x0 = {c.x[0]} m, '
                        f'k0 = {c.k[0]} N/m'
                    )
                    raise ConfigError(msg)
                x[b, i, : len(c.x)] = c.x
                dk[b, i, : len(c.k)] = np.diff(np.asarray(c.k), prepend=0.0)
        return Curves(x, dk, kt)


def geometry(model: Model) -> Geometry:
    """The shared geometry of an interface model, checked to be one the batched path covers
    (one rigid plate on a fixed bone; no straps, bushings, slip, relaxation, thickening;
    linear tangential springs)."""
    reasons = []
    if model.dim != 3:
        msg = f'batched path cannot solve network "{model.network.name}": it is not 3D'
        raise ConfigError(msg)
    if len(model.attachment_names) != 1:
        reasons.append('it needs exactly one attachment (the plate)')
    if len(model.seg_i) or len(model.bush_i):
        reasons.append('it has straps or bushings')
    if any(i >= 0 for i in model.bone_angle_input) or len(model.bone_names) != 1:
        reasons.append('it has a moving bone')
    if np.any(np.isfinite(model.mu)) or np.any(model.km > 0) or np.any(model.thicken_gain > 0):
        reasons.append('it has friction limits, relaxation or thickening')
    if np.any(model.tdk != 0.0):
        reasons.append('a tangential curve is not linear')
    if np.any(np.abs(model.site_normal - np.array([0.0, 1.0, 0.0])) > 1e-12):
        reasons.append('a site normal is not the plate normal +y')
    if reasons:
        msg = f'batched path cannot solve network "{model.network.name}": ' + '; '.join(reasons)
        raise ConfigError(msg)
    ids = model.attachment_nodes[0]
    if set(model.site_node.tolist()) - set(ids.tolist()) or set(model.force_node.tolist()) - set(
        ids.tolist()
    ):
        name = model.network.name
        msg = f'batched path: every site and force node of "{name}" must be on the plate'
        raise ConfigError(msg)
    P = model.q_ref.reshape(-1, 3)
    centroid = P[ids].mean(axis=0)
    r = P[ids] - centroid
    inertia = (r * r).sum() * np.eye(3) - r.T @ r
    axis = (
        model.moment_axis / np.linalg.norm(model.moment_axis, axis=1, keepdims=True)
        if len(model.moment_axis)
        else np.zeros((0, 3))
    )
    return Geometry(
        input_names=model.input_names,
        site_names=model.site_names,
        centroid_m=centroid,
        site_r=P[model.site_node] - centroid,
        area=model.site_area.copy(),
        inertia=inertia,
        force_r=P[model.force_node] - centroid,
        force_dir=model.force_dir.copy(),
        force_input=model.force_input.copy(),
        moment_axis=axis,
        moment_sign=model.moment_sign.copy(),
        moment_input=model.moment_input.copy(),
        smoothing_m=model.smoothing,
    )


def curves(models: list[Model]) -> Curves:
    """Stack the compiled normal and tangential curves of models of one geometry."""
    if not models:
        msg = 'curves() needs at least one model'
        raise ConfigError(msg)
    width = max(m.nx.shape[1] for m in models)
    n_sites = models[0].n_sites
    x = np.full((len(models), n_sites, width), 1e9)
    dk = np.zeros((len(models), n_sites, width))
    for b, m in enumerate(models):
        if m.n_sites != n_sites:
            msg = f'curves(): model {b} has {m.n_sites} sites, the first {n_sites}'
            raise ConfigError(msg)
        x[b, :, : m.nx.shape[1]] = m.nx
        dk[b, :, : m.ndk.shape[1]] = m.ndk
    return Curves(x, dk, np.stack([m.tk0 for m in models]))


@dataclass(frozen=True)
class BatchResult:
    """Equilibria of a batch (B configurations, U sites)."""

    translation: FloatArray  # (B, 3) centroid displacement [m]
    rotation: FloatArray  # (B, 3, 3) plate rotation matrix
    normal_force: FloatArray  # (B, U) [N], >= 0
    pressure: FloatArray  # (B, U) [Pa]
    delta: FloatArray  # (B, U) normal compression [m]
    iterations: NDArray[np.int64]  # (B,)
    converged: BoolArray  # (B,)

    @property
    def peak_pressure(self) -> FloatArray:
        """(B,) [Pa]"""
        return np.asarray(self.pressure.max(axis=1))

    @property
    def rotation_vector(self) -> FloatArray:
        """(B, 3) [rad] (axis times angle)."""
        return _log(self.rotation)

    def displacement(self, geom: Geometry, points_m: FloatArray) -> FloatArray:
        """(B, P, 3) [m] displacement of plate points given at reference (P, 3) [m]."""
        r = np.asarray(points_m, dtype=float) - geom.centroid_m
        moved = np.einsum('bij,pj->bpi', self.rotation, r)
        return np.asarray(self.translation[:, None, :] + moved - r[None])


# ---------------------------------------------------------------- batch-last (SoA) algebra
# Inside the solver every per-configuration quantity keeps the batch on its LAST axis:
# vectors (3, B), matrices (3, 3, B), per-site values (U, B). Each component is then one
# contiguous row, 3x3 algebra is a handful of whole-row operations, and every sum over
# sites is one (U, k)^T (U, B) matrix product.


def _mv(M: FloatArray, v: FloatArray) -> FloatArray:
    """(3, 3, B) x (3, B) -> (3, B)."""
    return np.asarray(M[:, 0] * v[0] + M[:, 1] * v[1] + M[:, 2] * v[2])


def _mm(A: FloatArray, C: FloatArray) -> FloatArray:
    """(3, 3, B) x (3, 3, B) -> (3, 3, B)."""
    return np.asarray(
        A[:, 0, None] * C[None, 0] + A[:, 1, None] * C[None, 1] + A[:, 2, None] * C[None, 2]
    )


def _exp_t(phi: FloatArray) -> FloatArray:
    """Rodrigues: (3, B) rotation vectors -> (3, 3, B), R = I + a [phi]x + b [phi]x^2."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    th = np.sqrt(th2)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    out = (b * phi)[:, None] * phi[None]  # [phi]x^2 = phi phi^T - |phi|^2 I
    d = 1.0 - b * th2
    out[0, 0] += d
    out[1, 1] += d
    out[2, 2] += d
    ap = a * phi
    out[0, 1] -= ap[2]
    out[1, 0] += ap[2]
    out[0, 2] += ap[1]
    out[2, 0] -= ap[1]
    out[1, 2] -= ap[0]
    out[2, 1] += ap[0]
    return np.asarray(out)


def rotation_matrix(phi: FloatArray) -> FloatArray:
    """(B, 3) rotation vectors [rad] -> (B, 3, 3) rotation matrices."""
    return np.ascontiguousarray(_exp_t(np.asarray(phi, dtype=float).T).transpose(2, 0, 1))


def _log(R: FloatArray) -> FloatArray:
    """(B, 3, 3) -> (B, 3) rotation vectors (angles below pi)."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    s = np.sin(th)
    f = np.where(th < 1e-8, 0.5 + th**2 / 12.0, th / (2.0 * np.where(th < 1e-8, 1.0, s)))
    return np.asarray(f[:, None] * w)


@dataclass(frozen=True)
class _Shared:
    """Constants of the geometry in the solver's forms."""

    r: FloatArray  # (U, 3) site offsets
    r1: FloatArray  # (U, 4) offsets and a column of ones: r1^T fn = (sum fn r, sum fn)
    rr: FloatArray  # (U, 6) the unique entries of r r^T (xx, yy, zz, xy, xz, yz)
    inertia: FloatArray  # (3, 3)
    axes: FloatArray  # (E, 3)
    load_xz: bool  # some force load has a tangential (x or z) component
    w: float  # smoothing half-width [m]
    length: float  # plate size for the moment norm [m]


_EY = np.array([0.0, 1.0, 0.0])
_SYM = ((0, 3, 4), (3, 1, 5), (4, 5, 2))  # (6, B) unique entries -> 3 x 3 positions


def _sym(v: FloatArray) -> FloatArray:
    """(6, B) unique entries (xx, yy, zz, xy, xz, yz) -> symmetric (3, 3, B)."""
    return np.asarray(v[np.array(_SYM)])


def _shared(geom: Geometry) -> _Shared:
    r = geom.site_r
    rr = np.stack(
        [
            r[:, 0] ** 2,
            r[:, 1] ** 2,
            r[:, 2] ** 2,
            r[:, 0] * r[:, 1],
            r[:, 0] * r[:, 2],
            r[:, 1] * r[:, 2],
        ],
        1,
    )
    return _Shared(
        r=r,
        r1=np.concatenate([r, np.ones((len(r), 1))], 1),
        rr=rr,
        inertia=geom.inertia,
        axes=geom.moment_axis,
        load_xz=bool(np.any(geom.force_dir[:, [0, 2]] != 0.0)),
        w=geom.smoothing_m,
        length=float(np.abs(r).max()) or 1.0,
    )


class _Sys:
    """Per configuration (batch last), packed in one (K, B) array so that a subset is one
    gather: the normal curves, either one slope ``k`` (U, B) from zero deflection or
    breakpoints ``x`` and slope increments ``dk`` (J, U, B); the tangential springs' sums
    over sites with every spring engaged (kts (B,), ktr = sum kt r (3, B), ktrr = sum kt
    r r^T (3, 3, B): what a member in firm contact uses) and the member's row ``member``
    in ``kt_all`` (B0, U), the springs' slopes of the chunk it was made for, unpacked only
    for members with a site near lift-off (the core's shear gate); the loads: their
    total force (3, B), ``g`` (3, 3, B) with ``g[k] = sum_l u_l dir_lk r_l`` (their moment is
    ``sum_k (R g[k]) x e_k``), the couples ``tau`` (E, B); the residual's scale (B,)
    (1 + the loads)."""

    def __init__(
        self, data: FloatArray, n_sites: int, n_j: int, n_e: int, kt_all: FloatArray
    ) -> None:
        self.data, self.shape, self.kt_all = data, (n_sites, n_j, n_e), kt_all
        B = data.shape[1]
        o = 0

        def rows(n: int, *shape: int) -> FloatArray:
            nonlocal o
            o += n
            return np.asarray(data[o - n : o].reshape(*shape, B))

        self.k: FloatArray | None = rows(n_sites, n_sites) if n_j == 0 else None
        self.x: FloatArray | None = rows(n_j * n_sites, n_j, n_sites) if n_j else None
        self.dk: FloatArray | None = rows(n_j * n_sites, n_j, n_sites) if n_j else None
        self.member = rows(1)
        self.kts = rows(1)
        self.ktr = rows(3, 3)
        self.ktrr = rows(9, 3, 3)
        self.fl = rows(3, 3)
        self.g = rows(9, 3, 3)
        self.tau = rows(n_e, n_e)
        self.scale = rows(1)

    def __len__(self) -> int:
        return int(self.data.shape[1])

    def take(self, i: NDArray[np.int64] | slice) -> _Sys:
        return _Sys(np.ascontiguousarray(self.data[:, i]), *self.shape, self.kt_all)

    @staticmethod
    def make(geom: Geometry, sh: _Shared, cv: Curves, u: FloatArray) -> _Sys:
        linear = cv.x.shape[2] == 1 and not np.any(cv.x)
        n_u, n_j, n_e = geom.n_sites, 0 if linear else cv.x.shape[2], len(geom.moment_axis)
        kt = np.ascontiguousarray(cv.kt.T)  # (U, B)
        uf = u[:, geom.force_input].T  # (L, B)
        fl = geom.force_dir.T @ uf  # (3, B)
        # g[k, j] = sum_l dir_lk r_lj u_l
        g = (geom.force_dir[:, :, None] * geom.force_r[:, None, :]).reshape(-1, 9).T @ uf
        scale = 1.0 + np.abs(uf).sum(0) + np.abs(u[:, geom.moment_input]).sum(1) / sh.length
        parts = (
            [cv.dk[:, :, 0].T]
            if linear
            else [
                cv.x.transpose(2, 1, 0).reshape(-1, len(u)),
                cv.dk.transpose(2, 1, 0).reshape(-1, len(u)),
            ]
        )
        parts += [
            np.arange(len(u), dtype=float)[None],
            kt.sum(0)[None],
            sh.r.T @ kt,
            _sym(sh.rr.T @ kt).reshape(9, -1),
            fl,
            g,
            geom.moment_sign[:, None] * u[:, geom.moment_input].T,
            scale[None],
        ]
        return _Sys(np.concatenate(parts), n_u, n_j, n_e, np.ascontiguousarray(cv.kt))


@dataclass
class _Point:
    """A state (c (3, B), R (3, 3, B)) and what its residual computed that its Jacobian
    reuses: compressions and normal forces (U, B), the engaged tangential springs' sums
    (kt (B,), Krr (3, 3, B)), R Kr (3, B), R w (3, B), R Krr (3, 3, B), the couples'
    R^T a (E, 3, B), I a (E, 3, B), a^T I a (E, B), the tangential
    loads' R g_x, R g_z (3, B) (empty without them)."""

    c: FloatArray
    R: FloatArray
    delta: FloatArray
    fn: FloatArray
    kt: FloatArray
    ktrr: FloatArray
    RKr: FloatArray
    Rw: FloatArray
    X: FloatArray
    b: FloatArray
    Ia: FloatArray
    sa: FloatArray
    gxz: FloatArray

    def take(self, i: NDArray[np.int64]) -> _Point:
        return _Point(*(np.ascontiguousarray(a[..., i]) for a in self.fields()))

    def put(self, i: NDArray[np.int64], other: _Point) -> None:
        for a, o in zip(self.fields(), other.fields(), strict=True):
            a[..., i] = o

    def fields(self) -> tuple[FloatArray, ...]:
        return (
            self.c,
            self.R,
            self.delta,
            self.fn,
            self.kt,
            self.ktrr,
            self.RKr,
            self.Rw,
            self.X,
            self.b,
            self.Ia,
            self.sa,
            self.gxz,
        )


def _residual(sh: _Shared, s: _Sys, c: FloatArray, R: FloatArray) -> tuple[FloatArray, _Point]:
    """Net force and moment (about the centroid) on the plate, (6, B), at translation
    ``c`` (3, B) [m] and rotation ``R`` (3, 3, B), and the point for :func:`_jacobian`.

    Site u at reference offset r moves by ``d = c + R r - r`` (compression ``-d_y``) and
    pushes the plate with ``f = fn(delta) e_y - kt P d`` (P: projection on the tangent
    plane). With rho = R r, the moment is sum rho x f: the normal forces give
    ``(R sum fn r) x e_y``; the tangential springs ``-(R Kr) x P c + (R Krr (R^T e_y -
    e_y)) x e_y + axial(R Krr)`` (Kr = sum kt r, Krr = sum kt r r^T); the force loads
    ``sum_k (R g_k) x e_k``; the core's couple ``tau I a / (a^T I a)`` with I = R I0 R^T
    the plate nodes' inertia-like tensor.
    """
    w = sh.w
    B = len(s)
    v = np.empty((4, B))
    np.subtract(_EY[:, None], R[1], out=v[:3])  # e_y - R^T e_y
    np.negative(c[1], out=v[3])
    delta = sh.r1 @ v  # r_y - r . R^T e_y - c_y, (U, B)
    if s.k is not None:  # one slope from zero deflection: no breakpoint axis
        fn = s.k * ramp(delta, w)  # the core's ramp (lift-off below -w)
    else:
        assert s.x is not None and s.dk is not None
        # the core's curves; the core's check: no tension (lift-off)
        fn = lift_off(*normal_curve(delta, s.x, s.dk, w, axis=0))[0]
    A = sh.r1.T @ fn  # sum fn r (3), sum fn
    # the core's law: a lifted site's tangential spring is released (the gate's slope,
    # nonzero only inside the +-w lift-off band, is :func:`_gate_step`'s). A member with
    # every site compressed past the band has every spring engaged (gate 1): the constant
    # sums; the gate is evaluated on the other members only
    kt, ktr, ktrr = s.kts, s.ktr, s.ktrr
    loose = np.flatnonzero(delta.min(0) < w)
    if len(loose):
        gate, _ = shear_gate(np.take(delta, loose, 1), np.take(fn, loose, 1) > 0.0, w)
        kte = s.kt_all[s.member[loose].astype(np.int64)].T * gate
        kt, ktr, ktrr = kt.copy(), ktr.copy(), ktrr.copy()
        kt[loose] = kte.sum(0)
        ktr[:, loose] = sh.r.T @ kte  # sum kt r
        ktrr[:, :, loose] = _sym(sh.rr.T @ kte)  # sum kt r r^T
    RKr = _mv(R, ktr)
    res = np.empty((6, B))
    res[0:3:2] = s.fl[0:3:2] + ktr[0:3:2] - RKr[0:3:2] - kt * c[0:3:2]
    res[1] = s.fl[1] + A[3]
    Rw = _mv(R, A[:3] + s.g[1] - _mv(ktrr, v[:3]))
    X = _mm(R, ktrr)  # R Krr
    res[3] = X[1, 2] - X[2, 1] - Rw[2] - RKr[1] * c[2]
    res[4] = X[2, 0] - X[0, 2] + RKr[0] * c[2] - RKr[2] * c[0]
    res[5] = X[0, 1] - X[1, 0] + Rw[0] + RKr[1] * c[0]
    gxz = np.empty((0, B))
    if sh.load_xz:
        gxz = np.concatenate([_mv(R, s.g[0]), _mv(R, s.g[2])])  # (R g_x) x e_x + (R g_z) x e_z
        res[3] += gxz[4]
        res[4] += gxz[2] - gxz[3]
        res[5] -= gxz[1]
    b = np.tensordot(sh.axes, R, axes=(1, 0))  # R^T a, (E, 3, B)
    h = sh.inertia @ b  # I0 R^T a
    sa = (b * h).sum(1)  # a^T I a, (E, B)
    Ia = np.stack([_mv(R, he) for he in h]) if len(h) else h  # I a, (E, 3, B)
    if len(h):
        res[3:] += (s.tau[:, None] / sa[:, None] * Ia).sum(0)
    return res, _Point(c, R, delta, fn, kt, ktrr, RKr, Rw, X, b, Ia, sa, gxz)


@dataclass
class _Jac:
    """The residual's Jacobian with respect to (translation, left rotation increment) in
    the parts its structure leaves: the translation block is diag(-kt, -kn, -kt); the
    force rows' rotation block ``cp`` has six entries, from R Kr and Rn = R sum kn r
    (3, B each); the moment rows' translation block is ``cp`` transposed; ``pp`` (3, 3, B)
    the rotation block."""

    kt: FloatArray
    kn: FloatArray
    RKr: FloatArray
    Rn: FloatArray
    pp: FloatArray

    def cp(self, i: NDArray[np.int64] | slice = slice(None)) -> FloatArray:
        z, a, n = np.zeros_like(self.kt[i]), self.RKr[:, i], self.Rn[:, i]
        return np.array([[z, -a[2], a[1]], [n[2], z, -n[0]], [-a[1], a[0], z]])

    def full(self, i: NDArray[np.int64] | slice = slice(None)) -> FloatArray:
        """(6, 6, n) for members ``i`` (all by default)."""
        kt, kn, pp = self.kt[i], self.kn[i], self.pp[..., i]
        J = np.zeros((6, 6, len(kt)))
        J[0, 0] = J[2, 2] = -kt
        J[1, 1] = -kn
        cp = self.cp(i)
        J[:3, 3:] = cp
        J[3:, :3] = cp.transpose(1, 0, 2)
        J[3:, 3:] = pp
        return J


def _jacobian(sh: _Shared, s: _Sys, pt: _Point) -> _Jac:
    """The residual's Jacobian at a point :func:`_residual` evaluated. Derivatives:
    d rho = dphi x rho, d(R^T e_y) = R^T (e_y x dphi), dI = [dphi]x I - I [dphi]x."""
    w = sh.w
    c, R, delta, RKr, Rw, X = pt.c, pt.R, pt.delta, pt.RKr, pt.Rw, pt.X
    B = len(s)
    R0, R2 = R[0], R[2]
    if s.k is not None:
        kn = s.k * ramp_slope(delta, w)
    else:
        assert s.x is not None and s.dk is not None
        kn = lift_off(*normal_curve(delta, s.x, s.dk, w, axis=0))[1]
    An = sh.r1.T @ kn  # sum kn r (3), sum kn
    D = _sym(sh.rr.T @ kn)
    D -= pt.ktrr  # sum (kn - kt) r r^T
    Rn = _mv(R, An[:3])
    DR0, DR2 = _mv(D, R0), _mv(D, R2)
    Qxz = (R2 * DR0).sum(0)  # (R D R^T)_xz
    # moment rows: axial(R Krr), -(R Kr) x P c, (R w) x e_y
    Jr = X.copy()
    diag = (RKr[0] * c[0] + RKr[2] * c[2]) - (X[0, 0] + X[1, 1] + X[2, 2])
    Jr[0, 0] += diag - Rw[1] - (R2 * DR2).sum(0)
    Jr[1, 1] += diag
    Jr[2, 2] += diag - Rw[1] - (R0 * DR0).sum(0)
    Jr[0, 1] += Rw[0]
    Jr[2, 1] += Rw[2]
    Jr[0, 2] += Qxz
    Jr[2, 0] += Qxz
    Jr[:, 0] -= RKr * c[0]
    Jr[:, 2] -= RKr * c[2]
    if sh.load_xz:
        for k, gk in ((0, pt.gxz[:3]), (2, pt.gxz[3:])):
            Jr[:, k] += gk
            for i in range(3):
                Jr[i, i] -= gk[k]
    for e, a in enumerate(sh.axes):
        # d(I a) = -[I a]x dphi + N dphi, N = R I0 [R^T a]x R^T: N e_j = R I0 (b x R^T e_j)
        be, ia, se = pt.b[e], pt.Ia[e], pt.sa[e]
        V = np.empty((3, 3, B))  # V[j] = b x (row j of R)
        V[:, 0] = be[1] * R[:, 2] - be[2] * R[:, 1]
        V[:, 1] = be[2] * R[:, 0] - be[0] * R[:, 2]
        V[:, 2] = be[0] * R[:, 1] - be[1] * R[:, 0]
        N = _mm(R, (sh.inertia @ V).transpose(1, 0, 2))
        N[0, 1] += ia[2]  # - [I a]x
        N[0, 2] -= ia[1]
        N[1, 0] -= ia[2]
        N[1, 2] += ia[0]
        N[2, 0] += ia[1]
        N[2, 1] -= ia[0]
        ds = 2.0 * np.stack(  # d(a^T I a) = 2 (I a x a) . dphi
            [ia[1] * a[2] - ia[2] * a[1], ia[2] * a[0] - ia[0] * a[2], ia[0] * a[1] - ia[1] * a[0]]
        )
        ts = s.tau[e] / se
        N *= ts
        N -= (ts / se) * ia[:, None] * ds[None]
        Jr += N
    return _Jac(pt.kt, An[3], RKr, Rn, Jr)


def _solve3(A: FloatArray, b: FloatArray) -> FloatArray:
    """(3, 3, B) x = (3, B) by cofactors (NaN where singular)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    inv = np.empty_like(A)
    inv[0, 0], inv[1, 0], inv[2, 0] = c00, c01, c02
    inv[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    inv[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    inv[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    inv[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    inv[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    inv[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.asarray(_mv(inv, b) / det)


def _newton_step(jac: _Jac, res: FloatArray) -> FloatArray:
    """Solve J step = -res (6, B). The translation block D = -diag(kt, kn, kt) is
    eliminated: with W = -D^-1 and C the force rows' rotation block, the rotation step
    solves (pp + C^T W C) dphi = -res_p - C^T W res_c (a 3 x 3 solve by cofactors), and
    dc = W (res_c + C dphi). Non-finite where J is singular."""
    a, n = jac.RKr, jac.Rn
    with np.errstate(divide='ignore', invalid='ignore'):
        wt, wn = 1.0 / jac.kt, 1.0 / jac.kn
        S = jac.pp
        S[0, 0] += n[2] * n[2] * wn + a[1] * a[1] * wt
        S[1, 1] += (a[0] * a[0] + a[2] * a[2]) * wt
        S[2, 2] += n[0] * n[0] * wn + a[1] * a[1] * wt
        for i, j, m in (
            (0, 1, -a[0] * a[1] * wt),
            (0, 2, -n[0] * n[2] * wn),
            (1, 2, -a[1] * a[2] * wt),
        ):
            S[i, j] += m
            S[j, i] += m
        q0, q1, q2 = res[0] * wt, res[1] * wn, res[2] * wt
        rhs = np.empty((3, len(wt)))
        rhs[0] = a[1] * q2 - n[2] * q1 - res[3]
        rhs[1] = a[2] * q0 - a[0] * q2 - res[4]
        rhs[2] = n[0] * q1 - a[1] * q0 - res[5]
        dphi = _solve3(S, rhs)
        step = np.empty((6, len(wt)))
        step[0] = (res[0] + a[1] * dphi[2] - a[2] * dphi[1]) * wt
        step[1] = (res[1] + n[2] * dphi[0] - n[0] * dphi[2]) * wn
        step[2] = (res[2] + a[0] * dphi[1] - a[1] * dphi[0]) * wt
        step[3:] = dphi
    return step


def _gate_step(
    sh: _Shared, s: _Sys, pt: _Point, jac: _Jac, res: FloatArray
) -> tuple[NDArray[np.int64], FloatArray]:
    """The members (n,) with a site inside the lift-off band and their Newton steps
    (6, n), where the shear gate's slope dg (the core's :func:`shear_gate`) adds to
    the Jacobian: the site's tangential force ``f = -kt g(delta) P d`` moves with its
    compression as ``a = -kt dg P d`` (force) and ``rho x a`` (moment), and ``delta`` with
    the state as ``b = (0, -1, 0, rho_z, 0, -rho_x)``; one rank-one term ``a b^T`` per such
    site on the structured Jacobian, solved in full (6 x 6) for those few members. Without
    it Newton converges only linearly while a site sits in the band."""
    w = sh.w
    near = np.flatnonzero(pt.delta.min(0) < w)  # members with a site near lift-off
    d_near = np.take(pt.delta, near, 1)
    iu, jb = np.nonzero((np.abs(d_near) < w) & (np.take(pt.fn, near, 1) > 0.0))
    if not len(iu):
        return iu, np.zeros((6, 0))
    ib = near[jb]
    _, dg = shear_gate(pt.delta[iu, ib], pt.fn[iu, ib] > 0.0, w)
    r = sh.r[iu].T  # (3, n)
    rho = _mv(pt.R[:, :, ib], r)
    d = pt.c[:, ib] + rho - r
    a = np.zeros((6, len(iu)))
    a[0:3:2] = -(s.kt_all[s.member[ib].astype(np.int64), iu] * dg) * d[0:3:2]
    a[3:] = np.cross(rho, a[:3], axis=0)
    b = np.zeros((6, len(iu)))
    b[1], b[3], b[5] = -1.0, rho[2], -rho[0]
    members, pos = np.unique(ib, return_inverse=True)
    J = jac.full(members).transpose(2, 0, 1)  # (m, 6, 6)
    np.add.at(J, pos, a.T[:, :, None] * b.T[:, None, :])
    try:
        steps = np.linalg.solve(J, -res[:, members].T[..., None])[..., 0].T
        return members.astype(np.int64), np.asarray(steps, dtype=np.float64)
    except np.linalg.LinAlgError:  # a singular member among them: none tried
        return members[:0], np.zeros((6, 0))


def _norm(res: FloatArray, length: float) -> FloatArray:
    return np.asarray(np.maximum(np.abs(res[:3]).max(0), np.abs(res[3:]).max(0) / length))


#: configurations solved together (batch-last rows of this length)
CHUNK = 8192
#: Newton iterations per member: on the bench's 10^5-configuration sweep every member with
#: an equilibrium converges within 16, and those without one stall within 16
MAX_ITER = 40


def solve(
    geom: Geometry,
    cv: Curves,
    u: FloatArray,
    guess: BatchResult | None = None,
    tol: float = 1e-12,
    max_iter: int = MAX_ITER,
    strict: bool = False,
    compiled: bool | None = None,
) -> BatchResult:
    """Equilibria of a batch: curves ``cv`` (B configurations) under inputs ``u`` (B, I).

    Newton on the plate's six coordinates (with the shear gate's slope where a site is in
    the lift-off band) with a bounded backtracking line search per member, warm-started
    from ``guess`` where it converged (else from the plate pressed evenly by the net normal
    load). ``tol`` bounds the net force [N] and the net moment over the plate's size [N],
    relative to the load. Members without an equilibrium (the load tips the plate off its
    points, or pulls it away) come back with ``converged`` False and NaN fields; with
    ``strict`` a :class:`SolverError` says which. ``compiled`` (default: where built) runs
    the same iteration per member in C (:func:`~phrii_sim_node.core.kernel.plate_batch`);
    False keeps this module's numpy reference.
    """
    u = np.asarray(u, dtype=float)
    B = len(cv)
    if u.shape != (B, len(geom.input_names)):
        names = list(geom.input_names)
        msg = f'inputs need shape ({B}, {len(names)}) for {names}, got {u.shape}'
        raise InputError(msg)
    if not np.all(np.isfinite(u)):
        msg = 'inputs are not all finite'
        raise InputError(msg)
    sh = _shared(geom)
    # state, batch first; members without an equilibrium end NaN
    c = np.zeros((B, 3))
    # start pressed evenly: every site on its first slope, not inside the lift-off blend
    press = (u[:, geom.force_input] * geom.force_dir[None, :, 1]).sum(1)
    k0 = cv.dk[:, :, 0].sum(1)
    c[:, 1] = np.where(press < 0.0, press / np.maximum(k0, 1e-300), 0.0)
    R = np.zeros((B, 3, 3))
    R[:, 0, 0] = R[:, 1, 1] = R[:, 2, 2] = 1.0
    if guess is not None and guess.converged.shape == (B,):
        ok = guess.converged
        c[ok], R[ok] = guess.translation[ok], guess.rotation[ok]
    fn = np.empty((B, geom.n_sites))  # written where converged, NaN elsewhere at the end
    delta = np.empty((B, geom.n_sites))
    iterations = np.zeros(B, dtype=np.int64)
    converged = np.zeros(B, dtype=bool)
    stalled = np.zeros(B, dtype=bool)
    # rounds of a few iterations over chunks (the first over contiguous slices); the members
    # still iterating after a round are gathered into fewer chunks, so the slow tail does not
    # pay per-call overhead per chunk
    # members whose loads no placement of the normal forces on the points can balance
    # (tipped off or pulled away) are answered at once
    hopeless = _unsupportable(geom, u)
    stalled |= hopeless
    pending: NDArray[np.int64] | None = np.flatnonzero(~hopeless) if hopeless.any() else None
    in_c = kernel.plate_batch_available(geom.n_sites)
    if compiled and not in_c:
        msg = (
            f'batched solve: compiled=True, but the C kernel with plate_batch is not built or '
            f'does not take {geom.n_sites} sites (at most {kernel.PLATE_MAX_SITES})'
        )
        raise ConfigError(msg)
    if in_c if compiled is None else compiled:
        at = np.arange(B) if pending is None else pending
        iterations, status = _solve_compiled(geom, sh, cv, u, at, (c, R, fn, delta), tol, max_iter)
        converged = status == 1
        pending = at[:0]
    while pending is None or len(pending):
        n = B if pending is None else len(pending)
        left = max_iter - (0 if pending is None else int(iterations[pending].max()))
        # once the members still iterating fit in one chunk, gathering them again gains
        # nothing (a chunk drops its converged members itself): they run to the end
        budget = left if n <= CHUNK else min(ROUND, left)
        for k in range(0, n, CHUNK):
            idx: slice | NDArray[np.int64] = (
                slice(k, min(k + CHUNK, B)) if pending is None else pending[k : k + CHUNK]
            )
            sub = _Sys.make(geom, sh, cv.take(idx), u[idx])
            part = _solve_chunk(sh, sub, c[idx].T, R[idx].transpose(1, 2, 0), tol, budget)
            c[idx], R[idx] = part.c.T, part.R.transpose(2, 0, 1)
            done = np.flatnonzero(part.converged)
            at = np.arange(B)[idx][done]
            fn[at], delta[at] = part.fn[:, done].T, part.delta[:, done].T
            iterations[idx] += part.iterations
            converged[idx], stalled[idx] = part.converged, part.stalled
        pending = np.flatnonzero(~converged & ~stalled & (iterations < max_iter))
    for a in (c, R, fn, delta):
        a[~converged] = np.nan
    out = BatchResult(
        translation=c,
        rotation=R,
        normal_force=fn,
        pressure=fn / geom.area[None],
        delta=delta,
        iterations=iterations,
        converged=converged,
    )
    if strict and not np.all(out.converged):
        idx = np.flatnonzero(~out.converged)
        msg = (
            f'batched steady state did not converge for {len(idx)} of {B} configurations '
            f'(first: {idx[:5].tolist()}): no equilibrium with the plate on its points'
        )
        raise SolverError(msg)
    return out


def _solve_compiled(
    geom: Geometry,
    sh: _Shared,
    cv: Curves,
    u: FloatArray,
    active: NDArray[np.int64],
    state: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    tol: float,
    max_iter: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """:func:`_solve_chunk`'s iteration per member in C for the ``active`` members, in place
    on ``state`` (c, R, fn, delta batch first), with the curves and loads batch first as
    :meth:`_Sys.make` forms them. Returns iterations and status (1 converged)."""
    uf = u[:, geom.force_input]  # (B, L)
    moments = u[:, geom.moment_input]  # (B, E)
    loads = np.empty((len(u), 13 + len(sh.axes)))
    loads[:, :3] = np.einsum('bl,lk->bk', uf, geom.force_dir)
    dr = geom.force_dir[:, :, None] * geom.force_r[:, None, :]  # g[k, j] = sum dir_lk r_lj u_l
    loads[:, 3:12] = np.einsum('bl,lm->bm', uf, dr.reshape(-1, 9))
    loads[:, 12:-1] = geom.moment_sign[None, :] * moments
    loads[:, -1] = 1.0 + np.abs(uf).sum(1) + np.abs(moments).sum(1) / sh.length
    shared = np.concatenate(
        [
            [sh.w, tol, sh.length, math.cos(MAX_TILT_RAD)],
            sh.r.ravel(),
            sh.inertia.ravel(),
            sh.axes.ravel(),
        ]
    )
    # a one-slope pad (x = 0) goes through the breakpoint sum too: the same values as k ramp
    sizes = (geom.n_sites, cv.x.shape[2], len(sh.axes), max_iter)
    return kernel.plate_batch(shared, sizes, (cv.x, cv.dk, cv.kt), loads, active, state)


def _unsupportable(geom: Geometry, u: FloatArray) -> BoolArray:
    """(B,) members with no equilibrium by statics alone: the points carry normal forces
    only (a lifted point no shear; the in-plane springs add no moment about in-plane
    axes), so the loads' net normal force must press and the centre of pressure their
    moment asks for must lie within the points' extent (with 5% margin for the points'
    small out-of-plane offsets)."""
    p0 = geom.site_r.mean(axis=0)  # moments about the points' plane, where their shear has no arm
    uf = u[:, geom.force_input]  # (B, L)
    force = uf @ geom.force_dir  # (B, 3)
    moment = uf @ np.cross(geom.force_r - p0, geom.force_dir)  # (B, 3)
    for e, a in enumerate(geom.moment_axis):  # the core's couple: tau I a / (a^T I a)
        ia = geom.inertia @ a
        tau = geom.moment_sign[e] * u[:, geom.moment_input[e]]
        moment += (tau / float(a @ ia))[:, None] * ia[None, :]
    press = -force[:, 1]
    reach_x = 1.05 * float(np.abs(geom.site_r[:, 0] - p0[0]).max())
    reach_z = 1.05 * float(np.abs(geom.site_r[:, 2] - p0[2]).max())
    # normal forces fn at (x, z) give the moment (-z fn, 0, x fn)
    return np.asarray(
        (press <= 0.0)
        | (np.abs(moment[:, 2]) > press * reach_x)
        | (np.abs(moment[:, 0]) > press * reach_z)
    )


#: Newton iterations per round of :func:`solve`
ROUND = 3
#: rotation [rad] past which a plate has tipped off the dorsum (as the live node's
#: max_rotation_deg default: the lumped units do not describe it any more)
MAX_TILT_RAD = math.radians(30.0)
#: the line search halves a Newton step at most 6 times (to 1.6 %), grouped into the calls
#: that evaluate them together; a member whose residual falls at none of them, along
#: Newton's step and along the structured one, would only crawl, sliding or tipping away
#: with no equilibrium in reach, and is stalled. On the bench's 10^5-configuration sweep
#: every member that converged with 20 halvings and 4 crawling iterations allowed (and no
#: gate slope) converges, to the same state (pressures to 6e-12), and 10 more that did not
#: (the general solver confirms them, 9 with Newton alone and 1 with its fall-backs)
_HALVINGS = ((1,), (2, 3, 4, 5, 6))


@dataclass
class _Chunk:
    c: FloatArray  # (3, B)
    R: FloatArray  # (3, 3, B)
    fn: FloatArray  # (U, B) where converged
    delta: FloatArray  # (U, B) where converged
    iterations: NDArray[np.int64]  # (B,)
    converged: BoolArray  # (B,)
    stalled: BoolArray  # (B,) no step improves: no equilibrium reachable


def _search(
    sh: _Shared,
    sub: _Sys,
    pt: _Point,
    nrm: FloatArray,
    idx: NDArray[np.int64],
    steps: FloatArray,
) -> tuple[NDArray[np.int64], _Point, FloatArray, FloatArray]:
    """Backtracking for members ``idx`` along ``steps`` (6, n) from ``pt``: each step
    halved (to 2^-HALVINGS) until the residual falls below ``nrm``, several halvings
    evaluated in one call. Returns the positions in ``idx`` that found one, with the point,
    residual and norm at the longest such step."""
    found = np.zeros(0, dtype=np.int64)
    parts: list[tuple[NDArray[np.int64], _Point, FloatArray, FloatArray]] = []
    left = np.arange(len(idx))
    for ks in _HALVINGS:
        if not len(left):
            break
        n_p = len(left)
        col = np.tile(idx[left], len(ks))
        al = np.repeat(0.5 ** np.asarray(ks, dtype=float), n_p)
        st = np.tile(steps[:, left], len(ks))
        c_t = pt.c[:, col] + al * st[:3]
        R_t = _mm(_exp_t(al * st[3:]), pt.R[:, :, col])
        r_t, pt_t = _residual(sh, sub.take(col), c_t, R_t)
        n_t = _norm(r_t, sh.length)
        ok = (n_t < nrm[col]).reshape(len(ks), n_p)
        has = ok.any(0)
        first = np.argmax(ok, axis=0)[has] * n_p + np.flatnonzero(has)  # longest step
        parts.append((left[has], pt_t.take(first), r_t[:, first], n_t[first]))
        left = left[~has]
    if not parts:
        return found, _Point(*(a[..., :0] for a in pt.fields())), np.zeros((6, 0)), nrm[:0]
    found = np.concatenate([p[0] for p in parts])
    fields = [np.concatenate(f, axis=-1) for f in zip(*(p[1].fields() for p in parts), strict=True)]
    return (
        found,
        _Point(*fields),
        np.concatenate([p[2] for p in parts], axis=1),
        np.concatenate([p[3] for p in parts]),
    )


def _solve_chunk(
    sh: _Shared,
    sub: _Sys,
    c: FloatArray,
    R: FloatArray,
    tol: float,
    max_iter: int,
) -> _Chunk:
    """Up to ``max_iter`` Newton iterations from (c, R). The Jacobian is computed only
    where a step is taken; members leave the working set when they converge or stall."""
    B = len(sub)
    out = _Chunk(
        np.empty((3, B)),
        np.empty((3, 3, B)),
        np.empty((sh.r.shape[0], B)),
        np.empty((sh.r.shape[0], B)),
        np.zeros(B, dtype=np.int64),
        np.zeros(B, dtype=bool),
        np.zeros(B, dtype=bool),
    )
    length = sh.length

    def leave(i: NDArray[np.int64], pt: _Point) -> None:
        out.c[:, act[i]], out.R[:, :, act[i]] = pt.c[:, i], pt.R[:, :, i]

    act = np.arange(B)
    res, pt = _residual(sh, sub, np.ascontiguousarray(c), np.ascontiguousarray(R))
    nrm = _norm(res, length)
    scale = sub.scale
    for it in range(max_iter + 1):
        conv = nrm <= tol * scale
        if conv.any():
            i = np.flatnonzero(conv)
            leave(i, pt)
            out.fn[:, act[i]], out.delta[:, act[i]] = pt.fn[:, i], pt.delta[:, i]
            out.converged[act[i]] = True
            if len(i) == len(act):
                break
            keep = np.flatnonzero(~conv)
            act, res, nrm, pt, sub = (
                act[keep],
                res[:, keep],
                nrm[keep],
                pt.take(keep),
                sub.take(keep),
            )
            scale = sub.scale
        if it == max_iter:
            leave(np.arange(len(act)), pt)
            break
        jac = _jacobian(sh, sub, pt)
        gm, gstep = _gate_step(sh, sub, pt, jac, res)  # before _newton_step reduces jac.pp
        step = _newton_step(jac, res)
        finite = np.all(np.isfinite(step), axis=0)
        step[:, ~finite] = 0.0
        # with a site in the lift-off band, Newton's own step there: the gate's slope
        # included (quadratic again); the structured step stays the fall-back
        ok = np.all(np.isfinite(gstep), axis=0)
        gm, gstep = gm[ok], gstep[:, ok]
        newton = step.copy()
        newton[:, gm] = gstep
        finite[gm] = True
        # the full Newton step
        res1, pt1 = _residual(sh, sub, pt.c + newton[:3], _mm(_exp_t(newton[3:]), pt.R))
        n1 = _norm(res1, length)
        better = n1 < nrm
        # backtracking for the others (residual only), then for band members along the
        # structured step; a member whose residual falls at no halving is stalled
        pending = np.flatnonzero(~better & finite)
        for steps, only in ((newton, None), (step, gm)):
            if only is not None:
                pending = pending[np.isin(pending, only)]
            if not len(pending):
                continue
            found, pt_t, r_t, n_t = _search(sh, sub, pt, nrm, pending, steps[:, pending])
            at = pending[found]
            pt1.put(at, pt_t)
            res1[:, at], n1[at] = r_t, n_t
            better[at] = True
            pending = np.delete(pending, found)
        out.iterations[act] += 1
        moved = finite & better
        # a plate turned past MAX_TILT has tipped off its points (only a lifted point's
        # shear could hold it, and it has none): no equilibrium on the dorsum
        cos = 0.5 * (pt1.R[0, 0] + pt1.R[1, 1] + pt1.R[2, 2] - 1.0)
        moved &= cos > math.cos(MAX_TILT_RAD)
        if not moved.all():  # no step improves: no equilibrium reachable from here
            i = np.flatnonzero(~moved)
            leave(i, pt)
            out.stalled[act[i]] = True
            keep = np.flatnonzero(moved)
            act, res1, n1, pt1, sub = (
                act[keep],
                res1[:, keep],
                n1[keep],
                pt1.take(keep),
                sub.take(keep),
            )
            scale = sub.scale
            if not len(act):
                break
        res, nrm, pt = res1, n1, pt1
    return out
