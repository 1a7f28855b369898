"""The catalogue of physical effects the workflow may name: what each one is, how its
parameters are searched, and the magnitudes used for synthetic data and power.

The physics of each effect lives in the model core (``network.EFFECTS`` gives the
parameters and bounds, ``model.compile_model`` implements them); this module only
describes them for people and for the search.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ..core.network import EFFECTS, Network

EXPLANATIONS: dict[str, str] = {
    'tissue_strain_stiffening': (
        'Soft tissue stiffens sharply beyond a strain (collagen fibres straighten; Silver 2001, '
        "Wu 2007). Beyond `onset_strain` every tissue layer's compressive slope is multiplied "
        'by `ratio`. It shows where tissue is strained most: at high strap pretension and high '
        "moment, where the baseline over-predicts the attachment's rotation (paper §3.1.1)."
    ),
    'co_contraction_thickening': (
        'Muscles co-contract against the applied moment and the palm thickens under the palmar '
        'straps by `gain_m_per_nm` per N m of |moment| (paper §3.1.3). The straps tighten with '
        'the load, so the response stiffens with moment magnitude in both directions, at any '
        'pretension.'
    ),
    'series_compliance': (
        'A compliance in series with every contact (a loose shell, an unmodelled padding layer, '
        'a play in the cuff) of `stiffness_n_per_m`. It softens every site the same way at all '
        'loads, so it adds displacement in proportion to the contact forces, including the '
        'compression set by the pretension itself.'
    ),
    'interface_slip': (
        'The skin slides under the pad when the tangential force exceeds `mu` times the normal '
        'force (Coulomb friction at the interface). It needs tangential load: it appears above '
        'a moment threshold that rises with pretension, and leaves an offset (hysteresis) when '
        'the moment is removed.'
    ),
    'viscoelastic_relaxation': (
        'Tissue relaxes after a load change: a Maxwell branch of `stiffness_ratio` times the '
        'initial normal stiffness relaxing with time constant `tau_s`. It shows soon after '
        'steps, as a response that creeps towards the steady state during a hold.'
    ),
    'strap_elasticity': (
        'The straps stretch more than the webbing estimate: strap stiffness '
        "`stiffness_n_per_m` replaces the baseline's. Under moment the strap units move further "
        'and the attachment rotates more, increasingly so at low pretension where the strap '
        'carries the load.'
    ),
}

#: how each parameter is searched: in log space ('log') or linearly ('lin')
TRANSFORM: dict[str, dict[str, str]] = {
    'tissue_strain_stiffening': {'onset_strain': 'lin', 'ratio': 'log'},
    'co_contraction_thickening': {'gain_m_per_nm': 'lin'},
    'series_compliance': {'stiffness_n_per_m': 'log'},
    'interface_slip': {'mu': 'log'},
    'viscoelastic_relaxation': {'stiffness_ratio': 'lin', 'tau_s': 'log'},
    'strap_elasticity': {'stiffness_n_per_m': 'log'},
}

#: starting values tried before each fit (every combination; the best starts the fit)
STARTS: dict[str, dict[str, tuple[float, ...]]] = {
    # an 'absent' start (ratio 1, gain 0) would win the grid whenever the priors already
    # bent to the baseline, and sits where the effect's gradient may vanish; starts near
    # 'absent' are kept only where the gradient does not vanish there (mu, stiffness)
    'tissue_strain_stiffening': {'onset_strain': (0.12, 0.25, 0.4), 'ratio': (2.0, 3.0, 5.0)},
    'co_contraction_thickening': {'gain_m_per_nm': (0.001, 0.003, 0.006)},
    'series_compliance': {'stiffness_n_per_m': (2.0e3, 5.0e3, 1.5e4, 6.0e4)},
    'interface_slip': {'mu': (0.1, 0.25, 0.5, 0.8)},
    'viscoelastic_relaxation': {'stiffness_ratio': (0.5, 2.0), 'tau_s': (0.15, 0.6, 2.0)},
    'strap_elasticity': {'stiffness_n_per_m': (2.0e3, 5.0e3, 1.0e4, 2.0e4)},
}

#: effects fitted from every start, not only from the grid's best: slip's mu is a
#: threshold. Above the true value the pad sticks and the gradient vanishes, and the
#: baseline's priors, bent to absorb the slip, make every start below it score worse than
#: one that barely slips: on another hand (4300, mu 0.40 hidden) the grid picked 0.8
#: (chi-square 14576, the baseline's) and the fit ended at 0.64 (13576), where the start
#: 0.25 (197276 on the grid) reached 0.394 (568)
EVERY_START = frozenset({'interface_slip'})

#: ranges drawn for hidden effects in synthetic sessions (clearly present, not extreme)
SYNTH_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    'tissue_strain_stiffening': {'onset_strain': (0.15, 0.25), 'ratio': (3.0, 5.0)},
    'co_contraction_thickening': {'gain_m_per_nm': (0.0025, 0.004)},
    'series_compliance': {'stiffness_n_per_m': (8000.0, 20000.0)},
    'interface_slip': {'mu': (0.2, 0.3)},
    'viscoelastic_relaxation': {'stiffness_ratio': (1.0, 2.0), 'tau_s': (0.3, 0.7)},
    'strap_elasticity': {'stiffness_n_per_m': (6000.0, 10000.0)},
}


#: search ranges of the fits, inside the core's bounds: the solver fails (slowly) on
#: near-rigid or near-free extremes that no plausible Maestro fitting reaches
SEARCH: dict[str, dict[str, tuple[float, float]]] = {
    'tissue_strain_stiffening': {'onset_strain': (0.05, 0.5), 'ratio': (1.0, 20.0)},
    'co_contraction_thickening': {'gain_m_per_nm': (0.0, 0.008)},
    'series_compliance': {'stiffness_n_per_m': (1500.0, 6.0e4)},
    'interface_slip': {'mu': (0.1, 1.5)},
    'viscoelastic_relaxation': {'stiffness_ratio': (0.0, 5.0), 'tau_s': (0.05, 5.0)},
    'strap_elasticity': {'stiffness_n_per_m': (1500.0, 6.0e4)},
}


@dataclass(frozen=True)
class Magnitude:
    """A one-parameter family from 'absent' (``off``) to 'strong' (``strong``) for power:
    ``param`` varies (geometrically when ``log``), the others stay at ``fixed``."""

    param: str
    off: float
    strong: float
    log: bool
    fixed: dict[str, float]


MAGNITUDE: dict[str, Magnitude] = {
    'tissue_strain_stiffening': Magnitude('ratio', 1.0, 8.0, True, {'onset_strain': 0.2}),
    'co_contraction_thickening': Magnitude('gain_m_per_nm', 0.0, 0.006, False, {}),
    'series_compliance': Magnitude('stiffness_n_per_m', 1.0e5, 5.0e3, True, {}),
    'interface_slip': Magnitude('mu', 0.8, 0.12, True, {}),
    'viscoelastic_relaxation': Magnitude('stiffness_ratio', 0.0, 3.0, False, {'tau_s': 0.5}),
    'strap_elasticity': Magnitude('stiffness_n_per_m', 2.0e4, 3.0e3, True, {}),
}
# 'strong' lies inside the fit's search range (SEARCH): a magnitude beyond it could never be
# named (the fit would stop at the bound, and a parameter on its bound is never named); and
# it leaves the shipped plate on the hand on 'short' (a softer series compliance than about
# 4 kN/m, or strap than about 2.5 kN/m, turns it over at 3 N and +0.5 N m: runner.turned_over)

#: The weakest magnitudes another hand's own model-form error mimics: at these levels
#: ``plan --subjects 5 --anatomy-sd 0.0005 0.01`` on 'short' found the effect detectable on
#: at most 1 of 5 other hands (on 4 or 5 of 5 at the next level of its grid; docs/gap.md,
#: measured performance). A fit this weak is not named: on 30 nulls of other hands, with their
#: anatomy, series compliance was named at 35 and 42 kN/m and slip at mu 0.83, where no
#: right name had been weaker than 26 kN/m or mu 0.42. No level for relaxation (detectable
#: on 4 of 5 at the weakest tried, ratio 0.45) or stiffening (on at most 1 of 5 at every
#: level on other hands, yet from ratio 1.48 on the shipped hand).
MISMATCH_MIMICS: dict[str, float] = {  # of the parameter of MAGNITUDE
    'interface_slip': 0.602,
    'series_compliance': 3.38e4,
    'strap_elasticity': 1.50e4,
    'co_contraction_thickening': 9.0e-4,
}


def mimicked(effect: str, values: Mapping[str, float]) -> str:
    """Why a fit of ``effect`` (its parameters by name) is no stronger than another
    hand's mismatch mimics (:data:`MISMATCH_MIMICS`); '' when it is stronger."""
    if effect not in MISMATCH_MIMICS:
        return ''
    level, mag = MISMATCH_MIMICS[effect], MAGNITUDE[effect]
    v = float(values[mag.param])
    weak = v <= level if mag.strong > mag.off else v >= level
    return f'{mag.param} {v:.3g}, no stronger than {level:.3g}' if weak else ''


def names() -> tuple[str, ...]:
    return tuple(EFFECTS)


def param_names(effect: str) -> tuple[str, ...]:
    return tuple(EFFECTS[effect])


def bounds(effect: str) -> dict[str, tuple[float, float]]:
    """Search bounds of an effect's parameters (see :data:`SEARCH`)."""
    return dict(SEARCH[effect])


def starts(effect: str) -> list[dict[str, float]]:
    grid = STARTS[effect]
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def switched_on(net: Network, name: str, params: Mapping[str, float]) -> Network:
    """``net`` with effect ``name`` on and ``params`` set (validated by the core)."""
    call: Callable[..., Network] = net.with_effect
    return call(name, enabled=True, **params)
