"""Solvers over a :class:`~phrii_sim_node.core.model.Model` (paper §2.1.4).

* :func:`solve_steady` - Newton on the constrained equilibrium Q(q) + J^T lambda = 0,
  phi(q) = 0 with analytic Jacobians, warm-started; with ``dt`` it is a
  backward-Euler quasi-static step of the history states (slip, relaxation).
* :func:`implicit_step` - one backward-Euler dynamic step (same Newton).
* :func:`accelerations` - Udwadia-Kalaba constrained accelerations (Eq. 1) with
  Baumgarte drift control; :func:`simulate` integrates them with scipy (explicit
  RK45/DOP853, implicit Radau/BDF, or ``auto``: explicit with fall-back to
  implicit when the explicit step collapses).

A failed solve raises :class:`SolverError` with the solver's reason; no result
carries NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import BDF, DOP853, RK45, OdeSolver, Radau

from .backend import Backend
from .errors import SolverError
from .kernel import forces as kernel_forces
from .kernel import input_template
from .kernel import newton as kernel_newton
from .kernel import newton_finished as kernel_newton_finished
from .kernel import warm_step as kernel_warm_step
from .model import (
    Forces,
    Model,
    Prepared,
    angle_inputs,
    cached,
    contact_states,
    evaluate,
    friction_bound,
    friction_bound_list,
    input_loads,
    odd_curve,
    prepare_inputs,
    shear_gate,
)

FloatArray = NDArray[np.float64]


#: largest position change of one Newton iteration [m]
MAX_STEP_M = 2e-3


@dataclass
class History:
    """History states: tangential slip offsets (U, d-1) [m] and Maxwell states (U,) [m]."""

    slip: FloatArray
    relax: FloatArray

    @staticmethod
    def zero(model: Model) -> History:
        return History(np.zeros((model.n_sites, model.dim - 1)), np.zeros(model.n_sites))

    def copy(self) -> History:
        return History(self.slip.copy(), self.relax.copy())


@dataclass
class Equilibrium:
    """A converged equilibrium (or implicit step) and what it took."""

    q: FloatArray  # (N,) [m]
    lam: FloatArray  # (m,) constraint multipliers [N]
    history: History  # history after the step (slip and relaxation updated)
    forces: Forces
    iterations: int
    residual: float  # max |Q + J^T lambda| [N]
    u: FloatArray
    v: FloatArray | None = None  # (N,) velocities for a dynamic step [m/s]
    prep: Prepared | None = field(default=None, repr=False)
    # the compiled kernel's outputs at (q, prep) for outputs.estimate (kernel.Finished);
    # None where the Python path solved, or for a guess made from an equilibrium
    finished: Any = field(default=None, repr=False, compare=False)


def constraints(model: Model, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """phi (m,) [m] and its Jacobian J (m, N); phi = (|p_j - p_i|^2 - L^2) / 2L."""
    dim = model.dim
    P = q.reshape(-1, dim)
    d = P[model.con_j] - P[model.con_i]
    L = model.con_len
    phi = ((d * d).sum(axis=1) - L * L) / (2.0 * L)
    idx = _constraint_index(model)
    J = np.zeros(len(L) * q.size)
    g = (d / L[:, None]).ravel()
    J[idx.j_flat] = g
    J[idx.i_flat] = -g
    return phi, J.reshape(len(L), q.size)


@dataclass(frozen=True)
class _ConIndex:
    j_flat: NDArray[np.int64]  # flat indices of the +d/L entries of J
    i_flat: NDArray[np.int64]
    h_flat: NDArray[np.int64]  # flat indices into the (N, N) Hessian
    h_con: NDArray[np.int64]  # which constraint each Hessian entry belongs to
    h_sign: FloatArray


def _constraint_index(model: Model) -> _ConIndex:
    hit = model.cache.get(b'con_index')
    if hit is not None:
        return hit  # type: ignore[return-value]
    dim, N, m = model.dim, model.n_dof, len(model.con_len)
    k = np.arange(dim)
    rows = np.arange(m)[:, None]
    j_flat = (rows * N + model.con_j[:, None] * dim + k).ravel()
    i_flat = (rows * N + model.con_i[:, None] * dim + k).ravel()
    hf, hc, hs = [], [], []
    for c in range(m):
        i, j = model.con_i[c] * dim, model.con_j[c] * dim
        for a in range(dim):
            for r, col, sgn in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                hf.append((r + a) * N + col + a)
                hc.append(c)
                hs.append(sgn)
    out = _ConIndex(
        j_flat.astype(np.int64),
        i_flat.astype(np.int64),
        np.array(hf, dtype=np.int64),
        np.array(hc, dtype=np.int64),
        np.array(hs),
    )
    model.cache[b'con_index'] = out  # type: ignore[assignment]
    return out


def _constraint_hessian(model: Model, lam: FloatArray, N: int) -> FloatArray:
    """sum_k lambda_k d^2 phi_k / dq^2."""
    idx = _constraint_index(model)
    w = (lam / model.con_len)[idx.h_con] * idx.h_sign
    H: FloatArray = np.bincount(idx.h_flat, w, N * N).astype(float).reshape(N, N)
    return H


def kkt_matrix(model: Model, K: FloatArray, J: FloatArray, lam: FloatArray) -> FloatArray:
    """The constrained equilibrium's Jacobian [[K + sum lam_k Hess phi_k, J^T], [J, 0]] for the
    element stiffness ``K`` (N, N), the constraint Jacobian ``J`` (m, N), multipliers ``lam``."""
    N, m = K.shape[0], len(lam)
    A = np.zeros((N + m, N + m))
    A[:N, :N] = K + _constraint_hessian(model, lam, N)
    A[:N, N:] = J.T
    A[N:, :N] = J
    return A


def relax_factor(model: Model, dt: float | None) -> FloatArray:
    """The Maxwell branches' backward-Euler factor 1/(1 + dt/tau) (0: fully relaxed)."""
    if dt is None or math.isinf(dt):
        return np.zeros(model.n_sites)
    return 1.0 / (1.0 + dt / model.tau)


def _update_history(model: Model, f: Forces, hist: History, factor: FloatArray) -> History:
    """Backward-Euler update of relaxation states and return-mapping of slip."""
    # the Maxwell branch relaxes towards the current compression; out of contact
    # (delta < 0) it relaxes towards zero, so re-contact starts without a jump
    relax = hist.relax + (np.maximum(f.delta, 0.0) - hist.relax) * (1.0 - factor)
    slip = hist.slip.copy()
    bounds = friction_bound_list(model, f.fn.tolist())
    for u_, (bound, row) in enumerate(zip(bounds, f.f_trial.tolist(), strict=True)):
        for k_, trial in enumerate(row):
            if abs(trial) > bound:
                # displacement at which the elastic tangential force equals the bound
                x = _invert_odd(model, u_, math.copysign(bound, trial))
                slip[u_, k_] += float(f.ut[u_, k_]) - x
    return History(slip, relax)


def _invert_odd(model: Model, u: int, force: float) -> float:
    """Tangential displacement at which site ``u``'s elastic tangential force is ``force``."""
    if force == 0.0:
        return 0.0  # the curve is odd: a lifted site's spring returns to rest exactly
    tk0, tx, tdk = model.tk0[u : u + 1], model.tx[u : u + 1], model.tdk[u : u + 1]
    x = force / float(model.tk0[u])
    for _ in range(50):
        fa, dfa = odd_curve(np.array([[x]]), tk0, tx, tdk, model.smoothing)
        step = (float(fa[0, 0]) - force) / float(dfa[0, 0])
        x -= step
        if abs(step) < 1e-15:
            break
    return x


def prepare(model: Model, u: FloatArray, fastened: FloatArray | None = None) -> Prepared:
    """Validated inputs and everything they fix for a solve (:func:`prepare_inputs`), the
    straps' fastened lengths solved here unless given."""
    return prepare_inputs(model, u, fastened_lengths if fastened is None else fastened)


def fastened_lengths(
    model: Model,
    u: FloatArray,
    R: FloatArray,
    o: FloatArray,
    anchor: FloatArray,
    normal: FloatArray,
    tangent: FloatArray,
    seg_pre: FloatArray,
) -> FloatArray:
    if len(model.seg_i) == 0:
        return model.seg_l0
    key = seg_pre.tobytes() + u[angle_inputs(model)].tobytes()
    table: dict[bytes, FloatArray] = model.cache.setdefault(b'fastened', {})  # type: ignore[arg-type,assignment]
    hit = table.get(key)
    if hit is not None:
        return hit
    prep = Prepared(
        u,
        R,
        o,
        anchor,
        normal,
        tangent,
        np.zeros(model.n_sites),
        seg_pre,
        np.zeros(len(model.moment_input)),
        model.seg_l0,
        np.zeros(len(model.seg_i)),
        np.zeros((len(model.force_node), model.dim)),
    )
    eq = _newton(
        model,
        prep,
        model.q_ref.copy(),
        np.zeros(len(model.con_len)),
        History.zero(model),
        np.zeros(model.n_sites),
        None,
        1e-10,
        80,
    )
    P = eq.q.reshape(-1, model.dim)
    lengths = np.sqrt(((P[model.seg_j] - P[model.seg_i]) ** 2).sum(axis=1))
    if len(table) > 64:
        table.clear()
    table[key] = lengths
    return np.asarray(lengths, dtype=float)


def _torque_columns(model: Model) -> NDArray[np.int64]:
    """The inputs that enter only as torque terms (:func:`model.input_loads`)."""
    torque = set(model.moment_input.tolist()) | set(model.thickening_inputs.tolist())
    other = set(angle_inputs(model).tolist()) | set(model.pretension_index.tolist())
    other |= set(model.force_input.tolist())
    return np.array(sorted(torque - other), dtype=np.int64)


def _static_hit(
    model: Model, u: FloatArray
) -> tuple[bytes, tuple[Prepared, tuple[FloatArray, FloatArray]] | None]:
    """The key of ``u`` (float64) among the kept static inputs, and the :class:`Prepared`
    and kernel input buffer kept for the last ones where ``u`` differs from them only in
    finite torque-driven columns (else None)."""
    cols = cached(model, b'torque_columns', lambda: _torque_columns(model))
    key = u.copy()
    if u.shape == (len(model.input_names),):
        key[cols] = 0.0
    kb = key.tobytes()
    hit: Any = model.cache.get(b'static_inputs')
    if hit is not None and hit[0] == kb and all(map(math.isfinite, u[cols].tolist())):
        return kb, (hit[1], hit[2])
    return kb, None


def static_template(
    model: Model, u: FloatArray
) -> tuple[Prepared, tuple[FloatArray, FloatArray]] | None:
    """For inputs ``u`` (n_inputs,) float64 that differ from the last static solve's only in
    their torque-driven columns: that solve's :class:`Prepared` (its torque terms are not
    ``u``'s) and kernel input buffer (:func:`kernel.warm_step`); else None."""
    return _static_hit(model, u)[1]


def torqued(
    base: Prepared, u: FloatArray, thickening: FloatArray, moment_tau: FloatArray
) -> Prepared:
    """``base`` for inputs ``u`` that differ from its own only in the torque-driven
    columns: its geometry, fastened lengths and loads, with ``u``'s torque terms (built
    field by field: ``dataclasses.replace`` costs more, once per live input)."""
    return Prepared(
        u,
        base.bone_R,
        base.bone_o,
        base.anchor,
        base.normal,
        base.tangent,
        thickening,
        base.seg_pretension,
        moment_tau,
        base.seg_fastened,
        base.seg_k,
        base.force_vec,
    )


def _static_inputs(model: Model, u: FloatArray) -> tuple[Prepared, tuple[FloatArray, FloatArray]]:
    """:func:`prepare` for ``u`` and the kernel's input buffer for it
    (:func:`kernel.input_template`). Inputs that differ from the last ones only in the
    torque-driven columns (a controller's stream) reuse the last geometry, fastened
    lengths and buffer: only the torque terms (:func:`model.input_loads`) are new."""
    u = np.asarray(u, dtype=float)
    kb, hit = _static_hit(model, u)
    if hit is not None:
        return torqued(hit[0], u, *input_loads(model, u)), hit[1]
    prep = prepare(model, u)  # validates u
    template = input_template(model, prep)
    model.cache[b'static_inputs'] = (kb, prep, template)  # type: ignore[assignment]
    return prep, template


def solve_steady(
    model: Model,
    u: FloatArray,
    guess: Equilibrium | None = None,
    history: History | None = None,
    dt: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 60,
    *,
    fallbacks: bool = True,
) -> Equilibrium:
    """Static equilibrium for inputs ``u``, warm-started from ``guess``.

    ``dt`` None: history states held (slip) and fully relaxed (Maxwell); a
    number: a quasi-static step of that length [s] from ``history``.
    ``fallbacks`` False: raise as soon as Newton from the start fails, without the
    (much slower) pseudo-transient settling and load continuation, for callers that
    have a cheaper way round first.
    """
    hist = (
        history
        if history is not None
        else (guess.history if guess is not None else History.zero(model))
    )
    factor = relax_factor(model, dt)
    if model.backend is Backend.COMPILED:
        # the same Newton and outputs in C, from an input buffer kept per non-torque inputs
        prep, template = _static_inputs(model, u)
        q0 = guess.q if guess is not None else model.q_ref
        lam0 = guess.lam if guess is not None else np.zeros(len(model.con_len))
        u_, slip, relax, q_, lam_ = (
            np.ascontiguousarray(a, dtype=float) for a in (prep.u, hist.slip, hist.relax, q0, lam0)
        )
        try:
            w = kernel_warm_step(
                model, template, u_, slip, relax, math.inf if dt is None else dt, (q_, lam_),
                None, 0.0, tol, max_iter, MAX_STEP_M,
            )  # fmt: skip
            out = w.finished
            return Equilibrium(
                w.q, w.lam, History(out.slip, out.relax), w.forces, w.iterations, w.residual,
                prep.u, None, prep, out,
            )  # fmt: skip
        except SolverError as first:
            if not fallbacks:
                raise
            reasons = [str(first)]
        q0, lam0 = q0.copy(), lam0.copy()
    else:
        prep = prepare(model, u)
        q0 = guess.q.copy() if guess is not None else model.q_ref.copy()
        lam0 = guess.lam.copy() if guess is not None else np.zeros(len(model.con_len))
        try:
            return _newton(model, prep, q0, lam0, hist, factor, None, tol, max_iter)
        except SolverError as first:
            if not fallbacks:
                raise
            reasons = [str(first)]
    # Newton alone failed: let the damped dynamics settle (pseudo-transient), then load
    # continuation from the unloaded state
    for name, fallback in (
        ('pseudo-transient settling', _pseudo_transient),
        ('load continuation', _continuation),
    ):
        try:
            return fallback(model, prep, q0, lam0, hist, factor, tol, max_iter)
        except SolverError as err:
            reasons.append(f'{name}: {err}')
    raise SolverError('; '.join(reasons))


def _pseudo_transient(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    lam: FloatArray,
    hist: History,
    factor: FloatArray,
    tol: float,
    max_iter: int,
) -> Equilibrium:
    """Backward-Euler steps of the damped dynamics with growing dt, then a Newton polish."""
    v = np.zeros_like(q)
    dt = 1e-3
    for _ in range(200):
        try:
            st = _newton(model, prep, q + dt * v, lam, hist, factor, (q, v, dt), 1e-9, 30)
        except SolverError:
            dt *= 0.25
            if dt < 1e-7:
                raise
            continue
        assert st.v is not None
        q, lam, v = st.q, st.lam, st.v
        if float(np.abs(v).max()) * dt < 1e-9:
            break
        dt = min(dt * 2.0, 10.0)
    return _newton(model, prep, q, lam, hist, factor, None, tol, max_iter)


def _continuation(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    lam: FloatArray,
    hist: History,
    factor: FloatArray,
    tol: float,
    max_iter: int,
) -> Equilibrium:
    """Solve by stepping the external loads from zero, halving steps that fail."""
    from dataclasses import replace

    def at(s: float) -> Prepared:
        return replace(
            prep,
            moment_tau=s * prep.moment_tau,
            force_vec=s * prep.force_vec,
            thickening=s * prep.thickening,
        )

    eq = _newton(
        model,
        at(0.0),
        model.q_ref.copy(),
        np.zeros(len(model.con_len)),
        hist,
        factor,
        None,
        tol,
        max_iter,
    )
    s, ds = 0.0, 0.25
    while s < 1.0:
        s_try = min(1.0, s + ds)
        try:
            eq = _newton(model, at(s_try), eq.q, eq.lam, hist, factor, None, tol, max_iter)
            s = s_try
            ds = min(0.5, ds * 1.5)
        except SolverError:
            ds *= 0.5
            if ds < 1e-4:
                raise
    eq.prep = prep
    return eq


def implicit_step(
    model: Model,
    u: FloatArray,
    state: Equilibrium,
    dt: float,
    tol: float = 1e-10,
    max_iter: int = 60,
) -> Equilibrium:
    """One backward-Euler step of length ``dt`` [s] of the constrained dynamics."""
    if not dt > 0.0:
        msg = f'implicit_step: dt must be positive, got {dt}'
        raise SolverError(msg)
    prep = prepare(model, u)
    v0 = state.v if state.v is not None else np.zeros_like(state.q)
    factor = relax_factor(model, dt)
    return _newton(
        model,
        prep,
        state.q + dt * v0,
        state.lam,
        state.history,
        factor,
        (state.q, v0, dt),
        tol,
        max_iter,
    )


def _newton(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    lam: FloatArray,
    hist: History,
    factor: FloatArray,
    dyn: tuple[FloatArray, FloatArray, float] | None,
    tol: float,
    max_iter: int,
) -> Equilibrium:
    N = q.size
    M = model.mass
    if model.backend is Backend.COMPILED:
        args = (model, prep, q, lam, hist.slip, hist.relax, factor, dyn, tol, max_iter, MAX_STEP_M)
        # the same Newton as below, in C; SolverError saying why unless it converged
        if dyn is None:
            # static: the history update and the outputs are done in C as well
            q, lam, f, it, rmax, out = kernel_newton_finished(*args)
            return Equilibrium(
                q, lam, History(out.slip, out.relax), f, it, rmax, prep.u, None, prep, out
            )
        q, lam, f, it, rmax = kernel_newton(*args)
        hist_new = _update_history(model, f, hist, factor)
        vel = None if dyn is None else (q - dyn[0]) / dyn[2]
        return Equilibrium(q, lam, hist_new, f, it, rmax, prep.u, vel, prep)

    def residual(
        qq: FloatArray, ll: FloatArray, jac: bool
    ) -> tuple[FloatArray, FloatArray | None, Forces]:
        if dyn is None:
            f = evaluate(model, prep, qq, None, hist.slip, hist.relax, factor, 'clip', jac)
            r = f.f.copy()
            KK = f.K
        else:
            q0, v0, dt = dyn
            vv = (qq - q0) / dt
            f = evaluate(model, prep, qq, vv, hist.slip, hist.relax, factor, 'clip', jac)
            r = f.f - M * ((vv - v0) / dt)
            KK = None if f.K is None or f.C is None else f.K + f.C / dt - np.diag(M) / dt**2
        phi, J = constraints(model, qq)
        r_full = np.concatenate([r + J.T @ ll, phi])
        if not jac or KK is None:
            return r_full, None, f
        return r_full, kkt_matrix(model, KK, J, ll), f

    r, A, f = residual(q, lam, True)
    norm = _res_norm(r, N)
    if not math.isfinite(norm):
        msg = 'steady-state Newton: non-finite residual at the start'
        raise SolverError(msg)
    it = 0
    while norm > tol:
        if it >= max_iter:
            msg = (
                f'steady-state Newton did not converge in {max_iter} iterations '
                f'(residual {norm:.3e} N)'
            )
            raise SolverError(msg)
        assert A is not None
        try:
            step = np.linalg.solve(A, -r)
        except np.linalg.LinAlgError as err:
            msg = (
                f'steady-state Newton: singular Jacobian ({err}); the attachment is not held '
                'in some direction (lost contact everywhere, or a free node)'
            )
            raise SolverError(msg) from err
        if not np.all(np.isfinite(step)):
            msg = 'steady-state Newton: non-finite step (singular Jacobian)'
            raise SolverError(msg)
        # trust region on positions (contact is strongly nonlinear), then backtracking
        biggest = float(np.abs(step[:N]).max(initial=0.0))
        alpha = min(1.0, MAX_STEP_M / biggest) if biggest > 0 else 1.0
        while True:
            q_new, lam_new = q + alpha * step[:N], lam + alpha * step[N:]
            r_new, A_new, f_new = residual(q_new, lam_new, True)
            n_new = _res_norm(r_new, N)
            if n_new < norm or alpha < 1e-4:
                break
            alpha *= 0.5
        q, lam, r, A, f, norm = q_new, lam_new, r_new, A_new, f_new, n_new
        it += 1
        if not math.isfinite(norm):
            msg = 'steady-state Newton diverged (non-finite residual)'
            raise SolverError(msg)
    new_hist = _update_history(model, f, hist, factor)
    v = None if dyn is None else (q - dyn[0]) / dyn[2]
    return Equilibrium(
        q, lam, new_hist, f, it, float(np.abs(r[:N]).max(initial=0.0)), prep.u, v, prep
    )


def _res_norm(r: FloatArray, N: int) -> float:
    # forces [N] and constraint violations [m] on comparable scales (1 um ~ 1e-6 N)
    return float(max(np.abs(r[:N]).max(initial=0.0), 1e3 * np.abs(r[N:]).max(initial=0.0)))


# ------------------------------------------------------------------ dynamics (Eq. 1)


def forces(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    v: FloatArray | None,
    slip: FloatArray,
    relax: FloatArray,
    factor: FloatArray,
    friction: str,
    jacobian: bool,
) -> Forces:
    """:func:`model.evaluate` on the model's backend (the compiled one always returns the
    Jacobians; the reference computes them only when asked)."""
    if model.backend is Backend.COMPILED:
        return kernel_forces(model, prep, q, v, slip, relax, factor, friction)
    return evaluate(model, prep, q, v, slip, relax, factor, friction, jacobian)


@dataclass(frozen=True)
class DynamicsOptions:
    baumgarte_alpha: float = 200.0  # [1/s]
    baumgarte_beta: float = 200.0  # [1/s]


def pack(model: Model, q: FloatArray, v: FloatArray, hist: History) -> FloatArray:
    return np.concatenate([q, v, hist.slip.ravel(), hist.relax])


def unpack(model: Model, x: FloatArray) -> tuple[FloatArray, FloatArray, History]:
    N, U, k = model.n_dof, model.n_sites, model.dim - 1
    q, v = x[:N], x[N : 2 * N]
    slip = x[2 * N : 2 * N + U * k].reshape(U, k)
    relax = x[2 * N + U * k :]
    return q, v, History(slip, relax)


def accelerations(
    model: Model,
    prep: Prepared,
    q: FloatArray,
    v: FloatArray,
    hist: History,
    opts: DynamicsOptions = DynamicsOptions(),
) -> tuple[FloatArray, Forces]:
    """Udwadia-Kalaba: M qdd = Q + M^1/2 (A M^-1/2)^+ (b - A M^-1 Q)   (Eq. 1).

    Constraints phi = (|d|^2 - L^2)/2L, differentiated twice: A qdd = b with
    A = J and b = -|d_dot|^2/L - 2 alpha phi_dot - beta^2 phi (Baumgarte).
    """
    f = forces(model, prep, q, v, hist.slip, hist.relax, np.ones(model.n_sites), 'none', False)
    Q = f.f
    Minv = 1.0 / model.mass
    if len(model.con_len) == 0:
        return Q * Minv, f
    phi, A = constraints(model, q)
    dim = model.dim
    V = v.reshape(-1, dim)
    dd = V[model.con_j] - V[model.con_i]
    phid = A @ v
    b = (
        -(dd * dd).sum(axis=1) / model.con_len
        - 2.0 * opts.baumgarte_alpha * phid
        - opts.baumgarte_beta**2 * phi
    )
    Mis = np.sqrt(Minv)
    AMis = A * Mis[None, :]
    corr = Mis * (np.linalg.pinv(AMis) @ (b - A @ (Q * Minv)))
    return Q * Minv + corr, f


def rhs(
    model: Model, opts: DynamicsOptions = DynamicsOptions()
) -> Callable[[float, FloatArray, Prepared], FloatArray]:
    """ODE right-hand side x' = f(t, x; prepared inputs), x = [q, v, slip, relax]."""

    def fun(t: float, x: FloatArray, prep: Prepared) -> FloatArray:
        q, v, hist = unpack(model, x)
        a, f = accelerations(model, prep, q, v, hist, opts)
        # viscoplastic slip: the spring anchor moves while |f_t| exceeds mu*Fn
        bound = friction_bound(model, f.fn)[:, None]
        excess = np.where(np.isfinite(bound), np.maximum(np.abs(f.f_trial) - bound, 0.0), 0.0)
        slip_rate = np.sign(f.f_trial) * excess / model.slip_viscosity
        target = np.maximum(f.delta, 0.0)
        relax_rate = np.where(model.km > 0.0, (target - hist.relax) / model.tau, 0.0)
        return np.concatenate([v, a, slip_rate.ravel(), relax_rate])

    return fun


def rhs_jacobian(
    model: Model, opts: DynamicsOptions = DynamicsOptions()
) -> Callable[[float, FloatArray, Prepared], FloatArray]:
    """Approximate Jacobian of :func:`rhs` for the implicit integrators.

    With G = M^-1/2 (A M^-1/2)^+, the accelerations are a = (I - G A) M^-1 Q + G b;
    the derivative keeps the element stiffness K and damping C through that
    projection and the Baumgarte terms of b, and drops the (small) derivatives of
    the constraint directions themselves. Radau and BDF only need it to converge
    their Newton iterations; accuracy is still governed by rtol/atol.
    """
    N, U, kd = model.n_dof, model.n_sites, model.dim - 1

    def jac(t: float, x: FloatArray, prep: Prepared) -> FloatArray:
        q, v, hist = unpack(model, x)
        f = forces(model, prep, q, v, hist.slip, hist.relax, np.ones(U), 'none', True)
        assert f.K is not None and f.C is not None
        Minv = 1.0 / model.mass
        n = x.size
        Jx = np.zeros((n, n))
        Jx[:N, N : 2 * N] = np.eye(N)
        if len(model.con_len):
            _, A = constraints(model, q)
            Mis = np.sqrt(Minv)
            G = Mis[:, None] * np.linalg.pinv(A * Mis[None, :])
            proj = np.eye(N) - G @ A
            da_dq = proj @ (Minv[:, None] * f.K) - opts.baumgarte_beta**2 * (G @ A)
            da_dv = proj @ (Minv[:, None] * f.C) - 2.0 * opts.baumgarte_alpha * (G @ A)
        else:
            proj = np.eye(N)
            da_dq = Minv[:, None] * f.K
            da_dv = Minv[:, None] * f.C
        Jx[N : 2 * N, :N] = da_dq
        Jx[N : 2 * N, N : 2 * N] = da_dv
        dim = model.dim
        sn = model.site_node
        _, k_tr = odd_curve(f.ut, model.tk0, model.tx, model.tdk, model.smoothing)
        gate = f.fn > 0.0
        g, _ = shear_gate(f.delta, f.fn > 0.0, model.smoothing)
        for u_ in range(U):
            rows = slice(sn[u_] * dim, sn[u_] * dim + dim)
            for k_ in range(kd):
                col = 2 * N + u_ * kd + k_
                dF = np.zeros(N)
                dF[rows] = g[u_] * k_tr[u_, k_] * prep.tangent[u_, k_]
                Jx[N : 2 * N, col] = proj @ (Minv * dF)
            col = 2 * N + U * kd + u_
            dF = np.zeros(N)
            dF[rows] = -(model.km[u_] * gate[u_]) * prep.normal[u_]
            Jx[N : 2 * N, col] = proj @ (Minv * dF)
            if model.km[u_] > 0.0:
                Jx[col, col] = -1.0 / model.tau[u_]
                Jx[col, rows] = -prep.normal[u_] / model.tau[u_]
        bound = friction_bound(model, f.fn)[:, None]
        sliding = np.abs(f.f_trial) > bound
        for u_, k_ in zip(*np.nonzero(sliding), strict=True):
            col = 2 * N + u_ * kd + k_
            Jx[col, col] = -k_tr[u_, k_] / model.slip_viscosity
        return Jx

    return jac


@dataclass
class Trajectory:
    t: FloatArray  # (T,) [s]
    x: FloatArray  # (T, n_state)
    method: str  # what actually integrated the last segment
    fallback_at: float | None  # time at which the explicit solver handed over, if it did
    n_steps: int


_SOLVERS: dict[str, type[OdeSolver]] = {'RK45': RK45, 'DOP853': DOP853, 'Radau': Radau, 'BDF': BDF}


def simulate(
    model: Model,
    x0: FloatArray,
    t_end: float,
    u: FloatArray | Callable[[float], FloatArray],
    method: str = 'auto',
    rtol: float = 1e-8,
    atol: float = 1e-10,
    t_eval: FloatArray | None = None,
    max_step: float = math.inf,
    collapse_steps: int = 2000,
    opts: DynamicsOptions = DynamicsOptions(),
) -> Trajectory:
    """Integrate from state ``x0`` over [0, t_end] [s] with inputs ``u`` (constant or u(t)).

    ``method='auto'`` starts explicit (RK45) and falls back to implicit (Radau)
    when the explicit step collapses: ``collapse_steps`` consecutive steps each
    shorter than t_end * 1e-6, or more than 50 * collapse_steps steps in all.
    """
    if method not in (*_SOLVERS, 'auto'):
        msg = f'unknown method "{method}" (choose from {[*_SOLVERS, "auto"]})'
        raise SolverError(msg)
    fun = rhs(model, opts)
    jfun = rhs_jacobian(model, opts)
    cache: dict[bytes, Prepared] = {}

    def inputs_at(t: float) -> Prepared:
        uu = u(t) if callable(u) else u
        key = np.asarray(uu, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = prepare(model, np.asarray(uu, dtype=float))
        return cache[key]

    def f(t: float, x: FloatArray) -> FloatArray:
        return fun(t, x, inputs_at(t))

    def jac(t: float, x: FloatArray) -> FloatArray:
        return jfun(t, x, inputs_at(t))

    def make(name: str, t0: float, y0: FloatArray) -> OdeSolver:
        kw: dict[str, object] = {'rtol': rtol, 'atol': atol, 'max_step': max_step}
        if name in ('Radau', 'BDF'):
            kw['jac'] = jac
        return _SOLVERS[name](f, t0, y0, t_end, **kw)

    ts, xs = [0.0], [np.asarray(x0, dtype=float)]
    t_grid = None if t_eval is None else np.asarray(t_eval, dtype=float)
    current = 'RK45' if method == 'auto' else method
    solver = make(current, 0.0, xs[0])
    small, steps, fallback_at = 0, 0, None
    out_t, out_x = [], []
    if t_grid is not None and t_grid.size and t_grid[0] == 0.0:
        out_t.append(0.0)
        out_x.append(xs[0])
    while solver.status == 'running':
        msg = solver.step()
        steps += 1
        if solver.status == 'failed':
            if method == 'auto' and current == 'RK45':
                fallback_at = solver.t
                current = 'Radau'
                solver = make('Radau', solver.t, solver.y)
                continue
            raise SolverError(f'{current} failed at t = {solver.t:.6g} s: {msg}')
        if t_grid is not None:
            sel = t_grid[(t_grid > solver.t_old) & (t_grid <= solver.t)]
            if sel.size:
                dense = solver.dense_output()
                for tt in sel:
                    out_t.append(float(tt))
                    out_x.append(np.asarray(dense(tt)))
        else:
            ts.append(solver.t)
            xs.append(solver.y.copy())
        if method == 'auto' and current == 'RK45':
            small = small + 1 if (solver.step_size or 0.0) < t_end * 1e-6 else 0
            if small >= collapse_steps or steps > 50 * collapse_steps:
                fallback_at = solver.t
                current = 'Radau'
                solver = make('Radau', solver.t, solver.y)
    y_last = solver.y
    if not np.all(np.isfinite(y_last)):
        raise SolverError(f'{current} produced a non-finite state')
    if t_grid is not None:
        return Trajectory(np.asarray(out_t), np.asarray(out_x), current, fallback_at, steps)
    return Trajectory(np.asarray(ts), np.asarray(xs), current, fallback_at, steps)


__all__ = [
    'DynamicsOptions',
    'Equilibrium',
    'History',
    'Trajectory',
    'accelerations',
    'constraints',
    'contact_states',
    'implicit_step',
    'pack',
    'rhs',
    'simulate',
    'solve_steady',
    'unpack',
]
