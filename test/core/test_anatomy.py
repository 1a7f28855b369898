"""A subject's measured anatomy (``core.anatomy``): the network scaled to the hand and each
plate and strap placed at its measured centre along its bone, exactly; device dimensions
unchanged; bad files rejected with the field named. The measured anatomy synth writes is
the truth's geometry when its error is 0, and the session does not depend on it."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core.anatomy import (
    Anatomy,
    centres,
    groups,
    parse_anatomy,
    personalise,
    write_geometry,
)
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.core.network import Network, parse_network
from phrii_sim_node.gap.synth import measured_anatomy
from phrii_sim_node.gap.truth.subject import draw_subject, subject_doc
from phrii_sim_node.io.config import load_anatomy, load_network
from phrii_sim_node.io.yamlio import load_yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'maestro_index.yaml'


@pytest.fixture(scope='module')
def net() -> Network:
    return load_network(CONFIG)


def pos(n: Network) -> dict[str, np.ndarray]:
    return {x.name: np.array(x.position_m) for x in n.nodes}


def test_groups_and_centres_are_the_written_coordinates(net: Network) -> None:
    g = groups(net)
    assert g == {
        'metacarpal_plate': ('metacarpal', ('n1', 'n2')),
        'phalanx_plate': ('proximal_phalanx', ('n6', 'n7')),
        'proximal_strap': ('metacarpal', ('n3',)),
        'distal_strap': ('proximal_phalanx', ('n4',)),
    }
    # config/maestro_index.yaml: n1 -52.5, n2 -27.5, n6 17.5, n7 32.5, n3 -40, n4 25 mm
    assert centres(net) == pytest.approx(
        {
            'metacarpal_plate': -0.040,
            'phalanx_plate': 0.025,
            'proximal_strap': -0.040,
            'distal_strap': 0.025,
        },
        abs=1e-15,
    )


def test_scale_and_centres_are_applied_exactly(net: Network) -> None:
    anat = Anatomy(1.08, {'phalanx_plate': 0.0301, 'proximal_strap': -0.0452})
    p = personalise(net, anat)
    before, after = pos(net), pos(p)
    for name in ('n1', 'n2', 'n5', 'n8', 'n4'):  # not placed: only scaled
        assert after[name] == pytest.approx(1.08 * before[name], abs=1e-15)
    # placed nodes move along the bone's x axis, by the same amount, onto the centre
    d6 = after['n6'] - 1.08 * before['n6']
    d7 = after['n7'] - 1.08 * before['n7']
    assert d6 == pytest.approx(d7, abs=1e-15)
    assert d6[1] == 0.0
    assert (after['n6'][0] + after['n7'][0]) / 2 == pytest.approx(0.0301, abs=1e-15)
    assert after['n3'] == pytest.approx([-0.0452, 1.08 * before['n3'][1]], abs=1e-15)
    assert p.bones[1].joint_origin_m == pytest.approx(
        [1.08 * v for v in net.bones[1].joint_origin_m]
    )
    # the device does not scale with the hand
    assert [s.contact_length_m for s in p.sites] == [s.contact_length_m for s in net.sites]
    assert [s.normal_layers for s in p.sites] == [s.normal_layers for s in net.sites]
    assert pos(net)['n6'] == pytest.approx(before['n6'])  # the input is not changed


def test_a_centre_moves_along_a_rotated_bone(net: Network) -> None:
    """With the phalanx at 0.3 rad in the reference pose, its plate moves along the
    rotated bone axis (cos 0.3, sin 0.3), the centre read in the bone's frame."""
    a = 0.3
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    moved = {n.name: rot @ np.array(n.position_m) for n in net.nodes if n.name in ('n6', 'n7')}
    bones = (net.bones[0], replace(net.bones[1], angle_rad=a))
    nodes = tuple(
        replace(n, position_m=tuple(moved[n.name])) if n.name in moved else n for n in net.nodes
    )
    bent = replace(net, bones=bones, nodes=nodes)
    assert centres(bent)['phalanx_plate'] == pytest.approx(0.025, abs=1e-15)
    p = personalise(bent, Anatomy(1.0, {'phalanx_plate': 0.028}))
    d = pos(p)['n6'] - pos(bent)['n6']
    assert d == pytest.approx(0.003 * np.array([math.cos(a), math.sin(a)]), abs=1e-15)
    assert centres(p)['phalanx_plate'] == pytest.approx(0.028, abs=1e-15)


def test_the_network_own_centres_change_nothing(net: Network) -> None:
    p = personalise(net, Anatomy(1.0, centres(net)))
    for k, v in pos(net).items():
        assert pos(p)[k] == pytest.approx(v, abs=1e-15)


def test_geometry_written_into_a_config_parses_back(net: Network) -> None:
    doc = load_yaml(CONFIG.read_text())
    p = personalise(net, Anatomy(0.93, {'metacarpal_plate': -0.037}))
    back = parse_network(write_geometry(doc, p))
    for k, v in pos(p).items():
        assert pos(back)[k] == pytest.approx(v, abs=1e-15)
    assert back.bones == p.bones
    assert load_yaml(CONFIG.read_text()) == doc  # not changed


@pytest.mark.parametrize(
    ('doc', 'needle'),
    [
        ([1, 2], 'expected a mapping'),
        ({'hand_scale': float('nan')}, 'hand_scale: expected a finite number'),
        ({'hand_scale': -1.0}, 'hand_scale: -1.0 is outside'),
        ({'hand_scale': 3.0}, 'hand_scale: 3.0 is outside'),
        ({'centres_m': {'phalanx_plate': 'far'}}, 'centres_m.phalanx_plate: expected'),
        ({'centres_m': [0.02]}, 'centres_m: expected a mapping'),
        ({'sd': {'centre_m': -0.001}}, 'sd.centre_m: -0.001 is outside'),
        ({'sd': {'angle': 0.1}}, 'sd: expected a mapping with'),
        ({'hand_size': 1.0}, "unknown key(s) ['hand_size']"),
        ({'layers': {'subcutaneous_compression': 5.0}}, 'layers.subcutaneous_compression: 5.0'),
        ({'layers': [1.2]}, 'layers: expected a mapping'),
        ({'sd': {'layer': -0.1}}, 'sd.layer: -0.1 is outside'),
    ],
)
def test_bad_anatomy_is_rejected_naming_the_field(doc: object, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_anatomy(doc)
    assert needle in str(err.value)


def test_an_unknown_group_names_the_known(net: Network) -> None:
    with pytest.raises(ConfigError, match=r"unknown group\(s\) \['thumb_plate'\].*distal_strap"):
        personalise(net, Anatomy(1.0, {'thumb_plate': 0.01}))


def test_a_bad_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='Could not read anatomy file'):
        load_anatomy(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('hand_scale: [1.0\n')
    with pytest.raises(ConfigError, match=r'Anatomy file .*bad\.yaml is not valid YAML'):
        load_anatomy(bad)
    bad.write_text('hand_scale: .nan\n')
    with pytest.raises(ConfigError, match=r'anatomy file .*bad\.yaml: hand_scale'):
        load_anatomy(bad)
    good = tmp_path / 'good.yaml'
    good.write_text('hand_scale: 1.02\ncentres_m: {phalanx_plate: 0.026}\nsd: {centre_m: 0.001}\n')
    a = load_anatomy(good)
    assert a == Anatomy(1.02, {'phalanx_plate': 0.026}, 0.0, 0.001)
    assert parse_anatomy(a.as_dict()) == a


def test_measured_anatomy_is_the_truth_geometry_plus_its_error() -> None:
    doc = load_yaml(CONFIG.read_text())
    subj = draw_subject(np.random.default_rng(4))
    truth = parse_network(subject_doc(doc, subj))
    exact = measured_anatomy(truth, subj['hand_size'], 4, 0.0, 0.0)
    assert exact.hand_scale == subj['hand_size']
    assert exact.centres_m == centres(truth)
    # the truth's own placement: the plate centre is the scaled centre plus its shift
    c0 = centres(parse_network(doc))['phalanx_plate']
    assert exact.centres_m['phalanx_plate'] == pytest.approx(
        subj['hand_size'] * c0 + subj['shift_m']['phalanx_plate'], abs=1e-15
    )
    noisy = [measured_anatomy(truth, subj['hand_size'], s, 0.0005, 0.01) for s in range(200)]
    err = np.array([a.centres_m['phalanx_plate'] - exact.centres_m['phalanx_plate'] for a in noisy])
    assert abs(err.mean()) < 3 * 0.0005 / math.sqrt(200)
    assert err.std() == pytest.approx(0.0005, rel=0.15)
    assert measured_anatomy(truth, 1.0, 7, 0.0005, 0.01) == measured_anatomy(
        truth, 1.0, 7, 0.0005, 0.01
    )
    with pytest.raises(ConfigError, match='expected finite numbers >= 0'):
        measured_anatomy(truth, 1.0, 7, -0.001, 0.01)


def test_unmeasured_priors_join_the_network_ones(net: Network) -> None:
    doc = {
        'hand_scale': 1.0,
        'priors': {
            'tissue_thickness': {
                'path': 'sites.*.thickness_scale',
                'lower': 0.7,
                'upper': 1.4,
                'source': 'not measured',
            }
        },
    }
    a = parse_anatomy(doc)
    assert a.priors[0].nominal == 1.0 and parse_anatomy(a.as_dict()) == a
    p = personalise(net, a)
    assert [q.name for q in p.priors] == [q.name for q in net.priors] + ['tissue_thickness']
    with pytest.raises(ConfigError, match=r'priors\.tissue_thickness: missing "path"'):
        parse_anatomy({'priors': {'tissue_thickness': {'lower': 0.7, 'upper': 1.4}}})
    wrong = {'priors': {'t': {'path': 'sites.*.thickness', 'lower': 0.7, 'upper': 1.4}}}
    with pytest.raises(
        ConfigError, match=r'priors: unknown parameter override "sites\.\*\.thickness"'
    ):
        personalise(net, parse_anatomy(wrong))
    same = {
        'priors': {
            'strap_stiffness': {'path': 'sites.*.thickness_scale', 'lower': 0.7, 'upper': 1.4}
        }
    }
    with pytest.raises(ConfigError, match=r"\['strap_stiffness'\] already priors of the network"):
        personalise(net, parse_anatomy(same))


def test_a_draw_of_the_measurement_error() -> None:
    from phrii_sim_node.core.anatomy import perturbed

    a = Anatomy(1.05, {'phalanx_plate': 0.026, 'metacarpal_plate': -0.04}, 0.01, 0.0005)
    assert perturbed(Anatomy(1.05, dict(a.centres_m)), np.random.default_rng(1)) == Anatomy(
        1.05, dict(a.centres_m)
    )  # no stated error: no change
    draws = [perturbed(a, np.random.default_rng(s)) for s in range(400)]
    d = np.array([x.centres_m['phalanx_plate'] - 0.026 for x in draws])
    e = np.array([x.centres_m['metacarpal_plate'] + 0.04 for x in draws])
    assert d.std() == pytest.approx(0.0005, rel=0.15) and abs(np.corrcoef(d, e)[0, 1]) < 0.15
    s = np.array([x.hand_scale / 1.05 - 1.0 for x in draws])
    assert s.std() == pytest.approx(0.01, rel=0.15)
    assert draws[0].priors == a.priors and draws[0].sd_centre_m == a.sd_centre_m


def test_a_measured_layer_is_scaled_at_every_site_and_written_back(net: Network) -> None:
    fat = 'subcutaneous_compression'
    a = parse_anatomy({'layers': {fat: 1.4}, 'sd': {'layer': 0.1}})
    assert parse_anatomy(a.as_dict()) == a
    p = personalise(net, a)
    n_fat = 0
    for before, after in zip(net.sites, p.sites, strict=True):
        for x, y in zip(
            (*before.normal_layers, *before.tangential_layers),
            (*after.normal_layers, *after.tangential_layers),
            strict=True,
        ):
            assert y.thickness_m == (1.4 * x.thickness_m if x.material == fat else x.thickness_m)
            n_fat += x.material == fat
    assert n_fat >= 2  # the dorsal sites of both plates
    doc = load_yaml(CONFIG.read_text())
    assert parse_network(write_geometry(doc, p)).sites == p.sites
    with pytest.raises(ConfigError, match=r"layers: material\(s\) \['bone'\] in no layer"):
        personalise(net, Anatomy(layers={'bone': 1.1}))


def test_a_layer_is_drawn_after_the_rest_with_its_own_error() -> None:
    from phrii_sim_node.core.anatomy import perturbed

    base = Anatomy(1.0, {'metacarpal_plate': -0.04}, 0.01, 0.0005)
    fat = replace(base, layers={'subcutaneous_compression': 1.3}, sd_layer=0.1)
    a = perturbed(base, np.random.default_rng(3))
    b = perturbed(fat, np.random.default_rng(3))
    assert (a.hand_scale, a.centres_m) == (b.hand_scale, b.centres_m)  # the same draws
    draws = [
        perturbed(fat, np.random.default_rng(k)).layers['subcutaneous_compression']
        for k in range(400)
    ]
    assert np.mean(draws) == pytest.approx(1.3, abs=0.02)
    assert np.std(draws) == pytest.approx(0.13, rel=0.15)


def test_uncertain_when_a_draw_would_move_something() -> None:
    from phrii_sim_node.core.anatomy import perturbed

    rng = np.random.default_rng(0)
    layers = {'subcutaneous_compression': 1.3}
    cases = [
        (Anatomy(), False),
        (Anatomy(sd_centre_m=0.001), False),  # no centre measured: nothing to move
        (Anatomy(centres_m={'metacarpal_plate': -0.04}, sd_centre_m=0.001), True),
        (Anatomy(sd_hand_scale=0.01), True),
        (Anatomy(layers=layers), False),
        (Anatomy(layers=layers, sd_layer=0.1), True),  # the layer's error alone
    ]
    for anat, uncertain in cases:
        assert anat.uncertain is uncertain, anat
        assert (perturbed(anat, rng) != anat) is uncertain, anat


def test_every_tissue_layer_measured_is_the_subjects_draw_plus_its_error() -> None:
    from phrii_sim_node.gap.synth import TISSUE, subject_anatomy

    doc = load_yaml(CONFIG.read_text())
    subj = draw_subject(np.random.default_rng(4))
    truth = parse_network(subject_doc(doc, subj))
    exact = subject_anatomy(truth, subj, 4, 0.0, 0.0, sd_layers=0.0)
    assert exact.layers == {m: subj[k] for m, k in TISSUE.items()}
    noisy = subject_anatomy(truth, subj, 4, 0.0005, 0.01, sd_layers=0.1)
    assert noisy.sd_layer == 0.1 and set(noisy.layers) == set(TISSUE)
    fat = subject_anatomy(truth, subj, 4, 0.0005, 0.01, sd_fat=0.1)
    assert set(fat.layers) == {'subcutaneous_compression'}
    # the layers' error is a stream of its own: the centres and scale are drawn the same
    assert (noisy.hand_scale, noisy.centres_m) == (fat.hand_scale, fat.centres_m)
    with pytest.raises(ConfigError, match='not both'):
        subject_anatomy(truth, subj, 4, 0.0005, 0.01, sd_fat=0.1, sd_layers=0.1)
