"""The sequential convex programming loop shared by the OSQP planner and the cvxpy reference.

Shapes: N humans, C constrained plan steps, H plan steps.

Each iteration linearises the collision discs at the current iterate (tangent half-planes, see
``problem.linearise``) and solves the resulting convex QP. Because the half-planes are
conservative and every iterate after the first is feasible for the next QP, the cost decreases
monotonically and every accepted iterate satisfies the true constraints up to solver tolerance.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Protocol

import numpy as np

from icp_pipeline.plan.config import MpcConfig
from icp_pipeline.plan.feasibility import SlackMaximiser
from icp_pipeline.plan.plan import Plan
from icp_pipeline.plan.problem import (
    Problem,
    escape_candidates,
    escape_guess,
    finish,
    infeasible_plan,
    linearise,
    make_problem,
    path_guess,
    search_guess,
    step_gaps,
    straight_line_guess,
    worst_gaps,
)

__all__ = ["ConvexSubproblem", "ScpPlanner", "run_scp"]


class ConvexSubproblem(Protocol):
    """One QP backend, bound to a ``Problem`` (start, goal, previous plan) before solving."""

    def bind(self, problem: Problem) -> None:
        """Take the problem's start, goal and previous plan into the QP data."""
        ...

    def solve(
        self,
        normals: np.ndarray,
        lower: np.ndarray,
        point: np.ndarray,
        fresh: bool,
        rough: bool = False,
    ) -> np.ndarray | None:
        """Solve the QP with collision rows ``normals . p_tau >= lower``.

        Parameters
        ----------
        normals : ndarray, shape (N, C, 2)
        lower : ndarray, shape (N, C)
        point : ndarray, shape (H+1, 2)
            The linearisation point.
        fresh : bool
            True for the first QP from an initial guess: an iterative solver then restarts
            from ``point``; otherwise it may continue from its previous QP of this run.
        rough : bool
            True when the solution only serves as the next linearisation point: an iterative
            solver may stop at a looser tolerance (``solver.osqp_eps_rough``).

        Returns
        -------
        ndarray, shape (H+1, 2), or None
            The QP's positions, or None when the QP is infeasible or the solver failed.
        """
        ...

    def duals(self) -> np.ndarray | None:
        """Dual variables (M,) of the last solved QP, for ``Plan.duals``; None if unavailable."""
        ...


class ScpPlanner:
    """The Planner of SPEC §3 over one QP backend: validates the problem, keeps one backend
    subproblem per (number of humans, regularised or not), runs the SCP loop. Subclasses name
    the backend in ``subproblem`` (a class taking (config, n_humans, regularised))."""

    subproblem: type

    def __init__(self, config: MpcConfig | None = None) -> None:
        self.config = config if config is not None else MpcConfig()
        self._qps: dict[tuple[int, bool], ConvexSubproblem] = {}
        self._maximisers: dict[int, SlackMaximiser] = {}

    def solve(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        predictions: np.ndarray,
        radii: np.ndarray,
        previous: Plan | None = None,
    ) -> Plan:
        """Plan from ``start`` toward ``goal`` around the predicted humans.

        Parameters
        ----------
        start, goal : ndarray, shape (2,)
        predictions : ndarray, shape (N, T_pred, 2)
            ``predictions[i, tau - 1]`` is human i's predicted position at t + tau.
        radii : ndarray, shape (T_pred,)
            Conformal margins per prediction step, >= 0. Only steps 1..n_collision_steps are
            constrained; +inf there makes the problem infeasible (when N > 0).
        previous : Plan, optional
            Plan of the same H to regularise toward and warm-start from.

        Returns
        -------
        Plan
            ``status`` is "solved", "max_iter" or "infeasible"; never raises for infeasibility.

        Raises
        ------
        ValueError
            On a wrong shape, a negative or NaN radius, or non-finite positions.
        """
        started = time.perf_counter()
        problem = make_problem(self.config, start, goal, predictions, radii, previous)
        key = (problem.n_humans, problem.previous is not None)
        if key not in self._qps:
            self._qps[key] = self.subproblem(self.config, *key)
        qp = self._qps[key]
        qp.bind(problem)
        return run_scp(qp, problem, self.config, started, lambda: self._maximiser(key[0]))

    def evade(
        self,
        start: np.ndarray,
        predictions: np.ndarray,
        radii: np.ndarray,
        continuation: np.ndarray | None = None,
    ) -> np.ndarray:
        """The safe fallback's motion when no plan is feasible: positions (C+1, 2), p_0 = start.

        It maximises the clearance min_{i, tau} |p_tau - x_i^tau| - (d + radii[tau - 1]) over
        the C constrained steps within the velocity limit (``SlackMaximiser``), from the best
        of standing still, the constant-velocity escapes, the grid search's path of largest
        clearance (``search_guess`` toward the start) and ``continuation`` (K >= 1, 2), the
        plan the robot would otherwise follow from ``start``; it stops once the clearance
        reaches the collision distance d (room enough; farther flight costs progress). An
        infinite radius, which no motion clears, counts as the largest finite one (0 if none).
        Shapes as in ``solve``; the goal plays no part.
        """
        radii = np.asarray(radii, dtype=np.float64)
        finite = np.isfinite(radii)
        radii = np.where(finite, radii, np.max(radii[finite], initial=0.0))
        problem = make_problem(self.config, start, start, predictions, radii, None)
        steps = problem.clearance.shape[0]
        candidates = escape_candidates(problem, self.config)[:, : steps + 1]  # (K, C+1, 2)
        if problem.n_humans:
            searched = search_guess(problem, self.config)[0][: steps + 1]
            candidates = np.concatenate([candidates, searched[None]])
        if continuation is not None:
            path = np.asarray(continuation, dtype=np.float64)[: steps + 1]
            # a plan shorter than C steps stands still at its end, as the cache does
            path = np.vstack([path, np.repeat(path[-1:], steps + 1 - path.shape[0], axis=0)])
            path[0] = problem.start
            candidates = np.concatenate([candidates, path[None]])
        best = candidates[int(np.argmax(worst_gaps(candidates, problem)))]
        if problem.n_humans == 0:
            return best
        distance = self.config.collision.distance
        return self._maximiser(problem.n_humans).maximise(problem, best, distance)[0]

    def clearance(
        self, positions: np.ndarray, predictions: np.ndarray, radii: np.ndarray
    ) -> np.ndarray:
        """Clearance (T_pred,) of the motion positions (K, 2) (p_0 first, standing still after
        its end) at tau = 1..T_pred: min_i |p_tau - x_i^tau| - (d + radii[tau - 1]) (m),
        negative inside a predicted disc; +inf without humans."""
        t_pred = predictions.shape[1]
        if predictions.shape[0] == 0:
            return np.full(t_pred, np.inf)
        at = np.minimum(np.arange(1, t_pred + 1), positions.shape[0] - 1)
        required = self.config.collision.distance + np.asarray(radii, dtype=np.float64)
        return step_gaps(positions[at][None], predictions, required)[0]

    def _maximiser(self, n_humans: int) -> SlackMaximiser:
        """The feasibility phase's QP for N humans, set up on first use."""
        if n_humans not in self._maximisers:
            self._maximisers[n_humans] = SlackMaximiser(self.config, n_humans)
        return self._maximisers[n_humans]


def run_scp(
    qp: ConvexSubproblem,
    problem: Problem,
    config: MpcConfig,
    started: float,
    maximiser: Callable[[], SlackMaximiser] | None = None,
) -> Plan:
    """Run SCP to convergence and return the checked plan.

    The first linearisation point is the previous plan when given, else the straight line to
    the goal. If that attempt yields no plan satisfying the true constraints (its first QP is
    infeasible: a line through the crowd, or a previous plan threading a gap too narrow for
    larger radii), SCP restarts from points that clear every predicted disc, so that their
    first QP is feasible (a point clear of a disc meets its own tangent half-plane), each
    tried only when the attempts before failed and when its setting in ``config.solver`` is on:

    1. ``escape_guess``: the best constant-velocity escape (cheap);
    2. ``search_guess``: a path found by a grid search, which weaves between humans, when
       it clears every disc by twice the margin;
    3. otherwise a feasibility phase for gaps thinner than that or than the grid: the grid
       path of largest clearance, if it cuts the discs by at most two cells, pushed out of
       them by ``feasibility.SlackMaximiser``; SCP then runs with the collision margin
       shrunk to half the clearance reached (at most the margin).

    "infeasible" means every attempt failed; the iteration cap counts the QPs of all attempts.

    Parameters
    ----------
    qp : ConvexSubproblem
        Bound to ``problem``.
    problem : Problem
    config : MpcConfig
    started : float
        ``time.perf_counter()`` at the start of the solve call, for ``Plan.solve_time``.
    maximiser : callable, optional
        Returns the ``SlackMaximiser`` for this crowd size (called only when the feasibility
        phase runs); without it the phase is skipped.
    """
    if problem.unbounded:
        return infeasible_plan(problem, config, 0, time.perf_counter() - started)
    solver = config.solver
    normals = np.empty(problem.obstacles.shape)
    lower = np.empty(problem.obstacles.shape[:2])
    iterations = 0
    for guess, margin in _attempts(problem, config, maximiser):
        current, accepted, converged = guess, 0, False
        # From a guess that is not a previous plan the first QP lands far from the optimum:
        # it is solved roughly, and the plan returned always comes from a full-accuracy QP.
        rough = guess is not problem.previous and problem.n_humans > 0
        exact = False  # ``current`` is the solution of a full-accuracy QP
        while iterations < solver.scp_max_iter:
            linearise(current, problem, margin, normals, lower)
            solution = qp.solve(normals, lower, current, accepted == 0, rough)
            iterations += 1
            if solution is None:
                break
            accepted += 1
            moved = float(np.max(np.abs(solution - current)))
            current, exact = solution, not rough
            # Without humans the QP is the whole problem: one solve is exact.
            if (moved < solver.scp_tol and exact) or problem.n_humans == 0:
                converged = True
                break
            rough = False
        if exact:
            positions, velocities, violation, cost = finish(current, problem, config)
            if violation <= solver.feasibility_tol:
                return Plan(
                    status="solved" if converged else "max_iter",
                    positions=positions,
                    velocities=velocities,
                    cost=cost,
                    iterations=iterations,
                    solve_time=time.perf_counter() - started,
                    duals=qp.duals(),
                )
        if iterations >= solver.scp_max_iter:
            break
    return infeasible_plan(problem, config, iterations, time.perf_counter() - started)


def _attempts(
    problem: Problem, config: MpcConfig, maximiser: Callable[[], SlackMaximiser] | None
) -> Iterator[tuple[np.ndarray, float]]:
    """(initial guess (H+1, 2), collision margin) of each SCP attempt, computed on demand."""
    solver, margin = config.solver, config.collision.margin
    first = problem.previous
    yield (first if first is not None else straight_line_guess(problem, config)), margin
    if problem.n_humans == 0:
        return
    if solver.escape_restart:
        escape = escape_guess(problem, config)
        if escape is not None:
            yield escape, margin
    if not solver.search_restart:
        return
    guess, reached = search_guess(problem, config)
    if reached >= 2.0 * margin:
        yield guess, margin
        return
    # Thin gaps: the grid path of largest clearance, if within two cells of clearing every
    # disc, pushed out of them by the feasibility phase.
    if maximiser is None or reached < -2.0 * solver.search_cell:
        return
    steps = problem.clearance.shape[0]
    path, reached = maximiser().maximise(problem, guess[: steps + 1], 2.0 * margin)
    if reached >= 0.0:
        yield path_guess(problem, config, path), min(margin, 0.5 * reached)
