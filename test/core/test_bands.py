"""The published bands against Monte Carlo over a grid of loads (core/uncertainty.py):
on every load the propagation calls trusted, the sampled std over the published one is
within [0.9, 1.1] and the +-2 sd band covers 93-97 % of the samples, for the shipped
parameters and for a map with input noise. The sampling solves each drawn model with
the core solver; it does not call the propagation code.

Sampling error accepted: N = 1000 draws; the std ratio has a relative standard error of
about 1/sqrt(2 N) = 2.2 %, a 95 % coverage 0.69 points; a sampled figure may lie up to
2 se beyond its interval (ratio [0.856, 1.144], coverage [91.6, 98.4] %): the truth is
then within the interval at about 2 se. The check's thresholds (SKEW_MAX, SPREAD_FACTOR)
were set on loads -1, -0.75, ..., 0.8 N m with seed 28; this grid and seed are others.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.model import Model, compile_model
from phrii_sim_node.core.outputs import Estimate, estimate
from phrii_sim_node.core.solvers import History, solve_steady
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.stiffness_map import read_map_spread

from .montecarlo import drawn_models

REPO = Path(__file__).resolve().parents[2]
PRE = {'pretension:proximal_strap': 5.0, 'pretension:distal_strap': 5.0}
N = 1000
RATIO = (0.9 - 2 * 0.022, 1.1 + 2 * 0.022)  # the intervals, widened by 2 se of sampling
COVER = (93.0 - 2 * 0.69, 97.0 + 2 * 0.69)  # [%]
LOADS = [-1.0, -0.9, -0.6, -0.4, -0.1, 0.0, 0.1, 0.35, 0.5, 0.7, 0.8]  # [N m]


def published(e: Estimate) -> np.ndarray:
    """Translation x, y and rotation z per attachment, normal force per site (2D)."""
    return np.concatenate([e.translation[:, :2].ravel(), e.rotation[:, 2], e.normal_force])


def published_std(u: un.Uncertainty) -> np.ndarray:
    return np.concatenate(
        [u.translation_std[:, :2].ravel(), u.rotation_std[:, 2], u.normal_force_std]
    )


def setup(kind: str) -> tuple[Model, un.Sources]:
    net = load_network(REPO / 'config' / 'maestro_index.yaml')
    if kind == 'shipped':  # the node's defaults: the priors, no map, no input noise
        return compile_model(net, un.nominal_overrides(net)), un.build_sources(
            compile_model(net, un.nominal_overrides(net)), un.Settings()
        )
    spread = read_map_spread(REPO / 'config' / 'dorsum_map_example.yaml')
    model = compile_model(net, un.nominal_overrides(net, spread.k_mean_n_per_m))
    settings = un.Settings(map=spread, torque_std_nm=0.02, tension_std_n=0.3)
    return model, un.build_sources(model, settings)


@pytest.mark.parametrize('kind', ['shipped', 'map'])
def test_trusted_bands_agree_with_monte_carlo(kind: str) -> None:
    model, srcs = setup(kind)
    models, z = drawn_models(model, srcs, N, 2028)
    idx = [model.input_index(s.input) if s.input else -1 for s in srcs.sources]
    trusted, failures = [], []
    for torque in LOADS:
        u = model.inputs({**PRE, 'mcp_torque': torque})
        eq = solve_steady(model, u, history=History.zero(model))
        est = estimate(model, eq)
        unc = un.Propagator(model, srcs).update(eq, est)
        if not unc.trusted:
            continue
        trusted.append(torque)
        ys = []
        for mi, row in zip(models, z, strict=True):
            uu = u.copy()
            for i, zj in zip(idx, row, strict=True):
                if i >= 0:
                    uu[i] += zj
            e = solve_steady(mi, uu, guess=eq, history=History.zero(mi))
            ys.append(published(estimate(mi, e)))
        y = np.array(ys)
        sd = published_std(unc)
        on = sd > 0.0
        ratio = y.std(axis=0)[on] / sd[on]
        cover = 100.0 * (np.abs(y - published(est)) <= 2.0 * sd).mean(axis=0)[on]
        ok_ratio = ((ratio >= RATIO[0]) & (ratio <= RATIO[1])).all()
        if not (ok_ratio and ((cover >= COVER[0]) & (cover <= COVER[1])).all()):
            failures.append((torque, ratio.round(2).tolist(), cover.round(1).tolist()))
    assert not failures, failures
    if kind == 'map':
        # the check must leave loads trusted where first order holds (not a vacuous pass)
        assert len(trusted) >= 2, trusted
