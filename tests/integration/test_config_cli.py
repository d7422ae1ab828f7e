"""Bad input on the command line: refused before any case, naming the key, without a traceback,
leaving no results; sweeps checked point by point before any job; corrected commands run."""

import subprocess
import sys

import pandas as pd
import pytest

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=1", "progress=false", "record=none"]


def cli(*args, cwd=None, env=None):
    return subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *args],
        capture_output=True,
        text=True,
        cwd=cwd or REPO_ROOT,
        env=env,
        timeout=600,
    )


# (overrides, text the message must contain: the key) — wrong types, out-of-range values,
# unknown keys and options, a crowd too dense to place, a negative seed, a predictor card that
# does not match the configuration.
BAD_INPUT = [
    # wrong types (compose time, structured config)
    (["overwrite=maybe"], "overwrite"),
    (["progress=sometimes"], "progress"),
    (["humans=ten"], "humans"),
    (["cases=2.5"], "cases"),
    (["alpha=abc"], "alpha"),
    (["physics.time_step=abc"], "physics.time_step"),
    (["shard.index=one"], "shard.index"),
    # wrong types of a component's argument (checked against its target's signature)
    (["method=acp_a", "++method.window=2.5"], "method.window"),
    (["++planner.config.horizon=ten"], "planner.config.horizon"),
    (["++simulator.human_model.time_horizon=fast"], "simulator.human_model.time_horizon"),
    (["++scenario.max_tries=1.5"], "scenario.max_tries"),
    # out of range
    (["alpha=1.5"], "alpha"),
    (["alpha=0"], "alpha"),
    (["humans=0"], "humans"),
    (["cases=0"], "cases"),
    (["ni=-1"], "ni"),
    (["cs=0"], "cs"),
    (["seed=-1"], "seed"),
    (["es=xse"], "es"),
    (["shard.index=3"], "shard.index"),
    (["cases=2", "shard.count=5"], "shard.count"),
    (["physics.time_step=-0.25"], "physics.time_step"),
    (["physics.t_pred=7"], "physics.t_pred"),
    (["method=acp_a", "++method.window=0"], "method.window"),
    (["++planner.config.horizon=0"], "planner.config.horizon"),
    (["++simulator.limits.time_limit=0"], "simulator.limits.time_limit"),
    (["++scenario.v_pref_low=2.0"], "v_pref_low"),
    (["++method.human_goals=psychic"], "method.human_goals"),
    (["fallback=pray"], "method.fallback"),
    # unknown keys and options
    (["method=teleport"], "method/teleport"),
    (["+method.warp=9"], "method.warp"),
    (["scenario.name=square_crossing"], "scenario.name"),
    (["+simulator.human_model.boost=1"], "simulator.human_model.boost"),
    (["+predictor._target_=no_such_module.Predictor"], "predictor._target_"),
    (["+foo=1"], "config key 'foo'"),  # a key nothing reads
    (["++method._target_=icp_pipeline.sim.Bodies"], "method"),
    # a crowd too dense to place: every case's scenario is drawn first
    (["humans=300", "++scenario.max_tries=50"], "scenario"),
    # the learned predictor's card against the configuration
    (["predictor=transformer", "physics.time_step=0.2"], "predictor.time_step"),
    (["predictor=transformer", "predictor.checkpoint=/no/such/file.pt"], "predictor"),
]


@pytest.mark.parametrize(
    ("overrides", "key"), [pytest.param(o, k, id=" ".join(o)) for o, k in BAD_INPUT]
)
def test_bad_input_is_refused_naming_the_key(tmp_path, overrides, key):
    job = tmp_path / "runs" / "job"
    out = cli(*FAST, *overrides, f"hydra.run.dir={job}")
    assert out.returncode != 0, out.stdout
    assert key in out.stderr, out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    assert not job.exists() or not any(job.iterdir()), list(job.iterdir())


def test_refused_job_leaves_no_folder_and_never_blocks_the_corrected_command(tmp_path):
    runs = tmp_path / "runs"
    out = cli(*FAST, "++method.cs=0", f"hydra.run.dir={runs}/job")
    assert out.returncode == 2 and "cs" in out.stderr
    assert not runs.exists()
    fixed = cli(*FAST, f"hydra.run.dir={runs}/job")
    assert fixed.returncode == 0, fixed.stderr
    assert len(pd.read_parquet(runs / "job" / "cases.parquet")) == 1


@pytest.mark.parametrize("key", ["hydra.run.dir", "hydra.sweep.dir"])
def test_an_output_folder_that_is_a_file_is_refused_naming_the_key(tmp_path, key):
    """A run or sweep folder that is (or lies under) a file: exit 2 naming the key and the file,
    no traceback, the file untouched."""
    blocking = tmp_path / "notes.txt"
    blocking.write_text("keep me")
    for folder in (blocking, blocking / "job"):
        out = cli(*FAST, f"{key}={folder}", *(["-m", "humans=3"] if "sweep" in key else []))
        assert out.returncode == 2, out.stderr
        assert key in out.stderr and str(blocking) in out.stderr, out.stderr
        assert "Traceback" not in out.stderr + out.stdout
    assert blocking.read_text() == "keep me"


@pytest.mark.parametrize("key", ["hydra.run.dir", "hydra.sweep.dir"])
def test_an_output_folder_that_cannot_be_written_is_refused_naming_the_key(key):
    """Under a read-only file system (/proc: root's permissions do not help there): exit 2
    naming the key and the folder, no traceback."""
    out = cli(*FAST, f"{key}=/proc/icp_pipeline_job", *(["-m", "humans=3"] if "sweep" in key
                                                         else []))  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert key in out.stderr and "/proc is not writable" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr + out.stdout


@pytest.mark.parametrize("launcher", ["basic", "joblib", "submitit_local"])
def test_a_sweep_with_one_bad_point_computes_nothing(tmp_path, launcher):
    """Whichever launcher runs the jobs (the joblib launcher's pool checks the points), a bad
    point is refused by name before any job, and no folder is left behind."""
    sweep = tmp_path / "sweep"
    out = cli(*FAST, f"launcher={launcher}", f"hydra.sweep.dir={sweep}", "-m", "humans=0,3,-1")
    assert out.returncode == 2
    assert "humans=0" in out.stderr and "config key 'humans'" in out.stderr
    assert "humans=-1" not in out.stderr  # the first bad point of the sweep is named
    assert "Traceback" not in out.stderr
    assert not sweep.exists()


def test_overwrite_no_means_false(tmp_path):
    job = tmp_path / "job"
    assert cli(*FAST, f"hydra.run.dir={job}").returncode == 0
    before = (job / "cases" / "00000.parquet").stat().st_mtime_ns
    assert cli(*FAST, "overwrite=no", f"hydra.run.dir={job}").returncode == 0
    assert (job / "cases" / "00000.parquet").stat().st_mtime_ns == before


def test_raising_cases_computes_only_the_missing_ones(tmp_path):
    args = [*FAST, "name=grow", f"hydra.run.dir={tmp_path}/${{name}}/${{hydra:job.name}}"]
    assert cli(*args).returncode == 0
    first = next(tmp_path.glob("grow/*/cases/00000.parquet"))
    before = first.stat().st_mtime_ns
    out = cli(*[a for a in args if a != "cases=1"], "cases=3")
    assert out.returncode == 0, out.stderr
    assert first.stat().st_mtime_ns == before
    assert sorted(pd.read_parquet(first.parents[1] / "cases.parquet")["case"]) == [0, 1, 2]


def test_job_folders_carry_readable_settings_and_the_identity_hash(tmp_path):
    out = cli(*FAST, f"hydra.sweep.dir={tmp_path}", "-m", "cs=2,4")
    assert out.returncode == 0, out.stderr
    names = sorted(p.parent.name for p in tmp_path.glob("*/cases.parquet"))
    assert len(names) == 2 and names[0].startswith("icp_pse_ni1_cs2_evade_h3_cv_orca_")
    hashes = {pd.read_parquet(tmp_path / n / "cases.parquet")["job_hash"].item() for n in names}
    assert {n.rsplit("_", 1)[1] for n in names} == hashes


def test_cfg_job_shows_a_target_and_every_tunable():
    out = cli("--cfg", "job")
    assert out.returncode == 0, out.stderr
    for text in ("_target_: icp_pipeline.sim.OrcaHumans", "neighbor_dist: 10.0",
                 "_target_: icp_pipeline.methods.Icp", "_target_: icp_pipeline.plan.MpcConfig",
                 "w_smooth: 5.0", "_target_: icp_pipeline.sim.CircleCrossing",
                 "_target_: icp_pipeline.methods.CalibrationSimulator", "stride: 3",
                 "_target_: icp_pipeline.record.mcap_log.McapRecorder"):  # fmt: skip
        assert text in out.stdout, text


def test_physical_constants_reach_every_consumer(tmp_path):
    """physics.* is defined once: a new time step and radius reach the test crowd, the planner,
    the method and its calibration simulator, the recorders, the metrics and the logs."""
    from icp_pipeline.instantiate import build_components
    from icp_pipeline.record.mcap_log import read_mcap

    from ..conftest import compose_spec

    physics = ["physics.time_step=0.2", "physics.robot_radius=0.3", "physics.goal_tolerance=0.3"]
    parts = build_components(compose_spec(*FAST[:-1], *physics))
    assert parts.crowd.time_step == 0.2 and parts.crowd.bodies.robot_radius == 0.3
    assert parts.crowd.bodies.collision_distance == 0.7 and parts.crowd.limits.goal_tolerance == 0.3
    assert parts.crowd.max_steps == 245  # the 49 s limit at 0.2 s
    planner = parts.method.planner.config
    assert planner.dt == 0.2 and planner.collision.robot_radius == 0.3
    assert parts.method.dt == 0.2 and parts.method.calibration.time_step == 0.2
    assert parts.method.calibration.bodies.robot_radius == 0.3
    assert parts.recorders["mcap"].keywords["dt"] == 0.2
    assert parts.recorders["mcap"].keywords["robot_radius"] == 0.3

    out = cli(*FAST[:-1], *physics, f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr
    case = pd.read_parquet(tmp_path / "cases.parquet").iloc[0]
    assert case["nt"] == pytest.approx(case["t_goal"] * 0.2)
    log = read_mcap(tmp_path / "logs" / "case_00000.mcap")
    times = [t for t, _ in log["/robot"]]
    assert times == [round(k * 0.2e9) for k in range(len(times))]
    assert case["frames"] == case["t_goal"] == len(times)  # the goal frame ends the episode
