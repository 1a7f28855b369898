"""The gap workflow: simulate, find where model and measurement disagree, name the
missing effect, add it, and score the gap before and after (issues 7 and 8).

Every variant is fitted with the baseline's uncertain parameters re-fitted within their
stated priors, so a mis-set baseline is not mistaken for missing physics. A candidate
qualifies when it lowers BIC by more than :data:`BIC_MARGIN` and lowers the held-out
(block cross-validated) error by at least :data:`CV_SE` standard errors; the best
qualifying one is selected only when it is separated from the runner-up by a clear
margin in one of them at least, otherwise the result is ``ambiguous``. Selection
repeats (greedy) until nothing more qualifies.
"""

from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtrc

from ..core.anatomy import Anatomy, personalise, perturbed
from ..core.network import Network
from ..io.background import may_fork
from . import catalogue
from . import discrepancy as disc
from .fit import (
    REPLACES,
    Fit,
    Objective,
    Param,
    Session,
    blocks_of,
    effect_params,
    finish,
    fit,
    param_report,
    prior_params,
)
from .holds import CREEP_EFFECT, creep_z
from .runner import CHANNELS

FloatArray = NDArray[np.float64]

BIC_MARGIN = 10.0  # "very strong" evidence (Kass and Raftery 1995)
AMBIGUITY_BIC = 10.0  # best vs runner-up
CV_SE = 2.0  # held-out difference, in standard errors, that counts as clear
GAP_P = 1e-3  # the baseline's misfit must be this unlikely under the noise alone
BIN_P = 1e-4  # a condition's residuals this unlikely are a disagreement
WIDEN = 2.0  # prior ranges stretched by this factor (log space) for the sensitivity check
INCLUSION = 0.9  # least block-bootstrap inclusion of a named effect
PROFILE_CHI2 = 3.84  # tempered chi-square rise that closes a profile (95%, one parameter)
# under model-form error (calibrated on the mismatched suite, seeds 100-255 and 300-455;
# docs/gap.md)
SHARE = 0.8  # least share of the current model's excess chi-square the candidate removes
LEAD = 2.5  # least ratio of its tempered evidence to the runner-up's (a rival: a candidate
# that beats model + discrepancy held out)
# ... or a partial explanation that is strongly predictive beyond the discrepancy
# (calibrated on seeds 100-655, run again with these statistics; docs/gap.md)
SHARE_PART = 0.6  # least share of the bare misfit
SHARE_DISC = 0.5  # least share of the misfit left by model + discrepancy
HELDOUT_PART = 100.0  # least held-out evidence over model + discrepancy
#: relaxation is fitted only where the holds creep beyond the current model: one-sided z
#: (holds.creep_z) at least this in some channel; below it in every channel (and with
#: holds to tell) it is scored at its 'off' value, not fitted (Options.creep_screen)
SCREEN_Z = 2.0
SEED = 20130  # the block bootstrap's generator (results repeat run to run)


@dataclass
class Options:
    """Budgets: least-squares iterations (each costs 1 + p model runs) for the baseline
    and for each candidate (which starts from its best grid start)."""

    jobs: int = 1
    max_nfev: int = 3
    baseline_nfev: int = 6
    converge_nfev: int = 40  # the baseline's first fit runs to convergence (or this budget)
    pick: str | None = None  # effect to select when the result is ambiguous
    sensitivity: bool = True
    creep_screen: bool = True  # relaxation not fitted where the holds show no creep


@dataclass
class Candidate:
    effect: str
    fit: Fit
    delta_bic: float
    cv_gain_se: float  # held-out improvement over the current model, in standard errors
    qualifies: bool
    evidence: float = 0.0  # tempered chi-square drop minus the parameters' BIC price
    null_gain_se: float = 0.0  # held-out gain over current + discrepancy, block errors
    discrepancy_scale: float = 0.0
    inclusion: float | None = None  # block-bootstrap inclusion (judged candidates only)
    share: float = 0.0  # share of the current model's excess chi-square it explains
    share_disc: float = 0.0  # the same beyond the discrepancy (both sides with it)
    heldout_evidence: float = 0.0  # tempered held-out chi-square drop over the null
    heldout_evidence_disc: float = 0.0  # the same, candidate + discrepancy over the null
    null_gain_disc_se: float = 0.0  # held-out gain, both with discrepancy, block errors
    misfit_p: float = 0.0  # the current model's misfit p-value
    # raw statistics, kept so that a change of the rule can be re-scored offline from a
    # report: chi-squares in-sample and held out, of the current model (``base_``) and of
    # the candidate, bare and with the discrepancy at the candidate's scale (``_disc``)
    stats: dict[str, float] = field(default_factory=dict)
    profile: dict[str, list[float]] = field(default_factory=dict)  # tempered rises per side
    at_bound: list[str] = field(default_factory=list)
    mimicked: str = ''  # as weak as another hand's mismatch mimics (catalogue.mimicked)
    refined_from: float | None = None  # the chi-square of a fit the profile found short
    open_profile: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)  # why it is not named
    short_of_lead: bool = False  # among its reasons: it does not lead the others (LEAD)
    fitted: bool = True  # False: scored at its 'off' value (no_creep)

    @property
    def only_short_of_lead(self) -> bool:
        """Passes every gate but the lead: it explains the misfit as well as a named
        effect would, but so does another."""
        return self.short_of_lead and len(self.reasons) == 1

    @property
    def absorbs(self) -> bool:
        """Lowers the misfit (by BIC or tempered) but fails a gate: it absorbs misfit."""
        return not self.qualifies and (self.evidence > BIC_MARGIN or self.delta_bic < -BIC_MARGIN)


@dataclass
class Round:
    base: Fit
    candidates: list[Candidate]
    chosen: str | None
    ambiguous: list[str] = field(default_factory=list)
    note: str = ''


@dataclass
class Result:
    baseline: Fit
    final: Fit
    rounds: list[Round]
    selected: list[str]
    ambiguous: list[str]
    gap_p: float
    sensitivity: dict[str, Any] = field(default_factory=dict)
    outcome: str = 'fits'  # named | ambiguous | fits | model_form_error
    picked: bool = False
    memory: dict[str, Any] = field(default_factory=dict)  # the creep test (gap.memory)
    # (effect, the recheck that withdrew it: WIDER or anatomy_draw(k)), in order
    withdrawn: list[tuple[str, str]] = field(default_factory=list)


# -------------------------------------------------------------- conditions and disagreement


def conditions(sessions: list[Session]) -> dict[str, tuple[FloatArray, list[tuple[str, Any]]]]:
    """Per condition: the value at every point and its bins (label, predicate argument)."""
    pts = [s.points for s in sessions]
    torque = np.concatenate([p.torque for p in pts])
    pre = np.concatenate([p.pretension for p in pts])
    since = np.concatenate(
        [np.where(np.array(p.kind) == 'hold', p.since_step, np.inf) for p in pts]
    )
    rate = np.concatenate([np.abs(p.rate) for p in pts])
    levels = sorted({round(float(v) * 2) / 2 for v in pre})
    out: dict[str, tuple[FloatArray, list[tuple[str, Any]]]] = {
        'pretension': (np.round(pre * 2) / 2, [(f'{lv:g} N', ('eq', lv)) for lv in levels]),
        'moment': (
            torque,
            [
                ('flexion < -0.02 N m', ('lt', -0.02)),
                ('near zero', ('in', (-0.02, 0.02))),
                ('extension > 0.02 N m', ('gt', 0.02)),
            ],
        ),
        '|moment|': (
            np.abs(torque),
            [
                ('0-0.05 N m', ('in', (0.0, 0.05))),
                ('0.05-0.2 N m', ('in', (0.05, 0.2))),
                ('0.2-0.35 N m', ('in', (0.2, 0.35))),
                ('> 0.35 N m', ('gt', 0.35)),
            ],
        ),
        'time since step': (
            since,
            [
                ('< 0.1 s', ('in', (0.0, 0.1))),
                ('0.1-0.3 s', ('in', (0.1, 0.3))),
                ('> 0.3 s', ('in', (0.3, 1e9))),
            ],
        ),
        'rate': (rate, [('hold', ('lt', 0.05)), ('ramp', ('gt', 0.05))]),
    }
    return out


def _mask(v: FloatArray, rule: tuple[str, Any]) -> NDArray[np.bool_]:
    kind, a = rule
    if kind == 'eq':
        return np.asarray(np.isclose(v, a))
    if kind == 'lt':
        return np.asarray(v < a)
    if kind == 'gt':
        return np.asarray(v > a)
    return np.asarray((v >= a[0]) & (v < a[1]))


ORDERED = ('pretension', '|moment|', 'time since step')


def by_condition(z: FloatArray, sessions: list[Session]) -> list[dict[str, Any]]:
    """Residual statistics (noise units) per condition, bin and channel."""
    zz = z.reshape(-1, 3)
    out = []
    for cond, (vals, bins) in conditions(sessions).items():
        for c, ch in enumerate(CHANNELS):
            rows = []
            for label, rule in bins:
                m = _mask(vals, rule)
                n = int(m.sum())
                if n == 0:
                    continue
                e = zz[m, c]
                chi2 = float(e @ e)
                rows.append(
                    {
                        'bin': label,
                        'n': n,
                        'rms': math.sqrt(chi2 / n),
                        'mean': float(e.mean()),
                        'p': float(chdtrc(n, chi2)),
                    }
                )
            out.append({'condition': cond, 'channel': ch, 'bins': rows})
    return out


def _statement(entry: dict[str, Any]) -> str:
    rows = entry['bins']
    bad = [r for r in rows if r['p'] < BIN_P and r['rms'] > 1.5]
    ch = entry['channel'].replace('_rad', ' (rotation)').replace('_m', ' translation')
    cond = entry['condition']
    worst = max(bad, key=lambda r: r['rms'])
    side = 'below' if worst['mean'] > 0 else 'above'
    if cond in ORDERED and len(rows) > 1:
        first, last = rows[0], rows[-1]
        if last['rms'] > 1.5 * first['rms'] and last in bad:
            return (
                f'{ch} error grows with {cond}: {first["rms"]:.1f} sigma at {first["bin"]} '
                f'to {last["rms"]:.1f} sigma at {last["bin"]} (model {side} the measurement)'
            )
        if first['rms'] > 1.5 * last['rms'] and first in bad:
            return (
                f'{ch} error falls with {cond}: {first["rms"]:.1f} sigma at {first["bin"]} '
                f'to {last["rms"]:.1f} sigma at {last["bin"]} (model {side} the measurement)'
            )
    return (
        f'{ch} error is largest at {cond} {worst["bin"]}: {worst["rms"]:.1f} sigma over '
        f'{worst["n"]} points (model {side} the measurement)'
    )


def disagreement(z: FloatArray, sessions: list[Session]) -> list[dict[str, Any]]:
    """Conditions where the residuals exceed the noise, with a plain statement each,
    worst first."""
    out = []
    for entry in by_condition(z, sessions):
        bad = [r for r in entry['bins'] if r['p'] < BIN_P and r['rms'] > 1.5]
        if bad:
            out.append(
                {**entry, 'statement': _statement(entry), 'worst_rms': max(r['rms'] for r in bad)}
            )
    out.sort(key=lambda e: -float(e['worst_rms']))
    return out


# -------------------------------------------------------------- fitting candidates


def _start_values(
    net: Network,
    sessions: list[Session],
    params: list[Param],
    effects: tuple[str, ...],
    base: dict[str, float],
    new: str | None,
) -> list[dict[str, float]]:
    """Current values for known parameters; for a new effect, its best grid start from the
    current priors and its best from the nominal ones (one start when they coincide), or
    every grid start from both for an effect of :data:`catalogue.EVERY_START`."""
    start = {p.name: base.get(p.name, p.nominal) for p in params}
    if new is None:
        return [start]
    # the baseline's priors bend to absorb the missing effect, so starts from the nominal
    # priors are tried too
    nominal = {**start, **{p.name: p.nominal for p in params if p.effect is None}}
    obj = Objective(net, sessions, params, effects)
    # a start whose run needs the core's slow settling (about 1 s a solve) is a poor start:
    # it is skipped, not settled (19 of 46 s of a 'steps' run went there)
    obj.fallbacks = False
    out: list[dict[str, float]] = []
    for prior_start in (start, nominal):
        best, best_cost = None, math.inf
        for combo in catalogue.starts(new):
            trial = dict(prior_start)
            trial.update({f'{new}.{k}': v for k, v in combo.items()})
            x = np.array([p.to_x(trial[p.name]) for p in params])
            z = obj(x)
            cost = float(z @ z)
            if new in catalogue.EVERY_START:
                if not obj.last_f or trial in out:  # a failed run is no start
                    continue
                out.append(trial)
            elif cost < best_cost:
                best, best_cost = trial, cost
        if best is not None and best not in out:
            out.append(best)
    return out or [start]


def params_for(
    net: Network, effects: tuple[str, ...], widen: float = 1.0, kept: tuple[str, ...] = ()
) -> list[Param]:
    frozen = tuple(p for e in effects for p in REPLACES.get(e, ()))
    out = prior_params(net, widen, frozen, kept)
    for e in effects:
        out += effect_params(e)
    return out


def fit_variant(
    net: Network,
    sessions: list[Session],
    effects: tuple[str, ...],
    base: dict[str, float],
    new: str | None,
    max_nfev: int,
    widen: float = 1.0,
    tight: bool = False,
    kept: tuple[str, ...] = (),
) -> Fit:
    params = params_for(net, effects, widen, kept)
    # each start fitted, the better kept: the lowest start by one run can be where the
    # effect's gradient vanishes (slip at mu 0.5 on a 136 s session of another hand: 1.40e6
    # -> 1.37e6 after 9 iterations, where the nominal priors' best start, 1.43e6, reached
    # 4.4e5 and the truth's mu 0.254 is fitted as 0.28)
    starts = _start_values(net, sessions, params, effects, base, new)
    fits = [fit(net, sessions, params, effects, s, max_nfev, tight) for s in starts]
    return min(fits, key=lambda f: (f.failed, f.chi2))


Job = tuple[tuple[str, ...], dict[str, float], str | None, int]
T = TypeVar('T')
R = TypeVar('R')


@dataclass
class _Shared:
    """What the jobs of one parallel step share: the network, the sessions and the warm
    starts their runners hold now. Every job starts from those warm starts
    (:meth:`restore`), whichever process runs it and whatever ran there before, so
    ``--jobs 1`` and ``--jobs N`` give the same fits to the last bit. The step owns it;
    a forked pool's workers inherit it through :func:`_adopt`."""

    net: Network
    sessions: list[Session]
    warm: list[Any]

    @classmethod
    def of(cls, net: Network, sessions: list[Session]) -> _Shared:
        return cls(net, sessions, [s.runner.warm_starts() for s in sessions])

    def restore(self) -> None:
        for s, w in zip(self.sessions, self.warm, strict=True):
            s.runner.restore(w)

    def fit_job(self, args: Job) -> Fit:
        effects, base, new, nfev = args
        self.restore()
        if nfev == 0 and new is not None:  # not fitted: the effect at its 'off' value
            return off_fit(self.net, self.sessions, effects, base, new)
        return fit_variant(self.net, self.sessions, effects, base, new, nfev)

    def score_job(self, args: tuple[Fit, str, Fit, float, int]) -> Candidate:
        f, effect, current, misfit_p, seed = args
        self.restore()
        f = at_least_off(self.net, self.sessions, f, effect, current)
        return judge(
            self.net, self.sessions, current, f, effect, misfit_p, np.random.default_rng(seed)
        )

    def round_job(self, args: tuple[Job, Fit, float, int, int]) -> Candidate:
        """One candidate of a round: its fit, its refit if it earns one, its score."""
        job, current, misfit_p, seed, refit_nfev = args
        f = self.fit_job(job)
        if earns_refit(current, f):
            again = self.fit_job((f.effects, f.values, None, refit_nfev))
            f = again if again.bic < f.bic else f
        assert job[2] is not None
        return self.score_job((f, job[2], current, misfit_p, seed))

    def map(
        self, here: Callable[[T], R], there: Callable[[T], R], items: list[T], n_jobs: int
    ) -> list[R]:
        """``items`` through ``here`` in this process (``n_jobs`` 1, a single item, or a
        process that may not fork: :func:`may_fork`) or through ``there`` (the
        module-level twin that reaches the adopted state) in a forked pool; the runners'
        warm starts restored after either. Both give the same results to the last bit."""
        try:
            if n_jobs <= 1 or len(items) <= 1 or not may_fork():
                return [here(a) for a in items]
            with self.pool(n_jobs) as pool:
                return list(pool.map(there, items))
        finally:
            self.restore()

    def pool(self, n_jobs: int) -> ProcessPoolExecutor:
        """Forked workers that hold this step's state: forking passes it without pickling
        (the runners' warm starts come along); the parent's modules are left untouched."""
        return ProcessPoolExecutor(
            n_jobs, mp_context=mp.get_context('fork'), initializer=_adopt, initargs=(self,)
        )


def _unsorted(done: list[R], order: list[int]) -> list[R]:
    """Results computed in ``order`` (item ``order[k]`` gave ``done[k]``), by item."""
    out = list(done)
    for k, i in enumerate(order):
        out[i] = done[k]
    return out


# set only inside a pool's forked worker process, which serves that one pool's step
_ADOPTED: list[_Shared] = []


def _adopt(shared: _Shared) -> None:
    _ADOPTED[:] = [shared]


def _fit_job(args: Job) -> Fit:
    return _ADOPTED[0].fit_job(args)


def _score_job(args: tuple[Fit, str, Fit, float, int]) -> Candidate:
    return _ADOPTED[0].score_job(args)


def _longest_first(job: Job) -> tuple[bool, bool]:
    """Sort key that starts the longest jobs first, so that the others fill the other
    processes meanwhile: a relaxing model is solved at 5x the instants (8757 against 1813
    on a 136 s session), an effect of :data:`catalogue.EVERY_START` is fitted from each
    of its starts."""
    effects, _, new, nfev = job
    return nfev == 0 or 'viscoelastic_relaxation' not in effects, new not in catalogue.EVERY_START


def fit_many(
    net: Network,
    sessions: list[Session],
    jobs: list[Job],
    n_jobs: int,
) -> list[Fit]:
    """Fits in parallel processes (fork: the runners' warm starts come along)."""
    if len(jobs) <= 1:
        return [fit_variant(net, sessions, *j) for j in jobs]
    order = sorted(range(len(jobs)), key=lambda i: _longest_first(jobs[i]))
    shared = _Shared.of(net, sessions)
    done = shared.map(shared.fit_job, _fit_job, [jobs[i] for i in order], n_jobs)
    return _unsorted(done, order)


def refine(
    net: Network, sessions: list[Session], fits: list[Fit], current: Fit, opts: Options
) -> list[Fit]:
    """Every fit whose tempered evidence exceeds BIC_MARGIN continued to the baseline's
    budget (the better of the short and the continued fit kept), so that candidates are
    compared on fits of equal budget. A short fit from a grid start far from its optimum
    stops short: with stiffening hidden on 8 N extension, co-contraction lowered BIC by 24.9
    after 3 iterations and by 42.3 continued, stiffening by 43.0 and 46.0; compared after 3
    iterations, stiffening was named. The next round's gains are then not just the
    iterations this one stopped short of. (It costs 15-25% more run time than continuing
    only the chosen fit; continuing only the rivals within half of the best's drop, 10%.)"""
    # tempered: under model-form error every candidate lowers the bare BIC (by thousands on
    # a mismatched subject), and refining them all cost 166 s of a 136 s session's run
    todo = [i for i, f in enumerate(fits) if earns_refit(current, f)]
    jobs: list[Job] = [(fits[i].effects, fits[i].values, None, opts.baseline_nfev) for i in todo]
    out = list(fits)
    for i, f in zip(todo, fit_many(net, sessions, jobs, opts.jobs), strict=True):
        if f.bic < out[i].bic:
            out[i] = f
    return out


def earns_refit(current: Fit, f: Fit) -> bool:
    """Whether :func:`refine` continues the fit ``f``."""
    return not f.failed and disc.tempered_evidence(current, f) > BIC_MARGIN


def cv_gain_se(a: Fit, b: Fit) -> float:
    """Held-out improvement of b over a, in standard errors of the paired difference."""
    d = a.cv_z**2 - b.cv_z**2
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.inf
    return float(d.mean() / se) if se > 0 else 0.0


def off_values(
    effect: str,
    values: dict[str, float],
    current: list[Param],
    params: list[Param],
    strap_k: float,
) -> dict[str, float] | None:
    """The current model's ``values`` (of its parameters ``current``) with ``effect`` at
    its 'off' value among the variant's ``params`` (the same model as the current one), or
    None when 'off' lies outside the effect's search range; ``strap_k`` [N/m] is the
    network's webbing stiffness."""
    mag = catalogue.MAGNITUDE[effect]
    off = {mag.param: mag.off, **mag.fixed}
    if effect == 'strap_elasticity':
        # it replaces the strap prior: 'off' is the webbing estimate times that prior
        prior = next((p for p in current if p.path in REPLACES[effect]), None)
        off[mag.param] = strap_k * (values[prior.name] if prior else 1.0)
    out = dict(values)
    for p in params:
        if p.effect == effect:
            v = off.get(p.path, p.nominal)
            if not p.lower <= v <= p.upper:
                return None
            out[p.name] = v
    return out


def no_creep(sessions: list[Session], current: Fit) -> str | None:
    """Why relaxation is not fitted against ``current``: its holds show no creep beyond
    the model's (:func:`holds.creep_z` < :data:`SCREEN_Z` in every channel). None when
    they do, or when no hold has a step to creep from (the test cannot tell)."""
    z, holds = creep_z([s.points for s in sessions], current.pred)
    if not holds.any() or float(np.max(z)) >= SCREEN_Z:
        return None
    return (
        f'not fitted: the holds show no creep beyond the model (largest z {np.max(z):.1f} < '
        f'{SCREEN_Z:g} over {int(np.max(holds))} holds); scored at its off value'
    )


def off_fit(
    net: Network,
    sessions: list[Session],
    effects: tuple[str, ...],
    base: dict[str, float],
    new: str,
) -> Fit:
    """The variant ``effects`` with ``new`` at its 'off' value (:func:`off_values`) and the
    other parameters at ``base``: the current model, scored as a candidate without fitting
    it. ``new`` is one whose 'off' lies in its search range (the screened relaxation)."""
    params = params_for(net, effects)
    current = params_for(net, tuple(e for e in effects if e != new))
    start = off_values(new, base, current, params, float(net.straps[0].stiffness_n_per_m))
    assert start is not None, f"{new}'s 'off' lies outside its search range"
    obj = Objective(net, sessions, params, effects)
    return finish(obj, np.array([p.to_x(start[p.name]) for p in params]))


def at_least_off(net: Network, sessions: list[Session], f: Fit, effect: str, current: Fit) -> Fit:
    """``f``, or the candidate at its 'off' value when the fit ended worse than the model
    without it (a short fit from a grid start may stop short of the current model)."""
    if not f.failed and f.chi2 <= current.chi2:
        return f
    strap_k = float(net.straps[0].stiffness_n_per_m)
    start = off_values(effect, current.values, current.params, f.params, strap_k)
    if start is None:
        return f
    obj = Objective(net, sessions, f.params, f.effects)
    x = np.array([p.to_x(start[p.name]) for p in f.params])
    off = finish(obj, x)
    return off if off.chi2 < f.chi2 or f.failed else f


#: fractions of the way from the fit to a search bound (transformed) where the profile is
#: evaluated, nearest first; a side closes at the first that rises by PROFILE_CHI2
PROFILE_GRID = (0.25, 0.5, 1.0)
REFINE_NFEV = 3  # the refit of a fit the profile found short of its optimum (Options.max_nfev)


def profile_open(
    net: Network,
    sessions: list[Session],
    f: Fit,
    effect: str,
    phi: float,
    rises: dict[str, list[float]] | None = None,
    better: list[tuple[float, FloatArray]] | None = None,
) -> list[str]:
    """The effect's parameters whose profile stays within PROFILE_CHI2 (tempered by
    ``phi``) of the fit all the way to a search bound: the model on a coarse grid towards
    each bound (:data:`PROFILE_GRID`, stopping where it rises), the other parameters and
    the calibration re-fitted by one Gauss-Newton step and the model run there. The
    profile's value is taken as the lower chi-square of the point before and after that
    step, both achievable with the parameter held, so an upper bound on the profile; the
    step is run only where the point before it rises, the only case it can change. (The
    step's linear prediction alone is no bound: on a series compliance hidden in another
    subject (seed 552) it predicted chi-squares below the optimum itself, -52 tempered
    units, where the model run after the step rose by 86-436, and the profile was called
    open.) A point whose model needs the core's slow settling counts as a rise (the model
    is far from the data there): the bounds alone took 120 s each on a 136 s session.
    ``rises`` (when given) receives the tempered rises, per parameter and side
    ('param@lower'), and the linear predictions ('param@lower:linear'); ``better`` the
    chi-square and point of every model run below the fit by more than PROFILE_CHI2 (the
    fit stopped short of its optimum)."""
    obj = Objective(net, sessions, f.params, f.effects)
    obj.fallbacks = False
    n_p = len(f.params)
    lo = np.array([p.to_x(p.lower) for p in f.params])
    hi = np.array([p.to_x(p.upper) for p in f.params])
    out = []
    for j, p in enumerate(f.params):
        if p.effect != effect:
            continue
        others = [i for i in range(f.jac.shape[1]) if i != j]
        for bound in (p.lower, p.upper):
            closed = False
            key = f'{p.name.split(".", 1)[1]}@{"lower" if bound == p.lower else "upper"}'
            for frac in PROFILE_GRID:
                x = f.x.copy()
                x[j] = f.x[j] + frac * (p.to_x(bound) - f.x[j])
                z = obj(x)
                step, *_ = np.linalg.lstsq(f.jac[:, others], -z, rcond=None)
                r = z + f.jac[:, others] @ step
                rise = (float(z @ z) - f.chi2) / phi
                if better is not None and rise <= -PROFILE_CHI2:
                    better.append((float(z @ z), x.copy()))
                if rise >= PROFILE_CHI2:
                    # only a rise can be undone by the step: otherwise the lower of the
                    # two is below the threshold whatever the model gives after it
                    x2 = x.copy()  # the step's parameter part (calibration re-solved)
                    x2[[i for i in others if i < n_p]] += step[: n_p - 1]
                    x2 = np.clip(x2, lo, hi)
                    x2[j] = x[j]
                    z2 = obj(x2)
                    rise = min(rise, (float(z2 @ z2) - f.chi2) / phi)
                    if better is not None and rise <= -PROFILE_CHI2:
                        better.append((float(z2 @ z2), x2.copy()))
                if rises is not None:
                    rises.setdefault(key, []).append(rise)
                    rises.setdefault(key + ':linear', []).append((float(r @ r) - f.chi2) / phi)
                if rise >= PROFILE_CHI2:
                    closed = True
                    break
            if not closed:
                out.append(p.name.split('.', 1)[1])
                break
    return out


def judge(
    net: Network,
    sessions: list[Session],
    current: Fit,
    f: Fit,
    effect: str,
    misfit_p: float,
    rng: np.random.Generator,
    refine: bool = True,
) -> Candidate:
    """Score a candidate against the null (current model + discrepancy): every statistic
    of the rule is computed (so that the suite can calibrate it), then the gates are
    applied by :func:`apply_gates` once the round's rivals are known. A fit the profile
    finds short of its optimum (a point below it by more than PROFILE_CHI2) is fitted
    again from the lowest such point, and that fit is scored (once, ``refine``; for the
    effects of :data:`catalogue.MISMATCH_MIMICS`)."""
    dbic = f.bic - current.bic
    cand = Candidate(effect, f, dbic, cv_gain_se(current, f), False)
    if f.failed:
        cand.reasons.append('fit failed')
        return cand
    phi = disc.dispersion(f.chi2, f.n_res, f.k)
    cand.evidence = disc.tempered_evidence(current, f)
    cand.discrepancy_scale = disc.scale_of(phi)
    cand.share = disc.share_of_misfit(current, f)
    blocks = blocks_of(sessions)
    # the null is the current model plus the discrepancy; the candidate goes without it
    z_null, cv_null, _ = disc.with_discrepancy(current, sessions, cand.discrepancy_scale)
    cand.null_gain_se = disc.block_gain_se(cv_null, f.cv_z, blocks)
    cand.heldout_evidence = disc.heldout_evidence(cv_null, f.cv_z, f.k - current.k)
    # the same comparison with the discrepancy on both sides: what the effect adds that a
    # smooth, small model-form error cannot
    z_both, cv_both, _ = disc.with_discrepancy(f, sessions, cand.discrepancy_scale)
    cand.heldout_evidence_disc = disc.heldout_evidence(cv_null, cv_both, f.k - current.k)
    cand.null_gain_disc_se = disc.block_gain_se(cv_null, cv_both, blocks)
    cand.misfit_p = misfit_p
    cand.stats = {
        'n_res': float(f.n_res),
        'k': float(f.k),
        'base_k': float(current.k),
        'chi2': f.chi2,
        'base_chi2': current.chi2,
        'chi2_disc': float(z_both @ z_both),
        'base_chi2_disc': float(z_null @ z_null),
        'heldout_chi2': float(f.cv_z @ f.cv_z),
        'base_heldout_chi2': float(current.cv_z @ current.cv_z),
        'heldout_chi2_disc': float(cv_both @ cv_both),
        'base_heldout_chi2_disc': float(cv_null @ cv_null),
    }
    cand.share_disc = disc.share_beyond(cand.stats)
    cand.mimicked = catalogue.mimicked(effect, f.effect_params(effect))
    if cand.evidence <= BIC_MARGIN:
        return cand
    rep = param_report(f)
    cand.at_bound = [
        k.split('.', 1)[1] for k, v in rep.items() if k.startswith(effect + '.') and v['at_bound']
    ]
    cand.inclusion = disc.inclusion(current, f, blocks, BIC_MARGIN, rng)
    better: list[tuple[float, FloatArray]] = []
    cand.open_profile = profile_open(net, sessions, f, effect, phi, cand.profile, better)
    if better and refine and effect in catalogue.MISMATCH_MIMICS:
        # the short fit stopped before its optimum (co-contraction hidden on another hand,
        # seed 7351: 0.00578 fitted, 109 tempered units lower at 0.0069, the profile 'open').
        # Only where the catalogue bounds what another hand's mismatch mimics: refitted,
        # stiffening fitted a null of another hand to the noise (6104: 449 -> 226)
        x = min(better, key=lambda b: b[0])[1]
        start = {p.name: p.from_x(float(v)) for p, v in zip(f.params, x, strict=True)}
        again = fit(net, sessions, f.params, f.effects, start, REFINE_NFEV)
        if not again.failed and again.chi2 < f.chi2:
            out = judge(net, sessions, current, again, effect, misfit_p, rng, refine=False)
            out.refined_from = f.chi2
            return out
    return cand


def apply_gates(cands: list[Candidate]) -> None:
    """The naming rule (docs/gap.md, 'The rule'), on one round's scored candidates (sorted
    by tempered evidence, best first). Sets ``qualifies`` and ``reasons``."""
    scored = [c for c in cands if not c.fit.failed]
    for i, c in enumerate(scored):
        if c.misfit_p >= GAP_P:
            c.reasons.append('the current model fits within the noise')
        if c.evidence <= BIC_MARGIN:
            c.reasons.append(f'tempered evidence {c.evidence:.1f} <= {BIC_MARGIN:g}')
        if c.cv_gain_se < CV_SE:
            c.reasons.append(f'held-out gain over the model {c.cv_gain_se:.1f} SE < {CV_SE:g}')
        # held out, too, by a very strong margin: strap elasticity on seed 952 (series
        # compliance hidden) passed every other gate at 4, the truth at -24
        if c.heldout_evidence_disc <= BIC_MARGIN:
            c.reasons.append(
                'held-out evidence over model + discrepancy '
                f'{c.heldout_evidence_disc:.1f} <= {BIC_MARGIN:g}'
            )
        if c.at_bound:
            c.reasons.append(f'at a search bound: {", ".join(c.at_bound)}')
        if c.mimicked:
            c.reasons.append(f"as weak as another hand's mismatch mimics ({c.mimicked})")
        if c.inclusion is not None and c.inclusion < INCLUSION:
            c.reasons.append(f'bootstrap inclusion {c.inclusion:.2f} < {INCLUSION:g}')
        if c.open_profile:
            c.reasons.append(f'open profile: {", ".join(c.open_profile)}')
        if misfits(c):
            # under model-form error every flexible candidate absorbs some misfit: the
            # named one must explain most of it and lead the others clearly. So must one
            # that itself still misfits, though too little for a discrepancy (rmse < 1.22):
            # on another hand, its anatomy given, stiffening explained 58% of a null's
            # misfit (seed 902, chi-square 307 -> 221 on 157 dof)
            if not share_ok(c.share, c.share_disc, c.heldout_evidence_disc):
                c.reasons.append(
                    f'explains {c.share:.0%} of the misfit < {SHARE:.0%} (and not >= '
                    f'{SHARE_PART:.0%}, {SHARE_DISC:.0%} beyond the discrepancy, held-out '
                    f'evidence >= {HELDOUT_PART:g}: {c.share_disc:.0%}, '
                    f'{c.heldout_evidence_disc:.0f})'
                )
            # a runner-up that does not beat model + discrepancy held out only absorbs
            # misfit in-sample: it is no rival explanation (seed 552: strap elasticity,
            # 856 against series compliance's 1983, held out -49 against 127)
            others = [
                o.evidence for o in scored[:i] + scored[i + 1 :] if o.heldout_evidence_disc > 0.0
            ]
            runner = max(others, default=0.0)
            if c.evidence < LEAD * max(runner, BIC_MARGIN):
                c.short_of_lead = True
                c.reasons.append(
                    f'tempered evidence {c.evidence:.0f} < {LEAD:g} x the next ({runner:.0f})'
                )
        c.qualifies = not c.reasons


def rivals_of(
    best: Candidate, cands: list[Candidate], blocks: NDArray[np.int64]
) -> list[Candidate]:
    """The candidates that make naming ``best`` a guess. A rival need not pass every
    gate: one that fits the data about as well (tempered evidence within
    :data:`AMBIGUITY_BIC`, held-out difference < :data:`CV_SE`) but fails a plausibility
    gate (an open profile, say) is one; and so is one that passes every gate but the lead,
    a complete explanation of its own (hidden series compliance on another hand: strap
    elasticity 2396 named, series compliance 703 passing all else; in the six suites no
    named effect had such a runner-up). A runner-up that still misfits is no complete
    explanation beside a best that needs no discrepancy, rmse < 1.22 sigma (strap
    elasticity hidden, own synth seed 3: strap 4485 at the noise, slip 242 short only of
    the lead; the ambiguous test's two sessions: stiffening chi-square 372 on 331 dof,
    co-contraction 422, p 6e-4). The best is not held to the stricter p-value: on another
    hand (4704, strap 4.49 kN/m) strap elasticity fitted to 224 on 157 dof (p 3e-4) and
    series compliance, at 6567, would have made it a guess. Nor is the lead gate's
    2.5 x applied only to misfitting candidates: a runner-up that passes every gate at
    the noise within that factor of the best is a second complete explanation (a null on
    another hand, seed 7100: slip 219 named, co-contraction 191 qualifying too)."""
    at_noise = best.discrepancy_scale == 0.0
    return [
        c
        for c in cands
        if c is not best
        and not c.fit.failed
        and (
            (c.only_short_of_lead and not (at_noise and misfits(c)))
            or (c.qualifies and LEAD * c.evidence > best.evidence)
            or (
                c.evidence > BIC_MARGIN
                and best.evidence - c.evidence < AMBIGUITY_BIC
                and disc.block_gain_se(c.fit.cv_z, best.fit.cv_z, blocks) < CV_SE
            )
        )
    ]


def rival_explanations(cands: list[Candidate]) -> list[str]:
    """The effects that each explain the misfit and pass every gate but the lead, when no
    candidate qualifies and two or more do so: rival explanations (outcome 'ambiguous',
    with the deciding experiment), not a model-form error. Not seen on the five suites of
    110 sessions (re-scored offline); a 2 kN/m strap on another hand gave strap 16765
    against series compliance 14430, each short only of the lead."""
    if any(c.qualifies for c in cands):
        return []
    close = [c.effect for c in cands if c.only_short_of_lead]
    return close if len(close) >= 2 else []


def noise_p(chi2: float, n_res: float, k: float) -> float:
    """Probability of a chi-square this large under the noise alone."""
    return float(chdtrc(max(n_res - k, 1), chi2))  # scipy.stats.chi2.sf's own function


def still_misfits(c: Candidate) -> bool:
    """The candidate's own chi-square is unlikely under the noise alone (p < GAP_P)."""
    if 'chi2' not in c.stats:
        return False
    return noise_p(c.stats['chi2'], c.stats['n_res'], c.stats['k']) < GAP_P


def misfits(c: Candidate) -> bool:
    """Under model-form error (a discrepancy in its null) or still misfitting itself: the
    share and lead gates apply, and it is no rival of a best at the noise."""
    return c.discrepancy_scale > 0.0 or still_misfits(c)


def fit_misfits(f: Fit) -> bool:
    """:func:`misfits` of a candidate's fit, before it is scored (the rechecks' refits)."""
    scale = disc.scale_of(disc.dispersion(f.chi2, f.n_res, f.k))
    return scale > 0.0 or noise_p(f.chi2, f.n_res, f.k) < GAP_P


def share_ok(share: float, share_disc: float, heldout_disc: float) -> bool:
    """The share gate under model-form error: most of the misfit explained (:data:`SHARE`),
    or a partial explanation (:data:`SHARE_PART`) that also removes most of what model +
    discrepancy leave (:data:`SHARE_DISC`) and predicts held-out blocks beyond the
    discrepancy strongly (:data:`HELDOUT_PART`). Relaxation hidden on another subject
    (seed 554) explained 72% of the bare misfit, 77% beyond the discrepancy, held-out
    evidence 187; the closest null, strap elasticity on seed 301: 74%, 19%, 11."""
    if share >= SHARE:
        return True
    return share >= SHARE_PART and share_disc >= SHARE_DISC and heldout_disc >= HELDOUT_PART


def score_many(
    net: Network,
    sessions: list[Session],
    fits: list[Fit],
    effects: list[str],
    current: Fit,
    misfit_p: float,
    seeds: list[int],
    n_jobs: int,
) -> list[Candidate]:
    """Each fit at least as good as its 'off' value, judged (profile and bootstrap, each
    with its own seeded generator), in parallel processes like :func:`fit_many`: run one
    after the other they were the serial half of a 136 s session's run."""
    jobs = [(f, e, current, misfit_p, sd) for f, e, sd in zip(fits, effects, seeds, strict=True)]
    shared = _Shared.of(net, sessions)
    return shared.map(shared.score_job, _score_job, jobs, n_jobs)


def _round_job(args: tuple[Job, Fit, float, int, int]) -> Candidate:
    return _ADOPTED[0].round_job(args)


def candidates_of(
    net: Network,
    sessions: list[Session],
    jobs: list[Job],
    current: Fit,
    misfit_p: float,
    seeds: list[int],
    opts: Options,
) -> list[Candidate]:
    """One round's candidates: :func:`fit_many`, :func:`refine` and :func:`score_many`,
    each candidate's three steps run one after the other in one process, the candidates
    in parallel processes (longest first), so that no process waits at the end of a step
    for the others (the relaxing candidate's refit ran alone on one core of two). Every
    step starts from the warm starts the runners hold now, as each of those three steps
    does, so the candidates are theirs to the last bit; except where exactly one fit earns
    a refit: :func:`fit_many` runs a single job in this process, and :func:`score_many`
    then started from the warm starts it left (a difference at the solver's tolerance)."""
    if len(jobs) <= 1:  # one fit: run here, its refit and score from the fit's warm starts
        fits = refine(net, sessions, fit_many(net, sessions, jobs, opts.jobs), current, opts)
        effects = [str(j[2]) for j in jobs]
        return score_many(net, sessions, fits, effects, current, misfit_p, seeds, opts.jobs)
    order = sorted(range(len(jobs)), key=lambda i: _longest_first(jobs[i]))
    args = [(jobs[i], current, misfit_p, seeds[i], opts.baseline_nfev) for i in order]
    shared = _Shared.of(net, sessions)
    return _unsorted(shared.map(shared.round_job, _round_job, args, opts.jobs), order)


def analyse(net: Network, sessions: list[Session], opts: Options | None = None) -> Result:
    """Run the whole workflow on measured sessions (see the module docstring)."""
    opts = opts or Options()
    rng = np.random.default_rng(SEED)
    baseline = fit_variant(net, sessions, (), {}, None, opts.converge_nfev, tight=True)
    gap_p = noise_p(baseline.chi2, baseline.n_res, baseline.k)
    current = baseline
    selected: list[str] = []
    rounds: list[Round] = []
    ambiguous: list[str] = []
    picked = False
    todo = list(catalogue.names())
    while todo:
        misfit_p = noise_p(current.chi2, current.n_res, current.k)
        if rounds and misfit_p >= GAP_P:
            # nothing can qualify once the model fits within the noise: not fitted (round 1
            # always is, so every effect has a score)
            rounds.append(
                Round(
                    current, [], None, note=f'the model fits within the noise (p = {misfit_p:.2g})'
                )
            )
            break
        # (an effect the user picks is fitted: it is theirs to judge)
        screened = no_creep(sessions, current) if opts.creep_screen else None
        unfitted = {CREEP_EFFECT} - {opts.pick} if screened else set()
        jobs: list[Job] = [
            ((*selected, e), current.values, e, 0 if e in unfitted else opts.max_nfev) for e in todo
        ]
        seeds = [int(v) for v in rng.integers(0, 2**31, len(todo))]
        cands = candidates_of(net, sessions, jobs, current, misfit_p, seeds, opts)
        for c in cands:
            if c.effect in unfitted:
                c.fitted = False
                c.reasons.append(str(screened))
        cands.sort(key=lambda c: -c.evidence)
        apply_gates(cands)
        rnd = Round(current, cands, None)
        rounds.append(rnd)
        good = [c for c in cands if c.qualifies]
        close = rival_explanations(cands)
        if close:
            rnd.ambiguous = close
            ambiguous = rnd.ambiguous
            if opts.pick not in rnd.ambiguous:
                rnd.note = (
                    'ambiguous: ' + ', '.join(rnd.ambiguous) + ' each explain the misfit and '
                    f'pass every gate, but none leads the others by {LEAD:g}x'
                )
                break
            good = [c for c in cands if c.effect == opts.pick]
            picked = True
        if opts.pick is not None and not good and not rounds[:-1]:
            good = [c for c in cands if c.effect == opts.pick and not c.fit.failed]
            picked = bool(good)
        if not good:
            rnd.note = (
                'no candidate qualifies'
                if misfit_p < GAP_P
                else f'the model fits within the noise (p = {misfit_p:.2g})'
            )
            break
        best = good[0]
        blocks = blocks_of(sessions)
        rivals = rivals_of(best, cands, blocks)
        if picked:
            why = 'ambiguous' if rnd.ambiguous else 'no candidate qualifies'
            rnd.note = f'{why}; {opts.pick} picked by the user'
        elif rivals:
            rnd.ambiguous = [best.effect, *(c.effect for c in rivals)]
            ambiguous = rnd.ambiguous
            if opts.pick not in rnd.ambiguous:
                rnd.note = 'ambiguous: the best candidates are not separated by a clear margin'
                break
            best = next(c for c in cands if c.effect == opts.pick)
            rnd.note = f'ambiguous; {opts.pick} picked by the user'
            picked = True
        rnd.chosen = best.effect
        # later rounds try only what lowered BIC before (each round costs a fit per effect).
        # Not only what qualified: a second effect's held-out gain is masked while a larger
        # one is missing (hidden stiffening beside co-contraction: delta BIC -10057 but a
        # held-out gain of 0.5 SE in round 1 when fits were compared after 3 iterations)
        todo = [c.effect for c in cands if c.effect != best.effect and c.evidence > BIC_MARGIN]
        selected.append(best.effect)
        current = best.fit  # refined to the baseline's budget (see refine)
        if ambiguous or picked:
            break
    res = Result(baseline, current, rounds, selected, ambiguous, gap_p, picked=picked)
    res.outcome = outcome_of(res)
    if opts.sensitivity and res.outcome != 'fits':
        res.sensitivity = sensitivity(net, sessions, res, opts)
        if not picked:
            res = withdraw_fragile(res, [(res.sensitivity, WIDER)])
    return res


def outcome_of(res: Result) -> str:
    """named | ambiguous | fits | model_form_error, from what ``res`` selected."""
    if res.ambiguous:
        return 'ambiguous'
    if res.selected and not res.picked:
        return 'named'
    return 'fits' if res.gap_p >= GAP_P else 'model_form_error'


def withdraw_fragile(res: Result, checks: list[tuple[dict[str, Any], str]]) -> Result:
    """``res`` with the first named effect a recheck undoes (:func:`fragile_names`), and
    what was named after it, withdrawn (:func:`withdraw`)."""
    fragile = fragile_names(checks, res)
    first = next((e for e in res.selected if e in fragile), None)
    return res if first is None else withdraw(res, first, *fragile[first])


def sensitivity(
    net: Network, sessions: list[Session], res: Result, opts: Options
) -> dict[str, Any]:
    """Refit the baseline and the leading candidates with priors widened by WIDEN, judge
    them by the same evidence and share gates, and say whether the outcome would change."""
    out = recheck(net, sessions, res, opts, WIDEN, WIDER)
    w = '_widened'  # the report's names (a contract: fields are added, never renamed)
    return {
        'widen_factor': WIDEN,
        'baseline_bic_change': out['baseline_bic_change'],
        **{f'{k}{w}': out[k] for k in ('baseline_heldout_rmse', 'baseline_misfit_p')},
        'effects': {
            e: {(k if k == 'still_qualifies' else f'{k}{w}'): v for k, v in d.items()}
            for e, d in out['effects'].items()
        },
        'outcome_changes': out['outcome_changes'],
        'changes': out['changes'],
    }


WIDER = 'with wider priors'  # how the widened-prior recheck names itself
ANATOMY_DRAWS = 2  # draws of the anatomy's measurement error in its sensitivity check
ANATOMY_SEED = 20261217


def anatomy_sensitivity(
    net: Network, anat: Anatomy, sessions: list[Session], res: Result, opts: Options
) -> dict[str, Any]:
    """The baseline and the leading candidates refitted on the subject's network built
    from :data:`ANATOMY_DRAWS` draws of the anatomy's stated measurement error (``net``:
    the network before personalising), judged as :func:`sensitivity` judges: would the
    outcome change if the anatomy were off by its error?"""
    draws = [
        recheck(variant, sessions, res, opts, 1.0, anatomy_draw(k))
        for k, variant in enumerate(anatomy_variants(net, anat))
    ]
    changes = [c for d in draws for c in d['changes']]
    return {'draws': draws, 'outcome_changes': bool(changes), 'changes': changes}


def anatomy_variants(net: Network, anat: Anatomy) -> list[Network]:
    """The subject's networks of :func:`anatomy_sensitivity`'s draws (``net``: the network
    before personalising), the same on every call."""
    rng = np.random.default_rng(ANATOMY_SEED)
    return [personalise(net, perturbed(anat, rng)) for _ in range(ANATOMY_DRAWS)]


def alternatives(
    analysed: Network,
    configured: Network,
    anat: Anatomy | None,
    sessions: list[Session],
    res: Result,
    opts: Options,
) -> dict[str, tuple[Network, Fit]]:
    """For each recheck that withdrew a name (:attr:`Result.withdrawn`), the baseline it
    refitted, by what it varied: on the ``analysed`` network with the priors widened
    (:data:`WIDER`), or on an anatomy draw's network (:func:`anatomy_variants` of the
    ``configured`` one and the measured ``anat``). The next session is to separate the
    withdrawn effect from it."""
    out: dict[str, tuple[Network, Fit]] = {}
    start = res.baseline.values
    for _, what in res.withdrawn:
        if what == WIDER:
            f = fit_variant(analysed, sessions, (), start, None, opts.baseline_nfev, WIDEN)
            out[what] = (analysed, f)
        elif anat is not None:
            for k, variant in enumerate(anatomy_variants(configured, anat)):
                if anatomy_draw(k) == what:
                    f = fit_variant(variant, sessions, (), start, None, opts.baseline_nfev)
                    out[what] = (variant, f)
    return out


def anatomy_draw(k: int) -> str:
    """How the ``k``-th draw of :func:`anatomy_sensitivity` names itself."""
    return f'with the anatomy off by its error (draw {k + 1})'


def withdraw_anatomy_fragile(res: Result, check: dict[str, Any]) -> Result:
    """``res`` with a name that a draw of ``check`` (:func:`anatomy_sensitivity`) undoes
    withdrawn (:func:`withdraw_fragile`)."""
    draws = [(d, anatomy_draw(k)) for k, d in enumerate(check['draws'])]
    return withdraw_fragile(res, draws)


def fragile_names(
    checks: list[tuple[dict[str, Any], str]], res: Result
) -> dict[str, tuple[str, str]]:
    """The named effects that a recheck (:func:`recheck`'s 'effects', with what it varied)
    no longer qualifies: {effect: (why, what)}. Such a name rests on the priors or the
    anatomy being more exact than they are known. The rechecks were set on 55 sessions of
    other hands, their anatomy measured (suites 9300-10155, docs/gap.md): the two wrong
    first names there failed one (stiffening on a null, 9401: both anatomy draws;
    strap elasticity for series compliance, 10152: the widened priors)."""
    out: dict[str, tuple[str, str]] = {}
    for check, what in checks:
        for e, v in check.get('effects', {}).items():
            if e in res.selected and not v['still_qualifies'] and e not in out:
                why = f'not named {what}: it no longer clears the evidence and share gates'
                out[e] = (why, what)
    return out


def withdraw(res: Result, effect: str, why: str, what: str = '') -> Result:
    """``res`` with the named ``effect`` (and what was named after it) withdrawn by the
    recheck ``what``: the outcome then rests on what was named before it, or is
    ``model_form_error`` (or ``fits``, by the baseline's misfit, as :func:`analyse`
    decides)."""
    k = res.selected.index(effect)
    rounds = res.rounds[: k + 1]
    rnd = rounds[k]
    for c in rnd.candidates:
        if c.effect == effect:
            c.qualifies = False
            c.reasons.append(why)
    rnd.chosen = None
    rnd.note = f'{effect} withdrawn: {why}'
    keep = res.selected[:k]
    out = Result(res.baseline, rnd.base, rounds, keep, [], res.gap_p, res.sensitivity)
    out.withdrawn = [*res.withdrawn, (effect, what)]
    out.outcome = outcome_of(out)
    return out


def recheck(
    net: Network, sessions: list[Session], res: Result, opts: Options, widen: float, what: str
) -> dict[str, Any]:
    """The baseline and the leading candidates refitted on ``net`` (the analysed network or
    a variant of it) with the priors' ranges stretched by ``widen``, judged by the same
    evidence and share gates; ``what`` names the variant in the changes it reports.

    An anatomy draw is judged by the share too, though the draw misfits by its own error:
    judged by the evidence alone, a null of another hand (19902) got stiffening named
    after two proposed sessions (share 0.63; 0.35 on the second draw), where the share
    had withdrawn six right first names and no wrong one on the suites 12100-17955.

    A prior an effect replaces (:data:`fit.REPLACES`: the strap's stiffness, for strap
    elasticity) keeps its range in that effect's widened baseline: widened, it would be
    the effect itself (the strap stiffness beyond the prior's range), and the recheck
    would only ask whether the effect lies within twice the range."""
    names = list(dict.fromkeys([*res.selected, *res.ambiguous]))
    base_w = fit_variant(net, sessions, (), res.baseline.values, None, opts.baseline_nfev, widen)
    misfit_w = noise_p(base_w.chi2, base_w.n_res, base_w.k)
    out: dict[str, Any] = {
        'baseline_bic_change': base_w.bic - res.baseline.bic,
        'baseline_heldout_rmse': base_w.cv_rmse,
        'baseline_misfit_p': misfit_w,
        'effects': {},
    }
    changes: list[str] = []
    if res.outcome == 'model_form_error' and misfit_w >= GAP_P:
        changes.append(f'{what} the baseline fits within the noise')
    prefix: tuple[str, ...] = ()
    for e in names:
        effects = (*prefix, e) if e in res.selected else (*res.selected, e)
        first = next(
            (c for r in res.rounds for c in r.candidates if c.fit.effects == effects), None
        )
        src = first.fit if first else res.final
        f = fit_variant(net, sessions, effects, src.values, None, opts.max_nfev, widen)
        ref = next(
            (r.base for r in res.rounds if any(c.fit.effects == effects for c in r.candidates)),
            res.baseline,
        )
        kept = REPLACES.get(e, ()) if widen != 1.0 else ()
        if ref is not res.baseline:
            ref_w = ref
        elif kept:
            vals = res.baseline.values
            ref_w = fit_variant(net, sessions, (), vals, None, opts.baseline_nfev, widen, kept=kept)
        else:
            ref_w = base_w
        dbic = f.bic - ref_w.bic
        ev = disc.tempered_evidence(ref_w, f)
        share = disc.share_of_misfit(ref_w, f)
        part = (first.share_disc, first.heldout_evidence_disc) if first else (0.0, 0.0)
        still = bool(ev > BIC_MARGIN and (not fit_misfits(f) or share_ok(share, *part)))
        out['effects'][e] = {
            'delta_bic': dbic,
            'tempered_evidence': ev,
            'share_of_misfit': share,
            'still_qualifies': still,
        }
        if e in res.selected and not still:
            changes.append(f'{what} {e} no longer clears the evidence and share gates')
        if e in res.selected:
            prefix = effects
    out['outcome_changes'] = bool(changes)
    out['changes'] = changes
    return out
