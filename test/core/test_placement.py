"""A plate's placement as an uncertain parameter (``attachments.<name>.shift_m``): the
contact sites move along the bone by exactly the shift and nothing else moves; a prior on
it is additive wherever priors are used (parsing, the gap fit, synth's draw, the Winkler
truth); the live uncertainty leaves it out, and the test says why."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.network import Network, Prior, additive, parse_network
from phrii_sim_node.core.outputs import estimate
from phrii_sim_node.core.solvers import prepare, solve_steady
from phrii_sim_node.gap.fit import prior_params
from phrii_sim_node.gap.synth import draw_priors
from phrii_sim_node.gap.truth.winkler import WinklerTruth
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.yamlio import load_yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'maestro_index.yaml'
PATH = 'attachments.phalanx_plate.shift_m'
PRE = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}


@pytest.fixture(scope='module')
def placed() -> Network:
    """The shipped network with a +-1 mm placement prior on the phalanx plate."""
    net = load_network(CONFIG)
    pr = Prior('phalanx_plate_placement', PATH, 0.0, -0.001, 0.001, 'test')
    return replace(net, priors=(*net.priors, pr))


def test_shift_moves_only_the_plates_pads_along_its_bone(placed: Network) -> None:
    ref = compile_model(placed)
    moved = compile_model(placed, {PATH: 0.003, 'attachments.*.shift_m': 0.001})
    d = (moved.q_ref - ref.q_ref).reshape(-1, 2)
    att = next(a for a in placed.attachments if a.name == 'phalanx_plate')
    pads = {s.node for s in placed.sites} & set(att.nodes)
    other = next(a for a in placed.attachments if a.name == 'metacarpal_plate')
    other_pads = {s.node for s in placed.sites} & set(other.nodes)
    assert pads == {'n6', 'n7'}  # n8, the linkage joint on the plate, stays
    for i, n in enumerate(placed.nodes):
        # the bones lie along x in the reference configuration
        want = 0.004 if n.name in pads else 0.001 if n.name in other_pads else 0.0
        np.testing.assert_allclose(d[i], [want, 0.0], rtol=0, atol=1e-15, err_msg=n.name)
    assert additive(PATH) and not additive('straps.*.stiffness_scale')
    with pytest.raises(ConfigError, match='unknown parameter override'):
        compile_model(placed, {'attachments.no_plate.shift_m': 0.001})


def test_prior_nominal_defaults_to_zero_and_is_linear(placed: Network) -> None:
    doc = load_yaml(CONFIG.read_text())
    doc['priors']['placement'] = {'path': PATH, 'lower': -0.004, 'upper': 0.004}
    net = parse_network(doc)
    pr = next(p for p in net.priors if p.name == 'placement')
    assert pr.nominal == 0.0
    par = next(p for p in prior_params(placed, widen=2.0) if p.path == PATH)
    assert not par.log and (par.lower, par.upper, par.nominal) == (-0.002, 0.002, 0.0)
    scale = next(p for p in prior_params(placed) if p.path.endswith('modulus_scale'))
    assert scale.log
    drawn = [draw_priors(placed, np.random.default_rng(s), 0.6)[PATH] for s in range(200)]
    assert (
        min(drawn) >= -0.0006
        and max(drawn) <= 0.0006
        and min(drawn) < -0.0005 < 0.0005 < max(drawn)
    )


def test_winkler_truth_moves_its_pads() -> None:
    doc = load_yaml(CONFIG.read_text())
    a, b = WinklerTruth(doc, {}, {}), WinklerTruth(doc, {}, {PATH: 0.002})
    ga, gb = (next(g for g in w.regions if g.body == 1) for w in (a, b))
    # absolute spring positions: relative ones plus the plate's reference point
    xa, xb = ga.r[:, 0] + a.ref[1][0], gb.r[:, 0] + b.ref[1][0]
    np.testing.assert_allclose(xb - xa, 0.002, atol=1e-15)
    np.testing.assert_array_equal(
        next(g for g in b.regions if g.body == 0).r, next(g for g in a.regions if g.body == 0).r
    )


def test_live_uncertainty_leaves_a_placement_out_and_why(placed: Network) -> None:
    """The first-order outputs take the plates' reference poses as fixed; a placement moves
    them (at the same state the pose changes), so its prior is not a live source."""
    model = compile_model(placed)
    srcs = un.build_sources(model, un.Settings())
    assert 'prior:phalanx_plate_placement' not in srcs.names
    assert 'prior:subcutaneous_modulus' in srcs.names
    eq = solve_steady(model, model.inputs({**PRE, 'mcp_torque': 0.3}))
    moved = compile_model(placed, {PATH: 0.001})
    same_q = replace(eq, prep=prepare(moved, eq.u), finished=None)
    a, b = estimate(model, eq), estimate(moved, same_q)
    assert np.abs(b.translation - a.translation).max() > 1e-4  # m, at the same q
