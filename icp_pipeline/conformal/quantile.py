"""Split-conformal quantiles with the finite-sample rank (SPEC §4).

Given ``n`` exchangeable non-negative nonconformity scores and a miscoverage level ``alpha``, the
split-conformal radius is the ``k``-th smallest score with ``k = ceil((n + 1)(1 - alpha))``. A new
exchangeable score is then below (or equal to) the radius with probability at least ``1 - alpha``.
When ``k > n`` the finite-sample guarantee needs an infinite radius; the ``undersized`` rule says
what to return instead (``"max"``: the largest score, the authors' code behaviour; ``"inf"``:
``+inf``) and the result is flagged so the caller can count the event.

Everything here is a pure function of float64 arrays. Shapes use ``n`` for the number of scores
and ``T_pred`` for the prediction horizon.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "UNDERSIZED_RULES",
    "EmptyCalibrationError",
    "QuantileResult",
    "StepRadii",
    "conformal_rank",
    "radii_per_step",
    "split_conformal_radius",
]

Undersized = Literal["max", "inf"]
UNDERSIZED_RULES: tuple[str, ...] = ("max", "inf")

# Slack subtracted before the ceiling so that a product that is an integer in exact decimal
# arithmetic but lands a hair above it (float noise of a computed alpha) is not rounded up.
_RANK_TOL = Fraction(1, 10**9)
_TOL_DEN = _RANK_TOL.denominator  # _RANK_TOL = 1 / _TOL_DEN


@functools.lru_cache(maxsize=4096)
def _coverage_ratio(alpha: float) -> tuple[int, int]:
    """1 - alpha as an exact ratio (numerator, denominator) of integers, from the shortest decimal
    representation of ``alpha`` (cached: a fixed alpha is converted once)."""
    exact = 1 - Fraction(repr(alpha))
    return exact.numerator, exact.denominator


class EmptyCalibrationError(ValueError):
    """No calibration score is available (n = 0), so no conformal radius exists."""


@dataclass(frozen=True, slots=True)
class QuantileResult:
    """Outcome of one split-conformal quantile.

    Attributes
    ----------
    radius : float
        The conformal radius (the ``rank``-th smallest score, or the undersized fallback).
    n : int
        Number of calibration scores used.
    rank : int
        Finite-sample rank ``k = ceil((n + 1)(1 - alpha))`` (1-based; may exceed ``n``).
    undersized : bool
        True when ``rank > n`` and the undersized rule produced the radius.
    """

    radius: float
    n: int
    rank: int
    undersized: bool


@dataclass(frozen=True, slots=True)
class StepRadii:
    """Per-horizon-step conformal radii of one calibration round.

    Attributes
    ----------
    radii : ndarray, shape (T_pred,)
        Conformal radius for each prediction step tau = 1..T_pred.
    n : ndarray of int, shape (T_pred,)
        Number of valid scores pooled for each tau.
    rank : ndarray of int, shape (T_pred,)
        Finite-sample rank used for each tau.
    undersized : ndarray of bool, shape (T_pred,)
        True where ``rank > n`` and the undersized rule produced the radius.
    """

    radii: NDArray[np.float64]
    n: NDArray[np.int64]
    rank: NDArray[np.int64]
    undersized: NDArray[np.bool_]

    @property
    def n_undersized(self) -> int:
        """Number of prediction steps whose quantile was undersized."""
        return int(np.count_nonzero(self.undersized))


def _check_alpha(alpha: float, name: str = "alpha") -> float:
    a = float(alpha)
    if not (0.0 < a < 1.0):  # also rejects NaN
        raise ValueError(f"{name} must lie in the open interval (0, 1), got {alpha!r}")
    return a


def _check_undersized(undersized: str) -> None:
    if undersized not in UNDERSIZED_RULES:
        raise ValueError(f"undersized must be one of {UNDERSIZED_RULES}, got {undersized!r}")


def _check_scores(scores: NDArray[np.float64], what: str = "scores") -> None:
    """Raise ValueError unless every score is finite and non-negative."""
    if scores.size == 0:
        return
    if not np.isfinite(scores).all():
        bad = scores[~np.isfinite(scores)][0]
        raise ValueError(f"{what} must be finite, found {bad!r}")
    lo = scores.min()
    if lo < 0.0:
        raise ValueError(f"{what} must be non-negative, found {lo!r}")


def conformal_rank(n: int, alpha: float) -> int:
    """Finite-sample split-conformal rank ``k = ceil((n + 1)(1 - alpha))``.

    The product is evaluated in exact rational arithmetic on the shortest decimal representation of
    ``alpha`` (``repr``), so ``alpha = 0.7, n = 9`` gives ``k = 3`` although the float product is
    ``3.0000000000000004``; a further slack of 1e-9 absorbs noise in computed ``alpha`` values.

    Parameters
    ----------
    n : int
        Number of calibration scores, ``n >= 0``.
    alpha : float
        Miscoverage level in (0, 1).

    Returns
    -------
    int
        The 1-based rank ``k``, at least 1; ``k > n`` means the calibration set is too small for
        the finite-sample guarantee.

    Raises
    ------
    ValueError
        If ``n < 0`` or ``alpha`` is not in (0, 1).
    """
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return _rank(int(n), *_coverage_ratio(_check_alpha(alpha)))


def _rank(n: int, p: int, q: int) -> int:
    """``conformal_rank`` of checked arguments, 1 - alpha = p/q (``_coverage_ratio``)."""
    # ceil((n + 1)·p/q - 1/T) = ceil(((n + 1)·p·T - q) / (q·T)) in integers, exactly the rational
    # arithmetic above (_RANK_TOL = 1/T)
    numerator = (n + 1) * p * _TOL_DEN - q
    return max(1, -(-numerator // (q * _TOL_DEN)))


def _kth_smallest(scores: NDArray[np.float64], k: int) -> float:
    """k-th smallest (1-based) of a non-empty 1-D array, in O(n) via ``np.partition``."""
    return float(np.partition(scores, k - 1)[k - 1])


def _radius_from_valid(
    scores: NDArray[np.float64], alpha: float, undersized: str
) -> tuple[float, int, int, bool]:
    n = int(scores.shape[0])
    k = conformal_rank(n, alpha)
    if k <= n:
        return _kth_smallest(scores, k), n, k, False
    radius = float(scores.max()) if undersized == "max" else math.inf
    return radius, n, k, True


def split_conformal_radius(
    scores: ArrayLike, alpha: float, undersized: Undersized = "max"
) -> QuantileResult:
    """Split-conformal radius of one pool of scores.

    Parameters
    ----------
    scores : array_like, shape (n,)
        Non-negative finite nonconformity scores (e.g. prediction errors in m), ``n >= 1``.
    alpha : float
        Miscoverage level in (0, 1).
    undersized : {"max", "inf"}
        Radius when the rank ``k = ceil((n + 1)(1 - alpha))`` exceeds ``n``: the largest score
        (``"max"``) or ``+inf`` (``"inf"``).

    Returns
    -------
    QuantileResult
        ``radius`` (the ``k``-th smallest score, ties counted with multiplicity), ``n``, ``rank``
        and the ``undersized`` flag.

    Raises
    ------
    EmptyCalibrationError
        If ``n == 0`` (the caller decides what an empty calibration set means; ICP stops
        iterating).
    ValueError
        If ``scores`` is not 1-D, contains NaN, infinite or negative values, or ``alpha`` or
        ``undersized`` is invalid.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores must have shape (n,), got shape {s.shape}")
    a = _check_alpha(alpha)
    _check_undersized(undersized)
    if s.shape[0] == 0:
        raise EmptyCalibrationError(
            "no calibration scores (n = 0): a conformal radius needs at least one score"
        )
    _check_scores(s)
    radius, n, k, flag = _radius_from_valid(s, a, undersized)
    return QuantileResult(radius=radius, n=n, rank=k, undersized=flag)


def radii_per_step(
    scores: ArrayLike | Sequence[ArrayLike],
    valid: ArrayLike | None,
    alpha: float,
    undersized: Undersized = "max",
) -> StepRadii:
    """Split-conformal radius for each prediction step, pooling the valid scores of each tau.

    Parameters
    ----------
    scores : array_like, shape (n, T_pred), or sequence of T_pred arrays of shape (n_tau,)
        Scores pooled over episodes, windows and humans. With a 2-D array, entries where ``valid``
        is False are ignored (they may hold anything, NaN included). With a sequence, every entry
        of each array is used and ``valid`` must be None.
    valid : array_like of bool, shape (n, T_pred), or None
        Validity mask for a 2-D ``scores``; None means every entry is valid.
    alpha : float
        Miscoverage level in (0, 1), the same for every tau.
    undersized : {"max", "inf"}
        Rule for taus whose rank exceeds their number of scores (see
        :func:`split_conformal_radius`).

    Returns
    -------
    StepRadii
        ``radii (T_pred,)``, ``n (T_pred,)``, ``rank (T_pred,)``, ``undersized (T_pred,)`` and
        ``n_undersized``.

    Raises
    ------
    EmptyCalibrationError
        If some tau has no valid score; the message names the tau (1-based).
    ValueError
        On malformed shapes, invalid valid scores, ``alpha`` or ``undersized``.
    """
    a = _check_alpha(alpha)
    _check_undersized(undersized)
    pooled, ns = _pooled_per_step(scores, valid)
    if not ns:
        raise ValueError("scores must cover at least one prediction step (T_pred >= 1)")
    p, q = _coverage_ratio(a)
    counts = np.array([ns, [_rank(n, p, q) for n in ns]], dtype=np.int64)  # n, rank per tau
    radii = np.empty(len(ns), dtype=np.float64)
    flags = np.empty(len(ns), dtype=np.bool_)
    if not (min(ns) > 0 and _radii_kernel(pooled, counts, undersized == "max", radii, flags)):
        _raise_first_invalid(pooled, ns)
    return StepRadii(radii=radii, n=counts[0], rank=counts[1], undersized=flags)


def _pooled_per_step(
    scores: ArrayLike | Sequence[ArrayLike], valid: ArrayLike | None
) -> tuple[NDArray[np.float64], list[int]]:
    """The valid scores of ``radii_per_step`` in a new array, tau after tau: pooled (sum of
    n_tau,), and the number n_tau of each tau's scores (T_pred ints); shape errors raised here."""
    if isinstance(scores, np.ndarray) and scores.ndim == 2 or valid is not None:
        s = np.asarray(scores, dtype=np.float64)
        if s.ndim != 2:
            raise ValueError(f"scores must have shape (n, T_pred), got shape {s.shape}")
        if valid is None:
            return s.T.flatten(), [s.shape[0]] * s.shape[1]
        m = np.asarray(valid)
        if m.shape != s.shape or m.dtype != np.bool_:
            raise ValueError(
                f"valid must be a bool array of shape {s.shape}, got {m.dtype} {m.shape}"
            )
        return s.T[m.T], m.sum(axis=0).tolist()
    columns = [np.asarray(c, dtype=np.float64) for c in scores]
    for j, c in enumerate(columns):
        if c.ndim != 1:
            raise ValueError(f"scores for tau={j + 1} must have shape (n_tau,), got {c.shape}")
    return (np.concatenate(columns) if columns else np.empty(0)), [c.shape[0] for c in columns]


def _raise_first_invalid(pooled: NDArray[np.float64], ns: list[int]) -> None:
    """Raise the error of the first tau (1-based) with no score or an invalid one, given that
    one has (pooled (sum of n_tau,) tau after tau as ``_pooled_per_step`` returns it)."""
    for j, c in enumerate(np.split(pooled, np.cumsum(ns)[:-1])):
        if c.shape[0] == 0:
            raise EmptyCalibrationError(f"no valid calibration score for tau={j + 1} (n = 0)")
        _check_scores(c, what=f"scores for tau={j + 1}")


@njit(cache=True)
def _radii_kernel(pooled, counts, undersized_max, radii, undersized):
    """The radii of ``radii_per_step`` in one compiled pass (its per-tau numpy calls, each a
    cold code path after the predictor's forward pass, cost more than the selections).

    pooled (sum of n_tau,) scores tau after tau, reordered in place; counts (2, T_pred) int64:
    n_tau (>= 1) and the rank k_tau. Fills radii (T_pred,) with the k_tau-th smallest score, or
    where k_tau > n_tau (undersized (T_pred,) bool) the largest score (``undersized_max``) or
    +inf. Returns False, with nothing filled or reordered, when a score is not finite and
    non-negative.
    """
    ok = True
    for i in range(pooled.shape[0]):
        x = pooled[i]
        ok &= (x >= 0.0) & (x < np.inf)  # branch-free; NaN fails both
    if not ok:
        return False
    lo = 0
    for j in range(counts.shape[1]):
        n, k = counts[0, j], counts[1, j]
        column = pooled[lo : lo + n]
        undersized[j] = k > n
        if k <= n:
            radii[j] = _select(column, k - 1)
        elif undersized_max:
            radii[j] = column.max()
        else:
            radii[j] = np.inf
        lo += n
    return True


_SELECT_ROUNDS = 64  # random orders of a million scores take 25 rounds on average, at most 33 seen


@njit(cache=True)
def _select(a, k):
    """The k-th smallest (0-based) of a (n,) finite values, reordering a in place.

    Quickselect on the median of three; each round moves the values below the pivot to the front
    without branching on them (random scores made a branching partition ~3x slower), and only a
    round that moved none also gathers the values equal to the pivot, so ties end the search.
    After _SELECT_ROUNDS rounds (an order that defeats the pivots) the rest is sorted instead.
    """
    lo, hi = 0, a.shape[0]  # the k-th smallest lies in a[lo:hi]
    for _ in range(_SELECT_ROUNDS):
        if hi - lo <= 1:
            return a[lo]
        x, y, z = a[lo], a[(lo + hi) // 2], a[hi - 1]
        pivot = max(min(x, y), min(max(x, y), z))
        below = _to_front(a, lo, hi, pivot, False)
        if k < below:
            hi = below
        elif below > lo:
            lo = below
        else:  # the pivot is the least value of a[lo:hi]
            upto = _to_front(a, lo, hi, pivot, True)
            if k < upto:
                return pivot
            lo = upto
    return np.sort(a[lo:hi])[k - lo]


@njit(cache=True)
def _to_front(a, lo, hi, pivot, inclusive):
    """Move the values of a[lo:hi] below pivot (or equal to it when ``inclusive``) to its front;
    returns the end of that front part."""
    store = lo
    for i in range(lo, hi):
        v = a[i]
        a[i] = a[store]
        a[store] = v
        store += (v <= pivot) if inclusive else (v < pivot)
    return store
