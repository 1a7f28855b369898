"""Gap workflow acceptance: effects hidden in synthetic sessions (written in tmp_path by
``phrii-gap synth`` from a truth model with perturbed priors, mocap noise, jitter and a
clock offset) are named and the held-out gap shrinks; the report follows the contract and
the augmented config tracks. TRUTH.yaml is deleted before every run, so the workflow cannot
read it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.core import estimator
from phrii_sim_node.io import session
from phrii_sim_node.io.config import load_network

from .conftest import contract_errors, synth_and_run

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def stiffening(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return synth_and_run(
        tmp_path_factory.mktemp('stiff'),
        ['tissue_strain_stiffening'],
        7,
        [
            '--param',
            'tissue_strain_stiffening.onset_strain=0.2',
            '--param',
            'tissue_strain_stiffening.ratio=4',
        ],
    )


def test_stiffening_named_and_gap_halved(stiffening: dict[str, Any]) -> None:
    rep = stiffening
    assert [s['effect'] for s in rep['selected']] == ['tissue_strain_stiffening']
    assert rep['gap_reduction'] >= 0.5
    assert rep['after']['heldout_rmse'] < rep['baseline']['heldout_rmse']
    best = min(rep['candidates'], key=lambda c: c['delta_bic'])
    assert best['effect'] == 'tissue_strain_stiffening' and best['delta_bic'] < -10.0
    onset = rep['selected'][0]['params']['onset_strain']
    assert abs(onset - 0.2) < 0.05
    assert rep['disagreement'], 'the baseline misfit is located'


def test_report_passes_contract(stiffening: dict[str, Any]) -> None:
    assert contract_errors(Path(stiffening['_out']) / 'report.json') == ''


def test_augmented_config_loads_and_tracks_better(stiffening: dict[str, Any]) -> None:
    from phrii_sim_node.core.model import compile_model
    from phrii_sim_node.gap.data import make_points, read_measured
    from phrii_sim_node.gap.fit import calibrate

    aug = Path(stiffening['_out']) / 'augmented_model.yaml'
    net_aug = load_network(aug)
    assert net_aug.effects['tissue_strain_stiffening'].enabled
    net_base = load_network(REPO / 'config' / 'maestro_index.yaml')
    sess, rel = read_measured(stiffening['_bag'])
    pts = make_points(sess.schedule, rel)
    holds = np.array([k == 'hold' for k in pts.kind])
    chi2 = []
    for net in (net_base, net_aug):
        model = compile_model(net)
        # the live estimator's own offline path, at the motion-capture instants
        t = pts.mocap_t[(pts.mocap_t > 0.0) & (pts.mocap_t < pts.t[-1])]
        _, u = session.inputs_at(model.input_names, sess.schedule, model.default_inputs(), t)
        steps = estimator.run(model, t, u)
        rot = np.array([s.estimate.rotation[0, 2] for s in steps])
        tr = np.array([s.estimate.translation[0, :2] for s in steps])
        y = np.c_[rot, tr]
        f = np.stack([np.interp(pts.t, t, y[:, c]) for c in range(3)], axis=1)
        z, _, _ = calibrate(pts, f)
        chi2.append(float(np.sum(z[holds] ** 2)))
    assert chi2[1] < 0.5 * chi2[0]


# the other effects, two effects together and ten no-effect seeds: test_gap_effects.py
# strap elasticity needs the ramps of 'short' (on 'steps' its held-out gain is -0.9 SE)
@pytest.mark.parametrize(
    ('effect', 'seed', 'protocol'),
    [('co_contraction_thickening', 3, 'steps'), ('strap_elasticity', 3, 'short')],
)
def test_hidden_effect_named_and_gap_halved(
    tmp_path: Path, effect: str, seed: int, protocol: str
) -> None:
    rep = synth_and_run(tmp_path, [effect], seed, [], protocol)
    assert [s['effect'] for s in rep['selected']] == [effect]
    assert rep['gap_reduction'] >= 0.5
    truth = rep['_hidden']['effects'][effect]
    for p, v in rep['selected'][0]['params'].items():
        assert v == pytest.approx(truth[p], rel=0.25)


def test_intervals_only_for_identifiable_parameters(stiffening: dict[str, Any]) -> None:
    sel = stiffening['selected'][0]
    assert set(sel['params']) == set(sel['ci95']) | set(sel['unidentifiable'])
    assert not set(sel['ci95']) & set(sel['unidentifiable'])
    lo, hi = sel['ci95']['onset_strain']
    assert lo < 0.2 < hi  # the truth (only the test knows it) is inside
