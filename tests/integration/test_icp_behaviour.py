"""Behavioural tests of ICP's defining properties and of its baselines' calibration (issues 11, 12).

They check what the methods do, not how: ICP's radii react to the robot's plan, its iterations
run NI rounds of simulate-calibrate-solve, its re-solves are pulled toward the previous plan, and
OffCP calibrates on a crowd that ignores the robot. Each test was checked to fail when the
property is removed from the code (see the issue notes).
"""

import numpy as np
import pytest

from icp_pipeline.eval.runner import run_episode
from icp_pipeline.methods import EpisodeContext, Icp, Observation, OffCp
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios

CROWD = CrowdConfig()
CASES = range(5)


@pytest.fixture(scope="module")
def planner():
    return ScpOsqpPlanner(MpcConfig())


def first_radii(method, k, humans=10):
    """Radii (T_pred,) the method computes at frame 0 of crossing k (the robot's straight path to
    its goal cuts through the crowd), with method randomness seeded by k."""
    scenario = circle_crossing(humans, case_rng(21, k))
    state = from_scenarios([scenario], CROWD)
    method.reset(EpisodeContext(scenario.robot_goal.copy(), humans, np.random.default_rng(k)))
    observation = Observation(
        state, state.robot_pos.copy(), state.human_pos.copy(), state.human_id.copy()
    )
    radii = method.act(observation).radii
    assert radii is not None
    return radii


def test_icp_radii_grow_when_the_simulated_crowd_reacts_to_the_plan(planner):
    """With a robot-agnostic predictor (constant velocity), humans who dodge the robot are
    predicted worse than humans who ignore it: ICP's radii exceed those of the same ICP whose
    simulated humans do not see the robot (same goal noise, same nominal plan)."""
    for k in CASES:
        aware = first_radii(Icp(ConstantVelocity(), planner, ni=1, cs=8), k)
        blind = first_radii(Icp(ConstantVelocity(), planner, ni=1, cs=8, robot_visible=False), k)
        assert np.all(aware > blind), (k, aware, blind)
        assert aware[-1] > 1.1 * blind[-1], (k, aware, blind)


def test_offcp_calibrates_on_a_crowd_that_ignores_the_robot(planner):
    """OffCP at t = 0 calibrates along the nominal plan as ICP's first iteration does, but its
    humans ignore the robot: with constant velocity its radii are smaller than ICP's (NI = 1)."""
    for k in CASES:
        offcp = first_radii(OffCp(ConstantVelocity(), planner, cs=8), k)
        icp = first_radii(Icp(ConstantVelocity(), planner, ni=1, cs=8), k)
        assert np.all(offcp < icp), (k, offcp, icp)


class CountingPredictor(ConstantVelocity):
    """Constant velocity that counts calls with more than one window (calibration batches)."""

    def __init__(self):
        super().__init__()
        self.batches = 0

    def predict(self, history, valid):
        self.batches += history.shape[0] > 1
        return super().predict(history, valid)


def planning_counts(planner, ni, humans=8, case=3):
    """(MPC solves per planning frame, calibration batches of the episode) of ICP with ``ni``."""
    predictor = CountingPredictor()
    method = Icp(predictor, planner, es="pse", ni=ni, cs=2)
    scenario = circle_crossing(humans, case_rng(31, case))
    result = run_episode(scenario, method, CROWD, method_rng=np.random.default_rng(case))
    solves = [d.mpc_solves for d in result.decisions if d.planned]
    return solves, predictor.batches


def test_icp_iterations_differ_in_solves_and_calibrations(planner):
    """NI iterations = NI rounds of simulate, calibrate, re-solve per planning frame (SPEC §4:
    NI = 1 means two solves and one simulation round); a calibration without any window ends
    the round early, which happens only near the goal."""
    solves1, batches1 = planning_counts(planner, 1)
    solves3, batches3 = planning_counts(planner, 3)
    assert len(solves1) > 5 and len(solves3) > 5
    assert solves1.count(2) >= 0.8 * len(solves1)
    assert solves3.count(4) >= 0.6 * len(solves3)
    assert batches1 <= len(solves1)
    assert batches3 >= 2 * batches1


class RecordingPlanner:
    """The real planner, with every solve's arguments and plan recorded."""

    def __init__(self, planner):
        self.planner, self.calls = planner, []

    def solve(self, start, goal, predictions, radii, previous=None):
        plan = self.planner.solve(start, goal, predictions, radii, previous)
        self.calls.append((start.copy(), goal.copy(), predictions.copy(), radii.copy(), plan))
        return plan

    def __getattr__(self, name):  # evade, clearance: the real planner's
        return getattr(self.planner, name)


def test_icp_resolve_is_pulled_toward_the_previous_plan():
    """Within a planning frame each re-solve (new radii) is regularised to the plan before it:
    it ends closer to that plan than the same problem solved from scratch (SPEC §3, w_reg)."""
    recording = RecordingPlanner(ScpOsqpPlanner(MpcConfig()))
    method = Icp(ConstantVelocity(), recording, es="pse", ni=3, cs=4)
    scenario = circle_crossing(10, case_rng(41, 0))
    state = from_scenarios([scenario], CROWD)
    method.reset(EpisodeContext(scenario.robot_goal.copy(), 10, np.random.default_rng(0)))
    method.act(Observation(state, state.robot_pos.copy(), state.human_pos.copy(),
                           state.human_id.copy()))  # fmt: skip
    calls = recording.calls
    assert len(calls) == 4  # nominal + 3 re-solves
    fresh = ScpOsqpPlanner(MpcConfig())
    pulled, free = 0.0, 0.0
    for before, call in zip(calls[:-1], calls[1:], strict=True):
        start, goal, predictions, radii, plan = call
        scratch = fresh.solve(start, goal, predictions, radii, None)
        assert plan.status == "solved" and scratch.status == "solved"
        previous = before[4].positions
        pulled += np.sum((plan.positions - previous) ** 2)
        free += np.sum((scratch.positions - previous) ** 2)
    assert pulled < 0.8 * free, (pulled, free)
