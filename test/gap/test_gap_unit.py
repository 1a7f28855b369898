"""Gap workflow: units (pose algebra, the fast path equals the estimator, error paths)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core import estimator
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.core.network import EFFECTS
from phrii_sim_node.gap import data, runner, synth
from phrii_sim_node.io import session
from phrii_sim_node.io.config import default_model_config, load_network

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'maestro_index.yaml'


def test_relative_pose_recovers_planar_transform() -> None:
    rng = np.random.default_rng(3)
    n = 20
    t = (np.arange(n) * 0.01).astype(np.float64)
    yaw = 0.7
    th = rng.uniform(-0.2, 0.2, n)
    rel = rng.uniform(-0.01, 0.01, (n, 2))
    c, s = np.cos(yaw), np.sin(yaw)
    hp = np.array([0.3, 0.1, 0.8])
    world = hp[None, :2] + np.stack(
        [c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], 1
    )
    hand = session.Mocap(t, np.repeat(hp[None], n, 0), synth._quat_z(np.full(n, yaw)))
    att = session.Mocap(t, np.c_[world, np.full(n, 0.8)], synth._quat_z(yaw + th))
    out = data.relative_pose(hand, att)
    np.testing.assert_allclose(out.y[:, 0], th, atol=1e-12)
    np.testing.assert_allclose(out.y[:, 1:], rel, atol=1e-12)


def test_fast_path_equals_estimator() -> None:
    net = load_network(CONFIG)
    model = compile_model(net)
    times = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    u = np.array([model.inputs(mcp_torque=tq) for tq in (0.0, 0.2, 0.4, -0.3, 0.0)])
    ref = estimator.run(model, times, u)
    eqs = runner.solve_sequence(model, times, u)
    eqs2 = runner.solve_sequence(model, times, u, warm=eqs[::-1])  # any warm start
    for r, e, e2 in zip(ref, eqs, eqs2, strict=True):
        np.testing.assert_allclose(e.q, r.equilibrium.q, atol=1e-10)
        np.testing.assert_allclose(e2.q, r.equilibrium.q, atol=1e-10)
    out = runner.outputs_of(model, eqs)
    np.testing.assert_allclose(out[:, 0], [r.estimate.rotation[0, 2] for r in ref], atol=1e-12)


def _python_rows(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the solves that :func:`runner.track_sequence` leaves to Python."""
    calls = [0]
    solve = runner._solve

    def counted(*a: object, **k: object) -> object:
        calls[0] += 1
        return solve(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, '_solve', counted)
    return calls


def _slipping_relaxing(mu: float) -> object:
    from phrii_sim_node.gap import catalogue

    net = load_network(CONFIG)
    net = catalogue.switched_on(net, 'interface_slip', {'mu': mu})
    net = catalogue.switched_on(
        net, 'viscoelastic_relaxation', {'stiffness_ratio': 1.0, 'tau_s': 0.3}
    )
    return compile_model(net)


@pytest.mark.parametrize('c_iterations', [60, 2])
def test_compiled_sequence_equals_the_python_path(
    monkeypatch: pytest.MonkeyPatch, c_iterations: int
) -> None:
    """The rows solved in C equal solve_sequence's bit for bit: slip sub-steps, relaxation,
    pretension steps, a repeated time, warm starts; with 2 C iterations most rows fail in
    C and are handed back to Python, which must give the same answer."""
    model: Any = _slipping_relaxing(0.15)
    assert runner.compiled_sequence(model)
    times = np.r_[0.0, np.arange(1, 41) * 0.05, 2.0, 2.0, np.arange(1, 21) * 0.13 + 2.0]
    tq = np.r_[0.0, np.linspace(0.1, 0.6, 20), np.full(20, -0.5), 0.0, 0.0, np.full(20, 0.3)]
    pre = np.r_[np.full(21, 5.0), np.full(22, 8.0), np.full(20, 2.0)]
    u = np.tile(model.default_inputs(), (len(times), 1))
    u[:, model.input_index('mcp_torque')] = tq
    for k, name in enumerate(model.input_names):
        if name.startswith('pretension:'):
            u[:, k] = pre * (1.0 + 0.1 * k)  # the straps at different pretensions
    eqs = runner.solve_sequence(model, times, u, None, 0.01)
    other: Any = _slipping_relaxing(0.25)  # warm starts from another model's run
    warm_eqs = runner.solve_sequence(other, times, u, None, 0.01)
    warm = runner.track_sequence(other, times, u, None, 0.01)
    eqs2 = runner.solve_sequence(model, times, u, warm_eqs, 0.01)
    kernel_sequence = runner.kernel.sequence

    def fewer(*a: Any) -> tuple[int, int]:
        return kernel_sequence(*a[:10], c_iterations, *a[11:])

    monkeypatch.setattr(runner.kernel, 'sequence', fewer)
    calls = _python_rows(monkeypatch)
    tr = runner.track_sequence(model, times, u, None, 0.01)
    assert calls[0] > 0
    if c_iterations == 2:
        assert calls[0] > len(times) // 2  # most rows went back to Python
    else:  # the first row and the sub-steps across the two pretension changes
        assert calls[0] <= 3
    np.testing.assert_array_equal(tr.q, np.array([e.q for e in eqs]))
    np.testing.assert_array_equal(tr.lam, np.array([e.lam for e in eqs]))
    np.testing.assert_array_equal(tr.channels(), runner.outputs_of(model, eqs))
    U = model.n_sites
    slip = np.array([e.history.slip[:, 0] for e in eqs])
    np.testing.assert_array_equal(tr.out[:, :U], slip)
    np.testing.assert_array_equal(tr.out[:, U : 2 * U], [e.history.relax for e in eqs])
    assert np.abs(slip).max() > 1e-6  # the sites slipped
    # steps into rows after a slipping row, within one pretension: sub-steps (in C at 60)
    U_ = model.n_sites
    slipping = (tr.out[:-1, 2 * U_ : 3 * U_] == 2).any(axis=1)
    long_step = np.diff(times) > 1.5 * 0.01
    same = (np.diff(pre) == 0) & (np.diff(tq) != 0)
    assert np.count_nonzero(slipping & long_step & same) >= 5
    tr2 = runner.track_sequence(model, times, u, warm, 0.01)
    np.testing.assert_array_equal(tr2.q, np.array([e.q for e in eqs2]))
    np.testing.assert_array_equal(tr2.channels(), runner.outputs_of(model, eqs2))


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp('tiny')
    bag, truth = d / 'bag', d / 'TRUTH.yaml'
    rc = cli.main(
        [
            'synth',
            '--effect',
            'tissue_strain_stiffening',
            '--seed',
            '5',
            '--out',
            str(bag),
            '--truth',
            str(truth),
            '--protocol',
            'single',
        ]
    )
    assert rc == 0
    return bag, truth


def test_synth_hides_effect_names_in_bag(tiny_bag: tuple[Path, Path]) -> None:
    bag, truth = tiny_bag
    blob = b''.join(p.read_bytes() for p in bag.rglob('*') if p.is_file())
    for name in EFFECTS:
        assert name.encode() not in blob
    assert 'tissue_strain_stiffening' in truth.read_text()


def test_points_from_session(tiny_bag: tuple[Path, Path]) -> None:
    sess, rel = data.read_measured(tiny_bag[0])
    pts = data.make_points(sess.schedule, rel)
    assert pts.n > 30
    # the synthetic noise is 0.002 rad and 0.2 mm relative (plus jitter)
    assert 0.0015 < pts.noise_raw[0] < 0.0035
    assert 1.5e-4 < pts.noise_raw[1] < 3.5e-4
    assert abs(pts.time_offset) < 0.03


def test_missing_bag_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(['run', '--measured', str(tmp_path / 'nope'), '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and 'does not exist' in err[0]
    assert not (tmp_path / 'o').exists()


def test_missing_mocap_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = session.Session(session.schedule(session.maestro_protocol(pretensions=(2.0,))))
    session.write_session_bag(tmp_path / 'b', s)
    rc = cli.main(['run', '--measured', str(tmp_path / 'b'), '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err
    assert rc == 1 and '/mocap/hand' in err
    assert not (tmp_path / 'o').exists()


def test_nan_in_mocap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sched = session.schedule(session.maestro_protocol(pretensions=(2.0,), torques=(0.2,)))
    t = np.arange(0.0, 2.0, 0.01)
    pos = np.zeros((len(t), 3))
    pos[5, 1] = np.nan
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    s = session.Session(sched, session.Mocap(t, pos, q), session.Mocap(t, pos.copy(), q))
    session.write_session_bag(tmp_path / 'b', s)
    rc = cli.main(['run', '--measured', str(tmp_path / 'b'), '--out', str(tmp_path / 'o')])
    assert rc == 1 and 'NaN' in capsys.readouterr().err


def test_synth_refuses_unknown_effect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(
        [
            'synth',
            '--effect',
            'magic',
            '--seed',
            '1',
            '--out',
            str(tmp_path / 'b'),
            '--truth',
            str(tmp_path / 't.yaml'),
        ]
    )
    assert rc == 1 and 'unknown effect' in capsys.readouterr().err
    assert not (tmp_path / 'b').exists() and not (tmp_path / 't.yaml').exists()


def test_console_script_help() -> None:
    out = subprocess.run(
        [sys.executable, '-m', 'phrii_sim_node.cli.gap', '--help'],
        capture_output=True,
        text=True,
        check=True,
    )
    assert 'run' in out.stdout and 'synth' in out.stdout and 'plan' in out.stdout


#: phrii-gap in a fresh process (one thread, whatever ran in this one: a Dask client
#: leaves a thread behind), with a sleeping thread beside it when argv[1] is 'thread'
_GAP = """
import sys, threading, time
if sys.argv[1] == 'thread':
    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
from phrii_sim_node.cli.gap import main
sys.exit(main(sys.argv[2:]))
"""

#: prints the child processes of a pid while it runs (until terminated), by conftest's
#: ``children``; argv: the pid, the folder of conftest.py
_PROBE = """
import signal, sys, time
seen = set()
def out(*_):
    print(' '.join(map(str, seen)), flush=True); sys.exit(0)
signal.signal(signal.SIGTERM, out)
sys.path.insert(0, sys.argv[2])
from conftest import children
while True:
    seen.update(children(int(sys.argv[1])))
    time.sleep(0.002)
"""


def _gap_watched(argv: list[str], beside: bool) -> set[int]:
    """phrii-gap ``argv`` in a fresh process (status 0), a thread beside it if ``beside``;
    the child processes it had meanwhile, polled from /proc by a third process."""
    gap = subprocess.Popen([sys.executable, '-c', _GAP, 'thread' if beside else '-', *argv])
    probe = subprocess.Popen(
        [sys.executable, '-c', _PROBE, str(gap.pid), str(Path(__file__).parents[1])],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert gap.wait(timeout=120) == 0
    finally:
        probe.terminate()
        out, _ = probe.communicate()
    return {int(p) for p in out.split()}


def test_one_process_and_two_give_the_same_report(
    tiny_bag: tuple[Path, Path], tmp_path: Path
) -> None:
    """Every parallel job starts from the same warm starts, whichever process runs it, so
    the report does not depend on ``--jobs`` (before, fits differed from about the 9th
    digit: a serial refinement inherited the candidate fit's equilibria, a process did not).
    Beside another thread (a threaded caller: a Dask worker's) the run forks no worker, as
    a fork beside threads may hang, and gives the same report."""
    reps, children = [], []
    for j, beside in (('1', False), ('2', False), ('2', True)):
        out = tmp_path / f'{j}{"t" if beside else ""}'
        argv = ['run', '--measured', str(tiny_bag[0]), '--out', str(out), '--jobs', j]
        children.append(_gap_watched([*argv, '--no-sensitivity', '--no-plots'], beside))
        rep = json.loads((out / 'report.json').read_text())
        rep.pop('run_time_s')
        reps.append(json.dumps(rep, sort_keys=True).replace(str(out), 'OUT'))
    assert reps[0] == reps[1] == reps[2]
    assert children[0] == set() and len(children[1]) >= 2 and children[2] == set(), children


def test_a_fit_that_never_solves_is_a_failed_fit(
    tiny_bag: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A candidate whose model cannot be solved at any point of its fit (seen with series
    compliance hidden at 2 kN/m on another hand) is a failed fit scored at the penalty,
    not a crash; and a failed run never leaves another point's outputs behind."""
    from phrii_sim_node.core.errors import SolverError
    from phrii_sim_node.gap import fit as gfit

    net = load_network(CONFIG)
    sessions = cli.load_sessions(net, [str(tiny_bag[0])])
    params = gfit.prior_params(net)
    start = {p.name: p.nominal for p in params}
    obj = gfit.Objective(net, sessions, params, ())
    x = np.array([p.to_x(p.nominal) for p in params])
    assert np.all(obj(x) != gfit.PENALTY) and len(obj.last_f) == 1

    def fails(*args: Any, **kw: Any) -> Any:
        raise SolverError('steady-state Newton did not converge (injected)')

    monkeypatch.setattr(sessions[0].runner, 'run', fails)
    assert np.all(obj(x) == gfit.PENALTY) and obj.last_f == []
    f = gfit.fit(net, sessions, params, (), start, max_nfev=3)
    assert f.failed and f.chi2 == pytest.approx(gfit.PENALTY**2 * f.n_res)
    assert np.all(np.isnan(f.pred[0])) and f.cv_z.shape == f.z.shape


def test_synth_refuses_a_truth_that_turns_the_plate_over(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A strap of 2 kN/m at 3 N and +0.5 N m turns the shipped plate 100 deg about one
    site: no session a user could record, so synth says so and writes nothing."""
    bag = tmp_path / 'bag'
    args = ['synth', '--effect', 'strap_elasticity', '--param']
    args += ['strap_elasticity.stiffness_n_per_m=2000', '--seed', '4', '--out', str(bag)]
    args += ['--truth', str(tmp_path / 'T.yaml'), '--protocol', 'short', '--torque-rate', '200']
    assert cli.main(args) == 1
    err = capsys.readouterr().err
    assert 'turns the attachment over' in err and 'pretension 3.0 N' in err, err
    assert not bag.exists() and not (tmp_path / 'T.yaml').exists()


def test_a_model_that_turns_the_plate_over_is_a_failed_run(tiny_bag: tuple[Path, Path]) -> None:
    """The fit's objective treats a model whose plate turns over (here a 1.5 kN/m strap at
    5 N and 0.5 N m) as a failed run: outside the model's domain, where the quasi-static
    path has more than one branch (one run from two warm starts differed by 1.4 rad)."""
    from phrii_sim_node.gap import fit as gfit
    from phrii_sim_node.gap import workflow

    net = load_network(CONFIG)
    sessions = cli.load_sessions(net, [str(tiny_bag[0])])
    params = workflow.params_for(net, ('strap_elasticity',))
    obj = gfit.Objective(net, sessions, params, ('strap_elasticity',))
    val = {p.name: p.nominal for p in params}
    for k, bad in ((2.0e4, False), (1.5e3, True)):
        val['strap_elasticity.stiffness_n_per_m'] = k
        x = np.array([p.to_x(val[p.name]) for p in params])
        assert bool(np.all(obj(x) == gfit.PENALTY)) is bad
    model = gfit.build_model(net, params, val, ('strap_elasticity',))
    assert runner.turned_over(sessions[0].runner.run(model)) is not None


def test_gauss_newton_step_keeps_parameters_in_their_bounds() -> None:
    """The held-out refit's step (``fit.gn_step``): inside the bounds it is the plain least
    squares step; where that leaves them it equals a direct bounded solve of the whole
    problem (the free columns projected out exactly) and stays inside."""
    from types import SimpleNamespace

    from phrii_sim_node.gap.fit import Param, gn_step
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(1)
    bounded = 0
    for _ in range(100):
        npar, nfree, n_prior = 4, 7, 3
        jac = rng.standard_normal((60, npar + nfree))
        z = 3.0 * rng.standard_normal(60)
        params = [Param(f'p{i}', f'p{i}', None, 0.5, 2.0, 1.0, True) for i in range(npar)]
        x = np.log(rng.uniform(0.5, 2.0, npar))
        x[0] = np.log(2.0)  # one at its upper bound, as a fit on another hand often is
        f = SimpleNamespace(params=params, x=x)
        rows = rng.random(60) < 0.8
        d = gn_step(f, jac, z, rows, n_prior)  # type: ignore[arg-type]
        prior = np.hstack([np.zeros((n_prior, npar + nfree - n_prior)), np.eye(n_prior)])
        a, b = np.vstack([jac[rows], prior]), np.concatenate([z[rows], np.zeros(n_prior)])
        lo, hi = np.log(0.5) - x, np.log(2.0) - x
        free = np.linalg.lstsq(a, -b, rcond=None)[0]
        assert np.all(d[:npar] >= lo - 1e-12) and np.all(d[:npar] <= hi + 1e-12)
        if np.all(free[:npar] >= lo) and np.all(free[:npar] <= hi):
            np.testing.assert_allclose(d, free, rtol=0, atol=1e-12)
            continue
        bounded += 1
        lb, ub = np.full(len(d), -np.inf), np.full(len(d), np.inf)
        lb[:npar], ub[:npar] = np.minimum(lo, -1e-12), np.maximum(hi, 1e-12)
        ref = lsq_linear(a, -b, bounds=(lb, ub), tol=1e-14).x
        cost, best = np.sum((a @ d + b) ** 2), np.sum((a @ ref + b) ** 2)
        assert cost <= best * (1 + 1e-10)
    assert bounded > 50  # the bounds were active in most draws


def test_the_suite_hides_effects_where_plan_calls_them_detectable(tmp_path: Path) -> None:
    """bench/gap_suite.py --detectable: magnitudes drawn inside the range plan --subjects
    calls detectable (levels where plates turn over not counted), judged by the truth."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        'gap_suite', Path(__file__).parents[2] / 'bench' / 'gap_suite.py'
    )
    assert spec is not None and spec.loader is not None
    suite = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(suite)

    def level(v: float, on: float, over: float = 0.0) -> dict[str, Any]:
        return {'k': v, 'detectable_on': on, 'turned_over_on': over}

    power = {
        'other_subjects': {
            'engine': 'core',
            'effects': {
                'series_compliance': {
                    'parameter': 'k',
                    'direction': 'below',
                    'smallest_detectable': 17000.0,
                    'levels': [
                        level(30000.0, 0.2),
                        level(17000.0, 0.8),
                        level(9000.0, 1.0),
                        level(5000.0, 0.8, 0.2),
                    ],
                },
                'tissue_strain_stiffening': {
                    'parameter': 'k',
                    'direction': 'above',
                    'smallest_detectable': None,
                    'levels': [level(2.0, 0.2), level(8.0, 0.4)],
                },
            },
        }
    }
    path = tmp_path / 'power.json'
    path.write_text(json.dumps(power))
    suite.DETECTABLE = suite.detectable_ranges(path)
    assert suite.DETECTABLE == {'series_compliance': ('k', 17000.0, 9000.0, 'below')}
    drawn = []
    for seed in range(40):
        arg = suite.detectable_param('series_compliance', 'core', seed)
        assert arg[0] == '--param' and arg[1].startswith('series_compliance.k=')
        drawn.append(float(arg[1].split('=')[1]))
    assert 9000.0 <= min(drawn) < max(drawn) <= 17000.0
    assert suite.detectable_param('tissue_strain_stiffening', 'core', 0) == []
    assert suite.detectable_param('series_compliance', 'winkler', 0) == []

    def row(effect: str, value: float, engine: str = 'core') -> dict[str, Any]:
        truth = f'effects:\n  {effect}: {{k: {value}}}\n'
        return {'hidden': effect, 'engine': engine, 'truth': truth}

    assert suite.is_detectable(row('series_compliance', 16000.0)) is True
    assert suite.is_detectable(row('series_compliance', 19000.0)) is False
    assert suite.is_detectable(row('tissue_strain_stiffening', 8.0)) is False
    assert suite.is_detectable(row('series_compliance', 9000.0, 'winkler')) is None
    assert suite.is_detectable({'hidden': 'none', 'engine': 'core', 'truth': ''}) is None
    with pytest.raises(SystemExit, match=r'not a power\.json of plan --subjects'):
        suite.detectable_ranges(tmp_path / 'missing.json')


def test_a_fit_its_profile_finds_short_is_refitted(tmp_path: Path) -> None:
    """workflow.judge: a candidate fit stopped far from its optimum (co-contraction 0.005
    m/N m hidden, one evaluation at 0.002) has profile points well below it; it is fitted
    again from the lowest one, and that fit, near the truth, is the one scored."""
    from phrii_sim_node.gap import workflow as wf
    from phrii_sim_node.gap.fit import fit

    e = 'co_contraction_thickening'
    bag = tmp_path / 'bag'
    args = ['synth', '--effect', e, '--param', f'{e}.gain_m_per_nm=0.005', '--seed', '11']
    args += ['--torque-rate', '200', '--out', str(bag), '--truth', str(tmp_path / 'T.yaml')]
    assert cli.main(args) == 0
    net = load_network(default_model_config())
    sessions = cli.load_sessions(net, [str(bag)])
    base = wf.fit_variant(net, sessions, (), {}, None, 40, tight=True)
    params = wf.params_for(net, (e,))
    start = {p.name: base.values.get(p.name, p.nominal) for p in params}
    start[f'{e}.gain_m_per_nm'] = 0.002
    short = fit(net, sessions, params, (e,), start, 1)
    cand = wf.judge(net, sessions, base, short, e, 0.0, np.random.default_rng(0))
    assert cand.refined_from == short.chi2
    assert cand.fit.chi2 < 0.1 * short.chi2
    assert cand.fit.effect_params(e)['gain_m_per_nm'] == pytest.approx(0.005, rel=0.1)
    once = wf.judge(net, sessions, base, short, e, 0.0, np.random.default_rng(0), refine=False)
    assert once.refined_from is None and once.fit is short and once.profile
    # stiffening is not refitted, though its profile finds points below the short fit:
    # nothing bounds what another hand's mismatch mimics of it
    s = 'tissue_strain_stiffening'
    sp = wf.params_for(net, (s,))
    start = {p.name: base.values.get(p.name, p.nominal) for p in sp}
    start.update({f'{s}.onset_strain': 0.15, f'{s}.ratio': 5.0})
    sf = fit(net, sessions, sp, (s,), start, 2)
    stiff = wf.judge(net, sessions, base, sf, s, 0.0, np.random.default_rng(0))
    assert min(min(v) for v in stiff.profile.values()) < -wf.PROFILE_CHI2
    assert stiff.refined_from is None and stiff.fit is sf


def test_the_suite_rates_the_loop_with_exact_intervals() -> None:
    """bench/gap_suite.py --tally: wrong names and detections of the whole loop (one
    session, then the proposed ones after ambiguous or model_form_error), Clopper-Pearson."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        'gap_suite', Path(__file__).parents[2] / 'bench' / 'gap_suite.py'
    )
    assert spec is not None and spec.loader is not None
    suite = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(suite)
    assert 'model_form_error' in suite.UNDECIDED and 'ambiguous' in suite.UNDECIDED
    # exact: 0 of 10 -> upper 1 - 0.025^(1/10); 10 of 10 -> lower 0.025^(1/10)
    assert suite.clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025**0.1))
    assert suite.clopper_pearson(10, 10) == (pytest.approx(0.025**0.1), 1.0)
    lo, hi = suite.clopper_pearson(3, 10)
    assert lo == pytest.approx(0.0667, abs=1e-4) and hi == pytest.approx(0.6525, abs=1e-4)

    def row(hidden: str, named: list[str], steps: list[dict]) -> dict:
        truth = [] if hidden == 'none' else [hidden]
        return {
            'engine': 'core',
            'hidden': hidden,
            'named': named,
            'ambiguous': [],
            'verdict': suite.judged(named, truth),
            'deciding': steps,
        }

    rows = [
        row('none', [], [{'verdict': 'ok', 'sessions': 2}]),
        row('none', ['strap_elasticity'], []),
        row('series_compliance', [], [{'verdict': 'right', 'sessions': 2}]),
        row('series_compliance', [], [{'verdict': 'missed'}, {'verdict': 'missed'}]),
    ]
    assert [suite.final(r) for r in rows] == ['ok', 'wrong', 'right', 'missed']
    out = '\n'.join(suite.rates(rows))
    assert 'wrong name 1 of 4 (25%' in out and 'nulls named 1 of 2 (50%' in out
    assert 'effects named right 1 of 2 (50%' in out
