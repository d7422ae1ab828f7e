"""Bounds that protect the machine, and a job folder that stays under runs/ (issue 24, items 6
and 11): refused with exit 2 before any work, naming the key, the value and the limit, leaving
no folder behind."""

import subprocess
import sys

import pytest

from icp_pipeline.instantiate import ConfigError, check_spec

from ..conftest import REPO_ROOT, compose_spec

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=1", "progress=false", "record=none"]


def cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


def entries(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


# (overrides, text the one-line message must hold: the key, the value and the limit)
TOO_BIG = [
    # 49 s at 1 ns: 4.9e10 steps (the 730 GiB of the issue); at 1 ms 49 000 steps (minutes)
    (["physics.time_step=1e-9"], ["'physics.time_step' = 1e-09", "limits.max_steps = 10000"]),
    (["physics.time_step=0.001"], ["'physics.time_step' = 0.001", "49000 steps"]),
    (["++simulator.limits.time_limit=1e6"],
     ["'simulator.limits.time_limit' = 1000000.0", "limits.max_steps = 10000"]),
    # the steps allowed, the memory they imply is not
    (["physics.time_step=1e-9", "limits.max_steps=100000000000"],
     ["'limits.max_memory' = 0.25", "GiB", "of RAM"]),
    (["limits.max_memory=1e-9"], ["'limits.max_memory' = 1e-09", "GiB"]),
    # calibration sizes: ICP's and OffCP's cs, ACP's offline calibration
    (["cs=100000"], ["'method.cs' = 100000", "limits.max_calibration_episodes = 256"]),
    (["method=offcp", "cs=300"], ["'method.cs' = 300", "limits.max_calibration_episodes"]),
    (["method=acp_w", "++method.offline_cs=1000"],
     ["'method.offline_cs' = 1000", "limits.max_calibration_episodes = 256"]),
    # the limits' own values
    (["limits.max_steps=0"], ["'limits.max_steps' = 0", ">= 1"]),
    (["limits.max_memory=-1"], ["'limits.max_memory' = -1", "> 0"]),
]  # fmt: skip


@pytest.mark.parametrize(("overrides", "texts"), TOO_BIG, ids=lambda v: " ".join(v))
def test_sizes_beyond_the_limits_are_refused_before_anything_is_built(overrides, texts):
    with pytest.raises(ConfigError) as refused:
        check_spec(compose_spec(*FAST, *overrides))
    message = str(refused.value)
    assert "\n" not in message
    for text in texts:
        assert text in message, message


def test_the_defaults_and_the_paper_sizes_stay_within_the_limits():
    from icp_pipeline.limits import planned_bytes, ram_bytes

    for overrides in ([], ["cs=64"], ["humans=20", "cs=64"], ["method=acp_w"], ["es=sse"]):
        check_spec(compose_spec(*overrides))
    spec = compose_spec()
    need = planned_bytes(spec.config)
    assert 1e5 < need < 0.01 * ram_bytes()  # a default case plans a few MB


def test_a_refused_size_on_the_command_line_exits_2_leaving_no_folder(tmp_path):
    out = cli(*FAST, "physics.time_step=1e-9", cwd=tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    assert "physics.time_step" in out.stderr and "limits.max_steps" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert entries(tmp_path) == []  # no runs/ folder, no empty tables, no manifest

    out = cli(*FAST, f"hydra.sweep.dir={tmp_path}/sweep", "-m", "physics.time_step=0.25,0.001",
              cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and "physics.time_step=0.001" in out.stderr, out.stderr
    assert entries(tmp_path) == []  # no point of the sweep ran

    # who means it raises the limit (a few steps more than allowed by default, quickly done)
    longer = ["physics.time_step=0.004", "++simulator.limits.time_limit=41", "method=orca"]
    out = cli(*FAST, *longer, "limits.max_steps=10250", f"hydra.run.dir={tmp_path}/job",
              cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("name", ["..", "."])
def test_a_name_that_leaves_runs_is_refused(tmp_path, name):
    out = cli(*FAST, f"name={name}", cwd=tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"config key 'name' = '{name}'" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr
    # no job folder beside runs/ (Hydra creates runs/ before the check; nothing lands in it)
    assert entries(tmp_path) in ([], ["runs"])

    sweep = cli(*FAST, f"name={name}", "-m", "humans=3", cwd=tmp_path)
    assert sweep.returncode == 2 and "config key 'name'" in sweep.stderr, sweep.stderr
    assert entries(tmp_path) in ([], ["runs"])


def test_a_plain_name_stays_under_runs(tmp_path):
    out = cli(*FAST, "name=my.study-2", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert [p.parent.parent.relative_to(tmp_path).as_posix()
            for p in tmp_path.rglob("cases.parquet")] == ["runs/my.study-2"]  # fmt: skip


def test_the_audit_applies_this_machines_limits_not_the_folders(tmp_path):
    """A received config.yaml that raised limits.max_steps with an episode of 4e9 steps is
    refused (exit 2, naming the key and the limit) before anything is built."""
    import shutil

    import yaml

    reference = next((REPO_ROOT / "tests" / "reference_runs").glob("offcp_*"))
    job = shutil.copytree(reference, tmp_path / "received")
    config = yaml.safe_load((job / "config.yaml").read_text())
    config["limits"] = {"max_steps": 10**13, "max_memory": 0.25, "max_calibration_episodes": 256}
    config["simulator"]["limits"]["time_limit"] = 1e9
    (job / "config.yaml").write_text(yaml.safe_dump(config))
    out = subprocess.run([sys.executable, "-m", "icp_pipeline.audit", str(job)],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 2, out.stdout + out.stderr
    assert "simulator.limits.time_limit" in out.stderr and "limits.max_steps = 10000" in out.stderr
