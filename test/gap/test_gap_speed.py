"""Gap workflow: the shortcuts taken for speed give the results of the plain path (the
same bits, or the same solution)."""

from __future__ import annotations

import numpy as np
import pytest
from phrii_sim_node.gap import data, workflow
from scipy import stats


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
