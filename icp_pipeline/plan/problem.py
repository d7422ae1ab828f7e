"""Problem data of one MPC solve and the geometry both SCP planners share (SPEC §3).

Shapes: N humans, T_pred prediction steps, C = ``collision.n_collision_steps`` constrained plan
steps (tau = 1..C), H plan steps (positions p_0..p_H, velocities v_0..v_{H-1}), F velocity-limit
faces.

The velocity limit is written once as two-sided face rows |c_f . v| <= b for every face normal
c_f: the box is the two axes with b = v_max; the norm limit is the inscribed regular M-gon, whose
M faces pair into M / 2 two-sided rows with b = v_max cos(pi / M).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from icp_pipeline.plan import kernels
from icp_pipeline.plan.config import MotionLimits, MpcConfig
from icp_pipeline.plan.plan import Plan

__all__ = [
    "Problem",
    "escape_candidates",
    "escape_guess",
    "finish",
    "infeasible_plan",
    "linearise",
    "make_problem",
    "path_guess",
    "search_guess",
    "stationary_guess",
    "step_gaps",
    "straight_line_guess",
    "velocity_faces",
    "worst_gaps",
]

# Headings tried by ``escape_guess`` (every 11.25 degrees).
_ESCAPE_DIRECTIONS = 32
_NO_PREVIOUS = np.empty((0, 2))


@dataclass(frozen=True, slots=True)
class Problem:
    """Validated inputs of one solve.

    Attributes
    ----------
    start, goal : ndarray, shape (2,)
    obstacles : ndarray, shape (N, C, 2)
        Predicted human centres at plan steps tau = 1..C.
    clearance : ndarray, shape (C,)
        Required centre distance robot_radius + human_radius + radii[tau - 1]; may hold +inf.
    previous : ndarray, shape (H+1, 2), or None
        Positions of the plan to regularise toward (and to warm-start from).
    previous_duals : ndarray, shape (M,), or None
        That plan's QP duals (``Plan.duals``), to warm-start an iterative QP solver.
    unbounded : bool
        True when an infinite radius applies to some human: no plan can satisfy it.
    """

    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    clearance: np.ndarray
    previous: np.ndarray | None
    previous_duals: np.ndarray | None
    unbounded: bool = False

    @property
    def n_humans(self) -> int:
        return self.obstacles.shape[0]


def make_problem(
    config: MpcConfig,
    start: np.ndarray,
    goal: np.ndarray,
    predictions: np.ndarray,
    radii: np.ndarray,
    previous: Plan | None,
) -> Problem:
    """Validate the arguments of ``Planner.solve`` and gather them as a ``Problem``.

    Parameters
    ----------
    start, goal : array_like, shape (2,)
    predictions : array_like, shape (N, T_pred, 2), T_pred >= C
    radii : array_like, shape (T_pred,), each >= 0 (+inf allowed; NaN is not)
    previous : Plan with H = config.horizon, or None

    Raises
    ------
    ValueError
        Naming the argument whose shape or values are wrong.
    """
    start_arr = _finite_array("start", start, (2,))
    goal_arr = _finite_array("goal", goal, (2,))
    pred = _as_float64("predictions", predictions)
    n_steps = config.collision.n_collision_steps
    if pred.ndim != 3 or pred.shape[2] != 2 or pred.shape[1] < n_steps:
        raise ValueError(
            f"predictions: expected shape (N, T_pred, 2) with T_pred >= {n_steps}, got {pred.shape}"
        )
    if not kernels.all_finite(pred.reshape(-1)):
        raise ValueError("predictions: must be finite")
    rad = _as_float64("radii", radii)
    if rad.shape != (pred.shape[1],):
        raise ValueError(
            f"radii: expected shape (T_pred,) = ({pred.shape[1]},) to match predictions, "
            f"got {rad.shape}"
        )
    # +inf is a legitimate conformal radius (undersized / adaptive CP); it means infeasible.
    if not kernels.all_nonnegative(rad):
        raise ValueError(f"radii: must be >= 0 (+inf allowed), got {rad}")
    prev = duals = None
    if previous is not None:
        if not isinstance(previous, Plan):
            raise ValueError(f"previous: expected a Plan or None, got {type(previous).__name__}")
        if previous.horizon != config.horizon:
            raise ValueError(
                f"previous: expected a plan with horizon {config.horizon}, got {previous.horizon}"
            )
        if not kernels.all_finite(previous.positions.reshape(-1)):
            raise ValueError("previous: positions must be finite")
        prev, duals = previous.positions, previous.duals
    clearance = config.collision.distance + rad[:n_steps]
    obstacles = pred[:, :n_steps].copy()
    unbounded = obstacles.shape[0] > 0 and not kernels.all_finite(clearance)
    return Problem(start_arr, goal_arr, obstacles, clearance, prev, duals, unbounded)


def velocity_faces(config: MpcConfig) -> tuple[np.ndarray, float]:
    """Face normals (F, 2) (read-only) and bound b of the velocity limit |c_f . v| <= b."""
    return _faces(config.limits)


@functools.lru_cache(maxsize=64)
def _faces(limits: MotionLimits) -> tuple[np.ndarray, float]:
    if limits.velocity_limit == "box":
        faces = np.eye(2)
        faces.flags.writeable = False
        return faces, limits.v_max
    sides = limits.polygon_sides
    # Inscribed M-gon: vertices on the circle at 2 pi j / M, faces normal at (2j + 1) pi / M.
    angles = (2 * np.arange(sides // 2) + 1) * math.pi / sides
    faces = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    faces.flags.writeable = False
    return faces, limits.v_max * math.cos(math.pi / sides)


def _top_speeds(directions: np.ndarray, config: MpcConfig) -> np.ndarray:
    """Largest speed (K,) allowed by the velocity limit along unit directions (K, 2)."""
    faces, bound = velocity_faces(config)
    return bound / np.max(np.abs(directions @ faces.T), axis=1)


def _toward_goal(problem: Problem, config: MpcConfig, positions: np.ndarray, first: int) -> None:
    """Fill positions[first + 1:] (of (H+1, 2)) moving straight from positions[first] toward
    the goal at the top speed the limit allows along that line, stopping on the goal."""
    here = positions[first]
    offset = problem.goal - here
    distance = float(np.linalg.norm(offset))
    if distance == 0.0:
        positions[first + 1 :] = here
        return
    direction = offset / distance
    speed = float(_top_speeds(direction[None], config)[0])
    steps = np.arange(1, config.horizon + 1 - first)
    travelled = np.minimum(steps * (config.dt * speed), distance)
    positions[first + 1 :] = here + travelled[:, None] * direction


def straight_line_guess(problem: Problem, config: MpcConfig) -> np.ndarray:
    """Positions (H+1, 2) moving straight at v_max toward the goal and stopping on it."""
    offset = problem.goal - problem.start
    distance = float(np.linalg.norm(offset))
    if distance == 0.0:
        return stationary_guess(problem, config)
    speed = np.arange(config.horizon + 1) * config.dt * config.limits.v_max
    travelled = np.minimum(speed, distance)
    return problem.start + travelled[:, None] * (offset / distance)


def stationary_guess(problem: Problem, config: MpcConfig) -> np.ndarray:
    """Positions (H+1, 2) all at the start (velocities zero)."""
    return np.repeat(problem.start[None, :], config.horizon + 1, axis=0)


def escape_candidates(problem: Problem, config: MpcConfig) -> np.ndarray:
    """Constant-velocity motions, positions (K, H+1, 2): standing still (k = 0), or moving for
    the C constrained steps at full or half the limit speed in one of ``_ESCAPE_DIRECTIONS``
    directions and then stopping."""
    angles = 2.0 * math.pi * np.arange(_ESCAPE_DIRECTIONS) / _ESCAPE_DIRECTIONS
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    top_speed = _top_speeds(directions, config)
    speeds = np.concatenate([[0.0], top_speed, 0.5 * top_speed])
    velocities = speeds[:, None] * np.concatenate([directions[:1], directions, directions])
    n_steps = problem.clearance.shape[0]
    moving = np.minimum(np.arange(config.horizon + 1), n_steps) * config.dt
    return problem.start + moving[None, :, None] * velocities[:, None, :]


def step_gaps(points: np.ndarray, humans: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Clearance per step (K, T): min_i |p_tau - x_i^tau| - distance[tau] of points (K, T, 2)
    from humans (N, T, 2) (N >= 1), distance (T,) the required centre distance."""
    gaps = np.linalg.norm(points[:, None] - humans[None], axis=-1)  # (K, N, T)
    return np.min(gaps, axis=1) - distance


def worst_gaps(paths: np.ndarray, problem: Problem) -> np.ndarray:
    """Clearance min_{i, tau} |p_tau - x_i^tau| - d_tau (K,) of paths (K, >= C+1, 2); +inf
    without humans."""
    if problem.n_humans == 0:
        return np.full(paths.shape[0], np.inf)
    n_steps = problem.clearance.shape[0]
    points = paths[:, 1 : n_steps + 1]  # (K, C, 2)
    return np.min(step_gaps(points, problem.obstacles, problem.clearance), axis=1)


def escape_guess(problem: Problem, config: MpcConfig) -> np.ndarray | None:
    """A restart point for SCP: the best constant-velocity escape, positions (H+1, 2), or None.

    A plan that satisfies the true collision constraints (with the margin) also satisfies its
    own tangent half-planes, so linearising there gives a feasible QP. Among the
    ``escape_candidates`` that clear every disc by the margin, the one whose p_C ends nearest
    the goal wins. None when no candidate does.
    """
    guesses = escape_candidates(problem, config)  # (K, H+1, 2)
    if problem.n_humans == 0:
        return guesses[0]
    feasible = worst_gaps(guesses, problem) - config.collision.margin >= 0.0
    if not np.any(feasible):
        return None
    n_steps = problem.clearance.shape[0]
    progress = np.linalg.norm(guesses[:, n_steps] - problem.goal, axis=1)
    return guesses[int(np.argmin(np.where(feasible, progress, np.inf)))]


def search_guess(problem: Problem, config: MpcConfig) -> tuple[np.ndarray, float]:
    """A restart point for SCP found by search: (positions (H+1, 2), clearance (m)).

    ``kernels.clearance_search`` searches a grid of ``solver.search_cell`` metres for p_1..p_C,
    moving at most the largest axis-aligned square of displacements the velocity limit allows
    per step, for the path with the largest clearance (smallest distance beyond the collision
    distance, over humans and steps); among the paths clear by twice the collision margin it
    takes the one ending nearest the goal. The plan then heads straight for the goal. Unlike
    an escape it can weave between humans. A clearance >= 0 means the guess meets the true
    constraints; < 0 that no grid path does (a gap thinner than about a cell may remain).
    """
    steps = problem.clearance.shape[0]
    if problem.n_humans == 0:
        return stationary_guess(problem, config), math.inf
    faces, bound = velocity_faces(config)
    half_side = config.dt * bound / float(np.max(np.abs(faces).sum(axis=1)))
    path = np.empty((steps + 1, 2))
    reached = kernels.clearance_search(
        problem.start,
        problem.goal,
        problem.obstacles,
        problem.clearance,
        half_side,
        config.solver.search_cell,
        2.0 * config.collision.margin,
        path,
    )
    return path_guess(problem, config, path), float(reached)


def path_guess(problem: Problem, config: MpcConfig, path: np.ndarray) -> np.ndarray:
    """Positions (H+1, 2): the path p_0..p_C (C+1, 2), then straight on toward the goal at
    the top speed the velocity limit allows along that line, stopping on the goal."""
    steps = path.shape[0] - 1
    positions = np.empty((config.horizon + 1, 2))
    positions[: steps + 1] = path
    _toward_goal(problem, config, positions, steps)
    return positions


def linearise(
    positions: np.ndarray, problem: Problem, margin: float, normals: np.ndarray, lower: np.ndarray
) -> None:
    """Tangent half-planes of the collision discs at the iterate, written in place.

    Each constraint |p_tau - x_i^tau| >= d_tau becomes n . p_tau >= n . x_i^tau + d_tau + margin
    with n the unit direction from x_i^tau to the iterate's p_tau. The half-plane lies outside
    the disc, so a point satisfying it satisfies the true constraint (conservative).

    Parameters
    ----------
    positions : ndarray, shape (H+1, 2)
        The linearisation point.
    problem : Problem
    margin : float
        Tightening (m) that absorbs the QP solver's tolerance.
    normals : ndarray, shape (N, C, 2)
        Written with the unit normals.
    lower : ndarray, shape (N, C)
        Written with the lower bounds.
    """
    kernels.linearise(
        positions, problem.obstacles, problem.clearance, problem.start, margin, normals, lower
    )


def finish(
    iterate: np.ndarray, problem: Problem, config: MpcConfig
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Re-derive exact dynamics from a QP solution and measure the result.

    Velocities are the position differences scaled into the velocity limit (they exceed it only
    by the QP tolerance); positions are re-integrated from p_0 so that p_{k+1} = p_k + v_k dt
    holds to rounding.

    Parameters
    ----------
    iterate : ndarray, shape (H+1, 2)

    Returns
    -------
    positions : ndarray, shape (H+1, 2)
    velocities : ndarray, shape (H, 2)
    violation : float
        Largest violation (>= 0) of the true constraints: start, dynamics, the velocity limit
        (the box, or |v| <= v_max for "norm"), collision distances.
    cost : float
        SPEC §3 cost of the plan; the regularisation term only when ``problem.previous`` is set.
    """
    faces, bound = velocity_faces(config)
    positions = np.empty((config.horizon + 1, 2))
    velocities = np.empty((config.horizon, 2))
    weights = config.weights
    violation, cost = kernels.finish(
        iterate,
        faces,
        bound,
        config.limits.velocity_limit == "box",
        config.limits.v_max,
        config.dt,
        problem.start,
        problem.goal,
        problem.obstacles,
        problem.clearance,
        problem.previous if problem.previous is not None else _NO_PREVIOUS,
        np.array([weights.w_goal, weights.w_smooth, weights.w_reg]),
        positions,
        velocities,
    )
    return positions, velocities, violation, cost


def infeasible_plan(
    problem: Problem, config: MpcConfig, iterations: int, solve_time: float
) -> Plan:
    """The ``"infeasible"`` result: stationary at the start, zero velocities, cost +inf."""
    return Plan(
        status="infeasible",
        positions=stationary_guess(problem, config),
        velocities=np.zeros((config.horizon, 2)),
        cost=math.inf,
        iterations=iterations,
        solve_time=solve_time,
    )


def _as_float64(name: str, value: object) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: expected a float array, got {type(value).__name__}") from error


def _finite_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    array = _as_float64(name, value)
    if array.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {array.shape}")
    if not kernels.all_finite(array.reshape(-1)):
        raise ValueError(f"{name}: must be finite, got {array}")
    return array.copy()
