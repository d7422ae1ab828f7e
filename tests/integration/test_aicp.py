"""Adaptive ICP in closed loop: ICP's calibration corrected from the real lagged misses."""

import numpy as np
import pytest

from icp_pipeline.eval.runner import result_metrics, run_episode
from icp_pipeline.methods import Aicp, Icp
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.sim import CrowdConfig, SocialForceHumans, case_rng, circle_crossing

DT = 0.25
SOCIAL = CrowdConfig(human_model=SocialForceHumans())  # a crowd ICP's ORCA simulator mis-models


@pytest.fixture(scope="module")
def planner():
    return ScpOsqpPlanner(MpcConfig())


def run(method, case=0, humans=6, crowd=SOCIAL):
    scenario = circle_crossing(humans, case_rng(11, case))
    return run_episode(scenario, method, crowd, method_rng=np.random.default_rng(case))


@pytest.mark.parametrize("correction", ["offset", "level", "scale"])
def test_aicp_corrects_icp_radii_finitely(planner, correction):
    method = Aicp(ConstantVelocity(), planner, dt=DT, ni=1, cs=2, correction=correction)
    result = run(method, case=1)
    row = result_metrics(result, t_pred=5)
    assert row["outcome"] in ("reach_goal", "collision", "timeout") and 0 <= row["cr"] <= 1
    planned = [d.radii for d in result.decisions if d.planned and d.radii is not None]
    assert planned and all(
        np.isfinite(r).all() and (r <= method.bounds(5) + 1e-12).all() for r in planned
    )
    assert len(method.past) == len(result.decisions)  # one carried prediction per frame
    if correction != "level":
        assert np.any(method.value != 0)  # the real misses moved the correction


def test_aicp_state_is_reset_per_episode(planner):
    method = Aicp(ConstantVelocity(), planner, dt=DT, ni=1, cs=2)
    first = run(method, case=2)
    again = run(method, case=2)
    assert [d.velocity.tolist() for d in first.decisions] == [
        d.velocity.tolist() for d in again.decisions
    ]


def test_offset_never_plans_below_icp_radii_with_theta_min_zero(planner):
    method = Aicp(ConstantVelocity(), planner, dt=DT, ni=1, cs=2, theta_min=0.0, relax="none")
    seen = []
    original = method.calibrated_radii

    def spy(result, decision):
        radii = original(result, decision)
        seen.append((np.asarray(result.radii).copy(), radii.copy()))
        return radii

    method.calibrated_radii = spy
    run(method, case=3)
    assert seen and all(np.all(r >= base - 1e-12) for base, r in seen)


def test_aicp_with_a_tiny_step_is_icp(planner):
    """With no room to adapt (gamma tiny, no misses to speak of) AICP plans as ICP does."""
    icp = run(Icp(ConstantVelocity(), planner, dt=DT, ni=1, cs=2), case=4, crowd=CrowdConfig())
    aicp = run(Aicp(ConstantVelocity(), planner, dt=DT, ni=1, cs=2, gamma=1e-12, gamma_start=None),
               case=4,
               crowd=CrowdConfig())  # fmt: skip
    np.testing.assert_allclose(
        np.array([d.velocity for d in aicp.decisions]),
        np.array([d.velocity for d in icp.decisions]),
        atol=1e-6,
    )  # fmt: skip


@pytest.mark.parametrize(
    "key, value",
    [("correction", "warp"), ("gamma", 0.0), ("aggregation", "median"), ("bound_speed", -1.0),
     ("feedback_from", -1), ("relax", "pray"), ("fallback", "pray"), ("gamma_start", 0.0)],
)  # fmt: skip
def test_bad_aicp_settings_name_the_key(planner, key, value):
    with pytest.raises(ValueError, match=key):
        Aicp(ConstantVelocity(), planner, dt=DT, **{key: value})


@pytest.mark.parametrize("relax", ["correction", "margins"])
def test_relaxed_resolve_plans_afresh_instead_of_the_cache(planner, relax):
    """Radii saturated at a large bound make the corrected solves infeasible near humans: the
    relaxed re-solve (ICP's radii, or no margin) keeps a fresh plan where ICP would follow the
    stale cache."""
    kwargs = dict(dt=DT, ni=1, cs=2, gamma=1.0, bound_speed=6.0, relax=relax, fallback="cache")
    relaxed = run(Aicp(ConstantVelocity(), planner, **kwargs), case=5, humans=10)
    cached = run(Aicp(ConstantVelocity(), planner, **(kwargs | dict(relax="none"))), case=5,
                 humans=10)  # fmt: skip
    infeasible = sum(d.infeasible_solves for d in cached.decisions)
    assert infeasible > 0  # the scene does make the corrected solves infeasible
    assert sum(d.cache_use for d in relaxed.decisions) < sum(d.cache_use for d in cached.decisions)
