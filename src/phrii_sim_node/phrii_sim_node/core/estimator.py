"""Sequential estimation over a stream of inputs: the engine behind the live node,
bag replay and the gap workflow (one engine, one code path)."""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from .backend import Backend
from .errors import SolverError
from .kernel import warm_step
from .model import Model
from .outputs import Estimate, estimate
from .solvers import (
    MAX_STEP_M,
    Equilibrium,
    History,
    implicit_step,
    solve_steady,
    static_template,
    torqued,
)

FloatArray = NDArray[np.float64]


class Mode(Enum):
    QUASI_STATIC = 'quasi_static'  # warm-started steady state, history stepped by stamp differences
    DYNAMIC = 'dynamic'  # backward-Euler step of the constrained dynamics between stamps


@dataclass
class Step:
    t: float
    estimate: Estimate
    equilibrium: Equilibrium


class Estimator:
    """Warm-started estimator. ``step(t, u)`` solves for inputs ``u`` at time ``t`` [s].

    A failed solve raises :class:`SolverError` and leaves the estimator's state
    as it was (the next input starts from the last good solution).
    """

    def __init__(self, model: Model, mode: Mode = Mode.QUASI_STATIC, max_dt: float = 0.05) -> None:
        self.model = model
        self.mode = mode
        self.max_dt = max_dt  # [s] longest dynamic step; longer gaps are sub-stepped
        self._last: Equilibrium | None = None
        self._prev: Equilibrium | None = None  # the one before, for the predictor
        self._t: float | None = None

    def reset(self) -> None:
        self._last = None
        self._prev = None
        self._t = None

    def snapshot(self) -> tuple[Equilibrium | None, Equilibrium | None, float | None]:
        """The state that :meth:`restore` brings back (to undo a step)."""
        return self._last, self._prev, self._t

    def restore(self, state: tuple[Equilibrium | None, Equilibrium | None, float | None]) -> None:
        self._last, self._prev, self._t = state

    def _predicted(self, u: FloatArray) -> Equilibrium:
        """Warm start: the last solution, moved along the last step in proportion to how
        far the inputs move in the same direction (secant predictor; inputs from a
        controller change smoothly, so Newton then needs one iteration less)."""
        last, prev = self._last, self._prev
        assert last is not None
        s = self._scale(u)
        if s == 0.0 or prev is None:
            return last
        # a guess: only its q and lam are read (and no outputs at last.q are its outputs);
        # built directly, dataclasses.replace costs more than the extrapolation
        return Equilibrium(
            last.q + s * (last.q - prev.q),
            last.lam + s * (last.lam - prev.lam),
            last.history,
            last.forces,
            last.iterations,
            last.residual,
            last.u,
        )

    def _scale(self, u: FloatArray) -> float:
        """How far along the last step :meth:`_predicted` moves the last solution (0: not)."""
        last, prev = self._last, self._prev
        if last is None or prev is None:
            return 0.0
        # Python floats: a few inputs, once per step (numpy's per-call cost is most of it)
        lu: list[float] = last.u.tolist()
        du = [a - b for a, b in zip(lu, prev.u.tolist(), strict=True)]
        nrm = float(sum(map(operator.mul, du, du)))
        if nrm == 0.0:
            return 0.0
        uu: list[float] = u.tolist() if isinstance(u, np.ndarray) else [float(x) for x in u]
        num = sum(map(operator.mul, map(operator.sub, uu, lu), du))
        return min(2.0, max(0.0, float(num) / nrm))

    def _warm(self, u: FloatArray, dt: float | None) -> tuple[Equilibrium, Estimate] | None:
        """The quasi-static step from :meth:`_predicted`'s start in one kernel call
        (:func:`warm_solve`); None where that does not apply or Newton did not converge
        from that start (the caller then takes the full path: the same start, then its
        fall-backs)."""
        last = self._last
        assert last is not None
        s = self._scale(u)
        prev = None if s == 0.0 else self._prev
        return warm_solve(self.model, u, last, last.history, dt, s, prev)

    @property
    def last(self) -> Equilibrium | None:
        return self._last

    def step(self, t: float, u: FloatArray) -> Step:
        dt = None if self._t is None else t - self._t
        if dt is not None and dt < 0.0:
            msg = f'time went backwards: {t} s after {self._t} s'
            raise SolverError(msg)
        if self._last is None:
            # first input: start from the relaxed steady state
            eq = solve_steady(self.model, u, history=History.zero(self.model))
            if self.mode is Mode.DYNAMIC:
                eq.v = np.zeros_like(eq.q)
        elif self.mode is Mode.QUASI_STATIC:
            fast = self._warm(np.asarray(u, dtype=float), dt if dt else None)
            if fast is not None:
                self._prev, self._last = self._last, fast[0]
                self._t = t
                return Step(t, fast[1], fast[0])
            guess = self._predicted(u)
            try:
                eq = solve_steady(
                    self.model, u, guess=guess, history=self._last.history, dt=dt if dt else None
                )
            except SolverError:
                if guess is self._last:
                    raise
                # the extrapolated start can land beyond a sharp change (gross slip, a
                # site lifting off) where Newton fails; the last solution is the safe start
                eq = solve_steady(
                    self.model, u, guess=self._last, history=self._last.history, dt=dt or None
                )
        else:
            eq = self._last
            remaining = dt or 0.0
            if remaining == 0.0:
                eq = solve_steady(self.model, u, guess=eq, history=eq.history, dt=math.inf)
                eq.v = np.zeros_like(eq.q)
            n = max(1, math.ceil(remaining / self.max_dt - 1e-9))
            for _ in range(n if remaining > 0.0 else 0):
                eq = implicit_step(self.model, u, eq, remaining / n)
        self._prev, self._last = self._last, eq
        self._t = t
        return Step(t, estimate(self.model, eq), eq)


def warm_solve(
    model: Model,
    u: FloatArray,
    start: Equilibrium,
    history: History,
    dt: float | None,
    s: float = 0.0,
    prev: Equilibrium | None = None,
) -> tuple[Equilibrium, Estimate] | None:
    """``solve_steady(model, u, guess, history, dt, fallbacks=False)`` and its
    ``outputs.estimate`` in one call into the compiled kernel (:func:`kernel.warm_step`),
    the same numbers: ``guess`` is ``start`` moved ``s`` times along the step from
    ``prev`` (as :meth:`Estimator._predicted`). None where it does not apply (not the
    compiled backend, or ``u`` (n_inputs,) float64 differs from the model's last static
    solve in more than its torque-driven columns) or where Newton did not converge."""
    if model.backend is not Backend.COMPILED:
        return None
    hit = static_template(model, u)
    if hit is None:
        return None
    base, template = hit
    try:
        w = warm_step(
            model, template, u, history.slip, history.relax, math.inf if dt is None else dt,
            (start.q, start.lam), None if prev is None or s == 0.0 else (prev.q, prev.lam), s,
            1e-10, 60, MAX_STEP_M,
        )  # fmt: skip
    except (ValueError, BufferError, SolverError):  # not in place, or Newton failed
        return None
    fin = w.finished
    prep = torqued(base, u, w.thickening, w.moment_tau)
    eq = Equilibrium(
        w.q, w.lam, History(fin.slip, fin.relax), w.forces, w.iterations, w.residual, u,
        None, prep, fin,
    )  # fmt: skip
    est = estimate(model, eq)
    return eq, est


def run(
    model: Model, times: FloatArray, inputs: FloatArray, mode: Mode = Mode.QUASI_STATIC
) -> list[Step]:
    """Offline run over inputs (T, n_inputs) at times (T,) [s]; raises on the first failure."""
    est = Estimator(model, mode)
    return [
        est.step(float(t), np.asarray(u, dtype=float)) for t, u in zip(times, inputs, strict=True)
    ]
