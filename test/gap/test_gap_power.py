"""Gap workflow, power (issue 8): ``phrii-gap plan`` gives the smallest magnitude a
protocol could detect; an effect hidden below it (in a truth model that also differs
from the baseline) gives "no missing effect found", and the plan says it was below."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.cli import gap as cli

from .conftest import synth_and_run

EFFECT, PARAM = 'co_contraction_thickening', 'gain_m_per_nm'


def test_below_power_limit_finds_nothing_and_plan_says_so(tmp_path: Path) -> None:
    out = tmp_path / 'plan'
    argv = ['plan', '--protocol', 'tiny', '--effect', EFFECT, '--subjects', '1']
    argv += ['--subject-levels', '1']  # the strong end only (the numbers: the next test)
    assert cli.main([*argv, '--out', str(out)]) == 0
    rep = json.loads((out / 'power.json').read_text())
    power = rep['effects'][EFFECT]
    # and on another hand (test_power_on_other_hands checks the numbers)
    other = rep['other_subjects']['effects'][EFFECT]
    assert list(rep['other_subjects']['effects']) == [EFFECT] and len(other['levels']) == 1
    assert other['levels'][0][PARAM] == 0.006  # the strong end
    assert 'On other hands (1 drawn' in (out / 'power.md').read_text()
    assert 'take the model as the truth' not in (out / 'power.md').read_text()
    # without --subjects the limits say what they assume
    from phrii_sim_node.gap.experiment import write_power

    own = {k: v for k, v in rep.items() if k != 'other_subjects'}
    assert '--subjects K gives the power on K other hands' in write_power(own, None)
    limit, below = power['smallest_detectable'], power['largest_undetectable']
    assert power['parameter'] == PARAM and power['direction'] == 'above'
    assert 0.0 < below < limit < 0.006  # bracketed inside the range tried
    assert f'rules out {PARAM} >= {limit:.4g}' in (out / 'power.md').read_text()
    weak = 0.25 * limit
    rep = synth_and_run(tmp_path, [EFFECT], 4, ['--param', f'{EFFECT}.{PARAM}={weak}'], 'tiny')
    assert rep['_hidden']['effects'][EFFECT][PARAM] == weak < limit  # the plan: below it
    assert rep['selected'] == [] and rep['ambiguous'] == []
    assert not (tmp_path / 'out' / 'augmented_model.yaml').exists()


def test_power_on_other_hands() -> None:
    """``plan --subjects``: on another hand (its own model-form error) strong slip explains
    most of the misfit and is detectable; slip near 'absent' explains less than the gate. The
    levels go from near 'absent' (mu 0.60) to strong (mu 0.12)."""
    from phrii_sim_node.gap.experiment import subject_power
    from phrii_sim_node.gap.synth import protocol_named
    from phrii_sim_node.gap.workflow import SHARE
    from phrii_sim_node.io.config import default_model_config, load_network
    from phrii_sim_node.io.yamlio import load_yaml

    config = default_model_config()
    net, doc = load_network(config), load_yaml(config.read_text())
    rep = subject_power(
        net, doc, protocol_named('tiny'), 0.002, 0.0002, 100.0, 1, 2, ['interface_slip'], seed=3
    )
    slip = rep['effects']['interface_slip']
    weak, strong = slip['levels']
    assert weak['mu'] > 0.5 > 0.15 > strong['mu']
    assert strong['share'][0] > SHARE > weak['share'][0]
    assert strong['detectable_on'] == 1.0 and weak['detectable_on'] == 0.0
    assert slip['smallest_detectable'] == strong['mu'] and slip['direction'] == 'below'


def test_strong_magnitudes_lie_inside_the_search_range() -> None:
    """A magnitude beyond the fit's search range could never be named (the fit stops at
    the bound), so ``plan`` never calls one detectable."""
    from phrii_sim_node.gap import catalogue

    for effect, mag in catalogue.MAGNITUDE.items():
        lo, hi = catalogue.SEARCH[effect][mag.param]
        assert lo < mag.strong < hi, effect


def test_strong_magnitudes_leave_the_plate_on_the_hand() -> None:
    """The strongest level ``plan`` tries is a session a user could record: the shipped
    plate stays on the hand over the 'short' protocol (a plate on its edge is no session:
    synth refuses it, and a fit counts such a model as failed)."""
    from phrii_sim_node.core.model import compile_model
    from phrii_sim_node.gap import catalogue
    from phrii_sim_node.gap.experiment import design_points
    from phrii_sim_node.gap.runner import turned_over
    from phrii_sim_node.gap.synth import protocol_named
    from phrii_sim_node.io.config import default_model_config, load_network

    net = load_network(default_model_config())
    s = design_points(net, protocol_named('short'), np.array([0.002, 2e-4, 2e-4]), 100.0)
    for effect, mag in catalogue.MAGNITUDE.items():
        truth = catalogue.switched_on(net, effect, {**mag.fixed, mag.param: mag.strong})
        assert turned_over(s.runner.run(compile_model(truth))) is None, effect
    # and the check bites: a strap of 2 kN/m turns the plate over on this protocol
    soft = catalogue.switched_on(net, 'strap_elasticity', {'stiffness_n_per_m': 2000.0})
    assert turned_over(s.runner.run(compile_model(soft))) is not None


def test_power_on_other_hands_of_another_physics() -> None:
    """``plan --subjects --engine winkler``: the other hands are Winkler-foundation truths
    (their own contact law), so the share strong slip explains differs from the core
    hand's (same hand, same level) and is still computed from a real fit."""
    from phrii_sim_node.gap.experiment import subject_power
    from phrii_sim_node.gap.synth import protocol_named
    from phrii_sim_node.io.config import default_model_config, load_network
    from phrii_sim_node.io.yamlio import load_yaml

    config = default_model_config()
    net, doc = load_network(config), load_yaml(config.read_text())
    args = (net, doc, protocol_named('tiny'), 0.002, 0.0002, 100.0, 1, 1, ['interface_slip'])
    core = subject_power(*args, seed=3)
    wink = subject_power(*args, seed=3, engine='winkler')
    assert wink['engine'] == 'winkler' and core['engine'] == 'core'
    (c,) = core['effects']['interface_slip']['levels']
    (w,) = wink['effects']['interface_slip']['levels']
    assert c['mu'] == w['mu'] == 0.12
    assert 0.0 < w['share'][0] <= 1.0 and np.isfinite(w['tempered_evidence'][0])
    assert abs(w['share'][0] - c['share'][0]) > 1e-3


def test_rivals_tell_a_detected_effect_from_a_confused_one() -> None:
    """``plan --subjects --rivals``: on hand 0, series compliance at 5 kN/m explains 88% of
    the misfit (detectable by itself), but strap elasticity explains as much, so with the
    rivals fitted the hand no longer counts."""
    from phrii_sim_node.gap.experiment import subject_power
    from phrii_sim_node.gap.synth import protocol_named
    from phrii_sim_node.io.config import default_model_config, load_network
    from phrii_sim_node.io.yamlio import load_yaml

    config = default_model_config()
    net, doc = load_network(config), load_yaml(config.read_text())
    args = (net, doc, protocol_named('short'), 0.002, 0.0002, 120.0, 1, 1, ['series_compliance'])
    alone = subject_power(*args, seed=0)['effects']['series_compliance']['levels'][0]
    told = subject_power(*args, seed=0, rivals=True)['effects']['series_compliance']['levels'][0]
    assert alone['stiffness_n_per_m'] == 5000.0 and alone['detectable_on'] == 1.0
    assert 'confused_with' not in alone
    assert told['confused_with'] == ['strap_elasticity'] and told['detectable_on'] == 0.0
    assert told['share'] == alone['share']


def test_power_on_other_hands_with_their_anatomy() -> None:
    """``plan --subjects --anatomy-sd``: each hand analysed by its own network, from its
    anatomy measured with 0.5 mm and 1% error. On hand 2 strong co-contraction explains
    79% of the shipped hand's misfit (below the share gate) and 99% of its own network's."""
    from phrii_sim_node.gap.experiment import subject_power
    from phrii_sim_node.gap.synth import protocol_named
    from phrii_sim_node.gap.workflow import SHARE
    from phrii_sim_node.io.config import default_model_config, load_network
    from phrii_sim_node.io.yamlio import load_yaml

    config = default_model_config()
    net, doc = load_network(config), load_yaml(config.read_text())
    effect = 'co_contraction_thickening'
    args = (net, doc, protocol_named('tiny'), 0.002, 0.0002, 100.0, 1, 1, [effect])
    shipped = subject_power(*args, seed=2)
    own = subject_power(*args, seed=2, anatomy_sd=(0.0005, 0.01))
    (s,) = shipped['effects'][effect]['levels']
    (o,) = own['effects'][effect]['levels']
    assert s['share'][0] < SHARE < 0.95 < o['share'][0]
    assert s['detectable_on'] == 0.0 and o['detectable_on'] == 1.0
    assert own['anatomy_sd'] == {'centre_m': 0.0005, 'hand_scale': 0.01}


def test_plan_says_how_the_other_hands_were_analysed(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ['plan', '--protocol', 'tiny', '--effect', 'co_contraction_thickening']
    assert cli.main([*argv, '--anatomy-sd', '0.0005', '0.01']) == 1
    assert '--anatomy-sd needs --subjects' in capsys.readouterr().err
    more = ['--subjects', '1', '--subject-levels', '1', '--anatomy-sd', '0.0005', '0.01']
    assert cli.main([*argv, *more]) == 0
    assert 'each analysed with its anatomy measured to 0.5 mm and 1%' in capsys.readouterr().out
