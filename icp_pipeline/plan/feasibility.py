"""Feasibility phase of the SCP planners: push the first plan steps out of the collision discs.

Shapes: N humans, C constrained plan steps (tau = 1..C), F velocity-limit faces.

Only p_1..p_C carry the non-convex constraints |p_tau - x_i^tau| >= d_tau. Their clearance
(slack) sigma(p) = min_{i, tau} |p_tau - x_i^tau| - d_tau is maximised by sequential convex
programming: at the iterate p^k, each disc is replaced by its tangent half-plane (as in the cost
phase) and the QP

    maximise  s - (w / 2) |p - p^k|^2
    s.t.      n_{i,tau} . p_tau - s >= n_{i,tau} . x_i^tau + d_tau,   s <= cap,
              |c_f . (p_tau - p_{tau-1})| <= b dt,   p_0 = start

is solved with OSQP. The half-planes are conservative, so the true slack of the new iterate is
at least the QP's s, which is at least sigma(p^k) (p^k itself is feasible for the QP): the
slack never decreases. The proximal term keeps the steps where the linearisation is accurate.
The phase stops once the slack reaches ``cap`` or stops improving.
"""

from __future__ import annotations

import math

import numpy as np
import osqp
import scipy.sparse as sp

from icp_pipeline.plan import kernels
from icp_pipeline.plan.config import MpcConfig
from icp_pipeline.plan.problem import Problem, velocity_faces, worst_gaps

__all__ = ["SlackMaximiser", "slack"]

_ACCEPTED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_INFINITY = osqp.constant("OSQP_INFTY")
_RHO = 0.1
# Proximal weight w (1 / m^2): a unit gain of slack is worth a 1/sqrt(w) m step at most.
_PROXIMAL = 10.0
_MAX_ITER = 40
# Smallest slack gain (m) per iteration that counts as progress.
_PROGRESS = 1e-7


def slack(path: np.ndarray, problem: Problem) -> float:
    """True clearance min_{i, tau} |p_tau - x_i^tau| - d_tau of path (C+1, 2) (p_0..p_C)."""
    return float(worst_gaps(path[None], problem)[0])


class SlackMaximiser:
    """The slack-maximising QP for N humans, set up once and re-solved with new data."""

    def __init__(self, config: MpcConfig, n_humans: int) -> None:
        steps = config.collision.n_collision_steps
        self._steps = steps
        self._n_humans = n_humans
        self._faces, bound = velocity_faces(config)
        self._half_width = bound * config.dt
        n_points = 2 * steps
        # Variables z = (p_1x, p_1y, ..., p_Cx, p_Cy, s).
        hessian = sp.diags(np.concatenate([np.full(n_points, _PROXIMAL), [0.0]]), format="csc")
        first = sp.diags([-1.0, 1.0], [0, 1], shape=(steps, steps + 1)).tocsc()[:, 1:]
        velocity_rows = sp.hstack(
            [sp.kron(first, self._faces), sp.csc_matrix((steps * len(self._faces), 1))]
        )
        self._n_velocity_rows = velocity_rows.shape[0]
        pick = sp.kron(sp.eye(steps), np.full((1, 2), math.sqrt(0.5)))
        collision_rows = sp.hstack(
            [sp.kron(np.ones((n_humans, 1)), pick), -np.ones((n_humans * steps, 1))]
        )
        cap_row = sp.csc_matrix(([1.0], ([0], [n_points])), shape=(1, n_points + 1))
        constraints = sp.vstack([velocity_rows, collision_rows, cap_row], format="csc")
        constraints.sort_indices()
        # CSC slots of the collision normals, in normals.ravel() order (row, then column).
        first_row, last_row = self._n_velocity_rows, self._n_velocity_rows + n_humans * steps
        rows = constraints.indices
        columns = np.repeat(np.arange(n_points + 1), np.diff(constraints.indptr))
        slots = np.flatnonzero((rows >= first_row) & (rows < last_row) & (columns < n_points))
        self._slots = slots[np.lexsort((columns[slots], rows[slots]))]
        n_rows = constraints.shape[0]
        self._l = np.full(n_rows, -_INFINITY)
        self._u = np.full(n_rows, _INFINITY)
        self._q = np.zeros(n_points + 1)
        self._q[-1] = -1.0
        self._normals = np.empty((n_humans, steps, 2))
        self._lower = np.empty((n_humans, steps))
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.triu(hessian, format="csc"),
            self._q,
            constraints,
            self._l,
            self._u,
            verbose=False,
            eps_abs=1e-7,
            eps_rel=1e-7,
            max_iter=20000,
            polishing=True,
            warm_starting=True,
            rho=_RHO,
            scaling=0,
        )

    def maximise(self, problem: Problem, path: np.ndarray, cap: float) -> tuple[np.ndarray, float]:
        """Raise the slack of path (C+1, 2) (p_0 = start) toward ``cap`` (m).

        Returns the best path (C+1, 2) found and its true slack (possibly still < 0).
        """
        steps = self._steps
        n_velocity = self._n_velocity_rows
        # Rows tau F + f bound c_f . (p_tau - p_{tau-1}); for tau = 1 the start shifts them.
        shift = self._faces @ problem.start
        self._l[:n_velocity] = -self._half_width
        self._u[:n_velocity] = self._half_width
        self._l[: shift.size] += shift
        self._u[: shift.size] += shift
        self._u[-1] = cap
        best = np.array(path, dtype=np.float64)
        best_slack = slack(best, problem)
        for _ in range(_MAX_ITER):
            if best_slack >= cap:
                break
            kernels.linearise(
                best,
                problem.obstacles,
                problem.clearance,
                problem.start,
                0.0,
                self._normals,
                self._lower,
            )
            self._l[n_velocity:-1] = self._lower.ravel()
            self._q[:-1] = -_PROXIMAL * best[1:].ravel()
            if self._slots.size:
                self._solver.update(Ax=self._normals.ravel(), Ax_idx=self._slots)
            self._solver.update(q=self._q, l=self._l, u=self._u)
            self._solver.update_settings(rho=_RHO)
            x0 = np.concatenate([best[1:].ravel(), [best_slack]])
            self._solver.warm_start(x=x0, y=np.zeros(self._l.size))
            result = self._solver.solve(raise_error=False)
            if result.info.status_val not in _ACCEPTED:
                break
            candidate = np.vstack([problem.start, result.x[:-1].reshape(steps, 2)])
            # Keep every step inside the limit exactly (the QP meets it to its tolerance).
            candidate = _clip_steps(candidate, self._faces, self._half_width)
            gained = slack(candidate, problem)
            if gained <= best_slack + _PROGRESS:
                if gained > best_slack:
                    best, best_slack = candidate, gained
                break
            best, best_slack = candidate, gained
        return best, best_slack


def _clip_steps(path: np.ndarray, faces: np.ndarray, half_width: float) -> np.ndarray:
    """Scale each step of path (C+1, 2) into |c_f . step| <= half_width and re-integrate."""
    steps = np.diff(path, axis=0)
    load = np.max(np.abs(steps @ faces.T), axis=1) / half_width
    steps = steps / np.maximum(load, 1.0)[:, None]
    return np.vstack([path[:1], path[0] + np.cumsum(steps, axis=0)])
