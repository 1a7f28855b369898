"""A batched steady-state solver for dorsum interfaces: many configurations at once.

A second solver over the same compiled :class:`~phrii_sim_node.model.Model` (one engine):
for a network made of PHRII units under one rigid plate on a fixed bone (what
:mod:`.interface` builds), the equilibrium that :func:`~phrii_sim_node.solvers.solve_steady`
finds with constraints and multipliers is that of a single rigid body. Here the body's
six coordinates (centroid translation and rotation) are solved by Newton with the exact
kinematics, the sites' own smoothed piecewise-linear normal curves (unilateral: no
tension, lift-off), linear tangential springs, the force loads at their nodes and the
core's moment load (a couple ``tau I a / (a^T I a)`` from the plate nodes' inertia-like
tensor ``I``), vectorised over a batch of configurations (different curves and inputs).
Tests hold it equal to ``solve_steady`` on random cases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, InputError, SolverError
from ..model import Model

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

    def take(self, index: NDArray[np.int64]) -> Curves:
        return Curves(self.x[index], self.dk[index], self.kt[index])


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


def _ramp(u: FloatArray, w: float, slope: bool = False) -> tuple[FloatArray, FloatArray | None]:
    """:func:`~phrii_sim_node.curves.ramp` (and :func:`~phrii_sim_node.curves.ramp_slope`
    with ``slope``), the same functions: ``max(u, 0)`` (and ``u > 0``) except inside the
    blend band ``|u| < w``, which is patched where it is met (rarely, on a batch)."""
    f = np.maximum(u, 0.0)
    s = np.greater(u, 0.0).astype(np.float64) if slope else None
    band = np.less(np.abs(u), w)
    if band.any():
        sb = (u[band] + w) * (0.5 / w)
        f[band] = w * sb * sb
        if s is not None:
            s[band] = sb
    return f, s


@dataclass(frozen=True)
class _Shared:
    """Constants of the geometry in the solver's forms."""

    r: FloatArray  # (U, 3) site offsets
    ry: FloatArray  # (U, 1)
    r1: FloatArray  # (U, 4) offsets and a column of ones: r1^T fn = (sum fn r, sum fn)
    rr: FloatArray  # (U, 6) the unique entries of r r^T (xx, yy, zz, xy, xz, yz)
    inertia: FloatArray  # (3, 3)
    axes: FloatArray  # (E, 3)
    load_xz: bool  # some force load has a tangential (x or z) component
    w: float  # smoothing half-width [m]
    length: float  # plate size for the moment norm [m]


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
        ry=r[:, 1:2].copy(),
        r1=np.concatenate([r, np.ones((len(r), 1))], 1),
        rr=rr,
        inertia=geom.inertia,
        axes=geom.moment_axis,
        load_xz=bool(np.any(geom.force_dir[:, [0, 2]] != 0.0)),
        w=geom.smoothing_m,
        length=float(np.abs(r).max()) or 1.0,
    )


@dataclass
class _Sys:
    """Per configuration (batch last): the normal curves, either one slope ``k`` (U, B)
    from zero deflection or breakpoints ``x`` and slope increments ``dk`` (J, U, B); the
    tangential springs' sums over sites (kt (B,), sum kt r (3, B), sum kt r r^T (3, 3, B));
    the loads: their total force (3, B), ``g`` (3, 3, B) with ``g[k] = sum_l u_l dir_lk r_l``
    (their moment is ``sum_k (R g[k]) x e_k``), the couples ``tau`` (E, B)."""

    k: FloatArray | None
    x: FloatArray | None
    dk: FloatArray | None
    kt: FloatArray
    ktr: FloatArray
    ktrr: FloatArray
    fl: FloatArray
    g: FloatArray
    tau: FloatArray
    scale: FloatArray  # (B,) the residual's scale (1 + the loads)

    def __len__(self) -> int:
        return int(self.kt.shape[0])

    def take(self, i: NDArray[np.int64]) -> _Sys:
        def t(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else np.ascontiguousarray(a[..., i])

        return _Sys(
            t(self.k),
            t(self.x),
            t(self.dk),
            self.kt[i],
            self.ktr[:, i],
            self.ktrr[:, :, i],
            self.fl[:, i],
            self.g[:, :, i],
            self.tau[:, i],
            self.scale[i],
        )

    @staticmethod
    def make(geom: Geometry, sh: _Shared, cv: Curves, u: FloatArray) -> _Sys:
        linear = cv.x.shape[2] == 1 and not np.any(cv.x)
        kt = np.ascontiguousarray(cv.kt.T)  # (U, B)
        uf = u[:, geom.force_input].T  # (L, B)
        fl = geom.force_dir.T @ uf  # (3, B)
        # g[k, j] = sum_l dir_lk r_lj u_l
        g = np.einsum('lk,lj,lb->kjb', geom.force_dir, geom.force_r, uf)
        scale = 1.0 + np.abs(uf).sum(0) + np.abs(u[:, geom.moment_input]).sum(1) / sh.length
        return _Sys(
            np.ascontiguousarray(cv.dk[:, :, 0].T) if linear else None,
            None if linear else np.ascontiguousarray(cv.x.transpose(2, 1, 0)),
            None if linear else np.ascontiguousarray(cv.dk.transpose(2, 1, 0)),
            kt.sum(0),
            sh.r.T @ kt,
            _sym(sh.rr.T @ kt),
            fl,
            np.ascontiguousarray(g),
            geom.moment_sign[:, None] * u[:, geom.moment_input].T,
            scale,
        )


def _residual(
    sh: _Shared, s: _Sys, c: FloatArray, R: FloatArray, jac: bool
) -> tuple[FloatArray, FloatArray | None, FloatArray, FloatArray]:
    """Net force and moment (about the centroid) on the plate, (6, B); its Jacobian
    (6, 6, B) with respect to (translation, left rotation increment); normal forces and
    compressions (U, B). State: translation ``c`` (3, B) [m], rotation ``R`` (3, 3, B).

    Site u at reference offset r moves by ``d = c + R r - r`` (compression ``-d_y``) and
    pushes the plate with ``f = fn(delta) e_y - kt P d`` (P: projection on the tangent
    plane). With rho = R r, the moment is sum rho x f: the normal forces give
    ``(R sum fn r) x e_y``; the tangential springs ``-(R Kr) x P c + (R Krr (R^T e_y -
    e_y)) x e_y + axial(R Krr)`` (Kr = sum kt r, Krr = sum kt r r^T); the force loads
    ``sum_k (R g_k) x e_k``; the core's couple ``tau I a / (a^T I a)`` with I = R I0 R^T
    the plate nodes' inertia-like tensor. Derivatives: d rho = dphi x rho,
    d(R^T e_y) = R^T (e_y x dphi), dI = [dphi]x I - I [dphi]x.
    """
    w = sh.w
    R0, R1, R2 = R[0], R[1], R[2]  # rows of R: R^T e_x, R^T e_y, R^T e_z
    delta = sh.ry - c[1] - sh.r @ R1  # (U, B)
    if s.k is not None:  # one slope from zero deflection: no breakpoint axis
        rp, sl = _ramp(delta, w, jac)
        fn = s.k * rp
        kn = s.k * sl if sl is not None else None
    else:
        assert s.x is not None and s.dk is not None
        rp, sl = _ramp(delta[None] - s.x, w, jac)
        fn_raw = (s.dk * rp).sum(0)
        fn = np.maximum(fn_raw, 0.0)  # the core's condition check: no tension (lift-off)
        kn = (s.dk * sl).sum(0) * (fn_raw > 0.0) if sl is not None else None
    A = sh.r1.T @ fn  # sum fn r (3), sum fn
    RKr = _mv(R, s.ktr)
    res = np.empty((6, len(s)))
    res[0] = s.fl[0] + s.ktr[0] - RKr[0] - s.kt * c[0]
    res[1] = s.fl[1] + A[3]
    res[2] = s.fl[2] + s.ktr[2] - RKr[2] - s.kt * c[2]
    R1e = R1.copy()
    R1e[1] -= 1.0
    Rw = _mv(R, A[:3] + s.g[1] + _mv(s.ktrr, R1e))
    X = _mm(R, s.ktrr)  # R Krr
    res[3] = X[1, 2] - X[2, 1] - Rw[2] - RKr[1] * c[2]
    res[4] = X[2, 0] - X[0, 2] + RKr[0] * c[2] - RKr[2] * c[0]
    res[5] = X[0, 1] - X[1, 0] + Rw[0] + RKr[1] * c[0]
    if sh.load_xz:
        for k in (0, 2):
            v = _mv(R, s.g[k])  # (R g_k) x e_k
            if k == 0:
                res[4] += v[2]
                res[5] -= v[1]
            else:
                res[3] += v[1]
                res[4] -= v[0]
    Iw = None
    if len(sh.axes):
        Iw = _mm(_mm(R, np.broadcast_to(sh.inertia[:, :, None], R.shape)), R.transpose(1, 0, 2))
        Ia = np.einsum('ijb,ej->eib', Iw, sh.axes)  # (E, 3, B)
        sa = np.einsum('ei,eib->eb', sh.axes, Ia)
        res[3:] += ((s.tau / sa)[:, None] * Ia).sum(0)
    if not jac:
        return res, None, fn, delta
    assert kn is not None
    An = sh.r1.T @ kn  # sum kn r (3), sum kn
    D = _sym(sh.rr.T @ kn) - s.ktrr  # sum (kn - kt) r r^T
    Rn = _mv(R, An[:3])
    DR0, DR2 = _mv(D, R0), _mv(D, R2)
    Qxx = (R0 * DR0).sum(0)
    Qxz = (R2 * DR0).sum(0)
    Qzz = (R2 * DR2).sum(0)
    J = np.zeros((6, 6, len(s)))
    J[0, 0] = J[2, 2] = -s.kt
    J[1, 1] = -An[3]
    J[0, 4], J[0, 5] = -RKr[2], RKr[1]
    J[1, 3], J[1, 5] = Rn[2], -Rn[0]
    J[2, 3], J[2, 4] = -RKr[1], RKr[0]
    # moment rows: (R w) x e_y
    J[3, 1] = Rn[2]
    J[5, 1] = -Rn[0]
    J[3, 3] = -Rw[1] - Qzz
    J[3, 4] = Rw[0]
    J[3, 5] = Qxz
    J[5, 3] = Qxz
    J[5, 4] = Rw[2]
    J[5, 5] = -Rw[1] - Qxx
    # -(R Kr) x P c
    J[3, 2] -= RKr[1]
    J[4, 0] -= RKr[2]
    J[4, 2] += RKr[0]
    J[5, 0] += RKr[1]
    p = (c[0], None, c[2])
    vp = RKr[0] * c[0] + RKr[2] * c[2]
    for i in range(3):
        J[3 + i, 3 + i] += vp - (X[0, 0] + X[1, 1] + X[2, 2])
        for j in (0, 2):
            J[3 + i, 3 + j] -= RKr[i] * p[j]
    # axial(R Krr)
    J[3:, 3:] += X
    if sh.load_xz:
        for k in (0, 2):
            v = _mv(R, s.g[k])
            J[3:, 3 + k] += v
            for i in range(3):
                J[3 + i, 3 + i] -= v[k]
    if Iw is not None:
        for e, a in enumerate(sh.axes):
            ia, te, se = Ia[e], s.tau[e], sa[e]
            # Iw [a]x: column j = sum_k Iw[:, k] [a]x[k, j]
            iax = np.stack(
                [
                    Iw[:, 1] * a[2] - Iw[:, 2] * a[1],
                    Iw[:, 2] * a[0] - Iw[:, 0] * a[2],
                    Iw[:, 0] * a[1] - Iw[:, 1] * a[0],
                ],
                1,
            )
            iax[0, 1] += ia[2]  # - [Ia]x
            iax[0, 2] -= ia[1]
            iax[1, 0] -= ia[2]
            iax[1, 2] += ia[0]
            iax[2, 0] += ia[1]
            iax[2, 1] -= ia[0]
            ds = 2.0 * np.stack(
                [
                    ia[1] * a[2] - ia[2] * a[1],
                    ia[2] * a[0] - ia[0] * a[2],
                    ia[0] * a[1] - ia[1] * a[0],
                ]
            )
            J[3:, 3:] += (te / se) * iax - (te / (se * se)) * ia[:, None] * ds[None]
    return res, J, fn, delta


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


def _newton_step(J: FloatArray, res: FloatArray) -> FloatArray:
    """Solve J step = -res (6, B): the translation block of J is diagonal, so eliminate it
    (Schur complement on the rotation block). Non-finite where J is singular."""
    with np.errstate(divide='ignore', invalid='ignore'):
        dinv = 1.0 / np.stack([J[0, 0], J[1, 1], J[2, 2]])  # (3, B)
        Jcp, Jpc = J[:3, 3:], J[3:, :3]
        JpcD = Jpc * dinv[None]
        schur = J[3:, 3:] - _mm(JpcD, Jcp)
        dphi = _solve3(schur, _mv(JpcD, res[:3]) - res[3:])
        dc = dinv * (-res[:3] - _mv(Jcp, dphi))
    return np.concatenate([dc, dphi])


def _norm(res: FloatArray, length: float) -> FloatArray:
    return np.asarray(np.maximum(np.abs(res[:3]).max(0), np.abs(res[3:]).max(0) / length))


#: configurations solved together (batch-last rows of this length)
CHUNK = 2048


def solve(
    geom: Geometry,
    cv: Curves,
    u: FloatArray,
    guess: BatchResult | None = None,
    tol: float = 1e-12,
    max_iter: int = 60,
    strict: bool = False,
) -> BatchResult:
    """Equilibria of a batch: curves ``cv`` (B configurations) under inputs ``u`` (B, I).

    Newton on the plate's six coordinates with a backtracking line search per member,
    warm-started from ``guess`` where it converged (else from the plate pressed evenly
    by the net normal load). ``tol`` bounds the net force [N] and the net moment over the
    plate's size [N], relative to the load. Members without an equilibrium (the load tips
    the plate off its points, or pulls it away) come back with ``converged`` False and NaN
    fields; with ``strict`` a :class:`SolverError` says which.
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
    sysall = _Sys.make(geom, sh, cv, u)
    c = np.zeros((3, B))
    # start pressed evenly: every site on its first slope, not inside the lift-off blend
    k0 = cv.dk[:, :, 0].sum(1)
    c[1] = np.where(sysall.fl[1] < 0.0, sysall.fl[1] / np.maximum(k0, 1e-300), 0.0)
    R = np.zeros((3, 3, B))
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    if guess is not None and guess.converged.shape == (B,):
        ok = guess.converged
        c[:, ok] = guess.translation[ok].T
        R[:, :, ok] = guess.rotation[ok].transpose(1, 2, 0)
    n_u = geom.n_sites
    fn = np.full((n_u, B), np.nan)
    delta = np.full((n_u, B), np.nan)
    iterations = np.zeros(B, dtype=np.int64)
    converged = np.zeros(B, dtype=bool)
    stalled = np.zeros(B, dtype=bool)
    # rounds of a few iterations over chunks; the members still iterating after a round are
    # gathered into fewer chunks, so the slow tail does not pay per-call overhead per chunk
    pending = np.arange(B)
    whole = True
    while len(pending):
        budget = int(min(ROUND, max_iter - iterations[pending].max()))
        for k in range(0, len(pending), CHUNK):
            idx = pending[k : k + CHUNK]
            sub = sysall.take(idx) if not (whole and B <= CHUNK) else sysall
            part = _solve_chunk(sh, sub, c[:, idx], R[:, :, idx], tol, budget)
            c[:, idx], R[:, :, idx], fn[:, idx], delta[:, idx] = part.c, part.R, part.fn, part.delta
            iterations[idx] += part.iterations
            converged[idx], stalled[idx] = part.converged, part.stalled
        whole = False
        pending = pending[~converged[pending] & ~stalled[pending]]
        pending = pending[iterations[pending] < max_iter]
    nan = np.where(converged, 1.0, np.nan)
    fnb = fn.T * nan[:, None]
    out = BatchResult(
        translation=c.T * nan[:, None],
        rotation=R.transpose(2, 0, 1) * nan[:, None, None],
        normal_force=fnb,
        pressure=fnb / geom.area[None],
        delta=delta.T * nan[:, None],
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


#: Newton iterations per round of :func:`solve`
ROUND = 3


@dataclass
class _Chunk:
    c: FloatArray  # (3, B)
    R: FloatArray  # (3, 3, B)
    fn: FloatArray  # (U, B)
    delta: FloatArray  # (U, B)
    iterations: NDArray[np.int64]  # (B,)
    converged: BoolArray  # (B,)
    stalled: BoolArray  # (B,) no step improves: no equilibrium reachable


def _solve_chunk(
    sh: _Shared, sub: _Sys, c: FloatArray, R: FloatArray, tol: float, max_iter: int
) -> _Chunk:
    """Up to ``max_iter`` Newton iterations from (c, R) (copied)."""
    B = len(sub)
    c, R = c.copy(), R.copy()
    iters = np.zeros(B, dtype=np.int64)
    converged = np.zeros(B, dtype=bool)
    stalled = np.zeros(B, dtype=bool)
    n_u = sh.r.shape[0]
    fn = np.full((n_u, B), np.nan)
    delta = np.full((n_u, B), np.nan)
    length = sh.length

    act = np.arange(B)
    res, J, f_a, d_a = _residual(sh, sub, c, R, True)
    assert J is not None
    nrm = _norm(res, length)
    for it in range(max_iter + 1):
        conv = nrm <= tol * sub.scale
        if conv.any():
            ac = act[conv]
            fn[:, ac], delta[:, ac] = f_a[:, conv], d_a[:, conv]
            converged[ac] = True
        keep = np.flatnonzero(~conv)
        if it == max_iter or not len(keep):
            break
        if len(keep) < len(act):
            act, res, J, nrm, sub = (
                act[keep],
                res[:, keep],
                J[:, :, keep],
                nrm[keep],
                sub.take(keep),
            )
        step = _newton_step(J, res)
        finite = np.all(np.isfinite(step), axis=0)
        step[:, ~finite] = 0.0
        c0, R0 = c[:, act], R[:, :, act]
        # the full Newton step, with its Jacobian where it is taken
        c1 = c0 + step[:3]
        R1 = _mm(_exp_t(step[3:]), R0)
        res1, J1, f1, d1 = _residual(sh, sub, c1, R1, True)
        assert J1 is not None
        n1 = _norm(res1, length)
        better = n1 < nrm
        full = better.copy()
        # backtracking for the others (residual only, then one Jacobian at the point taken)
        alpha = np.full(len(act), 0.5)
        pending = np.flatnonzero(~better & finite)
        for _ in range(30):
            if not len(pending):
                break
            al = alpha[pending]
            c_t = c0[:, pending] + al * step[:3, pending]
            R_t = _mm(_exp_t(al * step[3:, pending]), R0[:, :, pending])
            r_t, _, _, _ = _residual(sh, sub.take(pending), c_t, R_t, False)
            ok = (_norm(r_t, length) < nrm[pending]) | (al < 1e-6)
            c1[:, pending[ok]], R1[:, :, pending[ok]] = c_t[:, ok], R_t[:, :, ok]
            better[pending[ok]] = True
            pending = pending[~ok]
            alpha[pending] *= 0.5
        redo = np.flatnonzero(better & ~full)
        if len(redo):
            r2, J2, f2, d2 = _residual(sh, sub.take(redo), c1[:, redo], R1[:, :, redo], True)
            assert J2 is not None
            res1[:, redo], J1[:, :, redo], f1[:, redo], d1[:, redo] = r2, J2, f2, d2
            n1[redo] = _norm(r2, length)
        c[:, act], R[:, :, act] = c1, R1
        iters[act] += 1
        stalled[act[~(finite & better)]] = True
        alive = np.flatnonzero(finite & better)
        res, J, nrm, f_a, d_a = res1, J1, n1, f1, d1
        if len(alive) < len(act):
            act, res, J, nrm = act[alive], res[:, alive], J[:, :, alive], nrm[alive]
            f_a, d_a, sub = f_a[:, alive], d_a[:, alive], sub.take(alive)
    return _Chunk(c, R, fn, delta, iters, converged, stalled)
