"""Issue 13: truths the analysis model did not make. The Winkler truth (plates on a
many-spring foundation, belt straps; no core element code) follows the project's sign
conventions and each of its effects acts in its physical direction; other subjects vary
beyond the priors; a candidate at its 'off' value scores like the baseline; and
``phrii-gap run`` on mismatched sessions (SYNTHETIC, written in tmp_path) names no effect
when none is hidden and names a hidden one right. The whole suite (10 nulls, 12 hidden
effects): ``bench/gap_suite.py``, its table in docs/gap.md."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.solvers import solve_steady
from phrii_sim_node.gap import catalogue
from phrii_sim_node.gap.runner import outputs_of
from phrii_sim_node.gap.truth.subject import RANGES, draw_subject, subject_doc, subject_network
from phrii_sim_node.gap.truth.winkler import WinklerTruth
from phrii_sim_node.io.config import default_model_config, load_network
from phrii_sim_node.io.yamlio import load_yaml

from .conftest import named, synth_and_run

DOC = load_yaml(default_model_config().read_text())
LOADS = (0.0, 0.1, 0.25, 0.5, 0.0, -0.25, -0.5, 0.0)


def winkler(effects: dict[str, dict[str, float]], pre: float = 5.0) -> np.ndarray:
    w = WinklerTruth(DOC, effects, {})
    t = 0.5 * np.arange(len(LOADS))
    return w.run(t, np.array(LOADS), np.full(len(LOADS), pre))


def test_winkler_equilibrium_and_conventions() -> None:
    """Residual zero at the solution; extension (+) rotates the metacarpal plate the way
    the core does; higher pretension stiffens; the response is of the core's size."""
    w = WinklerTruth(DOC, {}, {})
    w.step(0.0, 5.0, None)
    y = w.step(0.3, 5.0, None)
    assert np.max(np.abs(w.residual(w.x, 0.3, 5.0, None))) < 1e-7
    model = compile_model(load_network(default_model_config()))
    u = model.default_inputs()
    names = list(model.input_names)
    u[names.index('mcp_torque')] = 0.3
    for n in names:
        if n.startswith('pretension'):
            u[names.index(n)] = 5.0
    core = outputs_of(model, [solve_steady(model, u)])[0]
    assert np.sign(y[0]) == np.sign(core[0]) and 0.3 < y[0] / core[0] < 3.0
    soft, stiff = winkler({}, 2.0), winkler({}, 8.0)
    assert abs(stiff[3, 0]) < abs(soft[3, 0])
    assert np.allclose(soft[[0, 4, 7]], soft[0], atol=1e-9)  # elastic: no hysteresis


@pytest.mark.parametrize(
    ('effect', 'params', 'sign'),
    [
        ('tissue_strain_stiffening', {'onset_strain': 0.15, 'ratio': 4.0}, -1),
        ('series_compliance', {'stiffness_n_per_m': 8000.0}, 1),
        ('strap_elasticity', {'stiffness_n_per_m': 6000.0}, 1),
        ('co_contraction_thickening', {'gain_m_per_nm': 0.003}, -1),
    ],
)
def test_winkler_effects_act_their_way(effect: str, params: dict[str, float], sign: int) -> None:
    """Stiffening and co-contraction (straps tighten) lower the rotation at 0.5 N m;
    a series spring and an elastic strap raise it."""
    base, eff = winkler({}), winkler({effect: params})
    change = abs(eff[3, 0]) - abs(base[3, 0])
    assert sign * change > 0.02 * abs(base[3, 0]), (base[3, 0], eff[3, 0])


def test_winkler_history_effects() -> None:
    """Slip leaves an offset after the moment is removed; relaxation creeps in a hold."""
    slip = winkler({'interface_slip': {'mu': 0.2}})
    assert abs(slip[4, 1] - slip[0, 1]) > 1e-5  # translation offset after 0.5 N m [m]
    w = WinklerTruth(DOC, {'viscoelastic_relaxation': {'stiffness_ratio': 1.5, 'tau_s': 0.4}}, {})
    t = np.r_[0.0, 0.01 + 0.02 * np.arange(100)]
    tq = np.r_[0.0, np.full(100, 0.3)]
    y = w.run(t, tq, np.full(len(t), 5.0))
    assert abs(y[-1, 0]) > abs(y[1, 0]) * 1.02  # creeps towards the relaxed response


def test_subject_varies_beyond_priors() -> None:
    """Thicknesses, geometry and curves move (none of them is a prior); the draw repeats
    with its seed; the network parses."""
    a = draw_subject(np.random.default_rng(5))
    assert a == draw_subject(np.random.default_rng(5))
    for k, (lo, hi) in RANGES.items():
        assert lo <= a[k] <= hi
    doc = subject_doc(DOC, a)
    site = doc['sites']['mc_far']['normal_layers'][1]
    assert site['thickness_m'] == pytest.approx(0.0025 * a['subcutaneous_thickness'])
    assert DOC['sites']['mc_far']['normal_layers'][1]['thickness_m'] == 0.0025  # unchanged
    net = subject_network(DOC, a)
    assert {p.path for p in net.priors} == {
        p.path for p in load_network(default_model_config()).priors
    }


def test_candidate_at_off_scores_like_the_baseline(tmp_path: Path) -> None:
    """The baseline is fitted to convergence; a candidate at its 'off' value is the same
    model and scores the same chi-square (its BIC differs by its parameters' price)."""
    from phrii_sim_node.cli.gap import load_sessions
    from phrii_sim_node.gap.fit import Objective, finish
    from phrii_sim_node.gap.workflow import fit_variant, off_values, params_for

    from .conftest import synth

    bag, _ = synth(tmp_path, ['none'], 3, ['--subject', '3'], 'tiny')
    net = load_network(default_model_config())
    sessions = load_sessions(net, [str(bag)])
    base = fit_variant(net, sessions, (), {}, None, 40, tight=True)
    again = fit_variant(net, sessions, (), base.values, None, 40, tight=True)
    assert again.chi2 > base.chi2 * (1 - 1e-3)  # converged: a second fit gains nothing
    for effect in ('co_contraction_thickening', 'tissue_strain_stiffening', 'strap_elasticity'):
        params = params_for(net, (effect,))
        start = off_values(effect, base.values, base.params, params, 2.0e4)
        assert start is not None
        x = np.array([p.to_x(start[p.name]) for p in params])
        off = finish(Objective(net, sessions, params, (effect,)), x)
        assert off.chi2 == pytest.approx(base.chi2, rel=1e-6), effect
    assert catalogue.MAGNITUDE['co_contraction_thickening'].off == 0.0


# mismatched sessions through the whole workflow (the suite's other sessions: bench).
# Series compliance on subject 552 was missed before (its profile was called open from a
# linear prediction below the optimum, and strap elasticity, which only absorbs misfit,
# set the lead); slip on another subject was named before and is kept for PHRII_GAP_SLOW
CASES = [
    ('core', 'none', 101, []),
    ('winkler', 'none', 203, []),
    ('core', 'series_compliance', 552, []),
    pytest.param(
        'core',
        'interface_slip',
        153,
        ['--param', 'interface_slip.mu=0.25'],
        marks=pytest.mark.gap_slow,
        id='core-interface_slip',
    ),
]


@pytest.mark.parametrize(
    ('engine', 'effect', 'seed', 'given'),
    CASES,
    ids=[f'{c[0]}-{c[1]}' if isinstance(c, tuple) else None for c in CASES],
)
def test_mismatched_session_outcome(
    tmp_path: Path, engine: str, effect: str, seed: int, given: list[str]
) -> None:
    extra = ['--engine', engine, '--subject', str(seed), *given]
    rep: dict[str, Any] = synth_and_run(tmp_path, [effect], seed, extra, 'short')
    assert rep['outcome'] in ('named', 'ambiguous', 'fits', 'model_form_error')
    if effect == 'none':
        assert named(rep) == [] and rep['ambiguous'] == []
        assert not (tmp_path / 'out' / 'augmented_model.yaml').exists()
        if rep['outcome'] == 'model_form_error':
            mf = rep['model_form_error']
            assert mf['where'] and mf['heldout_rmse'] > 1.0
        # nothing creeps: relaxation is scored at 'off', the baseline's own chi-square
        relax = next(c for c in rep['candidates'] if c['effect'] == 'viscoelastic_relaxation')
        assert max(rep['memory']['creep_z']) < 2.0 and not relax['fitted']
        assert relax['not_named_because'][0].startswith('not fitted: the holds show no creep')
        st = relax['chi2_statistics']
        assert st['chi2'] == pytest.approx(st['base_chi2'], rel=1e-6)
        assert 'not fitted: no creep in the holds' in (tmp_path / 'out' / 'report.md').read_text()
    else:
        # on another subject the hidden effect is named; the baseline misfits, so the share
        # and lead gates applied, and its profile closes on both sides
        assert named(rep) == [effect], [
            (c['effect'], c['not_named_because']) for c in rep['candidates']
        ]
        first = {c['effect']: c for c in rep['candidates'] if c['round'] == 1}
        assert first[effect]['discrepancy_scale'] > 0.0
        rises = first[effect]['profile_rises']
        assert rises and all(max(v) >= 3.84 for k, v in rises.items() if ':' not in k)
        truth = rep['_hidden']['effects'][effect]
        # slip's friction coefficient within 25%; a series compliance seen through the
        # shipped network (other thicknesses and curves) within 50% (it came out soft)
        rel = 0.25 if effect == 'interface_slip' else 0.5
        for p, v in rep['selected'][0]['params'].items():
            assert v == pytest.approx(truth[p], rel=rel), p


def _cand(
    effect: str,
    evidence: float,
    share: float,
    scale: float,
    heldout: float = 50.0,
    share_disc: float = 0.0,
) -> Any:
    """A scored candidate that passes every gate but the ones under test."""
    from phrii_sim_node.gap.fit import Fit
    from phrii_sim_node.gap.workflow import Candidate

    fit = Fit((effect,), [], {}, 0.0, 100, 1, np.zeros(3), np.zeros((3, 0)), np.zeros(0))
    c = Candidate(effect, fit, -evidence, 3.0, False, evidence=evidence, share=share)
    c.discrepancy_scale, c.heldout_evidence_disc, c.inclusion, c.misfit_p = scale, heldout, 1.0, 0.0
    c.share_disc = share_disc
    return c


def test_rule_under_model_form_error() -> None:
    """Under model-form error (discrepancy on) a candidate is named only when it explains
    most of the misfit and leads the runner-up; at the noise (discrepancy off) those two
    gates do not apply. Swapping the ratios must flip the verdicts."""
    from phrii_sim_node.gap.workflow import LEAD, SHARE, apply_gates

    lead = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 0.9 * 1000.0 / LEAD, 0.5, 1.0)]
    apply_gates(lead)
    assert lead[0].qualifies and not lead[1].qualifies
    close = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 1.1 * 1000.0 / LEAD, 0.5, 1.0)]
    apply_gates(close)
    assert not close[0].qualifies and 'x the next' in close[0].reasons[0]
    small = [_cand('a', 1000.0, SHARE - 0.05, 1.0)]
    apply_gates(small)
    assert not small[0].qualifies and 'of the misfit' in small[0].reasons[0]
    at_noise = [_cand('a', 1000.0, SHARE - 0.05, 0.0), _cand('b', 900.0, 0.5, 0.0)]
    apply_gates(at_noise)
    assert at_noise[0].qualifies and at_noise[1].qualifies  # the ambiguity rule decides


def test_a_candidate_that_still_misfits_meets_the_share_gate() -> None:
    """Too close to the noise for a discrepancy (scale 0), but its own chi-square still
    unlikely under the noise (p < GAP_P): the share and lead gates apply (seed 902 on
    another hand, anatomy given: stiffening 307 -> 221 on 157 dof, share 0.58). At a
    chi-square the noise explains they do not."""
    from phrii_sim_node.gap.workflow import GAP_P, SHARE, apply_gates, still_misfits
    from scipy import stats

    dof = 157.0
    for chi2, expect in ((221.0, False), (170.0, True)):
        c = _cand('a', 50.0, 0.58, 0.0)
        c.stats = {'chi2': chi2, 'n_res': 168.0, 'k': 11.0}
        assert still_misfits(c) == (stats.chi2.sf(chi2, dof) < GAP_P)
        apply_gates([c])
        assert c.qualifies == expect, c.reasons
        if not expect:
            assert 'of the misfit' in c.reasons[0] and SHARE > 0.58


def test_the_rechecks_judge_a_refit_by_the_same_misfit_test() -> None:
    """The sensitivity rechecks judge a refitted candidate (no scores yet) by the test the
    rule applies to a scored one: at seed 902's chi-square of 221 on 157 dof (rmse below
    the discrepancy's 1.22, p < GAP_P) both say it still misfits, at 170 and 210 neither does."""
    from phrii_sim_node.gap import discrepancy as disc
    from phrii_sim_node.gap.fit import Fit
    from phrii_sim_node.gap.workflow import fit_misfits, misfits

    for chi2, expect in ((221.0, True), (210.0, False), (170.0, False), (400.0, True)):
        f = Fit(('a',), [], {}, chi2, 168, 11, np.zeros(3), np.zeros((3, 0)), np.zeros(0))
        c = _cand('a', 50.0, 0.58, disc.scale_of(disc.dispersion(chi2, 168, 11)))
        c.stats = {'chi2': chi2, 'n_res': 168.0, 'k': 11.0}
        assert fit_misfits(f) == misfits(c) == expect, chi2


def test_two_explanations_short_only_of_the_lead_are_rivals() -> None:
    """Two candidates that each explain the misfit and pass every gate but the lead are
    rival explanations (ambiguous), not a model-form error; one alone, or a runner-up that
    also fails another gate, is not."""
    from phrii_sim_node.gap.workflow import LEAD, apply_gates, rival_explanations

    both = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 1.1 * 1000.0 / LEAD, 0.85, 1.0)]
    apply_gates(both)
    assert rival_explanations(both) == ['a', 'b']
    weak = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 1.1 * 1000.0 / LEAD, 0.5, 1.0)]
    apply_gates(weak)
    assert not weak[0].qualifies and rival_explanations(weak) == []
    clear = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 0.9 * 1000.0 / LEAD, 0.85, 1.0)]
    apply_gates(clear)
    assert clear[0].qualifies and rival_explanations(clear) == []


def test_a_complete_runner_up_makes_the_best_a_guess() -> None:
    """A runner-up that passes every gate but the lead is a rival of the qualifying best
    (ambiguous, not named: on hand 1142 strap elasticity was named for a hidden series
    compliance that passed all else); one that also fails the share gate is not."""
    from phrii_sim_node.gap.workflow import LEAD, apply_gates, rivals_of

    blocks = np.zeros(3, dtype=np.int64)
    both = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 0.95 * 1000.0 / LEAD, 0.85, 1.0)]
    apply_gates(both)
    assert both[0].qualifies and both[1].only_short_of_lead
    assert rivals_of(both[0], both, blocks) == [both[1]]
    weak = [_cand('a', 1000.0, 0.9, 1.0), _cand('b', 0.95 * 1000.0 / LEAD, 0.5, 1.0)]
    apply_gates(weak)
    assert weak[0].qualifies and not weak[1].only_short_of_lead
    assert rivals_of(weak[0], weak, blocks) == []
    # beside a best that fits within the noise, a runner-up that still misfits is none
    # (own synth, strap elasticity hidden, seed 3: strap 4485 at the noise, slip 242)
    noise = [_cand('strap', 4485.0, 1.0, 0.0), _cand('slip', 242.0, 0.85, 1.0)]
    apply_gates(noise)
    assert noise[0].qualifies and noise[1].only_short_of_lead
    assert rivals_of(noise[0], noise, blocks) == []
    # a best that needs no discrepancy though its chi-square is still unlikely under the
    # noise (another hand, 4704: strap 224 on 157 dof, p 3e-4; series 6567 on 156)
    near = [_cand('strap', 44608.0, 1.0, 0.0), _cand('series', 1359.0, 0.85, 1.0)]
    near[0].stats = {'chi2': 224.0, 'n_res': 168.0, 'k': 11.0}
    near[1].stats = {'chi2': 6567.0, 'n_res': 168.0, 'k': 12.0}
    apply_gates(near)
    assert near[0].qualifies and near[1].only_short_of_lead
    assert rivals_of(near[0], near, blocks) == []


def test_two_complete_explanations_at_the_noise_are_rivals() -> None:
    """Two candidates that each bring the model to the noise and pass every gate are rivals
    within the lead's factor (a null of another hand, 7100: slip 219 named, co-contraction
    191 qualifying too); beyond it the best is named."""
    from phrii_sim_node.gap.workflow import LEAD, apply_gates, rivals_of

    blocks = np.zeros(3, dtype=np.int64)
    close = [_cand('slip', 219.0, 0.99, 0.0, 684.0), _cand('cc', 191.0, 0.94, 0.0, 524.0)]
    apply_gates(close)
    assert close[0].qualifies and close[1].qualifies
    assert rivals_of(close[0], close, blocks) == [close[1]]
    clear = [_cand('slip', 219.0, 0.99, 0.0), _cand('cc', 0.95 * 219.0 / LEAD, 0.94, 0.0)]
    apply_gates(clear)
    assert clear[1].qualifies and rivals_of(clear[0], clear, blocks) == []


def test_an_effect_no_stronger_than_another_hands_mismatch_is_not_named() -> None:
    """catalogue.MISMATCH_MIMICS: on nulls of other hands series compliance was named at
    35-42 kN/m and slip at mu 0.83; such a fit only absorbs misfit. Right names (series
    26 kN/m, slip 0.42, co-contraction 0.0017 m/N m) pass; relaxation has no such level."""
    from phrii_sim_node.gap.catalogue import MISMATCH_MIMICS, mimicked
    from phrii_sim_node.gap.workflow import apply_gates

    assert mimicked('series_compliance', {'stiffness_n_per_m': 42020.0})
    assert mimicked('interface_slip', {'mu': 0.83})
    assert mimicked('co_contraction_thickening', {'gain_m_per_nm': 6e-4})
    for effect, values in (
        ('series_compliance', {'stiffness_n_per_m': 26119.0}),
        ('interface_slip', {'mu': 0.419}),
        ('strap_elasticity', {'stiffness_n_per_m': 9978.0}),
        ('co_contraction_thickening', {'gain_m_per_nm': 0.0017}),
        ('viscoelastic_relaxation', {'stiffness_ratio': 0.01, 'tau_s': 0.5}),
        ('tissue_strain_stiffening', {'onset_strain': 0.2, 'ratio': 1.1}),
    ):
        assert mimicked(effect, values) == '', effect
    # the levels lie between what the suites named right and what nulls reached
    assert 2.7e4 < MISMATCH_MIMICS['series_compliance'] < 3.5e4
    assert 0.42 < MISMATCH_MIMICS['interface_slip'] < 0.7
    c = _cand('series', 294.0, 0.79, 0.38, 245.0, 0.78)
    apply_gates([c])
    assert c.qualifies
    c = _cand('series', 294.0, 0.79, 0.38, 245.0, 0.78)
    c.mimicked = mimicked('series_compliance', {'stiffness_n_per_m': 42020.0})
    apply_gates([c])
    assert not c.qualifies and c.reasons == [
        "as weak as another hand's mismatch mimics (stiffness_n_per_m 4.2e+04, no stronger "
        'than 3.38e+04)'
    ]


def test_partial_share_and_rivals() -> None:
    """A partial explanation is named when it removes most of what model + discrepancy
    leave and predicts held-out blocks beyond it strongly (relaxation on subject 554:
    0.72, 0.77, 187), not when it only absorbs in-sample misfit (strap on null 301: 0.74,
    0.19, 11). A runner-up that does not beat model + discrepancy held out sets no lead
    (series compliance on 552: 1983 against strap's 856, held out -49)."""
    from phrii_sim_node.gap.workflow import HELDOUT_PART, SHARE_DISC, SHARE_PART, apply_gates

    part = [_cand('a', 374.0, 0.72, 1.0, 187.0, 0.77)]
    apply_gates(part)
    assert part[0].qualifies, part[0].reasons
    absorbs = [_cand('a', 442.0, 0.74, 1.0, 11.3, 0.19)]
    apply_gates(absorbs)
    assert not absorbs[0].qualifies and 'of the misfit' in absorbs[0].reasons[0]
    for sh, sd, ho in ((SHARE_PART - 0.01, 0.9, 500.0), (0.7, SHARE_DISC - 0.01, 500.0)):
        c = [_cand('a', 1000.0, sh, 1.0, ho, sd)]
        apply_gates(c)
        assert not c[0].qualifies, (sh, sd, ho)
    c = [_cand('a', 1000.0, 0.7, 1.0, HELDOUT_PART - 1.0, 0.9)]
    apply_gates(c)
    assert not c[0].qualifies


def test_held_out_evidence_over_the_discrepancy_needs_a_margin() -> None:
    """Held out, a candidate must beat model + discrepancy by the same very strong margin
    as in-sample: strap elasticity on seed 952 (series compliance hidden: 1121, held out
    -24) passed every other gate at 1307 and held out 4."""
    from phrii_sim_node.gap.workflow import BIC_MARGIN, apply_gates

    strap = [_cand('strap', 1307.0, 0.89, 1.0, 4.3), _cand('series', 1121.0, 0.88, 1.0, -24.3)]
    apply_gates(strap)
    assert not strap[0].qualifies
    assert strap[0].reasons == [f'held-out evidence over model + discrepancy 4.3 <= {BIC_MARGIN:g}']
    clear = [_cand('strap', 1307.0, 0.89, 1.0, BIC_MARGIN + 1.0)]
    apply_gates(clear)
    assert clear[0].qualifies
    rivals = [_cand('a', 1983.0, 0.93, 1.0, 127.0), _cand('b', 856.0, 0.84, 1.0, -48.8)]
    apply_gates(rivals)
    assert rivals[0].qualifies, rivals[0].reasons
    rivals = [_cand('a', 1983.0, 0.93, 1.0, 127.0), _cand('b', 856.0, 0.84, 1.0, 1.0)]
    apply_gates(rivals)
    assert not rivals[0].qualifies and 'x the next' in rivals[0].reasons[0]


def test_an_experiment_near_the_turn_over_is_not_proposed() -> None:
    """Beyond half the turn-over angle under any rival an experiment is not proposed: on
    hand 3552 after one deciding session, 'vary moment at 2 N' reached 26.5 deg under
    strap elasticity and 16.6 under series compliance, and turned the true plate over
    (-88 deg). The report says why."""
    import math

    from phrii_sim_node.gap.experiment import SAFE_TURN_RAD, unsafe_under
    from phrii_sim_node.gap.report import not_proposed_line
    from phrii_sim_node.gap.runner import TURN_LIMIT_RAD

    def peak(deg: float) -> np.ndarray:
        out = np.zeros((5, 3))
        out[2, 0] = -math.radians(deg)
        return out

    names = ['series_compliance', 'strap_elasticity']
    assert SAFE_TURN_RAD == TURN_LIMIT_RAD / 2.0
    assert unsafe_under(names, [peak(16.6), peak(22.0)]) is None
    why = unsafe_under(names, [peak(16.6), peak(26.5)])
    assert why is not None
    assert why['turns_over_under'] == '' and why['beyond_safe_rotation_under'] == names[1]
    assert why['peak_rotation_deg'][names[1]] == pytest.approx(26.5)
    line = not_proposed_line({'description': 'vary moment at 2 N', **why}, 22.5)
    assert 'rotate 26.5 deg under strap_elasticity' in line and 'within 22.5 deg' in line
    over = unsafe_under(names, [peak(16.6), peak(91.0)])
    assert over is not None and over['turns_over_under'] == names[1]
    assert over['beyond_safe_rotation_under'] == ''
    assert 'turn over under strap_elasticity' in not_proposed_line(
        {'description': 'x', **over}, None
    )
