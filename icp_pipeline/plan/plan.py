"""The result of one MPC solve and the planner interface every solver implements."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

__all__ = ["PLAN_STATUSES", "Plan", "PlanStatus", "Planner"]

PlanStatus = Literal["solved", "infeasible", "max_iter"]
PLAN_STATUSES: tuple[str, ...] = ("solved", "infeasible", "max_iter")


@dataclass(frozen=True, slots=True)
class Plan:
    """One MPC solution. H plan steps.

    Attributes
    ----------
    status : {"solved", "infeasible", "max_iter"}
        ``"solved"``: SCP converged and the plan satisfies the true constraints (start,
        dynamics, velocity limit, collision distances) within the configured tolerance.
        ``"max_iter"``: SCP stopped before converging; the plan still satisfies the true
        constraints. ``"infeasible"``: no feasible plan was found; ``positions`` is then the
        stationary plan at the start, ``velocities`` zero and ``cost`` +inf: do not execute it.
    positions : ndarray, shape (H+1, 2)
        p_0..p_H; p_0 is the start. Read-only.
    velocities : ndarray, shape (H, 2)
        v_0..v_{H-1} with p_{k+1} = p_k + v_k dt. Read-only.
    cost : float
        The SPEC §3 objective at this plan (regularisation included when it was active).
    iterations : int
        SCP iterations (QP solves) spent, restarts included.
    solve_time : float
        Wall-clock seconds of the ``solve`` call.
    duals : ndarray, shape (M,), or None
        Dual variables of the last QP, in the producing solver's row layout (M rows); a solve
        given this plan as ``previous`` warm-starts from them when the layout matches.
        Read-only. None when the solver has none to offer.
    """

    status: PlanStatus
    positions: np.ndarray
    velocities: np.ndarray
    cost: float
    iterations: int
    solve_time: float
    duals: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.status not in PLAN_STATUSES:
            raise ValueError(f"status: must be one of {PLAN_STATUSES}, got {self.status!r}")
        positions = np.array(self.positions, dtype=np.float64)
        velocities = np.array(self.velocities, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 2 or positions.shape[0] < 2:
            raise ValueError(f"positions: expected shape (H+1, 2), got {positions.shape}")
        if velocities.shape != (positions.shape[0] - 1, 2):
            raise ValueError(
                f"velocities: expected shape ({positions.shape[0] - 1}, 2) to match positions, "
                f"got {velocities.shape}"
            )
        positions.flags.writeable = False
        velocities.flags.writeable = False
        # Frozen dataclass: the validated, read-only copies replace the inputs.
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "velocities", velocities)
        if self.duals is not None:
            duals = np.array(self.duals, dtype=np.float64)
            if duals.ndim != 1:
                raise ValueError(f"duals: expected shape (M,), got {duals.shape}")
            duals.flags.writeable = False
            object.__setattr__(self, "duals", duals)

    @property
    def horizon(self) -> int:
        """H, the number of plan steps."""
        return self.velocities.shape[0]


@runtime_checkable
class Planner(Protocol):
    """An MPC solver for SPEC §3. N humans, T_pred prediction steps, H plan steps."""

    def solve(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        predictions: np.ndarray,
        radii: np.ndarray,
        previous: Plan | None = None,
    ) -> Plan:
        """Plan from ``start`` (2,) toward ``goal`` (2,) around ``predictions`` (N, T_pred, 2).

        ``radii`` (T_pred,) are the conformal margins added to the collision distance at each
        prediction step; ``previous`` (a plan with the same H) adds the regularisation term and
        warm-starts the solve. Infeasibility is reported as ``status``, never raised.
        """
        ...

    def evade(
        self,
        start: np.ndarray,
        predictions: np.ndarray,
        radii: np.ndarray,
        continuation: np.ndarray | None = None,
    ) -> np.ndarray:
        """The safe fallback's motion (C+1, 2) when ``solve`` found no plan: the largest
        clearance from the predicted discs (with ``radii``) within the robot's limits over the
        C constrained steps; ``continuation`` (K, 2), the plan it would otherwise follow, is
        one candidate."""
        ...

    def clearance(
        self, positions: np.ndarray, predictions: np.ndarray, radii: np.ndarray
    ) -> np.ndarray:
        """Clearance (T_pred,) (m) of the motion ``positions`` (K, 2) from the predicted discs
        at tau = 1..T_pred: distance to the nearest human minus the collision distance and
        radii[tau - 1]."""
        ...
