"""ICP's calibration simulator and scores (SPEC §4), also used by OffCP (SPEC §5).

From the real state at frame t, CS copies of the crowd are simulated with the robot following a
plan; each copy's humans get random goal shifts, the only randomness between copies (ORCA is
deterministic). Windows of the simulated frames go through the predictor in one call, and the
prediction errors become conformal radii per prediction step τ.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from icp_pipeline.conformal.quantile import UNDERSIZED_RULES, radii_per_step
from icp_pipeline.predict.base import Predictor
from icp_pipeline.predict.history import Windows, anchored_windows, distinct_windows, windows
from icp_pipeline.sim.config import Bodies, CrowdConfig, EpisodeLimits, GoalDynamics, OrcaHumans
from icp_pipeline.sim.crowd import CrowdState, copies, rollout

HUMAN_GOAL_MODES = ("true", "inferred")
# Which windows calibrate the real prediction at frame t: the simulated frames only (SPEC §4),
# the real history prepended to every simulated episode (window 0 = the real prediction's
# input), both together, or anchored while the real history is shorter than T_obs (matched).
WINDOW_MODES = ("simulated", "anchored", "both", "matched")


@dataclass(frozen=True)
class CalibrationSimulator:
    """The methods' internal crowd simulator (SPEC §4): its human model and parameters (ORCA by
    default), goal dynamics (random goal shifts: the only randomness between copies), the stride
    between calibration windows and ``horizon``: the plan steps simulated (None: the whole plan;
    K: its first K, so shorter rollouts and fewer windows). Whether the simulated humans see the
    robot is the method's choice (``crowd``)."""

    time_step: float = 0.25
    human_model: Any = field(default_factory=OrcaHumans)
    bodies: Bodies = field(default_factory=Bodies)
    goals: GoalDynamics = field(default_factory=lambda: GoalDynamics(goal_shifts=True))
    limits: EpisodeLimits = field(default_factory=EpisodeLimits)
    stride: int = 3
    horizon: int | None = None

    def __post_init__(self) -> None:
        horizon = 1 if self.horizon is None else self.horizon  # None: the whole plan
        for key, value in (("stride", self.stride), ("horizon", horizon)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{key}: must be an integer >= 1, got {getattr(self, key)}")
        self.crowd(True)  # the crowd's own checks

    def crowd(self, robot_visible: bool) -> CrowdConfig:
        """The simulated crowd, with the robot visible to its humans or not."""
        return CrowdConfig(
            time_step=self.time_step,
            human_model=self.human_model,
            robot_visible=robot_visible,
            bodies=self.bodies,
            goals=self.goals,
            limits=self.limits,
        )


@dataclass(frozen=True)
class CalibrationResult:
    """radii (T_pred,), n (T_pred,) scores per τ, undersized: τ whose rank exceeded n,
    skipped_goal_events: goal shifts with no clear candidate; timings in seconds per stage;
    scores: the valid scores per τ behind the radii (T_pred arrays (n_τ,); ACP pads with them).
    ``radii`` is None when the simulation produced no calibration window."""

    radii: np.ndarray | None
    n: np.ndarray
    undersized: int
    skipped_goal_events: int
    timings: dict[str, float]
    scores: tuple[np.ndarray, ...] = ()


def inferred_goals(
    humans: np.ndarray,
    human_id: np.ndarray,
    horizon: float,
    dt: float,
    v_pref_range: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """Goals and speeds guessed from recent motion, without privileged information.

    humans (T, N, 2), human_id (T, N) frames 0..t. Each human's velocity over its last (up to) 4
    steps with an unchanged id is extrapolated ``horizon`` seconds; its speed, clipped to
    ``v_pref_range``, stands in for v_pref. Returns goals (N, 2), v_pref (N,).
    """
    lag = min(4, humans.shape[0] - 1)
    if lag == 0:
        return humans[-1].copy(), np.full(humans.shape[1], v_pref_range[0])
    same = np.all(human_id[-lag - 1 :] == human_id[-1], axis=0)
    velocity = (humans[-1] - humans[-lag - 1]) / (lag * dt)
    velocity[~same] = 0.0
    speed = np.clip(np.linalg.norm(velocity, axis=1), *v_pref_range)
    return humans[-1] + velocity * horizon, speed


def calibration_state(
    real: CrowdState,
    cs: int,
    config: CrowdConfig,
    rng: np.random.Generator,
    goals: np.ndarray | None = None,
    v_pref: np.ndarray | None = None,
) -> CrowdState:
    """CS copies of the real state (a batch of one) with fresh goal shifts drawn from ``rng``.

    goals (N, 2) and v_pref (N,) replace the true ones when given (``human_goals: inferred``).
    """
    return copies(real, cs, config, rng, human_goal=goals, v_pref=v_pref)


def check_conformal_args(
    alpha: float, undersized: str | None = None, cs: int | None = None
) -> None:
    """ValueError naming the key when alpha, undersized or cs (those given) is out of range."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha: must lie in (0, 1), got {alpha}")
    if undersized is not None and undersized not in UNDERSIZED_RULES:
        raise ValueError(f"undersized: {undersized!r} is not one of {UNDERSIZED_RULES}")
    if cs is not None and (int(cs) != cs or cs < 1):
        raise ValueError(f"cs: must be an integer >= 1, got {cs}")


def check_windows_mode(mode: str) -> str:
    """The mode, or ValueError naming the key ``windows``."""
    if mode not in WINDOW_MODES:
        raise ValueError(f"windows: {mode!r} is not one of {WINDOW_MODES}")
    return mode


def calibration_windows(
    sim, stride: int, mode: str, real_history: tuple[np.ndarray, np.ndarray] | None
) -> Windows:
    """The calibration windows of a rollout ``sim`` under ``mode`` (see ``calibrate``)."""
    if mode == "matched":
        mode = "anchored" if not np.all(real_history[1][0]) else "simulated"
    parts = []
    if mode in ("anchored", "both"):
        parts.append(
            anchored_windows(
                *real_history, sim.robot, sim.humans, sim.human_id, sim.n_frames, stride, count=1
            )
        )
    if mode in ("simulated", "both"):
        parts.append(windows(sim.robot, sim.humans, sim.human_id, sim.n_frames, stride=stride))
    if len(parts) == 1:
        return parts[0]
    return Windows(*(np.concatenate(arrays) for arrays in zip(*parts, strict=True)))


def predict_distinct(predictor: Predictor, history: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``predictor.predict(history, valid)`` (W, N, T_pred, 2), each distinct window predicted
    once (``distinct_windows``): a predictor predicts every scene of a batch on its own, so a
    repeated window gets the prediction it would get in the full batch."""
    first, inverse = distinct_windows(history, valid)
    if len(first) == len(history):
        return predictor.predict(history, valid)
    return predictor.predict(history[first], valid[first])[inverse]


def scores_per_step(
    predicted: np.ndarray, target: np.ndarray, target_valid: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The valid scores |predicted - target| per τ: T_pred arrays (n_τ,) in (window, human)
    order. predicted, target (W, N, T_pred, 2), target_valid (W, N, T_pred) bool."""
    n_windows, n_humans, t_pred = target_valid.shape
    scores = np.empty((t_pred, n_windows * n_humans))
    counts = np.zeros(t_pred, dtype=np.int64)
    _scores_kernel(predicted, target, target_valid, scores, counts)
    return tuple(scores[j, : counts[j]] for j in range(t_pred))


@njit(cache=True)
def _scores_kernel(predicted, target, target_valid, scores, counts):
    """Append each valid entry's score to its τ's row of scores (T_pred, W·N), counting them in
    counts (T_pred,); |error| as np.linalg.norm computes it (x² + y², then the root)."""
    n_windows, n_humans, t_pred = target_valid.shape
    for w in range(n_windows):
        for i in range(n_humans):
            for j in range(t_pred):
                if target_valid[w, i, j]:
                    ex = predicted[w, i, j, 0] - target[w, i, j, 0]
                    ey = predicted[w, i, j, 1] - target[w, i, j, 1]
                    scores[j, counts[j]] = np.sqrt(ex * ex + ey * ey)
                    counts[j] += 1


def calibrate(
    real: CrowdState,
    plan_positions: np.ndarray,
    predictor: Predictor,
    simulator: CalibrationSimulator,
    *,
    robot_visible: bool,
    cs: int,
    rng: np.random.Generator,
    alpha: float,
    undersized: str,
    goals: np.ndarray | None = None,
    v_pref: np.ndarray | None = None,
    robot_in_predictor: bool = True,
    windows_mode: str = "simulated",
    real_history: tuple[np.ndarray, np.ndarray] | None = None,
) -> CalibrationResult:
    """Simulate CS copies of ``real`` along plan_positions (H+1, 2), or its first
    ``simulator.horizon`` steps when set, and turn the predictor's errors on the simulated
    windows into radii per τ (scores pooled over copies, windows, humans).

    robot_in_predictor: whether the windows show the simulated robot to the predictor as agent 0
    (the authors' code); False marks it invalid, so the predictor sees the humans only (SPEC §5).
    windows_mode: one of WINDOW_MODES — "simulated": windows of the simulated frames (SPEC §4);
    "anchored": window 0 of every copy with the real history prepended (real frames
    t-T_obs+1..t and their validity -> simulated t+1..t+T_pred), the real prediction's own input;
    "both": those and the simulated ones; "matched": anchored while the real history is shorter
    than T_obs (the robot's row of its mask not all valid), simulated after.
    real_history: (history (1+N, T_obs, 2), valid (1+N, T_obs)), the real prediction's input at
    this frame; needed by every mode but "simulated".
    """
    windows_mode = check_windows_mode(windows_mode)
    if windows_mode != "simulated" and real_history is None:
        raise ValueError(f"windows: {windows_mode!r} needs the real history (real_history)")
    config = simulator.crowd(robot_visible)
    timings = {}
    tic = time.perf_counter()
    start = calibration_state(real, cs, config, rng, goals, v_pref)
    steps = None if simulator.horizon is None else simulator.horizon + 1
    sim = rollout(start, plan_positions[:steps], config)
    timings["simulate"] = time.perf_counter() - tic
    history, valid, target, target_valid = calibration_windows(
        sim, simulator.stride, windows_mode, real_history
    )[:4]
    if not robot_in_predictor:
        valid = valid.copy()
        valid[:, 0] = False  # agent 0 is the robot
    skipped = int(sim.skipped_goal_events.sum())
    t_pred = target.shape[2]
    if history.shape[0] == 0 or not target_valid.any(axis=(0, 1)).all():
        return CalibrationResult(None, np.zeros(t_pred, dtype=np.int64), 0, skipped, timings)
    tic = time.perf_counter()
    predicted = predict_distinct(predictor, history, valid)
    timings["predict_calibration"] = time.perf_counter() - tic
    tic = time.perf_counter()
    per_tau = scores_per_step(predicted, target, target_valid)
    result = radii_per_step(per_tau, None, alpha, undersized)
    timings["quantile"] = time.perf_counter() - tic
    return CalibrationResult(result.radii, result.n, result.n_undersized, skipped, timings, per_tau)
