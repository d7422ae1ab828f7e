"""Composition of the Hydra configs and validation of their values (no subprocess)."""

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import icp_pipeline.__main__  # noqa: F401  (registers the config resolvers)
from icp_pipeline.instantiate import ConfigError, method_settings, shard_cases, validate

from ..conftest import REPO_ROOT


def composed(*overrides):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def test_defaults_are_a_small_icp_experiment():
    cfg = composed()
    validate(cfg)
    assert (cfg["method"]["name"], cfg["humans"], cfg["cases"], cfg["es"]) == ("icp", 10, 10, "pse")
    assert cfg["method"]["ni"] == 3 and cfg["method"]["cs"] == 8 and cfg["record"]["mcap"]


def test_shorthands_fan_out_into_the_groups():
    cfg = composed("method=offcp", "cs=16", "alpha=0.1", "es=sse", "humans=7")
    assert cfg["method"] == {
        "name": "offcp",
        "cs": 16,
        "alpha": 0.1,
        "es": "sse",
        "undersized": "max",
    }
    assert cfg["scenario"]["humans"] == 7
    assert method_settings(cfg)["cs"] == 16


@pytest.mark.parametrize("row", ["icp2", "icp9", "orca", "acp_w_sse"])
def test_table_rows_set_method_and_settings(row):
    cfg = composed(f"table_row={row}")
    validate(cfg)
    expected = {
        "icp2": ("icp", 2, "pse"),
        "icp9": ("icp", 8, "sse"),
        "orca": ("orca", 8, "pse"),
        "acp_w_sse": ("acp_w", 8, "sse"),
    }[row]
    assert (cfg["method"]["name"], cfg["cs"], cfg["es"]) == expected


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("alpha=1.5", "alpha"),
        ("alpha=0", "alpha"),
        ("humans=0", "humans"),
        ("cs=0", "cs"),
        ("ni=-1", "ni"),
        ("cases=0", "cases"),
        ("es=xse", "es"),
        ("shard.index=3", "shard.index"),
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError, match=f"config key '{key}'"):
        validate(composed(override))


def test_shards_partition_the_cases():
    parts = [
        shard_cases(composed("cases=10", "shard.count=3", f"shard.index={i}")) for i in range(3)
    ]
    assert sorted(sum(parts, [])) == list(range(10))
    assert parts[1] == [1, 4, 7]


def test_shards_get_job_folders_of_their_own():
    assert composed()["run_name"].endswith("_s0")
    sharded = composed("shard.count=2", "shard.index=1")["run_name"]
    assert sharded.endswith("_s0_shard1of2")
