"""``phrii-design``: bias force and padding stiffness profile for a dorsum interface.

    phrii-design MAP.yaml -o DESIGN.yaml [-c config/design_default.yaml] [--plots DIR]
                 [--force N] [--moment NM] [--weight W] [--samples N] [--seed S]

Reads a dorsum stiffness map (phrii-indentation's format), sweeps bias force x profile gradient x
moment (x force) on the model core's interface network (batched), picks the design on
the pressure / displacement Pareto front by the weight, sizes the padding per point by
Eq. (6), checks the design with the general solver, samples the map's uncertainty, and
writes DESIGN.yaml (loadable by the core: ``design_interface`` is a network) and, with
``--plots``, the figures. Bad input exits non-zero with one line and writes nothing.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError, InputError, SolverError
from ..design.interface import (
    read_padding_profile,
)
from ..design.study import Design, design, plain
from ..io.errors import one_line
from ..io.interrupt import tool_main
from ..io.outdir import check_replaceable, output_folder
from ..io.yamlio import check_writable_dir, dump_yaml, read_yaml, write_text_atomic

PLOTS_OWNS = ('*.png',)  # what --plots holds (an earlier run's folder is replaced whole)

NODE = 'phrii_design'


@dataclass(frozen=True)
class Param:
    """One parameter: type, default, unit, description, valid range (inclusive)."""

    kind: type
    default: Any
    unit: str
    description: str
    lower: float = -math.inf
    upper: float = math.inf


PARAMS: dict[str, Param] = {
    'plate_length_m': Param(
        float, 0.05, 'm', 'rigid plate length L (Maestro metacarpal plate)', 0.005, 0.5
    ),
    'plate_width_m': Param(float, 0.02, 'm', 'plate width across the dorsum', 0.002, 0.2),
    'placement': Param(
        str, 'fit', '', '"fit": stations on equal plate cells; "absolute": as mapped'
    ),
    'cluster_tolerance_m': Param(
        float, 2e-3, 'm', 'points closer than this along an axis share a station / row', 1e-5, 0.05
    ),
    'dorsum_thickness_m': Param(
        float, 0.004, 'm', 'dorsum layer thickness (strain scale)', 1e-4, 0.05
    ),
    'padding_thickness_m': Param(float, 0.005, 'm', 'padding thickness (strain scale)', 1e-4, 0.05),
    'padding_strain': Param(list, [0.0], '1', 'padding strain breakpoints (piecewise-linear foam)'),
    'padding_ratio': Param(list, [1.0], '1', 'padding modulus multiplier per strain segment'),
    'tangential_ratio': Param(
        float, 0.5, '1', 'padding shear stiffness / normal stiffness', 1e-3, 10.0
    ),
    'smoothing_m': Param(float, 5e-6, 'm', 'C1 blend of curve kinks and lift-off', 1e-8, 1e-4),
    'k_eff_mean_n_per_m': Param(
        float,
        0.0,
        'N/m',
        'mean effective stiffness per point (0: half the softest mapped point)',
        0.0,
        1e6,
    ),
    'k_phri_max_n_per_m': Param(
        float, 2.0e4, 'N/m', 'stiffest padding available per point', 1.0, 1e7
    ),
    'profiles': Param(list, ['linear', 'hyperbolic'], '', 'stiffness profiles to sweep'),
    'gradient_max': Param(float, 0.9, '1', 'largest profile gradient 1 - k_edge/k_mid', 0.0, 0.99),
    'gradient_count': Param(int, 19, '', 'gradients swept from 0', 2, 400),
    'bias_min_n': Param(float, 0.1, 'N', 'smallest bias force', 0.0, 1e3),
    'bias_max_n': Param(float, 6.0, 'N', 'largest bias force', 0.0, 1e3),
    'bias_count': Param(int, 60, '', 'bias forces swept', 2, 2000),
    'forces_n': Param(list, [1.0], 'N', 'external normal forces F_L swept'),
    'moments_nm': Param(list, [0.0, 0.01, 0.02, 0.03, 0.04], 'N m', 'external moments M_L swept'),
    'design_force_n': Param(
        float, math.nan, 'N', 'load case of the recommendation (default: the last swept force)'
    ),
    'design_moment_nm': Param(
        float,
        math.nan,
        'N m',
        'load case of the recommendation (default: the largest swept moment)',
    ),
    'reference_bias_n': Param(
        float,
        0.0,
        'N',
        'constant bias of the gradient plots (0: Eq. 4 of the design case)',
        0.0,
        1e3,
    ),
    'pressure_weight': Param(
        float, 0.5, '1', 'weight of peak pressure against displacement', 0.0, 1.0
    ),
    'samples': Param(int, 200, '', 'k_dorsum samples for the peak-pressure spread', 2, 100000),
    'seed': Param(int, 0, '', 'seed of the sampling Generator', 0, 2**32 - 1),
}


def _check(name: str, value: Any) -> Any:
    p = PARAMS[name]
    if p.kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            msg = f'{name}: expected a number [{p.unit}], got {value!r}'
            raise ConfigError(msg)
        value = float(value)
        if not math.isnan(p.default) and not math.isfinite(value):
            msg = f'{name}: expected a finite number, got {value}'
            raise ConfigError(msg)
    elif p.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            msg = f'{name}: expected an integer, got {value!r}'
            raise ConfigError(msg)
    elif p.kind is list:
        if not isinstance(value, list) or not value:
            msg = f'{name}: expected a non-empty list, got {value!r}'
            raise ConfigError(msg)
    elif not isinstance(value, str):
        msg = f'{name}: expected a string, got {value!r}'
        raise ConfigError(msg)
    if p.kind in (float, int) and not math.isnan(value) and not p.lower <= value <= p.upper:
        msg = f'{name}: {value} is outside [{p.lower}, {p.upper}] {p.unit}'.rstrip()
        raise ConfigError(msg)
    return value


def load_params(path: Path | None, overrides: dict[str, Any]) -> dict[str, Any]:
    """Defaults, then ``phrii_design: ros__parameters:`` of ``path``, then ``overrides``."""
    values = {k: p.default for k, p in PARAMS.items()}
    if path is not None:
        doc = read_yaml(path, 'Config')
        section = doc.get(NODE, {}).get('ros__parameters') if isinstance(doc, dict) else None
        if not isinstance(section, dict):
            msg = f'{path}: expected "{NODE}: ros__parameters:" with the parameters'
            raise ConfigError(msg)
        unknown = sorted(set(section) - set(PARAMS))
        if unknown:
            msg = f'{path}: unknown parameter(s) {unknown}'
            raise ConfigError(msg)
        values.update(section)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return {k: _check(k, v) for k, v in values.items()}


def write_outputs(result: Design, out: Path, plots: Path | None) -> list[Path]:
    """Write the plots folder (whole, :func:`..io.outdir.output_folder`) and then
    DESIGN.yaml (atomically)."""
    written: list[Path] = []
    if plots is not None:
        from ..design.plots import write_figures

        with output_folder(plots, PLOTS_OWNS, 'phrii-design --plots') as tmp:
            written += [plots / p.name for p in write_figures(result, tmp)]
    write_text_atomic(out, dump_yaml(plain(result.doc)))
    return [*written, out]


@tool_main('phrii-design')
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='phrii-design', description=__doc__.split('\n\n')[0])
    ap.add_argument('map', type=Path, help='dorsum stiffness map (phrii-indentation output)')
    ap.add_argument('-o', '--output', type=Path, required=True, help='design YAML to write')
    ap.add_argument('-c', '--config', type=Path, help='parameters (phrii_design: ros__parameters)')
    ap.add_argument('--plots', type=Path, help='directory for the figures (PNG)')
    ap.add_argument('--force', type=float, help='design external force F_L [N] (a swept value)')
    ap.add_argument('--moment', type=float, help='design external moment M_L [N m] (a swept value)')
    ap.add_argument('--weight', type=float, help='pressure weight in [0, 1] of the choice')
    ap.add_argument('--samples', type=int, help='k_dorsum samples for the spread')
    ap.add_argument('--seed', type=int, help='seed of the sampling')
    args = ap.parse_args(argv)
    try:
        params = load_params(
            args.config,
            {
                'design_force_n': args.force,
                'design_moment_nm': args.moment,
                'pressure_weight': args.weight,
                'samples': args.samples,
                'seed': args.seed,
            },
        )
        check_writable_dir(args.output.parent)  # before the optimisation, not after it
        if args.plots is not None:
            check_replaceable(args.plots, PLOTS_OWNS, 'phrii-design --plots')
        result = design(args.map, params)
        write_outputs(result, args.output, args.plots)
    except (ConfigError, InputError, SolverError, OSError) as err:
        print(f'phrii-design: {one_line(err)}', file=sys.stderr)
        return 2
    rec, ach = result.doc['recommendation'], result.doc['achieved']
    spread = result.doc['uncertainty']['peak_pressure']
    print(
        f'phrii-design: {rec["profile"]} profile, gradient {rec["gradient"]:.2f}, bias '
        f'{rec["bias_force_n"]:.2f} N: peak pressure {ach["peak_pressure_pa"] / 1e3:.2f} kPa '
        f'(sampled {spread["p05_pa"] / 1e3:.2f}-{spread["p95_pa"] / 1e3:.2f} kPa), '
        f'displacement {ach["displacement_m"] * 1e3:.3f} mm -> {args.output}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())


__all__ = ['PARAMS', 'Design', 'design', 'load_params', 'main', 'read_padding_profile']
