"""Statistical coverage of the conformal radii (split conformal and adaptive conformal)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from icp_pipeline.conformal import AciState, acp_step, radii_per_step, split_conformal_radius

pytestmark = pytest.mark.slow

TRIALS = 2000
N_CAL = 50
N_TEST = 100
Z = 3.0  # width of the normal confidence band on the mean coverage


def _rayleigh_scores(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Norms of 2-D Gaussian errors (prediction-error-like scores), one random scale per trial."""
    scale = rng.uniform(0.1, 2.0, size=shape[:1] + (1,) * (len(shape) - 1))
    return scale * np.linalg.norm(rng.normal(size=(*shape, 2)), axis=-1)


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.3])
def test_split_conformal_covers_exchangeable_data(alpha: float) -> None:
    """Mean coverage over many splits is k / (n + 1) >= 1 - alpha, and not much above it."""
    rng = np.random.default_rng([2024, int(alpha * 1000)])
    scores = _rayleigh_scores(rng, (TRIALS, N_CAL + N_TEST))
    cal, test = scores[:, :N_CAL], scores[:, N_CAL:]
    radii = np.array([split_conformal_radius(c, alpha, undersized="inf").radius for c in cal])
    per_trial = (test <= radii[:, None]).mean(axis=1)  # (TRIALS,)
    mean = per_trial.mean()
    se = per_trial.std(ddof=1) / math.sqrt(TRIALS)
    k = math.ceil((N_CAL + 1) * (1 - alpha) - 1e-9)
    assert k <= N_CAL  # the guarantee is attainable at this n
    assert mean >= 1 - alpha - Z * se, (mean, se)
    assert mean <= 1 - alpha + 1 / (N_CAL + 1) + Z * se, (mean, se)
    # continuous scores: the coverage is exactly k / (n + 1) in expectation
    assert abs(mean - k / (N_CAL + 1)) <= Z * se, (mean, k / (N_CAL + 1), se)


def test_radii_per_step_cover_each_tau_with_masks_and_ties() -> None:
    """Per-tau pooled radii with a random validity mask and rounded (tied) scores still cover."""
    alpha, t_pred = 0.05, 5
    rng = np.random.default_rng(7)
    scale = np.arange(1, t_pred + 1) * 0.1  # error grows with tau
    covered = np.zeros(t_pred)
    counted = np.zeros(t_pred)
    for _ in range(TRIALS // 4):
        raw = _rayleigh_scores(rng, (1, 3 * N_CAL, t_pred))[0] * scale
        raw = np.round(raw, 1)  # ties
        valid = rng.random(raw.shape) < 0.8
        cal_valid = valid.copy()
        cal_valid[2 * N_CAL :] = False  # the last third is the test set
        res = radii_per_step(raw, cal_valid, alpha, undersized="inf")
        test, test_valid = raw[2 * N_CAL :], valid[2 * N_CAL :]
        covered += ((test <= res.radii) & test_valid).sum(axis=0)
        counted += test_valid.sum(axis=0)
    coverage = covered / counted
    se = np.sqrt(coverage * (1 - coverage) / counted) * 3  # inflated for within-trial dependence
    assert (coverage >= 1 - alpha - Z * se).all(), coverage


@pytest.mark.parametrize(("aggregation", "gamma"), [("mean", 0.05), ("max", 0.01)])
def test_aci_long_run_miscoverage_bound_under_shift(aggregation: str, gamma: float) -> None:
    """Gibbs & Candès (2021), Prop. 4.1: |mean g - alpha| <= (max(d1, 1 - d1) + gamma) / (gamma T).

    Deterministic for any score sequence (here with a distribution shift), for tau = 1 where the
    radius in use is the one computed at the previous step.
    """
    alpha, steps, humans = 0.1, 4000, 10
    rng = np.random.default_rng(11)
    state = AciState.initial(alpha, 1)
    radius_then = np.array([math.nan])
    state, radius_then = acp_step(state, [np.array([])], radius_then, gamma, alpha, aggregation)
    g = np.empty(steps)
    for t in range(steps):
        shift = 1.0 if t < steps // 2 else 4.0  # the error scale jumps half-way
        s = shift * np.abs(rng.standard_cauchy(humans)) + 1e-9
        miss = s > radius_then[0]
        g[t] = miss.mean() if aggregation == "mean" else float(miss.any())
        state, radius_then = acp_step(state, [s], radius_then, gamma, alpha, aggregation)
    bound = (max(alpha, 1 - alpha) + gamma) / (gamma * steps)
    assert abs(g.mean() - alpha) <= bound + 1e-12, (g.mean(), bound)
    # after the shift, from an arbitrary delta in [-gamma, 1 + gamma]
    half_bound = (1 + gamma) / (gamma * (steps - steps // 2))
    assert abs(g[steps // 2 :].mean() - alpha) <= half_bound + 1e-12
    # the identity behind the bound: delta_T - delta_1 = gamma * sum(alpha - g)
    assert state.delta[0] - alpha == pytest.approx(gamma * (alpha - g).sum())
