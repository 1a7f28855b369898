from __future__ import annotations

import math

import numpy as np
import pytest
from phrii_sim_node.core.curves import PiecewiseLinear, ramp, ramp_slope, series, series_damping
from phrii_sim_node.core.errors import ConfigError


def test_linear_series_is_harmonic_sum() -> None:
    c = series([PiecewiseLinear((0.0,), (1000.0,)), PiecewiseLinear((0.0,), (3000.0,))])
    assert c.k == pytest.approx((750.0,))


def test_piecewise_series_matches_deflection_sum() -> None:
    a = PiecewiseLinear((0.0, 0.001, 0.002), (1000.0, 4000.0, 20000.0))
    b = PiecewiseLinear((0.0, 0.003), (2000.0, 8000.0))
    c = series([a, b])
    for force in np.linspace(0.0, 40.0, 81):
        x = a.inverse_at(force) + b.inverse_at(force)
        np.testing.assert_allclose(c.evaluate(np.array([x]))[0], force, rtol=1e-12, atol=1e-12)


def test_smoothing_is_c1_and_exact_outside_blends() -> None:
    w = 1e-4
    c = PiecewiseLinear((0.0, 0.001), (1000.0, 5000.0))
    x = np.linspace(-0.001, 0.003, 40001)
    f = c.evaluate(x, w)
    assert np.all(f[x <= -w] == 0.0)  # lift-off: exactly no force
    far = (np.abs(x) > w) & (np.abs(x - 0.001) > w)
    np.testing.assert_allclose(f[far], c.evaluate(x[far]), atol=1e-12)
    slope = np.gradient(f, x)
    assert np.max(np.abs(np.diff(slope))) < 5000.0 * (x[1] - x[0]) / w * 1.01


def test_odd_curve_is_odd() -> None:
    c = PiecewiseLinear((0.0, 0.4), (1e5, 1.88e7))
    x = np.linspace(-1, 1, 101)
    np.testing.assert_allclose(c.evaluate(x, 0.01, odd=True), -c.evaluate(-x, 0.01, odd=True))


def test_ramp_derivative() -> None:
    u = np.linspace(-2e-3, 2e-3, 1001)
    w = 1e-3
    np.testing.assert_allclose(np.gradient(ramp(u, w), u)[1:-1], ramp_slope(u, w)[1:-1], atol=2e-3)


def test_series_damping() -> None:
    assert series_damping([10.0, 10.0]) == pytest.approx(5.0)
    assert series_damping([10.0, 0.0]) == 0.0


@pytest.mark.parametrize(
    ('x', 'k', 'match'),
    [
        ((0.0, 0.0), (1.0, 2.0), 'ascend'),
        ((0.0,), (1.0, 2.0), 'differ'),
        ((0.0,), (-1.0,), 'non-negative'),
        ((0.0, math.nan), (1.0, 2.0), 'ascend'),
        ((0.0, 0.1), (1.0, math.nan), 'finite'),
        ((0.0,), (math.inf,), 'finite'),
    ],
)
def test_bad_curves(x: tuple[float, ...], k: tuple[float, ...], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        PiecewiseLinear(x, k)
