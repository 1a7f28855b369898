"""``run --anatomy``: the analysis model made the measured subject's (SYNTHETIC: another
hand from ``synth --subject``, its anatomy written by ``synth --anatomy`` with 0.5 mm and
1% measurement error). On that hand, with strap elasticity hidden, the shipped hand's
model cannot tell (model-form error); the subject's names the strap. The report states
the anatomy and whether the name holds with the anatomy off by its error, passes the
contract checker, and the augmented config is the subject's."""

from __future__ import annotations

from pathlib import Path

import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core.anatomy import centres
from phrii_sim_node.io.config import default_model_config, load_anatomy, load_network

from .conftest import contract_errors, named, run, synth


def test_the_subject_measured_anatomy_names_what_the_shipped_hand_cannot(
    tmp_path: Path,
) -> None:
    anat = tmp_path / 'ANATOMY.yaml'
    extra = ['--subject', '2355', '--anatomy', str(anat)]
    bag, hidden = synth(tmp_path, ['strap_elasticity'], 2355, extra)
    measured = load_anatomy(anat)
    assert measured.synthetic and measured.sd_centre_m == 0.0005
    assert measured.hand_scale == pytest.approx(hidden['subject']['hand_size'], rel=0.05)
    shipped = run([bag], tmp_path / 'shipped')
    assert shipped['outcome'] == 'model_form_error' and named(shipped) == []
    assert '(`--anatomy`)' in (Path(shipped['_out']) / 'report.md').read_text()
    rep = run([bag], tmp_path / 'subject', ('--anatomy', str(anat)))  # sensitivity on
    assert named(rep) == ['strap_elasticity']
    # the anatomy off by two draws of its error: refitted, and the name holds
    sens = rep['anatomy']['sensitivity']
    assert len(sens['draws']) == 2 and not sens['outcome_changes']
    for d in sens['draws']:
        strap = d['effects']['strap_elasticity']
        assert strap['still_qualifies'] and strap['tempered_evidence'] > 10.0
    assert rep['sensitivity_to_priors']['effects']['strap_elasticity']['still_qualifies']
    k = rep['selected'][0]['params']['stiffness_n_per_m']
    true_k = hidden['effects']['strap_elasticity']['stiffness_n_per_m']
    assert k == pytest.approx(true_k, rel=0.25)
    assert rep['after']['heldout_rmse'] < 0.5 * shipped['baseline']['heldout_rmse']
    assert rep['anatomy']['hand_scale'] == measured.hand_scale
    assert rep['anatomy']['centres_m'] == measured.centres_m
    text = (Path(rep['_out']) / 'report.md').read_text()
    assert '## The subject (measured anatomy)' in text and '(SYNTHETIC)' in text
    assert '(`--anatomy`)' not in text
    aug = load_network(Path(rep['_out']) / 'augmented_model.yaml')
    for g, c in measured.centres_m.items():
        assert centres(aug)[g] == pytest.approx(c, abs=1e-12)
    # what was not measured, as fitted, is baked into the subject's model, and its priors
    # are listed there (the two sites sharing a YAML anchor scaled once each)
    final = next(
        c for c in rep['candidates'] if c['effect'] == 'strap_elasticity' and c['qualifies']
    )
    fitted = final['refitted_priors']
    shipped_net = load_network(default_model_config())
    for a, b in zip(aug.sites, shipped_net.sites, strict=True):
        for la, lb in zip(a.normal_layers, b.normal_layers, strict=True):
            f = (
                fitted['sites.*.thickness_scale']
                if shipped_net.materials[lb.material].tissue
                else 1
            )
            assert la.thickness_m == pytest.approx(lb.thickness_m * f, rel=1e-12)
    k = shipped_net.bushings[0].stiffness_n_per_m * fitted['bushings.*.stiffness_scale']
    assert aug.bushings[0].stiffness_n_per_m == pytest.approx(k, rel=1e-12)
    assert {p.name for p in aug.priors} >= {p.name for p in measured.priors}
    assert contract_errors(rep['_out'] + '/report.json') == ''


def test_a_bad_anatomy_file_stops_the_run_before_any_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag, _ = synth(tmp_path, ['none'], 3)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('hand_scale: 1.0\ncentres_m: {thumb_plate: 0.01}\n')
    out = tmp_path / 'out'
    capsys.readouterr()
    assert cli.main(['run', '--measured', str(bag), '--anatomy', str(bad), '--out', str(out)]) == 1
    err = capsys.readouterr().err
    assert 'anatomy file' in err and "unknown group(s) ['thumb_plate']" in err, err
    assert not (out / 'report.json').exists()
    args = ['synth', '--effect', 'none', '--seed', '1', '--out', str(tmp_path / 'b2')]
    args += ['--truth', str(tmp_path / 'T2.yaml'), '--anatomy', str(tmp_path / 'A2.yaml')]
    assert cli.main([*args, '--anatomy-sd', '-0.001', '0.01']) == 1
    assert 'expected finite numbers >= 0' in capsys.readouterr().err
    assert not (tmp_path / 'b2').exists() and not (tmp_path / 'A2.yaml').exists()
    blocked = tmp_path / 'a_file'
    blocked.write_text('')
    args[-1] = str(blocked / 'A2.yaml')  # its folder is a file
    assert cli.main(args) == 1
    assert 'is not a folder' in capsys.readouterr().err
    assert not (tmp_path / 'b2').exists()


def test_slip_at_plans_threshold_is_found_from_below(tmp_path: Path) -> None:
    """Another hand (4300), its anatomy given, slip hidden at the magnitude `plan` calls
    detectable on other hands (mu 0.40): the baseline's priors bend to absorb it, so the
    grid's best start barely slips and its fit ends at mu 0.64. Every start of slip is
    fitted, and slip is named with mu within 5% (catalogue.EVERY_START)."""
    anat = tmp_path / 'ANATOMY.yaml'
    extra = ['--subject', '4300', '--anatomy', str(anat), '--param', 'interface_slip.mu=0.40']
    bag, hidden = synth(tmp_path, ['interface_slip'], 4300, extra)
    assert hidden['effects'] == {'interface_slip': {'mu': 0.40}}
    rep = run([bag], tmp_path / 'out', ('--no-sensitivity', '--anatomy', str(anat)))
    assert named(rep) == ['interface_slip'], rep['outcome']
    assert rep['selected'][0]['params']['mu'] == pytest.approx(0.40, rel=0.05)
    assert rep['after']['heldout_rmse'] < 0.5 * rep['baseline']['heldout_rmse']
