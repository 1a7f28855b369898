"""Gap workflow acceptance, the rest of the catalogue (issue 7): interface slip, series
compliance and viscoelastic relaxation each hidden alone are named and the held-out gap
halves; two effects hidden together are both found; no effect hidden finds nothing on
ten seeds. Every session comes from a truth model that also differs from the baseline
(perturbed priors, mocap noise and jitter, marker calibration, clock offset)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from .conftest import named, synth_and_run

# (effect, seed, given parameters, protocol, widened-prior sensitivity): the other
# parameters are drawn from the synthetic ranges. Slip needs the ramps of 'short' (on
# 'steps' nothing qualifies); the others are named from its steps alone.
SINGLE = [
    ('interface_slip', 3, ['--param', 'interface_slip.mu=0.3'], 'short', False),
    ('series_compliance', 3, [], 'steps', True),
    ('viscoelastic_relaxation', 3, [], 'steps', False),
]


def check_single(rep: dict[str, Any], effect: str) -> None:
    assert named(rep) == [effect], [(c['effect'], c['delta_bic']) for c in rep['candidates']]
    assert rep['ambiguous'] == []
    assert rep['gap_reduction'] >= 0.5
    first = [c for c in rep['candidates'] if c['round'] == 1]
    best = min(first, key=lambda c: c['delta_bic'])
    assert best['effect'] == effect and best['delta_bic'] < -10.0
    truth = rep['_hidden']['effects'][effect]
    for p, v in rep['selected'][0]['params'].items():
        assert v == pytest.approx(truth[p], rel=0.25), p


def check_priors_and_sensitivity(rep: dict[str, Any], effect: str) -> None:
    """Issue 8: every re-fitted prior is listed with its range and source, and the result
    comes with its sensitivity to priors widened 2x."""
    assert len(rep['priors']) == 3
    for pr in rep['priors']:
        assert pr['source'] and pr['lower'] < pr['nominal'] < pr['upper']
        assert pr['lower'] <= pr['fitted_baseline'] <= pr['upper']
    sens = rep['sensitivity_to_priors']
    assert sens['widen_factor'] == 2.0
    assert sens['baseline_bic_change'] <= 1e-6  # wider priors fit the baseline no worse
    widened = sens['effects'][effect]
    assert widened['delta_bic_widened'] < -10.0 and widened['still_qualifies']
    assert widened['tempered_evidence_widened'] > 10.0
    assert not sens['outcome_changes'] and sens['changes'] == []


@pytest.mark.parametrize(
    ('effect', 'seed', 'given', 'protocol', 'sensitivity'), SINGLE, ids=[s[0] for s in SINGLE]
)
def test_hidden_alone_named_and_gap_halved(
    tmp_path: Path, effect: str, seed: int, given: list[str], protocol: str, sensitivity: bool
) -> None:
    rep = synth_and_run(
        tmp_path, [effect], seed, given, protocol, run_extra=() if sensitivity else None
    )
    check_single(rep, effect)
    if sensitivity:
        check_priors_and_sensitivity(rep, effect)


def test_two_hidden_effects_both_found(tmp_path: Path) -> None:
    """Stiffening (pretension-dependent) and co-contraction (any pretension): the two
    pretensions of the protocol separate them. Co-contraction, the larger, is found first;
    stiffening qualifies only once it is in."""
    pair = ['tissue_strain_stiffening', 'co_contraction_thickening']
    rep = synth_and_run(tmp_path, pair, 7, [], 'steps')
    assert sorted(named(rep)) == sorted(pair)
    assert rep['gap_reduction'] >= 0.5
    truth = rep['_hidden']['effects']['co_contraction_thickening']
    got = next(s for s in rep['selected'] if s['effect'] == 'co_contraction_thickening')
    assert got['params']['gain_m_per_nm'] == pytest.approx(truth['gain_m_per_nm'], rel=0.25)


# seeds 5 and 6 are those where the baseline misfits, 8 had the largest drop (slip); the
# other eight, 6 among them, run with PHRII_GAP_SLOW=1 (the mismatched nulls and the other
# hands' effects took their time budget)
@pytest.mark.parametrize(
    'seed',
    [s if s in (5, 8) else pytest.param(s, marks=pytest.mark.gap_slow) for s in range(1, 11)],
)
def test_no_effect_hidden_finds_nothing(tmp_path: Path, seed: int) -> None:
    """On 'steps' (the short protocol without its ramps, to keep ten runs cheap)."""
    rep = synth_and_run(tmp_path, ['none'], seed, [], 'steps')
    assert rep['_hidden']['effects'] == {}
    assert rep['selected'] == [] and rep['ambiguous'] == [], [
        (c['effect'], c['delta_bic'], c['heldout_gain_se']) for c in rep['candidates']
    ]
    assert rep['gap_reduction'] == 0.0
    assert not (tmp_path / 'out' / 'augmented_model.yaml').exists()
