"""MPC problem and solver parameters (SPEC §3).

Defaults are the SPEC's decisions: a 49-step plan at 0.25 s, goal / smoothness / regularisation
weights 1 / 5 / 0.5, robot and human radius 0.4, a box velocity limit of 1 m/s per axis, and
collision constraints on the first five plan steps only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["VELOCITY_LIMITS", "MpcConfig", "VelocityLimit"]

VelocityLimit = Literal["box", "norm"]
VELOCITY_LIMITS: tuple[str, ...] = ("box", "norm")


@dataclass(frozen=True, slots=True)
class MpcConfig:
    """Parameters of the MPC problem and of its SCP solution.

    Attributes
    ----------
    horizon : int
        H, the number of plan steps: positions p_0..p_H, velocities v_0..v_{H-1}.
    dt : float
        Plan step duration (s); p_{k+1} = p_k + v_k dt.
    w_goal, w_smooth, w_reg : float
        Weights of sum_k |p_k - g|^2, sum_k |v_{k+1} - v_k|^2 and sum_k |p_k - p_k^prev|^2.
    robot_radius, human_radius : float
        Disc radii (m); the collision distance at step tau is their sum plus radii[tau - 1].
    v_max : float
        Velocity limit (m/s).
    velocity_limit : {"box", "norm"}
        ``"box"``: |v_x|, |v_y| <= v_max (the authors' code). ``"norm"``: |v| <= v_max,
        enforced as the inscribed regular polygon with ``polygon_sides`` sides.
    polygon_sides : int
        Sides of the inscribed polygon for ``"norm"``; even (opposite faces pair into
        two-sided rows) and >= 16.
    n_collision_steps : int
        Collision constraints apply at plan steps tau = 1..n_collision_steps (the prediction
        steps used); predictions must have at least this many steps.
    collision_margin : float
        Metres added to every linearised collision row so that a QP solution accurate to the
        solver tolerance still satisfies the true constraint within ``feasibility_tol``.
    feasibility_tol : float
        Largest violation of the true (non-convex) constraints a "solved" plan may have.
    scp_tol : float
        SCP stops when no plan position moves more than this (m) between iterations.
    scp_max_iter : int
        Cap on SCP iterations (QP solves) per planning call.
    osqp_eps_abs, osqp_eps_rel : float
        OSQP termination tolerances.
    osqp_max_iter : int
        Cap on OSQP's ADMM iterations per QP.
    osqp_polishing : bool
        Refine each ADMM solution on its active set (exact up to rounding when it succeeds);
        it makes the SCP converge in fewer iterations and match the reference to ~1e-5 m.
    """

    horizon: int = 49
    dt: float = 0.25
    w_goal: float = 1.0
    w_smooth: float = 5.0
    w_reg: float = 0.5
    robot_radius: float = 0.4
    human_radius: float = 0.4
    v_max: float = 1.0
    velocity_limit: VelocityLimit = "box"
    polygon_sides: int = 16
    n_collision_steps: int = 5
    collision_margin: float = 2e-3
    feasibility_tol: float = 1e-4
    scp_tol: float = 1e-3
    scp_max_iter: int = 20
    osqp_eps_abs: float = 1e-4
    osqp_eps_rel: float = 1e-4
    osqp_max_iter: int = 4000
    osqp_polishing: bool = True

    def __post_init__(self) -> None:
        _check_int("horizon", self.horizon, 2)
        _check_int("n_collision_steps", self.n_collision_steps, 1)
        if self.n_collision_steps > self.horizon:
            raise ValueError(
                f"n_collision_steps: must be <= horizon ({self.horizon}), "
                f"got {self.n_collision_steps}"
            )
        _check_int("scp_max_iter", self.scp_max_iter, 1)
        _check_int("osqp_max_iter", self.osqp_max_iter, 1)
        _check_int("polygon_sides", self.polygon_sides, 16)
        if self.polygon_sides % 2:
            raise ValueError(f"polygon_sides: must be even, got {self.polygon_sides}")
        if not isinstance(self.osqp_polishing, bool):
            raise ValueError(f"osqp_polishing: must be True or False, got {self.osqp_polishing!r}")
        if self.velocity_limit not in VELOCITY_LIMITS:
            raise ValueError(
                f"velocity_limit: must be one of {VELOCITY_LIMITS}, got {self.velocity_limit!r}"
            )
        for name in ("dt", "w_goal", "v_max", "scp_tol", "feasibility_tol", "osqp_eps_abs"):
            _check_float(name, getattr(self, name), strictly_positive=True)
        for name in (
            "w_smooth",
            "w_reg",
            "robot_radius",
            "human_radius",
            "collision_margin",
            "osqp_eps_rel",
        ):
            _check_float(name, getattr(self, name), strictly_positive=False)


def _check_int(name: str, value: object, minimum: int) -> None:
    # bool is an int subclass; a flag where a count belongs is a config mistake.
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")


def _check_float(name: str, value: object, *, strictly_positive: bool) -> None:
    bound = "> 0" if strictly_positive else ">= 0"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number {bound}, got {value!r}")
    if value < 0 or (strictly_positive and value == 0):
        raise ValueError(f"{name}: must be {bound}, got {value!r}")
