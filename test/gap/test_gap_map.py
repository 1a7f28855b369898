"""``run --map``: the subject's own dorsum map in the analysis, on the whole pipeline
(SYNTHETIC): an indentation session from the indentation package's generator -> the map
(``phrii-indentation``) -> a Maestro session of the same synthetic subject (its dorsal
tissue as stiff as the indentation truth) -> ``phrii-gap run --map --anatomy``.

The map calibrates the dorsal tissue exactly as ``sim_node`` does (the same
``overrides_from_map`` of the same map mean), its standard error the width of the prior
it measures; the report says which priors were measured and which fitted."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core.calibration import (
    PROBE_RADIUS_M,
    compliance_shares,
    dorsal_tissue_modulus,
    overrides_from_map,
)
from phrii_sim_node.core.network import parse_network
from phrii_sim_node.gap.truth.subject import subject_doc
from phrii_sim_node.io.config import default_model_config, load_network
from phrii_sim_node.io.stiffness_map import read_map_mean, read_map_spread
from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

from .conftest import contract_errors, run

SUB = 'materials.subcutaneous_compression.modulus_scale'


def _indentation_map(tmp: Path) -> tuple[Path, float]:
    """A SYNTHETIC indentation session of the subject, its map, and the truth's mean
    k_dorsum over the points [N/m]."""
    bag, out = tmp / 'indentation', tmp / 'MAP.yaml'
    py = [sys.executable, '-m']
    synth = [*py, 'phrii_indentation.synth', str(bag), '--seed', '11', '--points-along', '2']
    subprocess.run([*synth, '--repetitions', '2'], check=True, capture_output=True)
    subprocess.run([*py, 'phrii_indentation.cli', str(bag), '-o', str(out), '-q'], check=True)
    truth = load_yaml((tmp / 'indentation.truth.yaml').read_text())
    k = [float(p['k_dorsum_n_per_m']['mean']) for p in truth['points']]
    return out, float(np.mean(k))


def _subject_with_dorsum(truth: dict, k_dorsum: float) -> dict:
    """The truth of a subject whose dorsal tissue indents at ``k_dorsum`` (k = 2 a E*, the
    relation the calibration uses): its subcutaneous modulus scale solved for it."""
    doc = load_yaml(default_model_config().read_text())
    net = parse_network(subject_doc(doc, truth['subject']))
    e0, _ = dorsal_tissue_modulus(net)  # the subject's, at modulus scale 1
    share = compliance_shares(net)
    # compliance h / E* split by material; only the subcutaneous part is scaled
    c0, c_target = 1.0 / e0, 2.0 * PROBE_RADIUS_M / k_dorsum
    scale = c0 * share['subcutaneous_compression'] / (c_target - c0 * share['skin_compression'])
    assert 0.3 < scale < 3.0
    return {**truth, 'priors': {**truth['priors'], SUB: scale}}


def test_map_and_anatomy_on_the_whole_pipeline(tmp_path: Path) -> None:
    mapf, k_true = _indentation_map(tmp_path)
    spread = read_map_spread(mapf)
    assert spread.k_mean_n_per_m == pytest.approx(k_true, rel=0.03)  # the map finds the truth
    # a Maestro session of the same subject: another hand, its dorsum the map's truth
    first, truth1 = tmp_path / 'first', tmp_path / 'TRUTH1.yaml'
    base = ['synth', '--subject', '2402', '--effect', 'none', '--protocol', 'short']
    args = [*base, '--seed', '2402', '--out', str(first), '--truth', str(truth1)]
    assert cli.main(args) == 0
    truth = _subject_with_dorsum(load_yaml(truth1.read_text()), k_true)
    like = tmp_path / 'LIKE.yaml'
    like.write_text(dump_yaml(truth))
    bag, truth2, anat = tmp_path / 'session', tmp_path / 'TRUTH2.yaml', tmp_path / 'ANAT.yaml'
    args = ['synth', '--like', str(like), '--seed', '2403', '--protocol', 'short']
    args += ['--out', str(bag), '--truth', str(truth2), '--anatomy', str(anat)]
    assert cli.main([*args, '--torque-rate', '200']) == 0
    assert load_yaml(truth2.read_text())['priors'][SUB] == pytest.approx(truth['priors'][SUB])
    like.unlink()
    truth2.unlink()  # the run never reads the truth

    rep = run(
        [bag], tmp_path / 'out', ('--no-sensitivity', '--map', str(mapf), '--anatomy', str(anat))
    )
    assert contract_errors(Path(rep['_out']) / 'report.json') == ''
    # the live node's calibration: the same function of the same map mean, on the shipped
    # network the node loads
    live = overrides_from_map(load_network(default_model_config()), read_map_mean(mapf))
    assert rep['map']['modulus_scales'] == pytest.approx(live, rel=1e-12)
    assert set(live) == {SUB, 'materials.skin_compression.modulus_scale'}
    priors = {p['name']: p for p in rep['priors']}
    sub = priors['subcutaneous_modulus']
    assert sub['measured'] and sub['source'].startswith(f'measured: map {mapf}')
    cv = spread.k_sem_n_per_m / spread.k_mean_n_per_m
    width = math.log(sub['upper'] / sub['lower'])
    assert width == pytest.approx(4 * math.sqrt(math.log1p(cv * cv)) / 0.8, rel=0.25)
    assert sub['lower'] <= sub['fitted_baseline'] <= sub['upper']
    assert not priors['palmar_modulus']['measured'] and not priors['strap_stiffness']['measured']
    md = (Path(rep['_out']) / 'report.md').read_text()
    assert '| subcutaneous_modulus | `' + SUB + '` | measured |' in md
    assert '| palmar_modulus | `materials.palmar_pad_compression.modulus_scale` | fitted |' in md
    # nothing hidden: no effect named, and a report that does not fit proposes what next
    assert rep['outcome'] in ('fits', 'model_form_error') and rep['selected'] == []
    if rep['outcome'] == 'model_form_error':
        ne = rep['next_experiment']
        assert ne['description']
        if 'then' in ne:
            assert f'--map {mapf}' in ne['then'] and f'--anatomy {anat}' in ne['then']
