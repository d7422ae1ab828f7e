"""A short real ICP episode recorded by the given recorders (shared by the recording tests)."""

import numpy as np

from icp_pipeline.eval.runner import result_metrics, run_episode
from icp_pipeline.methods import Icp
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing

DT = 0.25
T_PRED = 5
CROWD = CrowdConfig()


class Tee:
    """Hands every event to each recorder."""

    def __init__(self, *recorders):
        self.recorders = recorders

    def on_step(self, t, state, decision):
        for recorder in self.recorders:
            recorder.on_step(t, state, decision)

    def on_end(self, result, metrics):
        for recorder in self.recorders:
            recorder.on_end(result, metrics)


def planner():
    return ScpOsqpPlanner(MpcConfig())


def record(planner, recorder, humans=5):
    """Run ICP (constant velocity, NI=1, CS=2, PSE, method seed 2) on case 0 of ``humans``
    humans into ``recorder``; returns the EpisodeResult and its metrics."""
    method = Icp(ConstantVelocity(), planner, es="pse", dt=DT, ni=1, cs=2)
    result = run_episode(
        circle_crossing(humans, case_rng(0, 0)),
        method,
        CROWD,
        method_rng=np.random.default_rng(2),  # an episode that reaches the goal (no NaN metric)
        recorder=recorder,
    )
    metrics = result_metrics(result, T_PRED)
    recorder.on_end(result, metrics)
    return result, metrics
