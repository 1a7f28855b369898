"""Gap workflow: a name is rechecked before it is made. On a null of another hand
(SYNTHETIC, subject 9401: its subcutaneous tissue thinner, and stiffer beyond its
breakpoint, than the shipped hand's) stiffening passes every gate with the hand's anatomy
as measured, and fails them with the anatomy off by its measurement error: it is
withdrawn, the outcome is a model-form error, and the report proposes the next session."""

from __future__ import annotations

from pathlib import Path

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
    # the next session separates it from the baseline with a discrepancy
    nxt = rep['next_experiment']
    assert 'tissue_strain_stiffening' in nxt['description']
    assert (tmp_path / 'out' / 'next_experiment.yaml').exists()
    assert contract_errors(tmp_path / 'out' / 'report.json') == ''
