"""What every navigation method sees and returns, and the plan cache shared by the MPC methods.

N humans, T_pred prediction steps, H plan steps, t the current frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from icp_pipeline.sim.crowd import CrowdState

EXECUTION_SCHEMES = ("sse", "pse")
PSE_STEPS = 5  # PSE executes 5 plan steps before replanning


@dataclass(frozen=True)
class EpisodeContext:
    """Fixed facts of one episode handed to ``Method.reset``.

    rng: the method's own randomness (calibration goal noise). How a method's internal
    simulator moves humans is its own setting, not the test crowd's.
    """

    robot_goal: np.ndarray
    n_humans: int
    rng: np.random.Generator


@dataclass(frozen=True)
class Observation:
    """The world at frame t as the method may use it.

    state: the real crowd state (batch of one), including privileged human goals and v_pref;
    robot (t+1, 2), humans (t+1, N, 2), human_id (t+1, N): frames 0..t of the episode.
    """

    state: CrowdState
    robot: np.ndarray
    humans: np.ndarray
    human_id: np.ndarray

    @property
    def t(self) -> int:
        return self.robot.shape[0] - 1


@dataclass
class Decision:
    """What a method did at one frame.

    velocity (2,): executed now. planned: an MPC solve (or ORCA decision) ran at this frame.
    predictions (N, T_pred, 2) and radii (T_pred,): the forecast and the conformal radii computed
    at this frame (None where none were computed); plan (H+1, 2) positions of the plan in force;
    calibration_n (T_pred,) scores per τ behind the radii; fallback: what acted at a planning
    step without a feasible plan ("cache", "evade"; AICP's "relax" when a relaxed re-solve gave
    the plan; "" for none); clearance (T_pred,): at a planning step, the clearance (m) of the
    motion in force from this step's predictions and the radii last solved with, at τ =
    1..T_pred (``Planner.clearance``); counters and per-stage seconds.
    """

    velocity: np.ndarray
    planned: bool = False
    predictions: np.ndarray | None = None
    radii: np.ndarray | None = None
    plan: np.ndarray | None = None
    mpc_status: str = ""
    calibration_n: np.ndarray | None = None
    iterations: int = 0
    mpc_solves: int = 0
    infeasible_solves: int = 0
    cache_use: bool = False
    cache_exhausted: bool = False
    fallback: str = ""
    clearance: np.ndarray | None = None
    undersized: int = 0
    skipped_goal_events: int = 0
    timings: dict[str, float] = field(default_factory=dict)


class Method(Protocol):
    """A navigation method: reset once per episode, then act once per frame."""

    name: str

    def reset(self, context: EpisodeContext) -> None: ...

    def act(self, observation: Observation) -> Decision: ...


class PlanCache:
    """The plan in force: positions (K, 2) whose first row is where the robot is now.

    After a feasible solve the cache is the new plan; each executed step drops its first row.
    Without a feasible plan the method keeps following the cache (SPEC §3, ``fallback="cache"``)
    or stores its evasion in it (``"evade"``); once it is used up the robot stands still (the
    authors' code crashes there) and the event is counted.
    """

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.positions: np.ndarray | None = None

    def store(self, positions: np.ndarray) -> None:
        self.positions = np.array(positions, dtype=np.float64)

    def next_velocity(self, here: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Execute one step: the velocity (2,) toward the cache's next point and the plan in
        force (K, 2), starting at ``here``; (zero velocity, None) once the cache is used up."""
        if self.positions is None or self.positions.shape[0] < 2:
            return np.zeros(2), None
        self.positions[0] = here
        in_force = self.positions.copy()
        self.positions = self.positions[1:]
        return (in_force[1] - here) / self.dt, in_force


def check_execution_scheme(es: str) -> str:
    if es not in EXECUTION_SCHEMES:
        raise ValueError(f"es: {es!r} is not one of {EXECUTION_SCHEMES}")
    return es


def replans_at(t: int, es: str) -> bool:
    """SSE replans every frame; PSE every PSE_STEPS frames."""
    return es == "sse" or t % PSE_STEPS == 0
