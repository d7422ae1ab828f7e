"""Composition of the Hydra configs into specs and components (no subprocess)."""

import pytest

from icp_pipeline.instantiate import ConfigError, build_components, check_spec
from icp_pipeline.methods import Icp, OffCp
from icp_pipeline.plan import MpcConfig
from icp_pipeline.sim import CrowdConfig, OrcaHumans, SocialForceHumans

from ..conftest import compose_spec


def test_defaults_are_a_small_icp_experiment():
    spec = compose_spec()
    check_spec(spec)
    cfg = spec.config
    assert (spec.choices["method"], cfg["scenario"]["humans"], spec.cases) == ("icp", 10, 10)
    assert cfg["method"]["ni"] == 3 and cfg["method"]["cs"] == 8 and cfg["method"]["es"] == "pse"
    assert set(cfg["record"]) == {"mcap"}


def test_every_group_names_a_target_and_lists_its_tunables():
    cfg = compose_spec().config
    for group in ("scenario", "simulator", "predictor", "planner", "method"):
        assert "_target_" in cfg[group], group
    assert cfg["simulator"]["human_model"] == {
        "_target_": "icp_pipeline.sim.OrcaHumans",
        "neighbor_dist": 10.0,
        "max_neighbors": None,
        "time_horizon": 5.0,
        "safety_margin": 0.16,
    }
    assert cfg["method"]["calibration"]["goals"]["goal_shifts"] is True
    assert cfg["simulator"]["goals"]["goal_shifts"] is False


def test_components_are_built_from_the_targets():
    parts = build_components(compose_spec("predictor=cv", "humans=3", "cases=2"))
    assert isinstance(parts.crowd, CrowdConfig) and isinstance(parts.crowd.human_model, OrcaHumans)
    assert isinstance(parts.method, Icp) and parts.method.cs == 8
    assert parts.method.planner.config == MpcConfig()  # the yaml lists MpcConfig's defaults
    assert isinstance(parts.method.calibration.human_model, OrcaHumans)
    assert sorted(parts.scenarios) == [0, 1] and parts.scenarios[0].n_humans == 3


def test_social_force_test_crowd_keeps_an_orca_calibration_simulator():
    parts = build_components(compose_spec("predictor=cv", "simulator=social_force", "cases=1"))
    assert isinstance(parts.crowd.human_model, SocialForceHumans)
    assert isinstance(parts.method.calibration.human_model, OrcaHumans)


def test_shorthands_fan_out_into_the_groups():
    spec = compose_spec("method=offcp", "cs=16", "alpha=0.1", "es=sse", "humans=7")
    method = spec.config["method"]
    assert (method["cs"], method["alpha"], method["es"]) == (16, 0.1, "sse")
    assert spec.config["scenario"]["humans"] == 7
    assert spec.columns()["cs"] == 16 and spec.columns()["ni"] is None
    assert isinstance(build_components(spec).method, OffCp)


@pytest.mark.parametrize("row", ["icp2", "icp9", "orca", "acp_w_sse"])
def test_table_rows_set_method_and_settings(row):
    spec = compose_spec(f"table_row={row}")
    check_spec(spec)
    expected = {
        "icp2": ("icp", 2, "pse"),
        "icp9": ("icp", 8, "sse"),
        "orca": ("orca", None, None),
        "acp_w_sse": ("acp_w", None, "sse"),
    }[row]
    columns = spec.columns()
    assert (spec.choices["method"], columns["cs"], columns["es"]) == expected


def test_orca_robot_jobs_ignore_predictor_and_planner():
    a, b = compose_spec("method=orca"), compose_spec("method=orca", "predictor=cv", "cs=64")
    assert a.job_hash == b.job_hash
    assert a.columns()["planner"] is None and a.columns()["predictor"] is None


def test_identity_changes_with_results_not_with_cases_or_shards():
    base = compose_spec()
    assert compose_spec("cases=50").job_hash == base.job_hash
    assert compose_spec("cases=4", "shard.count=2", "shard.index=1").job_hash == base.job_hash
    assert compose_spec("record=none", "progress=false").job_hash == base.job_hash
    assert compose_spec("++simulator.human_model.time_horizon=4.0").job_hash != base.job_hash
    assert compose_spec("seed=1").job_hash != base.job_hash


@pytest.mark.parametrize("overrides", [(), ("method=orca",), ("method=acp_w", "es=sse")])
def test_cached_identity_table_repeated_equals_the_built_frame(overrides):
    import numpy as np
    import pandas as pd

    from icp_pipeline.job import identity_frame

    spec = compose_spec(*overrides)
    for rows in (0, 1, 7):
        want = identity_frame(spec.columns(), rows)
        got = spec.identity_table.take(np.zeros(rows, dtype=np.int64)).to_pandas()
        pd.testing.assert_frame_equal(got, want, check_exact=True)


def test_checkpoint_counts_by_content_not_path(tmp_path):
    from icp_pipeline.instantiate import SHIPPED_CHECKPOINT

    copy = tmp_path / "transformer.pt"
    copy.write_bytes(SHIPPED_CHECKPOINT.read_bytes())
    same = compose_spec(f"predictor.checkpoint={copy}")
    assert same.job_hash == compose_spec().job_hash
    copy.write_bytes(SHIPPED_CHECKPOINT.read_bytes() + b"\0")
    assert compose_spec(f"predictor.checkpoint={copy}").job_hash != compose_spec().job_hash


def test_shards_partition_the_cases():
    parts = [
        compose_spec("cases=10", "shard.count=3", f"shard.index={i}").case_ids for i in range(3)
    ]
    assert sorted(sum(parts, [])) == list(range(10))
    assert parts[1] == [1, 4, 7]


def test_shards_get_job_folders_of_their_own():
    assert "shard" not in compose_spec().folder_name
    assert compose_spec("shard.count=2", "shard.index=1").folder_name.endswith("_shard1of2")


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("alpha=1.5", "alpha"),
        ("humans=0", "humans"),
        ("ni=-1", "ni"),
        ("es=xse", "es"),
        ("shard.index=3", "shard.index"),
        ("++method.window=0", "method"),
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError, match=f"config key '{key}"):
        build_components(compose_spec("predictor=cv", "cases=3", override))
