"""``phrii-design``: bias force and padding stiffness profile for a dorsum interface.

    phrii-design MAP.yaml -o DESIGN.yaml [-c config/design_default.yaml] [--plots DIR]
                 [--force N] [--moment NM] [--weight W] [--samples N] [--seed S]

Reads a dorsum stiffness map (issue 4 format), sweeps bias force x profile gradient x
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

import numpy as np

from ..errors import ConfigError, InputError, SolverError
from ..model import compile_model
from ..network import parse_network
from ..outputs import estimate
from ..solvers import solve_steady
from ..yamlio import dump_yaml, load_yaml, write_text_atomic
from . import analytic, batched, sweep
from .interface import (
    Plate,
    Stack,
    interface_network_doc,
    load_stiffness_map,
    padding_profile_doc,
    plate_from_map,
    read_padding_profile,
)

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
        try:
            doc = load_yaml(path.read_text())
        except OSError as err:
            msg = f'Could not read config {path}: {err.strerror or err}'
            raise ConfigError(msg) from err
        except Exception as err:  # yaml.YAMLError and its scanner errors
            msg = f'Config {path} is not valid YAML: {err}'
            raise ConfigError(msg) from err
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


def _floats(name: str, v: list[Any]) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as err:
        msg = f'{name}: expected numbers, got {v!r}'
        raise ConfigError(msg) from err
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        msg = f'{name}: expected finite numbers, got {v!r}'
        raise ConfigError(msg)
    return a


def _index(values: np.ndarray, target: float, what: str) -> int:
    i = int(np.argmin(np.abs(values - target)))
    if not math.isclose(values[i], target, rel_tol=1e-9, abs_tol=1e-12):
        msg = f'{what} {target} is not among the swept values {values.tolist()}'
        raise InputError(msg)
    return i


@dataclass(frozen=True)
class Design:
    """Everything the tool found; ``doc`` is what DESIGN.yaml holds."""

    doc: dict[str, Any]
    grid: sweep.Sweep
    plate: Plate
    force_index: int
    moment_index: int
    reference_bias_index: int
    choice: sweep.Choice


def design(map_path: Path, params: dict[str, Any]) -> Design:
    """Run the whole design for a map and validated parameters."""
    smap = load_stiffness_map(map_path)
    plate = plate_from_map(
        smap,
        params['plate_length_m'],
        params['plate_width_m'],
        params['placement'],
        cluster_tolerance_m=params['cluster_tolerance_m'],
    )
    stack = Stack(
        params['dorsum_thickness_m'],
        params['padding_thickness_m'],
        params['tangential_ratio'],
        params['smoothing_m'],
        tuple(_floats('padding_strain', params['padding_strain'])),
        tuple(_floats('padding_ratio', params['padding_ratio'])),
    )
    forces = _floats('forces_n', params['forces_n'])
    moments = _floats('moments_nm', params['moments_nm'])
    profiles = tuple(str(p) for p in params['profiles'])
    for p in profiles:
        sweep.profile_shape(p, 0.0, np.zeros(1), 1.0)  # names checked here, once
    if params['bias_max_n'] <= params['bias_min_n']:
        msg = f'bias_max_n {params["bias_max_n"]} must exceed bias_min_n {params["bias_min_n"]}'
        raise ConfigError(msg)
    spec = sweep.SweepSpec(
        bias_n=np.linspace(params['bias_min_n'], params['bias_max_n'], params['bias_count']).round(
            9
        ),
        gradients=np.linspace(0.0, params['gradient_max'], params['gradient_count']).round(9),
        forces_n=forces,
        moments_nm=moments,
        profiles=profiles,
        k_eff_mean_n_per_m=params['k_eff_mean_n_per_m'],
        k_phri_max_n_per_m=params['k_phri_max_n_per_m'],
    )
    kd = smap.k_mean
    geom = batched.geometry(
        compile_model(
            parse_network(interface_network_doc(plate, kd, np.full(plate.n, kd.mean()), stack))
        )
    )
    result = sweep.run_sweep(plate, kd, spec, stack, geom)

    f_design = forces[-1] if math.isnan(params['design_force_n']) else params['design_force_n']
    m_design = (
        moments[int(np.argmax(np.abs(moments)))]
        if math.isnan(params['design_moment_nm'])
        else params['design_moment_nm']
    )
    fi = _index(forces, f_design, 'design_force_n')
    mi = _index(moments, m_design, 'design_moment_nm')
    front = sweep.pareto(result, fi, mi)
    if not front:
        msg = (
            f'infeasible request: no swept bias holds the plate under F_L = {f_design} N, '
            f'M_L = {m_design} N m (raise bias_max_n)'
        )
        raise InputError(msg)
    choice = sweep.weighted_choice(front, params['pressure_weight'])
    pi = profiles.index(choice.profile)
    gi = int(np.argmin(np.abs(spec.gradients - choice.gradient)))
    pad = result.paddings[pi][gi]
    eq4 = float(analytic.optimal_bias(f_design, m_design, plate.length_m))
    ref_bias = params['reference_bias_n'] or max(eq4, spec.bias_n[0])
    rbi = int(np.argmin(np.abs(spec.bias_n - ref_bias)))

    # the recommendation, checked on the general engine (solve_steady) and the batched path
    net_doc = interface_network_doc(plate, kd, pad.k_phri, stack, name='design_interface')
    achieved = _achieved(net_doc, plate, choice.bias_n, f_design, m_design)
    spread = sweep.peak_pressure_spread(
        plate,
        kd,
        smap.k_std,
        pad.k_phri,
        stack,
        geom,
        choice.bias_n,
        f_design,
        m_design,
        params['samples'],
        params['seed'],
    )
    ob = result.optimum_bias()
    eq4_all = analytic.optimal_bias(f_design, moments, plate.length_m)
    doc: dict[str, Any] = {
        'description': (
            'phrii-design recommendation: strap bias force and padding stiffness per '
            'point (SI units; paper §2.3, Eqs. 2-6)'
        ),
        'stiffness_map': str(map_path),
        'load_case': {'external_force_n': float(f_design), 'external_moment_nm': float(m_design)},
        'recommendation': {
            'profile': choice.profile,
            'gradient': choice.gradient,
            'bias_force_n': choice.bias_n,
            'pressure_weight': params['pressure_weight'],
            'k_eff_mean_n_per_m': result.k_eff_mean_n_per_m,
            'k_eff_mid_n_per_m': float(pad.k_eff_target.max()),
            'k_eff_edge_n_per_m': float(pad.k_eff_target.min()),
            'infeasible_points': [plate.ids[i] for i in np.flatnonzero(~pad.feasible)],
            'capped_points': [plate.ids[i] for i in np.flatnonzero(pad.capped)],
        },
        'achieved': achieved,
        'analytic': {
            'eq4_bias_n': eq4,
            'eq3_peak_pressure_pa': _eq3(f_design, max(eq4, 0.0), m_design, plate),
        },
        'uncertainty': {
            'peak_pressure': spread.summary(),
            'method': 'lognormal k_dorsum per point with the map mean and std; '
            'padding as recommended',
        },
        'sweep': {
            'evaluations': result.evaluations,
            'moments_nm': moments.tolist(),
            'optimum_bias_n': {
                'eq4': eq4_all.tolist(),
                'uniform': ob[pi, 0, fi].tolist(),
                'recommended_profile': ob[pi, gi, fi].tolist(),
                'resolution_n': float(spec.bias_n[1] - spec.bias_n[0]),
            },
            'optimal_gradient': {
                'reference_bias_n': float(spec.bias_n[rbi]),
                **{p: result.optimal_gradient(rbi)[k, fi].tolist() for k, p in enumerate(profiles)},
                'bias_free': {
                    p: result.optimal_gradient()[k, fi].tolist() for k, p in enumerate(profiles)
                },
            },
            'pareto_front': [
                {
                    'profile': c.profile,
                    'gradient': c.gradient,
                    'bias_n': c.bias_n,
                    'peak_pressure_pa': c.peak_pressure_pa,
                    'displacement_m': c.displacement_m,
                }
                for c in front
            ],
        },
        'padding_profile': padding_profile_doc(
            plate, kd, pad.k_phri, stack, pad.k_eff_target, pad.k_eff, pad.feasible, pad.reasons
        ),
        'design_interface': net_doc,
    }
    return Design(doc, result, plate, fi, mi, rbi, choice)


def _eq3(force: float, bias: float, moment: float, plate: Plate) -> float | None:
    try:
        return float(analytic.peak_pressure(force, bias, moment, plate.length_m, plate.width_m))
    except InputError:
        return None


def _achieved(
    net_doc: dict[str, Any], plate: Plate, bias: float, force: float, moment: float
) -> dict[str, Any]:
    """Peak pressure and displacement of the design on the general solver."""
    model = compile_model(parse_network(net_doc))
    loaded = estimate(
        model,
        solve_steady(
            model, model.inputs(bias_force=bias, external_force=force, external_moment=moment)
        ),
    )
    alone = estimate(model, solve_steady(model, model.inputs(bias_force=bias)))
    ends = sweep.end_points(plate)
    disp = []
    for est in (loaded, alone):
        rot = batched.rotation_matrix(est.rotation[:1])[0]
        cen = _centroid(model)
        disp.append(est.translation[0][:, None] + (rot - np.eye(3)) @ (ends - cen).T)
    d = float(np.linalg.norm(disp[0] - disp[1], axis=0).max())
    return {
        'solver': 'phrii_sim_node.solvers.solve_steady',
        'peak_pressure_pa': loaded.peak_pressure,
        'displacement_m': d,
        'rotation_rad': float(loaded.rotation[0, 2]),
        'points_lifted_off': int((loaded.normal_force == 0.0).sum()),
        'tipped': bool(sweep.tipped(plate, loaded.normal_force[None])[0]),
        'pressure_pa': {pid: float(p) for pid, p in zip(plate.ids, loaded.pressure, strict=True)},
    }


def _centroid(model: Any) -> np.ndarray:
    pos = model.q_ref.reshape(-1, 3)
    return np.asarray(pos[model.attachment_nodes[0]].mean(axis=0))


def plain(v: Any) -> Any:
    """YAML-safe copy: numpy scalars and arrays to Python numbers and lists, NaN to None."""
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [plain(x) for x in v]
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return None if math.isnan(v) else float(v)
    return v


def write_outputs(result: Design, out: Path, plots: Path | None) -> list[Path]:
    """Write the plots (each atomically) and then DESIGN.yaml (atomically)."""
    written = []
    if plots is not None:
        from .plots import write_figures

        written += write_figures(result, plots)
    write_text_atomic(out, dump_yaml(plain(result.doc)))
    return [*written, out]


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
        result = design(args.map, params)
        write_outputs(result, args.output, args.plots)
    except (ConfigError, InputError, SolverError) as err:
        print('phrii-design: ' + ' '.join(str(err).split()), file=sys.stderr)  # one line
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
