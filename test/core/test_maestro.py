"""The shipped Maestro network against what the paper reports (§3.1), as trends."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core.estimator import Estimator
from phrii_sim_node.core.model import ContactState, Model, compile_model
from phrii_sim_node.core.network import Network
from phrii_sim_node.core.outputs import Estimate
from phrii_sim_node.core.solvers import prepare
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

REPO = Path(__file__).resolve().parents[2]
TORQUES = np.linspace(0.05, 0.5, 10)


@pytest.fixture(scope='module')
def net() -> Network:
    return load_network(REPO / 'config' / 'maestro_index.yaml')


def sweep(m: Model, pretension: float, torques: np.ndarray) -> tuple[Estimate, list[Estimate]]:
    """Zero-torque estimate and estimates along a quasi-static torque ramp."""
    e = Estimator(m)
    pre = {'pretension:proximal_strap': pretension, 'pretension:distal_strap': pretension}
    zero = e.step(0.0, m.inputs(pre)).estimate
    return zero, [
        e.step(float(i + 1), m.inputs({**pre, 'mcp_torque': float(t)})).estimate
        for i, t in enumerate(torques)
    ]


def test_angle_grows_with_moment_and_shrinks_with_pretension(net: Network) -> None:
    m = compile_model(net)
    angles = {}
    for pre in (2.0, 5.0, 10.0):
        zero, ests = sweep(m, pre, TORQUES)
        a = np.array([abs(s.rotation[0, 2] - zero.rotation[0, 2]) for s in ests])
        assert np.all(np.diff(a) > 0.0), f'angle not increasing with moment at {pre} N'
        # roughly proportional: a line through the origin explains most of it
        slope = (a @ TORQUES) / (TORQUES @ TORQUES)
        r2 = 1.0 - ((a - slope * TORQUES) ** 2).sum() / (a**2).sum()
        assert r2 > 0.9
        angles[pre] = a
    assert np.all(angles[5.0] < angles[2.0]) and np.all(angles[10.0] < angles[5.0])
    assert 1.0 < np.degrees(angles[5.0][-1]) < 20.0  # a few degrees at 0.5 N m, as in Fig. 11


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_near_site_gains_and_far_site_loses_pressure(net: Network, sign: float) -> None:
    m = compile_model(net)
    near, far = m.site_names.index('mc_near'), m.site_names.index('mc_far')
    zero, ests = sweep(m, 8.0, sign * np.array([0.05, 0.1]))
    dp_near = ests[-1].pressure[near] - zero.pressure[near]
    dp_far = ests[-1].pressure[far] - zero.pressure[far]
    # extension (+): the site nearer the MCP joint gains pressure, the far one loses it;
    # flexion (-) reverses this
    assert sign * dp_near > 0.0 and sign * dp_far < 0.0


def test_enough_torque_lifts_an_end_off_and_contact_returns(net: Network) -> None:
    m = compile_model(net)
    near, far = m.site_names.index('mc_near'), m.site_names.index('mc_far')
    _, ext = sweep(m, 4.0, TORQUES)
    _, flx = sweep(m, 4.0, -TORQUES)
    assert ext[0].state[far] == ContactState.IN_CONTACT
    assert ext[-1].state[far] == ContactState.LIFTED_OFF  # extension: far end lifts
    assert ext[-1].normal_force[far] == 0.0
    assert flx[-1].state[near] == ContactState.LIFTED_OFF  # flexion: the MCP-side end lifts
    # the finger (proximal phalanx) plate: the same pattern (README: the paper reports
    # its MCP-side end lifting under extension; see there for why we differ)
    pp_near, pp_far = m.site_names.index('pp_near'), m.site_names.index('pp_far')
    assert ext[0].state[pp_far] == ContactState.IN_CONTACT
    assert ext[-1].state[pp_far] == ContactState.LIFTED_OFF
    assert ext[-1].state[pp_near] == ContactState.IN_CONTACT
    assert flx[-1].state[pp_near] == ContactState.LIFTED_OFF
    e = Estimator(m)
    pre = {'pretension:proximal_strap': 4.0, 'pretension:distal_strap': 4.0}
    for i, t in enumerate([0.0, 0.5, 0.0]):
        s = e.step(float(i), m.inputs({**pre, 'mcp_torque': t})).estimate
    assert s.state[far] == ContactState.IN_CONTACT  # contact regained on unloading


def linkage_variant(tmp: Path, x8: float = 0.0175) -> Network:
    """The Maestro network with the actuator reaching the finger as a force, not a couple:
    a linkage pushes the phalanx link up (normal to the phalanx) at ``x8`` from the MCP,
    F = torque / x8, and reacts on the grounding link (force at n5 and the rest of the
    torque as a couple); no pin between the links."""
    doc = load_yaml((REPO / 'config' / 'maestro_index.yaml').read_text())
    doc['nodes']['n8']['position_m'] = [x8, 0.03]
    del doc['bushings']
    g = 1.0 / x8
    doc['loads'] = {
        'mcp_torque': {
            'type': 'moment',
            'input': 'mcp_torque',
            'attachments': [{'attachment': 'metacarpal_plate', 'sign': -1.0}],
        },
        'link_on_phalanx': {
            'type': 'force',
            'input': 'mcp_torque',
            'gain': g,
            'node': 'n8',
            'direction': [0.0, 1.0],
            'bone': 'proximal_phalanx',
        },
        'link_on_metacarpal': {
            'type': 'force',
            'input': 'mcp_torque',
            'gain': g,
            'node': 'n5',
            'direction': [0.0, -1.0],
            'bone': 'proximal_phalanx',
        },
    }
    path = tmp / 'linkage.yaml'
    path.write_text(dump_yaml(doc))
    return load_network(path)


def test_which_finger_end_lifts_depends_on_the_actuator_load_path(tmp_path: Path) -> None:
    """§3.1.2 reports the finger plate's MCP-side end lifting under extension. With the
    actuator as a couple (the shipped config) that end is pressed instead (test above);
    with the actuator's torque reaching the finger as a force through a linkage, the
    MCP-side end lifts, while the dorsum keeps §3.1.1's pattern. The paper does not give
    Maestro's linkage, so the shipped config keeps the couple (README)."""
    net = linkage_variant(tmp_path)
    m = compile_model(net)
    assert m.input_names == (
        'mcp_torque',
        'pretension:proximal_strap',
        'pretension:distal_strap',
        'angle:mcp_angle',
    )
    i = {n: m.site_names.index(n) for n in ('mc_near', 'mc_far', 'pp_near', 'pp_far')}
    zero, ext = sweep(m, 5.0, np.array([0.05, 0.1, 0.2]))
    assert zero.state[i['pp_near']] == ContactState.IN_CONTACT
    assert ext[-1].state[i['pp_near']] == ContactState.LIFTED_OFF  # MCP-side finger end
    assert ext[-1].state[i['pp_far']] == ContactState.IN_CONTACT
    # the dorsum as §3.1.1: the MCP-side site gains pressure, the far one loses it
    assert ext[0].pressure[i['mc_near']] > zero.pressure[i['mc_near']]
    assert ext[0].pressure[i['mc_far']] < zero.pressure[i['mc_far']]
    # flexion reverses both
    _, flx = sweep(m, 5.0, np.array([-0.05, -0.1, -0.2]))
    assert flx[0].pressure[i['mc_near']] < zero.pressure[i['mc_near']]
    assert flx[0].pressure[i['mc_far']] > zero.pressure[i['mc_far']]
    assert flx[-1].normal_force[i['pp_near']] > zero.normal_force[i['pp_near']]
    assert flx[-1].normal_force[i['pp_far']] < zero.normal_force[i['pp_far']]
    # the force and the couple together are the commanded torque about the MCP joint:
    # the force's moment arm about the joint origin times F equals the torque
    u = m.inputs({'mcp_torque': 0.2, 'pretension:proximal_strap': 5.0})
    prep = prepare(m, u)
    f_on_8 = prep.force_vec[0]
    assert f_on_8[1] * 0.0175 == pytest.approx(0.2, rel=1e-12)
    np.testing.assert_allclose(prep.force_vec.sum(axis=0), 0.0, atol=1e-12)


def test_stiffer_straps_reduce_displacement(net: Network) -> None:
    angles, trans = [], []
    for k in (2000.0, 1e4, 1e5, 1e6):
        m = compile_model(net.with_effect('strap_elasticity', stiffness_n_per_m=k))
        zero, ests = sweep(m, 5.0, TORQUES[:6])
        angles.append(abs(ests[-1].rotation[0, 2] - zero.rotation[0, 2]))
        trans.append(float(np.linalg.norm(ests[-1].translation[0] - zero.translation[0])))
    assert np.all(np.diff(angles) < 0.0) and np.all(np.diff(trans) < 0.0)


def test_co_contraction_thickening_penalises_stiff_straps(net: Network) -> None:
    """§3.1.3: with the hand thickening under co-contraction, a strap that cannot give
    raises interface pressure; some elasticity lowers it at a small cost in displacement."""
    out = {}
    for thick in (0.0, 0.004):
        for k in (3e4, 1e6):
            n = net.with_effect('strap_elasticity', stiffness_n_per_m=k)
            if thick:
                n = n.with_effect('co_contraction_thickening', gain_m_per_nm=thick)
            zero, ests = sweep(compile_model(n), 5.0, TORQUES[:6])
            out[thick, k] = (
                ests[-1].peak_pressure,
                abs(ests[-1].rotation[0, 2] - zero.rotation[0, 2]),
            )
    gain_plain = out[0.0, 1e6][0] - out[0.0, 3e4][0]
    gain_thick = out[0.004, 1e6][0] - out[0.004, 3e4][0]
    assert gain_thick > gain_plain > 0.0
    assert out[0.004, 3e4][1] < 1.2 * out[0.004, 1e6][1]


def from_rest(m: Model, pretension: float, torque: float) -> tuple[float, float]:
    """(rotation under ``torque`` applied in one step from rest, rotation at rest) of the
    metacarpal plate [deg]; the first is relative to the second, as in Fig. 11."""
    e = Estimator(m)
    pre = {'pretension:proximal_strap': pretension, 'pretension:distal_strap': pretension}
    zero = e.step(0.0, m.inputs(pre)).estimate
    s = e.step(1.0, m.inputs({**pre, 'mcp_torque': torque})).estimate
    return abs(s.angle_deg() - zero.angle_deg()), zero.angle_deg()


def elastic_strap_skin(tmp: Path) -> Network:
    """The shipped network with the palmar straps' skin stretch kept on its elastin
    branch (0.1 MPa, no collagen branch at strain 0.4)."""
    doc = load_yaml((REPO / 'config' / 'maestro_index.yaml').read_text())
    doc['materials']['skin_tension_elastin'] = {
        'strain': [0.0],
        'modulus_pa': [doc['materials']['skin_tension']['modulus_pa'][0]],
        'viscosity_pa_s': doc['materials']['skin_tension']['viscosity_pa_s'],
        'tissue': True,
    }
    for name in ('palm_strap', 'finger_strap'):
        layers = [dict(x) for x in doc['sites'][name]['tangential_layers']]
        layers[0]['material'] = 'skin_tension_elastin'
        doc['sites'][name]['tangential_layers'] = layers
    path = tmp / 'elastin.yaml'
    path.write_text(dump_yaml(doc))
    return load_network(path)


PRETENSIONS = np.arange(2.0, 10.01, 0.5)


def test_pretension_trend_on_a_fine_grid_and_why_flexion_departs(
    net: Network, tmp_path: Path
) -> None:
    """§3.1.1: the angle falls with pretension. On the shipped network it does under
    extension and at small flexion moments; at -0.3 N m it rises from 6 N on (issue 14
    item 6). The cause, shown here: under flexion the palmar straps' skin is stretched
    past its collagen breakpoint (strain 0.4, at 0.8 and 0.6 N), which pins the plate,
    so the angle under load hardly changes with pretension, while the plate's own tilt
    at rest (from the linkage bushing, growing with pretension) has the sign that adds
    to a flexion angle. With the straps' skin kept on its elastin branch, the angle
    falls over the whole grid."""
    m = compile_model(net)
    for torque in (0.5, 0.3, 0.1, -0.1):
        a = [from_rest(m, p, torque)[0] for p in PRETENSIONS]
        assert np.all(np.diff(a) < 0.0), (torque, np.round(a, 3))
    got = [from_rest(m, p, -0.3) for p in PRETENSIONS]
    rel = np.array([g[0] for g in got])
    rest = np.array([g[1] for g in got])
    hi = PRETENSIONS >= 6.0
    assert np.all(np.diff(rel[hi]) > 0.0)  # the departure the issue reports
    assert np.all(np.diff(rest) < 0.0)  # the tilt at rest grows with pretension ...
    loaded = rel + rest  # ... and the angle under load is nearly flat
    assert np.ptp(loaded[hi]) < 0.1 * np.ptp(rest[hi]) + 0.05
    strap = [m.site_names.index(n) for n in ('palm_strap', 'finger_strap')]
    e = Estimator(m)
    pre = {'pretension:proximal_strap': 8.0, 'pretension:distal_strap': 8.0}
    e.step(0.0, m.inputs(pre))
    s = e.step(1.0, m.inputs({**pre, 'mcp_torque': -0.3})).estimate
    assert np.all(np.abs(s.tangential_force[strap]) > 2.0 * 0.8)  # past both breakpoints
    elastin = compile_model(elastic_strap_skin(tmp_path))
    for torque in (0.5, 0.3, 0.1, -0.1, -0.2, -0.3):
        a = [from_rest(elastin, p, torque)[0] for p in PRETENSIONS]
        assert np.all(np.diff(a) < 0.0), (torque, np.round(a, 3))
