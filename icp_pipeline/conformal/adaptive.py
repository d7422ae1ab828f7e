"""Adaptive conformal inference for ACP-A / ACP-W (SPEC §6; Gibbs & Candès 2021).

Per prediction step ``tau`` the miscoverage target ``delta^tau`` is adapted online::

    delta^tau <- delta^tau + gamma * (alpha - g^tau),   delta_0 = alpha,

where ``g^tau`` aggregates the miss indicators ``err_i = 1[s_i > r_{t-tau}^tau]`` of the humans
scored at this step: the mean (ACP-A) or the max (ACP-W). A miss lowers ``delta`` and so raises the
next radius; a step without misses raises ``delta`` and lowers it. When no human could be scored
for some ``tau`` at a step (e.g. ``t < tau`` or nobody valid at both ``t - tau`` and ``t``) there
is no feedback and ``delta^tau`` is left unchanged.

The radius is the ``ceil((n + 1)(1 - delta))``-th smallest score of the sliding window of the last
``window`` steps (30 steps = 7.5 s), with the edge cases of SPEC §6 (revised):

- *bounded* (the default, as practitioners run ACI for pedestrians): while the window holds fewer
  than ``n_min`` scores of a tau it is padded with offline scores (OffCP-style calibration at
  t = 0), and when ``delta <= 0`` or the rank exceeds n the radius *saturates* at a finite bound:
  the largest score of the (padded) set (``saturation="max"``) or a given physical bound
  (``saturation="bound"``, e.g. v_max·tau·dt);
- *literal* (``saturation="inf"``, no padding): ``+inf`` in those cases, the first reconstruction,
  which turns ACP into an open-loop plan (most MPC solves infeasible).

Why padding: the rank ``ceil((n + 1)(1 - delta))`` is at most n only when
``n >= (1 - delta) / delta`` (19 scores at delta = 0.05); an online window starts empty.

All functions are pure; :class:`AciState` is immutable and :func:`acp_step` returns a new one.
Shapes: ``T_pred`` prediction steps, ``n_tau`` scores of one tau at one step, ``n`` pooled scores.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from icp_pipeline.conformal.quantile import _check_alpha, _check_scores, conformal_rank

__all__ = [
    "AGGREGATIONS",
    "SATURATIONS",
    "AciState",
    "aci_radius",
    "aci_update",
    "acp_step",
]

Aggregation = Literal["mean", "max"]
AGGREGATIONS: tuple[str, ...] = ("mean", "max")
DEFAULT_WINDOW = 30
SATURATIONS: tuple[str, ...] = ("max", "bound", "inf")
"""Radius when delta <= 0 or the rank exceeds n: the largest score of the set, a given finite
bound, or +inf (the literal reconstruction)."""


def _check_saturation(saturation: str) -> None:
    if saturation not in SATURATIONS:
        raise ValueError(f"saturation must be one of {SATURATIONS}, got {saturation!r}")


def _check_gamma(gamma: float) -> float:
    g = float(gamma)
    if not (g > 0.0 and math.isfinite(g)):
        raise ValueError(f"gamma must be a finite positive step size, got {gamma!r}")
    return g


def _check_aggregation(aggregation: str) -> None:
    if aggregation not in AGGREGATIONS:
        raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")


def _as_delta(delta: ArrayLike) -> NDArray[np.float64]:
    d = np.array(delta, dtype=np.float64)  # a copy: never alias the caller's array
    if d.ndim != 1 or d.shape[0] == 0:
        raise ValueError(f"delta must have shape (T_pred,) with T_pred >= 1, got {d.shape}")
    if np.isnan(d).any():
        raise ValueError(f"delta must not contain NaN, got {d!r}")
    return d


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


def aci_update(
    delta: ArrayLike,
    errors: Sequence[ArrayLike],
    gamma: float,
    alpha: float,
    aggregation: Aggregation = "mean",
) -> NDArray[np.float64]:
    """One adaptive-conformal update of the per-tau miscoverage levels.

    Parameters
    ----------
    delta : array_like, shape (T_pred,)
        Current levels ``delta^tau`` (any real value; they may leave [0, 1]).
    errors : sequence of T_pred array_like, each shape (n_tau,)
        Miss indicators of the humans scored for each tau at this step (bool, or numbers in
        [0, 1]). An empty array means no feedback for that tau.
    gamma : float
        Step size, > 0 (SPEC: 0.05 for ACP-A, 0.01 for ACP-W).
    alpha : float
        Target miscoverage in (0, 1).
    aggregation : {"mean", "max"}
        How the indicators of one tau are combined: ``"mean"`` (ACP-A) or ``"max"`` (ACP-W).

    Returns
    -------
    ndarray, shape (T_pred,)
        New levels ``delta + gamma * (alpha - g)``; entries with no feedback are unchanged.

    Raises
    ------
    ValueError
        On a length mismatch, indicators outside [0, 1], or invalid ``gamma``, ``alpha`` or
        ``aggregation``.
    """
    d = _as_delta(delta)
    g_step = _check_gamma(gamma)
    a = _check_alpha(alpha)
    _check_aggregation(aggregation)
    if len(errors) != d.shape[0]:
        raise ValueError(f"errors must hold T_pred={d.shape[0]} arrays, got {len(errors)}")
    for j, e in enumerate(errors):
        ej = np.asarray(e, dtype=np.float64)
        if ej.ndim != 1:
            raise ValueError(f"errors for tau={j + 1} must have shape (n_tau,), got {ej.shape}")
        if ej.size == 0:
            continue
        if not ((ej >= 0.0) & (ej <= 1.0)).all():
            raise ValueError(f"errors for tau={j + 1} must lie in [0, 1], got {ej!r}")
        g = ej.mean() if aggregation == "mean" else ej.max()
        d[j] += g_step * (a - g)
    return d


def aci_radius(
    scores: ArrayLike, delta: float, saturation: str = "max", bound: float | None = None
) -> float:
    """Adaptive-conformal radius of one tau (SPEC §6 step 4, revised).

    Parameters
    ----------
    scores : array_like, shape (n,)
        Calibration set: non-negative finite scores (the window, padded if it was), ``n >= 0``.
    delta : float
        Current level ``delta^tau``.
    saturation : {"max", "bound", "inf"}
        Radius when ``delta <= 0`` or the rank exceeds ``n``: the largest score (0 for an
        empty set), ``bound``, or ``+inf`` (the literal reconstruction).
    bound : float, optional
        The finite bound of ``saturation="bound"`` (required there, >= 0).

    Returns
    -------
    float
        The saturated radius if ``delta <= 0``; else ``0`` if ``delta >= 1`` or ``n == 0``;
        else the ``ceil((n + 1)(1 - delta))``-th smallest score, saturated when that rank
        exceeds ``n``. (The checks apply in this order, so ``delta <= 0`` saturates even with no
        scores: ``+inf`` under ``"inf"``.)

    Raises
    ------
    ValueError
        If ``delta`` is NaN, the scores are not 1-D, finite and non-negative, or ``saturation``
        or ``bound`` is invalid.
    """
    return _aci_radius(scores, delta, saturation, bound)[0]


def _aci_radius(
    scores: ArrayLike, delta: float, saturation: str, bound: float | None
) -> tuple[float, bool]:
    """(radius, saturated) of :func:`aci_radius`."""
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores must have shape (n,), got shape {s.shape}")
    d = float(delta)
    if math.isnan(d):
        raise ValueError("delta must not be NaN")
    _check_scores(s)
    _check_saturation(saturation)
    if saturation == "bound":
        _check_bound(bound)
    return _checked_radius(s, d, saturation, bound)


def _check_bound(bound: float | None) -> None:
    if bound is None or not float(bound) >= 0.0:
        raise ValueError(f"bound: saturation='bound' needs a finite bound >= 0, got {bound!r}")


def _checked_radius(
    s: NDArray[np.float64], d: float, saturation: str, bound: float | None
) -> tuple[float, bool]:
    """(radius, saturated) of :func:`aci_radius` for arguments already checked: scores (n,)."""
    n = int(s.shape[0])
    if not d <= 0.0:
        if d >= 1.0 or n == 0:
            return 0.0, False
        k = conformal_rank(n, d)
        if k <= n:
            return float(np.partition(s, k - 1)[k - 1]), False
    if saturation == "inf":
        return math.inf, True
    if saturation == "bound":
        return float(bound), True
    return (float(s.max()) if n else 0.0), True


@dataclass(frozen=True, slots=True)
class AciState:
    """Immutable ACP state: per-tau levels and the sliding calibration window.

    Attributes
    ----------
    delta : ndarray, shape (T_pred,)
        Current levels ``delta^tau`` (read-only).
    window : tuple of tuple of ndarray
        One entry per recent step (oldest first, at most the window length); each entry holds
        T_pred read-only arrays of shape (n_tau,) with the scores that step contributed.
    used_n : ndarray of int, shape (T_pred,), or None
        Size of the set behind the last radii (the window plus any offline padding).
    saturated : ndarray of bool, shape (T_pred,), or None
        Where the last radii saturated (delta <= 0 or rank > n).
    pools : tuple of T_pred ndarray, each shape (n,)
        The window's scores of each tau joined (read-only, float64), checked once: built here
        from ``window`` when not given; :func:`acp_step` passes them slid by one step, so that
        a step does not join the whole window again.
    """

    delta: NDArray[np.float64]
    window: tuple[tuple[NDArray[np.float64], ...], ...] = ()
    used_n: NDArray[np.int64] | None = None
    saturated: NDArray[np.bool_] | None = None
    pools: tuple[NDArray[np.float64], ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        d = _as_delta(self.delta)
        t_pred = d.shape[0]
        object.__setattr__(self, "delta", _frozen(d))
        if self.pools:  # slid by acp_step from a window it built and checked itself
            if len(self.pools) != t_pred:
                raise ValueError(f"pools must hold T_pred={t_pred} arrays, got {len(self.pools)}")
            return
        for entry in self.window:
            if len(entry) != t_pred:
                raise ValueError(
                    f"every window entry must hold T_pred={t_pred} arrays, got {len(entry)}"
                )
        pools = []
        for j in range(t_pred):
            pool = np.concatenate([np.empty(0), *(entry[j] for entry in self.window)])
            _check_scores(pool, what=f"window scores of tau={j + 1}")
            pools.append(_frozen(pool))
        object.__setattr__(self, "pools", tuple(pools))

    @classmethod
    def initial(cls, alpha: float, t_pred: int) -> AciState:
        """State at the start of an episode: ``delta_0 = alpha`` for every tau, empty window.

        Parameters
        ----------
        alpha : float
            Target miscoverage in (0, 1).
        t_pred : int
            Prediction horizon T_pred >= 1.

        Returns
        -------
        AciState
            ``delta`` of shape (T_pred,) filled with ``alpha``; no window entries.
        """
        a = _check_alpha(alpha)
        if int(t_pred) != t_pred or t_pred < 1:
            raise ValueError(f"t_pred must be a positive integer, got {t_pred!r}")
        return cls(delta=np.full(int(t_pred), a, dtype=np.float64), window=())

    @property
    def t_pred(self) -> int:
        """Prediction horizon T_pred."""
        return int(self.delta.shape[0])

    def pooled(self, tau_index: int) -> NDArray[np.float64]:
        """All window scores of one tau.

        Parameters
        ----------
        tau_index : int
            0-based index of tau (tau = tau_index + 1).

        Returns
        -------
        ndarray, shape (n,)
            Concatenation over the window's steps (oldest first), read-only.
        """
        return self.pools[tau_index]

    @property
    def n(self) -> NDArray[np.int64]:
        """Calibration-set size per tau, shape (T_pred,)."""
        return np.array([pool.shape[0] for pool in self.pools], dtype=np.int64)


def acp_step(
    state: AciState,
    new_scores_per_tau: Sequence[ArrayLike],
    radii_then: ArrayLike,
    gamma: float,
    alpha: float,
    aggregation: Aggregation = "mean",
    window: int = DEFAULT_WINDOW,
    update: Sequence[bool] | None = None,
    *,
    offline: Sequence[ArrayLike] | None = None,
    n_min: int = 0,
    saturation: str = "max",
    bounds: ArrayLike | None = None,
    delta_min: float | None = None,
) -> tuple[AciState, NDArray[np.float64]]:
    """One ACP step: update delta from this step's misses, slide the window, compute radii.

    For each tau: ``err_i = 1[s_i > radii_then[tau]]`` over the new scores, ``delta^tau`` is
    updated with :func:`aci_update` (no update when there is no new score), the scores are
    appended to the window (the oldest step drops out once it holds ``window`` steps; a step
    contributes an entry even when it has no scores), and the radius is :func:`aci_radius` of the
    pooled window with the new ``delta^tau`` — the window joined by the ``offline`` scores of tau
    while it holds fewer than ``n_min`` scores of tau.

    Parameters
    ----------
    state : AciState
        State after the previous step (``AciState.initial(alpha, T_pred)`` at t = 0).
    new_scores_per_tau : sequence of T_pred array_like, each shape (n_tau,)
        For each tau, scores ``s_i = |x_hat_i^{t|t-tau} - x_i^t|`` of the humans valid at
        ``t - tau`` and ``t`` (empty when no such prediction exists).
    radii_then : array_like, shape (T_pred,)
        Radius ``r_{t-tau}^tau`` in use when each tau-step prediction was made (``+inf`` allowed;
        NaN allowed only where there is no new score).
    gamma : float
        Step size > 0.
    alpha : float
        Target miscoverage in (0, 1).
    aggregation : {"mean", "max"}
        ``"mean"`` for ACP-A, ``"max"`` for ACP-W.
    window : int
        Number of most recent steps kept in the calibration window (SPEC: 30).
    update : sequence of T_pred bool, optional
        Per tau, whether this step's misses update ``delta^tau`` (default: every tau). Where
        False the scores only enter the window (e.g. the radius then came from no data).
    offline : sequence of T_pred array_like, optional
        Offline scores per tau that pad an undersized window (SPEC §6: OffCP-style calibration).
    n_min : int
        Pad while the window holds fewer than ``n_min`` scores of a tau (0: never).
    saturation : {"max", "bound", "inf"}
        See :func:`aci_radius`.
    bounds : array_like, shape (T_pred,), optional
        Finite bound per tau for ``saturation="bound"``.
    delta_min : float in (0, alpha], optional
        A floor under the updated ``delta`` (None: none, SPEC §6): with it the radius is at most
        the ``ceil((n + 1)(1 - delta_min))``-th score, never the saturated one while
        n >= (1 - delta_min) / delta_min.

    Returns
    -------
    new_state : AciState
        Updated levels and window; ``new_state.n`` gives the calibration sizes per tau.
    radii : ndarray, shape (T_pred,)
        Radii ``r_t^tau`` for the prediction made at this step.

    Raises
    ------
    ValueError
        On length mismatches, invalid scores, NaN radii where scores exist, or invalid parameters.
    """
    t_pred = state.t_pred
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a positive integer number of steps, got {window!r}")
    if len(new_scores_per_tau) != t_pred:
        raise ValueError(
            f"new_scores_per_tau must hold T_pred={t_pred} arrays, got {len(new_scores_per_tau)}"
        )
    updating = [True] * t_pred if update is None else [bool(u) for u in update]
    if len(updating) != t_pred:
        raise ValueError(f"update must hold T_pred={t_pred} flags, got {len(updating)}")
    r_then = np.asarray(radii_then, dtype=np.float64)
    if r_then.shape != (t_pred,):
        raise ValueError(f"radii_then must have shape ({t_pred},), got {r_then.shape}")
    g_step, a = _check_gamma(gamma), _check_alpha(alpha)
    _check_aggregation(aggregation)
    if int(n_min) != n_min or n_min < 0:
        raise ValueError(f"n_min must be an integer >= 0, got {n_min!r}")
    if offline is not None and len(offline) != t_pred:
        raise ValueError(f"offline must hold T_pred={t_pred} arrays, got {len(offline)}")
    _check_saturation(saturation)
    bound_of: list[float | None] = [None] * t_pred
    if saturation == "bound":
        if bounds is None or np.shape(bounds) != (t_pred,):
            raise ValueError(f"bounds: saturation='bound' needs shape ({t_pred},), got {bounds!r}")
        bound_of = [float(b) for b in np.asarray(bounds)]
        for b in bound_of:
            _check_bound(b)
    scores = [_frozen(np.array(raw, dtype=np.float64)) for raw in new_scores_per_tau]  # copies
    for j, s in enumerate(scores):
        if s.ndim != 1:
            raise ValueError(f"scores for tau={j + 1} must have shape (n_tau,), got {s.shape}")
    try:  # one check of every new score (the common case: all good); per tau to name a bad one
        _check_scores(np.concatenate(scores))
    except ValueError:
        for j, s in enumerate(scores):
            _check_scores(s, what=f"scores for tau={j + 1}")
        raise
    delta = np.array(state.delta)  # a copy: the state stays immutable
    for j, s in enumerate(scores):
        if s.size and updating[j]:
            if not (r_then[j] >= 0.0):  # rejects NaN and negatives
                raise ValueError(
                    f"radii_then[{j}] (tau={j + 1}) must be a non-negative radius, "
                    f"got {r_then[j]!r}"
                )
            # aci_update of the miss indicators 1[s > r], without converting them: their mean is
            # exactly (number of misses) / n_tau, their max whether any score missed
            misses = s > r_then[j]
            g = np.count_nonzero(misses) / s.size if aggregation == "mean" else float(misses.any())
            delta[j] += g_step * (a - g)
    if delta_min is not None:
        if not 0.0 < delta_min <= a:
            raise ValueError(f"delta_min must be null or in (0, alpha={a}], got {delta_min!r}")
        delta = np.maximum(delta, delta_min)
    entries = (*state.window, tuple(scores))
    dropped = entries[: max(0, len(entries) - int(window))]
    radii = np.empty(t_pred, dtype=np.float64)
    used_n = np.empty(t_pred, dtype=np.int64)
    saturated = np.empty(t_pred, dtype=np.bool_)
    pools = []
    for j in range(t_pred):
        # slide the pooled window instead of joining its steps again: drop the oldest steps'
        # scores from the front, append this step's (the same scores in the same order)
        cut = sum(entry[j].shape[0] for entry in dropped)
        pool = _frozen(np.concatenate((state.pools[j][cut:], scores[j])))
        pools.append(pool)
        if offline is not None and pool.shape[0] < n_min:
            padding = np.asarray(offline[j], dtype=np.float64)
            _check_scores(padding, what=f"offline scores for tau={j + 1}")
            pool = np.concatenate((pool, padding))
        radii[j], saturated[j] = _checked_radius(pool, float(delta[j]), saturation, bound_of[j])
        used_n[j] = pool.shape[0]
    new_state = AciState(
        delta=delta,
        window=entries[len(dropped) :],
        used_n=used_n,
        saturated=saturated,
        pools=tuple(pools),
    )
    return new_state, radii
