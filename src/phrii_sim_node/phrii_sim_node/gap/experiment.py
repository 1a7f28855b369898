"""Experiment design: the protocol that would decide between rival effects, and the power
of a protocol (the smallest magnitude of each effect it could detect at a given noise).

Both simulate the model core over a candidate protocol's evaluation points (the same
windows the workflow would take from a real session of it). Separation and power are in
chi-square units of the measurement noise after the calibration of a new session is
profiled out; BIC_MARGIN + k ln N is what a detection needs.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from ..core.anatomy import personalise
from ..core.errors import ConfigError, SolverError
from ..core.model import compile_model
from ..core.network import Network
from ..io import session as ses
from ..io.yamlio import dump_yaml, write_text_atomic
from . import catalogue
from . import discrepancy as disc
from .data import Relative, make_points, model_times
from .fit import (
    N_CAL,
    Fit,
    Param,
    Session,
    build_model,
    calibrate,
    design_of,
    fd_step,
    fit,
    gn_step,
    prior_params,
    room,
)
from .runner import TURN_LIMIT_RAD, Runner, turned_over
from .synth import measured_anatomy
from .truth.subject import draw_subject, subject_doc, subject_network
from .truth.winkler import WinklerTruth
from .workflow import BIC_MARGIN, LEAD, SHARE, Candidate, Result, fit_variant, params_for

FloatArray = NDArray[np.float64]

#: the largest attachment rotation a proposed experiment may reach under any rival [rad]:
#: half the turn-over angle. Beyond the rotations the sessions showed the rivals' fits are
#: extrapolations, and the response steepens towards the turn-over: on hand 3552 (series
#: compliance hidden, after one deciding session) 'vary moment at 2 N' reached 26.5 deg
#: under strap elasticity, 16.6 under series compliance, and turned the true plate over
SAFE_TURN_RAD = TURN_LIMIT_RAD / 2.0

#: bisection steps refining the smallest detectable magnitude between two levels
BISECT = 4


@dataclass
class Proposal:
    protocol: ses.Protocol | None  # None: no experiment of the menu is safe to propose
    summary: dict[str, Any]


def design_points(net: Network, protocol: ses.Protocol, noise: np.ndarray, rate: float) -> Session:
    """Evaluation points a session of ``protocol`` would give at per-sample ``noise`` (3,)."""
    sched = ses.schedule(protocol)
    rng = np.random.default_rng(0)
    t = np.arange(0.0, float(sched.t_torque[-1]), 1.0 / rate)
    rel = Relative(t, rng.normal(0.0, 1.0, (len(t), 3)) * noise[None, :])
    pts = make_points(sched, rel, name='design', time_offset=0.0)
    return Session(pts, Runner(pts, sched, compile_model(net)))


def menu() -> list[tuple[str, ses.Protocol]]:
    """Candidate next experiments: holds at low and high pretension, flexion moments,
    moment sweeps at fixed pretension, pretension sweeps at fixed moment."""
    seg = ses.Segment
    out: list[tuple[str, ses.Protocol]] = []
    for tq in (0.4, -0.4):
        segs = []
        for pre in (2.0, 8.0):
            segs += [
                seg('step', 0.0, 1.0, pre),
                seg('step', tq, 10.0, pre),
                seg('step', 0.0, 3.0, pre),
            ]
        out.append(
            (f'hold {tq:+.1f} N m at pretensions 2 and 8 N for 10 s', ses.Protocol(tuple(segs)))
        )
    for pre in (2.0, 8.0):
        segs = [seg('step', 0.0, 1.0, pre)]
        for tq in (-0.1, -0.2, -0.3, -0.4, -0.5):
            segs += [seg('step', tq, 1.0, pre), seg('step', 0.0, 0.6, pre)]
        out.append((f'flexion moments 0.1-0.5 N m at {pre:g} N', ses.Protocol(tuple(segs))))
        segs = [seg('step', 0.0, 1.0, pre)]
        for tq in (0.1, 0.2, 0.3, 0.4, 0.5):
            segs += [seg('step', tq, 1.0, pre), seg('step', 0.0, 0.6, pre)]
        out.append(
            (f'vary moment 0.1-0.5 N m at fixed pretension {pre:g} N', ses.Protocol(tuple(segs)))
        )
    segs = []
    for pre in (2.0, 4.0, 6.0, 8.0):
        segs += [seg('step', 0.0, 1.0, pre), seg('step', 0.4, 1.5, pre)]
    out.append(('vary pretension 2-8 N at 0.4 N m', ses.Protocol(tuple(segs))))
    return out


class Variant(Protocol):
    """What a prediction needs of a model variant: a :class:`fit.Fit`, or the baseline
    with an effect at a magnitude (:class:`Ordinary`)."""

    @property
    def params(self) -> list[Param]: ...
    @property
    def values(self) -> dict[str, float]: ...
    @property
    def effects(self) -> tuple[str, ...]: ...


@dataclass(frozen=True)
class Ordinary:
    """The current fit with one catalogue effect switched on at an ordinary magnitude."""

    params: list[Param]
    values: dict[str, float]
    effects: tuple[str, ...]


def _predict(net: Network, f: Variant, s: Session) -> np.ndarray:
    return s.runner.run(build_model(net, f.params, f.values, f.effects))


def separation(fa: np.ndarray, fb: np.ndarray, s: Session) -> float:
    """Chi-square of prediction ``fb`` against ``fa`` as if a were the truth (calibration
    free), at the design points of ``s``."""
    z, _, _ = calibrate(replace(s.points, y=fa), fb)
    return float(np.sum(z**2))


def unsafe_under(names: Sequence[str], preds: Sequence[FloatArray]) -> dict[str, Any] | None:
    """Why an experiment is not proposed (None: it may be): under some rival (``names``,
    their predicted outputs ``preds``) the attachment turns over, or rotates beyond
    :data:`SAFE_TURN_RAD`."""
    over = [e for e, p in zip(names, preds, strict=True) if turned_over(p) is not None]
    peak = {e: float(np.max(np.abs(p[:, 0]))) for e, p in zip(names, preds, strict=True)}
    near = [e for e in names if e not in over and peak[e] > SAFE_TURN_RAD]
    if not (over or near):
        return None
    return {
        'turns_over_under': ', '.join(over),
        'beyond_safe_rotation_under': ', '.join(near),
        'peak_rotation_deg': {e: math.degrees(r) for e, r in peak.items()},
    }


def noise_and_rate(sessions: list[Session]) -> tuple[FloatArray, float]:
    """The sessions' mean per-sample noise (3,) and the first one's mocap rate [Hz]: what a
    new session of the same set-up would have."""
    noise = np.mean([s.points.noise_raw for s in sessions], axis=0)
    mocap_t = sessions[0].points.mocap_t
    rate = 1.0 / float(np.median(np.diff(mocap_t))) if len(mocap_t) > 1 else 100.0
    return noise, rate


def safe_menu(
    net: Network,
    sessions: list[Session],
    names: Sequence[str],
    fits: Sequence[Variant],
    nets: Sequence[Network] | None = None,
) -> tuple[list[tuple[str, ses.Protocol, Session, list[FloatArray]]], list[dict[str, Any]]]:
    """The menu's protocols at the sessions' noise and mocap rate, each with the design
    points and every explanation's (``names``, ``fits``) predicted outputs there; and
    those not proposed (:func:`unsafe_under`): an experiment in which an explanation turns
    the attachment over would take the plate off such a hand (a 5 kN/m series compliance
    on another hand made 'vary moment at 2 N' the best separation, 1.3e7, by one rival
    turning over). A protocol the solver cannot run under an explanation is left out.
    ``nets``: each explanation's network (``net`` for every one if None)."""
    noise, rate = noise_and_rate(sessions)
    nets = list(nets) if nets is not None else [net] * len(fits)
    ok = []
    unsafe: list[dict[str, Any]] = []
    for desc, prot in menu():
        try:
            s = design_points(net, prot, noise, rate)
            preds = [_predict(n, f, s) for n, f in zip(nets, fits, strict=True)]
        except SolverError:
            continue
        why = unsafe_under(names, preds)
        if why is not None:
            unsafe.append({'description': desc, **why})
        else:
            ok.append((desc, prot, s, preds))
    return ok, unsafe


def decide(net: Network, sessions: list[Session], res: Result) -> Proposal:
    """The menu protocol that best separates the ambiguous rivals (worst pair counts)."""
    last = res.rounds[-1]
    rivals = [c.fit for c in last.candidates if c.effect in res.ambiguous]
    names = [c.effect for c in last.candidates if c.effect in res.ambiguous]
    scored = []
    safe, unsafe = safe_menu(net, sessions, names, rivals)
    for desc, prot, s, preds in safe:
        sep = min(separation(a, b, s) for i, a in enumerate(preds) for b in preds[i + 1 :])
        scored.append((sep, desc, prot))
    if not scored:
        return Proposal(
            None,
            {
                'description': 'No experiment of the menu separates '
                f'{", ".join(res.ambiguous)} without turning the attachment over, or rotating it '
                f'beyond {math.degrees(SAFE_TURN_RAD):.1f} deg, under one of them.',
                'alternatives': [],
                'not_proposed': unsafe,
                'safe_rotation_deg': math.degrees(SAFE_TURN_RAD),
            },
        )
    scored.sort(key=lambda x: -x[0])
    sep, desc, prot = scored[0]
    summary = {
        'description': f'Run: {desc} (separates {", ".join(res.ambiguous)}).',
        'separation_chi2': sep,
        'needed_chi2': BIC_MARGIN,
        'yaml': 'next_experiment.yaml',
        'csv': 'next_experiment.csv',
        'alternatives': [{'description': d, 'separation_chi2': s_} for s_, d, _ in scored],
        'not_proposed': unsafe,
        'safe_rotation_deg': math.degrees(SAFE_TURN_RAD),
    }
    return Proposal(prot, summary)


#: explanations weighed after a model-form error, besides the baseline + discrepancy: the
#: leading candidate and those within the lead gate's factor of it (at most this many)
EXPLAIN_MAX = 3
#: the longest session proposed [s]: a menu protocol is repeated up to this duration
MAX_SESSION_S = 60.0
#: the worst pair's predicted separation a proposed session is sized for (repetitions of
#: the menu protocol, up to MAX_SESSION_S): ten times the evidence margin, so that the
#: joint analysis's held-out gates, not only its evidence, have the power
TARGET_CHI2 = 100.0
#: the null explanation's name: the baseline with the smooth discrepancy term
NULL = 'baseline + discrepancy'


def leading(res: Result) -> list[Candidate]:
    """The candidates a model-form error leaves standing: the best by tempered evidence and
    every other that keeps it from leading (within :data:`LEAD` of it and predictive
    beyond the discrepancy held out, as the lead gate counts them), at most
    :data:`EXPLAIN_MAX`; none if no candidate lowers the tempered misfit at all. A best
    below the evidence margin is kept (:func:`next_session` explores first, and separates
    them only when no session of the menu would show an effect)."""
    if not res.rounds:
        return []
    cands = sorted(
        (c for c in res.rounds[-1].candidates if not c.fit.failed and c.evidence > 0.0),
        key=lambda c: -c.evidence,
    )
    if not cands:
        return []
    best = cands[0]
    rest = [
        c
        for c in cands[1:]
        if c.heldout_evidence_disc > 0.0 and LEAD * c.evidence > max(best.evidence, BIC_MARGIN)
    ]
    return [best, *rest][:EXPLAIN_MAX]


def discrepancy_of(f: Fit, sessions: list[Session]) -> FloatArray:
    """The discrepancy term's coefficients (in prior-sd units, :func:`discrepancy.basis`
    at scale 1) fitted beside a Gauss-Newton step of ``f`` on ``sessions``."""
    bd = disc.basis(sessions, 1.0)
    jac = np.column_stack([f.jac, bd]) if f.jac.size else bd
    return np.asarray(gn_step(f, jac, f.z, None, bd.shape[1])[-bd.shape[1] :])


def with_term(pred: FloatArray, coef: FloatArray, s: Session) -> FloatArray:
    """A prediction (n, 3) at the points of ``s`` plus the discrepancy term ``coef``."""
    dz = disc.basis([s], 1.0) @ coef  # z = (y - prediction) / sigma
    return np.asarray(pred - dz.reshape(-1, 3) * s.points.sigma)


def repeated(protocol: ses.Protocol, times: int) -> ses.Protocol:
    """``protocol`` run ``times`` times in a row."""
    return replace(protocol, segments=protocol.segments * times)


def param_jacobian(net: Network, f: Fit, s: Session, pred: FloatArray) -> FloatArray:
    """(3n, p) derivative of the residuals z of a session at the points of ``s`` with
    respect to ``f``'s fitted parameters (transformed; forward differences, as
    :func:`fit.finish`), ``pred`` its prediction there. A parameter whose step the solver
    cannot run gets a zero column (it is not re-fitted)."""
    cols = []
    for j, q in enumerate(f.params):
        x = f.x.copy()
        h = fd_step(q, float(x[j]))
        x[j] += h
        values = {p.name: p.from_x(float(v)) for p, v in zip(f.params, x, strict=True)}
        try:
            ph = s.runner.run(build_model(net, f.params, values, f.effects))
        except (SolverError, ConfigError):
            cols.append(np.zeros(3 * s.points.n))
            continue
        cols.append(-((ph - pred) / s.points.sigma).reshape(-1) / h)
    return np.column_stack(cols) if cols else np.zeros((3 * s.points.n, 0))


def information(f: Fit) -> FloatArray:
    """(p, p) R with ``||R d||^2`` the tempered chi-square the sessions so far add when
    ``f``'s fitted parameters move by ``d`` (transformed; their calibration re-fitted,
    linearised about the fit): what holds the parameters where those sessions put them."""
    p = len(f.params)
    jp, jc = f.jac[:, :p], f.jac[:, p:]
    if jc.shape[1]:
        q, _ = np.linalg.qr(jc)
        jp = jp - q @ (q.T @ jp)
    # tempered by the fit's own misfit, as the evidence is (discrepancy.tempered_evidence)
    phi = disc.dispersion(f.chi2, f.n_res, f.k)
    return np.asarray(np.linalg.qr(jp, mode='r')) / math.sqrt(phi)


@dataclass
class Refit:
    """What lets an explanation follow another's prediction in a new session: its
    parameters' Jacobian there (:func:`param_jacobian`), the hold of the sessions so far
    on them (:func:`information`) and their room to their bounds (transformed)."""

    jac: FloatArray
    info: FloatArray
    lower: FloatArray
    upper: FloatArray


def refit_of(net: Network, f: Fit, s: Session, pred: FloatArray) -> Refit:
    lo, hi = room(f)
    # a parameter at its bound may not move past it (a tiny open interval for the solver)
    lo, hi = np.minimum(lo, -1e-12), np.maximum(hi, 1e-12)
    return Refit(param_jacobian(net, f, s, pred), information(f), lo, hi)


def separation_beyond(
    fa: FloatArray, fb: FloatArray, s: Session, rb: Refit | None = None, times: int = 1
) -> float:
    """Chi-square of prediction ``fb`` against ``fa`` as if a were the truth, on a session
    of ``s`` run ``times`` times in a row, with the calibration and the discrepancy term
    (at its prior) profiled out: what a smooth model-form error could not take up of their
    difference. With ``rb``, ``b``'s own fitted parameters are re-fitted too, inside their
    bounds, the sessions so far holding them (linearised): without it a session is sized
    for a difference the priors then absorb."""
    pts = replace(s.points, y=fa)
    w = math.sqrt(times)  # the repeats' residuals weigh times over the sessions so far
    r0 = w * ((fa - fb) / pts.sigma).reshape(-1)
    a_disc = w * disc.basis([replace(s, points=pts)], 1.0)
    n3 = len(r0)
    rb = rb or Refit(np.zeros((n3, 0)), np.zeros((0, 0)), np.zeros(0), np.zeros(0))
    p, nd = rb.jac.shape[1], a_disc.shape[1]
    a = np.column_stack([w * rb.jac, w * design_of(pts, fb), a_disc])
    held = np.zeros((p + nd, a.shape[1]))
    held[:p, :p] = rb.info
    held[p:, p + N_CAL :] = np.eye(nd)
    aa = np.vstack([a, held])
    bb = np.concatenate([r0, np.zeros(p + nd)])
    if p:
        free = np.full(a.shape[1] - p, np.inf)
        c = lsq_linear(aa, -bb, bounds=(np.r_[rb.lower, -free], np.r_[rb.upper, free])).x
    else:
        c = np.linalg.lstsq(aa, -bb, rcond=None)[0]
    r = bb + aa @ c
    return float(r @ r)


def pair_separations(
    every: Sequence[str],
    preds: Sequence[FloatArray],
    s: Session,
    refits: Sequence[Refit],
    times: int = 1,
    baselines: Collection[str] = (),
) -> dict[str, float]:
    """Each pair of explanations' :func:`separation_beyond`, each re-fitted, on a session
    of ``s`` run ``times`` times: the smaller of the two directions (either may be the
    truth), but against the last, :data:`NULL`, only with the effect as the truth (an
    effect at 'off' is the null, so the other direction is no test). Two of the
    ``baselines`` (the null and another baseline, :func:`workflow.alternatives`) are no
    pair: either names no effect."""
    out = {}
    last = len(every) - 1
    for i in range(len(every)):
        for j in range(i + 1, len(every)):
            if every[i] in baselines and (every[j] in baselines or every[j] == NULL):
                continue
            sep = separation_beyond(preds[i], preds[j], s, refits[j], times)
            if j != last or every[j] != NULL:
                sep = min(sep, separation_beyond(preds[j], preds[i], s, refits[i], times))
            out[f'{every[i]} / {every[j]}'] = sep
    return out


def segment_table(
    protocol: ses.Protocol, s: Session, preds: dict[str, FloatArray]
) -> list[dict[str, Any]]:
    """Per step segment of ``protocol``: its moment and pretension, and each explanation's
    predicted change from rest (the last zero-moment hold at that pretension, so that the
    marker calibration drops out): rotation [deg], x and y [mm]; and the standard error of
    a hold's mean at the session's noise (the same units)."""
    starts = np.cumsum([0.0, *(g.duration for g in protocol.segments)])
    seg_of = np.searchsorted(starts, s.points.t, side='right') - 1
    hold = np.array([k == 'hold' for k in s.points.kind])
    units = np.array([math.degrees(1.0), 1e3, 1e3])
    rows: list[dict[str, Any]] = []
    rest: dict[float, dict[str, FloatArray]] = {}
    for i, g in enumerate(protocol.segments):
        sel = (seg_of == i) & hold
        if g.kind != 'step' or not sel.any():
            continue
        means = {e: p[sel].mean(axis=0) for e, p in preds.items()}
        if g.torque == 0.0:
            rest[g.pretension] = means
            continue
        ref = rest.get(g.pretension)
        if ref is None:
            continue
        se = np.sqrt(np.sum(s.points.sigma[sel] ** 2, axis=0)) / sel.sum()
        rows.append(
            {
                'segment': i,
                'torque_n_m': g.torque,
                'pretension_n': g.pretension,
                'standard_error': dict(
                    zip(('rotation_deg', 'x_mm', 'y_mm'), map(float, se * units), strict=True)
                ),
                'predicted_change': {
                    e: dict(
                        zip(
                            ('rotation_deg', 'x_mm', 'y_mm'),
                            map(float, (m - ref[e]) * units),
                            strict=True,
                        )
                    )
                    for e, m in means.items()
                },
            }
        )
    return rows


def _telling(rows: list[dict[str, Any]], name: str) -> dict[str, Any] | None:
    """The segment where ``name``'s predicted rotation differs most from the nearest other
    explanation's, in standard errors of a hold's mean."""
    best: tuple[float, dict[str, Any]] | None = None
    for r in rows:
        pc = r['predicted_change']
        mine = pc[name]['rotation_deg']
        se = max(r['standard_error']['rotation_deg'], 1e-12)
        near = min((abs(mine - v['rotation_deg']) for e, v in pc.items() if e != name), default=0.0)
        if best is None or near / se > best[0]:
            best = (near / se, r)
    if best is None:
        return None
    r = best[1]
    return {
        'segment': r['segment'],
        'torque_n_m': r['torque_n_m'],
        'pretension_n': r['pretension_n'],
        'rotation_change_deg': r['predicted_change'][name]['rotation_deg'],
        'others_deg': {e: v['rotation_deg'] for e, v in r['predicted_change'].items() if e != name},
        'standard_error_deg': r['standard_error']['rotation_deg'],
        'apart_se': best[0],
    }


#: what a subject's measurements add to the analysis model, by what the user gave
MEASUREMENTS = {
    'anatomy': "the subject's measured anatomy (--anatomy: hand scale, plate and strap centres)",
    'layers': "the thickness of each tissue layer (the anatomy file's 'layers')",
    'map': 'a dorsum stiffness map (--map)',
}


def unexplained(given: Collection[str]) -> str:
    """What to do when no catalogued effect lowers the misfit: the measurements of
    :data:`MEASUREMENTS` not given yet (``given``: their keys)."""
    head = (
        'No catalogued effect lowers the tempered misfit at all: there is no explanation for '
        'a new session to separate from the baseline + discrepancy. The misfit is in the '
        'model itself (geometry, curves): '
    )
    missing = [v for k, v in MEASUREMENTS.items() if k not in given]
    if missing:
        return head + 'give ' + ' and '.join(missing) + '.'
    return head + (
        "with the subject's anatomy, layers and map given, what is missing is an effect the "
        'catalogue does not hold, or a tissue curve of another shape.'
    )


def rejected_if(name: str) -> str:
    """What would reject the explanation ``name`` after its proposed session."""
    return (
        'the measured change in its telling step lies beyond 3 standard errors '
        f"of {name}'s prediction, or the joint analysis names another effect"
    )


def ordinary(net: Network, base: Fit, effect: str) -> Ordinary:
    """The current fit ``base`` with ``effect`` on at an ordinary magnitude: the centre
    of :data:`catalogue.SYNTH_RANGES` (geometric for a parameter fitted in log), the
    priors it replaces (:data:`fit.REPLACES`) at their nominal."""
    params = params_for(net, (effect,))
    values = {p.name: base.values.get(p.name, p.nominal) for p in params if p.effect is None}
    for p, (lo, hi) in catalogue.SYNTH_RANGES[effect].items():
        log = catalogue.TRANSFORM[effect][p] == 'log'
        values[f'{effect}.{p}'] = math.sqrt(lo * hi) if log else 0.5 * (lo + hi)
    return Ordinary(params, values, (effect,))


def explore(net: Network, sessions: list[Session], res: Result) -> Proposal:
    """When no candidate leads (none clears the evidence margin): the menu protocol that
    would show the most catalogue effects at an ordinary magnitude (:func:`ordinary`)
    against the current model with its priors re-fitted and the discrepancy profiled
    out, each by :data:`TARGET_CHI2` (:func:`separation_beyond`); of equals, the
    shorter, then the larger total (each capped at the target). Safe under the current
    model and every such effect. Its ``protocol`` is None when no protocol of the menu
    shows any effect by the evidence margin."""
    base = res.baseline
    effects = list(catalogue.names())
    every = [*effects, NULL]
    variants: list[Variant] = [*(ordinary(net, base, e) for e in effects), base]
    safe, unsafe = safe_menu(net, sessions, every, variants)
    scored = []
    for desc, prot, s, preds in safe:
        refit = refit_of(net, base, s, preds[-1])
        # the fewest repeats that show the most effects within MAX_SESSION_S; the most
        # repeats when none shows an effect by the target
        best: tuple[int, int, dict[str, float]] = (-1, 0, {})
        for times in range(1, max(int(MAX_SESSION_S // prot.duration), 1) + 1):
            seps = {
                e: separation_beyond(p, preds[-1], s, refit, times)
                for e, p in zip(effects, preds[:-1], strict=True)
            }
            count = sum(v >= TARGET_CHI2 for v in seps.values())
            if count > best[0] or count == 0:
                best = (count, times, seps)
            if count == len(effects):
                break
        n, times, seps = best
        total = sum(min(v, TARGET_CHI2) for v in seps.values())
        scored.append((n, times * prot.duration, total, desc, prot, times, seps))
    # the most effects shown; of equals the shorter, then the larger total; when none is
    # shown by the target, the larger total
    scored.sort(key=lambda x: (-x[0], x[1] if x[0] else 0.0, -x[2]))
    base_summary: dict[str, Any] = {
        'mode': 'explore',
        'explanations': every,
        'not_proposed': unsafe,
        'safe_rotation_deg': math.degrees(SAFE_TURN_RAD),
        'max_duration_s': MAX_SESSION_S,
        'needed_chi2': BIC_MARGIN,
        'target_chi2': TARGET_CHI2,
        'alternatives': [
            {
                'description': d,
                'effects_shown': n,
                'repeats': k,
                'duration_s': dur,
                'effect_separation_chi2': seps,
            }
            for n, dur, _, d, _, k, seps in scored
        ],
    }
    if not scored or max(max(x[6].values()) for x in scored) < BIC_MARGIN:
        return Proposal(None, base_summary)
    shown_n, _, _, desc, one, times, seps = scored[0]
    prot = repeated(one, times)
    s = design_points(net, prot, *noise_and_rate(sessions))
    preds = [_predict(net, v, s) for v in variants]
    preds[-1] = with_term(preds[-1], discrepancy_of(base, sessions), s)
    rows = segment_table(prot, s, dict(zip(every, preds, strict=True)))
    rows = [r for r in rows if r['segment'] < len(one.segments)]  # one repetition's
    shown = [e for e in effects if seps[e] >= TARGET_CHI2]
    tests = [
        {
            'name': e,
            'params': {k.split('.', 1)[1]: x for k, x in v.values.items() if k.startswith(e + '.')},
            'telling_segment': _telling(rows, e),
            'confirmed_if': f'the sessions analysed together name {e}',
            'rejected_if': rejected_if(e),
        }
        for e, v in zip(effects, variants[:-1], strict=True)
    ]
    tests.append(
        {
            'name': NULL,
            'params': {},
            'telling_segment': _telling(rows, NULL),
            'confirmed_if': 'the sessions analysed together still name no effect',
            'rejected_if': 'the joint analysis names an effect',
        }
    )
    reps = f', {times} times in a row' if times > 1 else ''
    weakest = min((seps[e] for e in shown), default=max(seps.values()))
    why = (
        'No candidate clears the evidence margin, so there is no leading explanation to '
        f'separate: of {len(scored)} safe experiments of the menu this one{reps} would show '
        f'the most of the catalogue effects at an ordinary magnitude ({shown_n} of '
        f'{len(effects)}: {", ".join(shown) or "none by the target"}) against the current '
        f'model, each by at least {TARGET_CHI2:g} chi-square units with its priors '
        're-fitted (the sessions so far holding them) and the discrepancy term and the '
        'calibration profiled out.'
    )
    return Proposal(
        prot,
        {
            **base_summary,
            'description': f'Run: {desc}{reps} ({prot.duration:.0f} s; would show '
            f'{", ".join(shown) or "the strongest catalogue effect"} at an ordinary '
            'magnitude).',
            'why': why,
            'duration_s': prot.duration,
            'repeats': times,
            'separation_chi2': weakest,
            'effect_separation_chi2': seps,
            'yaml': 'next_experiment.yaml',
            'csv': 'next_experiment.csv',
            'predictions': rows,
            'explanation_tests': tests,
        },
    )


def next_session(
    net: Network,
    sessions: list[Session],
    res: Result,
    given: Collection[str] = (),
    rechecked: Mapping[str, tuple[Network, Fit]] | None = None,
) -> Proposal:
    """After a model-form error: the menu protocol that best separates the leading
    candidates (:func:`leading`) from each other and from the baseline + discrepancy
    (worst pair counts; each pair's separation with the calibration, the discrepancy and
    the explanation's own fitted parameters re-fitted, :func:`pair_separations`), under
    each one's fitted model and safe under every one of them (:func:`unsafe_under`);
    repeated until the worst pair reaches :data:`TARGET_CHI2`, within
    :data:`MAX_SESSION_S`: the shortest that reaches it, else the most separating.
    ``given``: the subject's measurements already in the model (:func:`unexplained`).
    ``rechecked``: by recheck, the baseline that withdrew a leading name
    (:func:`workflow.alternatives`), an explanation of its own: the session is to
    separate the effect from it too."""
    lead = leading(res)
    names = [c.effect for c in lead]
    safe_deg = math.degrees(SAFE_TURN_RAD)
    if not lead or lead[0].evidence <= BIC_MARGIN:
        # nothing leads: the session that would show the catalogue's effects instead
        found = explore(net, sessions, res)
        if found.protocol is not None:
            return found
    if not lead:
        return Proposal(
            None,
            {
                'description': unexplained(given)
                + ' No session of the menu would show a catalogued effect at an ordinary '
                'magnitude by the evidence margin either.',
                'explanations': [NULL],
                'alternatives': [],
                'not_proposed': [],
                'safe_rotation_deg': safe_deg,
            },
        )
    # the baseline of the recheck that withdrew a leading name: a rival explanation
    others = [
        (f'the baseline {what}', e, what, *rechecked[what])
        for e, what in res.withdrawn
        if e in names and rechecked and what in rechecked
    ]
    withdrawn_by = {alt: (e, what) for alt, e, what, *_ in others}
    every = [*names, *(o[0] for o in others), NULL]
    fits = [*(c.fit for c in lead), *(o[4] for o in others), res.baseline]
    nets = [*(net for _ in lead), *(o[3] for o in others), net]
    scored = []
    safe, unsafe = safe_menu(net, sessions, every, fits, nets)
    for desc, prot, s, preds in safe:
        refits = [refit_of(n, f, s, pr) for n, f, pr in zip(nets, fits, preds, strict=True)]
        most = int(MAX_SESSION_S // prot.duration)
        # the fewest repeats whose worst pair reaches the target, else the most allowed
        for times in range(1, max(most, 1) + 1):
            pairs = pair_separations(every, preds, s, refits, times, withdrawn_by)
            if min(pairs.values()) >= TARGET_CHI2:
                break
        worst = min(pairs.values())
        scored.append((worst, desc, prot, times, pairs))
    base = {
        'explanations': every,
        'not_proposed': unsafe,
        'safe_rotation_deg': safe_deg,
        'max_duration_s': MAX_SESSION_S,
        'needed_chi2': BIC_MARGIN,
        'target_chi2': TARGET_CHI2,
    }
    alternatives = [
        {'description': d, 'separation_chi2': w, 'repeats': n, 'duration_s': n * p.duration}
        for w, d, p, n, _ in sorted(scored, key=lambda x: -x[0])
    ]
    # the most separating session within the cap; of equals, the shorter
    scored.sort(key=lambda x: (-min(x[0], TARGET_CHI2), x[3] * x[2].duration))
    if not scored or scored[0][0] < BIC_MARGIN:
        best = f' (best: {scored[0][1]}, {scored[0][0]:.1f})' if scored else ''
        return Proposal(
            None,
            {
                **base,
                'description': 'No experiment of the menu, repeated up to '
                f'{MAX_SESSION_S:.0f} s, separates {", ".join(every)} by the evidence margin '
                f'({BIC_MARGIN:g} chi-square units, worst pair){best}, safely under each.',
                'alternatives': alternatives,
            },
        )
    sep, desc, one, times, pairs = scored[0]
    prot = repeated(one, times)
    s = design_points(net, prot, *noise_and_rate(sessions))
    preds = [_predict(n, f, s) for n, f in zip(nets, fits, strict=True)]
    # the null as the sessions so far fitted it: the baseline and its discrepancy term
    preds[-1] = with_term(preds[-1], discrepancy_of(res.baseline, sessions), s)
    rows = segment_table(prot, s, dict(zip(every, preds, strict=True)))
    rows = [r for r in rows if r['segment'] < len(one.segments)]  # one repetition's
    tests = []
    for e, f in zip(every, fits, strict=True):
        if e in withdrawn_by:
            effect, what = withdrawn_by[e]
            confirmed = f'the sessions analysed together still do not name {effect} {what}'
            rejected = f'the joint analysis names {effect} {what} too'
        else:
            confirmed = (
                f'the sessions analysed together name {e}'
                if e != NULL
                else 'the sessions analysed together still name no effect, each '
                'candidate explaining as little of the new session as of the first'
            )
            rejected = rejected_if(e)
        tests.append(
            {
                'name': e,
                'params': f.effect_params(e) if e in names else {},
                'telling_segment': _telling(rows, e),
                'confirmed_if': confirmed,
                'rejected_if': rejected,
            }
        )
    reps = f', {times} times in a row' if times > 1 else ''
    reason = (
        f'Of {len(scored)} safe experiments of the menu it separates every pair of the '
        f'explanations ({", ".join(every)}) soonest{reps}: the worst pair by '
        f'{sep:.0f} chi-square units (a decision needs {BIC_MARGIN:g}; sized for '
        f'{TARGET_CHI2:g} within {MAX_SESSION_S:.0f} s), with the calibration, the '
        "discrepancy term and each explanation's own priors and effect re-fitted (the "
        'sessions so far holding them), so that neither a smooth model-form error nor the '
        'priors can take up the difference.'
    )
    return Proposal(
        prot,
        {
            **base,
            'description': f'Run: {desc}{reps} ({prot.duration:.0f} s; separates '
            f'{", ".join(every)}).',
            'why': reason,
            'duration_s': prot.duration,
            'repeats': times,
            'separation_chi2': sep,
            'pair_separation_chi2': pairs,
            'yaml': 'next_experiment.yaml',
            'csv': 'next_experiment.csv',
            'alternatives': alternatives,
            'predictions': rows,
            'explanation_tests': tests,
        },
    )


def write_protocol(
    protocol: ses.Protocol, stem: str, about: dict[str, Any] | None = None
) -> dict[str, str]:
    """{file name: text}: the protocol as YAML (``phrii-gap synth --protocol``; ``about``
    adds keys beside ``segments`` for the operator: what it is for, what each explanation
    predicts) and as a 1 kHz torque / 100 Hz-held pretension schedule CSV a controller can
    play."""
    doc: dict[str, Any] = {
        **(about or {}),
        'segments': [
            {'kind': s.kind, 'torque': s.torque, 'duration': s.duration, 'pretension': s.pretension}
            for s in protocol.segments
        ],
    }
    sched = ses.schedule(protocol)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(['t_s', 'mcp_torque_n_m', *(f'pretension_{n}_n' for n in sched.strap_names)])
    k = np.clip(np.searchsorted(sched.t_tension, sched.t_torque, side='right') - 1, 0, None)
    for t, tq, kk in zip(sched.t_torque, sched.torque, k, strict=True):
        w.writerow([f'{t:.3f}', f'{tq:.5f}', *(f'{x:.3f}' for x in sched.tension[kk])])
    return {f'{stem}.yaml': dump_yaml(doc), f'{stem}.csv': buf.getvalue()}


def power_report(
    net: Network,
    protocol: ses.Protocol,
    noise_rot: float,
    noise_pos: float,
    rate: float,
    levels: int = 5,
    effects: Sequence[str] = (),
) -> dict[str, Any]:
    """Per effect (``effects``, default the whole catalogue): the chi-square an effect of
    each magnitude leaves after the baseline's priors are re-fitted to it (noise-free), and
    the smallest detectable magnitude."""
    s = design_points(net, protocol, np.array([noise_rot, noise_pos, noise_pos]), rate)
    n_res = 3 * s.points.n
    out: dict[str, Any] = {
        'protocol_duration_s': protocol.duration,
        'n_points': s.points.n,
        'noise': {'rotation_rad': noise_rot, 'position_m': noise_pos},
        'effects': {},
    }
    pri = prior_params(net)
    start = {p.name: p.nominal for p in pri}
    for e in effects or catalogue.names():
        mag = catalogue.MAGNITUDE[e]
        k = len(catalogue.param_names(e))
        need = BIC_MARGIN + k * math.log(n_res)

        over: set[float] = set()  # levels at which the truth turns the attachment over

        def chi2_at(
            fr: float, e: str = e, mag: catalogue.Magnitude = mag, over: set[float] = over
        ) -> float:
            truth = catalogue.switched_on(net, e, {**mag.fixed, mag.param: _magnitude(mag, fr)})
            try:
                y = s.runner.run(compile_model(truth))
            except SolverError:
                return math.nan
            if turned_over(y) is not None:
                over.add(fr)
                return math.nan
            f = fit(net, [Session(replace(s.points, y=y), s.runner)], pri, (), start, 6)
            return f.chi2

        tried = {float(fr): chi2_at(float(fr)) for fr in np.linspace(0.15, 1.0, levels)}
        seen = [fr for fr, c in tried.items() if math.isfinite(c) and c >= need]
        detect = undetectable = None
        if seen:
            # bisect between the first detectable level and the one below it (or 'absent')
            hi = seen[0]
            lo = max((fr for fr in tried if fr < hi), default=0.0)
            for _ in range(BISECT):
                mid = 0.5 * (lo + hi)
                tried[mid] = c = chi2_at(mid)
                if math.isfinite(c) and c >= need:
                    hi = mid
                else:
                    lo = mid
            detect, undetectable = _magnitude(mag, hi), _magnitude(mag, lo)
        out['effects'][e] = {
            'parameter': mag.param,
            'fixed': mag.fixed,
            'needed_chi2': need,
            'levels': [
                {mag.param: _magnitude(mag, fr), 'chi2': tried[fr], 'turned_over': fr in over}
                for fr in sorted(tried)
            ],
            'smallest_detectable': detect,
            'largest_undetectable': undetectable,
            'direction': 'above' if mag.strong > mag.off else 'below',
        }
    return out


#: share of the subjects on which a magnitude must be detectable to be called detectable
#: on other subjects
SUBJECT_QUANTILE = 0.8


def subject_power(
    net: Network,
    doc: dict[str, Any],
    protocol: ses.Protocol,
    noise_rot: float,
    noise_pos: float,
    rate: float,
    subjects: int,
    levels: int = 5,
    effects: Sequence[str] = (),
    seed: int = 0,
    engine: str = 'core',
    rivals: bool = False,
    anatomy_sd: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Power on other subjects: per effect and magnitude, on ``subjects`` hands drawn as
    ``synth --subject`` draws them (:mod:`.truth.subject`, ``doc`` the analysis network's
    document; with ``engine`` 'winkler' each hand's physics is
    :class:`.truth.winkler.WinklerTruth`, as ``synth --engine winkler``), the share of
    the baseline's misfit that the effect's own fit removes, noise-free (the subject's
    own mismatch stays in the misfit, as on a real hand), and
    the tempered evidence a session at this noise would give. A magnitude is detectable
    on other subjects when the share reaches :data:`workflow.SHARE` and the evidence
    :data:`BIC_MARGIN` on at least :data:`SUBJECT_QUANTILE` of them: a workflow that names
    an effect only when it explains most of the misfit cannot name a smaller one on such
    a hand, whatever the noise.

    With ``rivals`` every other catalogue effect is fitted to the same hand as well
    (Box-Hill's question: not only is it seen, but is it told apart): a hand on which a
    rival explains at least as much and would itself pass the share gate is a hand where
    the effect would be confused with it, and it does not count as detectable there
    (``confused_with``, per hand, the rival or None).

    With ``anatomy_sd`` (centre [m], hand scale) each hand is analysed as ``run
    --anatomy`` would analyse it: by the network personalised to its anatomy, measured
    with that error (:func:`.synth.measured_anatomy`)."""
    s = design_points(net, protocol, np.array([noise_rot, noise_pos, noise_pos]), rate)
    hands = []
    docs = []
    models: list[tuple[Network, Session]] = []  # the analysis network of each hand
    for k in range(subjects):
        subj = draw_subject(np.random.default_rng(seed + k))
        hands.append(subject_network(doc, subj))
        docs.append(subject_doc(doc, subj))
        if anatomy_sd is None:
            models.append((net, s))
            continue
        anat = measured_anatomy(hands[-1], float(subj['hand_size']), seed + k, *anatomy_sd)
        own = personalise(net, anat)
        runner = Runner(s.points, ses.schedule(protocol), compile_model(own))
        models.append((own, Session(s.points, runner)))
    truth_at = _winkler_points(s, protocol) if engine == 'winkler' else None
    out: dict[str, Any] = {'subjects': subjects, 'seed': seed, 'engine': engine, 'effects': {}}
    if anatomy_sd is not None:
        out['anatomy_sd'] = {'centre_m': anatomy_sd[0], 'hand_scale': anatomy_sd[1]}
    for e in effects or catalogue.names():
        mag = catalogue.MAGNITUDE[e]
        rows: list[dict[str, Any]] = []
        for fr in np.linspace(1.0 if levels == 1 else 0.15, 1.0, levels):
            value = _magnitude(mag, float(fr))
            shares: list[float] = []
            evid: list[float] = []
            over: list[bool] = []
            confused: list[str | None] = []
            for hand, hand_doc, (an_net, an_s) in zip(hands, docs, models, strict=True):
                params = {**mag.fixed, mag.param: value}
                y: FloatArray | None = None
                base: Fit | None = None
                f: Fit | None = None
                try:
                    if truth_at is None:
                        y = s.runner.run(compile_model(catalogue.switched_on(hand, e, params)))
                    else:
                        y = truth_at(WinklerTruth(hand_doc, {e: params}, {}))
                except SolverError:
                    pass
                # a plate turned over is no session: the attachment came off this hand
                over.append(y is not None and turned_over(y) is not None)
                if y is not None and not over[-1]:
                    sess = [Session(replace(an_s.points, y=y), an_s.runner)]
                    try:
                        base = fit_variant(an_net, sess, (), {}, None, 40, tight=True)
                        f = fit_variant(an_net, sess, (e,), base.values, e, 12)
                    except SolverError:
                        base = f = None
                if base is None or f is None:
                    shares.append(math.nan)
                    evid.append(math.nan)
                    confused.append(None)
                    continue
                # a fit that ends worse than the baseline is scored at 'off', as the workflow
                # does (workflow.at_least_off); the noisy chi-squares would be these plus
                # the degrees of freedom
                drop = max(base.chi2 - f.chi2, 0.0)
                dof = max(base.n_res - base.k, 1)
                phi = disc.dispersion(base.chi2 - drop + dof, base.n_res, base.k)
                shares.append(float(drop / max(base.chi2, 1e-12)))
                evid.append(float(drop / phi - (f.k - base.k) * math.log(f.n_res)))
                confused.append(
                    _confused_with(an_net, sess, base, e, shares[-1]) if rivals else None
                )
            ok = [
                sh >= SHARE and ev > BIC_MARGIN and cw is None
                for sh, ev, cw in zip(shares, evid, confused, strict=True)
            ]
            rows.append(
                {
                    mag.param: value,
                    'share': shares,
                    'tempered_evidence': evid,
                    'detectable_on': float(np.mean(ok)),
                    'turned_over_on': float(np.mean(over)),
                    **({'confused_with': confused} if rivals else {}),
                }
            )
        hit = next((r for r in rows if r['detectable_on'] >= SUBJECT_QUANTILE), None)
        out['effects'][e] = {
            'parameter': mag.param,
            'fixed': mag.fixed,
            'levels': rows,
            'smallest_detectable': None if hit is None else hit[mag.param],
            'direction': 'above' if mag.strong > mag.off else 'below',
        }
    return out


def _confused_with(
    net: Network, sess: list[Session], base: Fit, effect: str, own: float
) -> str | None:
    """The rival effect whose own fit removes at least ``own`` (the hidden effect's share)
    of the baseline's misfit and at least :data:`workflow.SHARE`, or None."""
    best, best_share = None, max(own, SHARE)
    for r in catalogue.names():
        if r == effect:
            continue
        try:
            f = fit_variant(net, sess, (r,), base.values, r, 12)
        except SolverError:
            continue
        share = max(base.chi2 - f.chi2, 0.0) / max(base.chi2, 1e-12)
        if share >= best_share:
            best, best_share = r, share
    return best


def _winkler_points(s: Session, protocol: ses.Protocol) -> Callable[[WinklerTruth], FloatArray]:
    """A function: a Winkler truth's outputs at the design points of ``s`` (solved at the
    times the core's runner steps through, in order, as synth runs it)."""
    sched = ses.schedule(protocol)
    t, mask = model_times(s.points, relaxation=True)
    tq = np.interp(t, sched.t_torque, sched.torque)
    k = np.searchsorted(sched.t_tension, t, side='right') - 1
    pre = sched.tension[np.clip(k, 0, len(sched.t_tension) - 1), 0]

    def run(truth: WinklerTruth) -> FloatArray:
        return np.asarray(truth.run(t, tq, pre)[mask])

    return run


def _magnitude(mag: catalogue.Magnitude, fr: float) -> float:
    """The magnitude a fraction ``fr`` of the way from 'absent' to 'strong'."""
    if mag.log:
        return float(mag.off * (mag.strong / mag.off) ** fr)
    return float(mag.off + fr * (mag.strong - mag.off))


def write_power(rep: dict[str, Any], outdir: Path | None) -> str:
    import json

    lines = [f'Power of a {rep["protocol_duration_s"]:.0f} s protocol ({rep["n_points"]} points):']
    for e, r in rep['effects'].items():
        d = r['smallest_detectable']
        cmp = '>=' if r['direction'] == 'above' else '<='
        u = r['largest_undetectable']
        lines.append(
            f'  {e}: detectable when {r["parameter"]} {cmp} {d:.4g} (not at {u:.4g}); '
            f'"no missing effect found" rules out {r["parameter"]} {cmp} {d:.4g}'
            if d is not None
            else f'  {e}: not detectable up to the strongest level tried'
        )
    other = rep.get('other_subjects')
    if other is None:
        # a user reads these as what a real session can show: it cannot, on another hand
        lines.append(
            'These limits take the model as the truth. On another hand it is not, and the '
            'limits there are far weaker (often no level is detectable): --subjects K '
            'gives the power on K other hands (docs/gap.md).'
        )
    else:
        lines.append(
            f'On other hands ({other["subjects"]} drawn as synth --subject draws them'
            + (', on Winkler foundations' if other.get('engine') == 'winkler' else '')
            + (
                ', each analysed with its anatomy measured to '
                f'{1e3 * other["anatomy_sd"]["centre_m"]:g} mm and '
                f'{other["anatomy_sd"]["hand_scale"]:.0%}'
                if other.get('anatomy_sd')
                else ''
            )
            + '; the '
            f'effect must explain >= 80% of the misfit on {SUBJECT_QUANTILE:.0%} of them):'
        )
        for e, r in other['effects'].items():
            d = r['smallest_detectable']
            cmp = '>=' if r['direction'] == 'above' else '<='
            med = ', '.join(
                f'{lv[r["parameter"]]:.4g}: '
                + (f'{np.nanmedian(lv["share"]):.2f}' if np.any(np.isfinite(lv['share'])) else '-')
                + (
                    f' (turns over on {lv["turned_over_on"]:.0%})'
                    if lv.get('turned_over_on')
                    else ''
                )
                + (
                    ' (confused with '
                    + ', '.join(sorted({c for c in lv['confused_with'] if c}))
                    + f' on {sum(1 for c in lv["confused_with"] if c)})'
                    if any(lv.get('confused_with') or [])
                    else ''
                )
                for lv in r['levels']
            )
            lines.append(
                f'  {e}: detectable when {r["parameter"]} {cmp} {d:.4g} (median share {med})'
                if d is not None
                else f'  {e}: not detectable up to the strongest level tried (median share {med})'
            )
    text = '\n'.join(lines) + '\n'
    if outdir is not None:
        write_text_atomic(outdir / 'power.json', json.dumps(rep, indent=1) + '\n')
        write_text_atomic(outdir / 'power.md', '# Power\n\n```\n' + text + '```\n')
    return text
