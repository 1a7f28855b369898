"""Smoothed piecewise-linear force curves and their series combination (paper §2.1.3).

A curve is a piecewise-linear function of deflection with slopes ``k[j]`` on
``[x[j], x[j+1])``, written as a sum of ramps so it can be smoothed: each kink is
replaced by a quadratic blend of half-width ``w``, which keeps the curve C1 and
leaves it exactly linear (and exactly zero before the first kink of a one-sided
curve) outside the blends. One-sided curves model contact (zero force for
``x <= x[0] - w``: lift-off); odd curves model tangential elements.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError

FloatArray = NDArray[np.float64]


#: arrays from this size on (a batch of configurations) are evaluated as ``max(u, 0)``
#: patched inside the blend, where few of their entries fall: the same values as the
#: closed form (bit for bit), without its passes over every entry
BATCH_SIZE = 4096


def _band(u: FloatArray, w: float | FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Where ``u`` lies inside the blend ``|u| <= w`` (mask), and there the blend's slope
    ``s = (u + w) / 2w`` (at most 1, as the closed form clips it) and its half-width."""
    band = np.less_equal(np.abs(u), w)
    wb = np.broadcast_to(w, band.shape)[band] if np.ndim(w) else w
    return band, np.minimum((u[band] + wb) * (0.5 / wb), 1.0), np.asarray(wb)


def ramp(u: FloatArray, w: float | FloatArray) -> FloatArray:
    """C1 ramp: 0 for u <= -w, (u + w)^2 / 4w inside, u for u >= w (w >= 0)."""
    if np.isscalar(w) and w == 0.0:
        return np.maximum(u, 0.0)
    if np.size(u) >= BATCH_SIZE:
        f = np.maximum(u, 0.0)
        band, s, wb = _band(u, w)
        if band.any():
            f[band] = wb * s * s
        return np.asarray(f)
    s = np.clip((u + w) * (0.5 / w), 0.0, 1.0)
    return np.asarray(np.where(u > w, u, w * s * s))


def ramp_slope(u: FloatArray, w: float | FloatArray) -> FloatArray:
    """Derivative of :func:`ramp` (0 to 1)."""
    if np.isscalar(w) and w == 0.0:
        return np.asarray((u > 0.0).astype(np.float64))
    if np.size(u) >= BATCH_SIZE:
        g = np.greater(u, 0.0).astype(np.float64)
        band, s, _ = _band(u, w)
        if band.any():
            g[band] = s
        return np.asarray(g)
    return np.asarray(np.clip((u + w) * (0.5 / w), 0.0, 1.0))


def ramp_both(u: FloatArray, w: float) -> tuple[FloatArray, FloatArray]:
    """:func:`ramp` and :func:`ramp_slope` in one pass (w > 0)."""
    if np.size(u) >= BATCH_SIZE:
        return ramp(u, w), ramp_slope(u, w)
    s = np.clip((u + w) * (0.5 / w), 0.0, 1.0)
    return np.where(u > w, u, w * s * s), s


@dataclass(frozen=True)
class PiecewiseLinear:
    """Piecewise-linear curve F(x): breakpoints ``x`` (ascending, x[0] first kink) and
    slopes ``k`` (same length; k[j] holds from x[j] on). Units follow the use:
    stress-strain [Pa, 1] for materials, force-deflection [N, m] for elements.
    """

    x: tuple[float, ...]
    k: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.x) != len(self.k) or not self.x:
            msg = f'breakpoints and slopes differ in length: {self.x} vs {self.k}'
            raise ConfigError(msg)
        # plain comparisons: a model is compiled once per fit evaluation, each with some
        # 70 curves (NaN fails `0 <= v`)
        x = self.x
        for j in range(1, len(x)):
            if not x[j] > x[j - 1]:
                msg = f'breakpoints must ascend: {self.x}'
                raise ConfigError(msg)
        for v in self.k:
            if not 0.0 <= v < math.inf:
                msg = f'slopes must be finite and non-negative: {self.k}'
                raise ConfigError(msg)

    def scaled(self, x_scale: float, y_scale: float) -> PiecewiseLinear:
        """Curve G(x) = y_scale * F(x / x_scale): e.g. strain -> deflection, stress -> force."""
        return PiecewiseLinear(
            tuple(v * x_scale for v in self.x), tuple(v * y_scale / x_scale for v in self.k)
        )

    def value_at_kinks(self) -> FloatArray:
        """F at each breakpoint of the unsmoothed curve (F(x[0]) = 0)."""
        f = [0.0]
        for j in range(1, len(self.x)):
            f.append(f[-1] + self.k[j - 1] * (self.x[j] - self.x[j - 1]))
        return np.asarray(f)

    def inverse_at(self, force: float) -> float:
        """Deflection x >= x[0] at which the unsmoothed curve reaches ``force`` >= 0."""
        f = self.value_at_kinks()
        j = int(np.searchsorted(f, force, side='right')) - 1
        j = max(j, 0)
        if self.k[j] == 0.0:
            return self.x[j]
        return float(self.x[j] + (force - f[j]) / self.k[j])

    def evaluate(self, x: FloatArray, w: float = 0.0, odd: bool = False) -> FloatArray:
        """Smoothed value at ``x`` (one-sided, or odd about 0 with a linear first slope)."""
        dk = np.diff(np.asarray(self.k), prepend=0.0)
        xs = np.asarray(self.x)
        if odd:
            out = self.k[0] * x
            for j in range(1, len(xs)):
                out = out + dk[j] * (ramp(x - xs[j], w) - ramp(-x - xs[j], w))
            return np.asarray(out)
        return np.asarray(sum(dk[j] * ramp(x - xs[j], w) for j in range(len(xs))))


def series(curves: list[PiecewiseLinear]) -> PiecewiseLinear:
    """Exact series combination of one-sided force-deflection curves starting at 0.

    Elements in series carry the same force, and their deflections add: x(F) =
    sum_i x_i(F). Each x_i(F) is piecewise linear in F, so the sum is too, with
    kinks at the union of the elements' kink forces; the combined curve F(x) is
    returned (paper §2.1.2: elastic parts combined in series).
    """
    return _series(tuple(curves))


@functools.lru_cache(maxsize=4096)
def _series(curves: tuple[PiecewiseLinear, ...]) -> PiecewiseLinear:
    # memoised: a fit's finite differences move one parameter at a time, so most of a
    # network's chains recur (plain floats: the same operations as value_at_kinks and
    # inverse_at, so the same curve bit for bit)
    if not curves:
        msg = 'series() needs at least one element'
        raise ConfigError(msg)
    for c in curves:
        if c.x[0] != 0.0:
            msg = f'series elements must start at zero deflection, got x[0] = {c.x[0]}'
            raise ConfigError(msg)
        if c.k[0] <= 0.0:
            msg = 'series elements need a positive initial stiffness'
            raise ConfigError(msg)
    at_kinks: list[list[float]] = []
    for c in curves:
        fc = [0.0]
        for j in range(1, len(c.x)):
            fc.append(fc[-1] + c.k[j - 1] * (c.x[j] - c.x[j - 1]))
        at_kinks.append(fc)
    forces = sorted({f for fk in at_kinks for f in fk})
    # kinks of different elements that coincide (to rounding) are one kink
    kink_forces = [forces[0]]
    for f in forces[1:]:
        if f - kink_forces[-1] > 1e-12 * max(1.0, abs(f)):
            kink_forces.append(f)
    xs, ks = [], []
    for f in kink_forces:
        x, compliance = 0.0, 0.0
        for c, fk in zip(curves, at_kinks, strict=True):
            j = max(bisect.bisect_right(fk, f) - 1, 0)
            x += c.x[j] if c.k[j] == 0.0 else c.x[j] + (f - fk[j]) / c.k[j]
            # slope after each kink: 1 / sum of compliances of the segments just above it
            compliance += 1.0 / c.k[j] if c.k[j] > 0 else math.inf
        xs.append(x)
        ks.append(0.0 if not math.isfinite(compliance) else 1.0 / compliance)
    return PiecewiseLinear(tuple(xs), tuple(ks))


def series_damping(c: list[float]) -> float:
    """Dashpots in series: 1/c = sum 1/c_i; a zero dashpot makes the chain undamped."""
    if any(v <= 0.0 for v in c):
        return 0.0
    return 1.0 / sum(1.0 / v for v in c)
