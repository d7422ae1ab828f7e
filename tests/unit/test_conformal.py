"""Unit tests of the split-conformal quantile and the adaptive (ACI) updates."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from icp_pipeline.conformal import (
    AciState,
    EmptyCalibrationError,
    aci_radius,
    aci_update,
    acp_step,
    conformal_rank,
    radii_per_step,
    split_conformal_radius,
)

# --------------------------------------------------------------------------- conformal_rank


@pytest.mark.parametrize(
    ("n", "alpha", "k"),
    [
        (1, 0.5, 1),  # 2 * 0.5 = 1
        (1, 0.4, 2),  # 1.2 -> 2 > n
        (2, 0.5, 2),  # 1.5 -> 2
        (2, 0.7, 1),  # 0.9 -> 1
        (19, 0.05, 19),  # 20 * 0.95 = 19 exactly
        (18, 0.05, 19),  # 18.05 -> 19 > n
        (99, 0.05, 95),
        (100, 0.05, 96),  # 95.95 -> 96
        (10, 0.001, 11),  # 10.989 -> 11 > n
        (10, 0.999, 1),  # 0.011 -> 1
        (0, 0.5, 1),
    ],
)
def test_conformal_rank_small_cases(n: int, alpha: float, k: int) -> None:
    assert conformal_rank(n, alpha) == k


@pytest.mark.parametrize(
    ("n", "alpha", "k"),
    [
        (9, 0.7, 3),  # float: 10 * (1 - 0.7) = 3.0000000000000004
        (59, 0.7, 18),  # float: 18.000000000000004
        (999, 0.999, 1),  # float: 1.0000000000000009
        (1999, 0.999, 2),  # float: 2.0000000000000018
    ],
)
def test_conformal_rank_is_robust_to_float_rounding(n: int, alpha: float, k: int) -> None:
    assert (n + 1) * (1 - alpha) > k  # the float product really lands above the integer
    assert math.ceil((n + 1) * (1 - alpha)) == k + 1  # ... so a naive ceil is off by one
    assert conformal_rank(n, alpha) == k


def test_conformal_rank_matches_exact_decimal_arithmetic() -> None:
    for alpha_text in ("0.05", "0.1", "0.3", "0.7", "0.001", "0.999", "0.15"):
        alpha = float(alpha_text)
        for n in (1, 2, 3, 9, 19, 59, 99, 999, 1399):
            exact = math.ceil((n + 1) * (1 - Fraction(alpha_text)))
            assert conformal_rank(n, alpha) == max(1, exact), (alpha_text, n)


def test_conformal_rank_integer_arithmetic_equals_the_rational_formula() -> None:
    """The integer rank is exactly ceil((n + 1)(1 - Fraction(repr(alpha))) - 1e-9), also for
    computed alphas (ACP's running deltas) whose decimal representation is long."""
    rng = np.random.default_rng(3)
    alphas = [0.05, 0.1, 0.7, 0.999, 1e-5, 0.05 + 1e-12, 0.1 * 3, 1 / 3]
    alphas += [float(a) for a in rng.uniform(0.0, 1.0, 200)]
    alphas += [float(a) for a in 0.05 + rng.normal(0.0, 1e-3, 200)]
    for alpha in alphas:
        for n in (0, 1, 2, 9, 19, 99, 111, 1399, 10**6 + 3):
            exact = (n + 1) * (1 - Fraction(repr(alpha))) - Fraction(1, 10**9)
            assert conformal_rank(n, alpha) == max(1, math.ceil(exact)), (alpha, n)


@pytest.mark.parametrize("alpha", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_conformal_rank_rejects_bad_alpha(alpha: float) -> None:
    with pytest.raises(ValueError, match="alpha"):
        conformal_rank(10, alpha)


def test_conformal_rank_rejects_negative_n() -> None:
    with pytest.raises(ValueError, match="n must"):
        conformal_rank(-1, 0.1)


# --------------------------------------------------------------------------- split_conformal_radius


def test_radius_n1() -> None:
    ok = split_conformal_radius([0.7], 0.5)
    assert (ok.radius, ok.n, ok.rank, ok.undersized) == (0.7, 1, 1, False)
    small = split_conformal_radius([0.7], 0.4, undersized="max")
    assert (small.radius, small.rank, small.undersized) == (0.7, 2, True)
    inf = split_conformal_radius([0.7], 0.4, undersized="inf")
    assert inf.radius == math.inf and inf.undersized


def test_radius_n2_is_order_statistic() -> None:
    assert split_conformal_radius([3.0, 1.0], 0.5).radius == 3.0  # k = 2
    assert split_conformal_radius([3.0, 1.0], 0.7).radius == 1.0  # k = 1


def test_radius_with_ties_counts_multiplicity() -> None:
    s = [1.0, 2.0, 1.0, 1.0]
    assert split_conformal_radius(s, 0.25).radius == 2.0  # k = ceil(3.75) = 4
    assert split_conformal_radius(s, 0.5).radius == 1.0  # k = ceil(2.5) = 3
    assert split_conformal_radius([0.5] * 5, 0.3).radius == 0.5


def test_radius_extreme_alpha() -> None:
    s = np.arange(1.0, 11.0)  # 1..10, shuffled below
    s = s[[3, 7, 0, 9, 5, 1, 8, 2, 6, 4]]
    tiny = split_conformal_radius(s, 0.001, undersized="max")
    assert tiny.undersized and tiny.radius == 10.0 and tiny.rank == 11
    assert split_conformal_radius(s, 0.001, undersized="inf").radius == math.inf
    big = split_conformal_radius(s, 0.999)
    assert big.radius == 1.0 and not big.undersized
    many = np.arange(999, 0, -1, dtype=np.float64)  # 999..1
    assert split_conformal_radius(many, 0.001).radius == 999.0  # k = 999, exactly n
    assert split_conformal_radius(many, 0.05).radius == 950.0  # k = ceil(950) = 950


def test_radius_float_rounding_case() -> None:
    s = np.arange(1.0, 10.0)[::-1]  # n = 9; alpha 0.7 -> k = 3, not 4
    assert split_conformal_radius(s, 0.7).radius == 3.0


def test_radius_n0_raises() -> None:
    with pytest.raises(EmptyCalibrationError, match="n = 0"):
        split_conformal_radius([], 0.1)
    assert issubclass(EmptyCalibrationError, ValueError)


@pytest.mark.parametrize(
    ("scores", "match"),
    [
        ([0.1, math.nan], "finite"),
        ([0.1, math.inf], "finite"),
        ([0.1, -0.2], "non-negative"),
        ([[0.1, 0.2]], "shape"),
    ],
)
def test_radius_rejects_bad_scores(scores: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        split_conformal_radius(scores, 0.1)


def test_radius_rejects_bad_options() -> None:
    with pytest.raises(ValueError, match="undersized"):
        split_conformal_radius([0.1], 0.1, undersized="clip")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="alpha"):
        split_conformal_radius([0.1], 1.0)


# --------------------------------------------------------------------------- radii_per_step


def test_radii_per_step_matches_sorted_reference() -> None:
    rng = np.random.default_rng(3)
    scores = rng.exponential(size=(257, 5)) * np.arange(1, 6)
    valid = rng.random((257, 5)) < 0.8
    scores[~valid] = np.nan  # masked entries are never read
    res = radii_per_step(scores, valid, 0.05)
    for j in range(5):
        col = np.sort(scores[valid[:, j], j])
        k = math.ceil((col.size + 1) * 0.95 - 1e-12)
        assert res.n[j] == col.size and res.rank[j] == k
        assert res.radii[j] == col[k - 1]
    assert res.n_undersized == 0
    assert res.radii.dtype == np.float64 and res.radii.shape == (5,)


def test_radii_per_step_list_input_and_undersized_count() -> None:
    cols = [np.array([0.2, 0.1, 0.4]), np.arange(1.0, 40.0), np.array([0.9])]
    res = radii_per_step(cols, None, 0.05, undersized="max")
    np.testing.assert_array_equal(res.n, [3, 39, 1])
    np.testing.assert_array_equal(res.undersized, [True, False, True])
    assert res.n_undersized == 2
    np.testing.assert_array_equal(res.radii, [0.4, 38.0, 0.9])  # k(39) = ceil(38) = 38
    res_inf = radii_per_step(cols, None, 0.05, undersized="inf")
    np.testing.assert_array_equal(res_inf.radii, [math.inf, 38.0, math.inf])


def test_radii_per_step_unmasked_2d() -> None:
    scores = np.array([[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]])
    res = radii_per_step(scores, None, 0.5)  # k = 2
    np.testing.assert_array_equal(res.radii, [2.0, 5.0])


def test_radii_per_step_empty_tau_raises_naming_tau() -> None:
    scores = np.ones((4, 3))
    valid = np.ones((4, 3), dtype=bool)
    valid[:, 2] = False
    with pytest.raises(EmptyCalibrationError, match="tau=3"):
        radii_per_step(scores, valid, 0.1)


def test_radii_per_step_rejects_bad_valid_entries_and_mask() -> None:
    scores = np.ones((4, 2))
    scores[1, 0] = -1.0
    with pytest.raises(ValueError, match="non-negative"):
        radii_per_step(scores, np.ones((4, 2), dtype=bool), 0.1)
    with pytest.raises(ValueError, match="valid"):
        radii_per_step(np.ones((4, 2)), np.ones((4, 3), dtype=bool), 0.1)


# --------------------------------------------------------------------------- ACI


def test_aci_update_direction() -> None:
    delta = np.array([0.05, 0.05])
    out = aci_update(delta, [np.array([True]), np.array([False, False])], 0.1, 0.05)
    np.testing.assert_allclose(out, [0.05 + 0.1 * (0.05 - 1.0), 0.05 + 0.1 * 0.05])
    assert out[0] < 0.05 < out[1]  # a miss lowers delta, no miss raises it
    np.testing.assert_array_equal(delta, [0.05, 0.05])  # input untouched


def test_aci_update_mean_vs_max() -> None:
    err = [np.array([True, False, False, False])]
    mean = aci_update([0.1], err, 0.05, 0.1, "mean")
    worst = aci_update([0.1], err, 0.05, 0.1, "max")
    np.testing.assert_allclose(mean, [0.1 + 0.05 * (0.1 - 0.25)])
    np.testing.assert_allclose(worst, [0.1 + 0.05 * (0.1 - 1.0)])


def test_aci_update_no_feedback_leaves_delta() -> None:
    out = aci_update([0.3, -0.2], [np.array([], dtype=bool), np.array([True])], 0.05, 0.1)
    assert out[0] == 0.3
    np.testing.assert_allclose(out[1], -0.2 + 0.05 * (0.1 - 1.0))


def test_aci_update_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="T_pred=2"):
        aci_update([0.1, 0.1], [np.array([True])], 0.05, 0.1)
    with pytest.raises(ValueError, match="gamma"):
        aci_update([0.1], [np.array([True])], 0.0, 0.1)
    with pytest.raises(ValueError, match="aggregation"):
        aci_update([0.1], [np.array([True])], 0.1, 0.1, "median")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        aci_update([0.1], [np.array([2.0])], 0.1, 0.1)


def test_aci_radius_edge_cases_literal() -> None:
    s = np.array([0.3, 0.1, 0.2])
    assert aci_radius(s, 0.0, "inf") == math.inf
    assert aci_radius(s, -0.5, "inf") == math.inf
    assert aci_radius([], -0.1, "inf") == math.inf  # delta <= 0 is checked first
    assert aci_radius(s, 1.0, "inf") == 0.0
    assert aci_radius(s, 1.7, "inf") == 0.0
    assert aci_radius([], 0.5, "inf") == 0.0
    assert aci_radius(s, 0.05, "inf") == math.inf  # rank ceil(3.8) = 4 > 3
    assert aci_radius(s, 0.5, "inf") == 0.2  # rank 2
    assert aci_radius(s, 0.9, "inf") == 0.1  # rank ceil(0.4) = 1
    with pytest.raises(ValueError, match="NaN"):
        aci_radius(s, math.nan)


def test_aci_radius_saturates_at_a_finite_bound_by_default() -> None:
    s = np.array([0.3, 0.1, 0.2])
    assert aci_radius(s, 0.0) == 0.3  # the largest score
    assert aci_radius(s, -0.5) == 0.3
    assert aci_radius(s, 0.05) == 0.3  # rank 4 > 3
    assert aci_radius([], -0.1) == 0.0  # no score, no bound
    assert aci_radius(s, 0.5) == 0.2  # the rank as before where it is defined
    assert aci_radius(s, -0.5, "bound", 1.25) == 1.25
    assert aci_radius(s, 0.05, "bound", 1.25) == 1.25
    with pytest.raises(ValueError, match="bound"):
        aci_radius(s, 0.0, "bound")
    with pytest.raises(ValueError, match="saturation"):
        aci_radius(s, 0.0, "huge")


def test_acp_step_pads_an_undersized_window_with_offline_scores() -> None:
    offline = [np.linspace(0.0, 1.0, 101)]  # 101 offline scores, 0.00 .. 1.00
    st = AciState.initial(0.05, 1)
    # 3 online scores < n_min = 10: the set is window + offline, so the rank is defined
    st1, r1 = acp_step(st, [np.array([5.0, 5.0, 5.0])], [np.nan], 0.05, 0.05, "mean",
                       update=[False], offline=offline, n_min=10)  # fmt: skip
    assert st1.used_n[0] == 104 and not st1.saturated[0]
    assert r1[0] == pytest.approx(0.99)  # rank ceil(105 · 0.95) = 100 of 104
    # without padding the same window saturates at its largest score
    st2, r2 = acp_step(st, [np.array([5.0, 5.0, 5.0])], [np.nan], 0.05, 0.05, "mean",
                       update=[False])  # fmt: skip
    assert st2.used_n[0] == 3 and st2.saturated[0] and r2[0] == 5.0
    # the literal reconstruction: +inf
    _, r3 = acp_step(st, [np.array([5.0, 5.0, 5.0])], [np.nan], 0.05, 0.05, "mean",
                     update=[False], saturation="inf")  # fmt: skip
    assert r3[0] == math.inf
    # once the window holds n_min scores, padding stops
    big = np.full(12, 0.5)
    st4, r4 = acp_step(st, [big], [np.nan], 0.05, 0.05, "mean", update=[False],
                       offline=offline, n_min=10)  # fmt: skip
    assert st4.used_n[0] == 12 and st4.saturated[0] and r4[0] == 0.5  # rank 13 > 12


def test_acp_initial_state() -> None:
    st = AciState.initial(0.05, 5)
    np.testing.assert_array_equal(st.delta, np.full(5, 0.05))
    assert st.window == () and st.t_pred == 5
    np.testing.assert_array_equal(st.n, np.zeros(5))
    with pytest.raises(ValueError):
        st.delta[0] = 1.0  # immutable


def test_acp_step_miss_raises_radius_and_no_miss_lowers_it() -> None:
    scores = [np.linspace(0.05, 1.0, 20)]  # 20 scores -> rank at delta 0.5 is 11
    st0 = AciState(delta=np.array([0.5]), window=())
    st1, r1 = acp_step(st0, scores, np.array([math.inf]), 0.05, 0.5, "max")  # no miss
    assert st1.delta[0] == pytest.approx(0.5 + 0.05 * 0.5)
    st2, r2 = acp_step(st0, scores, np.array([0.0]), 0.05, 0.5, "max")  # every score misses
    assert st2.delta[0] == pytest.approx(0.5 - 0.05 * 0.5)
    r_base = aci_radius(scores[0], 0.5)
    assert r2[0] > r_base > r1[0]


def test_acp_step_window_slides_and_empty_steps_count() -> None:
    st = AciState.initial(0.1, 2)
    for step in range(5):
        st, _ = acp_step(
            st,
            [np.full(3, float(step)), np.array([])],
            np.array([100.0, math.nan]),  # NaN radius is fine without scores
            0.05,
            0.1,
            window=3,
        )
    assert len(st.window) == 3
    np.testing.assert_array_equal(st.n, [9, 0])
    np.testing.assert_array_equal(np.unique(st.pooled(0)), [2.0, 3.0, 4.0])  # oldest dropped
    # tau=2 never got feedback: delta stays at alpha; tau=1 had 5 hit-free steps
    assert st.delta[1] == 0.1
    assert st.delta[0] == pytest.approx(0.1 + 5 * 0.05 * 0.1)


def test_acp_step_radius_uses_window_with_new_scores() -> None:
    st = AciState.initial(0.5, 1)
    st, r = acp_step(st, [np.array([0.4, 0.2, 0.3])], np.array([1.0]), 0.01, 0.5)
    # delta = 0.5 + 0.01 * 0.5 = 0.505 -> rank ceil(4 * 0.495) = 2 -> 0.3
    assert r[0] == 0.3
    st, r = acp_step(st, [np.array([])], np.array([1.0]), 0.01, 0.5)
    assert r[0] == 0.3  # window still holds the earlier scores


def test_acp_step_rejects_bad_input() -> None:
    st = AciState.initial(0.1, 2)
    with pytest.raises(ValueError, match="T_pred=2"):
        acp_step(st, [np.array([0.1])], np.array([1.0, 1.0]), 0.05, 0.1)
    with pytest.raises(ValueError, match="radii_then"):
        acp_step(st, [np.array([0.1]), np.array([])], np.array([math.nan, 1.0]), 0.05, 0.1)
    with pytest.raises(ValueError, match="finite"):
        acp_step(st, [np.array([math.nan]), np.array([])], np.array([1.0, 1.0]), 0.05, 0.1)
    with pytest.raises(ValueError, match="window"):
        acp_step(st, [np.array([]), np.array([])], np.array([1.0, 1.0]), 0.05, 0.1, window=0)


def test_acp_step_floor_keeps_delta_up_and_the_radius_a_window_quantile() -> None:
    """Misses every step drive ACP-W's delta below 0 and the radius to the window's largest
    score (saturated); with delta_min = 0.01 delta stops there and the radius is the
    ceil((n+1)(0.99))-th score of the 200 in the window, below the largest."""
    scores = [np.linspace(0.01, 2.0, 200)]
    free = floored = AciState.initial(0.05, 1)
    for _ in range(20):  # each step: every score missed a zero radius
        free, r_free = acp_step(free, scores, [0.0], 0.01, 0.05, "max", window=1)
        floored, r_floor = acp_step(floored, scores, [0.0], 0.01, 0.05, "max", window=1,
                                    delta_min=0.01)  # fmt: skip
    assert free.delta[0] < 0 and free.saturated[0] and r_free[0] == 2.0
    assert floored.delta[0] == 0.01 and not floored.saturated[0]
    assert r_floor[0] == np.sort(scores[0])[math.ceil(201 * 0.99) - 1] < 2.0
    with pytest.raises(ValueError, match="delta_min"):
        acp_step(free, scores, [0.0], 0.01, 0.05, "max", delta_min=0.2)


def test_acp_step_without_update_keeps_delta_but_fills_the_window():
    state = AciState.initial(0.1, 2)
    scores = [np.array([5.0, 6.0]), np.array([7.0])]
    new, _ = acp_step(state, scores, [0.0, 0.0], gamma=0.5, alpha=0.1, update=[False, True])
    assert new.delta[0] == pytest.approx(0.1)  # misses against radius 0 ignored for tau 1
    assert new.delta[1] == pytest.approx(0.1 + 0.5 * (0.1 - 1.0))
    np.testing.assert_array_equal(new.n, [2, 1])
    with pytest.raises(ValueError, match="update"):
        acp_step(state, scores, [0.0, 0.0], gamma=0.5, alpha=0.1, update=[True])


def test_acp_step_equals_its_definition_bit_for_bit(rng) -> None:
    """acp_step (delta from miss counts, a window pool slid step by step) gives the same floats
    as its definition: aci_update of the miss indicators, then aci_radius of the window's
    steps joined again (padded while short), over windows that fill, slide and shrink."""
    offline = [rng.random(40) for _ in range(3)]
    # gamma = 1: the aggregated miss rate's last bit reaches delta
    for aggregation, gamma in (("mean", 0.05), ("mean", 1.0), ("max", 0.01)):
        state, radii = AciState.initial(0.1, 3), np.full(3, 0.15)
        for step, window in enumerate([4] * 30 + [2] * 4):
            scores = [rng.random(rng.integers(0, 12)) * 0.3 for _ in range(3)]
            update = rng.random(3) < 0.8
            new, new_radii = acp_step(state, scores, radii, gamma, 0.1, aggregation, window,
                                      update, offline=offline, n_min=10)  # fmt: skip
            errors = [s > r if u else s[:0] for s, r, u in zip(scores, radii, update, strict=True)]
            delta = aci_update(state.delta, errors, gamma, 0.1, aggregation)
            assert new.delta.tobytes() == delta.tobytes(), step
            joined = (*state.window, tuple(scores))[-window:]
            for j in range(3):
                pool = np.concatenate([np.empty(0), *(entry[j] for entry in joined)])
                assert new.pooled(j).tobytes() == pool.tobytes(), (step, j)
                if pool.size < 10:
                    pool = np.concatenate([pool, offline[j]])
                assert new_radii[j] == aci_radius(pool, delta[j]), (step, j)
                assert new.used_n[j] == pool.size
            state, radii = new, new_radii
