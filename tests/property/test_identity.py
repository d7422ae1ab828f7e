"""Identity: every leaf of every shipped configuration that can change a case's result changes
the job hash (``JobSpec.job_hash``, the folder a run resumes from); the leaves that cannot are
listed below with the reason, and they leave the hash alone (raising ``cases`` or sharding must
find the same folder). A leaf in neither list fails.

The configurations are the default and every option of every component group
(``configs.configurations``); each leaf is changed alone, before resolution, to another value of
its type that its rules allow (``configs.other_value``).
"""

import hashlib
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_pipeline.instantiate import ConfigError, check_spec

from . import configs

# Leaves that do not change a case's result, with the reason (the job hash must ignore them).
NOT_IDENTITY = {
    "cases": "how many cases run, not what case k computes (raising it adds cases to the folder)",
    "shard.index": "which of the cases this process runs; case k is the same in every shard",
    "shard.count": "which of the cases this process runs; case k is the same in every shard",
    "name": "the experiment folder under runs/ that holds the job folder",
    "overwrite": "whether finished cases are computed again (to the same result)",
    "progress": "a progress bar",
    "allow_mixed_versions": "whether a resume under another code version is refused",
    "allow_mixed_numerics": "whether a process breaking the numerics contract may write",
    "limits.": "bounds checked before any work: a job runs unchanged or is refused",
    "record.": "recorders are sinks: they write logs of what the core computed",
}
# Groups that count only when the method takes them (``JobSpec.uses``: the ORCA robot takes no
# predictor and no planner, so their settings cannot change its results).
USED_ONLY = ("predictor.", "planner.")
# Leaves whose only allowed value is the shipped one (the predictor interface has
# T_obs = T_pred = 5): changed anyway, the spec check is skipped for them.
FIXED = ("physics.t_obs", "physics.t_pred", "predictor.t_obs", "predictor.t_pred")
# Leaves valid only with another leaf changed along (a second shard needs two shards).
COMPANIONS = {"shard.index": {"shard.count": 2}}


def listed(path: str) -> str | None:
    """The reason NOT_IDENTITY gives for the leaf at ``path``, or None."""
    for key, why in NOT_IDENTITY.items():
        if path == key or (key.endswith(".") and path.startswith(key)):
            return why
    return None


def not_identity(spec, path: str, reaching: set[str]) -> str | None:
    """Why the leaf at ``path`` cannot change the results of ``spec`` (``reaching``: the keys
    its interpolations reference), or None when it can."""
    if listed(path):
        return listed(path)
    group = path.split(".")[0]
    if "." not in path and path != "seed" and path not in reaching:
        return "a shorthand this configuration interpolates into no node"
    if path.startswith(USED_ONLY) and not spec.uses[group]:
        return f"the method takes no {group}"
    return None


def classified(overrides: tuple[str, ...]) -> dict[str, tuple[object, str | None]]:
    """Every leaf of a configuration: path -> (value, why it cannot change results or None)."""
    cfg = configs.composed(overrides)
    base, reaching = configs.spec(cfg), configs.interpolated(cfg)
    return {
        path: (value, not_identity(base, path, reaching))
        for path, value in configs.leaves(cfg).items()
    }


def hash_findings(overrides: tuple[str, ...]) -> list[str]:
    """Every leaf of a configuration whose effect on the job hash contradicts its class. A
    leaf the default configuration holds with the same value and class is checked there."""
    cfg = configs.composed(overrides)
    base = configs.spec(cfg)
    default = classified(()) if overrides else {}
    findings = []
    for path, (value, why) in classified(overrides).items():
        if path.endswith("checkpoint") or default.get(path) == (value, why):
            continue  # a file: test_a_checkpoint_counts_by_content_not_by_path
        changes = {path: configs.other_value(path, value), **COMPANIONS.get(path, {})}
        changed = configs.spec(cfg, changes)
        if not path.endswith(("_target_", "predictor.scenario")) and path not in FIXED:
            try:
                check_spec(changed)  # a value the job would accept: type, range and limits
            except ConfigError as err:
                findings.append(f"{path}: the test's new value is refused ({err})")
        moved = changed.job_hash != base.job_hash
        if why is None and not moved:
            findings.append(f"{path}: changes results but not the job hash")
        if why is not None and moved:
            findings.append(f"{path}: listed as not changing results ({why}), moves the hash")
    return findings


@pytest.mark.parametrize("overrides", configs.configurations(), ids=configs.label)
def test_every_leaf_that_can_change_a_result_changes_the_job_hash_and_no_other_does(overrides):
    assert hash_findings(overrides) == []


def test_every_leaf_is_counted_in_the_identity_or_listed_with_a_reason():
    """The classification covers the enumeration: the lists name only leaves that exist, and
    every top-level leaf outside the component groups, shorthands and physics is listed."""
    counted = ("seed", "physics.", *(f"{g}." for g in configs.GROUPS))
    every, shorthands = set(), set()
    for overrides in configs.configurations():
        cfg = configs.composed(overrides)
        every |= set(configs.leaves(cfg))
        shorthands |= configs.interpolated(cfg)  # act through the nodes they reach
    unclassified = [
        p
        for p in sorted(every)
        if not p.startswith(counted) and p not in shorthands and not listed(p)
    ]
    assert unclassified == []
    stale = [k for k in NOT_IDENTITY if not any(p == k or p.startswith(k) for p in every)]
    assert stale == []


def test_a_checkpoint_counts_by_content_not_by_path(tmp_path):
    cfg = configs.composed(())
    base = configs.spec(cfg)
    shipped = base.config["predictor"]["checkpoint"]
    same = shutil.copy(shipped, tmp_path / "same.pt")
    other = tmp_path / "other.pt"
    other.write_bytes(hashlib.sha256(b"other weights").digest() + Path(shipped).read_bytes())
    assert configs.spec(cfg, {"predictor.checkpoint": str(same)}).job_hash == base.job_hash
    assert configs.spec(cfg, {"predictor.checkpoint": str(other)}).job_hash != base.job_hash


@settings(max_examples=30, deadline=None)
@given(
    alphas=st.lists(st.floats(0.001, 0.5), min_size=2, max_size=2, unique=True),
    seed=st.integers(0, 2**31),
)
def test_distinct_alphas_give_distinct_job_hashes_whatever_the_seed(alphas, seed):
    """The shorthand as a sweep sets it: ``alpha=0.1`` must not resume from ``alpha=0.05``."""
    cfg = configs.composed(())
    hashes = {configs.spec(cfg, {"alpha": a, "seed": seed}).job_hash for a in alphas}
    assert len(hashes) == 2
