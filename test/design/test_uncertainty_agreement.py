"""The design tool's sampled peak-pressure spread (sweep.peak_pressure_spread, batched
solves) against the live node's first-order figure (core/uncertainty.py, the general
solver) on the same interface.

On a designed interface Eq. (6) padding equalises the effective stiffness across each
column of points, so the peak pressure sits on two (or more) near-tied points: the max
has no first-order derivative there, and the sampled peak is the max of correlated
values, narrower than any one point's spread. So the comparison is made where first
order applies, per point (the same samples' per-site pressures), and for the peak the
live figure is Clark's approximation of the max of the tied sites' jointly normal
first-order pressures, flagged ``peak_ambiguous``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pytest
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.network import parse_network
from phrii_sim_node.core.outputs import estimate
from phrii_sim_node.core.solvers import solve_steady
from phrii_sim_node.design import batched, sweep
from phrii_sim_node.design import interface as itf
from phrii_sim_node.io import stiffness_map as smio

from .conftest import grid_map

STACK = itf.Stack()
N_SAMPLES = 1000


def point_source(pid: int, kd: float, kp: float, cv: float) -> un.Source:
    """Point ``pid``'s k_dorsum as the design tool samples it (log-normal, the map's std):
    it scales the dorsum layer and, through the series, the padding's shear."""

    def scales(z: float) -> dict[str, float]:
        s = math.exp(z)
        return {
            f'materials.dorsum_{pid}.modulus_scale': s,
            f'materials.shear_{pid}.modulus_scale': s * (kd + kp) / (s * kd + kp),
        }

    sigma = math.sqrt(math.log1p(cv * cv))
    return un.Source(f'map:point_{pid}', un.SourceKind.MAP, sigma, scales)


@dataclass(frozen=True)
class Compared:
    unc: un.Uncertainty  # first order (live node)
    nominal: np.ndarray  # (U,) per-site pressure at the nominal map [Pa]
    site_sd: np.ndarray  # (U,) sampled per-site pressure std [Pa]
    peak_sd: float  # sampled peak-pressure std [Pa]
    n: int


@lru_cache(maxsize=1)
def _compare() -> Compared:
    """The design tool's sampled spread (its peak, and per site from the same samples) and
    the live node's first-order figures on the same interface."""
    rng = np.random.default_rng(7)
    smap = smio.parse_stiffness_map(
        grid_map(np.array([[1400.0], [700.0]]) * rng.uniform(0.9, 1.1, (2, 5)), 0.0)
    )
    plate = itf.plate_from_map(smap, 0.05, 0.02)
    kd = smap.k_mean
    k_std = 0.12 * kd
    kp = sweep.padding(sweep.target_k_eff(plate, 'linear', 0.3, 350.0), kd, 2.0e4).k_phri
    bias, force, moment = 3.0, 1.0, 0.03
    doc = itf.interface_network_doc(plate, kd, kp, STACK)
    model = compile_model(parse_network(doc))
    geom = batched.geometry(model)
    spread = sweep.peak_pressure_spread(
        plate, kd, k_std, kp, STACK, geom, bias, force, moment, N_SAMPLES, seed=5
    )
    s = spread.samples[np.isfinite(spread.samples)]
    assert len(s) == N_SAMPLES
    # the same draws (peak_pressure_spread's: row 0 the nominal, then the samples), solved
    # by the same batched engine for the per-site pressures
    draws = sweep.sample_dorsum(kd, k_std, N_SAMPLES, np.random.default_rng(5))
    loaded = batched.solve(
        geom,
        itf.interface_curves(plate, draws, kp, STACK),
        geom.inputs(
            bias_force=np.full(N_SAMPLES, bias),
            external_force=np.full(N_SAMPLES, force),
            external_moment=np.full(N_SAMPLES, moment),
        ),
    )
    assert loaded.converged.all()
    np.testing.assert_allclose(loaded.peak_pressure, s, rtol=1e-9)

    eq = solve_steady(
        model, model.inputs(bias_force=bias, external_force=force, external_moment=moment)
    )
    est = estimate(model, eq)
    assert math.isclose(est.peak_pressure, spread.nominal, rel_tol=1e-6)
    sources = un.Sources(
        tuple(point_source(plate.ids[i], float(kd[i]), float(kp[i]), 0.12) for i in range(plate.n))
    )
    unc = un.Propagator(model, sources).update(eq, est)
    return Compared(unc, est.pressure, loaded.pressure.std(axis=0), float(s.std()), len(s))


def _se(sd: np.ndarray | float, n: int) -> np.ndarray:
    """Standard error of a sample std: std / sqrt(2 (n - 1))."""
    return np.asarray(sd) / math.sqrt(2.0 * (n - 1))


def test_per_site_pressure_std_matches_the_design_spread() -> None:
    c = _compare()
    fo = c.unc.pressure_std
    on = c.site_sd > 0.0
    assert on.sum() >= 4
    assert not c.unc.site_first_order.any()
    # within 3 standard errors of the sampled std, site by site
    err = np.abs(fo[on] - c.site_sd[on])
    assert (err < 3.0 * _se(c.site_sd[on], c.n)).all(), (fo[on], c.site_sd[on])


def test_peak_on_tied_sites_is_flagged_and_its_std_is_the_max_of_them() -> None:
    """The peak sits on near-tied sites: flagged, and the std of their max (Clark) agrees
    with the sampled peak's std where the top site's own std does not."""
    c = _compare()
    assert c.unc.peak_ambiguous
    top = int(np.argmax(c.nominal))
    se = float(_se(c.peak_sd, c.n))
    assert c.unc.pressure_std[top] > c.peak_sd + 3.0 * se  # one site's std is too wide
    assert abs(c.unc.peak_pressure_std - c.peak_sd) < 3.0 * se, (c.unc.peak_pressure_std, c.peak_sd)


def test_max_std_is_exact_for_two_and_the_one_std_when_clear() -> None:
    # two independent equal normals: std of the max is sqrt(1 - 1/pi) (exact)
    assert un.max_std([0, 1], [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]]) == pytest.approx(
        math.sqrt(1.0 - 1.0 / math.pi), rel=1e-12
    )
    # one far above the others: its own std
    cov = [[4.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 9.0]]
    assert un.max_std([0, 1, 2], [100.0, 0.0, 1.0], cov) == pytest.approx(2.0, rel=1e-9)
    # and against sampling for three correlated, tied normals
    rng = np.random.default_rng(3)
    c3 = np.array([[1.0, 0.5, 0.2], [0.5, 1.0, 0.3], [0.2, 0.3, 1.0]])
    x = rng.multivariate_normal([0.0, 0.1, -0.1], c3, 200_000).max(axis=1)
    assert un.max_std([0, 1, 2], [0.0, 0.1, -0.1], c3.tolist()) == pytest.approx(x.std(), rel=0.02)
