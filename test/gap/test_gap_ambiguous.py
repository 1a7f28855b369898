"""Gap workflow: a constructed ambiguous case (issue 8, requirement 5).

Hidden strain stiffening on extension steps and a ramp at one pretension (8 N), seen with a
poorer motion capture (twice the default noise): co-contraction thickening also stiffens
the response with |moment| there, and the workflow must report the two as ambiguous, not
guess. The experiment it proposes is then synthesised from the same truth model (same
effect and priors, new noise, marker calibration and clock offset, ``synth --like``), and
both sessions together name stiffening. Every session is written by ``phrii-gap synth`` in
tmp_path; TRUTH.yaml is deleted before every run.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.gap.synth import protocol_named
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.yamlio import dump_yaml

from .conftest import contract_errors, named, run, synth

STIFF, COCON = 'tissue_strain_stiffening', 'co_contraction_thickening'
TRUTH = [f'--param={STIFF}.onset_strain=0.2', f'--param={STIFF}.ratio=4']
NOISE = ['--noise-rotation', '0.004', '--noise-position', '0.0004']  # 2x the default
PRETENSION = 8.0


def extension_protocol() -> str:
    """Extension steps 0.1-0.5 N m and back, then a 0 -> 0.5 -> 0 N m ramp, all at 8 N."""
    segs = [{'kind': 'step', 'torque': 0.0, 'duration': 1.0, 'pretension': PRETENSION}]
    for tq in (0.1, 0.2, 0.3, 0.4, 0.5, 0.45, 0.35, 0.25, 0.15):
        segs += [
            {'kind': 'step', 'torque': tq, 'duration': 1.0, 'pretension': PRETENSION},
            {'kind': 'step', 'torque': 0.0, 'duration': 0.6, 'pretension': PRETENSION},
        ]
    segs += [
        {'kind': 'ramp', 'torque': 0.5, 'duration': 1.0, 'pretension': PRETENSION},
        {'kind': 'ramp', 'torque': 0.0, 'duration': 1.0, 'pretension': PRETENSION},
    ]
    return dump_yaml({'segments': segs})


@pytest.fixture(scope='module')
def case(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp('ambiguous')
    prot = tmp / 'extension_8n.yaml'
    prot.write_text(extension_protocol())
    bag1, hidden = synth(tmp, [STIFF], 2, [*TRUTH, *NOISE], str(prot), name='first')
    first = run([bag1], tmp / 'out1', ('--no-sensitivity', '--jobs', '2'))  # the pool path
    # the test (not the workflow) keeps the truth, to simulate the same hand again
    truth = tmp / 'kept' / 'TRUTH.yaml'
    truth.parent.mkdir()
    truth.write_text(dump_yaml(hidden))
    proposed = Path(first['_out']) / 'next_experiment.yaml'
    bag2 = tmp / 'second'
    args = ['synth', '--like', str(truth), '--seed', '102', '--out', str(bag2)]
    args += ['--truth', str(tmp / 'second_TRUTH.yaml'), '--protocol', str(proposed)]
    assert cli.main([*args, '--torque-rate', '200', *NOISE]) == 0
    second_truth = (tmp / 'second_TRUTH.yaml').read_text()
    (tmp / 'second_TRUTH.yaml').unlink()
    # a user runs the proposed experiment on the same hand and analyses all its sessions:
    # the proposal's separation assumes the parameters the first session fixes
    both = run([bag1, bag2], tmp / 'out12')
    picked = run([bag1], tmp / 'out_pick', ('--no-sensitivity', '--pick', STIFF))
    return {
        'first': first,
        'both': both,
        'picked': picked,
        'hidden': hidden,
        'second_truth': second_truth,
        'proposed': proposed,
    }


def test_reported_ambiguous_not_guessed(case: dict[str, Any]) -> None:
    rep = case['first']
    assert set(rep['ambiguous_effects']) == {STIFF, COCON}
    assert named(rep) == []
    assert rep['augmented_config'] is None
    assert not (Path(rep['_out']) / 'augmented_model.yaml').exists()
    scores = {c['effect']: c for c in rep['candidates']}
    assert scores[STIFF]['qualifies']
    # co-contraction fits 0.0005 m/N m, as weak as another hand's mismatch mimics
    # (catalogue.MISMATCH_MIMICS): still a rival, never a name
    why = scores[COCON]['not_named_because']
    assert scores[COCON]['qualifies'] or all('mismatch mimics' in r for r in why), why
    assert abs(scores[STIFF]['delta_bic'] - scores[COCON]['delta_bic']) < 10.0
    assert 'ambiguous' in rep['rounds'][-1]['note']


def test_ambiguous_report_passes_contract(case: dict[str, Any]) -> None:
    assert contract_errors(Path(case['first']['_out']) / 'report.json') == ''


def test_deciding_experiment_proposed(case: dict[str, Any]) -> None:
    rep = case['first']
    ne = rep['next_experiment']
    assert ne['separation_chi2'] > ne['needed_chi2']
    assert ne['separation_chi2'] == max(a['separation_chi2'] for a in ne['alternatives'])
    prot = protocol_named(str(case['proposed']))
    # stiffening follows the tissue strain, which the pretension sets; co-contraction does
    # not: the proposal leaves the first session's pretension
    assert {s.pretension for s in prot.segments} != {PRETENSION}
    with (Path(rep['_out']) / ne['csv']).open() as f:
        rows = list(csv.reader(f))
    assert rows[0][:2] == ['t_s', 'mcp_torque_n_m'] and len(rows) > 1000
    assert float(rows[-1][0]) == pytest.approx(prot.duration, abs=0.01)
    assert 'predicted separation' in (Path(rep['_out']) / 'report.md').read_text()


def test_same_truth_in_the_proposed_session(case: dict[str, Any]) -> None:
    from phrii_sim_node.io.yamlio import load_yaml

    first, second = case['hidden'], load_yaml(case['second_truth'])
    assert second['effects'] == first['effects'] and second['priors'] == first['priors']
    assert second['calibration'] != first['calibration']


def test_proposed_experiment_resolves_it(case: dict[str, Any]) -> None:
    rep = case['both']
    assert named(rep) == [STIFF]
    assert rep['ambiguous_effects'] == []
    scores = {c['effect']: c for c in rep['candidates'] if c['round'] == 1}
    assert scores[COCON]['delta_bic'] - scores[STIFF]['delta_bic'] > 10.0
    onset = rep['selected'][0]['params']['onset_strain']
    assert abs(onset - case['hidden']['effects'][STIFF]['onset_strain']) < 0.05
    net = load_network(Path(rep['_out']) / 'augmented_model.yaml')
    assert net.effects[STIFF].enabled


def test_pick_writes_augmented_config(case: dict[str, Any]) -> None:
    rep = case['picked']
    assert named(rep) == [STIFF]
    assert set(rep['ambiguous_effects']) == {STIFF, COCON}
    assert 'picked by the user' in rep['rounds'][-1]['note']
    net = load_network(Path(rep['_out']) / 'augmented_model.yaml')
    assert net.effects[STIFF].enabled and not net.effects[COCON].enabled
    assert not (Path(rep['_out']) / 'next_experiment.yaml').exists()


def test_like_refuses_effects(tmp_path: Path) -> None:
    truth = tmp_path / 'TRUTH.yaml'
    truth.write_text(dump_yaml({'effects': {}, 'priors': {}}))
    args = ['synth', '--like', str(truth), '--seed', '1', '--out', str(tmp_path / 'b')]
    args += ['--truth', str(tmp_path / 'T2.yaml'), '--protocol', 'tiny']
    assert cli.main([*args, '--effect', STIFF]) == 1
    truth.write_text(dump_yaml({'effects': {STIFF: {'ratio': 2.0}}, 'priors': {}}))
    assert cli.main(args) == 1  # onset_strain missing
    assert not (tmp_path / 'b').exists()
