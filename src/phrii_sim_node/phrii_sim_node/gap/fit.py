"""Fitting a model variant to measured points: bounded least squares over the baseline's
uncertain parameters (priors) and the effects' parameters, the calibration of the motion
capture profiled out, and the scores used to compare variants (BIC, block
cross-validation) and to judge each parameter (Fisher information).

Residuals are in units of the measurement noise (z = (y - prediction) / sigma), so
``rmse`` 1.0 means "at the noise". The calibration of each session is linear given the
model's outputs and is solved in closed form at every evaluation (variable projection):
a rotation offset, the marker frame's origin (two terms) and its offset from the plate
(two terms, which rotate with the plate), and a correction to the mocap clock offset
(the model's rate of change times a small time shift).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, lsq_linear

from ..core.errors import ConfigError, SolverError
from ..core.model import Model, compile_model
from ..core.network import Network
from . import catalogue
from .data import Points
from .runner import Runner, turned_over

FloatArray = NDArray[np.float64]

N_CAL = 6  # calibration terms per session
FOLDS = 5
BLOCK = 6  # consecutive points per cross-validation block
PENALTY = 1.0e3  # residual (in noise units) returned when a solve fails


@dataclass(frozen=True)
class Param:
    """One fitted parameter: a prior multiplier (``effect`` None) or an effect parameter."""

    name: str  # prior name, or 'effect.param'
    path: str  # override path for priors; the parameter name for effects
    effect: str | None
    lower: float
    upper: float
    nominal: float
    log: bool

    def to_x(self, v: float) -> float:
        return math.log(v) if self.log else v

    def from_x(self, x: float) -> float:
        return math.exp(x) if self.log else x

    def at_bound(self, x: float) -> bool:
        """Whether ``x`` (transformed) sits at a search bound: within 0.1% of the range."""
        lo, hi = self.to_x(self.lower), self.to_x(self.upper)
        return min(abs(x - lo), abs(hi - x)) < 1e-3 * (hi - lo)


@dataclass
class Session:
    """A measured session ready to fit: its points and its model runner."""

    points: Points
    runner: Runner


@dataclass
class Fit:
    effects: tuple[str, ...]
    params: list[Param]
    values: dict[str, float]  # by Param.name
    chi2: float
    n_res: int
    k: int  # fitted parameters incl. calibration
    z: FloatArray  # (N,) residuals in noise units, sessions stacked, (n, 3) each
    jac: FloatArray  # (N, p + cal) Jacobian of z wrt transformed params and calibration
    x: FloatArray
    cv_z: FloatArray = field(default_factory=lambda: np.zeros(0))
    pred: list[FloatArray] = field(default_factory=list)  # per session (n, 3) incl. calibration
    calibration: list[FloatArray] = field(default_factory=list)
    failed: bool = False

    @property
    def bic(self) -> float:
        return self.chi2 + self.k * math.log(self.n_res)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.z**2)))

    @property
    def cv_rmse(self) -> float:
        return float(np.sqrt(np.mean(self.cv_z**2)))

    def effect_params(self, effect: str) -> dict[str, float]:
        return {p.path: self.values[p.name] for p in self.params if p.effect == effect}

    def prior_values(self) -> dict[str, float]:
        return {p.path: self.values[p.name] for p in self.params if p.effect is None}


def prior_params(
    net: Network, widen: float = 1.0, frozen: tuple[str, ...] = (), kept: tuple[str, ...] = ()
) -> list[Param]:
    """The config's priors as parameters, but the ``frozen`` (by path); ``widen`` stretches
    each range about its nominal (:meth:`Prior.span`), but the ``kept``'s."""
    out = []
    for pr in net.priors:
        if pr.path in frozen:
            continue
        # a placement linear about its nominal, a scale in log
        lo, hi = pr.span(1.0 if pr.path in kept else widen)
        if not pr.additive:
            lo, hi = math.exp(lo), math.exp(hi)
        out.append(Param(pr.name, pr.path, None, lo, hi, pr.nominal, not pr.additive))
    return out


#: priors an effect replaces (the effect's parameter sets the same physical quantity)
REPLACES: dict[str, tuple[str, ...]] = {'strap_elasticity': ('straps.*.stiffness_scale',)}


def effect_params(effect: str) -> list[Param]:
    out = []
    for p, (lo, hi) in catalogue.bounds(effect).items():
        log = catalogue.TRANSFORM[effect][p] == 'log'
        default = catalogue.STARTS[effect][p][0]
        out.append(Param(f'{effect}.{p}', p, effect, lo, hi, default, log))
    return out


def build_model(
    net: Network, params: list[Param], values: dict[str, float], effects: tuple[str, ...]
) -> Model:
    n = net
    for e in effects:
        n = catalogue.switched_on(n, e, {p.path: values[p.name] for p in params if p.effect == e})
    overrides = {p.path: values[p.name] for p in params if p.effect is None}
    return compile_model(n, overrides)


def _cal_design(f: FloatArray, fdot: FloatArray) -> FloatArray:
    """(n, 3, N_CAL) design of the calibration terms for outputs f and their rates fdot."""
    n = len(f)
    a_cal = np.zeros((n, 3, N_CAL))
    c, s = np.cos(f[:, 0]), np.sin(f[:, 0])
    a_cal[:, 0, 0] = 1.0
    a_cal[:, 1, 1] = 1.0
    a_cal[:, 2, 2] = 1.0
    a_cal[:, 1, 3], a_cal[:, 1, 4] = c, -s
    a_cal[:, 2, 3], a_cal[:, 2, 4] = s, c
    a_cal[:, :, 5] = fdot
    return a_cal


def _rates(points: Points, f: FloatArray) -> FloatArray:
    """d f / dt [1/s] along ramps from neighbouring ramp points (zero at holds)."""
    out = np.zeros_like(f)
    idx = np.flatnonzero(np.array([k == 'ramp' for k in points.kind]))
    # each ramp point's neighbours on either side when they are ramp points too
    lo = np.where(np.r_[False, idx[1:] == idx[:-1] + 1], idx - 1, idx)
    hi = np.where(np.r_[idx[:-1] + 1 == idx[1:], False], idx + 1, idx)
    ok = (hi > lo) & (points.t[hi] - points.t[lo] < 0.5)
    i, lo, hi = idx[ok], lo[ok], hi[ok]
    out[i] = (f[hi] - f[lo]) / (points.t[hi] - points.t[lo])[:, None]
    return out


def calibrate(points: Points, f: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Weighted least-squares calibration: (z (n, 3), prediction (n, 3), beta (N_CAL,)),
    and the design is returned through :func:`design_of`."""
    a_cal = _cal_design(f, _rates(points, f))
    w = 1.0 / points.sigma
    aw = (a_cal * w[:, :, None]).reshape(-1, N_CAL)
    rw = ((points.y - f) * w).reshape(-1)
    beta, *_ = np.linalg.lstsq(aw, rw, rcond=None)
    pred = f + np.einsum('nkc,c->nk', a_cal, beta)
    z = np.asarray((points.y - pred) * w, dtype=float)
    return z, np.asarray(pred, dtype=float), np.asarray(beta, dtype=float)


def design_of(points: Points, f: FloatArray) -> FloatArray:
    """(3n, N_CAL) Jacobian of z with respect to the calibration terms."""
    a_cal = _cal_design(f, _rates(points, f))
    return -(a_cal / points.sigma[:, :, None]).reshape(-1, N_CAL)


class Objective:
    """z(x) for one model variant over all sessions (counts model runs)."""

    def __init__(
        self, net: Network, sessions: list[Session], params: list[Param], effects: tuple[str, ...]
    ) -> None:
        self.net, self.sessions, self.params, self.effects = net, sessions, params, effects
        self.runs = 0
        self.last_f: list[FloatArray] = []
        self.fallbacks = True  # False: a solve needing the core's slow settling fails

    def values(self, x: FloatArray) -> dict[str, float]:
        return {p.name: p.from_x(float(v)) for p, v in zip(self.params, x, strict=True)}

    def __call__(self, x: FloatArray) -> FloatArray:
        penalty = np.full(sum(3 * ss.points.n for ss in self.sessions), PENALTY)
        self.last_f = []  # a failed run leaves no outputs behind (never another x's)
        try:  # the core's series() rejects coinciding kinks at some parameter values
            model = build_model(self.net, self.params, self.values(x), self.effects)
        except ConfigError:
            return penalty
        zs = []
        fs = []
        for s in self.sessions:
            self.runs += 1
            try:
                f = s.runner.run(model, x, self.fallbacks)
            except SolverError:
                return penalty
            if turned_over(f) is not None:
                # outside the model's domain (no session shows a plate on its edge), where
                # the quasi-static path also has more than one branch
                return penalty
            fs.append(f)
            zs.append(calibrate(s.points, f)[0].reshape(-1))
        self.last_f = fs
        return np.concatenate(zs)


def fit(
    net: Network,
    sessions: list[Session],
    params: list[Param],
    effects: tuple[str, ...],
    start: dict[str, float],
    max_nfev: int = 12,
    tight: bool = False,
) -> Fit:
    """Bounded least squares from ``start`` (values by Param.name); ``tight``: to
    convergence (relative cost change 1e-8), for the baseline that every candidate is
    compared with."""
    obj = Objective(net, sessions, params, effects)
    lo = np.array([p.to_x(p.lower) for p in params])
    hi = np.array([p.to_x(p.upper) for p in params])
    x0 = np.clip(np.array([p.to_x(start[p.name]) for p in params]), lo + 1e-9, hi - 1e-9)
    if params:
        res = least_squares(
            obj,
            x0,
            bounds=(lo, hi),
            x_scale='jac',
            diff_step=1e-4,
            ftol=1e-8 if tight else 1e-4,
            xtol=1e-8 if tight else 1e-5,
            gtol=1e-6,
            max_nfev=max_nfev,
        )
        return finish(obj, res.x, np.asarray(res.jac))
    return finish(obj, x0, np.zeros((0, 0)))


def fd_step(p: Param, x: float) -> float:
    """The forward-difference step of parameter ``p`` at ``x`` (transformed): relative,
    and backwards where a step forwards would cross the upper bound."""
    h = 1e-4 * max(1.0, abs(x))
    return -h if x + h > p.to_x(p.upper) else h


def room(f: Fit) -> tuple[FloatArray, FloatArray]:
    """How far ``f``'s fitted parameters may move (transformed) before their bounds."""
    npar = len(f.params)
    lo = np.array([q.to_x(q.lower) for q in f.params]) - f.x[:npar]
    hi = np.array([q.to_x(q.upper) for q in f.params]) - f.x[:npar]
    return lo, hi


def finish(obj: Objective, x: FloatArray, jac_x: FloatArray | None = None) -> Fit:
    """Residuals, Jacobian (forward differences unless given) and predictions at ``x``."""
    z = obj(x)
    fs = obj.last_f
    k = len(obj.params) + N_CAL * len(obj.sessions)
    if not fs:
        # the model cannot be solved at x (a fit none of whose points solved, or whose
        # last point no longer solves from its warm start): a failed fit, scored at the
        # penalty, without predictions
        nan = [np.full((s.points.n, 3), np.nan) for s in obj.sessions]
        return Fit(
            obj.effects,
            obj.params,
            obj.values(x),
            float(z @ z),
            len(z),
            k,
            z,
            np.zeros((len(z), k)),
            x,
            cv_z=z.copy(),
            pred=nan,
            calibration=[np.zeros(N_CAL) for _ in obj.sessions],
            failed=True,
        )
    cols: list[FloatArray] = []
    if jac_x is not None and jac_x.shape == (len(z), len(obj.params)):
        cols = list(jac_x.T)
    else:
        for j, p in enumerate(obj.params):
            h = fd_step(p, float(x[j]))
            xp = x.copy()
            xp[j] += h
            cols.append((obj(xp) - z) / h)
    cal_cols = []
    off = 0
    n_all = len(z)
    for s, f in zip(obj.sessions, fs, strict=True):
        block = np.zeros((n_all, N_CAL))
        block[off : off + 3 * s.points.n] = design_of(s.points, f)
        cal_cols.append(block)
        off += 3 * s.points.n
    jac = np.column_stack(cols + cal_cols) if cols or cal_cols else np.zeros((n_all, 0))
    preds, cals = [], []
    for s, f in zip(obj.sessions, fs, strict=True):
        _, pred, beta = calibrate(s.points, f)
        preds.append(pred)
        cals.append(beta)
    values = obj.values(x)
    out = Fit(
        obj.effects,
        obj.params,
        values,
        float(z @ z),
        len(z),
        k,
        z,
        jac,
        x,
        pred=preds,
        calibration=cals,
    )
    out.cv_z = cv_residuals(out, obj.sessions)
    return out


def blocks_of(sessions: list[Session]) -> NDArray[np.int64]:
    """Block index of each residual (BLOCK consecutive points, numbered over sessions)."""
    out = []
    b = 0
    for s in sessions:
        blocks = np.arange(s.points.n) // BLOCK + b
        b = int(blocks[-1]) + 1
        out.append(np.repeat(blocks, 3))
    return np.concatenate(out)


def folds_of(sessions: list[Session]) -> NDArray[np.int64]:
    """Fold of each residual: its block (:func:`blocks_of`), dealt round-robin."""
    return blocks_of(sessions) % FOLDS


def gn_step(
    f: Fit, jac: FloatArray, z: FloatArray, rows: NDArray[np.bool_] | None = None, n_prior: int = 0
) -> FloatArray:
    """Gauss-Newton step ``d`` from the fit ``f`` minimising ``||z + jac d||^2`` over
    ``rows`` (all if None) plus a standard-normal prior on the last ``n_prior`` columns, the
    fitted parameters (the first ``len(f.params)`` columns) kept inside their bounds, the
    other columns (calibration, discrepancy) free. Unbounded, a fit whose priors sit at
    their bounds (usual on another hand) steps past them: on hand 0 the baseline's held-out
    chi-square came out at 2.7e5 against 5.1e5 in-sample, and every candidate's held-out
    evidence was judged against that."""
    a, b = (jac, z) if rows is None else (jac[rows], z[rows])
    p = jac.shape[1]
    if n_prior:
        prior = np.zeros((n_prior, p))
        prior[:, p - n_prior :] = np.eye(n_prior)
        a, b = np.vstack([a, prior]), np.concatenate([b, np.zeros(n_prior)])
    d, *_ = np.linalg.lstsq(a, -b, rcond=None)
    npar = len(f.params)
    lo, hi = room(f)
    if npar == 0 or (np.all(d[:npar] >= lo) and np.all(d[:npar] <= hi)):
        return np.asarray(d)
    # the free columns projected out (QR), the box problem is the parameters' alone:
    # p x p, solved exactly; then the free columns by least squares given them
    ap, af = a[:, :npar], a[:, npar:]
    if af.shape[1]:
        qf, _ = np.linalg.qr(af)
        ap_r, b_r = ap - qf @ (qf.T @ ap), b - qf @ (qf.T @ b)
    else:
        ap_r, b_r = ap, b
    qp, rp = np.linalg.qr(ap_r)
    # a parameter at its bound may not move past it (a tiny open interval for the solver)
    box = (np.minimum(lo, -1e-12), np.maximum(hi, 1e-12))
    dp = np.clip(lsq_linear(rp, -(qp.T @ b_r), bounds=box, method='bvls').x, lo, hi)
    out = np.empty(p)
    out[:npar] = dp
    if af.shape[1]:
        out[npar:] = np.linalg.lstsq(af, -(b + ap @ dp), rcond=None)[0]
    return out


def cv_residuals(f: Fit, sessions: list[Session]) -> FloatArray:
    """Held-out residuals of block cross-validation, each fold refitted on the others by
    one Gauss-Newton step from the full fit inside the parameters' bounds (exact for a
    locally linear model)."""
    folds = folds_of(sessions)
    out = np.empty_like(f.z)
    for k in range(FOLDS):
        te = folds == k
        if f.jac.shape[1]:
            out[te] = f.z[te] + f.jac[te] @ gn_step(f, f.jac, f.z, ~te)
        else:
            out[te] = f.z[te]
    return out


def param_report(f: Fit) -> dict[str, dict[str, Any]]:
    """Per fitted parameter: value, 95% interval from the Fisher information (when the
    parameter is identifiable), relative standard deviation and whether it sits at a bound."""
    jm = f.jac
    p = len(f.params)
    out: dict[str, dict[str, Any]] = {}
    try:
        cov = np.linalg.pinv(jm.T @ jm, rcond=1e-12)
    except np.linalg.LinAlgError:
        cov = np.full((jm.shape[1], jm.shape[1]), np.inf)
    for j, prm in enumerate(f.params[:p]):
        x = float(f.x[j])
        sd = float(math.sqrt(cov[j, j])) if np.isfinite(cov[j, j]) and cov[j, j] >= 0 else math.inf
        span = prm.to_x(prm.upper) - prm.to_x(prm.lower)
        at_bound = prm.at_bound(x)
        identifiable = bool(math.isfinite(sd) and 1.96 * sd < 0.25 * span)
        entry: dict[str, Any] = {
            'value': prm.from_x(x),
            'identifiable': identifiable,
            'at_bound': bool(at_bound),
            'sd_fraction_of_range': (sd / span) if math.isfinite(sd) else None,
        }
        if identifiable:
            entry['ci95'] = [prm.from_x(x - 1.96 * sd), prm.from_x(x + 1.96 * sd)]
        out[prm.name] = entry
    return out
