"""The shared frame of the MPC methods: when to replan, predicting, solving, the fallback.

A subclass says what radii to plan with (``plan``) and, if it must, what to learn from every
frame (``observe``, e.g. ACP's update). N humans, T_pred prediction steps, H plan steps, C
constrained plan steps.

When a planning step ends without a feasible plan (its last solve infeasible), ``fallback``
says what the robot does: ``"cache"`` (the paper's rule, SPEC §3) follows the plan of an
earlier planning step, whose next steps were never checked against the current predictions;
``"evade"`` executes the planner's ``evade`` motion, the largest clearance from the *current*
predictions and radii over the C constrained steps, within the velocity limit. Either way the
step records which fallback acted and the clearance of the motion in force from the current
predictions and radii (``Decision.clearance``).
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
FALLBACKS = ("cache", "evade")


class MpcMethod:
    """Base of nominal MPC, ICP, OffCP and ACP. ``es``: "sse" or "pse"; ``dt`` the time step (s)
    between frames; ``fallback``: one of FALLBACKS (module docstring)."""

    name = "mpc"

    def __init__(
        self,
        predictor: Predictor,
        planner: Planner,
        *,
        es: str = "pse",
        dt: float = 0.25,
        fallback: str = "evade",
    ) -> None:
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback: {fallback!r} is not one of {FALLBACKS}")
        self.predictor = predictor
        self.planner = planner
        self.es = check_execution_scheme(es)
        self.dt = dt
        self.fallback = fallback
        self.context: EpisodeContext | None = None
        self.cache = PlanCache(dt)
        self._real_input: tuple[Observation, tuple[np.ndarray, np.ndarray]] | None = None
        # this planning step's last solve: (predictions, radii, feasible); a plan committed
        self._attempt: tuple[np.ndarray, np.ndarray, bool] | None = None
        self._committed = False

    def reset(self, context: EpisodeContext) -> None:
        self.context = context
        self.cache = PlanCache(self.dt)
        self._real_input = None

    def act(self, observation: Observation) -> Decision:
        if self.context is None:
            raise RuntimeError(f"{self.name}: reset() must be called before act()")
        decision = Decision(velocity=np.zeros(2))
        self.observe(observation, decision)
        here = observation.state.robot_pos[0]
        if replans_at(observation.t, self.es):
            decision.planned = True
            self._attempt, self._committed = None, False
            self.plan(observation, decision)
            if self._attempt is not None and not self._attempt[2] and not self._committed:
                self.fall_back(here, decision)
        decision.velocity, decision.plan = self.cache.next_velocity(here)
        decision.cache_exhausted = decision.plan is None
        if decision.planned and self._attempt is not None:
            predictions, radii, _ = self._attempt
            motion = decision.plan if decision.plan is not None else here[None]
            decision.clearance = self.planner.clearance(motion, predictions, radii)
        return decision

    def fall_back(self, here: np.ndarray, decision: Decision) -> None:
        """No feasible plan at this planning step: keep the cache in force, or replace it by
        the evasion from the last solve's predictions and radii."""
        decision.fallback = self.fallback
        if self.fallback == "cache":
            decision.cache_use = True
            return
        predictions, radii, _ = self._attempt
        tic = time.perf_counter()
        continuation = self.cache.positions
        if continuation is not None and continuation.shape[0] >= 1:
            continuation = np.vstack([here, continuation[1:]])
        else:
            continuation = None
        self.cache.store(self.planner.evade(here, predictions, radii, continuation))
        add_time(decision, "mpc", tic)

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
        caller then returns, and unless a later solve of this planning step commits a plan the
        fallback acts (``act``). A plan enters the cache only through ``commit``."""
        tic = time.perf_counter()
        plan = self.planner.solve(
            observation.state.robot_pos[0], self.context.robot_goal, predictions, radii, previous
        )
        add_time(decision, "mpc", tic)
        decision.mpc_solves += 1
        decision.iterations += plan.iterations
        decision.mpc_status = plan.status
        feasible = plan.status in FEASIBLE
        self._attempt = (predictions, np.asarray(radii, dtype=np.float64), feasible)
        if not feasible:
            decision.infeasible_solves += 1
            return None
        return plan

    def commit(self, plan: Plan | None) -> None:
        """Make a feasible plan the one in force."""
        if plan is not None:
            self.cache.store(plan.positions)
            self._committed = True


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
