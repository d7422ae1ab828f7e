"""Unit tests of radii_per_step's compiled pass against the definition it replaces: per tau, the
k-th smallest of the sorted scores (or the undersized rule), the same floats, inputs untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from icp_pipeline.conformal import EmptyCalibrationError, conformal_rank, radii_per_step
from icp_pipeline.conformal.quantile import _select


def _reference(columns, alpha, undersized):
    """(radii, n, rank, undersized) per tau from np.sort, the finite-sample definition."""
    out = []
    for c in columns:
        n, k = c.size, conformal_rank(c.size, alpha)
        big = c.max() if undersized == "max" else math.inf
        out.append((np.sort(c)[k - 1] if k <= n else big, n, k, k > n))
    return [np.array(v) for v in zip(*out, strict=True)]


def _scores(rng, n):
    """Scores of one tau: continuous, or rounded to a few values (ties), zeros included."""
    kind = rng.integers(3)
    if kind == 0:
        return rng.exponential(size=n)
    if kind == 1:
        return rng.integers(0, 4, size=n) * 0.25
    return np.round(rng.random(n), 1)


@pytest.mark.parametrize("undersized", ["max", "inf"])
def test_radii_per_step_equals_the_sorted_definition_bit_for_bit(undersized) -> None:
    """Every input form (T_pred columns, a masked 2-D array, an unmasked one in either memory
    order) gives the reference's radii, n, rank and flags, and no input is reordered."""
    rng = np.random.default_rng(11)
    for trial in range(300):
        t_pred, alpha = int(rng.integers(1, 6)), float(rng.choice([0.01, 0.05, 0.1, 0.5, 0.99]))
        sizes = rng.integers(1, 3 if trial % 3 == 0 else 400, size=t_pred)
        columns = [_scores(rng, n) for n in sizes]
        kept = [c.copy() for c in columns]
        expected = _reference(columns, alpha, undersized)
        dense = np.full((sizes.max(), t_pred), np.nan)
        valid = np.arange(sizes.max())[:, None] < sizes[None, :]
        dense.T[valid.T] = np.concatenate(columns)
        forms = [(columns, None), (dense, valid)]
        if (sizes == sizes[0]).all():
            forms += [(dense, None), (np.asfortranarray(dense), None)]
        for scores, mask in forms:
            before = np.concatenate([np.ravel(s, order="K") for s in scores])
            res = radii_per_step(scores, mask, alpha, undersized)
            got = (res.radii, res.n, res.rank, res.undersized)
            for value, want in zip(got, expected, strict=True):
                assert value.tobytes() == want.astype(value.dtype).tobytes(), (trial, mask is None)
            after = np.concatenate([np.ravel(s, order="K") for s in scores])
            assert after.tobytes() == before.tobytes()
        assert all(np.array_equal(a, b) for a, b in zip(columns, kept, strict=True))


def test_select_is_the_kth_smallest_for_every_k() -> None:
    """Sorted, reversed, constant and tied inputs of small and large n, every rank."""
    rng = np.random.default_rng(5)
    arrays = [np.arange(9.0), np.arange(9.0)[::-1].copy(), np.zeros(7), np.array([2.0])]
    arrays += [rng.integers(0, 3, size=n) * 1.0 for n in (2, 3, 10, 33)]
    arrays += [rng.random(n) for n in (2, 5, 64, 1000)]
    for a in arrays:
        want = np.sort(a)
        for k in range(a.size):
            assert _select(a.copy(), k) == want[k], (a.size, k)


def test_radii_per_step_reports_the_first_bad_tau() -> None:
    """The first tau with no score or a bad one is named, whichever comes first."""
    good = np.ones(4)
    for bad in (-1.0, math.inf, -math.inf, math.nan):
        broken = np.array([0.5, bad, 0.2])
        for j in range(3):
            cols = [good] * 3
            cols[j] = broken
            with pytest.raises(ValueError, match=f"tau={j + 1}") as info:
                radii_per_step(cols, None, 0.1)
            assert info.type is ValueError
    with pytest.raises(ValueError, match="tau=1") as info:
        radii_per_step([np.array([-1.0]), np.empty(0)], None, 0.1)
    assert info.type is ValueError
    with pytest.raises(EmptyCalibrationError, match="tau=1"):
        radii_per_step([np.empty(0), np.array([-1.0])], None, 0.1)
    with pytest.raises(ValueError, match="T_pred >= 1"):
        radii_per_step([], None, 0.1)
