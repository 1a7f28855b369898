"""Model runs at decimated evaluation points: the core's quasi-static estimator path,
warm-started from an earlier run at the same points.

:func:`solve_sequence` takes the same steps as
:class:`phrii_sim_node.core.estimator.Estimator` in ``Mode.QUASI_STATIC`` (first point from
the relaxed steady state, then ``solve_steady`` with the previous point's history and
the stamp difference as the backward-Euler step), so the equations and their solution
are the same; only the Newton start differs: the equilibrium of an earlier run at the
same point (parameters change little between evaluations of a fit), which needs
about a third of the iterations. When a Newton solve fails, the input change is
taken in sub-steps (a continuation) before giving up.

:func:`track_sequence` takes the same steps with the compiled kernel's ``sequence``: the
rows Newton solves from a start are solved in one call into C (with the history update,
the outputs and slip sub-steps), the first row and every fall-back in Python; the
results are bit-equal to :func:`solve_sequence` (tested), about 5x faster on a session.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import kernel
from ..core.backend import Backend
from ..core.errors import InputError, SolverError
from ..core.model import ContactState, Model, contact_states
from ..core.outputs import estimate
from ..core.solvers import (
    MAX_STEP_M,
    Equilibrium,
    History,
    prepare,
    relax_factor,
    solve_steady,
)
from ..io.session import Schedule, inputs_at
from .data import Points, model_times

FloatArray = NDArray[np.float64]

#: output channels compared with motion capture: attachment 0 relative to its bone
CHANNELS = ('rotation_rad', 'x_m', 'y_m')
#: rotation of the attachment beyond which it no longer lies on the hand [rad]: the lumped
#: contact (point sites, normals fixed in the bone frame) describes a plate resting on the
#: tissue, not one standing on its edge. A soft strap or series compliance on the shipped
#: network at 3 N and +0.5 N m turns the plate 88-100 deg, pivoting on one site.
TURN_LIMIT_RAD = math.pi / 4.0
#: largest change of any fitted (transformed) parameter across which a run is warm-started
WARM_RADIUS = 0.05
#: length of the quasi-static sub-steps of a continuation [s] (relaxation barely moves)
SUBSTEP_S = 1e-6


def turned_over(out: FloatArray) -> int | None:
    """Row of the first output (:data:`CHANNELS`) whose attachment rotation exceeds
    :data:`TURN_LIMIT_RAD`, or None."""
    beyond = np.flatnonzero(np.abs(out[:, 0]) > TURN_LIMIT_RAD)
    return int(beyond[0]) if len(beyond) else None


def carried_history(eq: Equilibrium) -> History:
    """History carried to the next step. Work-around for the core (reported to the lead):
    its backward-Euler update relaxes the Maxwell state towards the compression even while
    a site is lifted off (negative compression), so on re-contact the branch force jumps by
    ``km * |state|`` inside the 20 um contact blend and Newton fails. A lifted-off tissue
    recovers to its free state, so the state is held at zero compression or more."""
    h = eq.history
    if np.any(h.relax < 0.0):
        return History(h.slip, np.maximum(h.relax, 0.0))
    return h


def _solve(
    model: Model,
    u: FloatArray,
    prev: Equilibrium | None,
    dt: float | None,
    warm: Equilibrium | None,
    fallbacks: bool = True,
) -> Equilibrium:
    if prev is None:
        hist = History.zero(model)
        try:
            return (
                solve_steady(model, u, guess=warm, history=hist, fallbacks=fallbacks)
                if warm is not None
                else solve_steady(model, u, history=hist, fallbacks=fallbacks)
            )
        except SolverError:
            base = u.copy()
            base[list(model.input_names).index('mcp_torque')] = 0.0
            start = solve_steady(model, base, history=hist, fallbacks=fallbacks)
            try:
                return _continuation(model, start, u, None)
            except SolverError:
                return solve_steady(model, u, guess=start, history=hist, fallbacks=fallbacks)
    guesses = [g for g in (warm, prev) if g is not None]
    last_err: SolverError | None = None
    # Newton from each start, then sub-steps, and only then the core's slow fall-backs
    for g in guesses:
        try:
            return solve_steady(
                model, u, guess=g, history=carried_history(prev), dt=dt, fallbacks=False
            )
        except SolverError as err:
            last_err = err
    try:
        return _continuation(model, prev, u, dt)
    except SolverError:
        if not fallbacks:
            raise
    try:
        return solve_steady(model, u, guess=prev, history=carried_history(prev), dt=dt)
    except SolverError as err:
        msg = f'{err} (also after {last_err})'
        raise SolverError(msg) from err


def _continuation(model: Model, prev: Equilibrium, u: FloatArray, dt: float | None) -> Equilibrium:
    """Reach inputs ``u`` from ``prev`` in sub-steps; the last one takes the full ``dt``."""
    err: SolverError | None = None
    for n in (4, 16):
        eq = prev
        try:
            for k in range(1, n):
                uk = prev.u + (u - prev.u) * (k / n)
                eq = solve_steady(
                    model,
                    uk,
                    guess=eq,
                    history=carried_history(eq),
                    dt=None if dt is None else SUBSTEP_S,
                    fallbacks=False,
                )
            rest = None if dt is None else max(dt - (n - 1) * SUBSTEP_S, SUBSTEP_S)
            return solve_steady(
                model, u, guess=eq, history=carried_history(eq), dt=rest, fallbacks=False
            )
        except SolverError as e:
            err = e
    assert err is not None
    raise err


def slipping(model: Model, eq: Equilibrium) -> bool:
    """Whether a site's tangential force exceeded its friction bound in this solve (its
    slip was then returned to the bound, so the next solve moves again)."""
    states = contact_states(model, eq.forces)
    return bool(np.any(states == int(ContactState.SLIPPING)))


def solve_sequence(
    model: Model,
    times: FloatArray,
    inputs: FloatArray,
    warm: Sequence[Equilibrium] | None = None,
    slip_dt: float | None = None,
    fallbacks: bool = True,
) -> list[Equilibrium]:
    """Equilibria at ``times`` (n,) [s] for ``inputs`` (n, n_inputs), in order.

    With ``slip_dt`` [s], while a site slips the model is also solved every ``slip_dt``
    between two given times (inputs interpolated linearly): the core returns slip to the
    friction bound after each solve, so a sliding contact creeps from solve to solve,
    and the estimator (run at the motion-capture rate) takes those steps too.
    ``fallbacks`` False: a solve that Newton and the sub-steps cannot do raises instead
    of running the core's slow settling (about 1 s each; for screening starts).
    """
    eqs: list[Equilibrium] = []
    prev: Equilibrium | None = None
    t_prev = 0.0
    for i in range(len(times)):
        t = float(times[i])
        ui = np.asarray(inputs[i], dtype=float)
        if slip_dt is not None and prev is not None:
            while t - t_prev > 1.5 * slip_dt and slipping(model, prev):
                # inputs move linearly between the given times (ramps), or not (holds)
                uk = prev.u + (ui - prev.u) * (slip_dt / (t - t_prev))
                prev = _solve(model, uk, prev, slip_dt, None, fallbacks)
                t_prev += slip_dt
        # a repeated time is a zero-length step (history held), not a relaxed steady state
        dt = None if prev is None else max(t - t_prev, 0.0)
        w = warm[i] if warm is not None and i < len(warm) else None
        prev = _solve(model, ui, prev, dt, w, fallbacks)
        eqs.append(prev)
        t_prev = t
    return eqs


def outputs_of(model: Model, eqs: Sequence[Equilibrium], attachment: int = 0) -> FloatArray:
    """(n, 3) rotation about z [rad], x and y translation [m] of an attachment in its bone
    frame (the estimate the live node publishes)."""
    out = np.empty((len(eqs), 3))
    for i, eq in enumerate(eqs):
        e = estimate(model, eq)
        out[i, 0] = e.rotation[attachment, 2]
        out[i, 1:] = e.translation[attachment, :2]
    return out


class Track:
    """A solved sequence, one row per time: positions (n, N), multipliers (n, m) and the
    kernel's finished outputs (n, :func:`kernel.finish_len`: slip, relaxation, contact
    state, pressure per site; translation, rotation per attachment; strap tensions)."""

    def __init__(self, model: Model, n: int) -> None:
        self.q = np.empty((n, model.n_dof))
        self.lam = np.empty((n, len(model.con_len)))
        self.out = np.empty((n, kernel.finish_len(model)))
        self.U, self.A = model.n_sites, len(model.attachment_names)

    def write(self, model: Model, i: int, eq: Equilibrium) -> None:
        self.q[i], self.lam[i] = eq.q, eq.lam
        if eq.finished is not None:
            self.out[i] = kernel.finished_row(eq.finished)
            return
        e = estimate(model, eq)  # solved on a path that did not finish in C
        self.out[i] = kernel.finished_row(
            kernel.Finished(
                slip=eq.history.slip,
                relax=eq.history.relax,
                state=e.state,
                pressure=e.pressure,
                translation=e.translation[:, :2],
                rotation=e.rotation[:, 2],
                strap_tension=e.strap_tension,
            )
        )

    def equilibrium(self, i: int, u: FloatArray) -> Equilibrium:
        """Row ``i`` as a start and history for the Python path (no forces)."""
        U = self.U
        hist = History(self.out[i, :U].reshape(U, 1).copy(), self.out[i, U : 2 * U].copy())
        return Equilibrium(self.q[i].copy(), self.lam[i].copy(), hist, None, 0, 0.0, u)  # type: ignore[arg-type]

    def slipping(self, i: int) -> bool:
        return bool(np.any(self.out[i, 2 * self.U : 3 * self.U] == int(ContactState.SLIPPING)))

    def channels(self, attachment: int = 0) -> FloatArray:
        """(n, 3) as :func:`outputs_of`: rotation, x and y translation of an attachment."""
        U, A = self.U, self.A
        rot = self.out[:, 4 * U + 2 * A + attachment]
        tr = self.out[:, 4 * U + 2 * attachment : 4 * U + 2 * attachment + 2]
        return np.column_stack([rot, tr])


def compiled_sequence(model: Model) -> bool:
    """Whether :func:`track_sequence` runs in C for ``model`` (compiled backend, 2D)."""
    return model.backend is Backend.COMPILED and model.dim == 2


Groups = tuple[NDArray[np.int64], NDArray[np.int64]]


def row_groups(model: Model, inputs: FloatArray) -> Groups:
    """The groups of rows of ``inputs`` (n, n_inputs) that differ only in the torque-driven
    inputs: the first row of each group and each row's group (the same for every model
    of one network)."""
    key = inputs.copy()
    key[:, model.moment_input] = 0.0
    key[:, model.thickening_inputs] = 0.0
    _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first, group.ravel()


def _rows(
    model: Model,
    times: FloatArray,
    inputs: FloatArray,
    slip_dt: float | None,
    groups: Groups | None = None,
) -> tuple[FloatArray, FloatArray, NDArray[np.uint8], Any]:
    """The kernel's input buffers and bone poses (one :func:`prepare` per group of rows
    that differ only in torque: geometry, pretension, fastened straps;
    :func:`row_groups`, unless given), which steps may need slip sub-steps, and the rows'
    torque inputs, times and groups, for a sequence."""
    bad = ~np.isfinite(inputs).all(axis=1) | (inputs[:, model.pretension_index] < 0.0).any(axis=1)
    if bad.any():
        prepare(model, inputs[int(np.argmax(bad))])  # raises, naming the input
        raise InputError('inputs not valid')  # pragma: no cover - prepare raised
    first, group = row_groups(model, inputs) if groups is None else groups
    inp, bone = kernel.sequence_rows(model, [prepare(model, inputs[i]) for i in first])
    n = len(times)
    sub = np.zeros(n, dtype=np.uint8)
    if slip_dt is not None:
        sub[1:] = np.diff(times) > 1.5 * slip_dt
    fac_sub = relax_factor(model, slip_dt) if slip_dt is not None else np.zeros(model.n_sites)
    steps = kernel.sequence_steps(model, inputs, times, group, slip_dt, fac_sub)
    return inp, bone, sub, steps


def track_sequence(
    model: Model,
    times: FloatArray,
    inputs: FloatArray,
    warm: Track | None = None,
    slip_dt: float | None = None,
    fallbacks: bool = True,
    groups: Groups | None = None,
) -> Track:
    """:func:`solve_sequence` (the same steps, starts and fall-backs, so the same
    equilibria) with the rows that Newton solves from a start done in one call into C;
    slip sub-steps too, unless they cross a change of pretension or angle; the first row
    and every fall-back run in Python. Needs :func:`compiled_sequence`. ``groups``:
    :func:`row_groups` of ``inputs``, when known."""
    times = np.asarray(times, dtype=float)
    inputs = np.ascontiguousarray(inputs, dtype=float)
    n = len(times)
    tr = Track(model, n)
    if n == 0:
        return tr
    inp, bone, sub, steps = _rows(model, times, inputs, slip_dt, groups)
    wq = None if warm is None else (warm.q, warm.lam)

    def warm_eq(i: int) -> Equilibrium | None:
        return None if warm is None else warm.equilibrium(i, inputs[i])

    tr.write(model, 0, _solve(model, inputs[0], None, None, warm_eq(0), fallbacks))
    i = 1
    while i < n:
        row, _ = kernel.sequence(
            model, inp, bone, wq, sub, tr.q, tr.lam, tr.out, i, 1e-10, 60, MAX_STEP_M, steps
        )
        if row >= n:
            break
        # this row in Python, as solve_sequence: sub-steps while slipping, then fall-backs
        prev = tr.equilibrium(row - 1, inputs[row - 1])
        slips = tr.slipping(row - 1)
        t, t_prev, ui = float(times[row]), float(times[row - 1]), inputs[row]
        if slip_dt is not None:
            while t - t_prev > 1.5 * slip_dt and slips:
                uk = prev.u + (ui - prev.u) * (slip_dt / (t - t_prev))
                prev = _solve(model, uk, prev, slip_dt, None, fallbacks)
                t_prev += slip_dt
                slips = slipping(model, prev)
        tr.write(model, row, _solve(model, ui, prev, max(t - t_prev, 0.0), warm_eq(row), fallbacks))
        i = row + 1
    return tr


class Runner:
    """Runs models over one session's evaluation points, keeping each effect set's last
    equilibria as warm starts (one runner per session and process)."""

    def __init__(self, points: Points, sched: Schedule, model: Model) -> None:
        self.points = points
        self._grids: dict[bool, tuple[FloatArray, FloatArray, NDArray[np.bool_]]] = {}
        for dense in (False, True):
            t, mask = model_times(points, relaxation=dense)
            _, u = inputs_at(model.input_names, sched, model.default_inputs(), t)
            self._grids[dense] = (t, u, mask)
        # by (effects on, dense): the last run's equilibria, its x, its outputs and the
        # geometry (q_ref bytes) of the network it ran
        self._warm: dict[
            tuple[tuple[str, ...], bool],
            tuple[list[Equilibrium] | Track, FloatArray, FloatArray, bytes],
        ] = {}
        self._groups: dict[tuple[bool, bytes, bytes], Groups] = {}

    def warm_starts(self) -> dict[Any, Any]:
        """The warm starts kept so far (a copy, for :meth:`restore`)."""
        return dict(self._warm)

    def restore(self, warm: dict[Any, Any]) -> None:
        """Keep only ``warm`` (from :meth:`warm_starts`): a run then does not depend on
        which runs came before it in this process."""
        self._warm = dict(warm)

    def run(self, model: Model, x: FloatArray | None = None, fallbacks: bool = True) -> FloatArray:
        """(n, 3) model outputs at the points (see :data:`CHANNELS`).

        ``x`` are the fitted parameters (transformed) that made ``model``: an earlier
        run's equilibria warm-start this one only when its parameters were within
        :data:`WARM_RADIUS` (a distant run may sit on another branch of the regularised
        contact problem, and Newton would follow it there)."""
        dense = bool(np.any(model.km > 0.0))
        t, u, mask = self._grids[dense]
        key = (tuple(sorted(n for n, e in model.network.effects.items() if e.enabled)), dense)
        warm: list[Equilibrium] | Track | None = None
        if x is not None and key in self._warm:
            eqs_w, x_w, out_w, geom_w = self._warm[key]
            if x_w.shape == x.shape and np.array_equal(x, x_w) and geom_w == model.q_ref.tobytes():
                # the same parameters again (a fit's last point re-scored, a refinement's
                # start) on the same network (not an anatomy draw's): the same outputs
                return out_w.copy()
            if float(np.max(np.abs(x - x_w), initial=0.0)) < WARM_RADIUS:
                warm = eqs_w
        done: list[Equilibrium] | Track
        if compiled_sequence(model):
            # the grouping of a grid's rows depends on the model only through the columns
            # of the torque-driven inputs: found once (np.unique over 8757 rows each run)
            gkey = (dense, model.moment_input.tobytes(), model.thickening_inputs.tobytes())
            if gkey not in self._groups:
                self._groups[gkey] = row_groups(model, u)
            done = track_sequence(
                model,
                t,
                u,
                warm if isinstance(warm, Track) else None,
                self.points.sample_dt,
                fallbacks,
                self._groups[gkey],
            )
            out = done.channels()[mask]
        else:
            eqs = solve_sequence(
                model,
                t,
                u,
                warm if isinstance(warm, list) else None,
                self.points.sample_dt,
                fallbacks,
            )
            out = outputs_of(model, [e for e, m in zip(eqs, mask, strict=True) if m])
            done = eqs
        if x is not None:
            self._warm[key] = (done, x.copy(), out.copy(), model.q_ref.tobytes())
        return out
