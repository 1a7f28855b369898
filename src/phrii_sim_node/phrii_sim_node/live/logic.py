"""ROS-free logic of the live estimator: input checks, tension bookkeeping, one
estimate per torque input, and the counters that diagnostics report.

The node (``sim_node``) only converts messages to calls of :class:`LiveEstimator`
and its results back to messages.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Sequence, Sized
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError, SolverError
from ..core.estimator import Estimator, Mode
from ..core.model import Model
from ..core.outputs import Estimate

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LiveConfig:
    """Validated live-estimation settings (the node's parameters)."""

    mode: Mode = Mode.QUASI_STATIC
    max_torque: float = 1.0  # [N m] |torque| accepted
    tension_timeout: float = 0.5  # [s] strap tension older than this (node clock) is stale
    max_tension: float = 200.0  # [N] larger tensions are rejected as implausible
    torque_input: str = 'mcp_torque'  # model input driven by the MCP torque
    # [deg] an attachment rotated further than this relative to its bone has not been
    # held by the interface (it slid or tipped off): the lumped units are not valid there
    max_rotation_deg: float = 30.0
    torque_timeout: float = 0.5  # [s] a torque input older than this (node clock) is stale
    # [s] an input stamped further ahead of the node's clock is implausible: rejected, so
    # that one bad stamp never becomes the reference that later inputs are ordered against
    max_stamp_lead: float = 1.0
    mcp_joint: str = 'index_mcp'  # JointState name whose effort is the MCP torque [N m]


@dataclass
class Result:
    """Outcome of one torque input: an estimate, or the reason there is none."""

    stamp: float
    estimate: Estimate | None
    reason: str  # empty when valid
    torque: float
    tension: FloatArray  # tensions used [N], per model strap
    solve_time: float  # [s]

    @property
    def valid(self) -> bool:
        return self.estimate is not None


@dataclass
class Counters:
    """Counts since start, and the problems of the present diagnostics period."""

    torque_inputs: int = 0
    tension_inputs: int = 0
    estimates: int = 0
    invalid: int = 0
    rejected_tension: int = 0
    skipped: int = 0
    problems_total: int = 0
    last_problem: str = ''  # the last problem of the present period ('' when none)
    problems: dict[str, int] = field(default_factory=dict)
    solve_times: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    torque_arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=200))
    tension_arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=200))
    period_estimates: int = 0

    def problem(self, kind: str, text: str) -> None:
        self.problems[kind] = self.problems.get(kind, 0) + 1
        self.problems_total += 1
        self.last_problem = text

    def end_period(self) -> tuple[bool, str]:
        """(ok, message) of the period since the last call, which starts a new one: ok
        when it had estimates and no problem, so a summary goes back to OK once the
        inputs are good again (the counts since start stay)."""
        problem, estimates = self.last_problem, self.period_estimates
        self.last_problem, self.period_estimates = '', 0
        if problem:
            return False, problem
        if estimates == 0:
            return False, 'waiting for inputs' if self.estimates == 0 else 'no estimate this period'
        return True, 'estimating'


def rate(arrivals: deque[float]) -> float:
    """Mean arrival rate [Hz] over the recorded arrival times (monotonic clock)."""
    if len(arrivals) < 2 or arrivals[-1] <= arrivals[0]:
        return 0.0
    return (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])


#: a reason names at most this many offending names, then how many more there were
MAX_NAMED = 5


def named(items: Sequence[str]) -> str:
    """``items`` for a reason: the first MAX_NAMED, then the count of the rest (a message
    with 10 000 bad names gives a reason of a line, not of the message's size)."""
    shown = [str(x)[:64] for x in items[:MAX_NAMED]]
    more = len(items) - len(shown)
    return f'{shown}' + (f' and {more} more' if more > 0 else '')


def _duplicates(names: Sequence[str]) -> list[str]:
    if len(set(names)) == len(names):
        return []
    return sorted(n for n, k in Counter(names).items() if k > 1)


def check_joint_state(
    names: Sequence[str], effort: Sized, position: Sized = (), velocity: Sized = ()
) -> str:
    """'' or what is wrong with a JointState's fields (empty, duplicated, mismatched)."""
    if not names:
        return 'JointState.name is empty: the message names no joint'
    if len(effort) != len(names):
        return f'JointState has {len(names)} names but {len(effort)} efforts'
    for label, arr in (('position', position), ('velocity', velocity)):
        if len(arr) not in (0, len(names)):
            return f'JointState.{label} has {len(arr)} entries for {len(names)} names'
    dup = _duplicates(names)
    if dup:
        return f'JointState.name lists {named(dup)} more than once'
    return ''


class LiveEstimator:
    """Event-driven estimator: ``tension(...)`` updates the strap tensions,
    ``torque(...)`` (or ``joint_state(...)``) returns one :class:`Result` per call.

    Every call takes ``now``, the node's clock [s] (sim time under ``use_sim_time``), or
    None while that clock is not running: inputs are then not judged and not used.
    Ages are judged against the later of ``now`` and the torque's stamp; the ordering
    reference of an accepted input is its stamp clamped to ``now``, so an input stamped
    ahead of the clock (up to ``max_stamp_lead``) cannot hold back the inputs after it.
    """

    def __init__(self, model: Model, config: LiveConfig = LiveConfig()) -> None:
        self.model = model
        self.config = config
        self.est = Estimator(model, config.mode)
        self.counters = Counters()
        self._u0 = model.default_inputs()
        self._pre_idx = model.pretension_index
        self._tq_idx = model.input_index(config.torque_input)
        n = len(model.strap_names)
        self._tension = self._u0[self._pre_idx].astype(np.float64)
        # what each torque input starts from, rebuilt per accepted tension (not per
        # torque): a snapshot of the tensions (never written: results hold it) and the
        # inputs with them applied
        self._tension_in = self._tension.copy()
        self._u_in = self._u0.copy()
        self._u_in[self._pre_idx] = self._tension_in
        self._strap_stamp = np.full(n, -math.inf)  # stamp of the tension in use, per strap
        self._strap_ref = np.full(n, -math.inf)  # ordering reference, per strap
        self._torque_stamp = -math.inf
        self._torque_ref = -math.inf
        # the estimator state before the first of a run of steps stamped ahead of the
        # clock: a later input older than those steps supersedes them
        self._rollback: tuple[Any, Any, float | None] | None = None

    # ------------------------------------------------------------ tension

    def tension(
        self, stamp: float, names: Sequence[str], values: Sequence[float], now: float | None
    ) -> str:
        """Take a strap tension message; returns '' or the reason it was rejected."""
        c = self.counters
        c.tension_inputs += 1
        c.tension_arrivals.append(time.monotonic())
        reason = self._check_tension(stamp, names, values, now)
        if reason:
            c.rejected_tension += 1
            c.problem('tension', reason)
            return reason
        assert now is not None
        first = not np.isfinite(self._strap_stamp).any()
        for n, v in zip(names, values, strict=True):
            i = self.model.strap_names.index(n)
            self._tension[i] = float(v)
            self._strap_stamp[i] = stamp
            self._strap_ref[i] = min(stamp, now)
        self._tension_in = self._tension.copy()
        self._u_in[self._pre_idx] = self._tension_in
        if first and set(names) != set(self.model.strap_names):
            missing = sorted(set(self.model.strap_names) - set(names))
            c.problem(
                'tension',
                f'strap tension message lacks {missing}; using config pretension for them',
            )
        return ''

    def _check_tension(
        self, stamp: float, names: Sequence[str], values: Sequence[float], now: float | None
    ) -> str:
        if now is None:
            return 'strap tension not judged: the node clock is not running (no /clock?)'
        if not names:
            return 'StrapTension.name is empty: the message names no strap'
        if len(names) != len(values):
            return f'strap tension message has {len(names)} names but {len(values)} tensions'
        dup = _duplicates(names)
        if dup:
            return f'StrapTension.name lists {named(dup)} more than once'
        unknown = [n for n in names if n not in self.model.strap_names]
        if unknown:
            straps = list(self.model.strap_names)
            return f'unknown strap name(s) {named(unknown)} (model straps: {straps})'
        bad = [n for n, v in zip(names, values, strict=True) if not math.isfinite(v)]
        if bad:
            return f'strap tension not finite for {named(bad)}'
        neg = [f'{n}={v:g} N' for n, v in zip(names, values, strict=True) if v < 0.0]
        if neg:
            return f'negative strap tension {named(neg)}'
        big = [
            f'{n}={v:g} N'
            for n, v in zip(names, values, strict=True)
            if v > self.config.max_tension
        ]
        if big:
            return f'strap tension above {self.config.max_tension:g} N: {named(big)}'
        reason = self._check_stamp('strap tension', stamp, now)
        if reason:
            return reason
        idx = [self.model.strap_names.index(n) for n in names]
        ref = float(self._strap_ref[idx].max())
        if stamp < ref:
            return f'strap tension stamp went backwards ({stamp:.6f} s after {ref:.6f} s)'
        return ''

    def _check_stamp(self, what: str, stamp: float, now: float) -> str:
        if not math.isfinite(stamp):
            return f'{what} stamp not finite'
        if stamp > now + self.config.max_stamp_lead:
            return (
                f'{what} stamped {stamp - now:.3f} s ahead of the node clock '
                f'(max_stamp_lead {self.config.max_stamp_lead:g} s): implausible, ignored'
            )
        return ''

    # ------------------------------------------------------------ torque

    def joint_state(
        self,
        stamp: float,
        names: Sequence[str],
        effort: Sequence[float],
        now: float | None,
        position: Sized = (),
        velocity: Sized = (),
    ) -> Result:
        """One estimate for a JointState input: its fields are checked, then the effort
        of ``config.mcp_joint`` is the MCP torque (see :meth:`torque`)."""
        reason = check_joint_state(names, effort, position, velocity)
        if reason:
            self.counters.torque_inputs += 1
            return self._invalid(stamp, None, reason, 'torque')
        j = self.config.mcp_joint
        torque = float(effort[list(names).index(j)]) if j in names else None
        return self.torque(stamp, torque, now)

    def torque(self, stamp: float, torque: float | None, now: float | None) -> Result:
        """One estimate for a torque input at header stamp ``stamp`` [s]."""
        c = self.counters
        c.torque_inputs += 1
        c.torque_arrivals.append(time.monotonic())
        reason = self._check_torque(stamp, torque, now)
        if reason:
            return self._invalid(stamp, torque, reason, 'torque')
        assert torque is not None and now is not None
        tension = self._tension_in
        u = self._u_in.copy()
        u[self._tq_idx] = torque
        t_last = self.est.snapshot()[2]
        if self._rollback is not None and t_last is not None and stamp < t_last:
            self.est.restore(self._rollback)  # older than steps stamped ahead: undo them
            self._rollback = None
        t0 = time.perf_counter()
        before = self.est.snapshot()
        try:
            step = self.est.step(stamp, u)
        except (SolverError, InputError) as err:
            return self._invalid(stamp, torque, f'solver failed: {err}', 'solver')
        dt = time.perf_counter() - t0
        c.solve_times.append(dt)
        # Python floats: a few attachments (a converged state has no NaN)
        rotation: list[float] = step.estimate.rotation.ravel().tolist()
        if max(map(abs, rotation)) > math.radians(self.config.max_rotation_deg):
            rot = np.degrees(np.abs(step.estimate.rotation).max(axis=1))
            a = int(rot.argmax())
            name = self.model.attachment_names[a]
            self.est.restore(before)  # as after a failed solve: the step left no trace
            reason = (
                f'attachment {name} rotated {rot[a]:.1f} deg (> {self.config.max_rotation_deg:g}): '
                'the interface did not hold it (slid or tipped off)'
            )
            return self._invalid(stamp, torque, reason, 'range')
        if stamp <= now:
            self._rollback = None
        elif self._rollback is None:
            self._rollback = before
        self._torque_stamp = stamp
        self._torque_ref = min(stamp, now)
        c.estimates += 1
        c.period_estimates += 1
        return Result(stamp, step.estimate, '', torque, tension, dt)

    def _check_torque(self, stamp: float, torque: float | None, now: float | None) -> str:
        cfg = self.config
        if now is None:
            return 'torque not judged: the node clock is not running (no /clock?)'
        if torque is None:
            return f'torque message does not carry the MCP joint {cfg.mcp_joint}'
        if not math.isfinite(torque):
            return f'MCP torque not finite ({torque})'
        if abs(torque) > cfg.max_torque:
            return f'MCP torque {torque:g} N m beyond the limit {cfg.max_torque:g} N m'
        reason = self._check_stamp('torque', stamp, now)
        if reason:
            return reason
        if stamp < self._torque_ref:
            return f'torque stamp went backwards ({stamp:.6f} s after {self._torque_ref:.6f} s)'
        if now - stamp > cfg.torque_timeout:
            return (
                f'torque input stale ({now - stamp:.3f} s old by the node clock '
                f'> {cfg.torque_timeout:g} s)'
            )
        # Python floats: a few straps, checked once per input
        stamps = self._strap_stamp.tolist()
        if not any(map(math.isfinite, stamps)):
            return 'no strap tension received yet'
        t = max(now, stamp)
        stale = [
            i for i, s in enumerate(stamps) if math.isfinite(s) and t - s > cfg.tension_timeout
        ]
        if stale:
            names = [self.model.strap_names[i] for i in stale]
            return (
                f'strap tension stale for {names} ({max(t - stamps[i] for i in stale):.3f} s old '
                f'> {cfg.tension_timeout:g} s)'
            )
        return ''

    def ages(self, now: float) -> tuple[float | None, float | None]:
        """Age [s] at ``now`` of the last used torque and of the oldest strap tension in use."""
        tq = now - self._torque_stamp if math.isfinite(self._torque_stamp) else None
        measured = self._strap_stamp[np.isfinite(self._strap_stamp)]
        te = now - float(measured.min()) if measured.size else None
        return tq, te

    def _invalid(self, stamp: float, torque: float | None, reason: str, kind: str) -> Result:
        self.counters.invalid += 1
        self.counters.problem(kind, reason)
        tq = float(torque) if torque is not None and math.isfinite(torque) else 0.0
        st = float(stamp) if math.isfinite(stamp) else 0.0
        return Result(st, None, reason, tq, self._tension.copy(), 0.0)
