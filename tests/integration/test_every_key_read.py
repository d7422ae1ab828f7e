"""Every key of a configuration is read by something (issue 24, item 4): a key that no component,
shorthand or setting consumes is refused (exit 2, one line naming it and the closest known
key) before any work, and Hydra's own composition errors end the same way. One registry of
the consumed keys (``instantiate.key_registry``) covers ``hydra.*``, the launcher plugins and
the top-level switches; the leaf list below enumerates it."""

import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir

from icp_pipeline.instantiate import CONFIG_PATH

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=1", "progress=false", "record=none"]


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *args],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=600,
    )


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "HYDRA_FULL_ERROR" not in err
    return lines[0]


# (overrides, the key named, the closest known key named)
UNREAD = [
    (["+humnas=5"], "humnas", "humans"),
    (["+foo=1"], "foo", None),
    (["++physics.dt=nan"], "physics.dt", "physics.time_step"),
    (["+shard.idx=1"], "shard.idx", "shard.index"),
    (["+hydra.foo=1"], "hydra.foo", None),
    (["+hydra.run.dirr=x"], "hydra.run.dirr", "hydra.run.dir"),
    (
        ["launcher=joblib", "+hydra.launcher.n_job=2"],
        "hydra.launcher.n_job",
        "hydra.launcher.n_jobs",
    ),  # fmt: skip
    (["+hydra.launcher.n_jobs=2"], "hydra.launcher.n_jobs", None),  # the basic launcher's
    (["+metod=icp"], "metod", "method"),
    (["+record.extra=1"], "record.extra", None),
]


@pytest.mark.parametrize(
    ("overrides", "key", "closest"), [pytest.param(*u, id=" ".join(u[0])) for u in UNREAD]
)
def test_a_key_nothing_reads_is_refused_before_any_work(tmp_path, overrides, key, closest):
    job = tmp_path / "runs" / "job"
    out = cli(*FAST, *overrides, f"hydra.run.dir={job}")
    assert out.returncode == 2, out.stdout + out.stderr
    line = one_line(out.stderr)
    assert f"config key '{key}'" in line, line
    if closest is not None:
        assert f"closest known key: '{closest}'" in line, line
    assert not job.exists() or not any(job.iterdir()), list(job.iterdir())


def test_a_sweep_over_a_key_nothing_reads_runs_no_job(tmp_path):
    sweep = tmp_path / "sweep"
    out = cli(*FAST, f"hydra.sweep.dir={sweep}", "-m", "+humnas=1,2")
    assert out.returncode == 2, out.stdout + out.stderr
    line = one_line(out.stderr)
    assert "config key 'humnas'" in line and "closest known key: 'humans'" in line, line
    assert not sweep.exists()


# Hydra's own composition errors: exit 2, one line naming the key (or the option).
COMPOSITION = [
    (["humnas=5"], "config key 'humnas'", "closest known key: 'humans'"),
    (["physics.dt=1"], "config key 'physics.dt'", "closest known key: 'physics.time_step'"),
    (["hydra.launcher.n_jobs=2"], "config key 'hydra.launcher.n_jobs'", None),
    (["overwrite=maybe"], "overwrite", "maybe"),
    (["method=teleport"], "method/teleport", "icp"),
]


@pytest.mark.parametrize(
    ("overrides", "named", "also"), [pytest.param(*c, id=" ".join(c[0])) for c in COMPOSITION]
)
def test_hydras_composition_errors_exit_2_in_one_line(tmp_path, overrides, named, also):
    out = cli(*FAST, *overrides, f"hydra.run.dir={tmp_path / 'job'}")
    assert out.returncode == 2, out.stdout + out.stderr
    line = one_line(out.stderr)
    assert named in line and (also is None or also in line), line


# --------------------------------------------------------------------------- the registry


def unknown_keys(cfg):
    from icp_pipeline.instantiate import unknown_keys as unknown

    return unknown(cfg)


def composed(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=True)


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (REPO_ROOT / "conf" / group).glob("*.yaml"))


@pytest.mark.parametrize("launcher", options("launcher"))
@pytest.mark.parametrize("experiment", [None, *options("experiment")])
def test_every_key_of_every_shipped_configuration_is_read(launcher, experiment):
    """The leaf list: every key of the shipped experiments under every launcher is known to
    the registry (or read by an interpolation), so none of them is refused."""
    overrides = [f"launcher={launcher}", *([f"experiment={experiment}"] if experiment else [])]
    assert unknown_keys(composed(*overrides)) == []


@pytest.mark.parametrize("group", ["table_row", "claim_row", "method", "simulator", "record"])
def test_every_option_of_a_group_composes_without_unread_keys(group):
    for option in options(group):
        assert unknown_keys(composed(f"{group}={option}")) == [], option


def test_the_registry_enumerates_what_reads_each_key():
    from icp_pipeline.instantiate import key_registry

    registry = key_registry()
    for key in ("humans", "ni", "cs", "es", "alpha", "cases", "seed", "name", "overwrite",
                "progress", "allow_mixed_versions", "physics.time_step", "shard.index",
                "shard.count", "hydra.run.dir", "hydra.sweep.dir", "hydra.sweep.subdir",
                "hydra.searchpath", "hydra.job.chdir"):  # fmt: skip
        assert key in registry.keys, key
        assert registry.keys[key], key  # says what reads it
    for group in ("method", "predictor", "simulator", "planner", "scenario", "record",
                  "launcher", "experiment", "table_row"):  # fmt: skip
        assert group in registry.switches, group
    launchers = registry.launchers
    joblib = next(keys for target, keys in launchers.items() if "joblib" in target.lower())
    slurm = next(keys for target, keys in launchers.items() if "Slurm" in target)
    assert "hydra.launcher.n_jobs" in joblib and "hydra.launcher.partition" in slurm
    assert "hydra.launcher.partition" not in joblib


def test_a_key_read_only_by_an_interpolation_is_read():
    cfg = composed("+my_radius=0.3", "++physics.robot_radius=${my_radius}")
    assert unknown_keys(cfg) == []
    assert unknown_keys(composed("+my_radius=0.3")) == ["my_radius"]
