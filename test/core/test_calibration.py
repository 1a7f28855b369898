"""The dorsum-map calibration: one function for the live node and the gap workflow."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core.calibration import (
    PROBE_RADIUS_M,
    calibrated,
    compliance_shares,
    dorsal_tissue_modulus,
    overrides_from_map,
)
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.outputs import estimate
from phrii_sim_node.core.solvers import solve_steady
from phrii_sim_node.io.config import load_network

REPO = Path(__file__).resolve().parents[2]


def test_calibrated_network_is_the_live_nodes_calibration() -> None:
    net = load_network(REPO / 'config' / 'maestro_index.yaml')
    k = 1234.0
    live = compile_model(net, overrides_from_map(net, k))
    gap = compile_model(calibrated(net, k, 50.0))
    # the calibrated network's series dorsal modulus is the map's, k = 2 a E*
    e_star, _ = dorsal_tissue_modulus(calibrated(net, k))
    assert 2.0 * PROBE_RADIUS_M * e_star == pytest.approx(k, rel=1e-12)
    for tq in (-0.5, 0.0, 0.4):
        u = {'pretension:proximal_strap': 4.0, 'pretension:distal_strap': 4.0, 'mcp_torque': tq}
        a = estimate(live, solve_steady(live, live.inputs(u)))
        b = estimate(gap, solve_steady(gap, gap.inputs(u)))
        np.testing.assert_allclose(b.rotation, a.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.normal_force, a.normal_force, rtol=1e-12, atol=1e-12)


def test_measured_prior_width_is_the_maps_standard_error() -> None:
    net = load_network(REPO / 'config' / 'maestro_index.yaml')
    k, sem = 1100.0, 110.0
    out = calibrated(net, k, sem, 'map M.yaml')
    pr = {p.name: p for p in out.priors}
    sub = pr['subcutaneous_modulus']
    share = compliance_shares(net)['subcutaneous_compression']
    assert 0.5 < share < 1.0  # the fat holds most of the dorsal compliance
    sd = math.sqrt(math.log1p((sem / k) ** 2)) / share
    assert sub.nominal == 1.0
    assert math.log(sub.upper) == pytest.approx(2 * sd)
    assert math.log(sub.lower) == pytest.approx(-2 * sd)
    assert sub.source.startswith('measured: map M.yaml')
    # a +sd change of that material alone moves the series modulus by the map's sigma, to
    # first order
    up = calibrated(net, k)
    mats = dict(up.materials)
    m = mats['subcutaneous_compression']
    mats[m.name] = type(m)(**{**m.__dict__, 'modulus_pa': tuple(1.001 * e for e in m.modulus_pa)})
    e0, _ = dorsal_tissue_modulus(up)
    e1, _ = dorsal_tissue_modulus(type(up)(**{**up.__dict__, 'materials': mats}))
    assert math.log(e1 / e0) / math.log(1.001) == pytest.approx(share, rel=1e-3)
    # the priors the map does not measure stay as they were
    assert pr['palmar_modulus'] == next(p for p in net.priors if p.name == 'palmar_modulus')
    with pytest.raises(ConfigError, match='standard error'):
        calibrated(net, k, float('nan'))
