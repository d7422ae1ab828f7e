"""Interaction-aware conformal prediction (SPEC §4): plan, simulate the crowd reacting to the
plan, calibrate, re-plan — NI times per planning frame."""

from __future__ import annotations

import numpy as np

from icp_pipeline.methods.base import Decision, Observation
from icp_pipeline.methods.calibration import (
    HUMAN_GOAL_MODES,
    CalibrationResult,
    CalibrationSimulator,
    calibrate,
    check_conformal_args,
    check_windows_mode,
    inferred_goals,
)
from icp_pipeline.methods.mpc import MpcMethod, record_calibration
from icp_pipeline.plan.plan import Planner
from icp_pipeline.predict.base import Predictor


class Icp(MpcMethod):
    """ni: iterations (0 = nominal MPC); cs: calibration episodes per iteration; alpha per τ;
    undersized: "max" | "inf" when the conformal rank exceeds n; human_goals: "true" (the
    calibration simulator knows the humans' goals and v_pref) | "inferred" (from their motion);
    calibration: the internal simulator; robot_visible: whether its humans see the robot
    (True: ICP, interaction-aware; False: the ablation "blind ICP", ICP's online loop with a
    robot-blind simulator as OffCP's); robot_in_predictor: whether the calibration windows show
    the simulated robot to the predictor as agent 0 (True, the authors' code) or hide it — the
    same choice as OffCP's, which matters for the blind variant (SPEC §5); windows: which
    windows calibrate (``calibration.WINDOW_MODES``: "simulated" | "anchored" | "both" |
    "matched", see ``calibrate``)."""

    name = "icp"

    def __init__(
        self,
        predictor: Predictor,
        planner: Planner,
        *,
        es: str = "pse",
        dt: float = 0.25,
        fallback: str = "evade",
        calibration: CalibrationSimulator | None = None,
        ni: int = 3,
        cs: int = 8,
        alpha: float = 0.05,
        undersized: str = "max",
        human_goals: str = "true",
        v_pref_range: tuple[float, float] = (0.5, 1.5),
        robot_visible: bool = True,
        robot_in_predictor: bool = True,
        windows: str = "simulated",
    ) -> None:
        super().__init__(predictor, planner, es=es, dt=dt, fallback=fallback)
        check_conformal_args(alpha, undersized, cs)
        if int(ni) != ni or ni < 0:
            raise ValueError(f"ni: must be an integer >= 0, got {ni}")
        if human_goals not in HUMAN_GOAL_MODES:
            raise ValueError(f"human_goals: {human_goals!r} is not one of {HUMAN_GOAL_MODES}")
        self.ni, self.cs, self.alpha = int(ni), int(cs), float(alpha)
        self.undersized, self.human_goals, self.v_pref_range = undersized, human_goals, v_pref_range
        self.calibration = calibration or CalibrationSimulator(time_step=dt)
        self.robot_visible, self.robot_in_predictor = bool(robot_visible), bool(robot_in_predictor)
        self.windows = check_windows_mode(windows)

    def plan(self, observation: Observation, decision: Decision) -> None:
        predictions = self.predict(observation, decision)
        # Decision.radii stays None until a calibration computes radii (CR counts only those).
        plan = self.solve(observation, decision, predictions, np.zeros(predictions.shape[1]))
        if plan is None:
            return
        goals = v_pref = None
        if self.human_goals == "inferred":
            goals, v_pref = inferred_goals(
                observation.humans,
                observation.human_id,
                plan.horizon * self.dt,
                self.dt,
                self.v_pref_range,
            )
        history = self.real_input(observation) if self.windows != "simulated" else None
        for _ in range(self.ni):
            result = calibrate(
                observation.state,
                plan.positions,
                self.predictor,
                self.calibration,
                robot_visible=self.robot_visible,
                cs=self.cs,
                rng=self.context.rng,
                alpha=self.alpha,
                undersized=self.undersized,
                goals=goals,
                v_pref=v_pref,
                robot_in_predictor=self.robot_in_predictor,
                windows_mode=self.windows,
                real_history=history,
            )
            record_calibration(decision, result)
            if result.radii is None:
                break  # no calibration window: keep the current plan and radii
            radii = self.calibrated_radii(result, decision)
            plan = self.solve(observation, decision, predictions, radii, previous=plan)
            if plan is None:
                return
        self.commit(plan)

    def calibrated_radii(self, result: CalibrationResult, decision: Decision) -> np.ndarray:
        """The radii (T_pred,) to plan with after a calibration (ICP: the calibration's own).
        A subclass may correct them (adaptive ICP); it then sets ``decision.radii`` too."""
        return result.radii
