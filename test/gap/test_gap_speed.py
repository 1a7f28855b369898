"""Gap workflow: the shortcuts taken for speed give the results of the plain path (the
same bits, or the same solution)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.core.model import compile_model
from phrii_sim_node.gap import data, fit, runner, workflow
from phrii_sim_node.io.config import load_network
from scipy import stats

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'maestro_index.yaml'
BAG = REPO / 'bags' / 'gap' / 'stiffening_session'


@pytest.mark.parametrize('n', [1, 2, 3, 4, 5, 7, 10, 11, 33, 120, 1001])
def test_trimmed_mean_is_scipys_bit_for_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for k in (1, 3):
        y = rng.standard_normal((n, k)) * rng.uniform(1e-4, 1.0, k) + rng.uniform(-1, 1, k)
        got = data._trimmed(y)
        want = np.asarray(stats.trim_mean(y, data.TRIM, axis=0))
        assert got.shape == want.shape
        assert np.array_equal(got, want)


def test_noise_p_is_the_chi2_survival_function() -> None:
    for dof in (1, 2, 7, 150, 471, 1410):
        for chi2 in (0.0, 0.3, 1.0, 9.0, 150.0, 480.0, 2.0e3, 5.0e5):
            assert workflow.noise_p(chi2, dof + 6, 6) == stats.chi2.sf(chi2, dof)


def _same_candidate(a: workflow.Candidate, b: workflow.Candidate) -> None:
    assert a.effect == b.effect
    assert np.array_equal(a.fit.x, b.fit.x)
    assert np.array_equal(a.fit.z, b.fit.z)
    assert np.array_equal(a.fit.cv_z, b.fit.cv_z)
    assert a.evidence == b.evidence
    assert a.stats == b.stats
    assert a.inclusion == b.inclusion
    assert a.profile == b.profile
    assert a.open_profile == b.open_profile


def test_round_in_one_job_per_candidate_is_the_three_steps() -> None:
    """candidates_of (each candidate fitted, refined and scored in one job) gives the
    candidates of fit_many, refine and score_many, bit for bit, in 1 and 2 processes (one
    fit here earns a refit, run by fit_many in this process: the warm starts it leaves
    behind change no score here)."""
    if not workflow.may_fork():  # the two-process path always runs in test_gap_unit's
        pytest.skip(f'{threading.active_count()} threads here (a Dask client leaves one)')
    net = load_network(CONFIG)
    sessions = cli.load_sessions(net, [str(BAG)])
    opts = workflow.Options(jobs=2, max_nfev=2, baseline_nfev=3)
    current = workflow.fit_variant(net, sessions, (), {}, None, 2)
    misfit_p = workflow.noise_p(current.chi2, current.n_res, current.k)
    effects = ['tissue_strain_stiffening', 'series_compliance']
    jobs: list[workflow.Job] = [((e,), current.values, e, opts.max_nfev) for e in effects]
    seeds = [11, 12]
    fits = workflow.fit_many(net, sessions, jobs, opts.jobs)
    assert any(workflow.earns_refit(current, f) for f in fits)  # the refit is exercised
    fits = workflow.refine(net, sessions, fits, current, opts)
    steps = workflow.score_many(net, sessions, fits, effects, current, misfit_p, seeds, 2)
    for n_jobs in (2, 1):
        opts.jobs = n_jobs
        one = workflow.candidates_of(net, sessions, jobs, current, misfit_p, seeds, opts)
        for a, b in zip(steps, one, strict=True):
            _same_candidate(a, b)


def _rates_loop(points: data.Points, f: np.ndarray) -> np.ndarray:
    """The ramp rates as a loop over ramp points (the reference for fit._rates)."""
    out = np.zeros_like(f)
    idx = np.flatnonzero(np.array([k == 'ramp' for k in points.kind]))
    for j, i in enumerate(idx):
        lo = idx[j - 1] if j > 0 and idx[j - 1] == i - 1 else i
        hi = idx[j + 1] if j + 1 < len(idx) and idx[j + 1] == i + 1 else i
        if hi > lo and points.t[hi] - points.t[lo] < 0.5:
            out[i] = (f[hi] - f[lo]) / (points.t[hi] - points.t[lo])
    return out


def test_ramp_rates_are_the_loops_bit_for_bit() -> None:
    points = cli.load_sessions(load_network(CONFIG), [str(BAG)])[0].points
    f = np.random.default_rng(5).standard_normal((points.n, 3))
    want = _rates_loop(points, f)
    assert np.count_nonzero(want) > 30  # ramps with neighbours on both sides and one
    assert np.array_equal(fit._rates(points, f), want)


def test_row_groups_given_or_found_give_the_same_track() -> None:
    net = load_network(CONFIG)
    s = cli.load_sessions(net, [str(BAG)])[0]
    model = compile_model(net)
    t, u, _ = s.runner._grids[False]
    groups = runner.row_groups(model, u)
    assert 1 < len(groups[0]) < len(u)  # pretension levels, several rows each
    a = runner.track_sequence(model, t, u, None, s.points.sample_dt)
    b = runner.track_sequence(model, t, u, None, s.points.sample_dt, groups=groups)
    for x, y in ((a.q, b.q), (a.lam, b.lam), (a.out, b.out)):
        assert np.array_equal(x, y)


def test_same_parameters_on_another_geometry_are_run_again() -> None:
    """The runner returns its last outputs for the same parameters only on the same
    network: an anatomy draw (its nodes moved) with the analysed fit's x is solved."""
    from phrii_sim_node.core.anatomy import Anatomy, centres, personalise

    net = load_network(CONFIG)
    sessions = cli.load_sessions(net, [str(BAG)])
    r = sessions[0].runner
    x = np.zeros(1)
    a = r.run(compile_model(net), x)
    assert np.array_equal(r.run(compile_model(net), x), a)  # the shortcut, same network
    moved = personalise(
        net, Anatomy(1.0, {'metacarpal_plate': centres(net)['metacarpal_plate'] + 0.003})
    )
    b = r.run(compile_model(moved), x)
    fresh = cli.load_sessions(moved, [str(BAG)])[0].runner.run(compile_model(moved), x)
    assert np.max(np.abs(b - a)) > 1e-4  # 3 mm moves the plate's outputs
    np.testing.assert_allclose(b, fresh, rtol=0, atol=1e-9)
