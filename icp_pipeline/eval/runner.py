"""The closed-loop episode: a method drives the robot through a test crowd until termination.

Frames 0..T_e; the method acts at frames 0..T_e−1; SPEC §1's termination is checked on each
frame before the method acts. N humans, T_pred prediction steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from icp_pipeline.eval.metrics import coverage_rate, episode_metrics
from icp_pipeline.methods.base import Decision, EpisodeContext, Method, Observation
from icp_pipeline.sim.config import CrowdConfig
from icp_pipeline.sim.crowd import CrowdState, from_scenarios, step, termination
from icp_pipeline.sim.scenario import Scenario

OUTCOMES = ("reach_goal", "collision", "timeout")
# Fallbacks that move the robot on something other than a feasible plan (Decision.fallback).
FALLBACK_MOTIONS = ("cache", "evade")
# A collision this many frames (T_pred, 1.25 s) or fewer after a fallback acted follows from it.
FALLBACK_WINDOW = 5


class Recorder(Protocol):
    """A sink for an episode as it runs (MCAP, rerun, ...). The core never writes files."""

    def on_step(self, t: int, state: CrowdState, decision: Decision) -> None: ...

    def on_end(self, result: EpisodeResult, metrics: dict) -> None: ...


@dataclass(frozen=True)
class EpisodeResult:
    """A finished episode: outcome in OUTCOMES; robot (T_e+1, 2), humans (T_e+1, N, 2),
    human_id (T_e+1, N) for frames 0..T_e; decisions[t] made at frame t (T_e of them);
    robot_goal (2,); crowd: the test crowd's settings (time step, bodies, goal tolerance);
    wall_time s; skipped_goal_events of the test crowd."""

    outcome: str
    robot: np.ndarray
    humans: np.ndarray
    human_id: np.ndarray
    decisions: list[Decision]
    robot_goal: np.ndarray
    crowd: CrowdConfig
    wall_time: float
    skipped_goal_events: int

    @property
    def dt(self) -> float:
        return self.crowd.time_step

    @property
    def success(self) -> bool:
        return self.outcome == "reach_goal"


def run_episode(
    scenario: Scenario,
    method: Method,
    crowd: CrowdConfig,
    *,
    method_rng: np.random.Generator,
    crowd_rng: np.random.Generator | None = None,
    recorder: Recorder | None = None,
) -> EpisodeResult:
    """Run one test episode. ``crowd`` moves the test humans; ``method_rng`` is the method's
    randomness; ``crowd_rng`` draws the test crowd's goal dynamics when they are on."""
    tic = time.perf_counter()
    state = from_scenarios([scenario], crowd, crowd_rng)
    n, max_frames = scenario.n_humans, crowd.max_steps + 1
    robot = np.zeros((max_frames, 2))
    humans = np.zeros((max_frames, n, 2))
    human_id = np.zeros((max_frames, n), dtype=np.int64)
    method.reset(EpisodeContext(scenario.robot_goal.copy(), n, method_rng))
    decisions: list[Decision] = []
    t = 0
    while True:
        robot[t], humans[t], human_id[t] = state.robot_pos[0], state.human_pos[0], state.human_id[0]
        flags = termination(state, crowd)
        if flags.done[0]:
            break
        decision = method.act(
            Observation(state, robot[: t + 1], humans[: t + 1], human_id[: t + 1])
        )
        decisions.append(decision)
        if recorder is not None:
            recorder.on_step(t, state, decision)
        state = step(state, decision.velocity[None], crowd)
        t += 1
    outcome = "timeout" if flags.timeout[0] else "collision" if flags.collision[0] else "reach_goal"
    return EpisodeResult(
        outcome=outcome,
        robot=robot[: t + 1].copy(),
        humans=humans[: t + 1].copy(),
        human_id=human_id[: t + 1].copy(),
        decisions=decisions,
        robot_goal=scenario.robot_goal.copy(),
        crowd=crowd,
        wall_time=time.perf_counter() - tic,
        skipped_goal_events=int(state.skipped_goal_events[0]),
    )


def fallback_collision(result: EpisodeResult) -> bool:
    """Whether the episode ended in a collision at most FALLBACK_WINDOW frames after a planning
    step whose fallback (cache or evade) acted: frame T_e - FALLBACK_WINDOW <= t < T_e."""
    if result.outcome != "collision":
        return False
    last = len(result.decisions)  # the collision frame T_e
    window = result.decisions[max(0, last - FALLBACK_WINDOW) :]
    return any(d.fallback in FALLBACK_MOTIONS for d in window)


def result_metrics(result: EpisodeResult, t_pred: int) -> dict:
    """SPEC §8 metrics of one episode plus its counters (a flat dict, one table row); ``t_pred``
    future frames are checked for an intrusion."""
    # CR counts planning instants only (SPEC §8), the same frames for every method: ACP updates
    # its radii every frame but plans with them only where the execution scheme replans.
    t_pred_frames = [t for t, d in enumerate(result.decisions) if d.planned and d.radii is not None]
    planning = {}
    if t_pred_frames:
        plan_t = np.asarray(t_pred_frames, dtype=np.int64)
        t_pred = result.decisions[plan_t[0]].radii.shape[0]
        last = result.human_id.shape[0] - 1
        ahead = np.minimum(plan_t[:, None] + np.arange(t_pred + 1)[None, :], last)  # (P, T_pred+1)
        same_person = np.all(result.human_id[ahead] == result.human_id[plan_t][:, None], axis=1)
        planning = dict(
            plan_t=plan_t,
            predictions=np.stack([result.decisions[t].predictions for t in plan_t]),
            radii=np.stack([result.decisions[t].radii for t in plan_t]),
            pred_valid=same_person,
        )
    human_valid = np.ones(result.humans.shape[:2], bool)
    metrics = episode_metrics(
        result.robot,
        result.humans,
        human_valid,
        result.robot_goal,
        result.dt,
        goal_tol=result.crowd.limits.goal_tolerance,
        intrusion_distance=result.crowd.bodies.collision_distance,
        intrusion_horizon=t_pred,
        **planning,
    )
    # Diagnostic beside SPEC's CR: the first frame, where humans start from rest and no
    # predictor can know their direction yet, left out.
    metrics["cr_after_start"] = (
        coverage_rate(
            **planning,
            humans=result.humans,
            human_valid=human_valid,
            computed=planning["plan_t"] > 0,
        ).rate  # fmt: skip
        if planning
        else float("nan")
    )
    decisions = result.decisions
    counters = {
        "outcome": result.outcome,
        "success": result.success,
        "collision": result.outcome == "collision",
        "timeout": result.outcome == "timeout",
        "frames": int(result.robot.shape[0] - 1),
        "planning_steps": int(sum(d.planned for d in decisions)),
        "mpc_solves": int(sum(d.mpc_solves for d in decisions)),
        "infeasible_solves": int(sum(d.infeasible_solves for d in decisions)),
        "fallback_uses": int(sum(d.fallback in FALLBACK_MOTIONS for d in decisions)),
        "fallback_collision": fallback_collision(result),
        "cache_uses": int(sum(d.cache_use for d in decisions)),
        "cache_exhausted": int(sum(d.cache_exhausted for d in decisions)),
        "undersized": int(sum(d.undersized for d in decisions)),
        "skipped_goal_events": int(sum(d.skipped_goal_events for d in decisions))
        + result.skipped_goal_events,
        "wall_time": result.wall_time,
        "plan_time_mean": float(np.mean([sum(d.timings.values()) for d in decisions if d.planned]))
        if any(d.planned for d in decisions)
        else float("nan"),
    }
    return {**counters, **metrics}
