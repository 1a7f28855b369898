"""First-order uncertainty (core/uncertainty.py): against real solves (finite differences
and Monte Carlo over the same distributions) on the shipped Maestro network."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.calibration import overrides_from_map
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.core.model import Model, compile_model
from phrii_sim_node.core.network import Network
from phrii_sim_node.core.outputs import Estimate, estimate
from phrii_sim_node.core.solvers import History, solve_steady
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.stiffness_map import read_map_spread
from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

from .montecarlo import drawn_models

REPO = Path(__file__).resolve().parents[2]
MAP = REPO / 'config' / 'dorsum_map_example.yaml'
PRE = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}
N_MC = 1000


@pytest.fixture(scope='module')
def net() -> Network:
    return load_network(REPO / 'config' / 'maestro_index.yaml')


@pytest.fixture(scope='module')
def calibrated(net: Network) -> tuple[Model, un.Sources]:
    spread = read_map_spread(MAP)
    model = compile_model(net, overrides_from_map(net, spread.k_mean_n_per_m))
    settings = un.Settings(map=spread, torque_std_nm=0.02, tension_std_n=0.3)
    return model, un.build_sources(model, settings)


def outputs(e: Estimate) -> np.ndarray:
    """The 2D outputs the node publishes: translation x, y and rotation per attachment,
    normal force per site, peak pressure."""
    return np.concatenate(
        [e.translation[:, :2].ravel(), e.rotation[:, 2], e.normal_force, [e.peak_pressure]]
    )


def stds(u: un.Uncertainty) -> np.ndarray:
    return np.concatenate(
        [
            u.translation_std[:, :2].ravel(),
            u.rotation_std[:, 2],
            u.normal_force_std,
            [u.peak_pressure_std],
        ]
    )


def test_sources_state_their_distributions(net: Network) -> None:
    spread = read_map_spread(MAP)
    assert spread.n_points == 15
    assert spread.k_sem_n_per_m == pytest.approx(399.6 / math.sqrt(15))
    model = compile_model(net, overrides_from_map(net, spread.k_mean_n_per_m))
    srcs = un.build_sources(model, un.Settings(map=spread, torque_std_nm=0.02, tension_std_n=0.3))
    by = {s.name: s for s in srcs.sources}
    # the map measures the dorsal tissue: the subcutaneous prior on the same path goes
    assert 'prior:subcutaneous_modulus' not in by and 'map:k_dorsum' in by
    cv = spread.k_sem_n_per_m / spread.k_mean_n_per_m
    assert by['map:k_dorsum'].sigma == pytest.approx(math.sqrt(math.log1p(cv * cv)))
    assert by['prior:palmar_modulus'].sigma == pytest.approx(math.log(1.6 / 0.6) / 4.0)
    assert by['input:mcp_torque'].sigma == 0.02
    assert by['input:pretension:distal_strap'].sigma == 0.3
    assert srcs.base_overrides == overrides_from_map(net, spread.k_mean_n_per_m)
    plain = un.build_sources(compile_model(net), un.Settings())
    assert plain.names == (
        'prior:subcutaneous_modulus',
        'prior:palmar_modulus',
        'prior:strap_stiffness',
    )
    assert un.build_sources(compile_model(net), un.Settings(priors=False)).names == ()


def test_errors_at_the_boundary(net: Network, tmp_path: Path) -> None:
    spread = read_map_spread(MAP)
    srcs = un.build_sources(compile_model(net), un.Settings(map=spread))
    with pytest.raises(ConfigError, match='not compiled with the sources'):
        un.Propagator(compile_model(net), srcs)
    with pytest.raises(ConfigError, match='input noise std must be finite'):
        un.build_sources(compile_model(net), un.Settings(torque_std_nm=-1.0))
    with pytest.raises(ConfigError, match='refresh_m'):
        un.Propagator(compile_model(net), un.Sources(()), refresh_m=-1.0)
    bad = net.with_effect('series_compliance', stiffness_n_per_m=3000.0)
    eff = bad.effects['series_compliance']
    object.__setattr__(eff, 'ci95', {'stiffness_n_per_m': (4000.0, 5000.0)})
    with pytest.raises(ConfigError, match='does not bracket'):
        un.effect_sources(bad)
    doc = load_yaml(MAP.read_text())
    del doc['summary']['k_dorsum_n_per_m']['std']
    p = tmp_path / 'map.yaml'
    p.write_text(dump_yaml(doc))
    with pytest.raises(ConfigError, match=r'no summary\.k_dorsum_n_per_m std'):
        read_map_spread(p)


@pytest.mark.parametrize('backend', ['compiled', 'reference'])
def test_first_order_matches_differences_of_real_solves(net: Network, backend: str) -> None:
    """Each source's column of G equals the central difference of two real solves at
    z = +-0.01 sigma (with an effect from a gap run's ci95, and both backends), where no
    site slips; at a load where one slips, that site is flagged."""
    aug = net.with_effect('series_compliance', stiffness_n_per_m=3000.0)
    object.__setattr__(
        aug.effects['series_compliance'], 'ci95', {'stiffness_n_per_m': (2000.0, 4500.0)}
    )
    model = compile_model(aug, backend=backend)
    srcs = un.build_sources(model, un.Settings(torque_std_nm=0.02, tension_std_n=0.3))
    assert 'effect:series_compliance.stiffness_n_per_m' in srcs.names
    prop = un.Propagator(model, srcs)
    slipping = solve_steady(model, model.inputs({**PRE, 'mcp_torque': -0.4}))
    flags = prop.update(slipping, estimate(model, slipping)).site_first_order
    assert flags[1] == int(un.FirstOrder.SLIP_TRANSITION)  # mc_near, at its bound
    u = model.inputs({**PRE, 'mcp_torque': -0.3})
    eq = solve_steady(model, u)
    # no contact or slip transition near (a breakpoint 1-2 sd away, CURVE_KINK, leaves the
    # derivatives over +-0.01 sigma smooth)
    near = prop.update(eq, estimate(model, eq)).site_first_order
    assert not np.isin(
        near, [un.FirstOrder.CONTACT_TRANSITION, un.FirstOrder.SLIP_TRANSITION]
    ).any()
    sens = prop.sensitivities(eq)
    for j, s in enumerate(srcs.sources):
        ys = []
        for z in (-0.01 * s.sigma, 0.01 * s.sigma):
            if s.input is not None:
                uz = u.copy()
                uz[model.input_index(s.input)] += z
                mz = model
            else:
                uz = u
                if s.effect is not None:
                    e = aug.effects[s.effect[0]]
                    v = e.params[s.effect[1]]
                    v = v * math.exp(z) if s.log else v + z
                    mz = compile_model(aug.with_effect(s.effect[0], **{s.effect[1]: v}))
                else:
                    assert s.overrides is not None
                    mz = compile_model(aug, s.overrides(z))
            ez = estimate(mz, solve_steady(mz, uz, guess=eq, history=History.zero(mz)))
            ys.append(
                np.concatenate([ez.translation.ravel(), ez.rotation.ravel(), ez.normal_force])
            )
        fd = (ys[1] - ys[0]) / (0.02 * s.sigma) * s.sigma
        n = len(fd)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(sens.G[:n, j], fd, atol=2e-3 * scale, err_msg=s.name)


@dataclass
class MonteCarlo:
    models: list[Model]
    z: np.ndarray  # (n, n_src)


@pytest.fixture(scope='module')
def monte_carlo(calibrated: tuple[Model, un.Sources]) -> MonteCarlo:
    """N_MC seeded draws of every source, one compiled model per draw."""
    model, srcs = calibrated
    return MonteCarlo(*drawn_models(model, srcs, N_MC, 16))


def coverage(
    calibrated: tuple[Model, un.Sources], mc: MonteCarlo, torque: float
) -> tuple[un.Uncertainty, np.ndarray, np.ndarray]:
    """The first-order uncertainty at a torque and the MC coverage of its 95% band per
    output (a component with zero std is covered where the sample equals the nominal)."""
    model, srcs = calibrated
    u = model.inputs({**PRE, 'mcp_torque': torque})
    eq = solve_steady(model, u, history=History.zero(model))
    est = estimate(model, eq)
    unc = un.Propagator(model, srcs).update(eq, est)
    assert unc.sources == srcs.names
    ys = []
    idx = [model.input_index(s.input) if s.input else -1 for s in srcs.sources]
    for mi, row in zip(mc.models, mc.z, strict=True):
        uu = u.copy()
        for i, zj in zip(idx, row, strict=True):
            if i >= 0:
                uu[i] += zj
        ys.append(outputs(estimate(mi, solve_steady(mi, uu, guess=eq, history=History.zero(mi)))))
    dev = np.abs(np.array(ys) - outputs(est))
    sd = stds(unc)
    cov = np.where(sd > 0, (dev <= 1.96 * sd).mean(axis=0), (dev <= 1e-9).mean(axis=0))
    return unc, sd, cov


def within(sd: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Per output: the band's coverage is within +-3 points of 95%, or the output is exact
    (zero std: a lifted site's force) and every sample equals it."""
    return np.where(sd > 0, np.abs(cov - 0.95) <= 0.03, cov == 1.0)


#: loads where every site is clear of a transition (first order must hold)
TRUSTED = [0.0, 0.45, -0.5]
#: loads with a site near lift-off (0.15: mc_far just lifted, pp_far at 1.1 N; -0.25:
#: mc_near lifted, pp_near at 0.5 N)
FLAGGED = [0.15, -0.25]


@pytest.mark.parametrize('torque', TRUSTED)
def test_band_covers_95_percent_where_trusted(
    calibrated: tuple[Model, un.Sources], monte_carlo: MonteCarlo, torque: float
) -> None:
    unc, sd, cov = coverage(calibrated, monte_carlo, torque)
    assert unc.trusted, unc.site_first_order
    # +-3 percentage points; the MC error of a 95% coverage with 1000 samples is 0.7 pp
    assert within(sd, cov).all(), (cov * 100).round(1)


@pytest.mark.parametrize('torque', FLAGGED)
def test_flag_raised_where_first_order_fails(
    calibrated: tuple[Model, un.Sources], monte_carlo: MonteCarlo, torque: float
) -> None:
    unc, sd, cov = coverage(calibrated, monte_carlo, torque)
    assert not unc.trusted
    assert (unc.site_first_order == int(un.FirstOrder.CONTACT_TRANSITION)).any()
    model, _ = calibrated
    for i in np.flatnonzero(unc.site_first_order == int(un.FirstOrder.CONTACT_TRANSITION)):
        assert f'contact_transition:{model.site_names[i]}' in unc.untrusted_because
    # and the flag is needed: some output's band misses by more than 3 points
    assert not within(sd, cov).all(), (cov * 100).round(1)


def test_breakpoint_near_enough_to_widen_a_std_is_flagged_at_0_6_nm(
    calibrated: tuple[Model, un.Sources], monte_carlo: MonteCarlo
) -> None:
    """At 0.6 N m no site is near a contact or slip transition, yet the phalanx plate's x
    translation is covered ~91%: pp_near's tangential displacement is ~1.2 sd past a
    breakpoint of its curve, on whose near side that output is 3.5x as sensitive. The
    breakpoint check flags it (CURVE_KINK), and the flag is needed: the band misses."""
    unc, sd, cov = coverage(calibrated, monte_carlo, 0.6)
    model, _ = calibrated
    kinked = [model.site_names[i] for i in np.flatnonzero(unc.site_first_order == 3)]
    assert 'pp_near' in kinked, unc.site_first_order
    assert not unc.trusted and 'curve_kink:pp_near' in unc.untrusted_because
    assert (unc.site_first_order != int(un.FirstOrder.CONTACT_TRANSITION)).all()
    assert not within(sd, cov).all(), (cov * 100).round(1)


def test_a_one_sided_response_is_named_with_its_source(net: Network) -> None:
    """At -0.5 N m with the shipped priors, real solves at -+2 sd of the subcutaneous
    modulus (without the propagation code) put a site's normal force on the same side of
    the nominal at both edges: a one-sided response. The estimate says so by name, and
    says that the check is pending until it ran."""
    base = un.nominal_overrides(net)
    model = compile_model(net, base)
    srcs = un.build_sources(model, un.Settings())
    u = model.inputs({**PRE, 'mcp_torque': -0.5})
    eq = solve_steady(model, u, history=History.zero(model))
    est = estimate(model, eq)
    sub = next(s for s in srcs.sources if s.name == 'prior:subcutaneous_modulus')
    edges = []
    for z in (-2.0 * sub.sigma, 2.0 * sub.sigma):
        mz = compile_model(
            net, {**base, **{k: base.get(k, 1.0) * v for k, v in sub.overrides(z).items()}}
        )
        edges.append(estimate(mz, solve_steady(mz, u, guess=eq, history=History.zero(mz))))
    up = edges[1].normal_force - est.normal_force
    down = est.normal_force - edges[0].normal_force
    assert ((up * down < 0.0) & (np.abs(up - down) > 0.1)).any(), (up, down)  # [N]
    prop = un.Propagator(model, srcs, defer_check=True)
    pending = prop.update(eq, est)
    assert pending.untrusted_because == ('check_pending',) and not pending.trusted
    assert prop.finish_check()
    unc = prop.update(eq, est)
    assert 'skewed:prior:subcutaneous_modulus' in unc.untrusted_because, unc.untrusted_because
    assert 'check_pending' not in unc.untrusted_because and not unc.trusted
    assert set(unc.nonlinear) == {w.split(':', 1)[1] for w in unc.departures}
    assert unc.nonlinear == prop.nonlinear_sources(eq, est)


def test_kinked_std_against_sampling() -> None:
    """The std of ``g.z + w (a.z - d)_+`` (the output across one breakpoint) against
    500k samples, and equal to first order far from the breakpoint."""
    rng = np.random.default_rng(5)
    g, a = np.array([1.0, -0.5, 0.3]), np.array([0.4, 0.8, -0.2])
    z = rng.standard_normal((500_000, 3))
    for w, d in ((2.5, 0.3), (-0.8, 0.0), (4.0, 1.2)):
        y = z @ g + w * np.maximum(z @ a - d, 0.0)
        r = un._kinked_std(g[None], a[None], np.array([[w]]), np.array([d]))
        assert r[0, 0] * np.linalg.norm(g) == pytest.approx(y.std(), rel=5e-3)
    far = un._kinked_std(g[None], a[None], np.array([[3.0]]), np.array([50.0]))
    assert far[0, 0] == pytest.approx(1.0, abs=1e-12)


def test_update_reuses_sensitivities_until_the_point_moves(
    calibrated: tuple[Model, un.Sources],
) -> None:
    model, srcs = calibrated
    prop = un.Propagator(model, srcs, refresh_m=5e-5)
    eq = solve_steady(model, model.inputs({**PRE, 'mcp_torque': -0.5}))
    a = prop.update(eq, estimate(model, eq))
    first = prop.sensitivity
    near = solve_steady(model, model.inputs({**PRE, 'mcp_torque': -0.5005}), guess=eq)
    assert np.abs(near.q - eq.q).max() < 5e-5
    b = prop.update(near, estimate(model, near))
    assert prop.sensitivity is first
    np.testing.assert_array_equal(a.translation_std, b.translation_std)
    far = solve_steady(model, model.inputs({**PRE, 'mcp_torque': -0.3}), guess=eq)
    c = prop.update(far, estimate(model, far))
    assert prop.sensitivity is not first
    fresh = un.Propagator(model, srcs).update(far, estimate(model, far))
    np.testing.assert_allclose(c.translation_std, fresh.translation_std, rtol=1e-12)
    np.testing.assert_allclose(c.pressure_std, fresh.pressure_std, rtol=1e-12)
    assert c.peak_pressure_std == pytest.approx(
        c.pressure_std[int(np.argmax(estimate(model, far).pressure))]
    )


def test_compiled_refresh_and_check_equal_the_numpy_definition(
    net: Network, calibrated: tuple[Model, un.Sources]
) -> None:
    """The refresh in one C call (kernel.sensitivities) and the per-input check in C
    (kernel.uncertainty_check) against the numpy path that defines them: G and the
    breakpoint check to 1e-9 at loads with a site lifted, slipping, near a breakpoint and
    in firm contact (and with an effect source), and the same flags, refreshes and stds
    over a swept sequence through lift-off."""
    model, srcs = calibrated
    aug = net.with_effect('series_compliance', stiffness_n_per_m=3000.0)
    object.__setattr__(
        aug.effects['series_compliance'], 'ci95', {'stiffness_n_per_m': (2000.0, 4500.0)}
    )
    m_aug = compile_model(aug)
    cases = [(model, srcs), (m_aug, un.build_sources(m_aug, un.Settings(torque_std_nm=0.02)))]
    widest = 1.0
    for m, s in cases:
        prop = un.Propagator(m, s)
        assert prop._kernel  # the compiled path is the one under test
        for tq in (0.3, 0.6, 0.15, -0.5):
            eq = solve_steady(m, m.inputs({**PRE, 'mcp_torque': tq}))
            fast = prop.sensitivities(eq, 1e-3)
            ref = prop.sensitivities(eq, 1e-3, kernel=False)
            scale = np.abs(ref.G).max()
            np.testing.assert_allclose(fast.G, ref.G, rtol=0.0, atol=1e-9 * scale)
            assert fast.state == ref.state
            assert fast.kink_ratio is not None and ref.kink_ratio is not None
            np.testing.assert_allclose(fast.kink_ratio, ref.kink_ratio, rtol=1e-9)
            widest = max(widest, float(ref.kink_ratio.max()))
    assert widest > un.KINK_RATIO  # a breakpoint near enough to flag was compared
    compiled, python = un.Propagator(model, srcs), un.Propagator(model, srcs)
    python._kernel = False
    eq = solve_steady(model, model.inputs({**PRE, 'mcp_torque': 0.15}))
    refreshes, flagged = 0, 0
    for i in range(120):
        u = model.inputs({**PRE, 'mcp_torque': 0.15 + 0.1 * math.sin(2 * math.pi * i / 120)})
        eq = solve_steady(model, u, guess=eq, history=eq.history, dt=1e-3)
        e = estimate(model, eq)
        before = compiled.sensitivity, python.sensitivity
        a, b = compiled.update(eq, e, 1e-3), python.update(eq, e, 1e-3)
        assert (compiled.sensitivity is not before[0]) == (python.sensitivity is not before[1])
        refreshes += compiled.sensitivity is not before[0]
        np.testing.assert_array_equal(a.site_first_order, b.site_first_order)
        assert a.peak_ambiguous == b.peak_ambiguous
        assert a.peak_pressure_std == pytest.approx(b.peak_pressure_std, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(stds(a), stds(b), rtol=1e-9, atol=1e-15)
        flagged += bool(a.site_first_order.any())
    assert refreshes > 5 and 0 < flagged < 120  # the sweep crosses zones and flags
    # an input the kernel cannot read in place (a strided view): the same result
    strided = compiled.update(eq, replace(e, pressure=np.repeat(e.pressure, 2)[::2]), 1e-3)
    np.testing.assert_array_equal(strided.site_first_order, a.site_first_order)
    assert strided.peak_pressure_std == a.peak_pressure_std


def test_a_deferred_refresh_leaves_its_range_for_after_the_publish(
    calibrated: tuple[Model, un.Sources], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Deferred, the update that refreshes returns before the refresh's range of reuse
    is taken and before its check is set up: both are done by the check's first part (or
    by the next update when an input comes first), and every result over a swept sequence
    is the one of the check run whole at each refresh (each input's stds, flags and
    reasons)."""
    model, srcs = calibrated
    deferred, whole = un.Propagator(model, srcs, defer_check=True), un.Propagator(model, srcs)
    boxes: list[int] = []
    take = deferred._box

    def counted(*args: Any) -> None:
        boxes.append(0)
        take(*args)

    monkeypatch.setattr(deferred, '_box', counted)
    eq = solve_steady(model, model.inputs({**PRE, 'mcp_torque': 0.15}))
    refreshes = 0
    for i in range(80):
        u = model.inputs({**PRE, 'mcp_torque': 0.15 + 0.1 * math.sin(2 * math.pi * i / 80)})
        eq = solve_steady(model, u, guess=eq, history=eq.history, dt=1e-3)
        e = estimate(model, eq)
        before, n_box = deferred.sensitivity, len(boxes) + (deferred._box_due is not None)
        a = deferred.update(eq, e, 1e-3)  # takes the last refresh's range if still due
        if deferred.sensitivity is not before:
            refreshes += 1
            assert len(boxes) == n_box and deferred.check_pending  # not this one's yet
            if i % 2:  # the check's parts between inputs; else the next input takes the range
                deferred.check_step()
                assert len(boxes) == n_box + 1
                deferred.finish_check()
                a = deferred.update(eq, e, 1e-3)
        b = whole.update(eq, e, 1e-3)
        if a.checked:
            assert a.untrusted_because == b.untrusted_because
        np.testing.assert_array_equal(a.site_first_order, b.site_first_order)
        np.testing.assert_array_equal(stds(a), stds(b))
    assert refreshes > 5


@pytest.fixture(scope='module')
def noisy(net: Network) -> tuple[Model, un.Sources]:
    """The shipped priors and noise on every input: six sources."""
    model = compile_model(net, un.nominal_overrides(net))
    settings = un.Settings(torque_std_nm=0.02, tension_std_n=0.3)
    return model, un.build_sources(model, settings)


@pytest.mark.parametrize('torque', [-1.0, 0.8])
def test_a_deferred_check_runs_one_source_at_a_time(
    noisy: tuple[Model, un.Sources], torque: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Deferred, a refresh's three-point check runs in parts (``check_step``): a part per
    source, its two solves, then the verdict. Every estimate until the last part says
    ``check_pending``, also those solved between the parts, and the verdict then is the one
    the check run whole gives at the refresh's operating point. A refresh during the parts
    drops them; a part that raises drops the check."""
    model, srcs = noisy
    n_src = len(srcs.sources)
    assert n_src >= 3 and any(s.input for s in srcs.sources)
    u = model.inputs({**PRE, 'mcp_torque': torque})
    eq = solve_steady(model, u, history=History.zero(model))
    est = estimate(model, eq)
    whole = un.Propagator(model, srcs).update(eq, est)
    assert whole.checked and whole.departures  # a verdict that names sources
    solves: list[float] = []

    def counted(*args: Any, **kwargs: Any) -> Any:
        solves.append(0.0)
        return solve_steady(*args, **kwargs)

    monkeypatch.setattr(un, 'solve_steady', counted)
    prop = un.Propagator(model, srcs, defer_check=True)
    first = prop.update(eq, est)
    sens = prop.sensitivity
    assert first.untrusted_because[0] == 'check_pending' and prop.check_pending
    assert not solves  # nothing of the check ran with the estimate
    # the live inputs between the parts: the next torque, solved from the refresh's point
    u2 = model.inputs({**PRE, 'mcp_torque': torque + 1e-5})
    eq2 = solve_steady(model, u2, guess=eq, history=eq.history)
    est2 = estimate(model, eq2)
    for k in range(n_src + 1):  # a part per source, then the verdict
        assert prop.check_step()
        assert len(solves) == 2 * min(k + 1, n_src)
        between = prop.update(eq2, est2)
        assert prop.sensitivity is sens  # no refresh: the same check goes on
        if k < n_src:
            assert between.untrusted_because[0] == 'check_pending' and not between.trusted
            assert not between.departures
    assert not prop.check_pending and not prop.check_step()
    done = prop.update(eq, est)
    assert done.departures == whole.departures
    assert done.untrusted_because == whole.untrusted_because
    # a refresh between parts drops them: the check that follows is the new point's
    prop.update(eq, est)
    far = solve_steady(model, model.inputs({**PRE, 'mcp_torque': 0.0}), guess=eq)
    prop.check_step()
    assert prop.update(far, estimate(model, far)).untrusted_because[0] == 'check_pending'
    assert prop.sensitivity is not sens and prop.check_pending
    assert prop.finish_check()
    ref = un.Propagator(model, srcs).update(far, estimate(model, far))
    assert prop.update(far, estimate(model, far)).untrusted_because == ref.untrusted_because
    # a part that raises drops the check: its estimates stay pending until the next refresh
    prop.update(eq, est)

    def broken(*_: Any, **__: Any) -> Any:
        raise RuntimeError('no memory')

    monkeypatch.setattr(un, 'solve_steady', broken)
    with pytest.raises(RuntimeError, match='no memory'):
        prop.check_step()
    assert not prop.check_pending and not prop.check_step()
    assert prop.update(eq, est).untrusted_because[0] == 'check_pending'
