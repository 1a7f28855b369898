"""Calibrating a network's dorsal tissue to a measured dorsum stiffness map.

An indentation stiffness k [N/m] with a flat probe of equivalent radius a is
k = 2 a E* (flat-punch indentation of a layer much thicker than the contact is
not exact here, but it is the relation the shipped config was tuned with), so
E* = k / (2 a). The dorsal sites' tissue layers are scaled together so that
their series initial modulus h_total / sum(h_i / E_i) equals E*.
"""

from __future__ import annotations

import math
from dataclasses import replace

from .errors import ConfigError
from .network import Network

#: the paper's probe: a 4 mm square base (Sec. 2.3.3) -> radius of the same area [m]
PROBE_RADIUS_M = math.sqrt(0.004 * 0.004 / math.pi)


def dorsal_tissue_modulus(
    net: Network, sites: tuple[str, ...] | None = None
) -> tuple[float, set[str]]:
    """Series initial modulus [Pa] of the tissue layers at the dorsal sites (normal +y in
    the reference frame, or the named sites), and the tissue materials involved."""
    chosen = [s for s in net.sites if (s.name in sites if sites else s.normal[1] > 0.5)]
    if not chosen:
        msg = 'no dorsal sites to calibrate'
        raise ConfigError(msg)
    s = chosen[0]
    layers = [lay for lay in s.normal_layers if net.materials[lay.material].tissue]
    h = sum(lay.thickness_m for lay in layers)
    compliance = sum(lay.thickness_m / net.materials[lay.material].modulus_pa[0] for lay in layers)
    mats = {
        lay.material
        for c in chosen
        for lay in c.normal_layers
        if net.materials[lay.material].tissue
    }
    return h / compliance, mats


def overrides_from_map(
    net: Network, k_dorsum_n_per_m: float, probe_radius_m: float = PROBE_RADIUS_M
) -> dict[str, float]:
    """``compile_model`` overrides that make the dorsal tissue match ``k_dorsum``."""
    e_target = k_dorsum_n_per_m / (2.0 * probe_radius_m)
    e_now, mats = dorsal_tissue_modulus(net)
    scale = e_target / e_now
    return {f'materials.{m}.modulus_scale': scale for m in sorted(mats)}


def compliance_shares(net: Network) -> dict[str, float]:
    """Share of the series compliance ``sum(h_i / E_i)`` of the dorsal tissue layers (at
    the first dorsal site) that each tissue material holds: how a relative change of the
    series modulus maps onto one material's modulus scale."""
    s = next(s for s in net.sites if s.normal[1] > 0.5)
    parts: dict[str, float] = {}
    for lay in s.normal_layers:
        m = net.materials[lay.material]
        if m.tissue:
            parts[m.name] = parts.get(m.name, 0.0) + lay.thickness_m / m.modulus_pa[0]
    total = sum(parts.values())
    return {k: v / total for k, v in parts.items()}


def calibrated(
    net: Network, k_dorsum_n_per_m: float, k_sem_n_per_m: float | None = None, source: str = ''
) -> Network:
    """``net`` with its dorsal tissue calibrated to a dorsum map: each dorsal tissue
    material's moduli scaled by the factor :func:`overrides_from_map` gives (the live
    node's calibration, baked into the network, so ``compile_model(calibrated(net, k))``
    is ``compile_model(net, overrides_from_map(net, k))``).

    With ``k_sem_n_per_m`` (the map's standard error) each prior on one of those
    materials' ``modulus_scale`` becomes a measured one: nominal 1 (the map's mean), its
    range +-2 sd in log (as a prior's range is read elsewhere), the sd the map's
    log-normal sigma ``sqrt(ln(1 + (sem / mean)^2))`` divided by the material's share of
    the series compliance (:func:`compliance_shares`: the change of that material alone
    that moves the series modulus by sigma). ``source`` names the map in the prior.
    """
    ov = overrides_from_map(net, k_dorsum_n_per_m)
    mats = dict(net.materials)
    for path, scale in ov.items():
        m = mats[path.split('.')[1]]
        mats[m.name] = replace(m, modulus_pa=tuple(scale * e for e in m.modulus_pa))
    out = replace(net, materials=mats)
    if k_sem_n_per_m is None:
        return out
    if not (math.isfinite(k_sem_n_per_m) and k_sem_n_per_m >= 0.0):
        msg = f'map standard error {k_sem_n_per_m} N/m is not a non-negative number'
        raise ConfigError(msg)
    cv = k_sem_n_per_m / k_dorsum_n_per_m
    sigma = math.sqrt(math.log1p(cv * cv))
    shares = compliance_shares(net)
    priors = []
    for pr in net.priors:
        name = pr.path.split('.')[1] if pr.path.startswith('materials.') else ''
        if pr.path in ov and shares.get(name, 0.0) > 0.0:
            sd = max(sigma / shares[name], 1e-6)
            note = (
                f'measured: {source or "dorsum map"} (mean {k_dorsum_n_per_m:.0f} N/m, '
                f'sem {k_sem_n_per_m:.0f} N/m; sd {sd:.3f} in log)'
            )
            pr = replace(
                pr, nominal=1.0, lower=math.exp(-2 * sd), upper=math.exp(2 * sd), source=note
            )
        priors.append(pr)
    return replace(out, priors=tuple(priors))
