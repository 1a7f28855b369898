"""The null that includes model-form error, and the scores that stay honest when every
model is wrong.

- **Discrepancy term.** Per channel, a smooth low-order function of moment ``m`` and
  pretension ``P`` (:data:`TERMS`: ``m``, ``m |m|``, ``m P``, ``|m|`` and ``P``, moment
  scaled by 0.5 N m and pretension centred and scaled by 5 N) with an informative Gaussian
  prior on each coefficient (:data:`PRIOR_SD`: 3 mrad and 0.2 mm). It is linear, so it is
  profiled out in closed form beside a Gauss-Newton step of the fitted parameters and the
  calibration. Its prior keeps it from absorbing an effect's signature: an effect of the
  catalogue at the magnitudes of ``SYNTH_RANGES`` moves the rotation by tens of mrad,
  a prior coefficient of 3 mrad cannot follow it (Brynjarsdottir and O'Hagan 2014: a
  discrepancy needs an informative, constrained prior).
- **Block scores.** Residuals of neighbouring points are correlated when the model is
  wrong, so held-out differences are summed per block of :data:`fit.BLOCK` points and
  their standard error is taken over blocks (a sandwich estimate), not over points.
- **Tempered evidence.** A chi-square difference is divided by the dispersion left in the
  better model (``chi2 / dof``, at least 1): a quasi-likelihood, i.e. a likelihood tempered
  by the misfit (Grunwald and van Ommen 2017 on why untempered BIC over-selects under a
  wrong model).
- **Stability.** Inclusion over block-bootstrap resamples: the fraction of resamples in
  which the candidate's tempered evidence still clears the margin.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .fit import FOLDS, Fit, Session, folds_of, gn_step

FloatArray = NDArray[np.float64]

TERMS = ('m', 'm|m|', 'm P', '|m|', 'P')
#: prior standard deviation of each discrepancy coefficient, per channel [rad, m, m]
PRIOR_SD = (0.003, 0.0002, 0.0002)
M_SCALE = 0.5  # [N m]
P_CENTRE, P_SCALE = 5.0, 5.0  # [N]
BOOTSTRAP = 400  # block-bootstrap resamples


def scale_of(phi: float) -> float:
    """Prior scale of the discrepancy (a factor on :data:`PRIOR_SD`) from the dispersion
    ``phi`` left by the model it is compared with: 0 when that model fits at the noise (the
    data show no model-form error, the null is the bare baseline) up to rmse 1.22, 1 from
    rmse 1.73 on, linear in chi2 / dof between."""
    return min(1.0, max(phi - 1.5, 0.0) / 1.5)


def basis(sessions: list[Session], scale: float = 1.0) -> FloatArray:
    """(3N, 3 len(TERMS)) derivative of the stacked residuals z with respect to the
    discrepancy coefficients, each coefficient scaled by its prior sd times ``scale`` (so
    the prior on the columns' weights is standard normal)."""
    cols = []
    for s in sessions:
        p = s.points
        m = p.torque / M_SCALE
        pre = (p.pretension - P_CENTRE) / P_SCALE
        f = np.stack([m, m * np.abs(m), m * pre, np.abs(m), pre], axis=1)  # (n, T)
        block = np.zeros((p.n, 3, 3 * len(TERMS)))
        for c in range(3):
            block[:, c, c * len(TERMS) : (c + 1) * len(TERMS)] = (
                -f * scale * PRIOR_SD[c] / p.sigma[:, c : c + 1]
            )
        cols.append(block.reshape(3 * p.n, -1))
    return np.concatenate(cols, axis=0)


def with_discrepancy(
    f: Fit, sessions: list[Session], scale: float = 1.0
) -> tuple[FloatArray, FloatArray, float]:
    """The fit plus the discrepancy term: (residuals (3N,), held-out residuals (3N,) by
    block cross-validation (the term and a Gauss-Newton step refitted on the other folds,
    the parameters inside their bounds),
    the discrepancy's rms share [noise units])."""
    if scale <= 0.0:
        return f.z, f.cv_z, 0.0
    bd = basis(sessions, scale)
    jac = np.column_stack([f.jac, bd]) if f.jac.size else bd
    nd = bd.shape[1]
    d = gn_step(f, jac, f.z, None, nd)
    z_full = f.z + jac @ d
    folds = folds_of(sessions)
    cv = np.empty_like(f.z)
    for k in range(FOLDS):
        te = folds == k
        dk = gn_step(f, jac, f.z, ~te, nd)
        cv[te] = f.z[te] + jac[te] @ dk
    share = float(np.sqrt(np.mean((bd @ d[-nd:]) ** 2)))
    return z_full, cv, share


def block_gain_se(cv_a: FloatArray, cv_b: FloatArray, blocks: NDArray[np.int64]) -> float:
    """Held-out improvement of b over a in standard errors, the error taken over blocks
    (residuals inside a block are not independent under a wrong model)."""
    tot = np.bincount(blocks, weights=cv_a**2 - cv_b**2)
    nb = len(tot)
    if nb < 2:
        return 0.0
    sd = float(tot.std(ddof=1))
    return float(tot.sum() / (math.sqrt(nb) * sd)) if sd > 0 else 0.0


def dispersion(chi2: float, n_res: int, k: int) -> float:
    """chi2 per degree of freedom, at least 1 (the tempering of the evidence)."""
    return max(1.0, chi2 / max(n_res - k, 1))


def tempered_evidence(base: Fit, cand: Fit) -> float:
    """Tempered chi-square drop minus the BIC price of the extra parameters; > margin is
    evidence for the candidate even when both models are wrong."""
    phi = dispersion(cand.chi2, cand.n_res, cand.k)
    return (base.chi2 - cand.chi2) / phi - (cand.k - base.k) * math.log(cand.n_res)


def share_of_misfit(base: Fit, cand: Fit) -> float:
    """Share of the base model's excess chi-square (over its degrees of freedom) that the
    candidate removes."""
    excess = max(base.chi2 - (base.n_res - base.k), 1e-9)
    return float((base.chi2 - cand.chi2) / excess)


def share_beyond(st: dict[str, float]) -> float:
    """Share of the misfit left by the current model + discrepancy that the candidate +
    discrepancy removes (``st``: the chi-squares of :attr:`workflow.Candidate.stats`).
    The discrepancy takes up the smooth part of a model-form error, which no candidate
    should be credited with; an effect's signature is beyond it."""
    excess = max(st['base_chi2_disc'] - (st['n_res'] - st['base_k']), 1e-9)
    return float((st['base_chi2_disc'] - st['chi2_disc']) / excess)


def heldout_evidence(cv_null: FloatArray, cv_cand: FloatArray, extra_k: int) -> float:
    """Held-out chi-square drop of the candidate against the null, tempered by the
    candidate's own held-out dispersion (mean square, at least 1), minus the BIC price of
    its extra parameters."""
    phi = max(1.0, float(np.mean(cv_cand**2)))
    drop = float(cv_null @ cv_null - cv_cand @ cv_cand)
    return drop / phi - extra_k * math.log(len(cv_cand))


def inclusion(
    base: Fit,
    cand: Fit,
    blocks: NDArray[np.int64],
    margin: float,
    rng: np.random.Generator,
    n: int = BOOTSTRAP,
) -> float:
    """Fraction of block-bootstrap resamples whose tempered evidence exceeds ``margin``
    (the fits are not repeated: each resample reweights the blocks' chi-square)."""
    cb = np.bincount(blocks, weights=base.z**2)
    cc = np.bincount(blocks, weights=cand.z**2)
    nb = len(cb)
    w = rng.multinomial(nb, np.full(nb, 1.0 / nb), size=n).astype(float)
    chi_b, chi_c = w @ cb, w @ cc
    phi = np.maximum(1.0, chi_c / max(cand.n_res - cand.k, 1))
    ev = (chi_b - chi_c) / phi - (cand.k - base.k) * math.log(cand.n_res)
    return float(np.mean(ev > margin))
