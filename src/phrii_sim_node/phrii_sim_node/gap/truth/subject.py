"""Other subjects: the shipped network document varied beyond its priors by amounts a
hand-anatomy or fitting study calls ordinary (SYNTHETIC; ranges and sources in
docs/gap.md, "Mismatched truths").

The variation is drawn on the YAML document (geometry, layer thicknesses, curve
breakpoints and moduli, bushing stiffness), so the result is an ordinary network the
core parses; none of these quantities is a prior of the analysis model.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core.network import Network, parse_network
from ...io.yamlio import unshared

#: (low, high) multipliers, drawn log-uniformly; see docs/gap.md for the sources
RANGES: dict[str, tuple[float, float]] = {
    'hand_size': (0.9, 1.1),  # hand length SD 5-10% of the mean (Oria 2016; Ibeachu 2011)
    'skin_thickness': (0.8, 1.25),
    'subcutaneous_thickness': (0.6, 1.5),  # dorsal fat laminae: -30..-64% with age
    'palmar_thickness': (0.7, 1.4),
    'padding_thickness': (0.9, 1.1),  # device tolerance (engineering estimate)
    'breakpoint_strain': (0.8, 1.25),  # approximate curve readings (wu2007 shapes)
    'second_slope': (0.7, 1.4),
    'skin_modulus': (0.7, 1.4),
    'bushing_stiffness': (0.7, 1.4),
}
#: plate and strap placement along the bone [m] (fitting a cuff by hand; estimate)
PLACEMENT_M = 0.004

_LAYER_KEY = {
    'skin_compression': 'skin_thickness',
    'subcutaneous_compression': 'subcutaneous_thickness',
    'palmar_pad_compression': 'palmar_thickness',
    'padding_foam': 'padding_thickness',
    'strap_felt': 'padding_thickness',
}


def _draw(rng: np.random.Generator, lo: float, hi: float, spread: float) -> float:
    return float(math.exp(spread * rng.uniform(math.log(lo), math.log(hi))))


def draw_subject(rng: np.random.Generator, spread: float = 1.0) -> dict[str, Any]:
    """Multipliers (see :data:`RANGES`, ``spread`` scales them in log space) and
    placement shifts [m] of one subject."""
    out: dict[str, Any] = {k: _draw(rng, lo, hi, spread) for k, (lo, hi) in RANGES.items()}
    out['shift_m'] = {
        k: float(spread * rng.uniform(-PLACEMENT_M, PLACEMENT_M))
        for k in ('metacarpal_plate', 'phalanx_plate', 'palm_strap', 'finger_strap')
    }
    return out


#: nodes moved with each placement shift (linkage joints n5, n8 only scale)
_MOVES = {'metacarpal_plate': ('n1', 'n2'), 'phalanx_plate': ('n6', 'n7')}


def subject_doc(doc: dict[str, Any], subj: dict[str, Any]) -> dict[str, Any]:
    """The network document of a subject (``doc`` is not changed)."""
    out: dict[str, Any] = unshared(doc)
    size = float(subj['hand_size'])
    site_node = {s['node']: name for name, s in out['sites'].items()}
    for name, node in out['nodes'].items():
        p = [size * float(v) for v in node['position_m']]
        for group, members in _MOVES.items():
            if name in members:
                p[0] += subj['shift_m'][group]
        if site_node.get(name) in ('palm_strap', 'finger_strap'):
            p[0] += subj['shift_m'][site_node[name]]
        node['position_m'] = p
    for site in out['sites'].values():
        site['contact_length_m'] = size * float(site['contact_length_m'])
        for layer in site['normal_layers']:
            key = _LAYER_KEY.get(layer['material'])
            if key is not None:
                layer['thickness_m'] = float(layer['thickness_m']) * float(subj[key])
        for layer in site.get('tangential_layers', []):
            if layer['material'] == 'skin_tension':
                layer['thickness_m'] = float(layer['thickness_m']) * float(subj['skin_thickness'])
    for name, mat in out['materials'].items():
        if not mat.get('tissue', False) or name == 'skin_tension':
            continue
        strain = [float(s) for s in mat['strain']]
        mod = [float(m) for m in mat['modulus_pa']]
        mat['strain'] = [strain[0]] + [s * float(subj['breakpoint_strain']) for s in strain[1:]]
        if len(mod) > 1:
            mod[1:] = [m * float(subj['second_slope']) for m in mod[1:]]
        if name == 'skin_compression':
            mod = [m * float(subj['skin_modulus']) for m in mod]
        mat['modulus_pa'] = mod
    for bu in out.get('bushings', {}).values():
        bu['stiffness_n_per_m'] = float(bu['stiffness_n_per_m']) * float(subj['bushing_stiffness'])
    return out


def subject_network(doc: dict[str, Any], subj: dict[str, Any]) -> Network:
    """The parsed network of a subject (the core validates it)."""
    return parse_network(subject_doc(doc, subj))
