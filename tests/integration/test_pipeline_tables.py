"""The tables a job writes per case, built in Arrow (``pipeline.CaseTables``), against the plain
pandas formulation they replace (kept here as the reference): the same files, read back as the
same frames (columns, order, nullable dtypes, values), for real episodes of every method kind
and for synthetic ones reaching the corners (no planning step, no human, no radii). And the merge
of ``JobFolder.collect``: its own tables from memory only while the files hold them."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from icp_pipeline import jobdir
from icp_pipeline.eval.runner import EpisodeResult
from icp_pipeline.instantiate import build_components
from icp_pipeline.job import identity_frame
from icp_pipeline.jobdir import JobFolder, read_parquet, write_parquet
from icp_pipeline.methods.base import Decision
from icp_pipeline.pipeline import STAGES, CaseTables, play_case, run_case
from icp_pipeline.sim.config import CrowdConfig

from ..conftest import compose_spec

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=2"]


# --------------------------------------------------------------------------- the reference


def reference_steps(result: EpisodeResult, case: int) -> pd.DataFrame:
    """The steps frame as a list of dicts, one per planning step (the formulation before)."""
    rows = []
    for t, d in enumerate(result.decisions):
        if not d.planned:
            continue
        row = {
            "case": case,
            "t": t,
            "mpc_status": d.mpc_status,
            "iterations": d.iterations,
            "mpc_solves": d.mpc_solves,
            "infeasible_solves": d.infeasible_solves,
            "cache_use": d.cache_use,
            "cache_exhausted": d.cache_exhausted,
            "undersized": d.undersized,
            "fallback_acted": d.fallback,
            "vx": float(d.velocity[0]),
            "vy": float(d.velocity[1]),
            "min_dist": float(np.linalg.norm(result.humans[t] - result.robot[t], axis=1).min())
            if result.humans.shape[1]
            else np.nan,
        }
        for j in range(5):
            row[f"radius_tau{j + 1}"] = float(d.radii[j]) if d.radii is not None else np.nan
            row[f"n_tau{j + 1}"] = int(d.calibration_n[j]) if d.calibration_n is not None else 0
        for j in range(5):
            row[f"clearance_tau{j + 1}"] = (
                float(d.clearance[j]) if d.clearance is not None else np.nan
            )
        for stage in STAGES:
            row[f"time_{stage}"] = d.timings.get(stage, 0.0)
        row["time_total"] = sum(d.timings.values())
        rows.append(row)
    return pd.DataFrame(rows)


def reference_tables(spec, case: int, metrics: dict, result: EpisodeResult):
    """(row, steps) frames: the identity columns concatenated in front in pandas."""

    def with_identity(frame: pd.DataFrame) -> pd.DataFrame:
        identity = identity_frame(spec.columns(), len(frame))
        return pd.concat([identity, frame.reset_index(drop=True)], axis=1)

    row = pd.DataFrame([{"case": case, **metrics}])
    return with_identity(row), with_identity(reference_steps(result, case))


def assert_written_alike(table: pa.Table, frame: pd.DataFrame, tmp_path) -> None:
    """``table`` written by the job and ``frame`` written by pandas (as before, and with the
    job's writer options: the same file)."""
    ours, before, alike = (tmp_path / f"{name}.parquet" for name in ("ours", "before", "alike"))
    write_parquet(table, ours)
    frame.to_parquet(before, index=False)
    frame.to_parquet(alike, index=False, **jobdir.PARQUET_OPTIONS)
    pd.testing.assert_frame_equal(table.to_pandas(), frame, check_exact=True)
    pd.testing.assert_frame_equal(read_parquet(ours), pd.read_parquet(before), check_exact=True)
    assert pq.read_schema(ours).equals(pq.read_schema(before), check_metadata=True)
    assert ours.read_bytes() == alike.read_bytes()


# --------------------------------------------------------------------------- episodes


def decision(t: int, planned=True, radii=True, **fields) -> Decision:
    """A synthetic decision at frame ``t`` (radii and calibration sizes per τ, or none)."""
    tau = np.arange(1, 6)
    return Decision(
        velocity=np.array([0.1 * t, -0.2], dtype=np.float32),
        planned=planned,
        radii=0.05 * tau + 0.01 * t if radii else None,
        calibration_n=(tau + t).astype(np.int32) if radii else None,
        **fields,
    )


def episode(decisions: list[Decision], humans: int = 3) -> EpisodeResult:
    frames = len(decisions) + 1
    rng = np.random.default_rng(len(decisions) + humans)
    return EpisodeResult(
        outcome="timeout",
        robot=rng.normal(size=(frames, 2)),
        humans=rng.normal(size=(frames, humans, 2)),
        human_id=np.tile(np.arange(humans), (frames, 1)),
        decisions=decisions,
        robot_goal=np.zeros(2),
        crowd=CrowdConfig(),
        wall_time=0.5,
        skipped_goal_events=0,
    )


SYNTHETIC = {
    "mixed": episode(
        [
            decision(
                0,
                mpc_status="solved",
                iterations=np.int64(4),
                mpc_solves=1,
                timings={"predict": 0.01, "mpc": 0.02},
            ),
            decision(1, planned=False),
            decision(
                2,
                radii=False,
                mpc_status="primal infeasible",
                infeasible_solves=1,
                cache_use=True,
                undersized=2,
                timings={"mpc": 0.03},
            ),
            decision(3, cache_exhausted=True, timings={}),
        ]
    ),  # fmt: skip
    "no_humans": episode([decision(0, timings={"orca": 0.001})], humans=0),
    "no_planning_step": episode([decision(0, planned=False), decision(1, planned=False)]),
}
METRICS = {
    "outcome": "timeout",
    "success": False,
    "frames": 4,
    "undersized": np.int64(2),
    "wall_time": 0.5,
    "nt": float("nan"),
    "cr": np.float64(0.75),
    "cr_tau1": 0.5,
}


@pytest.mark.parametrize("overrides", [["method=icp"], ["method=offcp"], ["method=orca"],
                                       ["method=acp_w", "es=sse"]])  # fmt: skip
def test_a_cases_tables_are_the_files_pandas_writes(overrides, tmp_path):
    spec = compose_spec(*FAST, *overrides)
    components = build_components(spec)
    tables = CaseTables(spec)
    for case in spec.case_ids:
        metrics, result = play_case(spec, components, case, [])
        row, steps = reference_tables(spec, case, metrics, result)
        assert_written_alike(tables.row(case, metrics), row, tmp_path)
        assert_written_alike(tables.steps(case, result), steps, tmp_path)


def test_corner_cases_and_changing_columns_within_one_job(tmp_path):
    spec = compose_spec(*FAST, "method=acp_w", "alpha=0.2")
    tables = CaseTables(spec)  # one object: each list of columns gets its own schema
    for name in [*SYNTHETIC, "mixed", "no_planning_step"]:
        result = SYNTHETIC[name]
        row, steps = reference_tables(spec, 3, METRICS, result)
        assert_written_alike(tables.steps(3, result), steps, tmp_path)
        assert_written_alike(tables.row(3, METRICS), row, tmp_path)
    without_tau = {k: v for k, v in METRICS.items() if k != "cr_tau1"}
    row, _ = reference_tables(spec, 4, without_tau, SYNTHETIC["mixed"])
    assert_written_alike(tables.row(4, without_tau), row, tmp_path)
    assert tables.steps(0, SYNTHETIC["no_planning_step"]).num_columns == len(spec.columns())


def test_run_case_returns_the_frames_the_job_writes():
    spec = compose_spec(*FAST, "method=offcp")
    components = build_components(spec)
    row, steps, result = run_case(spec, components, 1, [])
    metrics = {k: v for k, v in row.iloc[0].items() if k not in spec.columns() and k != "case"}
    want_row, want_steps = reference_tables(spec, 1, metrics, result)
    pd.testing.assert_frame_equal(row, want_row, check_exact=True)
    pd.testing.assert_frame_equal(steps, want_steps, check_exact=True)


# --------------------------------------------------------------------------- the merge


@pytest.fixture
def folder(tmp_path) -> JobFolder:
    """A prepared job folder of an OffCP job."""
    folder = JobFolder(tmp_path / "job")
    with folder.lock():
        folder.prepare(compose_spec(*FAST, "method=offcp"))
    return folder


def write_synthetic_case(folder: JobFolder, case: int, outcome: str, steps="mixed") -> None:
    tables = CaseTables(folder.stored_spec())
    row = tables.row(case, {**METRICS, "outcome": outcome})
    folder.write_case(case, row, tables.steps(case, SYNTHETIC[steps]), {"started": "now"})


def test_collect_takes_its_own_tables_from_memory_only_while_the_files_hold_them(
    folder, monkeypatch
):
    for case in range(3):
        write_synthetic_case(folder, case, "timeout")
    other = JobFolder(folder.root)  # another process computes case 1 again (overwrite)
    write_synthetic_case(other, 1, "collision", steps="no_humans")
    write_synthetic_case(other, 2, "timeout")  # the same files again
    read = []
    reading = jobdir.read_arrow
    monkeypatch.setattr(jobdir, "read_arrow", lambda path: read.append(path) or reading(path))
    with folder.lock():
        cases, problems = folder.collect()
    assert problems == [] and list(cases["outcome"]) == ["timeout", "collision", "timeout"]
    assert sorted(folder.relative(p) for p in read) == [
        "cases/00001.parquet",
        "steps/00001.parquet",
    ]  # only the files the other process rewrote are read back
    merged = {t: folder.merged(t).read_bytes() for t in jobdir.TABLES}
    fresh = JobFolder(folder.root)  # reads every file
    with fresh.lock():
        fresh.collect()
    assert {t: folder.merged(t).read_bytes() for t in jobdir.TABLES} == merged


def test_collect_merges_case_files_of_an_older_code_version(folder):
    write_synthetic_case(folder, 0, "timeout")
    tables = CaseTables(folder.stored_spec())
    old_row = tables.row(1, METRICS).to_pandas().drop(columns="cr_tau1").assign(extra=1)
    old_steps = tables.steps(1, SYNTHETIC["mixed"]).to_pandas().astype({"t": "Int64"})
    JobFolder(folder.root).write_case(
        1,
        pa.Table.from_pandas(old_row, preserve_index=False),
        pa.Table.from_pandas(old_steps, preserve_index=False),
        {"started": "now"},
    )
    with folder.lock():
        cases, problems = folder.collect()
    assert problems == []
    parts = {t: [read_parquet(folder.case_file(t, k)) for k in (0, 1)] for t in jobdir.TABLES}
    for table in jobdir.TABLES:
        want = pd.concat(parts[table], ignore_index=True)
        pd.testing.assert_frame_equal(read_parquet(folder.merged(table)), want, check_exact=True)
    pd.testing.assert_frame_equal(cases, pd.concat(parts["cases"], ignore_index=True))
