"""Measured sessions as evaluation points: relative pose from motion capture, the clock
offset between mocap and controller, the noise, and windows chosen per condition.

The measured relative displacement is the attachment's pose relative to the hand's
(both ``PoseStamped`` in the world). Motion capture runs on its own clock, so its
offset from the controller is estimated from the data (:func:`estimate_time_offset`).
Evaluation points are short windows of mocap samples, chosen from the torque and
tension signals alone (the protocol is not needed): soon after each step (where
relaxation shows), mid-hold, late in the hold (plateau), and along ramps. Each window's
value is a trimmed mean, and its noise comes from the scatter of the samples inside the
windows, corrected for their correlation (:func:`noise_of_windows`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..io import session as ses
from ..io.errors import BagError
from .errors import DataError

FloatArray = NDArray[np.float64]

#: torque change between successive samples that counts as a step [N m]
STEP_N_M = 0.01
#: tension change that starts a new segment [N]
TENSION_STEP_N = 0.05
#: torque range over an interval that makes it a ramp [N m]
RAMP_RANGE_N_M = 0.02
#: mocap-to-controller clock offsets searched [s]
OFFSET_SEARCH_S = 0.05
#: fraction trimmed from each end of a window before averaging
TRIM = 0.2
#: windows with at least this many samples give the variance of a window mean
LONG_WINDOW = 16
#: fewest mocap samples in a window
MIN_SAMPLES = 3
#: model steps along ramps and (with relaxation) in holds [s]
RAMP_DT_S = 0.02
HOLD_DT_S = 0.05
#: every how many motion-capture instants the model steps along ramps
RAMP_EVERY = 4
#: longest model step of a relaxing model, as a whole number of motion-capture periods [s]
RELAX_DT_S = 0.02


@dataclass(frozen=True)
class Relative:
    """Attachment relative to hand, in the hand frame: ``y`` (m, 3) rotation about z [rad],
    x and y [m], at mocap stamps ``t`` (m,) [s]."""

    t: FloatArray
    y: FloatArray


@dataclass(frozen=True)
class Points:
    """Evaluation points of one session (n of them).

    ``t`` (n,) controller time [s]; ``y`` (n, 3) measured window means; ``sigma`` (n, 3)
    their standard errors; ``torque`` [N m], ``pretension`` [N] (mean over straps),
    ``since_step`` [s], ``rate`` [N m/s], ``kind`` ('hold' or 'ramp') per point;
    ``events`` (k,) controller times of steps and tension changes [s].
    """

    name: str
    t: FloatArray
    y: FloatArray
    sigma: FloatArray
    torque: FloatArray
    pretension: FloatArray
    since_step: FloatArray
    rate: FloatArray
    kind: tuple[str, ...]
    events: FloatArray
    ramps: FloatArray  # (r, 2) controller-time intervals with a moving torque [s]
    time_offset: float
    noise_raw: FloatArray  # (3,) per-sample noise of each channel
    sample_dt: float = 0.01  # motion-capture sample period [s]
    #: motion-capture instants on the controller clock [s] (the estimator's steps)
    mocap_t: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return len(self.t)


def _rotmats(q: FloatArray) -> FloatArray:
    """(m, 3, 3) rotation matrices of quaternions (m, 4) xyzw (normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def relative_pose(hand: ses.Mocap, attachment: ses.Mocap) -> Relative:
    """Attachment pose in the hand frame at the attachment's stamps (hand interpolated)."""
    if len(hand.t) < 2 or len(attachment.t) < 2:
        msg = 'motion capture has fewer than two samples on /mocap/hand or /mocap/attachment'
        raise DataError(msg)
    qh = hand.quat.copy()
    flip = np.cumsum(np.r_[0, (np.sum(qh[1:] * qh[:-1], axis=1) < 0).astype(int)]) % 2 == 1
    qh[flip] *= -1.0
    t = attachment.t
    ph = np.stack([np.interp(t, hand.t, hand.position[:, k]) for k in range(3)], axis=1)
    qi = np.stack([np.interp(t, hand.t, qh[:, k]) for k in range(4)], axis=1)
    r_h = _rotmats(qi)
    r_a = _rotmats(attachment.quat)
    r_rel = np.einsum('mji,mjk->mik', r_h, r_a)
    prel = np.einsum('mji,mj->mi', r_h, attachment.position - ph)
    angle = np.arctan2(r_rel[:, 1, 0], r_rel[:, 0, 0])
    return Relative(t.copy(), np.stack([angle, prel[:, 0], prel[:, 1]], axis=1))


def read_measured(path: str | Path) -> tuple[ses.Session, Relative]:
    """Read a session bag with motion capture; one DataError for anything unusable."""
    try:
        sess = ses.read_session(path, mocap=True)
    except BagError as err:
        raise DataError(str(err)) from err
    s = sess.schedule
    assert sess.hand is not None and sess.attachment is not None
    checks = {
        '/maestro/mcp_torque': s.torque,
        '/maestro/strap_tension': s.tension,
        '/mocap/hand': np.c_[sess.hand.position, sess.hand.quat],
        '/mocap/attachment': np.c_[sess.attachment.position, sess.attachment.quat],
    }
    for topic, arr in checks.items():
        if arr.size == 0:
            msg = f'bag {path}: {topic} has no messages'
            raise DataError(msg)
        if not np.all(np.isfinite(arr)):
            msg = f'bag {path}: {topic} contains NaN or infinite values'
            raise DataError(msg)
    for topic, mc in (('/mocap/hand', sess.hand), ('/mocap/attachment', sess.attachment)):
        if np.any(np.diff(mc.t) < 0):
            msg = f'bag {path}: header stamps on {topic} go backwards'
            raise DataError(msg)
        if np.any(np.linalg.norm(mc.quat, axis=1) < 0.5):
            msg = f'bag {path}: {topic} has degenerate orientation quaternions'
            raise DataError(msg)
    return sess, relative_pose(sess.hand, sess.attachment)


def _torque_at(sched: ses.Schedule, t: FloatArray) -> FloatArray:
    return np.asarray(np.interp(t, sched.t_torque, sched.torque))


def _pretension_at(sched: ses.Schedule, t: FloatArray) -> FloatArray:
    k = np.clip(np.searchsorted(sched.t_tension, t, side='right') - 1, 0, len(sched.t_tension) - 1)
    return np.asarray(sched.tension[k].mean(axis=1))


def estimate_time_offset(sched: ses.Schedule, rel: Relative) -> float:
    """Offset [s] of mocap stamps after controller stamps: the shift that best explains
    the measured rotation as a smooth function of torque at each pretension."""
    pre = _pretension_at(sched, rel.t)
    levels = np.unique(np.round(pre, 2))
    y = rel.y[:, 0]
    grid = np.arange(-OFFSET_SEARCH_S, OFFSET_SEARCH_S + 1e-9, 5e-4)
    cost = np.zeros(len(grid))
    rounded = np.round(pre, 2)
    sels = [rounded == lv for lv in levels if np.sum(rounded == lv) >= 10]
    for g, d in enumerate(grid):
        tau = _torque_at(sched, rel.t - d)
        for sel in sels:
            x, ys = tau[sel], y[sel]
            basis = np.stack([np.ones_like(x), x, x * np.abs(x), x**2, x**3, np.abs(x)])
            # the fit's residual sum of squares from the normal equations (one lstsq per
            # level and shift took 4 s on a 136 s session)
            gram, rhs = basis @ basis.T, basis @ ys
            coef, *_ = np.linalg.lstsq(gram, rhs, rcond=1e-12)
            cost[g] += float(ys @ ys - rhs @ coef)
    return float(grid[int(np.argmin(cost))])


def segment_events(sched: ses.Schedule) -> FloatArray:
    """Controller times [s] of torque steps and tension changes (sorted)."""
    jumps = np.flatnonzero(np.abs(np.diff(sched.torque)) > STEP_N_M)
    ev = list(sched.t_torque[jumps + 1])
    if len(sched.t_tension) > 1:
        tj = np.flatnonzero(np.abs(np.diff(sched.tension, axis=0)).max(axis=1) > TENSION_STEP_N)
        ev += list(sched.t_tension[tj + 1])
    ev_arr = np.sort(np.asarray(ev, dtype=float))
    if ev_arr.size:  # a step spread over a few samples is one event
        keep = np.r_[True, np.diff(ev_arr) > 0.01]
        ev_arr = ev_arr[keep]
    return ev_arr


def _windows(a: float, b: float, is_ramp: bool) -> list[tuple[float, float]]:
    """Windows (controller time) inside the interval [a, b] between events."""
    d = b - a
    out: list[tuple[float, float]] = []
    if is_ramp:
        for c in np.arange(a + 0.1, b - 0.05, 0.2):
            out.append((c - 0.03, c + 0.03))
        return out
    late = (b - 0.22, b - 0.02) if d >= 0.4 else None
    for c in (0.045, 0.17, 0.45, 1.2, 3.0, 8.0):
        h = max(0.02, 0.25 * c)
        if a + c + h < (late[0] - 0.03 if late else b - 0.02):
            out.append((a + c - h, a + c + h))
    if late:
        out.append(late)
    return out


def _trimmed(y: FloatArray) -> FloatArray:
    """(k,) mean of each column of ``y`` (n, k) with the lowest and highest :data:`TRIM`
    of its values left out: ``scipy.stats.trim_mean(y, TRIM, axis=0)`` step for step (the
    same partition and the same summation order, so the same bits; tested), without
    importing scipy.stats (half a second of every run's start)."""
    a = np.moveaxis(np.asarray(y, dtype=float), 0, -1)
    n = a.shape[-1]
    lo = int(TRIM * n)
    part = np.partition(a, (lo, n - lo - 1), -1)
    return np.asarray(np.mean(part[..., lo : n - lo], axis=-1))


def noise_of_windows(
    y_windows: list[FloatArray], t_windows: list[FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """Per-sample noise (3,) of each channel from the scatter about a line in each window
    (robust), and the variance factor (3,) of a window mean over white noise of that
    size (correlated marker jitter), from the difference of the two halves' means in the
    long windows: for a mean over h samples, E[(m1 - m2)^2] = 2 factor sigma^2 / h."""
    res: list[FloatArray] = []
    ratios: list[FloatArray] = []
    for yw, tw in zip(y_windows, t_windows, strict=True):
        if len(tw) < 6:
            continue
        basis = np.stack([np.ones_like(tw), tw - tw.mean()], axis=1)
        coef, *_ = np.linalg.lstsq(basis, yw, rcond=None)
        r = (yw - basis @ coef) * math.sqrt(len(tw) / (len(tw) - 2))
        res.append(r)
        if len(tw) >= LONG_WINDOW:
            h = len(tw) // 2
            d = _trimmed(yw[:h]) - _trimmed(yw[h : 2 * h])
            ratios.append(d * d * h / 2.0)
    if not res:
        msg = 'too few motion-capture samples inside the holds to estimate the noise'
        raise DataError(msg)
    allr = np.concatenate(res)
    sigma = 1.4826 * np.median(np.abs(allr - np.median(allr, axis=0)), axis=0)
    sigma = np.maximum(sigma, 1e-12)
    if len(ratios) < 4:
        return sigma, np.ones(3)
    factor = np.mean(np.stack(ratios), axis=0) / sigma**2
    return sigma, np.clip(factor, 1.0, 20.0)


def make_points(
    sched: ses.Schedule, rel: Relative, name: str = 'session', time_offset: float | None = None
) -> Points:
    """Evaluation points of a session (see the module docstring)."""
    if not np.all(np.isfinite(rel.y)):
        msg = f'{name}: relative pose is not finite'
        raise DataError(msg)
    offset = estimate_time_offset(sched, rel) if time_offset is None else time_offset
    tc = rel.t - offset  # mocap samples on the controller clock
    events = segment_events(sched)
    t0 = max(float(sched.t_torque[0]), float(tc[0]))
    t1 = min(float(sched.t_torque[-1]), float(tc[-1]))
    bounds = np.r_[t0, events[(events > t0) & (events < t1)], t1]
    ywins: list[FloatArray] = []
    twins: list[FloatArray] = []
    rows: list[tuple[float, str, float]] = []
    ramps: list[tuple[float, float]] = []
    for a, b in itertools.pairwise(bounds):
        tq = _torque_at(sched, np.linspace(a + 0.005, b - 0.005, 50))
        is_ramp = bool(np.ptp(tq) > RAMP_RANGE_N_M)
        if is_ramp:
            ramps.append((float(a), float(b)))
        for lo, hi in _windows(float(a), float(b), is_ramp):
            sel = (tc >= lo) & (tc <= hi)
            if sel.sum() < MIN_SAMPLES:
                continue
            ywins.append(rel.y[sel])
            twins.append(tc[sel])
            rows.append((float(a), 'ramp' if is_ramp else 'hold', 0.0))
    if len(rows) < 10:
        msg = f'{name}: only {len(rows)} usable evaluation windows (need 10; is mocap on?)'
        raise DataError(msg)
    sigma_raw, factor = noise_of_windows(ywins, twins)
    inflate = np.sqrt(factor)  # correlation (and trimming) of the samples in a window
    t = np.array([tw.mean() for tw in twins])
    y = np.stack([_trimmed(yw) for yw in ywins])
    sig = np.stack([sigma_raw * inflate / math.sqrt(len(tw)) for tw in twins])
    torque = _torque_at(sched, t)
    dt = 1e-3
    rate = (_torque_at(sched, t + dt) - _torque_at(sched, t - dt)) / (2 * dt)
    return Points(
        name=name,
        t=t,
        y=y,
        sigma=sig,
        torque=torque,
        pretension=_pretension_at(sched, t),
        since_step=t - np.array([r[0] for r in rows]),
        rate=rate,
        kind=tuple(r[1] for r in rows),
        events=events,
        ramps=np.asarray(ramps).reshape(-1, 2),
        time_offset=offset,
        noise_raw=sigma_raw,
        sample_dt=float(np.median(np.diff(rel.t))),
        mocap_t=tc,
    )


def model_times(
    points: Points, relaxation: bool, ramp_dt: float = RAMP_DT_S, hold_dt: float = HOLD_DT_S
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Times the model is solved at, and which of them are compared with the measurement.

    The response depends on the path (slip and relaxation are history), so the model
    follows the estimator's steps (the motion-capture instants): those just before and
    after every event, every :data:`RAMP_EVERY`-th along ramps and, when the model relaxes
    in time, at most :data:`RELAX_DT_S` apart throughout. At constant input and without
    relaxation a hold needs no further steps: its state does not change. Without
    motion-capture instants (``points.mocap_t`` empty) the steps are ``ramp_dt`` along
    ramps and at most ``hold_dt`` elsewhere when relaxing.
    """
    t0, t1 = points.t[0], points.t[-1]
    grid = points.mocap_t
    if grid.size:
        # the estimator's own steps: the motion-capture instants around each event
        near = np.zeros(len(grid), dtype=bool)
        for e in points.events:
            near |= (grid > e - 1.5 * points.sample_dt) & (grid < e + 2.5 * points.sample_dt)
        extra = [grid[near]]
        for a, b in points.ramps:
            extra.append(grid[(grid > a) & (grid < b)][::RAMP_EVERY])
        if relaxation:
            # the Maxwell branch is coupled to the equilibrium, so its backward-Euler path
            # depends on the step: 50 ms steps missed the estimator's 10 ms path by 1.2 sigma
            # rms (tau 0.37 s), every 2nd 100 Hz instant by 0.09 sigma
            every = max(1, round(RELAX_DT_S / points.sample_dt))
            extra.append(grid[::every])
    else:
        extra = [points.events - 1e-3, points.events + 1e-3]
        for a, b in points.ramps:
            extra.append(np.arange(a + ramp_dt, b, ramp_dt))
    # an instant near an event may also be a ramp instant: each is solved once (a repeated
    # time would be a zero-length step)
    cand = np.unique(np.concatenate(extra))
    cand = cand[(cand > t0) & (cand < t1)]
    t_all = np.r_[points.t, cand]
    is_pt = np.r_[np.ones(points.n, dtype=bool), np.zeros(len(cand), dtype=bool)]
    order = np.argsort(t_all, kind='stable')
    t_all, is_pt = t_all[order], is_pt[order]
    if relaxation:
        fill: list[float] = []
        for a, b in itertools.pairwise(t_all):
            k = math.ceil((b - a) / hold_dt - 1e-9)
            if k > 1:
                fill += list(np.linspace(a, b, k + 1)[1:-1])
        t_all = np.r_[t_all, np.asarray(fill, dtype=float)]
        is_pt = np.r_[is_pt, np.zeros(len(fill), dtype=bool)]
        order = np.argsort(t_all, kind='stable')
        t_all, is_pt = t_all[order], is_pt[order]
    return t_all, is_pt
