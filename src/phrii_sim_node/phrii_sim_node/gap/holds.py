"""The holds of a recording (windows between two events, the load constant) and the
creep in them: what relaxation alone of the catalogue makes under a constant load, so a
test that needs no model of the contact law (:mod:`.memory` names relaxation from it;
:mod:`.workflow` fits relaxation only where the recording creeps)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .data import Points

FloatArray = NDArray[np.float64]

#: creep is measured from this time after the step on: a faster transient is damping or
#: the controller settling, not relaxation
CREEP_FROM_S = 0.1
CREEP_EFFECT = 'viscoelastic_relaxation'


def visits(p: Points) -> list[list[int]]:
    """The hold windows of each hold, in time order (a hold: the windows between two
    events, the load constant)."""
    start = np.round(p.t - p.since_step, 6)
    held: dict[float, list[int]] = {}
    for i in range(p.n):
        if p.kind[i] == 'hold':
            held.setdefault(float(start[i]), []).append(i)
    return [sorted(ix, key=lambda i: p.t[i]) for _, ix in sorted(held.items())]


def creep_z(points: list[Points], pred: list[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Per channel: the one-sided z of the creep beyond the model's in the direction of
    the step that began the hold, and the holds it is over. Each hold with two windows
    from :data:`CREEP_FROM_S` on whose step (its first such window against the last window
    before the hold) exceeds 3 standard errors adds its signed creep (last against first
    window, measured minus predicted, in noise units); the sum over sqrt(holds) is
    standard normal when neither creeps."""
    num, n = np.zeros(3), np.zeros(3)
    for p, f in zip(points, pred, strict=True):
        start = p.t - p.since_step
        for v in visits(p):
            w = [i for i in v if p.since_step[i] >= CREEP_FROM_S]
            before = np.flatnonzero(p.t < start[v[0]])
            if len(w) < 2 or not before.size:
                continue
            b = int(before[np.argmax(p.t[before])])
            a, e = w[0], w[-1]
            step = p.y[a] - p.y[b]
            big = np.abs(step) >= 3.0 * np.hypot(p.sigma[a], p.sigma[b])
            creep = ((p.y[e] - p.y[a]) - (f[e] - f[a])) / np.hypot(p.sigma[a], p.sigma[e])
            num += np.where(big, np.sign(step) * creep, 0.0)
            n += big
    return num / np.sqrt(np.maximum(n, 1.0)), n
