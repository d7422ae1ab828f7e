"""OSQP SCP planner against the cvxpy reference on 66 random crowd problems (~6 s).

Shapes: N humans in (5, 10, 20), T_pred = 5, H = 49. Both planners run the same SCP (same
linearisation points, restarts, margin and convergence test) and differ in the QP: OSQP on the
eliminated positions-only form assembled by hand, CLARABEL on the literal SPEC §3 form through
cvxpy. They therefore follow the same path to the same local optimum; a different status or
optimum on some problem would point at a QP assembly or accuracy problem, not at homotopy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from icp_pipeline.plan import CvxpyPlanner, MpcConfig, Plan, ScpOsqpPlanner
from tests.unit.test_plan import TOL, random_problem, spec_cost, violation

CROWDS = (5, 10, 20)
PER_CROWD = 22


@dataclass(frozen=True)
class Case:
    n_humans: int
    start: np.ndarray
    goal: np.ndarray
    predictions: np.ndarray
    radii: np.ndarray
    fast: Plan
    reference: Plan
    fast_warm: Plan | None  # same problem, previous = the OSQP plan
    wider: np.ndarray  # radii + 0.2: ICP's next iteration
    fast_icp: Plan | None  # wider radii, previous = the OSQP plan
    reference_icp: Plan | None  # wider radii, previous = the reference plan


@pytest.fixture(scope="module")
def config() -> MpcConfig:
    return MpcConfig()


@pytest.fixture(scope="module")
def cases(config: MpcConfig) -> list[Case]:
    fast, reference = ScpOsqpPlanner(config), CvxpyPlanner(config)
    rng = np.random.default_rng(2024)
    out = []
    for n_humans in CROWDS:
        for _ in range(PER_CROWD):
            start, goal, predictions, radii = random_problem(rng, n_humans, config)
            plan = fast.solve(start, goal, predictions, radii)
            ref = reference.solve(start, goal, predictions, radii)
            wider = radii + 0.2
            warm = icp = icp_ref = None
            if plan.status != "infeasible":
                warm = fast.solve(start, goal, predictions, radii, previous=plan)
                icp = fast.solve(start, goal, predictions, wider, previous=plan)
            if ref.status != "infeasible":
                icp_ref = reference.solve(start, goal, predictions, wider, previous=ref)
            solves = (plan, ref, warm, wider, icp, icp_ref)
            out.append(Case(n_humans, start, goal, predictions, radii, *solves))
    return out


def test_enough_problems_are_solved(cases: list[Case]) -> None:
    # Some synthetic states are infeasible (humans walk straight at the robot); the
    # comparisons below need at least 50 problems that both planners solve.
    assert sum(c.fast.status == c.reference.status == "solved" for c in cases) >= 50
    for n_humans in CROWDS:
        assert any(c.fast.status == "solved" for c in cases if c.n_humans == n_humans)


def test_statuses_agree(cases: list[Case]) -> None:
    mismatched = [(k, c.fast.status, c.reference.status) for k, c in enumerate(cases)
                  if c.fast.status != c.reference.status]  # fmt: skip
    assert not mismatched


def test_osqp_matches_reference(cases: list[Case]) -> None:
    for c in cases:
        if c.fast.status == "infeasible" or c.reference.status == "infeasible":
            continue
        assert abs(c.fast.cost - c.reference.cost) <= 1e-3 * c.reference.cost
        np.testing.assert_allclose(c.fast.positions, c.reference.positions, atol=1e-2)


def test_icp_resolves_match_reference(cases: list[Case], config: MpcConfig) -> None:
    compared = 0
    for c in cases:
        if c.fast_icp is None or c.reference_icp is None:
            continue
        assert c.fast_icp.status == c.reference_icp.status
        if c.fast_icp.status == "infeasible":
            continue
        compared += 1
        assert c.fast_icp.cost == pytest.approx(spec_cost(c.fast_icp, c.goal, config, c.fast))
        assert abs(c.fast_icp.cost - c.reference_icp.cost) <= 1e-3 * c.reference_icp.cost
        np.testing.assert_allclose(c.fast_icp.positions, c.reference_icp.positions, atol=1e-2)
    assert compared >= 30


def test_every_returned_plan_is_feasible(cases: list[Case], config: MpcConfig) -> None:
    for c in cases:
        for plan, radii in [
            (c.fast, c.radii),
            (c.reference, c.radii),
            (c.fast_warm, c.radii),
            (c.fast_icp, c.wider),
            (c.reference_icp, c.wider),
        ]:
            if plan is not None and plan.status != "infeasible":
                assert violation(plan, c.start, c.predictions, radii, config) <= TOL


def test_warm_start_from_the_solution_converges_at_once(cases: list[Case]) -> None:
    for c in cases:
        if c.fast_warm is not None:
            assert c.fast_warm.status == "solved"
            assert c.fast_warm.iterations <= 2
            np.testing.assert_allclose(c.fast_warm.positions, c.fast.positions, atol=1e-3)
