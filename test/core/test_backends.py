"""The two backends agree: the compiled kernel (``_kernel.c``) equals the numpy reference
(forces and Jacobians at random states, steady states, backward-Euler steps, the history
update and outputs) on the shipped Maestro network with effects switched on and on a
strapped plate; and the backend is chosen once per compiled model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core import kernel, solvers
from phrii_sim_node.core.backend import Backend, compiled_available, compiled_module
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.core.model import Model, compile_model, evaluate, with_backend
from phrii_sim_node.core.network import Network, parse_network
from phrii_sim_node.core.solvers import History, implicit_step, prepare, solve_steady
from phrii_sim_node.io.config import load_network

import phrii_sim_node

from .nets import plate, plate_3d, single_unit, single_unit_3d

REPO = Path(__file__).resolve().parents[2]


def _networks() -> list[Network]:
    net = load_network(REPO / 'config' / 'maestro_index.yaml')
    return [
        net,
        net.with_effect('viscoelastic_relaxation', stiffness_ratio=2.0, tau_s=0.3),
        net.with_effect('co_contraction_thickening', gain_m_per_nm=0.004),
        net.with_effect('tissue_strain_stiffening', onset_strain=0.2, ratio=5.0),
        parse_network(plate(strap=True)),
        net.with_effect('interface_slip', mu=0.2),
        parse_network(single_unit_3d(0.5)),
        parse_network(plate_3d()),
    ]


def _models(backend: str = 'auto') -> list[Model]:
    return [compile_model(n, backend=backend) for n in _networks()]


def _pair(k: int) -> tuple[Model, Model]:
    """Network ``k`` on the compiled backend and on the numpy reference."""
    m = compile_model(_networks()[k])
    return m, with_backend(m, 'reference')


needs_kernel = pytest.mark.skipif(
    not compiled_available(), reason='kernel not built (running from the source tree)'
)


def test_kernel_built_where_installed() -> None:
    # the installed package (as CI and `ros2 run` use it) must carry the compiled kernel
    if 'site-packages' in (phrii_sim_node.__file__ or ''):
        assert compiled_available()


def _random_inputs(m, rng):  # type: ignore[no-untyped-def]
    u = m.default_inputs()
    for i, name in enumerate(m.input_names):
        if name.startswith('pretension:'):
            u[i] = rng.uniform(0.5, 10.0)
        elif not name.startswith('angle:'):
            u[i] = rng.uniform(-0.4, 0.4) if 'torque' in name else rng.uniform(-2.0, 2.0)
    return u


@needs_kernel
@pytest.mark.parametrize('k', range(8))
def test_kernel_forces_equal_reference(k: int) -> None:
    m = _models()[k]
    rng = np.random.default_rng(100 + k)
    for _ in range(20):
        prep = prepare(m, _random_inputs(m, rng))
        q = m.q_ref + rng.normal(0.0, 1e-3, m.n_dof)
        slip = rng.normal(0.0, 5e-4, (m.n_sites, m.dim - 1))
        relax = np.abs(rng.normal(0.0, 5e-4, m.n_sites))
        factor = rng.uniform(0.0, 1.0, m.n_sites)
        lam = rng.normal(0.0, 1.0, len(m.con_len))
        for v in (None, rng.normal(0.0, 0.05, m.n_dof)):
            dyn = None if v is None else (q - v, v, 1.0)  # velocity (q - q0)/dt = v
            # tol = inf: the kernel evaluates once at the start point and returns it
            got = kernel.newton(
                m, prep, q, lam, slip, relax, factor, dyn, np.inf, 0, solvers.MAX_STEP_M
            )
            assert got is not None
            qk, _lk, fk, it, _ = got
            assert it == 0
            np.testing.assert_array_equal(qk, q)
            ref = evaluate(m, prep, q, v, slip, relax, factor, 'clip', jacobian=True)
            for name in ('f', 'K', 'C', 'delta', 'fn', 'ft', 'f_trial', 'ut', 'tension'):
                a, b = getattr(fk, name), getattr(ref, name)
                if a is None or b is None:
                    assert a is None and b is None, name
                    continue
                scale = max(1.0, float(np.abs(b).max(initial=0.0)))
                np.testing.assert_allclose(a, b, atol=1e-11 * scale, rtol=0, err_msg=name)


@needs_kernel
@pytest.mark.parametrize('k', range(8))
def test_kernel_steady_state_and_step_equal_reference(k: int) -> None:
    m, r = _pair(k)
    rng = np.random.default_rng(200 + k)
    for _ in range(6):
        u = _random_inputs(m, rng)
        hist = History.zero(m)
        fast = solve_steady(m, u, history=hist)
        # the next 1 ms input: a small change, as at 1 kHz
        u_next = u + rng.uniform(-0.02, 0.02, u.size) * (u != 0.0)
        step = implicit_step(m, u_next, fast, 1e-3)
        slow = solve_steady(r, u, history=hist)
        slow_step = implicit_step(r, step.u, slow, 1e-3)
        for ref in (slow,):
            np.testing.assert_allclose(fast.q, ref.q, atol=1e-11, rtol=0)
            np.testing.assert_allclose(fast.lam, ref.lam, atol=1e-7, rtol=1e-9)
            np.testing.assert_allclose(fast.forces.fn, ref.forces.fn, atol=1e-8, rtol=0)
            np.testing.assert_allclose(fast.history.slip, ref.history.slip, atol=1e-11)
        assert fast.residual <= 1e-10
        np.testing.assert_allclose(step.q, slow_step.q, atol=1e-11, rtol=0)
        assert step.v is not None and slow_step.v is not None
        np.testing.assert_allclose(step.v, slow_step.v, atol=1e-8, rtol=0)


def _finished_like_reference(
    m: Model, r: Model, seq: list[np.ndarray], rot: list[float] | None = None
) -> set[int]:
    """Steps ``seq`` with the compiled model ``m`` (history and outputs from
    kernel.finish) and the reference ``r``; asserts them equal; the contact states seen
    (and into ``rot`` the largest |rotation| of each step)."""
    from phrii_sim_node.core.estimator import Estimator

    fast, slow = Estimator(m), Estimator(r)
    states: set[int] = set()
    for i, u in enumerate(seq):
        a = fast.step(0.1 * i, u)
        b = slow.step(0.1 * i, u)
        assert a.equilibrium.finished is not None and b.equilibrium.finished is None
        np.testing.assert_allclose(
            a.equilibrium.history.slip, b.equilibrium.history.slip, atol=1e-11, rtol=0
        )
        np.testing.assert_allclose(
            a.equilibrium.history.relax, b.equilibrium.history.relax, atol=1e-11, rtol=0
        )
        ea, eb = a.estimate, b.estimate
        np.testing.assert_array_equal(ea.state, eb.state)
        states |= set(ea.state.tolist())
        for name, atol in (
            ('translation', 1e-11),
            ('rotation', 1e-9),
            ('site_position', 1e-11),
            ('normal_force', 1e-8),
            ('tangential_force', 1e-8),
            ('pressure', 1e-3),
            ('strap_tension', 1e-8),
        ):
            np.testing.assert_allclose(
                getattr(ea, name), getattr(eb, name), atol=atol, rtol=0, err_msg=name
            )
        assert ea.peak_pressure == pytest.approx(eb.peak_pressure, abs=1e-3)
        assert ea.state.dtype == eb.state.dtype
        if rot is not None:
            rot.append(float(np.abs(ea.rotation).max()))
    return states


@needs_kernel
@pytest.mark.parametrize('k', range(6))
def test_kernel_history_and_outputs_equal_reference(k: int) -> None:
    """The C history update and outputs (kernel.finish) against solvers._update_history and
    outputs.estimate, along quasi-static sequences through lift-off and gross slip."""
    from phrii_sim_node.core.model import ContactState

    m, r = _pair(k)
    rng = np.random.default_rng(300 + k)
    base = _random_inputs(m, rng)
    for i, n in enumerate(m.input_names):
        if n.startswith('pretension:'):
            base[i] = 2.5  # low enough for the torques below to lift a plate end
    tq = [i for i, n in enumerate(m.input_names) if 'torque' in n]
    seq = []
    for t in (0.0, 0.2, 0.45, 0.45, -0.3, -0.45, 0.1, 0.0):
        u = base.copy()
        u[tq] = t
        seq.append(u)
    states = _finished_like_reference(m, r, seq)
    # the sequences reach what the C code has to get right, not only plain contact
    assert int(ContactState.LIFTED_OFF) in states
    if k == 5:
        assert int(ContactState.SLIPPING) in states


@needs_kernel
def test_kernel_history_and_outputs_equal_reference_3d() -> None:
    """kernel.finish in 3D (slip return-mapped per tangential component, the best-fit
    rotation by Horn's quaternion) against the reference's update and Kabsch SVD, along a
    sequence of the 3D plate through lift-off and gross slip, turned about an oblique axis."""
    from phrii_sim_node.core.model import ContactState

    m, r = _pair(7)
    assert m.dim == 3 and m.input_names == ('torque', 'push', 'shear', 'pretension:st')
    seq = [(0, 0, 0), (0.05, 1, 0), (0.15, 1, 0.5), (0.15, 1, 2), (-0.15, 2, -2), (-0.3, 0.5, 0)]
    rows = [np.array([t, p, s, 3.0]) for t, p, s in [*seq, (0.0, 0.5, 1.5), (0.0, 0.0, 0.0)]]
    rot: list[float] = []
    states = _finished_like_reference(m, r, rows, rot)
    assert {int(ContactState.LIFTED_OFF), int(ContactState.SLIPPING)} <= states
    assert rot[-1] > 0.05  # turned about all three axes on the way (and left so)
    # a 2D-sized bone buffer (R 2 x 2 and origin per bone) is refused, never read past
    prep = prepare(m, np.array([0.1, 1.0, 0.5, 3.0]))
    h = History.zero(m)
    got = kernel._solve(
        m, prep, m.q_ref, np.zeros(len(m.con_len)), h.slip, h.relax, np.zeros(m.n_sites),
        None, 1e-10, 60, solvers.MAX_STEP_M,
    )  # fmt: skip
    (q, *_), inp, tail = got
    lay = kernel.layout(m, solvers.MAX_STEP_M)
    aints, astat = kernel._attachment_layout(m)
    bone = kernel._bone_row(prep)
    out = np.empty(kernel.finish_len(m))
    compiled_module().finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone, out)
    with pytest.raises(ValueError, match='bone'):
        compiled_module().finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone[:6], out)


@needs_kernel
def test_kernel_finish_refuses_a_bad_layout() -> None:
    """A layout that does not fit the network is refused with ValueError, never read past."""
    m = _models()[0]
    prep = prepare(m, m.inputs({'mcp_torque': 0.1, 'pretension:proximal_strap': 3.0}))
    h = History.zero(m)
    got = kernel._solve(
        m,
        prep,
        m.q_ref,
        np.zeros(len(m.con_len)),
        h.slip,
        h.relax,
        np.zeros(m.n_sites),
        None,
        1e-10,
        60,
        solvers.MAX_STEP_M,
    )
    assert got is not None
    (q, *_), inp, tail = got
    lay = kernel.layout(m, solvers.MAX_STEP_M)
    aints, astat = kernel._attachment_layout(m)
    bone = np.concatenate([prep.bone_R.reshape(-1, 4), prep.bone_o], axis=1)
    out = np.empty(4 * m.n_sites + 3 * len(m.attachment_names) + len(m.strap_names))
    k = compiled_module()
    k.finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone, out)  # the real layout: fine
    wrong_node = aints.copy()
    wrong_node[4] = m.n_nodes  # first attachment's first node id out of range
    with pytest.raises(ValueError, match='aints'):
        k.finish(lay.ints, lay.stat, inp, tail, q, wrong_node, astat, bone, out)
    with pytest.raises(ValueError, match='astat'):
        k.finish(lay.ints, lay.stat, inp, tail, q, aints, astat[:-1], bone, out)
    with pytest.raises(ValueError, match='bone'):
        k.finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone[:1], out)
    with pytest.raises(ValueError, match='out'):
        k.finish(lay.ints, lay.stat, inp, tail, q, aints, astat, bone, out[:-1])


@needs_kernel
def test_kernel_failure_gives_the_reference_reason() -> None:
    # one iteration allowed: the kernel does not converge and raises with the reference
    # Newton's reason (the same message, residual included, with or without the kernel)
    m, r = _pair(0)
    u = m.inputs({'mcp_torque': 0.45, 'pretension:proximal_strap': 2.0})
    prep = prepare(m, u)
    rest = (prep, m.q_ref.copy(), np.zeros(len(m.con_len)), History.zero(m))
    with pytest.raises(solvers.SolverError) as with_kernel:
        solvers._newton(m, *rest, np.zeros(m.n_sites), None, 1e-10, 1)
    with pytest.raises(solvers.SolverError) as without:
        solvers._newton(r, *rest, np.zeros(m.n_sites), None, 1e-10, 1)
    assert str(with_kernel.value) == str(without.value)
    assert 'did not converge in 1 iterations' in str(with_kernel.value)


@needs_kernel
@pytest.mark.parametrize('k', [0, 2, 5])
def test_static_solves_reuse_the_buffer_only_while_the_torque_alone_moves(k: int) -> None:
    # a controller's stream (torque moving each input), then a pretension change and an
    # angle change: each solve equals the kernel's from inputs prepared afresh, exactly,
    # and the input buffer is kept only while the other inputs stay as they were
    m = compile_model(_networks()[k])
    rng = np.random.default_rng(400 + k)
    u = _random_inputs(m, rng)
    torque = [i for i, n in enumerate(m.input_names) if 'torque' in n]
    pre = m.pretension_index
    angle = [i for i, n in enumerate(m.input_names) if n.startswith('angle:')]
    stream = []
    for _ in range(4):
        u = u.copy()
        u[torque] += rng.uniform(-0.02, 0.02, len(torque))
        stream.append((u, True))
    for cols in (pre, angle):
        if len(cols):
            u = u.copy()
            u[cols] += 0.05
            stream.append((u, False))
    eq, template = None, None
    for u, same in stream:
        hist = History.zero(m) if eq is None else eq.history
        got = solve_steady(m, u, guess=eq, history=hist, dt=1e-3)
        kept = solvers._static_inputs(m, u)[1]
        if template is not None:
            assert (kept is template) == same
        template = kept
        q0 = m.q_ref if eq is None else eq.q
        lam0 = np.zeros(len(m.con_len)) if eq is None else eq.lam
        factor = solvers.relax_factor(m, 1e-3)
        args = (q0, lam0, hist.slip, hist.relax, factor, None, 1e-10, 60, solvers.MAX_STEP_M)
        q, lam, f, _, _, fin = kernel.newton_finished(m, prepare(m, u), *args)
        np.testing.assert_array_equal(got.q, q)
        np.testing.assert_array_equal(got.lam, lam)
        np.testing.assert_array_equal(got.forces.fn, f.fn)
        np.testing.assert_array_equal(got.history.relax, fin.relax)
        np.testing.assert_array_equal(got.finished.translation, fin.translation)
        np.testing.assert_array_equal(got.prep.moment_tau, prepare(m, u).moment_tau)
        eq = got


def test_fallbacks_off_raises_at_once() -> None:
    # a Newton that cannot converge in one iteration: with fallbacks the solve still
    # succeeds (pseudo-transient settling), without them it raises Newton's reason
    m = _models()[0]
    u = m.inputs({'mcp_torque': 0.45, 'pretension:proximal_strap': 2.0})
    only_newton = r'did not converge in 1 iterations \(residual [^;]*\)$'  # no fall-backs
    with pytest.raises(solvers.SolverError, match=only_newton):
        solve_steady(m, u, history=History.zero(m), max_iter=1, fallbacks=False)
    eq = solve_steady(m, u, history=History.zero(m), max_iter=1)
    assert eq.residual <= 1e-10


@pytest.mark.parametrize('k', range(5))
def test_attachment_outputs_2d_equal_general_form(k: int) -> None:
    from phrii_sim_node.core.outputs import _attachments, _attachments_2d

    m = _models()[k]
    rng = np.random.default_rng(300 + k)
    for _ in range(10):
        u = m.default_inputs()
        for i, name in enumerate(m.input_names):
            if name.startswith('angle:'):
                u[i] = rng.uniform(-0.5, 0.5)
        prep = prepare(m, u)
        q = m.q_ref + rng.normal(0.0, 2e-3, m.n_dof)
        t2, r2 = _attachments_2d(m, q, prep)
        tg, rg = _attachments(m, q.reshape(-1, 2), prep)
        np.testing.assert_allclose(t2, tg, atol=1e-15, rtol=0)
        np.testing.assert_allclose(r2, rg, atol=1e-14, rtol=0)


def test_backend_is_chosen_once_per_model() -> None:
    net = _networks()[0]
    ref = compile_model(net, backend='reference')
    assert ref.backend is Backend.REFERENCE
    if compiled_available():
        assert compile_model(net).backend is Backend.COMPILED
    with pytest.raises(ConfigError, match='unknown backend'):
        compile_model(net, backend='gpu')


def test_compiled_backend_covers_3d() -> None:
    net3 = parse_network(plate_3d())
    want = Backend.COMPILED if compiled_available() else Backend.REFERENCE
    assert compile_model(net3).backend is want


@needs_kernel
@pytest.mark.parametrize('k', range(8))
@pytest.mark.parametrize('friction', ['clip', 'none'])
def test_kernel_forces_at_a_state_equal_reference(k: int, friction: str) -> None:
    """kernel.forces, what the dynamics' right-hand side calls, in both friction laws."""
    m, r = _pair(k)
    rng = np.random.default_rng(400 + k)
    for _ in range(10):
        prep = prepare(m, _random_inputs(m, rng))
        q = m.q_ref + rng.normal(0.0, 1e-3, m.n_dof)
        slip = rng.normal(0.0, 5e-4, (m.n_sites, m.dim - 1))
        relax = np.abs(rng.normal(0.0, 5e-4, m.n_sites))
        factor = rng.uniform(0.0, 1.0, m.n_sites)
        for v in (None, rng.normal(0.0, 0.05, m.n_dof)):
            got = solvers.forces(m, prep, q, v, slip, relax, factor, friction, True)
            ref = solvers.forces(r, prep, q, v, slip, relax, factor, friction, True)
            for name in ('f', 'K', 'C', 'delta', 'fn', 'ft', 'f_trial', 'ut', 'tension'):
                a, b = getattr(got, name), getattr(ref, name)
                if a is None or b is None:
                    assert a is None and b is None, name
                    continue
                scale = max(1.0, float(np.abs(b).max(initial=0.0)))
                np.testing.assert_allclose(a, b, atol=1e-11 * scale, rtol=0, err_msg=name)


@needs_kernel
def test_simulate_equal_on_both_backends() -> None:
    m, r = _pair(4)  # the strapped plate
    u = m.inputs({'push': 1.0, 'torque': 0.02})
    x0 = solvers.pack(m, m.q_ref, np.zeros(m.n_dof), History.zero(m))
    for method in ('RK45', 'Radau'):
        a = solvers.simulate(m, x0, 0.05, u, method=method, t_eval=np.linspace(0, 0.05, 6))
        b = solvers.simulate(r, x0, 0.05, u, method=method, t_eval=np.linspace(0, 0.05, 6))
        np.testing.assert_allclose(a.x, b.x, atol=1e-9, rtol=1e-7)


@pytest.mark.parametrize('backend', ['reference', 'compiled'])
def test_jacobians_match_differences_inside_the_contact_band(backend: str) -> None:
    """K and C equal central differences of the forces where the compression is inside
    the normal curve's smoothing band, a damped site pressing in (the gate's own slope
    times the damping force belongs in K; the friction bound moves with it in C)."""
    if backend == 'compiled' and not compiled_available():
        pytest.skip('kernel not built')
    m = compile_model(parse_network(single_unit(mu=0.3, visc=2000.0)), backend=backend)
    prep = prepare(m, m.inputs({'push': 0.0, 'shear': 0.0}))
    q = m.q_ref + np.array([2e-4, -5e-6])  # 5 um into the +-20 um band, sheared
    v = np.array([0.01, -0.2])  # pressing in: the damping force is what holds contact
    slip, relax, fac = np.zeros((1, 1)), np.zeros(1), np.ones(1)
    f = solvers.forces(m, prep, q, v, slip, relax, fac, 'clip', True)
    assert f.fn[0] > 0.0 and abs(f.delta[0]) < m.smoothing
    eps = 1e-10
    for k in range(m.n_dof):
        dq = np.zeros(m.n_dof)
        dq[k] = eps
        fp = solvers.forces(m, prep, q + dq, v, slip, relax, fac, 'clip', True).f
        fm = solvers.forces(m, prep, q - dq, v, slip, relax, fac, 'clip', True).f
        assert f.K is not None and f.C is not None
        np.testing.assert_allclose(f.K[:, k], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-3)
        vp = solvers.forces(m, prep, q, v + dq * 1e4, slip, relax, fac, 'clip', True).f
        vm = solvers.forces(m, prep, q, v - dq * 1e4, slip, relax, fac, 'clip', True).f
        np.testing.assert_allclose(f.C[:, k], (vp - vm) / (2e4 * eps), rtol=1e-5, atol=1e-6)


def test_dynamic_estimator_keeps_converging_through_contact_onset() -> None:
    """A 1 kHz sine in dynamic mode: sites pass through the contact band with damping
    (the step that failed before the gate's slope was in the Jacobian)."""
    from phrii_sim_node.core.estimator import Estimator, Mode

    m = _models()[0]
    e = Estimator(m, mode=Mode.DYNAMIC)
    pre = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}
    iters = [
        e.step(
            i * 1e-3, m.inputs({**pre, 'mcp_torque': 0.3 * np.sin(i * 0.05)})
        ).equilibrium.iterations
        for i in range(150)
    ]
    assert max(iters) < 30
