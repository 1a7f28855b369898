"""Gap workflow: a name is rechecked before it is made. On a null of another hand
(SYNTHETIC, subject 9401: its subcutaneous tissue thinner, and stiffer beyond its
breakpoint, than the shipped hand's) stiffening passes every gate with the hand's anatomy
as measured, and fails them with the anatomy off by its measurement error: it is
withdrawn, the outcome is a model-form error, and the report proposes the next session."""

from __future__ import annotations

from pathlib import Path

import pytest

from .conftest import contract_errors, run, synth


def test_a_name_the_anatomys_measurement_error_undoes_is_withdrawn(tmp_path: Path) -> None:
    anat = tmp_path / 'ANATOMY.yaml'
    extra = ['--subject', '9401', '--anatomy', str(anat), '--anatomy-sd', '0.0005', '0.01']
    bag, hidden = synth(tmp_path, ['none'], 9401, extra, 'short')
    assert hidden['effects'] == {}
    # with the rechecks off, stiffening is named
    rep = run([bag], tmp_path / 'bare', ('--no-sensitivity', '--anatomy', str(anat)))
    assert [s['effect'] for s in rep['selected']] == ['tissue_strain_stiffening']
    # as phrii-gap run runs by default: withdrawn
    rep = run([bag], tmp_path / 'out', ('--anatomy', str(anat)))
    assert rep['outcome'] == 'model_form_error' and rep['selected'] == []
    assert rep['anatomy']['withdrawn'] == ['tissue_strain_stiffening']
    (stiff,) = [c for c in rep['candidates'] if c['effect'] == 'tissue_strain_stiffening']
    assert stiff['not_named_because'] == [
        'not named with the anatomy off by its error (draw 1): it no longer clears the '
        'evidence and share gates'
    ]
    assert rep['rounds'][0]['note'].startswith('tissue_strain_stiffening withdrawn: ')
    assert not (tmp_path / 'out' / 'augmented_model.yaml').exists()
    # the next session separates it from the baseline with a discrepancy, and from the
    # baseline on the draw that withdrew it
    nxt = rep['next_experiment']
    assert 'tissue_strain_stiffening' in nxt['description']
    alt = 'the baseline with the anatomy off by its error (draw 1)'
    assert nxt['explanations'] == ['tissue_strain_stiffening', alt, 'baseline + discrepancy']
    assert sorted(nxt['pair_separation_chi2']) == [
        'tissue_strain_stiffening / baseline + discrepancy',
        f'tissue_strain_stiffening / {alt}',
    ]
    (test,) = [t for t in nxt['explanation_tests'] if t['name'] == alt]
    assert 'still do not name tissue_strain_stiffening' in test['confirmed_if']
    assert (tmp_path / 'out' / 'next_experiment.yaml').exists()
    assert contract_errors(tmp_path / 'out' / 'report.json') == ''


def test_the_widened_recheck_keeps_the_prior_an_effect_replaces() -> None:
    """Strap elasticity is the strap stiffness beyond its prior's range: its recheck with
    the priors widened keeps that prior's range (widened, it would be the effect), and
    widens every other."""
    from phrii_sim_node.core.network import Network
    from phrii_sim_node.gap.fit import REPLACES, prior_params
    from phrii_sim_node.io.config import default_model_config, load_network

    net: Network = load_network(default_model_config())
    strap = REPLACES['strap_elasticity']
    plain = {p.path: (p.lower, p.upper) for p in prior_params(net)}
    kept = {p.path: (p.lower, p.upper) for p in prior_params(net, 2.0, kept=strap)}
    wide = {p.path: (p.lower, p.upper) for p in prior_params(net, 2.0)}
    assert strap[0] in plain and kept[strap[0]] == plain[strap[0]] != wide[strap[0]]
    lo, hi = plain[strap[0]]
    assert wide[strap[0]] == pytest.approx((lo * lo, hi * hi))  # 2x in log about nominal 1
    others = [k for k in plain if k != strap[0]]
    assert others and all(kept[k] == wide[k] != plain[k] for k in others)
