"""After a model-form error the report proposes the next session: the experiment that best
separates the leading candidates from each other and from the baseline + discrepancy
(SYNTHETIC: another hand, ``synth --subject``, its anatomy measured). Written as
``next_experiment.yaml`` (``synth --protocol``) with what each explanation predicts; the
two sessions analysed together decide."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.gap import catalogue
from phrii_sim_node.gap import discrepancy as disc
from phrii_sim_node.gap import experiment as ex
from phrii_sim_node.gap.fit import Fit, build_model, prior_params
from phrii_sim_node.gap.synth import protocol_named
from phrii_sim_node.gap.workflow import Result, fit_variant
from phrii_sim_node.io.config import default_model_config, load_network
from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

from .conftest import contract_errors, named, run, synth


def test_separation_beyond_profiles_calibration_and_discrepancy() -> None:
    net = load_network(default_model_config())
    prot = ex.menu()[2][1]
    s = ex.design_points(net, prot, np.array([0.002, 0.0002, 0.0002]), 100.0)
    fa = s.runner.run(compile_model(net))
    # a calibration offset is free
    shifted = fa + np.array([0.01, 0.001, -0.001])
    assert ex.separation_beyond(fa, shifted, s) == pytest.approx(0.0, abs=1e-6)
    # a shape of the discrepancy term costs only its prior (coefficient 1: about 1 unit),
    # the same difference without the term's profile costs far more
    coef = np.zeros(3 * len(disc.TERMS))
    coef[0] = 1.0  # rotation ~ moment, at one prior sd
    fb = ex.with_term(fa, coef, s)
    plain = ex.separation(fa, fb, s)
    beyond = ex.separation_beyond(fa, fb, s)
    assert plain > 50.0 and beyond < 1.0
    # a change the term cannot follow (a step of one segment only) stays
    fc = fa.copy()
    fc[: s.points.n // 4, 0] += 0.003
    assert ex.separation_beyond(fa, fc, s) > 0.5 * ex.separation(fa, fc, s)


def test_separation_with_the_explanation_refitted() -> None:
    """A difference that one of b's priors can follow costs nothing once b is re-fitted,
    its full price when the sessions so far hold that prior, and its full price when the
    prior sits at the bound it would have to cross."""
    net = load_network(default_model_config())
    s = ex.design_points(net, ex.menu()[2][1], np.array([2e-4, 2e-5, 2e-5]), 100.0)
    params = prior_params(net)
    nominal = {p.name: p.nominal for p in params}
    x = np.array([p.to_x(p.nominal) for p in params])
    b = Fit((), params, nominal, 0.0, 0, 0, np.zeros(0), np.zeros((0, 0)), x)
    fb = s.runner.run(build_model(net, params, nominal, ()))
    # the truth: the palmar pad 3% softer than b's nominal (a prior b may re-fit)
    fa = s.runner.run(build_model(net, params, {**nominal, 'palmar_modulus': 0.97}, ()))
    jac = ex.param_jacobian(net, b, s, fb)
    p = len(params)
    unbounded = np.full(p, np.inf)
    free = ex.Refit(jac, np.zeros((p, p)), -unbounded, unbounded)
    held = ex.Refit(jac, 1e6 * np.eye(p), -unbounded, unbounded)
    # the palmar modulus at its lower bound: it may only grow
    lower = np.where([q.name == 'palmar_modulus' for q in params], -1e-12, -np.inf)
    at_bound = ex.Refit(jac, np.zeros((p, p)), lower, unbounded)
    plain = ex.separation_beyond(fa, fb, s)
    assert plain > 20.0
    assert ex.separation_beyond(fa, fb, s, free) < 0.02 * plain
    assert ex.separation_beyond(fa, fb, s, held) == pytest.approx(plain, rel=1e-3)
    assert ex.separation_beyond(fa, fb, s, at_bound) > 0.5 * plain
    # three repeats of the session: three times the chi-square, but for the discrepancy's
    # prior, which weighs less beside three times the points
    assert 0.99 * 3 * plain < ex.separation_beyond(fa, fb, s, times=3) <= 3 * plain


def test_nothing_leads_proposes_the_session_that_would_show_the_catalogue() -> None:
    """With no candidate to separate, the proposal is the menu session that would show
    the most catalogue effects at an ordinary magnitude beyond the re-fitted priors."""
    net = load_network(default_model_config())
    bag = Path(__file__).resolve().parents[2] / 'bags' / 'gap' / 'stiffening_session'
    sessions = cli.load_sessions(net, [str(bag)])
    base = fit_variant(net, sessions, (), {}, None, 12)
    res = Result(base, base, [], [], [], 0.0, outcome='model_form_error')
    prop = ex.next_session(net, sessions, res)
    ne = prop.summary
    assert prop.protocol is not None and ne['mode'] == 'explore'
    seps = ne['effect_separation_chi2']
    assert sorted(seps) == sorted(catalogue.names())
    shown = [e for e, v in seps.items() if v >= ex.TARGET_CHI2]
    assert shown and all(e in ne['description'] for e in shown)
    # the most effects shown of every alternative; of those that show as many, the shortest
    alts = ne['alternatives']
    assert len(shown) == max(a['effects_shown'] for a in alts)
    ties = [a['duration_s'] for a in alts if a['effects_shown'] == len(shown)]
    assert ne['duration_s'] == pytest.approx(min(ties)) and ne['duration_s'] <= ex.MAX_SESSION_S
    # what each effect, and the current model, predict in its telling step
    names = [t['name'] for t in ne['explanation_tests']]
    assert names == [*catalogue.names(), ex.NULL]
    assert ne['predictions'] and ex.NULL in ne['predictions'][0]['predicted_change']


def test_with_no_power_the_exploring_session_is_the_most_telling_one() -> None:
    """At a noise where no effect is shown by the target, the exploring session is the
    menu protocol, repeated the most, whose effects differ most from the current model."""
    net = load_network(default_model_config())
    bag = Path(__file__).resolve().parents[2] / 'bags' / 'gap' / 'stiffening_session'
    (s,) = cli.load_sessions(net, [str(bag)])
    base = fit_variant(net, [s], (), {}, None, 12)
    res = Result(base, base, [], [], [], 0.0, outcome='model_form_error')
    loud = [replace(s, points=replace(s.points, noise_raw=200.0 * s.points.noise_raw))]
    ne = ex.explore(net, loud, res).summary
    alts = ne['alternatives']
    assert all(a['effects_shown'] == 0 for a in alts)
    totals = [
        sum(min(v, ex.TARGET_CHI2) for v in a['effect_separation_chi2'].values()) for a in alts
    ]
    assert totals == sorted(totals, reverse=True)  # the most telling first
    if max(max(a['effect_separation_chi2'].values()) for a in alts) >= ex.BIC_MARGIN:
        assert ne['repeats'] == int(ex.MAX_SESSION_S // (ne['duration_s'] / ne['repeats']))


def test_repeated_protocol() -> None:
    one = protocol_named('single')
    three = ex.repeated(one, 3)
    assert three.duration == pytest.approx(3 * one.duration)
    assert three.segments[: len(one.segments)] == one.segments


def test_model_form_error_proposes_the_session_that_names_the_strap(tmp_path: Path) -> None:
    anat = tmp_path / 'ANATOMY.yaml'
    extra = ['--subject', '9155', '--anatomy', str(anat)]
    bag, hidden = synth(tmp_path, ['strap_elasticity'], 9155, extra)
    first = run([bag], tmp_path / 'first', ('--no-sensitivity', '--anatomy', str(anat)))
    assert first['outcome'] == 'model_form_error' and named(first) == []
    assert contract_errors(Path(first['_out']) / 'report.json') == ''
    ne = first['next_experiment']
    assert ne['explanations'][-1] == ex.NULL and len(ne['explanations']) >= 2
    assert ne['separation_chi2'] >= ex.BIC_MARGIN and ne['duration_s'] <= ex.MAX_SESSION_S
    assert f'--anatomy {anat}' in ne['then'] and 'NEW_SESSION' in ne['then']
    # what each explanation predicts, per step, and what would confirm or reject it
    tests = {t['name']: t for t in ne['explanation_tests']}
    assert set(tests) == set(ne['explanations'])
    for t in tests.values():
        assert t['telling_segment'] is not None and t['confirmed_if'] and t['rejected_if']
    md = (Path(first['_out']) / 'report.md').read_text()
    assert '## The next session' in md and 'Then analyse the sessions together' in md
    proposed = Path(first['_out']) / 'next_experiment.yaml'
    doc = load_yaml(proposed.read_text())
    assert doc['description'] == ne['description'] and doc['explanation_tests']
    # the proposed session, run on the same hand (synth --like), decides with the first
    like = tmp_path / 'LIKE.yaml'
    like.write_text(dump_yaml(hidden))
    bag2, truth2 = tmp_path / 'next', tmp_path / 'TRUTH2.yaml'
    args = ['synth', '--like', str(like), '--seed', '19155', '--protocol', str(proposed)]
    assert (
        cli.main([*args, '--out', str(bag2), '--truth', str(truth2), '--torque-rate', '200']) == 0
    )
    like.unlink()
    truth2.unlink()
    both = run([bag, bag2], tmp_path / 'both', ('--no-sensitivity', '--anatomy', str(anat)))
    assert named(both) == ['strap_elasticity']
    fitted = both['selected'][0]['params']['stiffness_n_per_m']
    true = hidden['effects']['strap_elasticity']['stiffness_n_per_m']
    assert fitted == pytest.approx(true, rel=0.3)
    assert contract_errors(Path(both['_out']) / 'report.json') == ''


def test_nothing_to_separate_names_the_measurements_not_given_yet() -> None:
    none = ex.unexplained(())
    assert '--anatomy' in none and "'layers'" in none and '--map' in none
    some = ex.unexplained(('anatomy', 'map'))
    assert '--anatomy' not in some and '--map' not in some and "'layers'" in some
    every = ex.unexplained(('anatomy', 'layers', 'map'))
    assert ': give' not in every and 'an effect the catalogue does not hold' in every
