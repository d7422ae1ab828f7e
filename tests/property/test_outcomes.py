"""Outcomes: success, collision and timeout are counted exactly, on hand-made episodes.

An episode is drawn by hand for each outcome (``episode``); the counts go through the path of
the results: ``runner.result_metrics`` (a case's row), ``metrics.aggregate`` (SPEC §8) and the
analysis tables (``summarise``, ``table1``). The runner's own classification is checked on
hand-made scenarios in the order SPEC §1 states: timeout, then collision, then reach goal.
"""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_pipeline.analysis.tables import summarise, table1
from icp_pipeline.eval.metrics import aggregate
from icp_pipeline.eval.runner import OUTCOMES, EpisodeResult, result_metrics, run_episode
from icp_pipeline.job import identity_frame
from icp_pipeline.methods.base import Decision
from icp_pipeline.sim.config import CrowdConfig, EpisodeLimits
from icp_pipeline.sim.scenario import Scenario

from . import configs

GOAL = np.array([2.0, 0.0])
FRAMES = 8  # T_e


def episode(outcome: str) -> EpisodeResult:
    """A hand-made episode ending in ``outcome``: the robot walks along x toward GOAL (reaching
    it for reach_goal, stopping short otherwise); one human stands far away, or on the robot's
    last position for a collision. robot (T_e+1, 2), humans (T_e+1, 1, 2)."""
    end = GOAL[0] if outcome == "reach_goal" else 1.0
    robot = np.stack([np.linspace(0.0, end, FRAMES + 1), np.zeros(FRAMES + 1)], axis=1)
    human = robot[-1] + [0.3, 0.0] if outcome == "collision" else np.array([10.0, 10.0])
    humans = np.broadcast_to(human, (FRAMES + 1, 1, 2)).copy()
    velocity = np.diff(robot, axis=0) / 0.25
    return EpisodeResult(
        outcome=outcome,
        robot=robot,
        humans=humans,
        human_id=np.zeros((FRAMES + 1, 1), dtype=np.int64),
        decisions=[Decision(velocity=v) for v in velocity],
        robot_goal=GOAL.copy(),
        crowd=CrowdConfig(),
        wall_time=0.0,
        skipped_goal_events=0,
    )


ROWS = {o: result_metrics(episode(o), 5) for o in OUTCOMES}


@pytest.mark.parametrize("outcome", OUTCOMES)
def test_a_cases_row_flags_exactly_its_own_outcome(outcome):
    row = ROWS[outcome]
    assert row["outcome"] == outcome
    assert {k: row[k] for k in ("success", "collision", "timeout")} == {
        "success": outcome == "reach_goal",
        "collision": outcome == "collision",
        "timeout": outcome == "timeout",
    }


def cases_table(outcomes: list[str]) -> pd.DataFrame:
    """The cases table of a job whose case k ended in outcomes[k] (identity columns of the
    default configuration in front, as a job writes them)."""
    spec = configs.spec(configs.composed(()))
    own = pd.DataFrame([{"case": k, **ROWS[o]} for k, o in enumerate(outcomes)])
    return pd.concat([identity_frame(spec.columns(), len(outcomes)), own], axis=1)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(OUTCOMES), min_size=1, max_size=20))
def test_sr_is_the_share_of_reach_goal_and_failures_are_counted_apart(outcomes):
    cases = cases_table(outcomes)
    reached = outcomes.count("reach_goal")
    share = reached / len(outcomes)
    assert (cases["collision"].sum(), cases["timeout"].sum(), cases["success"].sum()) == (
        outcomes.count("collision"),
        outcomes.count("timeout"),
        reached,
    )
    stats = aggregate(cases)
    assert stats.loc["sr", "mean"] == pytest.approx(share, abs=1e-12)
    assert stats.loc["nt", "count"] == reached  # NT over successful cases only
    assert summarise(cases)["sr"].item() == pytest.approx(share, abs=1e-12)
    assert table1(cases)["sr_mean"].item() == pytest.approx(share, abs=1e-12)


class Still:
    """A method that never moves the robot."""

    name = "still"

    def reset(self, context) -> None:
        pass

    def act(self, observation) -> Decision:
        return Decision(velocity=np.zeros(2))


@pytest.mark.parametrize(
    ("robot", "human", "expected"),
    [
        (GOAL, GOAL + [5.0, 5.0], "reach_goal"),
        (GOAL, GOAL + [0.3, 0.0], "collision"),  # at its goal, but hit: a collision
        (-GOAL, GOAL + [5.0, 5.0], "timeout"),
    ],
)
def test_the_runner_classifies_timeout_then_collision_then_reach_goal(robot, human, expected):
    scenario = Scenario(robot, GOAL.copy(), human[None], human[None].copy(), np.ones(1))
    crowd = CrowdConfig(limits=EpisodeLimits(time_limit=1.0))
    result = run_episode(scenario, Still(), crowd, method_rng=np.random.default_rng(0))
    assert result.outcome == expected
    frames = crowd.max_steps if expected == "timeout" else 0
    assert result.robot.shape[0] - 1 == frames
    assert result_metrics(result, 5)["success"] == (expected == "reach_goal")
