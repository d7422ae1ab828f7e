"""One job: the test cases of one configuration, run case by case into its job folder.

``run_job(spec, components, folder)`` runs every case of the shard that is not finished, safely
beside other processes running the same folder; the folder's layout is ``jobdir.JobFolder``.
Core objects come built (``instantiate``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from icp_pipeline.eval.metrics import aggregate
from icp_pipeline.eval.runner import EpisodeResult, result_metrics, run_episode
from icp_pipeline.instantiate import Components
from icp_pipeline.job import JobSpec, case_generators
from icp_pipeline.jobdir import JobFolder, JobFolderError, expected_logs
from icp_pipeline.record.manifest import (
    case_provenance,
    check_versions,
    now,
    running_provenance,
    write_manifest,
)

log = logging.getLogger(__name__)
FALLBACKS = ("infeasible_solves", "cache_uses", "cache_exhausted", "undersized",
             "skipped_goal_events")  # fmt: skip
STAGES = ("predict", "simulate", "predict_calibration", "quantile", "mpc", "orca")


def steps_frame(result: EpisodeResult, case: int) -> pd.DataFrame:
    """One row per planning step: radii and calibration sizes per τ, MPC status, counters,
    stage timings (s)."""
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
            "vx": float(d.velocity[0]),
            "vy": float(d.velocity[1]),
            "min_dist": float(np.linalg.norm(result.humans[t] - result.robot[t], axis=1).min())
            if result.humans.shape[1]
            else np.nan,
        }
        for j in range(5):
            row[f"radius_tau{j + 1}"] = float(d.radii[j]) if d.radii is not None else np.nan
            row[f"n_tau{j + 1}"] = int(d.calibration_n[j]) if d.calibration_n is not None else 0
        for stage in STAGES:
            row[f"time_{stage}"] = d.timings.get(stage, 0.0)
        row["time_total"] = sum(d.timings.values())
        rows.append(row)
    return pd.DataFrame(rows)


def with_identity(spec: JobSpec, frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with the spec's identity columns in front (nullable dtypes)."""
    return pd.concat([spec.identity_rows(len(frame)), frame.reset_index(drop=True)], axis=1)


def run_case(
    spec: JobSpec, components: Components, case: int, recorders: list
) -> tuple[pd.DataFrame, pd.DataFrame, EpisodeResult]:
    """Run test case ``case``; ``recorders`` get every step and the end (a recorder with
    ``discard`` drops its unfinished file when the case fails). Returns its table row (a one-row
    frame), its steps and the episode."""
    _, method_rng, crowd_rng = case_generators(spec.seed, case)
    fanout = _Fanout(recorders)
    try:
        result = run_episode(
            components.scenarios[case],
            components.method,
            components.crowd,
            method_rng=method_rng,
            crowd_rng=crowd_rng,
            recorder=fanout,
        )
        metrics = result_metrics(result, components.t_pred)
        fanout.on_end(result, metrics)
    except BaseException:
        fanout.discard()
        raise
    row = with_identity(spec, pd.DataFrame([{"case": case, **metrics}]))
    return row, with_identity(spec, steps_frame(result, case)), result


class _Fanout:
    """Hands every event to each recorder."""

    def __init__(self, recorders: list) -> None:
        self.recorders = recorders

    def on_step(self, t, state, decision) -> None:
        for r in self.recorders:
            r.on_step(t, state, decision)

    def on_end(self, result, metrics) -> None:
        for r in self.recorders:
            r.on_end(result, metrics)

    def discard(self) -> None:
        for r in self.recorders:
            discard = getattr(r, "discard", None)
            if discard is not None:
                try:
                    discard()
                except Exception:  # the case's own error is the one to report
                    log.exception("recorder %r: discard failed", r)


def make_recorders(spec: JobSpec, components: Components, folder: JobFolder, case: int) -> list:
    """The configured recorders of case ``case``, writing into the folder's logs/."""
    if not components.recorders:
        return []
    folder.logs.mkdir(exist_ok=True)
    meta = {"case": str(case), "seed": str(spec.seed), "run_name": folder.root.name}
    return [
        factory(directory=folder.logs, case=case, metadata=meta)
        for factory in components.recorders.values()
    ]


def log_fallbacks(row: dict) -> None:
    """Every fallback of a case reaches the job log (the counts are in cases.parquet too)."""
    counted = {key: int(row[key]) for key in FALLBACKS if row[key]}
    if counted:
        log.warning("case %d: %s", row["case"], ", ".join(f"{k} {v}" for k, v in counted.items()))


def _written_since(folder: JobFolder, case: int, since: str) -> bool:
    """Whether a finished case was computed after ``since`` (by a concurrent run)."""
    try:
        return str(folder.read_provenance(case).get("started", "")) >= since
    except JobFolderError:
        return False


def run_job(
    spec: JobSpec,
    components: Components,
    folder: JobFolder,
    progress: Callable | None = None,
) -> pd.DataFrame:
    """Run every case of this shard that is not finished (all of them with ``overwrite``);
    returns the job's cases table. Finished cases stay written if one fails.

    A case is finished when its provenance and every file it lists are intact and it holds the
    recordings the record group asks for (``JobFolder.case_problems``); any other case is
    computed again. Processes running the same folder share the work: each case is computed
    under its claim (a lock, released by the system if the process dies), a case claimed by
    another process is waited for at the end and computed here only if that process did not
    finish it. A folder whose cases were computed under another commit or package version is
    refused (``MixedVersionsError``) unless ``allow_mixed_versions``. The merged tables and the
    manifest are rebuilt when the run ends (or a case fails)."""
    started = now()
    overwrite = spec.config["overwrite"]
    logs = expected_logs(spec)
    with folder.lock():
        folder.check_identity(spec)
        allowed = bool(spec.config.get("allow_mixed_versions"))
        replaced = spec.case_ids if overwrite else ()
        check_versions(folder, running_provenance(), allowed, replaced)
        folder.prepare(spec)
    todo = []
    for k in spec.case_ids:
        problems = [] if overwrite else folder.case_problems(k, logs)
        if overwrite or problems:
            todo.append(k)
        if problems and folder.has_files(k):
            log.warning("case %d is computed again: %s", k, "; ".join(problems))

    def compute(k: int, claim) -> None:
        try:
            if overwrite:
                if _written_since(folder, k, started):
                    return  # a concurrent run computed it after this one started
            elif folder.finished(k, logs):
                return  # finished by another process meanwhile
            case_started = now()
            recorders = make_recorders(spec, components, folder, k)
            row, steps, _ = run_case(spec, components, k, recorders)
            paths = [getattr(r, "path", None) for r in recorders]
            written = [p for p in paths if isinstance(p, Path) and p.is_file()]
            folder.write_case(k, row, steps, case_provenance(spec, case_started), written)
            log_fallbacks(row.iloc[0].to_dict())
        finally:
            claim.release()

    try:
        busy = []
        for k in progress(todo) if progress else todo:
            claim = folder.claim(k)
            if claim is None:
                busy.append(k)
                continue
            compute(k, claim)
        for k in busy:
            log.info("case %d is being computed by another process: waiting for it", k)
            compute(k, folder.claim(k, wait=True))
    finally:
        with folder.lock():
            cases, _ = folder.collect()
            write_manifest(spec, folder)
    return cases


def format_table(cases: pd.DataFrame) -> str:
    """The job's metric table: mean ± std per SPEC §8 (successful cases; SD with intrusions)."""
    stats = aggregate(cases)
    lines = [f"{'metric':>7}  {'mean ± std (success)':>22}  {'mean ± std (all)':>20}"]
    for metric, r in stats.iterrows():
        lines.append(
            f"{metric:>7}  {r['mean']:>10.3f} ± {r['std']:<9.3f}  "
            f"{r['mean_all']:>8.3f} ± {r['std_all']:<9.3f}"
        )
    counts = f"cases {len(cases)}: " + ", ".join(
        f"{o} {n}" for o, n in cases["outcome"].value_counts().items()
    )
    counts += (
        f"; infeasible solves {int(cases['infeasible_solves'].sum())}, cache uses "
        f"{int(cases['cache_uses'].sum())}, exhausted {int(cases['cache_exhausted'].sum())}"
    )
    return "\n".join([*lines, counts])
