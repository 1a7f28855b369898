"""The compiled Newton kernel (``_kernel.c``) for 2D and 3D networks, and its array layout.

One warm-started steady-state solve (or one backward-Euler step) of the Maestro network
is one call into C: forces and Jacobians as in :func:`model.evaluate`, the KKT
Newton with trust region and backtracking as in ``solvers._newton``; :func:`forces`
evaluates a state for the integrators. ``solvers`` uses it for models compiled with the
compiled backend (:mod:`.backend`). When the kernel reports anything but convergence, it
raises :class:`SolverError` in the reference Newton's words (the same algorithm: the
reference never converged where the kernel did not), so fall-backs are the same on both
backends.

Layout (all C-contiguous; built once per model, except ``inputs``; d the dimension,
kd = d - 1 tangents per site):

* ints (int64): n_nodes, U, S, B, NF, NM, m, d; site_node[U]; nx_off[U+1]; tx_off[U+1];
  seg_i[S]; seg_j[S]; bush_i[B]; bush_j[B]; force_node[NF]; mom_off[NM+1]; mom_ids;
  con_i[m]; con_j[m]
* stat (float64): w, friction blend, friction hardening, force smoothing, max step;
  nx; ndk; tx; tdk; tk0[U]; mu[U]; km[U]; cn[U]; ct[U]; seg_c[S]; bush_k[B];
  bush_c[B]; bush_r0[dB]; con_len[m]; mass[N]; moment_axis[3NM]
* inputs (float64): anchor[dU]; normal[dU]; tangent[d kd U]; thickening[U]; slip[kd U];
  relax[U]; factor[U]; pretension[S]; fastened[S]; seg_k[S]; force_vec[d NF];
  tau[NM]; q0[N]; v0[N]; dt (<= 0: static)
* outputs (float64, written): F[N]; K[N*N]; C[N*N]; per-site delta[U], fn[U], ft,
  f_trial, ut [kd U each]; tension[S]

After a converged solve, ``finish`` does in C what ``solvers._update_history`` and
``outputs.estimate`` do in Python (the per-input work of the live node besides the
solve): the history update, contact states, pressures, attachment poses and strap
tensions, from the same buffers plus a per-model attachment layout (2D and 3D).
``sequence`` does both for every row of a quasi-static sequence in one call (2D), given an
input buffer per pretension level (:func:`sequence_rows`), each row's torque inputs and
time, and each row's history from the row before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .backend import compiled_module
from .errors import SolverError
from .model import (
    FORCE_SMOOTHING_N,
    FRICTION_BLEND,
    FRICTION_HARDENING,
    Forces,
    Model,
    Prepared,
    cached,
    reference_in_bone,
)

FloatArray = NDArray[np.float64]
_c = compiled_module()


@dataclass(frozen=True)
class Layout:
    ints: NDArray[np.int64]
    stat: FloatArray
    N: int
    U: int
    S: int
    m: int


@dataclass(frozen=True)
class _Lists:
    """The model's per-element arrays as Python lists, padding columns dropped."""

    w: float
    site_node: list[int]
    nx: list[list[float]]
    ndk: list[list[float]]
    tx: list[list[float]]
    tdk: list[list[float]]
    tk0: list[float]
    mu: list[float]
    km: list[float]
    seg: list[tuple[int, int]]
    bush: list[tuple[float, ...]]  # (i, j, k, r0...)
    moments: list[tuple[int, list[int]]]  # (entry index, node ids)


def _lists(model: Model) -> _Lists:
    def trim(xs: FloatArray, dks: FloatArray) -> tuple[list[list[float]], list[list[float]]]:
        ox, od = [], []
        for x, d in zip(xs, dks, strict=True):
            keep = x < 1e8  # padding columns
            ox.append([float(v) for v in x[keep]])
            od.append([float(v) for v in d[keep]])
        return ox, od

    nx, ndk = trim(model.nx, model.ndk)
    tx, tdk = trim(model.tx, model.tdk)
    return _Lists(
        w=float(model.smoothing),
        site_node=[int(i) for i in model.site_node],
        nx=nx,
        ndk=ndk,
        tx=[x[1:] for x in tx],
        tdk=[d[1:] for d in tdk],
        tk0=[float(v) for v in model.tk0],
        mu=[float(v) for v in model.mu],
        km=[float(v) for v in model.km],
        seg=[(int(i), int(j)) for i, j in zip(model.seg_i, model.seg_j, strict=True)],
        bush=[
            (int(i), int(j), float(k), *(float(c) for c in r))
            for i, j, k, r in zip(
                model.bush_i, model.bush_j, model.bush_k, model.bush_r0, strict=True
            )
        ],
        moments=[
            (e, [int(n) for n in model.attachment_nodes[a]]) for e, a in enumerate(model.moment_att)
        ],
    )


def layout(model: Model, max_step: float) -> Layout:
    key = b'kernel_layout:' + repr(max_step).encode()  # max_step is part of the layout
    hit = model.cache.get(key)
    if hit is not None:
        return hit  # type: ignore[return-value]
    st = _lists(model)
    U, S, B = len(st.site_node), len(st.seg), len(st.bush)
    NF, NM, m = len(model.force_node), len(st.moments), len(model.con_len)
    N = model.dim * model.n_nodes

    def offsets(lists: list[list[float]]) -> list[int]:
        out = [0]
        for x in lists:
            out.append(out[-1] + len(x))
        return out

    mom_ids = [k for _, ids in st.moments for k in ids]
    mom_off = offsets([[0.0] * len(ids) for _, ids in st.moments])
    ints = np.array(
        [model.n_nodes, U, S, B, NF, NM, m, model.dim]
        + st.site_node
        + offsets(st.nx)
        + offsets(st.tx)
        + [i for i, _ in st.seg]
        + [j for _, j in st.seg]
        + [int(b[0]) for b in st.bush]
        + [int(b[1]) for b in st.bush]
        + [int(v) for v in model.force_node]
        + mom_off
        + mom_ids
        + [int(v) for v in model.con_i]
        + [int(v) for v in model.con_j],
        dtype=np.int64,
    )
    flat = [v for xs in st.nx for v in xs], [v for xs in st.ndk for v in xs]
    tflat = [v for xs in st.tx for v in xs], [v for xs in st.tdk for v in xs]
    stat = np.concatenate(
        [
            [st.w, FRICTION_BLEND, FRICTION_HARDENING, FORCE_SMOOTHING_N, max_step],
            flat[0],
            flat[1],
            tflat[0],
            tflat[1],
            st.tk0,
            st.mu,
            st.km,
            model.cn,
            model.ct,
            model.seg_c,
            [b[2] for b in st.bush],
            model.bush_c,
            [r for b in st.bush for r in b[3:]],
            model.con_len,
            model.mass,
            model.moment_axis.ravel(),
        ]
    ).astype(float)
    out = Layout(ints, stat, N, U, S, m)
    model.cache[key] = out  # type: ignore[assignment]
    return out


def newton(*args: Any) -> tuple[FloatArray, FloatArray, Forces, int, float]:
    """Solve in C from (q, lam) (the arguments of :func:`_solve`): (q, lam, forces,
    iterations, residual); :class:`SolverError` saying why unless it converged."""
    return _solve(*args)[0]


@dataclass(frozen=True)
class Finished:
    """What :func:`newton_finished` adds to a converged solve: the updated history and
    the outputs (as :class:`outputs.Estimate` has them)."""

    slip: FloatArray  # (U, d - 1)
    relax: FloatArray  # (U,)
    state: NDArray[np.int64]  # (U,) ContactState values
    pressure: FloatArray  # (U,) [Pa]
    translation: FloatArray  # (A, d) [m]
    rotation: FloatArray  # (A,) about z in 2D, (A, 3) rotation vectors in 3D [rad]
    strap_tension: FloatArray  # (straps,) [N]
    # where warm_step wrote them: the rest of outputs.Estimate (translation and rotation
    # (A, 3), site positions (U, 3), normal and tangential force (U,), peak pressure)
    padded: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float] | None = None


def newton_finished(
    model: Model, prep: Prepared, *rest: Any
) -> tuple[FloatArray, FloatArray, Forces, int, float, Finished]:
    """A static :func:`newton` solve (the arguments of :func:`_solve`, with no dynamics)
    followed by ``finish`` in C; :class:`SolverError` unless it converged."""
    assert _c is not None and rest[5] is None  # (q, lam, slip, relax, factor, dyn, ...)
    max_step = rest[-1]
    res, inp, tail = _solve(model, prep, *rest)
    fin = _finish(model, layout(model, max_step), _bone_row(prep), inp, tail, res[0])
    return (*res, fin)


def input_template(model: Model, prep: Prepared) -> tuple[FloatArray, FloatArray]:
    """The input buffer of static solves at ``prep`` (history, Maxwell factor zero) and
    its bone poses, for :func:`static_solve`: solves whose inputs differ only in their
    torque-driven terms share them."""
    U, N = model.n_sites, model.dim * model.n_nodes
    zero_u = np.zeros(U)
    inp = _inputs(prep, np.zeros((U, model.dim - 1)), zero_u, zero_u, np.zeros(2 * N + 1))
    return inp, _bone_row(prep)


class Warm(NamedTuple):
    """What :func:`warm_step` wrote: views of its one buffer (a tuple: made once per live
    input, where a frozen dataclass's ``__init__`` costs more)."""

    inp: FloatArray  # the solve's input buffer (the layout above)
    q: FloatArray  # (N,) [m]
    lam: FloatArray  # (m,) [N]
    forces: Forces  # at q (C not written)
    finished: Finished  # with its padded outputs
    iterations: int
    residual: float  # max |Q + J^T lambda| [N]
    thickening: FloatArray  # (U,) [m] the torque terms the kernel wrote into inp
    moment_tau: FloatArray  # (entries,) signed moments [N m]


@dataclass(frozen=True)
class _WarmPlan:
    """Per model: :func:`warm_step`'s layouts and where its buffer's parts start."""

    ints: NDArray[np.int64]
    stat: FloatArray
    aints: NDArray[np.int64]
    astat: FloatArray
    loads_i: NDArray[np.int64]
    loads_d: FloatArray
    N: int
    U: int
    A: int
    n_inp: int
    o_out: int
    o_fin: int
    o_est: int
    size: int
    # the buffer's parts as fields of one record: a field's view costs less than a
    # slice and a reshape
    record: np.dtype[np.void]


def _warm_plan(model: Model, max_step: float, n_inp: int) -> _WarmPlan:
    key = b'kernel_warm_plan'
    hit: Any = model.cache.get(key)
    if hit is not None and hit[0] == (max_step, n_inp):
        return hit[1]  # type: ignore[no-any-return]
    lay = layout(model, max_step)
    aints, astat = _attachment_layout(model)
    loads_i, loads_d = _warm_loads(model)
    N, U, S, m, d = lay.N, lay.U, lay.S, lay.m, model.dim
    A, kd = len(model.attachment_names), d - 1
    o_out = n_inp + N + m
    o_fin = o_out + N + 2 * N * N + (2 + 3 * kd) * U + S
    o_est = o_fin + finish_len(model)
    o_thick = (2 * d + d * kd) * U
    o_tau = o_thick + (3 + kd) * U + 3 * S + d * len(model.force_node)
    size = o_est + 6 * A + 5 * U + 1
    n_tau, n_straps = len(model.moment_att), len(model.strap_names)
    o_site = o_out + N + 2 * N * N  # the per-site fields of the forces
    o_pose = o_fin + (kd + 3) * U  # the attachments' translation, then rotation
    parts = [
        ('thickening', o_thick, (U,)), ('moment_tau', o_tau, (n_tau,)),
        ('q', n_inp, (N,)), ('lam', n_inp + N, (m,)),
        ('f', o_out, (N,)), ('K', o_out + N, (N, N)),
        ('delta', o_site, (U,)), ('fn', o_site + U, (U,)), ('ft', o_site + 2 * U, (U, kd)),
        ('f_trial', o_site + (2 + kd) * U, (U, kd)), ('ut', o_site + (2 + 2 * kd) * U, (U, kd)),
        ('tension', o_site + (2 + 3 * kd) * U, (S,)),
        ('slip', o_fin, (U, kd)), ('relax', o_fin + kd * U, (U,)),
        ('state', o_fin + (kd + 1) * U, (U,)), ('pressure', o_fin + (kd + 2) * U, (U,)),
        ('translation', o_pose, (A, d)),
        ('rotation', o_pose + d * A, (A,) if d == 2 else (A, 3)),
        ('strap_tension', o_est - n_straps, (n_straps,)),
        ('p_translation', o_est, (A, 3)), ('p_rotation', o_est + 3 * A, (A, 3)),
        ('p_position', o_est + 6 * A, (U, 3)), ('p_fn', o_est + 6 * A + 3 * U, (U,)),
        ('p_ft', o_est + 6 * A + 4 * U, (U,)),
    ]  # fmt: skip
    record = np.dtype(
        {
            'names': [n for n, _, _ in parts],
            'formats': [(np.float64, shape) for _, _, shape in parts],
            'offsets': [8 * o for _, o, _ in parts],
            'itemsize': 8 * size,
        }
    )
    plan = _WarmPlan(
        lay.ints, lay.stat, aints, astat, loads_i, loads_d, N, U, A, n_inp, o_out, o_fin,
        o_est, size, record,
    )  # fmt: skip
    model.cache[key] = ((max_step, n_inp), plan)  # type: ignore[assignment]
    return plan


def _warm_loads(model: Model) -> tuple[NDArray[np.int64], FloatArray]:
    """``warm_step``'s loads_i and loads_d: how the inputs enter as torque terms
    (:func:`model.input_loads`), and the Maxwell time constants."""

    def build() -> tuple[NDArray[np.int64], FloatArray]:
        mi, ti = model.moment_input.tolist(), model.thickening_inputs.tolist()
        ints = np.array([len(mi), len(ti), *mi, *ti], dtype=np.int64)
        dbl = np.concatenate([model.moment_sign, model.thicken_gain, model.tau])
        return ints, dbl.astype(float)

    return cached(model, b'kernel_warm_loads', build)


def warm_step(
    model: Model,
    template: tuple[FloatArray, FloatArray],
    u: FloatArray,
    slip: FloatArray,
    relax: FloatArray,
    dt: float,
    last: tuple[FloatArray, FloatArray],
    prev: tuple[FloatArray, FloatArray] | None,
    s: float,
    tol: float,
    max_iter: int,
    max_step: float,
) -> Warm:
    """A static solve and the outputs of ``outputs.estimate`` in one call into C: the
    inputs ``u`` (n_inputs,) differ from those of ``template`` (:func:`input_template`)
    only in their torque-driven terms, which the kernel writes into a copy of it with the
    history ``slip`` (U, d - 1), ``relax`` (U,) [m] and the Maxwell factor of a step of
    ``dt`` [s] (infinite: relaxed, as ``solvers.relax_factor``); Newton starts from
    ``last`` (q, lam) moved ``s`` times along the step from ``prev`` (None: ``s`` is 0).
    The same numbers as :func:`newton_finished` from ``prepare(model, u)`` followed by
    ``outputs.estimate`` (its :attr:`Finished.padded`); :class:`SolverError` in the
    reference Newton's words unless it converged."""
    assert _c is not None
    p = _warm_plan(model, max_step, len(template[0]))
    buf = np.empty(p.size)
    qp, lp = (None, None) if prev is None else prev
    status, it, rmax = _c.warm_step(
        p.ints, p.stat, template[0], p.aints, p.astat, template[1], p.loads_i, p.loads_d, u,
        slip, relax, dt, last[0], last[1], qp, lp, s, tol, max_iter, buf,
    )  # fmt: skip
    if status != 0:
        raise SolverError(_FAILED[status].format(max_iter=max_iter, rmax=rmax))
    r = np.ndarray((), p.record, buffer=buf)
    forces = Forces(
        r['f'], r['K'], None, r['delta'], r['fn'], r['ft'], r['f_trial'], r['ut'], r['tension']
    )
    padded = (r['p_translation'], r['p_rotation'], r['p_position'], r['p_fn'], r['p_ft'])
    fin = Finished(
        r['slip'], r['relax'], r['state'].astype(np.int64), r['pressure'], r['translation'],
        r['rotation'], r['strap_tension'], (*padded, float(buf[-1])),
    )  # fmt: skip
    return Warm(
        buf[: p.n_inp], r['q'], r['lam'], forces, fin, int(it), float(rmax), r['thickening'],
        r['moment_tau'],
    )  # fmt: skip


def _finish(
    model: Model, lay: Layout, bone: FloatArray, inp: FloatArray, tail: FloatArray, q: FloatArray
) -> Finished:
    """``finish`` in C after a converged static solve (``bone``: :func:`_bone_row`): the
    history and the outputs."""
    assert _c is not None
    aints, astat = _attachment_layout(model)
    out = np.empty(finish_len(model))
    _c.finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone, out)
    return _finished(model, out)


def _finished(model: Model, out: FloatArray, padded: Any = None) -> Finished:
    """:class:`Finished` viewing one row of ``finish``'s outputs (``padded``: its field)."""
    U, A, d = model.n_sites, len(model.attachment_names), model.dim
    o = (d - 1) * U  # slip (U, d - 1), then relax, state, pressure, translation, rotation
    nr = A if d == 2 else 3 * A
    return Finished(
        slip=out[:o].reshape(U, d - 1),
        relax=out[o : o + U],
        state=out[o + U : o + 2 * U].astype(np.int64),
        pressure=out[o + 2 * U : o + 3 * U],
        translation=out[o + 3 * U : o + 3 * U + d * A].reshape(A, d),
        rotation=out[o + 3 * U + d * A : o + 3 * U + d * A + nr].reshape(
            (A,) if d == 2 else (A, 3)
        ),
        strap_tension=out[o + 3 * U + d * A + nr :],
        padded=padded,
    )


def finish_len(model: Model) -> int:
    """Doubles of one row of :func:`newton_finished`'s (and ``sequence``'s) outputs."""
    U, A, NS = model.n_sites, len(model.attachment_names), len(model.strap_names)
    return (model.dim + 2) * U + (3 if model.dim == 2 else 6) * A + NS


def finished_row(fin: Finished) -> FloatArray:
    """A :class:`Finished` as one output row (the layout of ``finish``)."""
    return np.concatenate(
        [
            fin.slip.ravel(),
            fin.relax,
            fin.state.astype(float),
            fin.pressure,
            fin.translation.ravel(),
            fin.rotation,
            fin.strap_tension,
        ]
    )


def _bone_row(prep: Prepared) -> FloatArray:
    """Per bone: R (d x d, row-major), then its origin (d)."""
    d = prep.bone_o.shape[1]
    return np.concatenate([prep.bone_R.reshape(-1, d * d), prep.bone_o], axis=1).ravel()


def sequence_rows(model: Model, preps: list[Prepared]) -> tuple[FloatArray, FloatArray]:
    """``sequence``'s input buffers (groups, input length) and bone poses (groups, 6 x
    bones), one per group of rows that differ only in torque (``preps``: one
    :class:`Prepared` of each); the kernel writes each row's torque terms, Maxwell factor
    and history into a copy."""
    U, N = model.n_sites, model.dim * model.n_nodes
    zero_u = np.zeros(U)
    tail = np.zeros(2 * N + 1)
    rows = np.stack([_inputs(p, np.zeros((U, model.dim - 1)), zero_u, zero_u, tail) for p in preps])
    bone = np.stack([_bone_row(p) for p in preps])
    return np.ascontiguousarray(rows), np.ascontiguousarray(bone)


def sequence(
    model: Model,
    inp: FloatArray,
    bone: FloatArray,
    warm: tuple[FloatArray, FloatArray] | None,
    sub: NDArray[np.uint8],
    Q: FloatArray,
    LAM: FloatArray,
    OUT: FloatArray,
    start: int,
    tol: float,
    max_iter: int,
    max_step: float,
    steps: tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, NDArray[np.int64]],
) -> tuple[int, int]:
    """Static solves (newton, then finish) of rows ``start``.. of a sequence in C, each
    from ``warm`` (positions, multipliers per row) and then from the row before, whose
    history it carries (Maxwell states held at zero compression or more); rows of
    ``Q``, ``LAM``, ``OUT`` written. Where ``sub`` marks a row and the row before slips,
    the step is taken in slip sub-steps as ``gap.runner.solve_sequence`` takes them;
    ``steps`` (:func:`sequence_steps`) says how. (n, 0) when all are solved, else the
    first row not solved and the Newton status of its last start, or -1 where its
    sub-steps cross a change of the non-torque inputs (left to Python)."""
    assert _c is not None and model.dim == 2
    lay = layout(model, max_step)
    aints, astat = _attachment_layout(model)
    wq, wl = warm if warm is not None else (None, None)
    row, status = _c.sequence(
        lay.ints,
        lay.stat,
        aints,
        astat,
        inp,
        bone,
        wq,
        wl,
        sub,
        tol,
        max_iter,
        Q,
        LAM,
        OUT,
        start,
        *steps,
    )
    return int(row), int(status)


def sequence_steps(
    model: Model,
    inputs: FloatArray,
    times: FloatArray,
    group: NDArray[np.int64],
    slip_dt: float | None,
    fac_sub: FloatArray,
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """What ``sequence`` needs for slip sub-steps: the columns of the torque-driven inputs
    and how they enter (as :func:`model.input_loads`), ``slip_dt`` [s] (None: none), the
    Maxwell time constants and one sub-step's Maxwell factor ``fac_sub`` (U,), and per
    row those inputs, its time [s] and its group (rows that differ only in them)."""
    mi, ti = model.moment_input.tolist(), model.thickening_inputs.tolist()
    cols = sorted(set(mi) | set(ti))
    ints = np.array(
        [len(cols), len(mi), len(ti), *(cols.index(c) for c in mi), *(cols.index(c) for c in ti)],
        dtype=np.int64,
    )
    dbl = np.concatenate(
        [[slip_dt or 0.0], model.moment_sign, model.thicken_gain, model.tau, fac_sub]
    ).astype(float)
    useq = np.ascontiguousarray(inputs[:, cols], dtype=float)
    return (
        ints,
        dbl,
        useq,
        np.ascontiguousarray(times, dtype=float),
        np.ascontiguousarray(group, dtype=np.int64),
    )


def _attachment_layout(model: Model) -> tuple[NDArray[np.int64], FloatArray]:
    """``finish``'s per-model layout: attachments (bone, nodes, reference centroid and
    centred reference points in the bone frame), segment-to-strap indices, site areas."""
    hit: Any = model.cache.get(b'kernel_attachments')
    if hit is not None:
        return hit  # type: ignore[no-any-return]
    refs = reference_in_bone(model)
    ints: list[int] = [len(model.attachment_names), len(model.strap_names)]
    stat: list[float] = [float(a) for a in model.site_area]
    for a, ids in enumerate(model.attachment_nodes):
        mean = refs[a].mean(axis=0)
        ints += [int(model.attachment_bone[a]), len(ids), *(int(i) for i in ids)]
        stat += [float(v) for v in mean]
        stat += [float(v) for v in (refs[a] - mean).ravel()]
    ints += [int(k) for k in model.seg_strap]
    out = (np.array(ints, dtype=np.int64), np.array(stat))
    model.cache[b'kernel_attachments'] = out  # type: ignore[assignment]
    return out


def _solve(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    lam: FloatArray,
    slip: FloatArray,
    relax: FloatArray,
    factor: FloatArray,
    dyn: tuple[FloatArray, FloatArray, float] | None,
    tol: float,
    max_iter: int,
    max_step: float,
) -> tuple[tuple[FloatArray, FloatArray, Forces, int, float], FloatArray, FloatArray]:
    """:func:`newton`, and the input buffer and the per-site and tension outputs."""
    assert _c is not None
    lay = layout(model, max_step)
    N, U, S = lay.N, lay.U, lay.S
    tail = np.zeros(2 * N + 1) if dyn is None else np.concatenate([dyn[0], dyn[1], [dyn[2]]])
    inp = _inputs(prep, slip, relax, factor, tail)
    q = np.array(q, dtype=float)
    lam = np.array(lam, dtype=float)
    # one output buffer: F (N), K (N, N), C (N, N), per-site fields (5, U), tensions (S)
    kd = model.dim - 1
    ns = (2 + 3 * kd) * U  # per-site fields
    out = np.empty(N + 2 * N * N + ns + S)
    F = out[:N]
    K = out[N : N + N * N].reshape(N, N)
    C = out[N + N * N : N + 2 * N * N].reshape(N, N)
    site = out[N + 2 * N * N : N + 2 * N * N + ns]
    tension = out[N + 2 * N * N + ns :]
    status, it, rmax = _c.newton(
        lay.ints, lay.stat, inp, q, lam, F, K, C, site, tension, tol, max_iter
    )
    if status != 0:
        raise SolverError(_FAILED[status].format(max_iter=max_iter, rmax=rmax))
    forces = _forces(out, N, U, kd, dyn is not None)
    return (q, lam, forces, int(it), float(rmax)), inp, out[N + 2 * N * N :]


#: the C Newton's status codes (1-4), in the reference Newton's words
_FAILED = {
    1: 'steady-state Newton did not converge in {max_iter} iterations (residual {rmax:.3e} N)',
    2: 'steady-state Newton: singular Jacobian; the attachment is not held in some '
    'direction (lost contact everywhere, or a free node)',
    3: 'steady-state Newton: non-finite step (singular Jacobian)',
    4: 'steady-state Newton diverged (non-finite residual)',
}


def _inputs(
    prep: Prepared, slip: FloatArray, relax: FloatArray, factor: FloatArray, tail: FloatArray
) -> FloatArray:
    """The per-call input buffer (see the layout above)."""
    return np.concatenate(
        [
            prep.anchor.ravel(),
            prep.normal.ravel(),
            prep.tangent.ravel(),
            prep.thickening,
            slip.ravel(),
            relax,
            factor,
            prep.seg_pretension,
            prep.seg_fastened,
            prep.seg_k,
            prep.force_vec.ravel(),
            prep.moment_tau,
            tail,
        ]
    )


def _forces(out: FloatArray, N: int, U: int, kd: int, with_c: bool) -> Forces:
    """:class:`Forces` viewing one output buffer: F, K, C, per-site fields (delta, fn: U;
    ft, f_trial, ut: U x kd each), tensions."""
    o = N + 2 * N * N
    return Forces(
        f=out[:N],
        K=out[N : N + N * N].reshape(N, N),
        C=out[N + N * N : o].reshape(N, N) if with_c else None,
        delta=out[o : o + U],
        fn=out[o + U : o + 2 * U],
        ft=out[o + 2 * U : o + (2 + kd) * U].reshape(U, kd),
        f_trial=out[o + (2 + kd) * U : o + (2 + 2 * kd) * U].reshape(U, kd),
        ut=out[o + (2 + 2 * kd) * U : o + (2 + 3 * kd) * U].reshape(U, kd),
        tension=out[o + (2 + 3 * kd) * U :],
    )


def forces(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    v: FloatArray | None,
    slip: FloatArray,
    relax: FloatArray,
    factor: FloatArray,
    friction: str,
) -> Forces:
    """:func:`model.evaluate` in C (2D; the Jacobians always), for the dynamics."""
    assert _c is not None
    lay = layout(model, 0.0)
    N, U, S = lay.N, lay.U, lay.S
    inp = _inputs(prep, slip, relax, factor, np.zeros(2 * N + 1))
    kd = model.dim - 1
    ns = (2 + 3 * kd) * U
    out = np.zeros(N + 2 * N * N + ns + S)
    F = out[:N]
    K = out[N : N + N * N]
    C = out[N + N * N : N + 2 * N * N]
    site = out[N + 2 * N * N : N + 2 * N * N + ns]
    tension = out[N + 2 * N * N + ns :]
    qq = np.ascontiguousarray(q, dtype=float)
    vv = None if v is None else np.ascontiguousarray(v, dtype=float)
    _c.forces(lay.ints, lay.stat, inp, qq, vv, friction == 'clip', F, K, C, site, tension)
    return _forces(out, N, U, kd, v is not None)


# ---- design batch ----
#: sites per plate the C batch takes (its per-site scratch is on the stack; as _kernel.c)
PLATE_MAX_SITES = 4096


def plate_batch_available(n_sites: int = 1) -> bool:
    """Whether the built kernel has the design sweep's rigid-plate batch (``plate_batch``)
    for plates of ``n_sites`` sites."""
    return _c is not None and hasattr(_c, 'plate_batch') and 1 <= n_sites <= PLATE_MAX_SITES


def plate_batch(
    shared: FloatArray,
    sizes: tuple[int, int, int, int],
    curves: tuple[FloatArray, FloatArray, FloatArray],
    loads: FloatArray,
    active: NDArray[np.int64],
    state: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Equilibria of rigid-plate members in C (``design.batched``'s Newton, per member).

    ``sizes`` (U sites, J >= 1 breakpoints per curve, E couples, max iterations);
    ``shared`` (w [m], tol, plate size [m], cos of the tilt limit, site offsets r (U, 3)
    [m], inertia-like tensor (3, 3) [m^2], couple axes (E, 3)); per member (B, batch
    first): ``curves`` = (x, dk, kt): (B, U, J) breakpoints [m] and slope increments
    [N/m], (B, U) tangential stiffness [N/m]; ``loads``
    (B, 13 + E): total load force (3) [N], g (3, 3) [N m], couples tau (E) [N m], residual
    scale. ``state`` = (c (B, 3) [m], R (B, 3, 3), fn (B, U) [N], delta (B, U) [m]), all
    float64 C-contiguous, solved in place from (c, R) for the ``active`` members (fn, delta
    written where converged). Returns their iterations and status (B,): 1 converged, 2
    stalled, 0 out of iterations."""
    assert _c is not None
    B = len(loads)
    n_u, n_j, n_e, max_iter = sizes
    if n_j < 1:
        msg = f'plate_batch: curves need at least one breakpoint, got {n_j}'
        raise ValueError(msg)
    ints = np.array([n_u, n_j, n_e, max_iter, B, len(active)], dtype=np.int64)
    st = np.zeros((2, B), dtype=np.int64)
    f64 = [np.ascontiguousarray(a, dtype=float) for a in (shared, *curves, loads)]
    act = np.ascontiguousarray(active, dtype=np.int64)
    for a in state:
        if a.dtype != np.float64 or not a.flags.c_contiguous or len(a) != B:
            msg = 'plate_batch: state arrays must be float64, C-contiguous, one row per member'
            raise ValueError(msg)
    _c.plate_batch(ints, *f64, act, *state, st)
    return st[0], st[1]


# ---- uncertainty


@dataclass(frozen=True)
class Refresh:
    """One first-order refresh from :func:`sensitivities` (views of one output buffer).

    ``G`` rows: translation (3A: x, y, 0) [m], rotation (3A: 0, 0, angle) [rad], then
    the site outputs (normal force, compression, friction margin, tangential
    displacement; as ``uncertainty.Sensitivity``), per sigma of each source."""

    kkt: FloatArray  # (D, D) the KKT matrix at the point
    dq: FloatArray  # (N, n_src) dq/dz [m per unit z]
    G: FloatArray  # (6A + 3U + U kd, n_src) dy/dz sigma
    jac: FloatArray  # (d, 3U + U kd) the site outputs' derivative along their node's axes
    j_pose: FloatArray  # (6A, N) the poses' Jacobian
    forces: Forces  # the nominal evaluation at the point (K and C not kept)
    kink_ratio: FloatArray  # (U,) the breakpoint check (``Propagator._kink_ratios``)


def sensitivity_input(
    model: Model, prep: Prepared, slip: FloatArray, relax: FloatArray, factor: FloatArray
) -> FloatArray:
    """A static evaluation's input buffer, for :func:`sensitivities`' ``inp`` and ``inps``."""
    return _inputs(prep, slip, relax, factor, np.zeros(2 * model.n_dof + 1))


def sensitivities(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    lam: FloatArray,
    inp: FloatArray,
    stats: list[FloatArray],
    inps: list[FloatArray],
    steps: FloatArray,
    sigma: FloatArray,
    colour: NDArray[np.int64],
    q_step: float,
    kink_sigmas: float,
) -> Refresh | None:
    """``Propagator.sensitivities`` in one call into C (2D): the nominal evaluation at
    ``(q, lam)`` from ``inp`` (:func:`sensitivity_input` of the nominal model), one per
    source from ``stats[j]``, ``inps[j]`` (its model and inputs at ``z = steps[j]``; the
    same ``ints`` layout as ``model``), the site outputs' and poses' derivatives by steps
    of ``q_step`` [m] (the poses' moving the nodes of one ``colour`` at a time: per node,
    -1 for none; no attachment has two nodes of one colour), ``G`` per ``sigma`` and the
    breakpoint check within ``kink_sigmas`` sd. None: the KKT matrix is singular."""
    assert _c is not None and model.dim == 2
    lay = layout(model, 0.0)
    aints, astat = _attachment_layout(model)
    N, U, S, n = lay.N, lay.U, lay.S, len(stats)
    D, A, ns, nsite = N + lay.m, len(model.attachment_names), 4 * U, 5 * U
    sizes = [D * D, N * n, (6 * A + ns) * n, 2 * ns, 6 * A * N, N, nsite, S, U]
    out = np.empty(sum(sizes))
    status = _c.unc_sensitivities(
        lay.ints, lay.stat, inp, q, lam, stats, inps, steps, sigma, aints, astat,
        _bone_row(prep), colour, q_step, kink_sigmas, out,
    )  # fmt: skip
    if status:
        return None
    o = np.cumsum([0, *sizes]).tolist()
    site = o[6]
    f0 = Forces(
        f=out[o[5] : o[6]],
        K=None,
        C=None,
        delta=out[site : site + U],
        fn=out[site + U : site + 2 * U],
        ft=out[site + 2 * U : site + 3 * U].reshape(U, 1),
        f_trial=out[site + 3 * U : site + 4 * U].reshape(U, 1),
        ut=out[site + 4 * U : site + 5 * U].reshape(U, 1),
        tension=out[o[7] : o[8]],
    )
    return Refresh(
        out[: o[1]].reshape(D, D),
        out[o[1] : o[2]].reshape(N, n),
        out[o[2] : o[3]].reshape(6 * A + ns, n),
        out[o[3] : o[4]].reshape(2, ns),
        out[o[4] : o[5]].reshape(6 * A, N),
        f0,
        out[o[8] : o[9]],
    )


def uncertainty_check(
    reads: tuple[NDArray[Any], ...],
    refs: tuple[NDArray[Any], ...],
    flags: NDArray[np.int64],
    check: bool,
) -> tuple[int, int, int]:
    """``Propagator.update``'s per-input check in C (any dimension; arrays C-contiguous,
    float64 and the states int64, else ValueError). ``reads``: the input's compression
    (U,) [m], normal force (U,) [N], trial tangential force and tangential displacement
    (U, kd), pressures (U,) [Pa] and contact states (U,); ``refs``: the refresh's states
    (U,), range (lo, then hi), thresholds (4U: delta, margin, mu, kink flag) and pressure
    gaps (U, U) [Pa]. ``(1, 0, 0)`` where ``check`` and the input left the refresh's
    range, else ``(0, top, ties)`` with the per-site flags written into ``flags``, the
    highest pressure's site and how many others are within the gap of it (the
    ``_c.unc_check`` docstring)."""
    assert _c is not None
    out: tuple[int, int, int] = _c.unc_check(*reads, *refs, flags, reads[3].shape[1], check)
    return out
