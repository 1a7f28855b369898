"""The batched path equals the general engine (solve_steady on the compiled network)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core.curves import PiecewiseLinear
from phrii_sim_node.core.errors import ConfigError, SolverError
from phrii_sim_node.core.model import Model, compile_model
from phrii_sim_node.core.network import parse_network
from phrii_sim_node.core.outputs import estimate
from phrii_sim_node.core.solvers import solve_steady
from phrii_sim_node.design import batched as bt
from phrii_sim_node.design import interface as itf
from phrii_sim_node.io import stiffness_map as smio
from phrii_sim_node.io.config import load_network

REPO = Path(__file__).resolve().parents[2]


#: loads the interface does not have, so that the batched path's general terms are tested:
#: a force with tangential components at an off-centre plate node, an oblique couple
EXTRA_LOADS = {
    'shear': {
        'type': 'force',
        'input': 'shear',
        'node': itf.TOP_NODE,
        'direction': [0.8, -0.2, 0.4],
        'bone': itf.BONE,
        'limit': 1e3,
    },
    'twist': {
        'type': 'moment',
        'input': 'twist',
        'axis': [1.0, 0.3, -0.2],
        'attachments': [{'attachment': itf.PLATE, 'sign': -1.0}],
        'limit': 1e2,
    },
}


def _models(
    write_map: Callable[..., Path],
    rng: np.random.Generator,
    n: int,
    stack: itf.Stack | None = None,
    extra_loads: bool = False,
) -> list[Model]:
    smap = smio.load_stiffness_map(
        write_map(k_mean=rng.uniform(540.0, 1590.0, (3, 5)), rng=rng, scatter_m=4e-4)
    )
    plate = itf.plate_from_map(smap, 0.05, 0.02)
    models = []
    for _ in range(n):
        doc = itf.interface_network_doc(
            plate, smap.k_mean, rng.uniform(200.0, 4000.0, plate.n), stack or itf.Stack()
        )
        if extra_loads:
            doc['loads'].update(EXTRA_LOADS)
        models.append(compile_model(parse_network(doc)))
    return models


PIECEWISE = itf.Stack(
    padding_strain=(0.0, 0.04, 0.1), padding_ratio=(1.0, 2.5, 6.0), smoothing_m=2e-5
)


@pytest.mark.parametrize(
    ('stack', 'extra'),
    [(itf.Stack(), False), (PIECEWISE, False), (PIECEWISE, True)],
    ids=['linear', 'piecewise', 'piecewise-oblique-loads'],
)
def test_equals_general_engine_on_random_cases(
    write_map: Callable[..., Path], rng: np.random.Generator, stack: itf.Stack, extra: bool
) -> None:
    models = _models(write_map, rng, 8, stack, extra)
    geom = bt.geometry(models[0])
    n = len(models)
    more = {'shear': rng.uniform(-0.5, 0.5, n), 'twist': rng.uniform(-0.01, 0.01, n)}
    bias, force = rng.uniform(0.3, 5.0, n), rng.uniform(-0.2, 2.0, n)
    # moments the plate can hold on its end station (net normal force x half its length),
    # with margin; the last configuration is tipped beyond that
    limit = (bias + force) * 0.025
    moment = rng.choice([-1.0, 1.0], n) * rng.uniform(0.0, 0.8, n) * limit
    moment[-1] = 2.0 * limit[-1]
    u = geom.inputs(
        bias_force=bias,
        external_force=force,
        external_moment=moment,
        **(more if extra else {}),
    )
    res = bt.solve(geom, bt.curves(models), u)
    lifted = 0
    for b, model in enumerate(models):
        inputs = model.inputs(**dict(zip(geom.input_names, u[b], strict=True)))
        if b == n - 1:
            # tipped off its points: no equilibrium on either path (a lifted point holds no
            # shear); Newton alone says so, the fall-backs would only take longer to
            assert not res.converged[b]
            assert res.iterations[b] == 0  # known from statics, before any Newton step
            with pytest.raises(SolverError):
                solve_steady(model, inputs, fallbacks=False)
            continue
        assert res.converged[b]
        eq = solve_steady(model, inputs)
        est = estimate(model, eq)
        scale = est.pressure.max()
        np.testing.assert_allclose(res.pressure[b], est.pressure, rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(
            res.translation[b],
            est.translation[0],
            rtol=1e-9,
            atol=1e-9 * np.abs(est.translation[0]).max(),
        )
        np.testing.assert_allclose(
            res.rotation_vector[b],
            est.rotation[0],
            rtol=1e-9,
            atol=1e-9 * np.abs(est.rotation[0]).max(),
        )
        np.testing.assert_allclose(res.peak_pressure[b], est.peak_pressure, rtol=1e-9)
        lifted += int((est.normal_force == 0.0).sum())
    assert lifted > 0  # the random cases include lift-off


def test_pulling_load_has_no_equilibrium(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    models = _models(write_map, rng, 2)
    geom = bt.geometry(models[0])
    u = geom.inputs(
        bias_force=np.array([1.0, 0.2]),
        external_force=np.array([0.0, -1.0]),
        external_moment=np.array([0.01, 0.0]),
    )
    res = bt.solve(geom, bt.curves(models), u)
    assert res.converged.tolist() == [True, False]
    assert np.isnan(res.pressure[1]).all()
    with pytest.raises(SolverError, match='did not converge for 1 of 2'):
        bt.solve(geom, bt.curves(models), u, strict=True)


def test_rejects_networks_it_does_not_cover() -> None:
    with pytest.raises(ConfigError, match='batched path cannot solve network'):
        bt.geometry(compile_model(load_network(REPO / 'config' / 'maestro_index.yaml')))


def test_near_tipping_held_equals_general_and_not_held_has_none(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    """Around the tipping moment: a configuration the batched path holds is the general
    solver's equilibrium, and one it gives up on (from statics or after Newton stalls) has
    none for the general solver either (Newton alone; its fall-backs only take longer)."""
    models = _models(write_map, rng, 8)
    geom = bt.geometry(models[0])
    n = len(models)
    bias = rng.uniform(0.5, 1.5, n)
    moment = (bias + 1.0) * rng.uniform(0.018, 0.024, n)
    u = geom.inputs(bias_force=bias, external_force=1.0, external_moment=moment)
    res = bt.solve(geom, bt.curves(models), u)
    assert 0 < res.converged.sum() < n
    assert np.any(~res.converged & (res.iterations > 0))  # Newton, not statics, gave up
    for b, model in enumerate(models):
        inputs = model.inputs(**dict(zip(geom.input_names, u[b], strict=True)))
        if not res.converged[b]:
            with pytest.raises(SolverError):
                solve_steady(model, inputs, fallbacks=False)
            continue
        est = estimate(model, solve_steady(model, inputs))
        np.testing.assert_allclose(
            res.pressure[b], est.pressure, rtol=1e-9, atol=1e-9 * est.pressure.max()
        )


def _random_states(
    write_map: Callable[..., Path], rng: np.random.Generator, n: int
) -> tuple[bt._Shared, bt._Sys, np.ndarray, np.ndarray]:
    """n random piecewise-padded systems with every load term, at random states."""
    models = _models(write_map, rng, n, PIECEWISE, extra_loads=True)
    geom = bt.geometry(models[0])
    u = geom.inputs(
        bias_force=rng.uniform(1.0, 4.0, n),
        external_force=1.0,
        external_moment=rng.uniform(-0.03, 0.03, n),
        shear=rng.uniform(-0.5, 0.5, n),
        twist=rng.uniform(-0.01, 0.01, n),
    )
    sh = bt._shared(geom)
    return (
        sh,
        bt._Sys.make(geom, sh, bt.curves(models), u),
        rng.normal(0.0, 3e-4, (3, n)),
        (bt._exp_t(rng.normal(0.0, 0.05, (3, n)))),
    )


def _central_jacobian(
    sh: bt._Shared, sys_: bt._Sys, c: np.ndarray, R: np.ndarray, h: float
) -> np.ndarray:
    """(6, 6, n) central differences of the residual in (translation, left rotation)."""
    J = np.empty((6, 6, c.shape[1]))
    for j in range(6):
        e = np.zeros((6, c.shape[1]))
        e[j] = h
        plus = bt._residual(sh, sys_, c + e[:3], bt._mm(bt._exp_t(e[3:]), R))[0]
        minus = bt._residual(sh, sys_, c - e[:3], bt._mm(bt._exp_t(-e[3:]), R))[0]
        J[:, j] = (plus - minus) / (2 * h)
    return J


def test_core_ramps_on_a_batch_are_their_closed_form() -> None:
    """The core's ramps on batch-sized arrays (max(u, 0) patched in the blend) equal the
    closed form they use on small ones, bit for bit, at the blend's edges too."""
    from phrii_sim_node.core import curves

    w = 5e-6
    u = np.random.default_rng(3).normal(0.0, 3 * w, (15, 400))
    u[0, :3] = [w, -w, 0.0]
    wa = np.full(u.shape, w) * np.linspace(0.5, 2.0, u.size).reshape(u.shape)
    assert u.size >= curves.BATCH_SIZE
    for width in (w, wa):
        s = np.clip((u + width) * (0.5 / width), 0.0, 1.0)
        np.testing.assert_array_equal(curves.ramp(u, width), np.where(u > width, u, width * s * s))
        np.testing.assert_array_equal(curves.ramp_slope(u, width), s)
    f, g = curves.ramp_both(u, w)
    np.testing.assert_array_equal(f, curves.ramp(u, w))
    np.testing.assert_array_equal(g, curves.ramp_slope(u, w))
    small = u[:2, :5]
    assert small.size < curves.BATCH_SIZE
    np.testing.assert_array_equal(curves.ramp(small, w), curves.ramp(u, w)[:2, :5])


def test_gate_step_is_newton_in_the_lift_off_band(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    """With a site inside the lift-off band, the step with the shear gate's slope solves
    the residual's central-difference Jacobian (the structured one leaves the slope out)."""
    n = 4
    sh, sys_, c, R = _random_states(write_map, rng, n)
    delta = bt._residual(sh, sys_, c, R)[1].delta
    site = np.argmax(delta, axis=0)  # the most compressed site goes into the band
    c[1] += delta[site, np.arange(n)] - 0.4 * sh.w
    res, pt = bt._residual(sh, sys_, c, R)
    assert np.all(np.abs(pt.delta[site, np.arange(n)] - 0.4 * sh.w) < 1e-3 * sh.w)
    members, step = bt._gate_step(sh, sys_, pt, bt._jacobian(sh, sys_, pt), res)
    assert members.tolist() == list(range(n))
    structured = bt._newton_step(bt._jacobian(sh, sys_, pt), res)
    J = _central_jacobian(sh, sys_, c, R, 1e-8)
    for b in range(n):
        newton = np.linalg.solve(J[:, :, b], -res[:, b])
        size = np.abs(newton).max()
        # observed 1e-7 (the differences' own error) against 7e-4 to 7e-2 without the slope
        assert np.abs(step[:, b] - newton).max() < 1e-5 * size
        assert np.abs(structured[:, b] - newton).max() > 1e-4 * size


def test_jacobian_is_the_residual_derivative(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    """Central differences in (translation, left rotation increment) on random states with
    every load term (keeps Newton quadratic; equality alone would not see a wrong one)."""
    n = 6
    sh, sys_, c, R = _random_states(write_map, rng, n)
    c[1] -= 1.5e-3
    res, pt = bt._residual(sh, sys_, c, R)
    J = bt._jacobian(sh, sys_, pt).full()
    # the Newton step solves the full system
    step = bt._newton_step(bt._jacobian(sh, sys_, pt), res)
    for b in range(n):
        np.testing.assert_allclose(step[:, b], np.linalg.solve(J[:, :, b], -res[:, b]), rtol=1e-9)
    row = np.abs(J).max(axis=(1, 2))[:, None]  # forces [N/m, N/rad], moments [N m/m, N m/rad]
    err = np.abs(J - _central_jacobian(sh, sys_, c, R, 1e-8))
    for j in range(6):
        assert np.all(err[:, j] <= 1e-6 * row), (j, (err[:, j] / row).max())


@pytest.mark.parametrize(
    'stack', [itf.Stack(), PIECEWISE, itf.Stack(tangential_ratio=0.2)], ids=['linear', 'pw', 'kt']
)
def test_curve_builder_equals_the_compiled_curves(
    write_map: Callable[..., Path], rng: np.random.Generator, stack: itf.Stack
) -> None:
    smap = smio.load_stiffness_map(write_map(k_mean=rng.uniform(540.0, 1590.0, (3, 5)), rng=rng))
    plate = itf.plate_from_map(smap, 0.05, 0.02)
    kp = rng.uniform(200.0, 4000.0, (3, plate.n))
    compiled = bt.curves(
        [
            compile_model(parse_network(itf.interface_network_doc(plate, smap.k_mean, k, stack)))
            for k in kp
        ]
    )
    built = itf.interface_curves(plate, smap.k_mean, kp, stack)  # (n,) against (3, n)
    for a, b in ((built.x, compiled.x), (built.dk, compiled.dk), (built.kt, compiled.kt)):
        np.testing.assert_array_equal(a, b)
    one = itf.site_curves(plate, smap.k_mean, kp[1], stack)
    np.testing.assert_array_equal(one[1], built.dk[1])
    # per site: the curve of one point is the series of its two layers
    curve, kt = itf.point_curves(smap.k_mean[0], kp[0, 0], plate.area_m2[0], stack)
    k_eff = smap.k_mean[0] * kp[0, 0] / (smap.k_mean[0] + kp[0, 0])
    assert curve.k[0] == pytest.approx(k_eff, rel=1e-12)
    assert kt == pytest.approx(stack.tangential_ratio * k_eff, rel=1e-12)
    with pytest.raises(ConfigError, match='must be positive'):
        itf.point_curves(0.0, 100.0, 1e-4, stack)
    with pytest.raises(ConfigError, match='do not broadcast'):
        itf.interface_curves(plate, smap.k_mean, kp[:, :3], stack)
    with pytest.raises(ConfigError, match='tangential'):
        bt.Curves.from_sites([[curve]], [[1.0, 2.0]])
    with pytest.raises(ConfigError, match='zero deflection'):
        bt.Curves.from_sites([[PiecewiseLinear((1e-3,), (100.0,))]], [[1.0]])


def test_pure_couple_adds_no_force(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    """The moment input is a couple: with the bias alone pressing, the normal forces sum to
    the bias whatever the moment (the tangential springs carry no normal force)."""
    models = _models(write_map, rng, 4)
    geom = bt.geometry(models[0])
    moment = np.array([0.0, 0.01, -0.02, 0.03])
    bias = np.array([1.5, 1.5, 2.5, 3.0])
    res = bt.solve(geom, bt.curves(models), geom.inputs(bias_force=bias, external_moment=moment))
    assert res.converged.all()
    np.testing.assert_allclose(res.normal_force.sum(axis=1), bias, rtol=1e-11)


def test_warm_start_from_a_guess(write_map: Callable[..., Path], rng: np.random.Generator) -> None:
    models = _models(write_map, rng, 6)
    geom = bt.geometry(models[0])
    cv = bt.curves(models)
    u = geom.inputs(bias_force=2.0, external_force=1.0, external_moment=rng.uniform(0, 0.03, 6))
    cold = bt.solve(geom, cv, u)
    u2 = u.copy()
    u2[:, geom.input_names.index('bias_force')] += 0.01
    warm = bt.solve(geom, cv, u2, guess=cold)
    again = bt.solve(geom, cv, u2)
    assert warm.converged.all() and np.all(warm.iterations <= again.iterations)
    np.testing.assert_allclose(warm.pressure, again.pressure, rtol=1e-9, atol=1e-9 * 1e4)
    same = bt.solve(geom, cv, u, guess=cold)  # at the solution already: no step
    assert np.all(same.iterations == 0)
    np.testing.assert_array_equal(same.pressure, cold.pressure)


def test_compiled_path_equals_the_numpy_reference(
    write_map: Callable[..., Path], rng: np.random.Generator
) -> None:
    """The C per-member Newton (core.kernel.plate_batch) and the numpy reference agree
    member by member on random configurations that include every load term, lift-off and
    the tipping boundary: the same members held (and given up on) after the same number of
    iterations, the same equilibria. Together with the tests above (the default path against
    solve_steady) this ties the reference to the general engine too."""
    from phrii_sim_node.core import kernel

    assert kernel.plate_batch_available()  # setup.sh builds the extension
    for stack, extra in ((itf.Stack(), False), (PIECEWISE, True)):
        models = _models(write_map, rng, 6, stack, extra)
        geom = bt.geometry(models[0])
        n = 600
        cv = bt.curves(models).take(rng.integers(0, len(models), n))
        bias = rng.uniform(0.3, 5.0, n)
        more = {'shear': rng.uniform(-0.5, 0.5, n), 'twist': rng.uniform(-0.01, 0.01, n)}
        # moments up to and past what the plate holds (net normal force x its half length)
        moment = rng.choice([-1.0, 1.0], n) * rng.uniform(0.0, 1.3, n) * (bias + 1.0) * 0.025
        u = geom.inputs(
            bias_force=bias, external_force=1.0, external_moment=moment, **(more if extra else {})
        )
        ref = bt.solve(geom, cv, u, compiled=False)
        fast = bt.solve(geom, cv, u, compiled=True)
        assert 0 < ref.converged.sum() < n
        assert np.any(~ref.converged & (ref.iterations > 0))  # Newton gave up on some
        np.testing.assert_array_equal(fast.converged, ref.converged)
        np.testing.assert_array_equal(fast.iterations, ref.iterations)
        ok = ref.converged
        scale = ref.pressure[ok].max()
        np.testing.assert_allclose(
            fast.pressure[ok], ref.pressure[ok], rtol=1e-10, atol=1e-10 * scale
        )
        np.testing.assert_allclose(fast.peak_pressure[ok], ref.peak_pressure[ok], rtol=1e-10)
        t = np.abs(ref.translation[ok]).max()
        np.testing.assert_allclose(fast.translation[ok], ref.translation[ok], atol=1e-10 * t)
        np.testing.assert_allclose(fast.rotation[ok], ref.rotation[ok], atol=1e-10)
        assert np.isnan(fast.pressure[~ok]).all()
