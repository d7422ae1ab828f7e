"""Adaptive conformal prediction (SPEC §6; Dixit et al. 2023): per-τ adaptive conformal
inference on the errors of the real predictions, aggregated over humans by mean (ACP-A) or max
(ACP-W). The update runs every frame; the MPC replans per the execution scheme.

Bounded ACP (SPEC §6 revised, the default): at t = 0 an OffCP-style calibration (nominal MPC,
then CS robot-blind simulated episodes along its plan) gives offline scores per τ; while the
online window holds fewer than ``n_min`` scores of a τ it is padded with them, and when δ ≤ 0 or
the rank exceeds n the radius saturates at a finite bound. ``n_min=0, saturation="inf"`` is the
first, literal reconstruction (+∞ radii, no offline calibration).
"""

from __future__ import annotations

import numpy as np

from icp_pipeline.conformal.adaptive import AGGREGATIONS, SATURATIONS, AciState, acp_step
from icp_pipeline.methods.base import Decision, EpisodeContext, Observation
from icp_pipeline.methods.calibration import (
    CalibrationSimulator,
    calibrate,
    check_conformal_args,
)
from icp_pipeline.methods.mpc import MpcMethod, record_calibration
from icp_pipeline.plan.plan import Planner
from icp_pipeline.predict.base import Predictor

# The rank ceil((n+1)(1-δ)) needs n >= (1-δ)/δ: 19 at δ = α = 0.05. n_min = 100 keeps the rank
# defined down to δ ≈ 0.01 (n >= 99), i.e. through the first misses of an episode (ACP-W's δ
# loses γ(1-α) ≈ 0.01 per frame with a miss), and with N = 10 humans it is reached after about
# 10 frames (2.5 s), well inside the 30-frame window (≈ 300 scores per τ).
DEFAULT_N_MIN = 100


class Acp(MpcMethod):
    """aggregation "mean" (ACP-A, γ = 0.05) or "max" (ACP-W, γ = 0.01); window in frames.

    n_min: pad a τ's window with the offline scores while it holds fewer than n_min scores (0: no
    padding and no offline calibration); saturation: radius when δ ≤ 0 or the rank exceeds n —
    "max" (largest score of the padded set), "bound" (bound_speed·τ·dt m) or "inf" (the literal
    reconstruction); delta_min: null (SPEC §6) or a floor under δ, so that the radius stays a
    quantile of the window and does not jump to the saturated one (the bounded variant of
    ACP-W, ``method=acp_w_floor``); calibration, offline_cs, robot_in_predictor: the offline
    calibration at t = 0, as OffCP's (robot invisible to the simulated humans).

    uncalibrated_update: whether a miss against a radius that came from an empty calibration
    window (radius 0 before any τ-step score exists, only without padding) updates δ. SPEC §6 read
    literally says yes (the default); without padding the first τ frames, all misses against
    radius 0, then drive δ^τ far below 0. ``False`` lets those scores into the window without
    moving δ.

    Decision.undersized counts, every frame, the τ whose radius saturated."""

    def __init__(
        self,
        predictor: Predictor,
        planner: Planner,
        *,
        es: str = "pse",
        dt: float = 0.25,
        fallback: str = "evade",
        aggregation: str = "mean",
        gamma: float = 0.05,
        alpha: float = 0.05,
        window: int = 30,
        uncalibrated_update: bool = True,
        n_min: int = DEFAULT_N_MIN,
        saturation: str = "max",
        bound_speed: float = 1.5,
        delta_min: float | None = None,
        calibration: CalibrationSimulator | None = None,
        offline_cs: int = 8,
        robot_in_predictor: bool = True,
    ) -> None:
        super().__init__(predictor, planner, es=es, dt=dt, fallback=fallback)
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation: {aggregation!r} is not one of {AGGREGATIONS}")
        if not gamma > 0:
            raise ValueError(f"gamma: must be > 0, got {gamma}")
        check_conformal_args(alpha)
        if isinstance(offline_cs, bool) or int(offline_cs) != offline_cs or offline_cs < 1:
            raise ValueError(f"offline_cs: must be an integer >= 1, got {offline_cs}")
        if int(window) != window or window < 1:
            raise ValueError(f"window: must be an integer >= 1, got {window}")
        if isinstance(n_min, bool) or int(n_min) != n_min or n_min < 0:
            raise ValueError(f"n_min: must be an integer >= 0, got {n_min}")
        if saturation not in SATURATIONS:
            raise ValueError(f"saturation: {saturation!r} is not one of {SATURATIONS}")
        if not bound_speed > 0:
            raise ValueError(f"bound_speed: must be > 0, got {bound_speed}")
        self.name = "acp_a" if aggregation == "mean" else "acp_w"
        self.aggregation, self.gamma, self.alpha, self.window = aggregation, gamma, alpha, window
        self.uncalibrated_update = bool(uncalibrated_update)
        self.n_min, self.saturation, self.bound_speed = int(n_min), saturation, float(bound_speed)
        if delta_min is not None and not 0 < delta_min <= alpha:
            raise ValueError(f"delta_min: must be null or in (0, alpha={alpha}], got {delta_min}")
        self.delta_min = None if delta_min is None else float(delta_min)
        self.offline_cs, self.robot_in_predictor = int(offline_cs), bool(robot_in_predictor)
        self.calibration = calibration or CalibrationSimulator(time_step=dt)

    def reset(self, context: EpisodeContext) -> None:
        super().reset(context)
        self.state: AciState | None = None
        self.offline: tuple[np.ndarray, ...] | None = None
        self.lagged: LaggedPredictions | None = None

    def offline_scores(self, observation: Observation, decision: Decision, predictions) -> None:
        """OffCP's calibration from the first frame: nominal MPC, then CS robot-blind episodes
        along its plan; their scores per τ pad undersized windows (empty when it fails)."""
        t_pred = predictions.shape[1]
        self.offline = tuple(np.empty(0) for _ in range(t_pred))
        nominal = self.solve(observation, decision, predictions, np.zeros(t_pred))
        if nominal is None:
            return
        result = calibrate(
            observation.state,
            nominal.positions,
            self.predictor,
            self.calibration,
            robot_visible=False,
            cs=self.offline_cs,
            rng=self.context.rng,
            alpha=self.alpha,
            undersized="max",
            robot_in_predictor=self.robot_in_predictor,
        )
        record_calibration(decision, result)
        decision.radii = decision.calibration_n = None  # ACP's own radii follow
        if result.radii is not None:
            self.offline = result.scores

    def observe(self, observation: Observation, decision: Decision) -> None:
        """Score the τ-step predictions made at t − τ against frame t, update δ and the radii."""
        predictions = self.predict(observation, decision)
        t, t_pred = observation.t, predictions.shape[1]
        if self.state is None:
            self.state = AciState.initial(self.alpha, t_pred)
            self.lagged = LaggedPredictions(predictions.shape[0], t_pred)
            if self.n_min > 0:
                self.offline_scores(observation, decision, predictions)
        now, ids = observation.humans[t], observation.human_id[t]
        m = min(t, t_pred)  # the τ = 1..m whose prediction exists
        made, made_ids, made_radii, made_n = self.lagged.due(t, m)
        same = made_ids == ids  # (m, N): a human whose id changed is a different person
        distance = np.linalg.norm(made - now, axis=-1)  # (m, N)
        scores = [distance[j, same[j]] for j in range(m)] + [np.empty(0)] * (t_pred - m)
        radii_then = np.full(t_pred, np.nan)
        radii_then[:m] = made_radii
        update = np.ones(t_pred, dtype=bool)
        update[:m] = self.uncalibrated_update | (made_n > 0)
        self.state, radii = acp_step(
            self.state,
            scores,
            radii_then,
            self.gamma,
            self.alpha,
            self.aggregation,
            self.window,
            update,
            offline=self.offline,
            n_min=self.n_min,
            saturation=self.saturation,
            delta_min=self.delta_min,
            bounds=self.bound_speed * self.dt * np.arange(1, t_pred + 1),
        )
        self.lagged.push(t, predictions, ids, radii, self.state.used_n)
        decision.radii, decision.calibration_n = radii, self.state.used_n
        decision.undersized += int(self.state.saturated.sum())

    def plan(self, observation: Observation, decision: Decision) -> None:
        self.commit(self.solve(observation, decision, decision.predictions, decision.radii))


class LaggedPredictions:
    """What the last T_pred frames left for scoring: frame f's predictions (N, T_pred, 2), human
    ids (N,), radii (T_pred,) and the calibration sizes behind them (T_pred,), in rings of T_pred
    rows (frame f at row f mod T_pred), so that frame t gathers every τ's prediction made at
    t − τ in one indexing rather than per τ."""

    def __init__(self, n_humans: int, t_pred: int) -> None:
        self.t_pred = t_pred
        self.predictions = np.zeros((t_pred, n_humans, t_pred, 2))
        self.ids = np.zeros((t_pred, n_humans), dtype=np.int64)
        self.radii = np.zeros((t_pred, t_pred))
        self.n = np.zeros((t_pred, t_pred), dtype=np.int64)

    def push(self, t: int, predictions, ids, radii, n) -> None:
        """Keep frame t's predictions (N, T_pred, 2), ids (N,), radii (T_pred,), sizes (T_pred,)."""
        row = t % self.t_pred
        self.predictions[row] = predictions
        self.ids[row] = ids
        self.radii[row] = radii
        self.n[row] = n

    def due(self, t: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For τ = 1..m (m <= min(t, T_pred)), what frame t − τ made for frame t: the τ-step
        predictions (m, N, 2), the ids (m, N), the τ radii (m,) and their sizes (m,)."""
        taus = np.arange(1, m + 1)
        rows = (t - taus) % self.t_pred
        return (
            self.predictions[rows, :, taus - 1],
            self.ids[rows],
            self.radii[rows, taus - 1],
            self.n[rows, taus - 1],
        )
