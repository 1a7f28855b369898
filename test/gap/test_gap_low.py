"""Gap workflow, stiffening on another hand (issue 13, item 5): on 'short' `plan
--subjects` finds stiffening detectable at no level; on 'low' (0.5, 2 and 8 N) from ratio
8. A module of its own, so that xdist can run it beside the anatomy tests (SYNTHETIC
sessions in tmp_path)."""

from __future__ import annotations

from pathlib import Path

from .conftest import contract_errors, named, run, synth


def test_stiffening_on_another_hand_with_a_low_pretension_block(tmp_path: Path) -> None:
    """On 'short' (3 and 8 N) `plan --subjects` calls stiffening undetectable on other hands
    at every level; on 'low' (0.5, 2 and 8 N: a block below the onset strain) detectable at
    ratio 8. Hidden at that ratio on another hand (8100), its anatomy given, it is named
    (on all five of 8100-8104 with the ratio searched up to 20: docs/gap.md, session 11)."""
    anat = tmp_path / 'ANATOMY.yaml'
    stiff = 'tissue_strain_stiffening'
    extra = ['--subject', '8100', '--anatomy', str(anat), '--param', f'{stiff}.ratio=8']
    bag, hidden = synth(tmp_path, [stiff], 8100, extra, 'low')
    assert hidden['effects'][stiff]['ratio'] == 8.0
    rep = run([bag], tmp_path / 'out', ('--no-sensitivity', '--anatomy', str(anat)))
    assert named(rep) == [stiff], rep['outcome']
    # onset and ratio trade off (0.33 and 3.7 fitted for 0.19 and 8): a strong stiffening
    assert rep['selected'][0]['params']['ratio'] > 3.0
    assert rep['after']['heldout_rmse'] < 0.7 * rep['baseline']['heldout_rmse']
    assert contract_errors(tmp_path / 'out' / 'report.json') == ''
