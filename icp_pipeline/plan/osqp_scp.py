"""SCP MPC with OSQP: QP structure built once per crowd size, only its numbers updated.

Shapes: N humans, T_pred prediction steps, C constrained plan steps, H plan steps, F velocity
faces, M = HF + NC QP rows.

Decision variables are the positions p_1..p_H only, interleaved as x = (p_1x, p_1y, ...,
p_Hx, p_Hy), shape (2H,); p_0 = start is eliminated and velocities are the differences
(p_{k+1} - p_k) / dt. Compared with optimising velocities (positions = start + cumsum), this
keeps P banded (the cumulative sum makes it dense) and each collision row down to two entries:
an ADMM iteration measured ~3x cheaper here at the same iteration counts. Keeping p_0 as a
variable pinned by an equality row cost ~25 % more ADMM iterations.

QP (OSQP form: minimise 1/2 x'Px + q'x subject to l <= Ax <= u):
- P = 2 (w_goal I + (w_smooth / dt^2) D2'D2 [+ w_reg I]), D2 the second difference on
  p_1..p_H with p_0 fixed. Fixed per solver.
- q = 2 (w_smooth / dt^2) D2'd2 start - 2 w_goal g [- 2 w_reg p^prev]: updated per solve.
- Rows 0..HF-1: velocity faces |c_f . (p_{k+1} - p_k)| <= b dt (k = 0 moves start into l, u).
- Rows HF..M-1: collision half-planes n_{i,tau} . p_tau >= lower_{i,tau}; the normals are
  entries of A, updated every SCP iteration (a partial update of those entries only).

Speed and accuracy: OSQP at eps 1e-4 with polishing (solutions exact on their active set, so
SCP converges in few iterations and matches the reference to ~1e-5 m); the first QP from a
guess that is not a previous plan (the straight line, a restart) only yields the next
linearisation point and stops at ``solver.osqp_eps_rough``. A solve regularised to a previous
plan starts from that plan's positions and duals (``Plan.duals``); when the unconstrained
minimiser -P^-1 q (one banded Cholesky solve per call, compiled) meets every row, it is the
QP's solution and OSQP is skipped. The compiled OSQP solver is driven directly (update, warm
start, solve): the Python wrapper's copies and bookkeeping cost as much as a warm QP's ADMM
iterations. Linearisation, row checks, rollout and the feasibility check are numba kernels
(``plan.kernels``).
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg import cholesky_banded

from icp_pipeline.plan import kernels
from icp_pipeline.plan.config import MpcConfig
from icp_pipeline.plan.problem import Problem, velocity_faces
from icp_pipeline.plan.scp import ScpPlanner

__all__ = ["ScpOsqpPlanner"]

_ACCEPTED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_INFINITY = osqp.constant("OSQP_INFTY")
# OSQP's default initial rho; reset every solve so a result does not depend on earlier calls.
_RHO = 0.1
# Half-bandwidth of P in the interleaved layout: second differences reach two points (4 entries).
_BANDS = 4


class _OsqpSubproblem:
    """The fixed-sparsity QP for N humans and one regularisation setting."""

    def __init__(self, config: MpcConfig, n_humans: int, regularised: bool) -> None:
        horizon, dt, steps = config.horizon, config.dt, config.collision.n_collision_steps
        self._horizon = horizon
        self._faces, bound = velocity_faces(config)
        self._half_width = bound * dt
        eye2 = sp.identity(2, format="csc")

        # Cost. D2 maps one axis of p_0..p_H to its H-1 second differences; column 0 (p_0 =
        # start) moves into q.
        second = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(horizon - 1, horizon + 1))
        second = second.tocsc()
        d2_free, d2_start = second[:, 1:], second[:, :1]
        smooth = 2.0 * config.weights.w_smooth / dt**2
        diagonal = 2.0 * (config.weights.w_goal + (config.weights.w_reg if regularised else 0.0))
        hessian = smooth * sp.kron(d2_free.T @ d2_free, eye2) + diagonal * sp.identity(2 * horizon)
        # Banded Cholesky factor of P, for the unconstrained minimiser -P^-1 q.
        dense = hessian.toarray()
        upper = np.zeros((_BANDS + 1, 2 * horizon))
        for offset in range(_BANDS + 1):
            upper[_BANDS - offset, offset:] = np.diagonal(dense, offset)
        self._cholesky = cholesky_banded(upper)
        self._free = np.zeros((horizon + 1, 2))
        self._rhs = np.zeros(2 * horizon)
        self._q_start = smooth * sp.kron(d2_free.T @ d2_start, eye2).toarray()  # (2H, 2)
        self._w_goal2 = 2.0 * config.weights.w_goal
        self._w_reg2 = 2.0 * config.weights.w_reg if regularised else 0.0

        # Velocity rows k F + f: c_f . (p_{k+1} - p_k), from D1 (first differences) with the
        # p_0 column dropped (its term shifts the k = 0 bounds in ``bind``).
        first = sp.diags([-1.0, 1.0], [0, 1], shape=(horizon, horizon + 1)).tocsc()[:, 1:]
        velocity_rows = sp.kron(first, self._faces)
        self._n_velocity_rows = velocity_rows.shape[0]
        # Collision rows i C + (tau - 1): n . p_tau, with placeholder normals (every solve
        # overwrites them).
        pick_step = sp.kron(sp.eye(steps, horizon), np.full((1, 2), np.sqrt(0.5)))
        collision_rows = sp.kron(np.ones((n_humans, 1)), pick_step)
        constraints = sp.vstack([velocity_rows, collision_rows], format="csc")
        constraints.sort_indices()
        # Where CSC stores each collision entry, in (row, column) order = normals.ravel() order.
        slots = np.flatnonzero(constraints.indices >= self._n_velocity_rows)
        columns = np.repeat(np.arange(2 * horizon), np.diff(constraints.indptr))[slots]
        self._collision_slots = slots[np.lexsort((columns, constraints.indices[slots]))]

        n_rows = constraints.shape[0]
        self._l = np.full(n_rows, -_INFINITY)
        self._u = np.full(n_rows, _INFINITY)
        self._l[: self._n_velocity_rows] = -self._half_width
        self._u[: self._n_velocity_rows] = self._half_width
        self._q = np.zeros(2 * horizon)
        self._zero_duals = np.zeros(n_rows)
        self._start = np.zeros(2)
        self._steps = steps
        self._reset = True
        self._initial_duals = self._duals = self._zero_duals
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.triu(hessian, format="csc"),
            self._q,
            constraints,
            self._l,
            self._u,
            verbose=False,
            eps_abs=config.solver.osqp_eps_abs,
            eps_rel=config.solver.osqp_eps_rel,
            max_iter=config.solver.osqp_max_iter,
            polishing=config.solver.osqp_polishing,
            warm_starting=True,
            rho=_RHO,
            # rho adapted every 50 ADMM iterations (OSQP's default mode 1), never by measured
            # time (mode 2): iterates that depended on the clock would not reproduce
            adaptive_rho=1,
            adaptive_rho_interval=50,
            # The rows are already unit-scaled. OSQP's Ruiz scaling cost ~25 % more ADMM
            # iterations here, and it is recomputed at every matrix update, round-tripping the
            # stored data through unscale / rescale: results then drift with call history.
            scaling=0,
        )
        self._ext = self._solver._solver  # the compiled solver behind the Python wrapper
        # Settings objects of full-accuracy and rough QPs, swapped in when the mode changes.
        # (``get_settings`` returns the live settings: copy them.)
        tight = _copy_settings(self._ext.get_settings())
        rough = _copy_settings(tight)
        rough.eps_abs = rough.eps_rel = config.solver.osqp_eps_rough
        self._settings = {False: tight, True: rough}
        self._rough = False

    def bind(self, problem: Problem) -> None:
        """Set the cost vector and the start-dependent velocity bounds of ``problem``."""
        self._start = problem.start
        q = self._q_start @ problem.start
        q.reshape(-1, 2)[:] -= self._w_goal2 * problem.goal
        if problem.previous is not None:
            q -= self._w_reg2 * problem.previous[1:].ravel()
        self._q = q
        shift = self._faces @ problem.start
        self._l[: shift.size] = shift - self._half_width
        self._u[: shift.size] = shift + self._half_width
        self._free[0] = problem.start
        np.negative(q, out=self._rhs)
        kernels.banded_solve(self._cholesky, self._rhs, self._free[1:].reshape(-1))
        # The previous plan's duals fit when it came from a QP of the same rows (same N).
        duals = problem.previous_duals
        fits = duals is not None and duals.shape == self._zero_duals.shape
        self._initial_duals = duals if fits else self._zero_duals
        self._reset = True

    def solve(
        self,
        normals: np.ndarray,
        lower: np.ndarray,
        point: np.ndarray,
        fresh: bool,
        rough: bool = False,
    ) -> np.ndarray | None:
        """See ``ConvexSubproblem.solve``; shapes (N, C, 2), (N, C), (H+1, 2) -> (H+1, 2)."""
        self._reset |= fresh
        # If the unconstrained minimiser meets every row it is the exact QP solution; this also
        # spares OSQP 1.1's polishing, which prints to stdout when no row is active.
        if kernels.meets_rows(self._free, self._faces, self._half_width, normals, lower):
            self._duals = self._zero_duals  # no active row: all duals vanish
            return self._free.copy()
        # The compiled solver is driven directly: the Python wrapper's per-call copies,
        # clipping and bookkeeping cost more than a warm QP's ADMM iterations.
        ext = self._ext
        if rough != self._rough:
            ext.update_settings(self._settings[rough])
            self._rough = rough
        self._l[self._n_velocity_rows :] = lower.ravel()
        if self._collision_slots.size:
            # Only with entries to change: an empty partial update makes OSQP 1.1 read a
            # full-length Ax from the empty buffer and crash.
            ext.update_data_mat(None, None, normals.ravel(), self._collision_slots)
        if self._reset:
            ext.update_data_vec(self._q, self._l, self._u)
            ext.update_rho(_RHO)
            ext.warm_start(point[1:].ravel(), self._initial_duals)
            self._reset = False
        else:
            ext.update_data_vec(None, self._l, None)
        ext.solve()
        if ext.info.status_val not in _ACCEPTED:
            return None
        solution = ext.solution
        self._duals = np.array(solution.y)
        out = np.empty((self._horizon + 1, 2))
        out[0] = self._start
        out[1:] = solution.x.reshape(self._horizon, 2)
        return out

    def duals(self) -> np.ndarray:
        """Dual variables of the last solved QP, shape (HF + NC,)."""
        return self._duals


def _copy_settings(settings: object) -> object:
    """An independent copy of an ``OSQPSettings`` object."""
    copy = type(settings)()
    for name in dir(settings):
        if not name.startswith("_"):
            setattr(copy, name, getattr(settings, name))
    return copy


class ScpOsqpPlanner(ScpPlanner):
    """MPC planner of SPEC §3 solved by SCP with OSQP.

    One OSQP solver is set up per (number of humans, regularised or not) on first use and
    reused: later solves update q, l, u and the collision entries of A only. A solve is a pure
    function of its arguments (bit for bit): the solver's iterates and step size are reset at
    every call, from ``previous`` (positions and duals) when given.

    Parameters
    ----------
    config : MpcConfig, optional
    """

    subproblem = _OsqpSubproblem
