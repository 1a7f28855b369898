"""The deciding experiment on other hands (SYNTHETIC: ``synth --subject``; with the
subject's anatomy from ``synth --anatomy``, and with the shipped hand): an ambiguous
report proposes an experiment, which is written on the same truth as a new session
(``synth --like``) and analysed with the first. A module of its own, so that pytest-xdist
can run it beside the other gap modules."""

from __future__ import annotations

from pathlib import Path

import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.io.yamlio import dump_yaml

from .conftest import contract_errors, named, run, synth


def test_the_deciding_experiment_decides_on_another_hand(tmp_path: Path) -> None:
    """Another hand (suite 5100's seed 5152), its anatomy given, series compliance hidden:
    one session leaves series compliance, strap elasticity and slip as rivals (strap ahead).
    The proposed experiment, written on the same truth as a new session and analysed with
    the first, names the truth; the report passes the contract checker."""
    anat = tmp_path / 'ANATOMY.yaml'
    extra = ['--subject', '5152', '--anatomy', str(anat)]
    bag, hidden = synth(tmp_path, ['series_compliance'], 5152, extra)
    first = run([bag], tmp_path / 'first', ('--no-sensitivity', '--anatomy', str(anat)))
    assert first['outcome'] == 'ambiguous', first['outcome']
    assert 'series_compliance' in first['ambiguous_effects']
    assert len(first['ambiguous_effects']) >= 2
    assert contract_errors(first['_out'] + '/report.json') == ''
    ne = first['next_experiment']
    assert ne['separation_chi2'] > 10.0 * ne['needed_chi2']
    assert ne['then'].endswith(f'--measured NEW_SESSION --anatomy {anat} --out DIR'), ne['then']
    assert (
        f'Then analyse the sessions together: `{ne["then"]}`'
        in (Path(first['_out']) / 'report.md').read_text()
    )
    kept = tmp_path / 'kept.yaml'
    kept.write_text(dump_yaml(hidden))
    bag2, truth2 = tmp_path / 'second', tmp_path / 'second_TRUTH.yaml'
    args = ['synth', '--like', str(kept), '--seed', '105152', '--out', str(bag2)]
    args += [
        '--truth',
        str(truth2),
        '--protocol',
        str(Path(first['_out']) / 'next_experiment.yaml'),
    ]
    assert cli.main([*args, '--torque-rate', '200']) == 0
    truth2.unlink()
    both = run([bag, bag2], tmp_path / 'both', ('--no-sensitivity', '--anatomy', str(anat)))
    assert both['outcome'] == 'named' and named(both) == ['series_compliance']
    k = both['selected'][0]['params']['stiffness_n_per_m']
    assert k == pytest.approx(hidden['effects']['series_compliance']['stiffness_n_per_m'], rel=0.3)
    assert contract_errors(both['_out'] + '/report.json') == ''


@pytest.mark.gap_slow  # the deciding loop on another hand: the 5152 test above
def test_ambiguous_on_another_hand_with_an_experiment_the_hand_can_do(tmp_path: Path) -> None:
    """On another hand (subject 0) a 5 kN/m series compliance looks like strap elasticity:
    the report is ambiguous between the two, the truth among them. Its deciding experiment
    is one the hand can do: 'vary moment at 2 N', the best separation by far (1.3e7), turns
    the plate over under both rivals and is not proposed (synth refuses it on this hand).
    The proposed session, analysed with the first, names no wrong effect, and the truth
    passes every gate there."""
    extra = ['--subject', '0', '--param', 'series_compliance.stiffness_n_per_m=5000']
    bag, hidden = synth(tmp_path, ['series_compliance'], 2000, extra)
    rep = run([bag], tmp_path / 'out')
    assert rep['outcome'] == 'ambiguous'
    assert set(rep['ambiguous_effects']) == {'series_compliance', 'strap_elasticity'}
    ne = rep['next_experiment']
    assert [u['description'] for u in ne['not_proposed']] == [
        'vary moment 0.1-0.5 N m at fixed pretension 2 N'
    ]
    assert ne['separation_chi2'] > 10.0 * ne['needed_chi2']
    kept = tmp_path / 'kept.yaml'
    kept.write_text(dump_yaml(hidden))
    bag2, truth2 = tmp_path / 'second', tmp_path / 'second_TRUTH.yaml'
    args = ['synth', '--like', str(kept), '--seed', '2100', '--out', str(bag2)]
    args += ['--truth', str(truth2), '--protocol', str(Path(rep['_out']) / 'next_experiment.yaml')]
    assert cli.main([*args, '--torque-rate', '200']) == 0
    truth2.unlink()
    both = run([bag, bag2], tmp_path / 'out2')
    assert named(both) in ([], ['series_compliance']), named(both)
    # with the proposed session the truth passes every gate and strap elasticity does not
    # predict held-out blocks beyond the discrepancy (with held-out refits free to leave
    # the priors' bounds, both were at -84 and -147: a model-form error)
    by = {c['effect']: c for c in both['candidates'] if c['round'] == 1}
    assert by['series_compliance']['qualifies'], by['series_compliance']['not_named_because']
    assert not by['strap_elasticity']['qualifies']
