"""The per-frame path of an episode (termination, step, the ORCA robot) against the numpy code
it replaced: the compiled versions must agree bit for bit."""

import numpy as np
import pytest

from icp_pipeline.sim import (
    CrowdConfig,
    GoalDynamics,
    OrcaHumans,
    case_rng,
    circle_crossing,
    from_scenarios,
    initial_state,
    orca_robot_velocity,
    orca_velocities,
    step,
    termination,
)
from icp_pipeline.sim.crowd import _as_state, _kernel_state


def reference_termination(state, config):
    """Timeout, then collision, then reach goal, with numpy (the code before the kernel)."""
    bsz = state.batch_size
    timeout = np.full(bsz, state.step >= config.max_steps)
    if state.n_humans:
        dist = np.linalg.norm(state.human_pos - state.robot_pos[:, None, :], axis=-1).min(axis=1)
    else:
        dist = np.full(bsz, np.inf)
    collision = ~timeout & (dist < config.bodies.collision_distance)
    to_goal = np.linalg.norm(state.robot_pos - state.robot_goal, axis=1)
    reached = ~timeout & ~collision & (to_goal < config.limits.goal_tolerance)
    return timeout, collision, reached


def reference_robot_velocity(state, config, max_speed):
    """The robot's velocity as the last agent of the full ORCA scene (the code before the
    kernel): every agent's velocity computed, the humans' discarded."""
    orca = config.human_model
    pos = np.concatenate([state.human_pos, state.robot_pos[:, None]], axis=1)
    vel = np.concatenate([state.human_vel, state.robot_vel[:, None]], axis=1)
    to_goal = state.robot_goal - state.robot_pos
    pref = np.zeros_like(pos)
    pref[:, -1] = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1.0)
    speeds = np.concatenate([state.v_pref, np.full((state.batch_size, 1), max_speed)], axis=1)
    new = orca_velocities(
        pos,
        vel,
        pref,
        np.full(pos.shape[:2], config.orca_radius),
        speeds,
        time_step=config.time_step,
        neighbor_dist=orca.neighbor_dist,
        max_neighbors=pos.shape[1] - 1 if orca.max_neighbors is None else orca.max_neighbors,
        time_horizon=orca.time_horizon,
    )
    return new[:, -1]


def random_state(rng, bsz, n, config, spread=2.0, step_index=0):
    """B episodes of N humans packed around their robots (many near-collisions), moving."""
    robot = rng.uniform(-1.0, 1.0, (bsz, 2))
    return initial_state(
        robot,
        robot + rng.uniform(-1.0, 1.0, (bsz, 2)),
        robot[:, None] + rng.uniform(-spread, spread, (bsz, n, 2)),
        rng.uniform(-6.0, 6.0, (bsz, n, 2)),
        rng.uniform(0.5, 1.5, (bsz, n)),
        config,
        robot_vel=rng.uniform(-1.0, 1.0, (bsz, 2)),
        human_vel=rng.uniform(-1.0, 1.0, (bsz, n, 2)),
        step=step_index,
    )


@pytest.mark.parametrize("n", [0, 1, 3, 10])
def test_termination_equals_the_numpy_reference(n):
    cfg = CrowdConfig()
    rng = np.random.default_rng(n)
    for step_index in (0, cfg.max_steps - 1, cfg.max_steps, cfg.max_steps + 3):
        state = random_state(rng, 256, n, cfg, spread=1.5, step_index=step_index)
        flags = termination(state, cfg)
        want = reference_termination(state, cfg)
        for got, expected in zip(
            (flags.timeout, flags.collision, flags.reached), want, strict=True
        ):
            np.testing.assert_array_equal(got, expected)
        assert flags.done.dtype == np.bool_ and flags.done.shape == (256,)
    # the states exercise every outcome
    _, collision, reached = reference_termination(random_state(rng, 256, 3, cfg, spread=1.5), cfg)
    assert 0 < collision.sum() < 256 and reached.any()


def test_termination_is_strict_at_the_thresholds():
    """A human exactly at the collision distance and a robot exactly at the goal tolerance
    count as neither (both tests are strict)."""
    cfg = CrowdConfig()
    state = initial_state([[0.0, 0.0]], [[0.4, 0.0]], [[[0.0, 0.8]]], [[[0.0, 5.0]]], [[1.0]], cfg)
    flags = termination(state, cfg)
    assert not flags.collision[0] and not flags.reached[0] and not flags.done[0]
    near = initial_state(
        [[0.0, 0.0]], [[0.3999, 0.0]], [[[0.0, 0.7999]]], [[[0.0, 5.0]]], [[1.0]], cfg
    )
    flags = termination(near, cfg)
    assert flags.collision[0] and not flags.reached[0]


@pytest.mark.parametrize("max_neighbors", [None, 0, 1, 3])
@pytest.mark.parametrize("n", [0, 1, 6, 15])
def test_orca_robot_velocity_equals_the_full_scene(n, max_neighbors):
    cfg = CrowdConfig(human_model=OrcaHumans(max_neighbors=max_neighbors, neighbor_dist=4.0))
    rng = np.random.default_rng(100 + n)
    state = random_state(rng, 64, n, cfg)
    for max_speed in (0.0, 0.7, 1.0):
        got = orca_robot_velocity(state, cfg, max_speed)
        np.testing.assert_array_equal(got, reference_robot_velocity(state, cfg, max_speed))


def test_orca_robot_velocity_with_equidistant_humans():
    """Humans at equal distances from the robot (ties in ORCA's neighbour order)."""
    cfg = CrowdConfig(human_model=OrcaHumans(max_neighbors=2))
    ring = 1.5 * np.stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)], 1)
    state = initial_state([[0.0, 0.0]], [[5.0, 0.5]], [ring], [-ring], [np.ones(6)], cfg,
                          robot_vel=[[0.8, 0.1]], human_vel=[-0.3 * ring])  # fmt: skip
    got = orca_robot_velocity(state, cfg)
    np.testing.assert_array_equal(got, reference_robot_velocity(state, cfg, 1.0))


def test_orca_robot_velocity_refuses_a_bad_speed_or_model():
    cfg = CrowdConfig()
    state = from_scenarios([circle_crossing(3, case_rng(0, 0))], cfg)
    with pytest.raises(ValueError, match="max_speed"):
        orca_robot_velocity(state, cfg, -1.0)
    with pytest.raises(ValueError, match="human_model"):
        orca_robot_velocity(state, CrowdConfig(human_model=_Still()), 1.0)


class _Still:
    def velocities(self, state, config):
        return np.zeros_like(state.human_vel)


def test_kernel_state_round_trip_keeps_every_field():
    cfg = CrowdConfig(goals=GoalDynamics(goal_shifts=True, end_goal_changes=True))
    state = from_scenarios([circle_crossing(4, case_rng(0, 1))], cfg, np.random.default_rng(0))
    arrays = _kernel_state(state)
    again = _as_state(arrays, state.step)
    for name in state.__dataclass_fields__:
        got, want = getattr(again, name), getattr(state, name)
        np.testing.assert_array_equal(got, want)
        if name != "step":
            assert got is not want and not np.shares_memory(got, want)


def test_step_follows_the_config_of_each_call():
    """The step's settings are those of the config of each call, not of the previous one."""
    seen, unseen = CrowdConfig(), CrowdConfig(robot_visible=False)
    start = random_state(np.random.default_rng(1), 4, 6, seen)  # robots among the humans
    cmd = np.full((4, 2), 0.5)
    a, b, c = step(start, cmd, seen), step(start, cmd, unseen), step(start, cmd, seen)
    assert not np.array_equal(a.human_vel, b.human_vel)
    np.testing.assert_array_equal(a.human_vel, c.human_vel)
    np.testing.assert_array_equal(
        b.human_vel, step(start, cmd, CrowdConfig(robot_visible=False)).human_vel
    )
