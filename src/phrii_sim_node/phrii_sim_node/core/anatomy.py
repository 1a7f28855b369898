"""A subject's measured anatomy applied to a network: the hand's scale and where each
plate and strap sits along its bone, as measured on the subject wearing the device.

Another hand differs from the shipped network most by geometry (docs/gap.md, "Where
another hand's misfit comes from": the plates' placement alone leaves 5.4 sigma of
misfit, hand size 2.2, tissue thicknesses 1.5), and geometry is what an experimenter can
measure with a ruler or the motion capture at rest; a tissue layer's thickness can be
measured by ultrasound. Moduli and curve shapes are not measured here: they stay the
network's (and its priors').

- ``hand_scale`` multiplies every node position and every joint origin (the hand's
  length over the network's). Device dimensions (plate contact lengths, layer
  thicknesses) do not scale.
- ``centres_m`` gives, per *group*, the measured centre along its bone's x axis in the
  bone's reference frame [m]: an attachment's group is its contact-site nodes (the
  plate; linkage joints stay), a strap's group is its anchor nodes off the attachments
  (the palmar side). The group's nodes are moved along that axis so that their mean
  lands there, after scaling. :func:`centres` gives the network's own values.
- ``layers`` gives, per material, the measured thickness of its layers over the
  network's (e.g. ``subcutaneous_compression: 1.3``: the dorsal fat 1.3x as thick), at
  every site; ``sd.layer`` is that measurement's relative standard deviation.
- ``sd`` states the measurement's standard deviations (reported, not fitted).
- ``priors`` (the config's form) are what was *not* measured on this subject, fitted
  within their ranges beside the network's own priors: on another hand the ordinary
  variation of tissue thickness or linkage compliance is otherwise taken up by the
  catalogue's effects (a second effect named after the first: docs/gap.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .errors import ConfigError
from .model import compile_model, reference_bone_poses
from .network import Network, Prior, _num, parse_priors

KEYS = {'hand_scale', 'centres_m', 'layers', 'sd', 'priors', 'synthetic', 'note'}
SD_KEYS = {'hand_scale', 'centre_m', 'layer'}


@dataclass(frozen=True)
class Anatomy:
    hand_scale: float = 1.0
    centres_m: dict[str, float] = field(default_factory=dict)
    sd_hand_scale: float = 0.0
    sd_centre_m: float = 0.0
    synthetic: bool = False
    note: str = ''
    priors: tuple[Prior, ...] = ()
    layers: dict[str, float] = field(default_factory=dict)
    sd_layer: float = 0.0

    @property
    def uncertain(self) -> bool:
        """Some of it has a stated measurement error (:func:`perturbed` moves it)."""
        layered = bool(self.layers) and self.sd_layer > 0
        return self.sd_hand_scale > 0 or (bool(self.centres_m) and self.sd_centre_m > 0) or layered

    def as_dict(self) -> dict[str, Any]:
        """The file's form (``parse_anatomy(a.as_dict()) == a``)."""
        out: dict[str, Any] = {
            'hand_scale': self.hand_scale,
            'centres_m': dict(self.centres_m),
            'sd': {'hand_scale': self.sd_hand_scale, 'centre_m': self.sd_centre_m},
        }
        if self.layers:
            out['layers'] = dict(self.layers)
            out['sd']['layer'] = self.sd_layer
        if self.priors:
            out['priors'] = {p.name: p.as_dict() for p in self.priors}
        if self.synthetic:
            out['synthetic'] = True
        if self.note:
            out['note'] = self.note
        return out


def parse_anatomy(doc: Any) -> Anatomy:
    """Validate a subject file's document (errors name the field)."""
    if not isinstance(doc, dict):
        msg = f'expected a mapping with {sorted(KEYS)}, got {type(doc).__name__}'
        raise ConfigError(msg)
    unknown = set(doc) - KEYS
    if unknown:
        msg = f'unknown key(s) {sorted(unknown)} (known: {sorted(KEYS)})'
        raise ConfigError(msg)
    # a hand half or twice the network's is another network, not a measurement of this one
    scale = _num(doc.get('hand_scale', 1.0), 'hand_scale', 0.5, 2.0)
    centres = doc.get('centres_m', {}) or {}
    if not isinstance(centres, dict):
        msg = f'centres_m: expected a mapping of group name to metres, got {centres!r}'
        raise ConfigError(msg)
    cm = {str(k): _num(v, f'centres_m.{k}', -1.0, 1.0) for k, v in centres.items()}
    sd = doc.get('sd', {}) or {}
    if not isinstance(sd, dict) or set(sd) - SD_KEYS:
        msg = f'sd: expected a mapping with {sorted(SD_KEYS)}, got {sd!r}'
        raise ConfigError(msg)
    layers = doc.get('layers', {}) or {}
    if not isinstance(layers, dict):
        msg = f'layers: expected a mapping of material name to thickness ratio, got {layers!r}'
        raise ConfigError(msg)
    return Anatomy(
        scale,
        cm,
        _num(sd.get('hand_scale', 0.0), 'sd.hand_scale', 0.0, 0.5),
        _num(sd.get('centre_m', 0.0), 'sd.centre_m', 0.0, 0.05),
        bool(doc.get('synthetic', False)),
        str(doc.get('note', '')),
        parse_priors(doc.get('priors', {})),
        # a layer a third or three times the network's is another tissue, not this one's
        {str(k): _num(v, f'layers.{k}', 0.3, 3.0) for k, v in layers.items()},
        _num(sd.get('layer', 0.0), 'sd.layer', 0.0, 0.5),
    )


def groups(net: Network) -> dict[str, tuple[str, tuple[str, ...]]]:
    """Each placeable group: name -> (bone, nodes). Attachments by their contact-site
    nodes; straps by their anchor nodes that are on no attachment (the bone of the site
    there)."""
    site_bone = {s.node: s.bone for s in net.sites}
    out: dict[str, tuple[str, tuple[str, ...]]] = {}
    on_att = {n for a in net.attachments for n in a.nodes}
    for a in net.attachments:
        nodes = tuple(n for n in a.nodes if n in site_bone)
        if nodes:
            out[a.name] = (a.bone, nodes)
    for s in net.straps:
        nodes = tuple(dict.fromkeys(n for seg in s.segments for n in seg if n not in on_att))
        bones = {site_bone.get(n) for n in nodes}
        if nodes and len(bones) == 1 and None not in bones:
            out[s.name] = (str(bones.pop()), nodes)
    return out


def centres(net: Network) -> dict[str, float]:
    """Each group's centre along its bone's x axis, in the bone's reference frame [m]."""
    R, o, bidx = reference_bone_poses(net)
    pos = {n.name: np.asarray(n.position_m, dtype=float) for n in net.nodes}
    out = {}
    for name, (bone, nodes) in groups(net).items():
        b = bidx[bone]
        local = [R[b].T @ (pos[n] - o[b]) for n in nodes]
        out[name] = float(np.mean([p[0] for p in local]))
    return out


def personalise(net: Network, anat: Anatomy) -> Network:
    """The network of the measured subject (``net`` is not changed)."""
    known = groups(net)
    unknown = sorted(set(anat.centres_m) - set(known))
    if unknown:
        msg = f'centres_m: unknown group(s) {unknown} (this network has: {sorted(known)})'
        raise ConfigError(msg)
    used = {lay.material for st in net.sites for lay in st.normal_layers}
    used |= {lay.material for st in net.sites for lay in st.tangential_layers}
    unknown = sorted(set(anat.layers) - used)
    if unknown:
        msg = f'layers: material(s) {unknown} in no layer of this network (it has: {sorted(used)})'
        raise ConfigError(msg)
    clash = sorted({p.name for p in anat.priors} & {p.name for p in net.priors})
    if clash:
        msg = f'priors: {clash} already priors of the network'
        raise ConfigError(msg)
    s = anat.hand_scale
    nodes = {n.name: np.asarray(n.position_m, dtype=float) * s for n in net.nodes}
    # scaling about the origin scales every centre and leaves the bones' rotations
    now = {g: s * c for g, c in centres(net).items()}
    R, _, bidx = reference_bone_poses(net)
    for name, c in anat.centres_m.items():
        bone, members = known[name]
        along = R[bidx[bone]][:, 0]
        for n in members:
            nodes[n] = nodes[n] + (c - now[name]) * along
    out = replace(
        net,
        bones=tuple(
            replace(b, joint_origin_m=tuple(s * v for v in b.joint_origin_m)) for b in net.bones
        ),
        nodes=tuple(replace(n, position_m=tuple(map(float, nodes[n.name]))) for n in net.nodes),
        sites=tuple(_layers_scaled(st, anat.layers) for st in net.sites),
        priors=(*net.priors, *anat.priors),
    )
    try:  # every prior path is one the model knows (the error lists them)
        compile_model(out, {p.path: p.nominal for p in anat.priors})
    except ConfigError as err:
        msg = f'priors: {err}'
        raise ConfigError(msg) from None
    return out


def _layers_scaled(site: Any, layers: dict[str, float]) -> Any:
    """``site`` with the thickness of each layer of a material in ``layers`` scaled."""
    if not layers:
        return site
    return replace(
        site,
        normal_layers=tuple(
            replace(lay, thickness_m=lay.thickness_m * layers.get(lay.material, 1.0))
            for lay in site.normal_layers
        ),
        tangential_layers=tuple(
            replace(lay, thickness_m=lay.thickness_m * layers.get(lay.material, 1.0))
            for lay in site.tangential_layers
        ),
    )


def perturbed(anat: Anatomy, rng: np.random.Generator) -> Anatomy:
    """The anatomy with one draw of its stated measurement error (Gaussian, each centre
    and each layer on its own)."""
    hand_scale = anat.hand_scale * (1.0 + anat.sd_hand_scale * float(rng.standard_normal()))
    centres_m = {
        g: c + anat.sd_centre_m * float(rng.standard_normal()) for g, c in anat.centres_m.items()
    }
    layers = {  # drawn after the rest: without layers, the same draws as before
        m: v * (1.0 + anat.sd_layer * float(rng.standard_normal())) for m, v in anat.layers.items()
    }
    return replace(anat, hand_scale=hand_scale, centres_m=centres_m, layers=layers)


def write_geometry(doc: dict[str, Any], net: Network) -> dict[str, Any]:
    """``doc`` (a network document, not changed) with the node positions, joint origins
    and layer thicknesses of ``net``: a personalised network written as a config."""
    out = dict(doc)
    out['nodes'] = {k: dict(v) for k, v in doc['nodes'].items()}
    for n in net.nodes:
        out['nodes'][n.name]['position_m'] = [float(v) for v in n.position_m]
    out['bones'] = {k: dict(v or {}) for k, v in doc['bones'].items()}
    for b in net.bones:
        if b.parent is not None:
            out['bones'][b.name]['joint_origin_m'] = [float(v) for v in b.joint_origin_m]
    out['sites'] = {k: dict(v) for k, v in doc['sites'].items()}
    for st in net.sites:
        d = out['sites'][st.name]
        thick = {
            'normal_layers': [lay.thickness_m for lay in st.normal_layers],
            'tangential_layers': [lay.thickness_m for lay in st.tangential_layers],
        }
        for key, hs in thick.items():
            d[key] = [{**dict(y), 'thickness_m': float(h)} for y, h in zip(d[key], hs, strict=True)]
    return out
