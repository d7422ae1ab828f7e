"""Seeds: the cases of a configuration differ across global seeds and are equal for equal
seeds; case k does not depend on the shard that runs it, the launcher or the thread counts.

Cases are drawn and played as a job does (``build_components``, ``pipeline.play_case``); a
case is compared by its scenario, its three generators and its played episode.
"""

import functools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_pipeline.instantiate import build_components
from icp_pipeline.job import case_generators
from icp_pipeline.pipeline import play_case

from . import configs

SMALL = ("humans=3", "ni=1", "cs=2", "cases=4", "record=none", "simulator.limits.time_limit=3.0")


def scenario_arrays(scenario) -> np.ndarray:
    return np.concatenate([np.ravel(scenario.robot_start), np.ravel(scenario.human_starts),
                           np.ravel(scenario.human_goals), scenario.v_pref])  # fmt: skip


def build(seed: int = 0, shard=(0, 1)):
    """(spec, components) of the SMALL configuration, ``shard`` = (index, count)."""
    cfg = configs.composed(SMALL)
    spec = configs.spec(cfg, {"seed": seed, "shard.index": shard[0], "shard.count": shard[1]})
    return spec, build_components(spec)


components = functools.cache(build)


def played(spec, built, case: int) -> np.ndarray:
    """Case ``case``'s robot and human trajectories, flattened."""
    _, result = play_case(spec, built, case, [])
    return np.concatenate([result.robot.ravel(), result.humans.ravel()])


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.integers(0, 3))
def test_cases_differ_across_seeds_and_are_equal_for_equal_seeds(seed, other, case):
    def draw(s):
        scenario = components(seed=s)[1].scenarios[case]
        rngs = [g.random(4) for g in case_generators(s, case)]  # scenario, method, crowd
        return scenario_arrays(scenario), rngs

    (a, rngs_a), (b, rngs_b) = draw(seed), draw(seed)
    assert np.array_equal(a, b) and all(map(np.array_equal, rngs_a, rngs_b))
    if other != seed:
        c, rngs_c = draw(other)
        assert not np.array_equal(a, c)
        assert not any(map(np.array_equal, rngs_a, rngs_c))


def test_the_cases_of_one_seed_differ_from_each_other():
    built = components()[1]
    drawn = [scenario_arrays(built.scenarios[k]) for k in range(4)]
    assert all(not np.array_equal(drawn[i], drawn[j]) for i in range(4) for j in range(i))
    gens = [case_generators(0, k)[1].random(4) for k in range(4)]
    assert all(not np.array_equal(gens[i], gens[j]) for i in range(4) for j in range(i))


@pytest.mark.parametrize("count", [2, 3])
def test_a_case_is_the_same_whichever_shard_runs_it(count):
    spec, whole = components()
    seen = []
    for index in range(count):
        shard_spec, part = components(shard=(index, count))
        assert shard_spec.job_hash == spec.job_hash
        for k in shard_spec.case_ids:
            assert np.array_equal(scenario_arrays(part.scenarios[k]),
                                  scenario_arrays(whole.scenarios[k]))  # fmt: skip
            assert np.array_equal(played(shard_spec, part, k), played(spec, whole, k))
        seen += shard_spec.case_ids
    assert sorted(seen) == spec.case_ids  # the shards partition the cases


@pytest.mark.parametrize("launcher", configs.options("launcher"))
def test_the_launcher_changes_neither_the_job_nor_its_cases(launcher):
    """A launcher is Hydra's business: the task config (what builds and seeds the cases) is
    the one of the default launcher, so are the job hash and case k."""
    default = configs.spec(configs.composed(SMALL))
    spec = configs.spec(configs.composed((*SMALL, f"launcher={launcher}")))
    assert spec.config == default.config and spec.job_hash == default.job_hash


@pytest.mark.parametrize("threads", [1, 2])
def test_a_played_case_does_not_depend_on_the_thread_count(threads):
    spec, built = components()
    reference = played(spec, built, 1)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        fresh_spec, fresh = build()  # built anew under this thread count
        assert np.array_equal(played(fresh_spec, fresh, 1), reference)
    finally:
        torch.set_num_threads(before)
