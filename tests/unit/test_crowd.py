import numpy as np
import pytest

from icp_pipeline.sim import (
    Bodies,
    CrowdConfig,
    EpisodeLimits,
    GoalDynamics,
    OrcaHumans,
    SocialForceHumans,
    case_rng,
    circle_crossing,
    from_scenarios,
    initial_state,
    rollout,
    step,
    termination,
)


def two_body_state(robot, human, config, robot_goal=(10.0, 0.0), human_goal=(-10.0, 0.0)):
    return initial_state([robot], [robot_goal], [[human]], [[human_goal]], [[1.0]], config)


def test_termination_flags_on_hand_built_states():
    cfg = CrowdConfig()
    collide = two_body_state((0.0, 0.0), (0.79, 0.0), cfg)
    clear = two_body_state((0.0, 0.0), (0.81, 0.0), cfg)
    at_goal = two_body_state((9.7, 0.0), (0.0, 5.0), cfg)
    flags = termination(collide, cfg)
    assert flags.collision[0] and not flags.reached[0] and not flags.timeout[0]
    assert not termination(clear, cfg).done[0]
    assert termination(at_goal, cfg).reached[0]
    # collision takes precedence over reaching the goal, timeout over both
    both = two_body_state((9.7, 0.0), (9.7, 0.5), cfg)
    assert termination(both, cfg).collision[0] and not termination(both, cfg).reached[0]
    late = initial_state(
        [[9.7, 0.0]], [[10.0, 0.0]], [[[9.7, 0.5]]], [[[0, 0]]], [[1.0]], cfg, step=cfg.max_steps
    )
    flags = termination(late, cfg)
    assert flags.timeout[0] and not flags.collision[0] and not flags.reached[0]
    assert cfg.max_steps == 196


def test_step_is_pure_and_moves_robot_by_command():
    cfg = CrowdConfig()
    state = from_scenarios([circle_crossing(5, case_rng(0, 0))], cfg)
    before = state.human_pos.copy()
    new = step(state, [[0.5, -0.25]], cfg)
    np.testing.assert_array_equal(state.human_pos, before)
    np.testing.assert_allclose(new.robot_pos, state.robot_pos + 0.25 * np.array([[0.5, -0.25]]))
    np.testing.assert_allclose(new.human_pos, state.human_pos + 0.25 * new.human_vel)
    assert new.step == 1 and state.step == 0


def test_humans_react_to_a_visible_robot_only():
    seen, unseen = CrowdConfig(), CrowdConfig(robot_visible=False)
    # robot standing right in the human's way
    args = ((0.0, 0.0), (-1.5, 0.0))
    v_seen = step(two_body_state(*args, seen, human_goal=(5.0, 0.0)), [[0.0, 0.0]], seen).human_vel
    v_unseen = step(two_body_state(*args, unseen, human_goal=(5.0, 0.0)), [[0.0, 0.0]], unseen)
    np.testing.assert_allclose(v_unseen.human_vel[0, 0], [1.0, 0.0])
    assert not np.allclose(v_seen[0, 0], [1.0, 0.0])


def test_social_force_head_on_agents_never_overlap_and_both_progress():
    cfg = CrowdConfig(human_model=SocialForceHumans(), robot_visible=False)
    state = initial_state(
        [[0.0, 20.0]],
        [[0.0, 20.0]],
        [[[-4.0, 0.05], [4.0, -0.05]]],
        [[[4.0, 0.0], [-4.0, 0.0]]],
        [[1.0, 1.0]],
        cfg,
    )
    min_gap = np.inf
    for _ in range(80):
        state = step(state, [[0.0, 0.0]], cfg)
        min_gap = min(min_gap, np.linalg.norm(state.human_pos[0, 0] - state.human_pos[0, 1]))
    assert min_gap >= 0.8 - 0.1
    assert state.human_pos[0, 0, 0] > 3.0 and state.human_pos[0, 1, 0] < -3.0


def test_goal_shifts_fire_exactly_when_remaining_distance_falls_below_threshold():
    cfg = CrowdConfig(goals=GoalDynamics(goal_shifts=True))
    scenarios = [circle_crossing(10, case_rng(1, k)) for k in range(4)]
    state = from_scenarios(scenarios, cfg, np.random.default_rng(0))
    assert np.all(state.shift_pending.sum(axis=2) >= 1)
    assert np.all(np.diff(state.shift_threshold, axis=2) <= 0)  # largest threshold first
    goals0 = state.human_goal.copy()
    for _ in range(120):
        new = step(state, np.zeros((4, 2)), cfg)
        remaining = np.linalg.norm(state.human_goal - new.human_pos, axis=-1)  # before any shift
        fired = state.shift_pending & ~new.shift_pending
        assert np.all(fired.sum(axis=2) <= 1)  # one threshold at a time
        b, i, s = np.nonzero(fired)
        assert np.all(remaining[b, i] < state.shift_threshold[b, i, s])
        first = np.argmax(state.shift_pending, axis=2)
        waiting = state.shift_pending.any(axis=2) & ~fired.any(axis=2)
        thr = np.take_along_axis(state.shift_threshold, first[..., None], axis=2)[..., 0]
        assert np.all(remaining[waiting] >= thr[waiting])
        shifted = fired.any(axis=2)
        assert np.all((new.human_goal != state.human_goal).any(axis=-1) <= shifted)
        for bb, ii in zip(
            *np.nonzero(shifted & (new.human_goal != state.human_goal).any(-1)), strict=True
        ):
            others = np.vstack(
                [
                    new.robot_pos[bb],
                    new.robot_goal[bb],
                    np.delete(new.human_pos[bb], ii, 0),
                    np.delete(new.human_goal[bb], ii, 0),
                ]
            )
            assert np.linalg.norm(others - new.human_goal[bb, ii], axis=1).min() >= 1.05
        state = new
    moved = np.linalg.norm(state.human_goal - goals0, axis=-1) > 0
    assert moved.mean() > 0.9  # nearly every human had at least one shift
    assert np.all(np.abs(state.human_goal - goals0) <= 2 * cfg.goals.shift_range + 1e-9)


def test_end_goal_change_gives_a_new_id():
    cfg = CrowdConfig(goals=GoalDynamics(end_goal_changes=True), robot_visible=False)
    state = initial_state(
        [[0.0, 20.0]],
        [[0.0, 20.0]],
        [[[0.0, 0.0]]],
        [[[1.0, 0.0]]],
        [[1.0]],
        cfg,
        np.random.default_rng(0),
    )
    for _ in range(8):
        state = step(state, [[0.0, 0.0]], cfg)
    assert state.human_id[0, 0] == 1 and state.next_id[0] == 2
    assert np.linalg.norm(state.human_goal[0, 0] - [1.0, 0.0]) > 1.0


def test_batch_equals_episodes_one_by_one_and_rollout_equals_steps():
    cfg = CrowdConfig(goals=GoalDynamics(goal_shifts=True))
    scenarios = [circle_crossing(6, case_rng(2, k)) for k in range(3)]
    batch = from_scenarios(scenarios, cfg, np.random.default_rng(5))
    single_rng = np.random.default_rng(5)
    singles = [from_scenarios([s], cfg, single_rng) for s in scenarios]
    path = np.linspace(batch.robot_pos[0], batch.robot_pos[0] + [3.0, 0.0], 13)
    rolled = rollout(batch, path, cfg)
    for b, single in enumerate(singles):
        one = rollout(single, path, cfg)
        np.testing.assert_array_equal(rolled.humans[b], one.humans[0])
        state = single
        for t in range(12):
            state = step(state, [(path[t + 1] - path[t]) / cfg.time_step], cfg)
            np.testing.assert_array_equal(rolled.humans[b, t + 1], state.human_pos[0])
    assert np.all(rolled.n_frames == 13)


def test_rollout_stops_when_robot_reaches_goal():
    cfg = CrowdConfig()
    state = two_body_state((0.0, 0.0), (0.0, 5.0), cfg, robot_goal=(2.0, 0.0))
    path = np.stack([np.linspace(0.0, 4.0, 17), np.zeros(17)], axis=1)  # 0.25 m per frame
    out = rollout(state, path, cfg)
    # frame 7 at x = 1.75 is the first within 0.4 of the goal; recording stops there
    assert out.n_frames[0] == 8
    np.testing.assert_allclose(out.robot[0, 7], [1.75, 0.0])


@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: CrowdConfig(human_model="boids"), "human_model"),
        (lambda: CrowdConfig(time_step=0.0), "time_step"),
        (lambda: OrcaHumans(max_neighbors=-2), "max_neighbors"),
        (lambda: OrcaHumans(safety_margin=-1.0), "safety_margin"),
        (lambda: Bodies(human_radius=-0.1), "human_radius"),
        (lambda: GoalDynamics(candidates=0), "candidates"),
        (lambda: EpisodeLimits(time_limit=0.0), "time_limit"),
        (lambda: SocialForceHumans(b=0.0), "b"),
    ],
)
def test_bad_config_names_the_key(build, key):
    with pytest.raises(ValueError, match=key):
        build()


class _Still:
    """A Python human model: everyone stands still."""

    def velocities(self, state, config):
        return np.zeros_like(state.human_vel)


def test_a_python_human_model_drives_step_and_rollout():
    cfg = CrowdConfig(human_model=_Still())
    assert not cfg.compiled
    state = from_scenarios([circle_crossing(4, case_rng(0, 0))], cfg)
    moved = step(state, [[1.0, 0.0]], cfg)
    np.testing.assert_array_equal(moved.human_pos, state.human_pos)
    np.testing.assert_allclose(moved.robot_pos, state.robot_pos + [[0.25, 0.0]])
    path = state.robot_pos[0] + np.outer(np.arange(5), [0.25, 0.0])
    out = rollout(state, path, cfg)
    assert out.n_frames[0] == 5
    np.testing.assert_array_equal(out.humans[0, 4], state.human_pos[0])


def test_python_and_compiled_orca_agree():
    """A Python model that calls ORCA itself reproduces the compiled step exactly."""
    from icp_pipeline.sim import orca_velocities

    class PythonOrca:
        def velocities(self, state, config):
            pos = np.concatenate([state.human_pos, state.robot_pos[:, None]], axis=1)
            vel = np.concatenate([state.human_vel, state.robot_vel[:, None]], axis=1)
            goal = state.human_goal - state.human_pos
            pref = np.zeros_like(pos)
            pref[:, :-1] = goal / np.maximum(np.linalg.norm(goal, axis=-1, keepdims=True), 1.0)
            speeds = np.concatenate([state.v_pref, np.zeros((state.batch_size, 1))], axis=1)
            out = orca_velocities(pos, vel, pref, np.full(pos.shape[:2], 0.56), speeds,
                                  time_step=0.25, neighbor_dist=10.0,
                                  max_neighbors=pos.shape[1] - 1, time_horizon=5.0)  # fmt: skip
            return out[:, :-1]

    compiled, python = CrowdConfig(), CrowdConfig(human_model=PythonOrca())
    a = b = from_scenarios([circle_crossing(6, case_rng(3, 0))], compiled)
    for _ in range(8):
        a, b = step(a, [[0.5, 0.5]], compiled), step(b, [[0.5, 0.5]], python)
    np.testing.assert_allclose(a.human_pos, b.human_pos, atol=1e-12)


def test_bad_state_and_command_name_the_argument():
    cfg = CrowdConfig()
    with pytest.raises(ValueError, match="human_goal"):
        initial_state([[0, 0]], [[1, 1]], [[[0, 1]]], [[[0, 1], [1, 1]]], [[1.0]], cfg)
    with pytest.raises(ValueError, match="v_pref"):
        initial_state([[0, 0]], [[1, 1]], [[[0, 1]]], [[[0, 2]]], [[-1.0]], cfg)
    with pytest.raises(ValueError, match="rng"):
        initial_state(
            [[0, 0]],
            [[1, 1]],
            [[[0, 1]]],
            [[[0, 2]]],
            [[1.0]],
            CrowdConfig(goals=GoalDynamics(goal_shifts=True)),
        )
    state = from_scenarios([circle_crossing(3, case_rng(0, 0))], cfg)
    with pytest.raises(ValueError, match="robot_velocity"):
        step(state, [[np.nan, 0.0]], cfg)


def test_goal_shift_thresholds_are_sorted_uniform_draws_per_shift():
    """A human with one shift draws ONE uniform: threshold / d0 ~ U(0, 1) (mean 1/2, not the
    2/3 of max(U1, U2)); with two shifts the larger of two uniforms fires first (SPEC §4)."""
    from scipy import stats

    cfg = CrowdConfig(goals=GoalDynamics(goal_shifts=True, max_goal_shifts=2))
    scenarios = [circle_crossing(10, case_rng(7, k)) for k in range(200)]
    state = from_scenarios(scenarios, cfg, np.random.default_rng(3))
    d0 = np.linalg.norm(state.human_goal - state.human_pos, axis=-1)
    u = state.shift_threshold / d0[..., None]  # (B, N, 2)
    n_shifts = state.shift_pending.sum(axis=2)
    one, two = n_shifts == 1, n_shifts == 2
    assert one.sum() > 500 and two.sum() > 500
    assert np.all(u[one][:, 1] == 0.0)  # the unused slot never fires
    assert stats.kstest(u[one][:, 0], "uniform").pvalue > 1e-3
    assert abs(u[one][:, 0].mean() - 0.5) < 0.03
    # two shifts: the first threshold is the max of two uniforms (CDF x²), the second the min
    assert stats.kstest(u[two][:, 0], lambda x: np.clip(x, 0, 1) ** 2).pvalue > 1e-3
    assert stats.kstest(u[two][:, 1], lambda x: 1 - (1 - np.clip(x, 0, 1)) ** 2).pvalue > 1e-3


GOAL_FIELDS = ("shift_threshold", "shift_pending", "shift_candidates", "goal_candidates")


def goal_draw_count(n, g):
    """Raw outputs per episode, as documented: N·(1 + S + 2·S·K) for goal shifts, 3·N·E·K for
    end-goal changes."""
    s, k, e = g.max_goal_shifts, g.candidates, g.max_end_goal_changes
    return g.goal_shifts * n * (1 + s + 2 * s * k) + g.end_goal_changes * 3 * n * e * k


def reference_goal_pools(raw, pos, goal, v_pref, g):
    """The documented map of raw (B, P) uint64 outputs to the pools, in plain numpy: per episode
    n_shifts (N), thresholds (N, S), offsets (N, S, K, 2), angles (N, E, K), noise (N, E, K, 2);
    pos, goal (B, N, 2), v_pref (B, N)."""
    (b, n), (s, k, e) = pos.shape[:2], (g.max_goal_shifts, g.candidates, g.max_end_goal_changes)
    sizes = [n, n * s, n * s * k * 2] if g.goal_shifts else []
    sizes += [n * e * k, n * e * k * 2] if g.end_goal_changes else []
    assert sum(sizes) == raw.shape[1]
    parts = iter(np.split(raw, np.cumsum(sizes)[:-1], axis=1))
    u = lambda x, shape: (x >> 11).astype(np.float64).reshape(b, *shape) * 2.0**-53  # noqa: E731
    out = {f: np.zeros(shape) for f, shape in [
        ("shift_threshold", (b, n, s)), ("shift_candidates", (b, n, s, k, 2)),
        ("goal_candidates", (b, n, e, k, 2))]}  # fmt: skip
    out["shift_pending"] = np.zeros((b, n, s), dtype=bool)
    if g.goal_shifts:
        n_shifts = 1 + (((next(parts) >> 32) * np.uint64(s)) >> 32).astype(np.int64)
        out["shift_pending"] = np.arange(s) < n_shifts[..., None]
        draws = np.where(out["shift_pending"], u(next(parts), (n, s)), 0.0)
        d0 = np.sqrt(((goal - pos) ** 2).sum(-1))
        out["shift_threshold"] = -np.sort(-draws, axis=-1) * d0[..., None]
        r = g.shift_range
        out["shift_candidates"] = -r + 2 * r * u(next(parts), (n, s, k, 2))
    if g.end_goal_changes:
        phi = 2 * np.pi * u(next(parts), (n, e, k))
        ring = g.circle_radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        noise = g.noise_per_v_pref * v_pref[:, :, None, None, None]
        out["goal_candidates"] = ring + (-1 + 2 * u(next(parts), (n, e, k, 2))) * noise
    return out


def goal_args(b, n, seed):
    rr = np.random.default_rng(seed)
    args = [rr.normal(size=(b, 2)), rr.normal(size=(b, 2)), 3 * rr.normal(size=(b, n, 2))]
    return args + [3 * rr.normal(size=(b, n, 2)), rr.uniform(0.5, 1.5, (b, n))]


@pytest.mark.parametrize("shifts,ends", [(True, False), (False, True), (True, True)])
def test_goal_pools_equal_the_numpy_reference_of_the_raw_outputs(shifts, ends):
    """The pools are the documented map of the generator's raw outputs, checked against a numpy
    reference from the same outputs (random ones, and the extremes 0 and 2⁶⁴ − 1): n_shifts and
    pending exactly, the floats within 4 ulp of their scale (r for offsets, d0 for thresholds,
    R + noise for new goals)."""
    from types import SimpleNamespace

    eps = np.finfo(float).eps
    for n, s, k, e in [(10, 2, 16, 4), (5, 3, 2, 1), (1, 1, 1, 1), (7, 4, 3, 2)]:
        b = 8
        args = goal_args(b, n, n)
        goals = GoalDynamics(goal_shifts=shifts, end_goal_changes=ends, max_goal_shifts=s,
                             candidates=k, max_end_goal_changes=e)  # fmt: skip
        count = b * goal_draw_count(n, goals)
        raw = np.random.PCG64(n).random_raw(count)
        raw[: count // 4], raw[-count // 4 :] = 0, np.uint64(2**64 - 1)  # the extremes, both ends

        def random_raw(c, raw=raw):
            assert c == len(raw)
            return raw.copy()

        fake = SimpleNamespace(bit_generator=SimpleNamespace(random_raw=random_raw))
        state = initial_state(*args, CrowdConfig(goals=goals), fake)
        want = reference_goal_pools(raw.reshape(b, -1), args[2], args[3], args[4], goals)
        np.testing.assert_array_equal(state.shift_pending, want["shift_pending"])
        d0 = np.linalg.norm(args[3] - args[2], axis=-1).max()
        scale = {"shift_threshold": d0, "shift_candidates": goals.shift_range,
                 "goal_candidates": goals.circle_radius + 1.5 * goals.noise_per_v_pref}  # fmt: skip
        for f, sc in scale.items():
            got = getattr(state, f)
            assert got.dtype == want[f].dtype and got.shape == want[f].shape, f
            np.testing.assert_allclose(got, want[f], rtol=4 * eps, atol=4 * eps * sc, err_msg=f)
        if shifts:  # both ends of the bounded map were reached
            assert {1, s} <= set(state.shift_pending.sum(axis=2).ravel().tolist())


@pytest.mark.parametrize("pre", [0, 1])
@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.MT19937, np.random.Philox,
                                    np.random.SFC64])  # fmt: skip
def test_goal_draws_advance_the_generator_by_the_documented_count(bitgen, pre):
    """Drawing B episodes of pools advances any bit generator by exactly B·count raw outputs
    and touches nothing else of it (a buffered 32-bit half, ``pre`` odd, is kept)."""
    goals = GoalDynamics(goal_shifts=True, end_goal_changes=True, max_goal_shifts=3)
    for n, b in [(10, 8), (3, 1), (0, 2)]:
        drawn, twin = np.random.Generator(bitgen(5)), np.random.Generator(bitgen(5))
        drawn.integers(0, 9, size=pre), twin.integers(0, 9, size=pre)
        initial_state(*goal_args(b, n, 1), CrowdConfig(goals=goals), drawn)
        twin.bit_generator.random_raw(b * goal_draw_count(n, goals))
        if bitgen is np.random.PCG64:
            assert drawn.bit_generator.state == twin.bit_generator.state
        assert drawn.integers(0, 2**31, 3).tolist() == twin.integers(0, 2**31, 3).tolist()
        assert drawn.random(3).tolist() == twin.random(3).tolist()


def test_goal_batch_equals_single_episodes_drawn_in_order():
    """A batch of B episodes has the pools of B single-episode states drawn one after another
    from the same generator, which ends in the same state."""
    goals = GoalDynamics(goal_shifts=True, end_goal_changes=True, max_goal_shifts=3)
    args = goal_args(6, 7, 2)
    batch_rng, single_rng = np.random.default_rng(9), np.random.default_rng(9)
    batch = initial_state(*args, CrowdConfig(goals=goals), batch_rng)
    for k in range(6):
        one = initial_state(*[a[k : k + 1] for a in args], CrowdConfig(goals=goals), single_rng)
        for f in GOAL_FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[k : k + 1], getattr(one, f), f)
    assert batch_rng.bit_generator.state == single_rng.bit_generator.state


def test_goal_draws_stay_in_their_ranges_and_reach_every_shift_count():
    """n_shifts takes every value 1..S with frequency near 1/S; offsets lie in [−r, r), the
    thresholds in [0, d0], the new goals within √2·noise of the ring of radius R."""
    goals = GoalDynamics(goal_shifts=True, end_goal_changes=True, max_goal_shifts=4)
    args = goal_args(50, 20, 3)
    state = initial_state(*args, CrowdConfig(goals=goals), np.random.default_rng(4))
    n_shifts = state.shift_pending.sum(axis=2)
    assert np.all(state.shift_pending == (np.arange(4) < n_shifts[..., None]))
    counts = np.bincount(n_shifts.ravel(), minlength=5)
    assert counts[0] == 0 and np.all(np.abs(counts[1:] / n_shifts.size - 0.25) < 0.05), counts
    r = goals.shift_range
    assert np.all(state.shift_candidates >= -r) and np.all(state.shift_candidates < r)
    assert state.shift_candidates.min() < -0.99 * r and state.shift_candidates.max() > 0.99 * r
    d0 = np.linalg.norm(args[3] - args[2], axis=-1)
    assert np.all(state.shift_threshold >= 0) and np.all(state.shift_threshold <= d0[..., None])
    radius = np.linalg.norm(state.goal_candidates, axis=-1)
    noise = np.sqrt(2) * goals.noise_per_v_pref * args[4][:, :, None, None]
    assert np.all(np.abs(radius - goals.circle_radius) <= noise)
    angles = np.arctan2(state.goal_candidates[..., 1], state.goal_candidates[..., 0])
    assert np.histogram(angles, bins=8, range=(-np.pi, np.pi))[0].min() > 0


@pytest.mark.parametrize("replace", [False, True])
def test_copies_equal_initial_state_of_the_tiled_episode(replace):
    """``copies`` (no re-checks) makes the state ``initial_state`` makes of episode 0's arrays
    tiled, field by field, with the generator left in the same state; replaced goals and
    speeds are checked."""
    from dataclasses import fields

    from icp_pipeline.sim.crowd import copies

    config = CrowdConfig(goals=GoalDynamics(goal_shifts=True, end_goal_changes=True))
    scenarios = [circle_crossing(6, case_rng(2, k)) for k in range(2)]
    state = from_scenarios(scenarios, config, np.random.default_rng(0))
    for _ in range(9):  # moving, with used goal events
        state = step(state, [[0.4, 0.2], [0.1, -0.3]], config)
    goals = np.random.default_rng(1).normal(size=(6, 2)) if replace else state.human_goal[0]
    v_pref = np.full(6, 0.7) if replace else state.v_pref[0]

    def tile(a):
        return np.repeat(a[None], 5, axis=0)

    fast, slow = np.random.default_rng(4), np.random.default_rng(4)
    got = copies(
        state, 5, config, fast, **(dict(human_goal=goals, v_pref=v_pref) if replace else {})
    )
    want = initial_state(
        tile(state.robot_pos[0]), tile(state.robot_goal[0]), tile(state.human_pos[0]),
        tile(goals), tile(v_pref), config, slow, robot_vel=tile(state.robot_vel[0]),
        human_vel=tile(state.human_vel[0]), human_id=tile(state.human_id[0]), step=state.step,
    )  # fmt: skip
    for f in fields(want):
        x, y = getattr(got, f.name), getattr(want, f.name)
        if isinstance(y, np.ndarray):
            assert x.dtype == y.dtype and not np.shares_memory(x, getattr(state, f.name))
        np.testing.assert_array_equal(x, y, err_msg=f.name)
    assert fast.bit_generator.state == slow.bit_generator.state
    with pytest.raises(ValueError, match="v_pref"):
        copies(state, 5, config, fast, v_pref=np.full(6, -1.0))
    with pytest.raises(ValueError, match="human_goal"):
        copies(state, 5, config, fast, human_goal=np.zeros((5, 2)))
    with pytest.raises(ValueError, match="cs"):
        copies(state, 0, config, fast)
