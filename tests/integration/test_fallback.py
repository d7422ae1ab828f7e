"""The fallback of the MPC methods when no plan is feasible (issue 26): the paper's cache follows
a stale plan; the evasion is checked against the current predictions and radii."""

import numpy as np
import pytest

from icp_pipeline.eval.runner import EpisodeResult, fallback_collision, result_metrics, run_episode
from icp_pipeline.methods import Decision, NominalMpc
from icp_pipeline.plan import MpcConfig, Plan, ScpOsqpPlanner
from icp_pipeline.plan.problem import make_problem, velocity_faces, worst_gaps
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.sim import CrowdConfig
from icp_pipeline.sim.config import EpisodeLimits
from icp_pipeline.sim.scenario import Scenario

DT = 0.25
# 16 frames; the human does not step aside (a robot-blind crowd), so only the robot can avoid it
SHORT = CrowdConfig(robot_visible=False, limits=EpisodeLimits(time_limit=4.0))


class StaleAfterFirst(ScpOsqpPlanner):
    """The real planner's evasion and clearance; its first solve heads straight for the goal at
    1 m/s whatever stands there, every later solve is infeasible (a crowd too dense to plan)."""

    def __init__(self):
        super().__init__(MpcConfig())
        self.solves = 0

    def solve(self, start, goal, predictions, radii, previous=None):
        self.solves += 1
        horizon = self.config.horizon
        if self.solves > 1:
            return Plan("infeasible", np.repeat(start[None], horizon + 1, 0),
                        np.zeros((horizon, 2)), np.inf, 1, 0.0)  # fmt: skip
        positions = start + np.arange(horizon + 1)[:, None] * np.array([DT, 0.0])
        return Plan("solved", positions, np.diff(positions, axis=0) / DT, 0.0, 1, 0.0)


def standing_human_on_the_path() -> Scenario:
    """The robot at the origin heads for (10, 0); a human stands (start = goal) at (1.5, 0),
    on the first plan's path, reached by it at frame 6."""
    return Scenario(
        robot_start=np.zeros(2),
        robot_goal=np.array([10.0, 0.0]),
        human_starts=np.array([[1.5, 0.0]]),
        human_goals=np.array([[1.5, 0.0]]),
        v_pref=np.array([1.0]),
    )


def run_with(fallback: str) -> EpisodeResult:
    method = NominalMpc(ConstantVelocity(), StaleAfterFirst(), es="sse", dt=DT, fallback=fallback)
    return run_episode(standing_human_on_the_path(), method, SHORT,
                       method_rng=np.random.default_rng(0))  # fmt: skip


def test_the_cache_follows_the_stale_plan_into_the_predicted_human():
    """The scene is a real test of the fallback: the cache walks into the human, and the
    recorded clearance says so before the collision."""
    result = run_with("cache")
    assert result.outcome == "collision"
    fallbacks = [d for d in result.decisions if d.fallback]
    assert fallbacks and all(d.fallback == "cache" and d.cache_use for d in fallbacks)
    assert min(d.clearance.min() for d in fallbacks) < 0.0
    row = result_metrics(result, t_pred=5)
    assert row["fallback_uses"] == len(fallbacks) and row["fallback_collision"]


def test_the_evasion_keeps_clear_of_the_current_predictions():
    """Every frame after the first has no feasible plan; the evasion then moves the robot so
    that it clears every predicted disc at τ = 1..5, and it never collides."""
    result = run_with("evade")
    assert result.outcome != "collision"
    later = result.decisions[1:]
    assert all(d.fallback == "evade" and not d.cache_use for d in later)
    assert all(d.clearance.min() >= 0.0 for d in later), [d.clearance.min() for d in later]
    distance = SHORT.bodies.collision_distance
    assert np.min(np.linalg.norm(result.robot - result.humans[:, 0], axis=1)) > distance
    row = result_metrics(result, t_pred=5)
    assert row["fallback_uses"] == len(later) and not row["fallback_collision"]


def random_scene(rng: np.random.Generator, n_humans: int):
    """Humans (N, 5, 2) moving at up to 1.5 m/s around the robot at the origin, radii (5,)."""
    starts = rng.uniform(-1.5, 1.5, size=(n_humans, 1, 2))
    velocities = rng.uniform(-1.5, 1.5, size=(n_humans, 1, 2))
    predictions = starts + DT * np.arange(1, 6)[None, :, None] * velocities
    return predictions, np.sort(rng.uniform(0.0, 0.6, size=5))


@pytest.mark.parametrize("seed", range(20))
def test_evasion_is_at_least_as_clear_as_the_best_random_motion(seed):
    """Against 4000 random motions within the velocity limit (every step uniform in the box),
    the evasion's clearance is at least the best one's (up to the cap, the collision distance,
    where it stops), and it keeps the limit."""
    rng = np.random.default_rng(seed)
    planner = ScpOsqpPlanner(MpcConfig())
    config = planner.config
    predictions, radii = random_scene(rng, n_humans=6)
    start = np.zeros(2)
    motion = planner.evade(start, predictions, radii)
    assert motion.shape == (6, 2) and np.array_equal(motion[0], start)
    faces, bound = velocity_faces(config)
    assert np.max(np.abs(np.diff(motion, axis=0) @ faces.T)) <= bound * DT * (1 + 1e-9)
    problem = make_problem(config, start, start, predictions, radii, None)
    steps = rng.uniform(-1.0, 1.0, size=(4000, 5, 2)) * config.limits.v_max * DT
    random_motions = np.concatenate([np.zeros((4000, 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    best_random = float(np.max(worst_gaps(random_motions, problem)))
    reached = float(planner.clearance(motion, predictions, radii).min())
    assert reached >= min(best_random, config.collision.distance) - 1e-6, (reached, best_random)


def test_clearance_is_the_distance_beyond_bodies_and_radii():
    """One human at (1, 0) standing; the motion steps 0.25 m along +y and then stands still."""
    planner = ScpOsqpPlanner(MpcConfig())
    predictions = np.tile([1.0, 0.0], (1, 5, 1))
    motion = np.array([[0.0, 0.0], [0.0, 0.25], [0.0, 0.5]])
    radii = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    expected = np.hypot(1.0, [0.25, 0.5, 0.5, 0.5, 0.5]) - 0.8 - radii
    np.testing.assert_allclose(planner.clearance(motion, predictions, radii), expected)


def episode(outcome: str, fallback_frames: list[int], frames: int) -> EpisodeResult:
    """An episode of ``frames`` decisions whose fallback acted at ``fallback_frames``."""
    acted = ["cache" if t in fallback_frames else "" for t in range(frames)]
    decisions = [Decision(velocity=np.zeros(2), planned=True, fallback=f) for f in acted]
    zeros = np.zeros((frames + 1, 0, 2))
    return EpisodeResult(outcome, np.zeros((frames + 1, 2)), zeros, np.zeros((frames + 1, 0), int),
                         decisions, np.ones(2), CrowdConfig(), 0.0, 0)  # fmt: skip


@pytest.mark.parametrize(
    "outcome, fallback_frames, frames, expected",
    [("collision", [15], 20, True),  # the collision frame 20 is 5 frames after the fallback
     ("collision", [14], 20, False),  # 6 frames after: the fallback's motion had ended
     ("collision", [19], 20, True),
     ("collision", [], 20, False),
     ("timeout", [19], 20, False),
     ("reach_goal", [19], 20, False)],
)  # fmt: skip
def test_a_collision_follows_a_fallback_within_five_frames_only(
    outcome, fallback_frames, frames, expected
):
    assert fallback_collision(episode(outcome, fallback_frames, frames)) is expected
