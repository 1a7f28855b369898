"""A placement prior declared by the user (``attachments.phalanx_plate.shift_m``, not in the
shipped network; docs/gap.md): ``synth`` draws it into the truth, ``run`` fits it as a
linear baseline parameter, the report lists it and passes the contract checker. On the
model's own synth (SYNTHETIC, in tmp_path) the fitted placement is the truth's."""

from __future__ import annotations

from pathlib import Path

import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.io.config import default_model_config
from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

from .conftest import contract_errors, run

PATH = 'attachments.phalanx_plate.shift_m'


def test_a_declared_placement_is_fitted_and_reported(tmp_path: Path) -> None:
    doc = load_yaml(default_model_config().read_text())
    doc['priors']['phalanx_plate_placement'] = {
        'path': PATH,
        'lower': -0.005,
        'upper': 0.005,
        'source': 'placement of a cuff fitted by hand (estimate)',
    }
    model = tmp_path / 'placed.yaml'
    model.write_text(dump_yaml(doc))
    bag, truth = tmp_path / 'bag', tmp_path / 'TRUTH.yaml'
    args = ['synth', '--model', str(model), '--effect', 'none', '--seed', '6']
    args += ['--protocol', 'short', '--torque-rate', '200', '--out', str(bag)]
    assert cli.main([*args, '--truth', str(truth)]) == 0
    drawn = float(load_yaml(truth.read_text())['priors'][PATH])
    truth.unlink()
    assert 0.0003 < abs(drawn) < 0.003  # inside 0.6 of the range, away from 0
    rep = run([bag], tmp_path / 'out', ('--no-sensitivity', '--model', str(model)))
    free = {p['name']: p for p in rep['free_priors']}
    place = free['phalanx_plate_placement']
    assert place['range'] == [-0.005, 0.005]
    assert place['fitted'] == pytest.approx(drawn, abs=0.0005)  # m
    assert rep['selected'] == []
    assert contract_errors(rep['_out'] + '/report.json') == ''
