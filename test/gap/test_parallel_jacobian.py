"""The Jacobian whose columns are shared between processes is least_squares' own
forward-difference Jacobian: the same steps (at zero, near and at a bound), the same
columns, and a fit through it takes the serial one's path."""

from __future__ import annotations

from typing import Any

import numpy as np
from phrii_sim_node.gap import fit as gfit
from scipy.optimize import least_squares
from scipy.optimize._numdiff import approx_derivative


class _Toy:
    """A smooth residual vector standing in for an Objective (what the Jacobian uses)."""

    def __init__(self) -> None:
        self.runs = 0
        self.t = np.linspace(0.0, 1.0, 40)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.runs += 1
        a, b, c, d = x
        return np.exp(-a * self.t) * np.sin(3 * b * self.t) + c * self.t**2 - np.cos(d) - 0.3


def test_steps_and_columns_are_scipys() -> None:
    lo, hi = np.array([-1.0, 0.0, -2.0, 0.5]), np.array([2.0, 1.0, 2.0, 0.5 + 1e-5])
    toy: Any = _Toy()
    jac = gfit.parallel_jacobian(toy, lo, hi, 3)
    for x in ([0.0, 0.3, -1.5, 0.5 + 5e-6], [1.99999, 1.0, 0.7, 0.5], [-0.4, 0.99995, 2.0, 0.5]):
        xa = np.asarray(x)
        want = approx_derivative(toy, xa, '2-point', gfit.DIFF_STEP, f0=toy(xa), bounds=(lo, hi))
        got = jac(xa)
        assert np.array_equal(got, want), np.max(np.abs(got - want))
    assert toy.runs == 3 * (1 + 4 + 1 + 4)  # scipy f0 and columns, then ours, all counted


def test_a_fit_through_it_ends_where_the_serial_one_does() -> None:
    toy: Any = _Toy()
    lo, hi = np.full(4, -3.0), np.full(4, 3.0)
    y = toy(np.array([0.8, 0.5, 0.2, 1.0]))

    def r(x: np.ndarray) -> np.ndarray:
        return toy(x) - y

    r.runs = 0  # type: ignore[attr-defined]
    kw: dict[str, Any] = {'bounds': (lo, hi), 'x_scale': 'jac', 'diff_step': gfit.DIFF_STEP}
    x0 = np.array([0.1, 0.9, -0.5, 0.3])
    serial = least_squares(r, x0, jac='2-point', **kw)
    shared = least_squares(r, x0, jac=gfit.parallel_jacobian(r, lo, hi, 2), **kw)  # type: ignore[arg-type]
    # the same path; the last digits may differ (another memory order of the Jacobian)
    assert serial.nfev == shared.nfev and np.allclose(serial.x, shared.x, rtol=1e-10, atol=0)
