"""The shared frame of the MPC methods: when to replan, predicting, solving, the cache fallback.

A subclass says what radii to plan with (``plan``) and, if it must, what to learn from every
frame (``observe``, e.g. ACP's update). N humans, T_pred prediction steps, H plan steps.
"""

from __future__ import annotations

import time

import numpy as np

from icp_pipeline.methods.base import (
    Decision,
    EpisodeContext,
    Observation,
    PlanCache,
    check_execution_scheme,
    replans_at,
)
from icp_pipeline.methods.calibration import CalibrationResult
from icp_pipeline.plan.plan import Plan, Planner
from icp_pipeline.predict.base import T_OBS, Predictor
from icp_pipeline.predict.history import history_from_frames

FEASIBLE = ("solved", "max_iter")


class MpcMethod:
    """Base of nominal MPC, ICP, OffCP and ACP. ``es``: "sse" or "pse"; ``dt`` the time step (s)
    between frames."""

    name = "mpc"

    def __init__(
        self, predictor: Predictor, planner: Planner, *, es: str = "pse", dt: float = 0.25
    ) -> None:
        self.predictor = predictor
        self.planner = planner
        self.es = check_execution_scheme(es)
        self.dt = dt
        self.context: EpisodeContext | None = None
        self.cache = PlanCache(dt)
        self._real_input: tuple[Observation, tuple[np.ndarray, np.ndarray]] | None = None

    def reset(self, context: EpisodeContext) -> None:
        self.context = context
        self.cache = PlanCache(self.dt)
        self._real_input = None

    def act(self, observation: Observation) -> Decision:
        if self.context is None:
            raise RuntimeError(f"{self.name}: reset() must be called before act()")
        decision = Decision(velocity=np.zeros(2))
        self.observe(observation, decision)
        if replans_at(observation.t, self.es):
            decision.planned = True
            self.plan(observation, decision)
        decision.velocity, decision.plan = self.cache.next_velocity(observation.state.robot_pos[0])
        decision.cache_exhausted = decision.plan is None
        return decision

    # -- hooks -------------------------------------------------------------------------------
    def observe(self, observation: Observation, decision: Decision) -> None:
        """Called every frame before planning; nothing by default."""

    def plan(self, observation: Observation, decision: Decision) -> None:
        """Plan at a replanning frame: predict, choose radii, ``solve``."""
        raise NotImplementedError

    # -- shared steps ------------------------------------------------------------------------
    def predict(self, observation: Observation, decision: Decision) -> np.ndarray:
        """Predictions (N, T_pred, 2) from the real history, timed under "predict"."""
        tic = time.perf_counter()
        history, valid = self.real_input(observation)
        predictions = self.predictor.predict(history[None], valid[None])[0]
        add_time(decision, "predict", tic)
        decision.predictions = predictions
        return predictions

    def real_input(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """``real_history(observation)``, built once per observation: the prediction and the
        calibration windows anchored to the real history share it (read-only)."""
        if self._real_input is None or self._real_input[0] is not observation:
            self._real_input = (observation, real_history(observation))
        return self._real_input[1]

    def solve(
        self,
        observation: Observation,
        decision: Decision,
        predictions: np.ndarray,
        radii: np.ndarray,
        previous: Plan | None = None,
    ) -> Plan | None:
        """One MPC solve, counted and timed. Returns the plan, or None when it is infeasible: the
        caller then returns and the cache of the last completed frame stays in force (SPEC §3).
        A plan enters the cache only through ``commit``."""
        tic = time.perf_counter()
        plan = self.planner.solve(
            observation.state.robot_pos[0], self.context.robot_goal, predictions, radii, previous
        )
        add_time(decision, "mpc", tic)
        decision.mpc_solves += 1
        decision.iterations += plan.iterations
        decision.mpc_status = plan.status
        if plan.status not in FEASIBLE:
            decision.infeasible_solves += 1
            decision.cache_use = True
            return None
        return plan

    def commit(self, plan: Plan | None) -> None:
        """Make a feasible plan the one in force."""
        if plan is not None:
            self.cache.store(plan.positions)


def real_history(observation: Observation) -> tuple[np.ndarray, np.ndarray]:
    """The real predictor input at frame t: history (1+N, T_obs, 2) of frames t-T_obs+1..t
    (agent 0 the robot, padded at the front) and its validity mask (1+N, T_obs)."""
    recent = slice(-T_OBS, None)  # only the last T_obs frames matter
    frames = np.concatenate([observation.robot[recent, None], observation.humans[recent]], 1)
    return history_from_frames(frames, observation.human_id[recent])


def record_calibration(decision: Decision, result: CalibrationResult) -> None:
    """Fold one calibration's timings and counters into the decision; take its radii if any."""
    for stage, seconds in result.timings.items():
        decision.timings[stage] = decision.timings.get(stage, 0.0) + seconds
    decision.skipped_goal_events += result.skipped_goal_events
    if result.radii is not None:
        decision.radii, decision.calibration_n = result.radii, result.n
        decision.undersized += result.undersized


def add_time(decision: Decision, stage: str, tic: float) -> None:
    """Add the seconds since ``tic`` to the decision's timing of ``stage``."""
    decision.timings[stage] = decision.timings.get(stage, 0.0) + time.perf_counter() - tic
