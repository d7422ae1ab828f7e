"""Launchers: the SLURM preset is ready for a real cluster (requeue, one core, memory, a job
name), and a submitit job that is preempted or killed mid-way resumes without recomputing the
cases it had finished (submitit_local runs SLURM's code path on this machine). A sweep's check
starts the joblib launcher's pool, which then runs the jobs, and Hydra's sweeper does not
compose the checked points again."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from icp_pipeline.instantiate import CONFIG_PATH

from ..conftest import REPO_ROOT

# Slow enough per case (~0.3 s) to stop the job between cases. allow_mixed_versions: a commit
# landing in the checkout between the stop and the resume must not refuse the resume here.
SLOW = [
    "predictor=cv",
    "humans=20",
    "ni=3",
    "cs=8",
    "cases=40",
    "record=none",
    "progress=false",
    "allow_mixed_versions=true",
]


def hydra_config(*overrides):
    out = subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *overrides, "--cfg", "hydra"],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return yaml.safe_load(out.stdout)["hydra"]


def test_slurm_preset_requeues_on_one_core_with_memory_and_a_job_name():
    launcher = hydra_config("launcher=slurm")["launcher"]
    assert launcher["_target_"].endswith("SlurmLauncher")
    assert launcher["max_num_timeout"] > 0  # requeued on timeout; preemptions requeue too
    assert launcher["cpus_per_task"] == 1
    assert launcher["mem_gb"] > 0
    assert launcher["name"] == "icp_${name}"  # e.g. icp_table1, never __main__
    assert "partition" in launcher and "account" in launcher  # documented overrides
    local = hydra_config("launcher=submitit_local")["launcher"]
    assert local["_target_"].endswith("LocalLauncher")
    assert local["cpus_per_task"] == 1 and local["name"] == "icp_${name}"


def start_sweep(sweep_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "icp_pipeline", "-m", "launcher=submitit_local", *SLOW,
         f"hydra.sweep.dir={sweep_dir}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )  # fmt: skip


def finished(sweep_dir: Path) -> dict[str, int]:
    """{case file name: mtime ns} of the cases finished so far."""
    return {p.name: p.stat().st_mtime_ns for p in sweep_dir.glob("*/cases/*.parquet")}


def job_task(sweep_dir: Path, deadline: float) -> int:
    """PID of the running job: the task started by submitit's local controller, whose PID is
    the job id (the folder name under .submitit)."""
    while time.monotonic() < deadline:
        for folder in (sweep_dir / ".submitit").glob("[0-9]*"):
            children = Path(f"/proc/{folder.name}/task/{folder.name}/children")
            if children.exists() and children.read_text().split():
                return int(children.read_text().split()[0])
        time.sleep(0.05)
    pytest.fail("no submitit job started")


def stop_mid_way(sweep_dir: Path, sig: int) -> tuple[dict[str, int], int]:
    """Send ``sig`` to the job once it has finished a few cases; returns the cases finished
    before it and the job's PID."""
    deadline = time.monotonic() + 240
    task = job_task(sweep_dir, deadline)
    while len(finished(sweep_dir)) < 3:
        assert time.monotonic() < deadline, "the job finished no case in time"
        time.sleep(0.02)
    os.kill(task, sig)
    before = finished(sweep_dir)
    assert len(before) < 40, "the job ended before it was stopped: make the cases slower"
    return before, task


def assert_resumed(sweep_dir: Path, before: dict[str, int]) -> None:
    after = finished(sweep_dir)
    assert sorted(after) == [f"{k:05d}.parquet" for k in range(40)]
    assert {name: after[name] for name in before} == before  # finished cases not recomputed
    (table,) = sweep_dir.glob("*/cases.parquet")
    assert sorted(pd.read_parquet(table)["case"]) == list(range(40))


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_preempted_submitit_job_is_requeued_and_resumes(tmp_path):
    sweep = start_sweep(tmp_path)
    try:
        before, task = stop_mid_way(tmp_path, signal.SIGUSR2)  # SLURM's preemption signal
        stdout, stderr = sweep.communicate(timeout=400)
    finally:
        sweep.kill()
    assert sweep.returncode == 0, stderr
    assert_resumed(tmp_path, before)
    (log,) = (tmp_path / ".submitit").glob("*/*_log.out")
    text = log.read_text()
    assert "this job is preempted" in text and "Requeued job" in text
    assert text.count("Starting with JobEnvironment") == 2  # the same job, run once more


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_killed_submitit_job_resumes_when_run_again(tmp_path):
    sweep = start_sweep(tmp_path)
    try:
        before, _ = stop_mid_way(tmp_path, signal.SIGKILL)  # no chance to checkpoint
        sweep.communicate(timeout=300)
    finally:
        sweep.kill()
    assert sweep.returncode != 0  # the sweep reports the dead job
    rerun = start_sweep(tmp_path)  # the same command again
    _, stderr = rerun.communicate(timeout=400)
    assert rerun.returncode == 0, stderr
    assert_resumed(tmp_path, before)


FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=1", "progress=false", "record=none"]


@pytest.fixture
def config_loader():
    """Hydra's config loader, initialised with the package's configs for the test."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        yield GlobalHydra.instance().config_loader()


def multirun_config(loader, *overrides):
    """The primary config of `python -m icp_pipeline -m OVERRIDES`, as Hydra composes it."""
    from hydra.types import RunMode

    return loader.load_configuration("config", list(overrides), run_mode=RunMode.MULTIRUN)


def child_processes() -> set[int]:
    """PIDs of this process's children."""
    tasks = Path("/proc/self/task").iterdir()
    return {int(pid) for task in tasks for pid in (task / "children").read_text().split()}


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_joblib_sweep_is_checked_in_the_pool_that_then_runs_its_jobs(config_loader, tmp_path):
    """The check runs in worker processes that the joblib launcher then runs the jobs in (joblib
    hands back a pool started with the launcher's own settings): they start while checking."""
    from hydra._internal.callbacks import Callbacks
    from hydra.core.plugins import Plugins
    from hydra.types import HydraContext

    from icp_pipeline.__main__ import check_points, sweep_points

    config = multirun_config(
        config_loader, *FAST, "launcher=joblib", f"hydra.sweep.dir={tmp_path}", "humans=3,4"
    )
    points = sweep_points(config)
    assert [problem for _, problem in check_points(config_loader, config, points)] == [None, None]
    checkers = child_processes()  # the pool's workers (and loky's resource tracker)
    launcher = Plugins.instance().instantiate_launcher(
        hydra_context=HydraContext(config_loader=config_loader, callbacks=Callbacks()),
        task_function=lambda cfg: os.getpid(),
        config=config,
    )
    runs = launcher.launch(points, initial_job_idx=0)
    assert {run.return_value for run in runs} <= checkers


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_the_sweeper_composes_no_checked_point_again_and_a_job_its_own(
    config_loader, tmp_path, monkeypatch, launcher
):
    """Hydra's sweeper validates the checked points with the check's configs, composing none
    of them again; a job still composes its own, also from a loader sent before validation."""
    import pickle

    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.types import HydraContext

    from icp_pipeline.__main__ import ValidateSweep, sweep_points

    config = multirun_config(
        config_loader, *FAST, f"launcher={launcher}", f"hydra.sweep.dir={tmp_path}", "humans=3,4"
    )
    points = sweep_points(config)
    ValidateSweep().on_multirun_start(config=config)
    sent = pickle.dumps((config_loader, config))  # as a launcher sends them to a job
    composed = []
    compose = ConfigLoaderImpl.load_configuration

    def load_configuration(self, *args, **kwargs):
        composed.append(kwargs["overrides"])
        return compose(self, *args, **kwargs)

    monkeypatch.setattr(ConfigLoaderImpl, "load_configuration", load_configuration)
    sweeper = BasicSweeper(max_batch_size=None)
    sweeper.config, sweeper.hydra_context = config, HydraContext(config_loader, None)
    sweeper.validate_batch_is_legal(points)  # what Hydra runs before launching the jobs
    assert composed == []
    assert "load_sweep_config" not in vars(config_loader)  # the loader's own method is back
    for loader, master in ((config_loader, config), pickle.loads(sent)):
        composed.clear()
        assert loader.load_sweep_config(master, points[1]).humans == 4
        assert len(composed) == 1  # a job composes its own configuration
