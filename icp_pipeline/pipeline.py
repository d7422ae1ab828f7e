"""One job: the test cases of one configuration, run case by case into its job folder.

``run_job(spec, components, folder)`` runs every case of the shard that is not finished, safely
beside other processes running the same folder; the folder's layout is ``jobdir.JobFolder``.
Core objects come built (``instantiate``).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from icp_pipeline.eval.metrics import aggregate
from icp_pipeline.eval.runner import FALLBACK_WINDOW, EpisodeResult, result_metrics, run_episode
from icp_pipeline.instantiate import Components
from icp_pipeline.job import JobSpec, case_generators
from icp_pipeline.jobdir import JobFolder, JobFolderError, expected_logs
from icp_pipeline.predict.base import T_PRED
from icp_pipeline.record.manifest import (
    case_provenance,
    check_numerics,
    check_versions,
    now,
    running_provenance,
    write_manifest,
)

log = logging.getLogger(__name__)
FALLBACKS = ("infeasible_solves", "fallback_uses", "cache_uses", "cache_exhausted", "undersized",
             "skipped_goal_events")  # fmt: skip
STAGES = ("predict", "simulate", "predict_calibration", "quantile", "mpc", "orca")
# Decision fields copied into the steps table as they are.
STEP_FIELDS = ("mpc_status", "iterations", "mpc_solves", "infeasible_solves", "cache_use",
               "cache_exhausted", "undersized")  # fmt: skip


def steps_columns(result: EpisodeResult, case: int) -> dict[str, np.ndarray]:
    """The steps table's own columns, each (P,) for the episode's P planning steps: case, t,
    MPC status, counters, the fallback that acted (``fallback_acted``, "" for none), executed
    velocity, distance to the nearest human (NaN without humans), radius, calibration size and
    the plan's clearance per τ (NaN, 0 and NaN where none were computed), stage timings and
    their total (s). An episode without planning step has no column at all."""
    planned = [(t, d) for t, d in enumerate(result.decisions) if d.planned]
    if not planned:
        return {}
    t = np.array([t for t, _ in planned], dtype=np.int64)
    decisions = [d for _, d in planned]
    velocity = np.array([d.velocity for d in decisions], dtype=np.float64)  # (P, 2)
    if result.humans.shape[1]:
        offsets = result.humans[t] - result.robot[t][:, None]  # (P, N, 2)
        min_dist = np.linalg.norm(offsets, axis=2).min(axis=1).astype(np.float64)
    else:
        min_dist = np.full(len(t), np.nan)
    radii = np.full((len(t), T_PRED), np.nan)  # (P, T_PRED)
    sizes = np.zeros((len(t), T_PRED), dtype=np.int64)  # (P, T_PRED)
    clearance = np.full((len(t), T_PRED), np.nan)  # (P, T_PRED)
    for i, d in enumerate(decisions):
        if d.radii is not None:
            radii[i] = d.radii[:T_PRED]
        if d.calibration_n is not None:
            sizes[i] = d.calibration_n[:T_PRED]
        if d.clearance is not None:
            clearance[i] = d.clearance[:T_PRED]
    columns = {
        "case": np.full(len(t), case, dtype=np.int64),
        "t": t,
        **{name: _column([getattr(d, name) for d in decisions]) for name in STEP_FIELDS},
        "fallback_acted": _column([d.fallback for d in decisions]),  # "fallback": the setting
        "vx": velocity[:, 0],
        "vy": velocity[:, 1],
        "min_dist": min_dist,
    }
    for j in range(T_PRED):
        columns[f"radius_tau{j + 1}"] = radii[:, j]
        columns[f"n_tau{j + 1}"] = sizes[:, j]
    for j in range(T_PRED):
        columns[f"clearance_tau{j + 1}"] = clearance[:, j]
    for stage in STAGES:
        columns[f"time_{stage}"] = _column([d.timings.get(stage, 0.0) for d in decisions])
    columns["time_total"] = _column([sum(d.timings.values()) for d in decisions])
    return columns


def row_columns(case: int, metrics: dict) -> dict[str, np.ndarray]:
    """The cases table's own columns of one case, each (1,): case, then ``metrics``."""
    return {name: _column([value]) for name, value in {"case": case, **metrics}.items()}


def _column(values: list) -> np.ndarray:
    """``values`` (R,) in the dtype numpy infers, str in an object array."""
    column = np.asarray(values)
    return column.astype(object) if column.dtype.kind == "U" else column


class CaseTables:
    """The Arrow tables of one job's cases: the spec's identity columns repeated in front of a
    case's own columns, with the pandas metadata by which ``to_pandas()`` (and ``read_parquet``
    of the written file) gives the frame pandas builds for them,
    ``pd.concat([identity rows, pd.DataFrame(columns)], axis=1)`` (nullable identity dtypes).

    That metadata is derived through pandas once per list of column names and Arrow types (a
    job has a few: a case without planning step has no steps columns, ORCA no cr_tauJ); each
    table is then assembled in Arrow."""

    def __init__(self, spec: JobSpec) -> None:
        self.identity = spec.identity_table  # one row
        self._repeated = self.identity  # the identity row repeated, sliced by _identity_rows
        self._schemas: dict[tuple, tuple[pa.Schema, list[pa.DataType]]] = {}

    def row(self, case: int, metrics: dict) -> pa.Table:
        """The case's row of the cases table (one row)."""
        return self.table(row_columns(case, metrics))

    def steps(self, case: int, result: EpisodeResult) -> pa.Table:
        """The case's steps table (one row per planning step)."""
        return self.table(steps_columns(result, case))

    def table(self, columns: dict[str, np.ndarray]) -> pa.Table:
        """The identity columns and ``columns`` (each (R,): numbers, bools or str in object
        arrays), R rows."""
        rows = len(next(iter(columns.values()))) if columns else 0
        # NaN becomes null, as pandas converts it (read back, both are NaN)
        arrays = [pa.array(values, from_pandas=True) for values in columns.values()]
        key = (*columns, *(a.type for a in arrays))
        if key not in self._schemas:
            self._schemas[key] = self._pandas_schema(columns, rows)
        schema, types = self._schemas[key]
        own = [a if a.type == t else a.cast(t) for a, t in zip(arrays, types, strict=True)]
        return pa.Table.from_arrays([*self._identity_rows(rows).columns, *own], schema=schema)

    def _identity_rows(self, rows: int) -> pa.Table:
        """The identity row repeated ``rows`` times."""
        if rows > self._repeated.num_rows:
            self._repeated = self.identity.take(np.zeros(2 * rows, dtype=np.int64))
        return self._repeated.slice(0, rows)

    def _pandas_schema(
        self, columns: dict[str, np.ndarray], rows: int
    ) -> tuple[pa.Schema, list[pa.DataType]]:
        """The schema (pandas metadata included) of the frame pandas builds for ``columns``,
        and the Arrow types of ``columns`` in it (str: large_string)."""
        frame = pd.concat([self._identity_rows(rows).to_pandas(), pd.DataFrame(columns)], axis=1)
        schema = pa.Schema.from_pandas(frame, preserve_index=False)
        return schema, schema.types[self.identity.num_columns :]


def play_case(
    spec: JobSpec, components: Components, case: int, recorders: list
) -> tuple[dict, EpisodeResult]:
    """Run test case ``case``; ``recorders`` get every step and the end (a recorder with
    ``discard`` drops its unfinished file when the case fails). Returns its metrics
    (``result_metrics``: the cases table's own columns) and the episode."""
    _, method_rng, crowd_rng = case_generators(spec.seed, case)
    fanout = _Fanout(recorders, case)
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
    return metrics, result


def run_case(
    spec: JobSpec, components: Components, case: int, recorders: list
) -> tuple[pd.DataFrame, pd.DataFrame, EpisodeResult]:
    """``play_case``, returning the case's table row (a one-row frame) and steps as a job
    writes them, and the episode."""
    metrics, result = play_case(spec, components, case, recorders)
    tables = CaseTables(spec)
    return tables.row(case, metrics).to_pandas(), tables.steps(case, result).to_pandas(), result


def io_message(err: OSError, path: object, action: str) -> str:
    """One line for an OS error: the path (the error's own, else ``path``), what failed, and
    the system's reason, e.g. 'runs/x/logs: cannot write (No space left on device)'."""
    where = err.filename if err.filename is not None else path
    return f"{where}: {action} ({err.strerror or type(err).__name__})"


class _Fanout:
    """Hands every event to each recorder; a recorder's OS error (a full disk, a folder that
    cannot be written) becomes a JobFolderError naming its file and the reason."""

    def __init__(self, recorders: list, case: int) -> None:
        self.recorders = recorders
        self.case = case

    def _failed(self, recorder, err: OSError) -> JobFolderError:
        path = getattr(recorder, "path", None) or err.filename or type(recorder).__name__
        reason = err.strerror or type(err).__name__
        return JobFolderError(f"{path}: cannot write the recording of case {self.case} ({reason})")

    def on_step(self, t, state, decision) -> None:
        for r in self.recorders:
            try:
                r.on_step(t, state, decision)
            except OSError as err:
                raise self._failed(r, err) from None

    def on_end(self, result, metrics) -> None:
        for r in self.recorders:
            try:
                r.on_end(result, metrics)
            except OSError as err:
                raise self._failed(r, err) from None

    def discard(self) -> None:
        for r in self.recorders:
            discard = getattr(r, "discard", None)
            if discard is not None:
                try:
                    discard()
                except Exception:  # the case's own error is the one to report
                    log.exception("recorder %r: discard failed", r)


def make_recorders(spec: JobSpec, components: Components, folder: JobFolder, case: int) -> list:
    """The configured recorders of case ``case``, writing into the folder's logs/; an OS error
    creating them is a JobFolderError naming the path and the reason (those already created
    drop their files)."""
    if not components.recorders:
        return []
    meta = {"case": str(case), "seed": str(spec.seed), "run_name": folder.root.name}
    recorders = []
    try:
        folder.logs.mkdir(exist_ok=True)
        for factory in components.recorders.values():
            recorders.append(factory(directory=folder.logs, case=case, metadata=meta))
    except OSError as err:
        _Fanout(recorders, case).discard()
        action = f"cannot create the recording of case {case}"
        raise JobFolderError(io_message(err, folder.logs, action)) from None
    return recorders


def log_fallbacks(case: int, metrics: dict) -> None:
    """Every fallback of a case reaches the job log (the counts are in cases.parquet too)."""
    counted = {key: int(metrics[key]) for key in FALLBACKS if metrics[key]}
    if counted:
        log.warning("case %d: %s", case, ", ".join(f"{k} {v}" for k, v in counted.items()))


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
    returns the cases table of this run's cases (``spec.case_ids``; ``attrs["folder_cases"]``:
    how many finished cases the folder holds, more when an earlier run asked for more). Finished
    cases stay written if one fails.

    A case is finished when its provenance and every file it lists are intact and it holds the
    recordings the record group asks for (``JobFolder.case_problems``); any other case is
    computed again. Processes running the same folder share the work: each case is computed
    under its claim (a lock, released by the system if the process dies), a case claimed by
    another process is waited for at the end and computed here only if that process did not
    finish it. A folder whose cases were computed under another commit or package version is
    refused (``MixedVersionsError``) unless ``allow_mixed_versions``, and so is a process that
    breaks the numerics contract (``MixedNumericsError``) unless ``allow_mixed_numerics``. The
    merged tables and the manifest are rebuilt when the run ends (or a case fails).

    Every I/O failure (a folder that cannot be written, a full disk) is a JobFolderError
    naming the path and the system's reason: the case being written is left unfinished (no
    provenance; its recordings' temporaries removed), and when the merged tables or the manifest
    cannot be rebuilt the manifest is removed, so that nothing claims a state the folder does
    not hold; the next run rebuilds them."""
    try:
        return _run_job(spec, components, folder, progress)
    except OSError as err:
        raise JobFolderError(io_message(err, folder.root, "input/output error")) from None


def _run_job(spec, components, folder, progress) -> pd.DataFrame:
    started = now()
    overwrite = spec.config["overwrite"]
    logs = expected_logs(spec)
    with folder.lock():
        folder.check_identity(spec)
        allowed = bool(spec.config.get("allow_mixed_versions"))
        replaced = spec.case_ids if overwrite else ()
        check_versions(folder, running_provenance(), allowed, replaced)
        breaches = check_numerics(
            running_provenance(), bool(spec.config.get("allow_mixed_numerics"))
        )
        folder.prepare(spec)
    todo = []
    for k in spec.case_ids:
        problems = [] if overwrite else folder.case_problems(k, logs)
        if overwrite or problems:
            todo.append(k)
        if problems and folder.has_files(k):
            log.warning("case %d is computed again: %s", k, "; ".join(problems))
    tables = CaseTables(spec)

    def compute(k: int, claim) -> None:
        try:
            if overwrite:
                if _written_since(folder, k, started):
                    return  # a concurrent run computed it after this one started
            elif folder.finished(k, logs):
                return  # finished by another process meanwhile
            case_started = now()
            recorders = make_recorders(spec, components, folder, k)
            metrics, result = play_case(spec, components, k, recorders)
            paths = [getattr(r, "path", None) for r in recorders]
            written = [p for p in paths if isinstance(p, Path) and p.is_file()]
            row, steps = tables.row(k, metrics), tables.steps(k, result)
            provenance = case_provenance(spec, case_started, breaches)
            folder.write_case(k, row, steps, provenance, written)
            log_fallbacks(k, metrics)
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
            try:
                cases, _ = folder.collect()
                write_manifest(spec, folder)
            except (JobFolderError, OSError):
                with contextlib.suppress(OSError):  # it would describe another folder
                    folder.manifest.unlink(missing_ok=True)
                raise
    reported = cases[cases["case"].isin(spec.case_ids)].reset_index(drop=True)
    reported.attrs["folder_cases"] = len(cases)
    return reported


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
        f"; infeasible solves {int(cases['infeasible_solves'].sum())}, fallbacks "
        f"{int(cases['fallback_uses'].sum())} (collisions within {FALLBACK_WINDOW} frames "
        f"after one: {int(cases['fallback_collision'].sum())}), cache uses "
        f"{int(cases['cache_uses'].sum())}, exhausted {int(cases['cache_exhausted'].sum())}"
    )
    held = cases.attrs.get("folder_cases", len(cases))
    if held != len(cases):
        counts += f" (the folder holds {held} cases: cases.parquet)"
    return "\n".join([*lines, counts])
