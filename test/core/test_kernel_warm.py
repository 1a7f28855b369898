"""The live estimator's warm-started step in one call into the kernel
(``kernel.warm_step``) gives exactly what the full path gives (the secant start, the
static solve, the history update and the outputs), in 2D and 3D, through pretension
changes, gaps of no time and Maxwell relaxation; and a live input costs one kernel call."""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.core import kernel, solvers
from phrii_sim_node.core.backend import compiled_available
from phrii_sim_node.core.estimator import Estimator, Step
from phrii_sim_node.core.model import Model, compile_model
from phrii_sim_node.core.network import Network
from phrii_sim_node.core.outputs import estimate

from .test_backends import _networks as backend_networks

pytestmark = pytest.mark.skipif(
    not compiled_available(), reason='kernel not built (running from the source tree)'
)


def _networks() -> list[Network]:
    # the shipped network, with Maxwell relaxation, with thickening, with interface slip;
    # the 3D plate
    nets = backend_networks()
    return [nets[k] for k in (0, 1, 2, 5, 7)]


def _stream(m: Model, n: int = 40) -> list[tuple[float, np.ndarray]]:
    """A controller's stream: the torque-driven inputs move each input, the pretension
    steps once, and the stamps advance by 0, 1, 2 or 50 ms."""
    rng = np.random.default_rng(7)
    cols = solvers._torque_columns(m)
    u, t, out = m.default_inputs().astype(float), 0.0, []
    for i in range(n):
        u = u.copy()
        u[cols] = 0.25 * np.sin(i / 6.0) + 0.01 * rng.standard_normal(len(cols))
        if i == n // 2:
            u[m.pretension_index] += 1.0
        t += (0.001, 0.0, 0.002, 0.05)[i % 4]
        out.append((t, u))
    return out


def _same(a: Any, b: Any, what: str) -> None:
    for f in fields(a):
        if f.name == 'padded':  # Finished's outputs for estimate: compared as the estimate
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or y is None:
            assert x is y, f'{what}.{f.name}'
            continue
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, f'{what}.{f.name}'
        np.testing.assert_array_equal(x, y, err_msg=f'{what}.{f.name}')


@pytest.mark.parametrize('k', range(5))
def test_warm_step_equals_the_full_path(k: int) -> None:
    m = compile_model(_networks()[k])
    full = Estimator(compile_model(_networks()[k]))
    full._warm = lambda u, dt: None  # type: ignore[method-assign]
    warm = Estimator(m)
    served = []
    one_call = warm._warm

    def counted(u: np.ndarray, dt: float | None) -> Any:
        got = one_call(u, dt)
        served.append(got is not None)
        return got

    warm._warm = counted  # type: ignore[method-assign]
    for t, u in _stream(m):
        a, b = warm.step(t, u), full.step(t, u)
        _same(a.estimate, b.estimate, 'estimate')
        ea, eb = a.equilibrium, b.equilibrium
        # the outputs the kernel wrote are those outputs.estimate computes from the rest
        # (a solve that needed the fall-backs has none)
        assert ea.finished is not None
        if ea.finished.padded is not None:
            rest = replace(ea, finished=replace(ea.finished, padded=None))
            _same(a.estimate, estimate(m, rest), 'estimate from finish')
        for name in ('q', 'lam', 'u', 'iterations', 'residual'):
            np.testing.assert_array_equal(getattr(ea, name), getattr(eb, name), err_msg=name)
        _same(ea.history, eb.history, 'history')
        _same(ea.prep, eb.prep, 'prep')
        _same(ea.finished, eb.finished, 'finished')
        for name in ('f', 'K', 'delta', 'fn', 'ft', 'f_trial', 'ut', 'tension'):
            np.testing.assert_array_equal(getattr(ea.forces, name), getattr(eb.forces, name))
    # the one-call path served the stream (the first input and the pretension step are
    # prepared afresh on the full path)
    assert sum(served) >= 30


class _Counting:
    """The kernel module, counting the calls into it."""

    def __init__(self, c: Any) -> None:
        self.c, self.calls = c, 0

    def __getattr__(self, name: str) -> Any:
        f = getattr(self.c, name)
        if not callable(f):
            return f

        def counted(*args: Any) -> Any:
            self.calls += 1
            return f(*args)

        return counted


def test_a_live_input_is_one_kernel_call(monkeypatch: pytest.MonkeyPatch) -> None:
    m = compile_model(_networks()[0])
    est = Estimator(m)
    stream = _stream(m, 12)
    for t, u in stream[:3]:
        est.step(t, u)
    counting = _Counting(kernel._c)
    monkeypatch.setattr(kernel, '_c', counting)
    steps: list[Step] = [est.step(t, u) for t, u in stream[3:6]]
    assert counting.calls == len(steps)


def test_warm_step_refuses_a_short_buffer_or_a_bad_column() -> None:
    m = compile_model(_networks()[0])
    est = Estimator(m)
    for t, u in _stream(m, 3):
        est.step(t, u)
    last = est.last
    assert last is not None
    u = last.u.copy()
    hit = solvers.static_template(m, u)
    assert hit is not None
    lay = kernel.layout(m, solvers.MAX_STEP_M)
    aints, astat = kernel._attachment_layout(m)
    li, ld = kernel._warm_loads(m)
    args: list[Any] = [
        lay.ints, lay.stat, hit[1][0], aints, astat, hit[1][1], li, ld, u,
        last.history.slip, last.history.relax, 1e-3, last.q, last.lam, None, None, 0.0,
        1e-10, 60,
    ]  # fmt: skip
    with pytest.raises(ValueError, match='buf'):
        kernel._c.warm_step(*args, np.empty(len(hit[1][0]) + 10))
    bad = li.copy()
    bad[2] = len(u)
    with pytest.raises(ValueError, match='column'):
        kernel._c.warm_step(*args[:6], bad, *args[7:], np.empty(10_000))
