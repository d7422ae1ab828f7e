"""Offline conformal prediction (SPEC §5, Lindemann et al. 2023): radii calibrated once, at the
first frame, on simulations in which the humans do not see the robot; fixed afterwards."""

from __future__ import annotations

import numpy as np

from icp_pipeline.methods.base import Decision, EpisodeContext, Observation
from icp_pipeline.methods.calibration import (
    CalibrationSimulator,
    calibrate,
    check_conformal_args,
    check_windows_mode,
)
from icp_pipeline.methods.mpc import MpcMethod, record_calibration
from icp_pipeline.plan.plan import Planner
from icp_pipeline.predict.base import Predictor


class OffCp(MpcMethod):
    """cs: calibration episodes; alpha per τ; undersized: "max" | "inf" when the rank exceeds n;
    calibration: the internal simulator (its humans do not see the robot); robot_in_predictor:
    whether the calibration windows still show the (invisible) robot to the predictor as agent 0
    (True: the authors' code; with a predictor trained on crowds that react to robots it then
    predicts reactions that never happen and the radii grow, SPEC §5) or hide it (False);
    windows: which windows calibrate (``calibration.WINDOW_MODES``, see ``calibrate``)."""

    name = "offcp"

    def __init__(
        self,
        predictor: Predictor,
        planner: Planner,
        *,
        es: str = "pse",
        dt: float = 0.25,
        fallback: str = "evade",
        calibration: CalibrationSimulator | None = None,
        cs: int = 8,
        alpha: float = 0.05,
        undersized: str = "max",
        robot_in_predictor: bool = True,
        windows: str = "simulated",
    ) -> None:
        super().__init__(predictor, planner, es=es, dt=dt, fallback=fallback)
        check_conformal_args(alpha, undersized, cs)
        self.cs, self.alpha, self.undersized = int(cs), float(alpha), undersized
        self.robot_in_predictor = bool(robot_in_predictor)
        self.windows = check_windows_mode(windows)
        self.calibration = calibration or CalibrationSimulator(time_step=dt)
        self.radii: np.ndarray | None = None
        self.calibration_n: np.ndarray | None = None

    def reset(self, context: EpisodeContext) -> None:
        super().reset(context)
        self.radii = self.calibration_n = None

    def plan(self, observation: Observation, decision: Decision) -> None:
        predictions = self.predict(observation, decision)
        if self.radii is None:
            self.calibrate_once(observation, decision, predictions)
        decision.radii, decision.calibration_n = self.radii, self.calibration_n
        self.commit(self.solve(observation, decision, predictions, self.radii))

    def calibrate_once(self, observation: Observation, decision: Decision, predictions) -> None:
        """Nominal MPC, then calibration along its plan with the robot invisible. Zero radii
        (every τ counted as undersized) when the nominal MPC fails or no window comes out."""
        t_pred = predictions.shape[1]
        self.radii, self.calibration_n = np.zeros(t_pred), np.zeros(t_pred, dtype=np.int64)
        nominal = self.solve(observation, decision, predictions, self.radii)
        result = None
        if nominal is not None:
            result = calibrate(
                observation.state,
                nominal.positions,
                self.predictor,
                self.calibration,
                robot_visible=False,
                cs=self.cs,
                rng=self.context.rng,
                alpha=self.alpha,
                undersized=self.undersized,
                robot_in_predictor=self.robot_in_predictor,
                windows_mode=self.windows,
                real_history=self.real_input(observation),
            )
            record_calibration(decision, result)
        if result is None or result.radii is None:
            decision.undersized += t_pred
            return
        self.radii, self.calibration_n = result.radii, result.n
