"""Adaptive ICP (SPEC §11; the paper's future work): ICP's interaction-aware simulated
calibration, corrected online from the real lagged tau-step misses (per tau, ACI-style as in
SPEC §6), with radii saturating at a finite bound.

Every frame the real prediction is made (as ACP does); at frame t the prediction made at t - tau
is scored against the humans' real positions and missed where the score exceeds the radius it
carried — the radius planned with at a planning frame, and between planning frames the radius
AICP would have planned with (the latest simulated calibration under the current correction).
The misses over the humans, aggregated (worst human by default, or their mean), update the
correction (``conformal/correction.py``); at every
calibration of ICP's loop the simulated radii are corrected before the MPC solve.

Where the collisions of a naive inflation came from (SPEC §11, measured, see
docs/results/beyond.md): an MPC solve made infeasible by larger radii makes ICP fall back to the
plan cached at the previous planning frame, whose next five steps were never checked against any
current prediction (ICP constrains only tau = 1..5 of each plan). ``relax="correction"``
(default) instead re-solves with the correction halved, then with ICP's own radii, and only then
lets the method's ``fallback`` act (the cache, or the evasion checked against the current
predictions). The state (correction, past predictions) lives within one episode.
"""

from __future__ import annotations

import numpy as np

from icp_pipeline.conformal.correction import (
    CORRECTIONS,
    corrected_radii,
    correction_update,
    initial_correction,
    lagged_errors,
)
from icp_pipeline.methods.base import Decision, EpisodeContext, Observation
from icp_pipeline.methods.calibration import CalibrationResult, CalibrationSimulator
from icp_pipeline.methods.icp import Icp
from icp_pipeline.plan.plan import Plan, Planner
from icp_pipeline.predict.base import Predictor

RELAXATIONS = ("correction", "margins", "none")
RELAX_STEPS = (0.5, 0.0)  # fractions of the correction tried after an infeasible solve


def step_size(gamma: float, gamma_start: float | None, k: int) -> float:
    """Step of the k-th update (k >= 1) of an episode: ``max(gamma, gamma_start / k)`` — a
    faster start while the correction is still at ICP's, then ``gamma``; ``gamma`` throughout
    when ``gamma_start`` is None."""
    return gamma if gamma_start is None else max(gamma, gamma_start / k)


class Aicp(Icp):
    """ICP's arguments, and:

    correction: "offset" (additive radius, quantile tracking) | "level" (ACI on the quantile
    level of the simulated scores) | "scale" (multiplicative, the naive prototype);
    gamma: step size (offset: fraction of the bound per update; level, scale: as ACI);
    gamma_start: null, or the step of the first update of an episode, decaying as
    gamma_start / k to gamma (``step_size``);
    aggregation: "mean" | "max" of the humans' misses; bound_speed: the finite saturation
    B^tau = bound_speed·tau·dt m; theta_min: lowest offset (0: never below ICP's radii);
    feedback_from: first frame whose predictions give feedback (0, the default: every frame — the
    start-up frames' misses raise the margins early, while the robot is still far from the
    crowd; T_obs - 1 = 4: only predictions made from a full history); relax: "correction" (an
    infeasible corrected solve is retried with the correction halved, then without it) |
    "margins" (that, and then with no margin at all: a fresh plan rather than the fallback) |
    "none" (ICP's rule); what acts after the retries is the method's ``fallback``."""

    name = "aicp"

    def __init__(
        self,
        predictor: Predictor,
        planner: Planner,
        *,
        es: str = "pse",
        dt: float = 0.25,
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
        correction: str = "offset",
        gamma: float = 0.01,
        gamma_start: float | None = 0.1,
        aggregation: str = "max",
        bound_speed: float = 1.5,
        theta_min: float = 0.0,
        feedback_from: int = 0,
        relax: str = "correction",
        fallback: str = "evade",
    ) -> None:
        super().__init__(
            predictor,
            planner,
            es=es,
            dt=dt,
            calibration=calibration,
            ni=ni,
            cs=cs,
            alpha=alpha,
            undersized=undersized,
            human_goals=human_goals,
            v_pref_range=v_pref_range,
            robot_visible=robot_visible,
            robot_in_predictor=robot_in_predictor,
            windows=windows,
            fallback=fallback,
        )
        if correction not in CORRECTIONS:
            raise ValueError(f"correction: {correction!r} is not one of {CORRECTIONS}")
        if not gamma > 0:
            raise ValueError(f"gamma: must be > 0, got {gamma}")
        if gamma_start is not None and not gamma_start > 0:
            raise ValueError(f"gamma_start: must be null or > 0, got {gamma_start}")
        if aggregation not in ("mean", "max"):
            raise ValueError(f"aggregation: {aggregation!r} is not one of ('mean', 'max')")
        if not bound_speed > 0:
            raise ValueError(f"bound_speed: must be > 0, got {bound_speed}")
        if int(feedback_from) != feedback_from or feedback_from < 0:
            raise ValueError(f"feedback_from: must be an integer >= 0, got {feedback_from}")
        if relax not in RELAXATIONS:
            raise ValueError(f"relax: {relax!r} is not one of {RELAXATIONS}")
        self.correction, self.gamma, self.aggregation = correction, float(gamma), aggregation
        self.gamma_start = None if gamma_start is None else float(gamma_start)
        self.bound_speed, self.theta_min = float(bound_speed), float(theta_min)
        self.feedback_from, self.relax = int(feedback_from), relax

    def reset(self, context: EpisodeContext) -> None:
        super().reset(context)
        self.value: np.ndarray | None = None  # the correction (T_pred,)
        self.updates = 0  # frames that gave feedback so far
        self.sim: CalibrationResult | None = None  # latest simulated calibration
        self.base: np.ndarray | None = None  # its uncorrected radii
        # per past frame: predictions (N, T_pred, 2), human ids (N,), radii in force (T_pred,)
        self.past: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def bounds(self, t_pred: int) -> np.ndarray:
        return self.bound_speed * self.dt * np.arange(1, t_pred + 1)

    # -- every frame -------------------------------------------------------------------------
    def predict(self, observation: Observation, decision: Decision) -> np.ndarray:
        """The frame's real prediction, made once (in ``observe``) and reused by ``plan``."""
        if decision.predictions is not None:
            return decision.predictions
        return super().predict(observation, decision)

    def observe(self, observation: Observation, decision: Decision) -> None:
        """Score the tau-step predictions made at t - tau against frame t; update the correction."""
        predictions = self.predict(observation, decision)
        t, t_pred = observation.t, predictions.shape[1]
        if self.value is None:
            self.value = initial_correction(self.correction, self.alpha, t_pred)
        now, ids = observation.humans[t], observation.human_id[t]
        scores, radii_then = [], np.full(t_pred, np.nan)
        for tau in range(1, t_pred + 1):
            s = t - tau
            if s < self.feedback_from or s >= len(self.past) or np.isnan(self.past[s][2][tau - 1]):
                scores.append(np.empty(0))
                continue
            made, made_ids, made_radii = self.past[s]
            same = made_ids == ids  # a human whose id changed is a different person
            scores.append(np.linalg.norm(made[same, tau - 1] - now[same], axis=-1))
            radii_then[tau - 1] = made_radii[tau - 1]
        errors = lagged_errors(scores, radii_then)
        if not any(e.size for e in errors):
            return
        self.updates += 1
        self.value = correction_update(
            self.correction,
            self.value,
            errors,
            step_size(self.gamma, self.gamma_start, self.updates),
            self.alpha,
            self.bounds(t_pred),
            self.aggregation,
            self.theta_min,
        )

    def act(self, observation: Observation) -> Decision:
        decision = super().act(observation)
        # the radii this frame's prediction carries: planned with, or the virtual ones
        radii = decision.radii if decision.planned else None
        if radii is None:
            radii = self.current_radii()
        self.past.append(
            (decision.predictions, observation.human_id[observation.t].copy(), np.array(radii))
        )
        return decision

    def current_radii(self) -> np.ndarray:
        """What AICP would plan with now: the latest calibration under the current correction
        (NaN before any calibration)."""
        t_pred = self.value.shape[0]
        if self.sim is None:
            return np.full(t_pred, np.nan)
        return corrected_radii(
            self.correction, self.value, self.base, self.sim.scores, self.bounds(t_pred)
        )[0]

    # -- at a calibration of ICP's loop ------------------------------------------------------
    def calibrated_radii(self, result: CalibrationResult, decision: Decision) -> np.ndarray:
        self.sim, self.base = result, np.asarray(result.radii, dtype=np.float64)
        radii, saturated = corrected_radii(
            self.correction, self.value, self.base, result.scores, self.bounds(len(self.base))
        )
        decision.radii = radii
        decision.undersized += int(saturated.sum())
        return radii

    def solve(
        self,
        observation: Observation,
        decision: Decision,
        predictions: np.ndarray,
        radii: np.ndarray,
        previous: Plan | None = None,
    ) -> Plan | None:
        plan = super().solve(observation, decision, predictions, radii, previous)
        if plan is not None or previous is None or self.relax == "none":
            return plan
        if np.array_equal(radii, self.base) and self.relax == "correction":
            return None  # nothing to relax
        # infeasible with the corrected radii: relax the correction before the fallback
        steps = [self.base + fraction * (radii - self.base) for fraction in RELAX_STEPS]
        if self.relax == "margins":
            steps.append(np.zeros_like(radii))  # a fresh plan without margins
        for relaxed in steps:
            plan = super().solve(observation, decision, predictions, relaxed, previous)
            if plan is not None:
                decision.radii, decision.fallback = relaxed, "relax"
                return plan
        return None
