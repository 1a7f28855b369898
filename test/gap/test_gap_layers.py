"""Gap workflow: the dorsal fat layer measured on the subject (``synth --fat-sd``, an
``--anatomy`` file's ``layers``). SYNTHETIC null of another hand, 9504: its dorsal fat is
1.49x the model's while its skin and palmar pad are near 1x, so the one tissue-thickness
prior (which scales every layer) cannot take it up; stiffening was named on it after a
proposed session. With the layer measured (10% error) the baseline's held-out misfit
falls to under half."""

from __future__ import annotations

from pathlib import Path

from phrii_sim_node.io.yamlio import load_yaml

from .conftest import run, synth


def test_the_measured_dorsal_fat_takes_up_the_misfit_of_a_thick_fat_layer(
    tmp_path: Path,
) -> None:
    given = ['--subject', '9504', '--anatomy-sd', '0.0005', '0.01']
    a1, a2 = tmp_path / 'A1.yaml', tmp_path / 'A2.yaml'
    bag, hidden = synth(tmp_path, ['none'], 9504, [*given, '--anatomy', str(a1)], 'short', 'b1')
    assert hidden['subject']['subcutaneous_thickness'] > 1.45
    fat = [*given, '--anatomy', str(a2), '--fat-sd', '0.1']
    bag2, _ = synth(tmp_path, ['none'], 9504, fat, 'short', 'b2')
    # the same session (it does not depend on what was measured), the same centres
    assert (bag / 'bag.mcap').read_bytes() == (bag2 / 'bag.mcap').read_bytes()
    doc1, doc2 = load_yaml(a1.read_text()), load_yaml(a2.read_text())
    assert 'layers' not in doc1 and doc2['centres_m'] == doc1['centres_m']
    measured = doc2['layers']['subcutaneous_compression']
    assert abs(measured / hidden['subject']['subcutaneous_thickness'] - 1.0) < 0.3
    assert doc2['sd']['layer'] == 0.1
    centres_only = run([bag], tmp_path / 'o1', ('--no-sensitivity', '--anatomy', str(a1)))
    with_fat = run([bag], tmp_path / 'o2', ('--no-sensitivity', '--anatomy', str(a2)))
    before, after = centres_only['baseline']['heldout_rmse'], with_fat['baseline']['heldout_rmse']
    assert after < 0.5 * before, (before, after)
    assert with_fat['selected'] == []
    md = (Path(with_fat['_out']) / 'report.md').read_text()
    assert f'subcutaneous_compression {measured:.3g}x' in md
