"""The command line: Hydra composition, job folders, resume, bad input, audit."""

import subprocess
import sys

import pandas as pd
import pytest

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false"]


def cli(*args, module="icp_pipeline", cwd=None):
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        cwd=cwd or REPO_ROOT,
        timeout=600,
    )


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """One small job folder (two cases, MCAP logs on) shared by the tests below."""
    job_dir = tmp_path_factory.mktemp("job") / "icp"
    out = cli(*FAST, "cases=2", f"hydra.run.dir={job_dir}")
    assert out.returncode == 0, out.stderr
    return job_dir, out.stdout


def test_job_folder_holds_every_artefact(job):
    job_dir, stdout = job
    for name in (
        "config.yaml",
        "cases.parquet",
        "steps.parquet",
        "manifest.json",
        "logs/case_00000.mcap",
        "logs/case_00001.mcap",
    ):
        assert (job_dir / name).is_file(), name
    cases = pd.read_parquet(job_dir / "cases.parquet")
    for column in (
        "case",
        "seed",
        "outcome",
        "success",
        "nt",
        "pl",
        "itr",
        "sd",
        "cr",
        "min_dist",
        "infeasible_solves",
        "cache_uses",
        "method",
        "ni",
        "cs",
        "es",
        "humans",
    ):
        assert column in cases.columns, column
    assert list(cases["case"]) == [0, 1]
    assert cases["success"].dtype == bool
    steps = pd.read_parquet(job_dir / "steps.parquet")
    assert {"radius_tau1", "n_tau5", "mpc_status", "time_mpc", "time_simulate"} <= set(
        steps.columns
    )
    assert "cr" in stdout and "sr" in stdout  # the metric table is printed


def test_rerun_resumes_and_skips_finished_cases(job):
    job_dir, _ = job
    case0 = job_dir / "cases" / "00000.parquet"
    before = case0.stat().st_mtime_ns
    (job_dir / "cases" / "00001.parquet").unlink()
    out = cli(*FAST, "cases=2", f"hydra.run.dir={job_dir}")
    assert out.returncode == 0, out.stderr
    assert case0.stat().st_mtime_ns == before
    assert (job_dir / "cases" / "00001.parquet").is_file()
    assert len(pd.read_parquet(job_dir / "cases.parquet")) == 2


def test_audit_passes_on_a_fresh_run_and_fails_on_a_tampered_one(job, tmp_path):
    job_dir, _ = job
    out = cli(str(job_dir), module="icp_pipeline.audit")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "audit passed" in out.stdout
    import shutil

    tampered = tmp_path / "tampered"
    shutil.copytree(job_dir, tampered)
    row = pd.read_parquet(tampered / "cases" / "00001.parquet")
    row.loc[0, "pl"] += 0.01
    row.to_parquet(tampered / "cases" / "00001.parquet", index=False)
    out = cli(str(tampered), module="icp_pipeline.audit")
    assert out.returncode == 1
    assert "cases/00001.parquet: SHA-256 differs" in out.stdout
    assert "case 1: pl stored" in out.stdout


def test_audit_of_a_missing_folder_is_a_clear_error(tmp_path):
    out = cli(str(tmp_path / "nothing"), module="icp_pipeline.audit")
    assert out.returncode == 2
    assert f"JOB: {tmp_path / 'nothing'} does not exist" in out.stderr
    assert "Traceback" not in out.stderr
    (tmp_path / "empty").mkdir()
    out = cli(str(tmp_path / "empty"), module="icp_pipeline.audit")
    assert out.returncode == 2 and "not a job folder" in out.stderr


def test_bad_input_fails_before_any_case_naming_the_key(tmp_path):
    out = cli(*FAST, "alpha=1.5", f"hydra.run.dir={tmp_path / 'job'}")
    assert out.returncode == 2
    assert "config key 'alpha' = 1.5" in out.stderr
    assert not (tmp_path / "job" / "cases").exists()


def test_unknown_group_option_gets_hydras_message(tmp_path):
    out = cli("method=teleport", f"hydra.run.dir={tmp_path / 'job'}")
    assert out.returncode != 0
    assert "Could not find 'method/teleport'" in out.stderr


def test_installed_wheel_ships_its_configs(tmp_path):
    wheel_dir, target, work = tmp_path / "wheel", tmp_path / "site", tmp_path / "work"
    work.mkdir()
    pip = [sys.executable, "-m", "pip", "--quiet", "--disable-pip-version-check"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", str(REPO_ROOT), "-w", str(wheel_dir)],
        check=True,
        timeout=300,
        capture_output=True,
    )
    wheel = next(wheel_dir.glob("icp_pipeline-*.whl"))
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        timeout=300,
        capture_output=True,
    )
    import os

    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *FAST, "cases=1", "record=none"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "cr" in out.stdout
    assert list((work / "runs" / "default").glob("icp_*/cases.parquet"))


def test_design_command_sweeps_four_job_folders(tmp_path):
    out = cli("method=icp", "ni=3", "cs=8", "-m", "humans=5,10,15,20", "cases=1", "progress=false",
              f"hydra.sweep.dir={tmp_path}")  # fmt: skip
    assert out.returncode == 0, out.stderr
    folders = sorted(p.parent for p in tmp_path.glob("*/cases.parquet"))
    assert [pd.read_parquet(f / "cases.parquet")["humans"].item() for f in folders] == [
        10,
        15,
        20,
        5,
    ]
    for folder in folders:
        for name in ("config.yaml", "steps.parquet", "manifest.json", "logs/case_00000.mcap"):
            assert (folder / name).is_file(), folder / name
        assert pd.read_parquet(folder / "cases.parquet")["predictor"].item() == "transformer"


@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_launchers_run_shards_that_merge_into_all_cases(tmp_path, launcher):
    out = cli(*FAST, "cases=3", "record=none", "shard.count=2", f"launcher={launcher}",
              f"hydra.sweep.dir={tmp_path}", "-m", "shard.index=0,1")  # fmt: skip
    assert out.returncode == 0, out.stderr
    tables = [pd.read_parquet(p) for p in sorted(tmp_path.glob("*shard*/cases.parquet"))]
    assert [sorted(t["case"]) for t in tables] == [[0, 2], [1]]
    merged = pd.concat(tables).sort_values("case")
    single = tmp_path / "single"
    assert cli(*FAST, "cases=3", "record=none", f"hydra.run.dir={single}").returncode == 0
    expected = pd.read_parquet(single / "cases.parquet")
    pd.testing.assert_frame_equal(
        merged.drop(columns=["wall_time", "plan_time_mean"]).reset_index(drop=True),
        expected.drop(columns=["wall_time", "plan_time_mean"]),
    )


def test_the_entry_imports_no_component_module_before_it_builds_one():
    """The parent of a joblib sweep composes and launches, and builds nothing: it imports
    neither torch nor numba, so the pool that checks the points starts ~2 s sooner."""
    code = "import sys, icp_pipeline.__main__; print(sorted({'torch', 'numba'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[]"]
