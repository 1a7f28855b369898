"""Memory in a recording: whether the pose at a load depends on what came before it.

A contact law of any form (the core's layered sites, a continuous foundation, a real
hand) that has no memory gives the same pose for the same moment and pretension,
whatever the path. Two differences of the measured points test that without a model:

- **creep**: within one hold (the load constant since the last step), the last window
  minus the first. Relaxation creeps towards its steady state during a hold; slip and an
  elastic law do not move once the load is constant.
- **path**: between holds at the same load (moment within :data:`LOAD_N_M`, pretension
  within :data:`PRETENSION_N`), the last windows' spread about their weighted mean. Slip
  leaves an offset that depends on where the load came from; so does relaxation that has
  not finished.

Each is a chi-square of the measured differences in units of their noise, and again of
the residuals (measured minus the model's prediction): memory the recording has that the
model lacks, or memory the model makes that the recording does not have (the model's own
slip where the subject sticks). The marker calibration is constant in a session, so it
drops out of both differences. The windows' errors are taken as independent
(``hypot`` of their standard errors).

**Naming from creep** (:func:`memory_route`). Of the catalogue only relaxation creeps
under a constant load, and the quasi-static baseline creeps at no value of its priors.
So when the rule ends ``model_form_error`` (every candidate only absorbs part of a
misfit that is, on another contact law, mostly static) and the recording creeps in the
step's direction beyond the model (:func:`creep_z` >= :data:`CREEP_Z` in a channel),
relaxation's parameters are fitted to the holds alone (each window against its hold's
last) and it is named when that fit explains the creep where it was found
(:data:`CREEP_EXPLAINED_Z`), makes none the recording lacks, and has its parameters
inside their bounds. The static misfit stays a model-form error, and
the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.special import chdtrc

from ..core.network import Network
from . import catalogue
from .data import Points
from .fit import PENALTY, Fit, Objective, Session, calibrate, effect_params, finish
from .holds import CREEP_EFFECT, creep_z, visits
from .workflow import Result, Round

FloatArray = NDArray[np.float64]

CHANNELS = ('rotation', 'x', 'y')
UNITS = ((1e3, 'mrad'), (1e3, 'mm'), (1e3, 'mm'))
#: loads within these are the same load for the path difference
LOAD_N_M = 0.01
PRETENSION_N = 0.25
#: a memory statistic is reported as present below this p-value (the misfit's own level)
P_MEMORY = 1e-3
#: one-sided z of the creep in the step's direction beyond the model's that names
#: relaxation (set on the suites of seeds 11000, 12100 and 12600, before the held-out ones)
CREEP_Z = 4.0
#: the creep the fitted relaxation leaves where it was found, |z|, for the name to stand
#: (and it makes none beyond CREEP_Z in another channel)
CREEP_EXPLAINED_Z = 2.0
CREEP_NFEV = 20  # least-squares evaluations of the creep fit


@dataclass(frozen=True)
class Memory:
    """One kind of memory in one channel over all sessions: ``n`` differences (degrees of
    freedom), their chi-squares measured, of the model's prediction and of the residual,
    the p-values of the measured and the residual one under the noise alone, and the rms
    size of the measured and predicted differences [rad or m]."""

    kind: str  # 'creep' | 'path'
    channel: str
    n: int
    chi2_measured: float
    chi2_model: float
    chi2_residual: float
    p_measured: float
    p_residual: float
    size_measured: float
    size_model: float

    def as_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _load_key(p: Points, i: int) -> tuple[int, int]:
    return round(float(p.torque[i]) / LOAD_N_M), round(float(p.pretension[i]) / PRETENSION_N)


def _creep_pairs(p: Points) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """First and last window of each hold with two or more."""
    pairs = [(v[0], v[-1]) for v in visits(p) if len(v) >= 2]
    a = np.array([q[0] for q in pairs], dtype=np.int64)
    b = np.array([q[1] for q in pairs], dtype=np.int64)
    return a, b


def _path_groups(p: Points) -> list[list[int]]:
    """Last windows of the holds at the same load, where there are two or more."""
    by_load: dict[tuple[int, int], list[int]] = {}
    for v in visits(p):
        by_load.setdefault(_load_key(p, v[-1]), []).append(v[-1])
    return [g for g in by_load.values() if len(g) >= 2]


def _deviations(y: FloatArray, sigma: FloatArray, groups: list[list[int]]) -> FloatArray:
    """(k, 3) each group's points about its weighted mean [rad, m]; k = points."""
    out = [np.zeros((0, 3))]
    for g in groups:
        w = 1.0 / sigma[g] ** 2
        out.append(y[g] - (w * y[g]).sum(axis=0) / w.sum(axis=0))
    return np.concatenate(out)


def diagnose(points: list[Points], pred: list[FloatArray]) -> list[Memory]:
    """Creep and path memory per channel over sessions ``points`` with the model's
    predictions ``pred`` ((n, 3) each, the calibration included)."""
    # per kind: measured and predicted differences [rad, m] and their noise, sessions stacked
    diffs: dict[str, list[tuple[FloatArray, FloatArray, FloatArray, int]]] = {
        'creep': [],
        'path': [],
    }
    for p, f in zip(points, pred, strict=True):
        a, b = _creep_pairs(p)
        s = np.hypot(p.sigma[a], p.sigma[b])
        diffs['creep'].append((p.y[b] - p.y[a], f[b] - f[a], s, len(a)))
        groups = _path_groups(p)
        rows = [i for g in groups for i in g]
        dm = _deviations(p.y, p.sigma, groups)
        df = _deviations(f, p.sigma, groups)
        # a group's weighted mean takes one degree of freedom
        diffs['path'].append((dm, df, p.sigma[rows].reshape(-1, 3), len(rows) - len(groups)))
    out: list[Memory] = []
    for kind, parts in diffs.items():
        n = sum(q[3] for q in parts)
        if n <= 0:
            continue
        dm, df, s = (np.concatenate([q[j] for q in parts]) for j in range(3))
        for c, name in enumerate(CHANNELS):
            chi_m = float(np.sum((dm[:, c] / s[:, c]) ** 2))
            chi_f = float(np.sum((df[:, c] / s[:, c]) ** 2))
            chi_r = float(np.sum(((dm[:, c] - df[:, c]) / s[:, c]) ** 2))
            out.append(
                Memory(
                    kind, name, n, chi_m, chi_f, chi_r,
                    float(chdtrc(n, chi_m)), float(chdtrc(n, chi_r)),
                    float(np.sqrt(np.mean(dm[:, c] ** 2))), float(np.sqrt(np.mean(df[:, c] ** 2))),
                )
            )  # fmt: skip
    return out


def statements(diagnosis: list[dict[str, Any]]) -> list[str]:
    """What :func:`diagnose` found (its ``as_dict`` entries), for the report: a memory
    the recording and the model do not share (residual p < :data:`P_MEMORY`)."""
    out = []
    for m in diagnosis:
        if m['p_residual'] >= P_MEMORY:
            continue
        scale, unit = UNITS[CHANNELS.index(m['channel'])]
        meas = f'{scale * m["size_measured"]:.2f} {unit}'
        model = f'{scale * m["size_model"]:.2f} {unit}'
        fit = f'chi-square {m["chi2_residual"]:.0f} on {m["n"]}'
        if m['kind'] == 'creep':
            out.append(
                f'{m["channel"]}: the recording moves during holds by {meas} rms (first to '
                f'last window), the model by {model} ({fit})'
            )
        elif m['chi2_model'] > m['chi2_measured']:
            out.append(
                f"{m['channel']}: the model's pose at a load depends on the path by {model} "
                f"rms, the recording's by {meas} ({fit}): the model slips or relaxes where "
                'the subject does not'
            )
        else:
            out.append(
                f"{m['channel']}: the recording's pose at a load depends on the path by "
                f"{meas} rms, the model's by {model} ({fit}): slip or relaxation is missing"
            )
    return out or ['No memory beyond the noise in the holds: the misfit is in the static response.']


def creep_residuals(points: list[Points], pred: list[FloatArray]) -> FloatArray:
    """Every hold window against its hold's last, measured minus predicted, in noise
    units (flattened): what a creep fit makes small."""
    out = [np.zeros((0, 3))]
    for p, f in zip(points, pred, strict=True):
        for v in visits(p):
            e = v[-1]
            for i in v[:-1]:
                d = (p.y[i] - p.y[e]) - (f[i] - f[e])
                out.append((d / np.hypot(p.sigma[i], p.sigma[e]))[None, :])
    return np.concatenate(out).reshape(-1)


def fit_creep(
    net: Network, sessions: list[Session], current: Fit
) -> tuple[Fit, FloatArray, FloatArray] | None:
    """Relaxation fitted to the holds (:func:`creep_residuals`), the current model's
    parameters held: the fit (scored on every point), and the creep fit's parameters and
    their standard errors (transformed, from its Jacobian). None if no start solves."""
    extra = effect_params(CREEP_EFFECT)
    params = [*current.params, *extra]
    obj = Objective(net, sessions, params, (*current.effects, CREEP_EFFECT))
    points = [s.points for s in sessions]
    n_res = len(creep_residuals(points, current.pred))

    def creep_of(theta: FloatArray) -> FloatArray:
        obj(np.r_[current.x, theta])
        if not obj.last_f:
            return np.full(n_res, PENALTY)
        preds = [calibrate(s.points, f)[1] for s, f in zip(sessions, obj.last_f, strict=True)]
        return creep_residuals(points, preds)

    lo = np.array([p.to_x(p.lower) for p in extra])
    hi = np.array([p.to_x(p.upper) for p in extra])
    starts = [np.array([p.to_x(c[p.path]) for p in extra]) for c in catalogue.starts(CREEP_EFFECT)]
    scored = [(float(np.sum(creep_of(x0) ** 2)), i) for i, x0 in enumerate(starts)]
    best, i0 = min(scored)
    if best >= PENALTY**2:
        return None
    res = least_squares(
        creep_of,
        np.clip(starts[i0], lo + 1e-9, hi - 1e-9),
        bounds=(lo, hi),
        x_scale='jac',
        diff_step=1e-4,
        max_nfev=CREEP_NFEV,
    )
    jac = np.asarray(res.jac)
    try:
        sd = np.sqrt(np.clip(np.diag(np.linalg.pinv(jac.T @ jac, rcond=1e-12)), 0.0, None))
    except np.linalg.LinAlgError:
        sd = np.full(len(extra), math.inf)
    fitted = finish(obj, np.r_[current.x, res.x])
    return None if fitted.failed else (fitted, np.asarray(res.x), sd)


def memory_route(net: Network, sessions: list[Session], res: Result) -> Result:
    """Relaxation named from its creep after a ``model_form_error`` (module docstring);
    ``res.memory`` records the test either way."""
    points = [s.points for s in sessions]
    z0, holds = creep_z(points, res.final.pred)
    info: dict[str, Any] = {
        'creep_z': [float(v) for v in z0],
        'creep_holds': [int(v) for v in holds],
        'creep_threshold_z': CREEP_Z,
        'named_from_creep': False,
    }
    out = replace(res, memory=info)
    if res.outcome != 'model_form_error' or res.picked or CREEP_EFFECT in res.selected:
        return out
    if float(np.max(z0)) < CREEP_Z:
        info['why'] = f'no creep beyond the model (largest z {np.max(z0):.1f} < {CREEP_Z:g})'
        return out
    got = fit_creep(net, sessions, res.final)
    if got is None:
        info['why'] = 'the creep fit did not solve'
        return out
    f, x, sd = got
    z1, _ = creep_z(points, f.pred)
    extra = effect_params(CREEP_EFFECT)
    bound = [p.path for p, v in zip(extra, x, strict=True) if p.at_bound(float(v))]
    info.update(
        {
            'creep_z_after': [float(v) for v in z1],
            'creep_fit': {p.path: p.from_x(float(v)) for p, v in zip(extra, x, strict=True)},
            'creep_fit_ci95': {
                p.path: [p.from_x(float(v - 1.96 * s)), p.from_x(float(v + 1.96 * s))]
                for p, v, s in zip(extra, x, sd, strict=True)
                if math.isfinite(s)
            },
            'creep_fit_at_bound': bound,
        }
    )
    if bound:
        info['why'] = f'the creep fit sits at a search bound: {", ".join(bound)}'
        return out
    found = z0 >= CREEP_Z
    if float(np.max(np.abs(z1[found]))) >= CREEP_EXPLAINED_Z:
        info['why'] = (
            f'relaxation leaves creep where it was found (|z| {np.max(np.abs(z1[found])):.1f} '
            f'>= {CREEP_EXPLAINED_Z:g})'
        )
        return out
    if float(np.max(np.abs(z1))) >= CREEP_Z:
        info['why'] = f'relaxation makes creep the recording lacks (|z| {np.max(np.abs(z1)):.1f})'
        return out
    info['named_from_creep'] = True
    c = int(np.argmax(z0))
    note = (
        f"{CREEP_EFFECT} named from its creep: the recording creeps in the step's direction "
        f'during holds ({CHANNELS[c]} z {z0[c]:.1f} over {int(holds[c])} holds; the model '
        f'without it does not), fitted to the holds it leaves |z| < {CREEP_EXPLAINED_Z:g}; '
        'the static response still misfits (model-form error)'
    )
    rnd = Round(res.final, [], CREEP_EFFECT, note=note)
    return replace(
        out,
        final=f,
        rounds=[*res.rounds, rnd],
        selected=[*res.selected, CREEP_EFFECT],
        outcome='named',
    )
