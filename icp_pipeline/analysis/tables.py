"""Job folders into one table of cases, and the paper's Table 1 layout (SPEC §8, §9).

A *job folder* is any folder holding a ``cases.parquet`` (one row per case) written by
``python -m icp_pipeline``; ``steps.parquet`` beside it holds one row per planning step. A
*configuration* is one value of :data:`CONFIG_COLUMNS`: cases of one configuration found in
several job folders (shards) are merged, and a case found twice (e.g. the ORCA robot run once per
execution scheme, which it ignores) is kept once.

A setting that does not apply to a method is a null (pandas nullable dtypes: ``ni`` and ``cs``
of ACP or the ORCA robot, the ORCA robot's ``planner`` and ``es``, ``human_goals`` of a method
other than ICP): nulls are kept as keys when grouping (``dropna=False``) and shown as ``-``.

Shapes: ``cases`` has one row per (configuration, case); ``steps`` one row per planning step of
the kept cases; the summary and Table 1 one row per configuration.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from icp_pipeline.eval.metrics import AGGREGATED_METRICS, aggregate

__all__ = [
    "BEST",
    "CONFIG_COLUMNS",
    "STAGES",
    "AnalysisInputError",
    "Runs",
    "check_steps",
    "config_labels",
    "job_problems",
    "verify_runs",
    "find_jobs",
    "load_runs",
    "pair_cases",
    "paper_order",
    "summarise",
    "table1",
    "table1_latex",
    "table1_markdown",
    "write_table1",
]

CONFIG_COLUMNS: tuple[str, ...] = (
    "method",
    "es",
    "ni",
    "cs",
    "alpha",
    "humans",
    "predictor",
    "simulator",
    "planner",
    "human_goals",
    "uncalibrated_update",
    "n_min",
    "saturation",
    "robot_visible",
    "robot_in_predictor",
    "windows",
    "fallback",
    "seed",
    "job_hash",
)
"""Columns of ``cases.parquet`` that identify a configuration (``seed`` is the base seed;
``job_hash`` covers every other setting that changes results, e.g. ACP's γ or AICP's
correction, so variants never merge)."""
_LATER_COLUMNS = (
    "n_min", "saturation", "robot_visible", "robot_in_predictor", "windows", "fallback", "job_hash"
)  # fmt: skip
"""Configuration columns that tables written before they existed lack (read as nulls)."""

STAGES: tuple[str, ...] = (
    "predict",
    "simulate",
    "predict_calibration",
    "quantile",
    "mpc",
    "orca",
)
"""Planning-time stages of ``steps.parquet`` (columns ``time_<stage>``, seconds)."""

METHOD_LABELS = {
    "orca": "ORCA",
    "nominal": "Nominal",
    "offcp": "OffCP",
    "acp_a": "ACP-A",
    "acp_w": "ACP-W",
    "icp": "ICP",
}
_METHOD_RANK = {name: k for k, name in enumerate(METHOD_LABELS)}
_ES_RANK = {"pse": 1, "sse": 2}  # a null execution scheme (the ORCA robot) ranks 0

BEST: dict[str, str] = {
    "sr": "max",
    "itr": "min",
    "sd": "max",
    "pl": "min",
    "nt": "min",
    "cr": "max",
}
"""Direction of "better" per Table-1 metric; best values are marked per execution scheme."""

TABLE_METRICS: tuple[str, ...] = ("sr", "itr", "sd", "pl", "nt", "cr")  # the paper's column order
DECIMALS = 2  # the paper's precision; best marks compare values at this precision
_REQUIRED = ("case", "success", *CONFIG_COLUMNS, *AGGREGATED_METRICS)


log = logging.getLogger(__name__)


class AnalysisInputError(ValueError):
    """A path given to the analysis is missing, holds no job folder or no cases."""


# --------------------------------------------------------------------------- verification

VERIFY_MODES = (True, "warn", False)
"""How ``load_runs`` treats a job folder whose merged tables cannot be trusted
(:func:`job_problems`): True refuses it, "warn" reads it with a ``WARNING: UNVERIFIED`` note
naming every finding, False does not check (a caller that has just checked)."""
UNVERIFIED = "WARNING: UNVERIFIED"
VERIFY_ENV = "ICP_PIPELINE_ANALYSIS_VERIFY"
"""Set to "warn" by the analysis command for the kernels of a ``--unverified`` run, so that a
notebook that does not pass ``verify`` reads what the command let through and says so. No other
value is honoured: the environment can never turn the check off."""


def _mode(verify):
    """``verify``, or for None the default: "warn" when ``VERIFY_ENV`` says so, else True."""
    if verify is None:
        return "warn" if os.environ.get(VERIFY_ENV) == "warn" else True
    return verify


def job_problems(job: str | Path, tables: Sequence[str] = ("cases",)) -> list[str]:
    """Why the merged ``tables`` (``cases``, ``steps``) of job folder ``job`` cannot be trusted,
    one line per finding naming the file (empty: they can).

    A merged table must equal the concatenation of the per-case files of the folder's finished
    cases (each intact against its provenance), and its SHA-256 the one in ``manifest.json``,
    which must describe the folder (``record.manifest.manifest_problems``). This catches an
    edited merged table even with the manifest re-hashed over it, and a merged pair half
    rewritten by a killed run. A folder with neither a manifest nor per-case files cannot be
    checked, which is a finding too.

    Raises AnalysisInputError naming a per-case file that is damaged or unreadable."""
    from icp_pipeline.jobdir import (
        JobFolder,
        JobFolderError,
        concat_tables,
        file_sha256,
        read_arrow,
        table_difference,
    )
    from icp_pipeline.record.manifest import manifest_problems

    folder = JobFolder(Path(job))
    has_manifest = folder.manifest.is_file()
    per_case = any((folder.root / d).is_dir() for d in ("cases", "steps", "provenance"))
    if not has_manifest and not per_case:
        return [f"{folder.root}: neither manifest.json nor per-case files: nothing vouches for "
                "its merged tables"]  # fmt: skip
    problems, described = [], []
    finished = folder.finished_cases()
    if has_manifest:
        try:
            manifest = json.loads(folder.manifest.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            return [f"{folder.manifest}: not readable JSON ({err})"]
        listed = manifest.get("artefacts") if isinstance(manifest, dict) else None
        listed = listed if isinstance(listed, dict) else {}
        for table in tables:
            path = folder.merged(table)
            digest = listed.get(folder.relative(path))
            if digest is None:
                problems.append(f"{path}: not listed in {folder.manifest}")
            elif path.is_file() and file_sha256(path) != digest:
                problems.append(
                    f"{path}: differs from its SHA-256 in {folder.manifest} (edited, or "
                    "rewritten after it by a run that was then interrupted)"
                )
        described = manifest_problems(folder, manifest, finished)
    else:
        described = [f"{folder.manifest}: missing"]
    for table in tables:
        path = folder.merged(table)
        try:
            merged = read_arrow(path)
            parts = [read_arrow(folder.case_file(table, k)) for k in finished]
        except JobFolderError as err:
            raise AnalysisInputError(f"{err}; re-run the job to re-compute it") from None
        expected = concat_tables(parts)
        if merged.equals(expected):
            continue
        frame, want = merged.to_pandas(), expected.to_pandas()
        if not frame.equals(want):
            held = frame["case"].tolist() if "case" in frame.columns else []
            unfinished = sorted({int(k) for k in held if pd.notna(k)} - set(finished))
            why = [_absolute(folder, p) for k in unfinished for p in folder.case_problems(k)]
            problems.append(
                f"{path}: disagrees with the per-case files of the {len(finished)} finished "
                f"case(s) in {folder.root / table}/ ({table_difference(frame, want)})"
                + (f"; it holds unfinished cases: {'; '.join(why)}" if why else "")
            )
    return problems + described


def _absolute(folder, problem: str) -> str:
    """A ``JobFolder.case_problems`` line with its folder-relative file made absolute."""
    name, sep, rest = problem.partition(": ")
    if sep and not name.startswith(("/", "case ")) and (folder.root / name).parent.is_dir():
        return f"{folder.root / name}: {rest}"
    return problem


def verify_runs(
    jobs: Iterable[str | Path], tables: Sequence[str] = ("cases",), verify=None
) -> list[str]:
    """Check the merged ``tables`` of every job folder (:func:`job_problems`) as ``verify``
    says (``VERIFY_MODES``): raise AnalysisInputError naming the first folder that disagrees
    (True), or return a ``WARNING: UNVERIFIED`` note per such folder ("warn")."""
    notes: list[str] = []
    for job in map(Path, jobs):
        _verified(job, tables, verify, notes)
    return notes


def _verified(job: Path, tables: Sequence[str], verify, notes: list[str]) -> None:
    """Check ``job`` (``job_problems``) as ``verify`` says (``VERIFY_MODES``): raise, note the
    findings in ``notes`` (and the log), or nothing."""
    verify = _mode(verify)
    if verify not in VERIFY_MODES:
        raise ValueError(f"verify: must be one of {VERIFY_MODES}, got {verify!r}")
    if verify is False:
        return
    problems = job_problems(job, tables)
    if not problems:
        return
    if verify is True:
        raise AnalysisInputError(
            f"{job}: its merged tables cannot be trusted: {'; '.join(problems)}; re-run the job "
            "to rebuild them, or pass --unverified (verify='warn') to analyse it anyway"
        )
    notes.append(f"{UNVERIFIED} {job}: {'; '.join(problems)}")
    log.warning(notes[-1].removeprefix("WARNING: "))


# --------------------------------------------------------------------------- loading


def find_jobs(paths: Iterable[str | Path]) -> list[Path]:
    """Job folders (folders holding ``cases.parquet``) at or under each path.

    Parameters
    ----------
    paths : iterable of str or Path
        Job folders or parents of job folders (searched recursively).

    Returns
    -------
    list of Path
        Resolved job folders, sorted, without repetition.

    Raises
    ------
    AnalysisInputError
        If no path is given, a path does not exist, is not a folder or cannot be searched, or
        holds no job folder.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise AnalysisInputError("no run folder given")
    jobs: set[Path] = set()
    for path in paths:
        if not path.exists():
            raise AnalysisInputError(f"{path}: no such folder")
        if not path.is_dir():
            raise AnalysisInputError(f"{path}: not a folder (give a job folder or a runs/ folder)")
        try:
            found = [p.parent for p in path.rglob("cases.parquet") if p.is_file()]
        except OSError as err:
            raise AnalysisInputError(f"{path}: cannot be searched ({err})") from err
        if not found:
            raise AnalysisInputError(f"{path}: no job folder (no cases.parquet) under this folder")
        jobs.update(p.resolve() for p in found)
    return sorted(jobs)


def _parquet_rows(path: Path) -> int:
    """Rows of the parquet file ``path`` from its footer (cheap: no data read)."""
    try:
        return pq.read_metadata(path).num_rows
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise AnalysisInputError(
            f"{path}: damaged or unreadable ({err}); re-run the job to re-compute it"
        ) from err


def _per_case_rows(job: Path, kind: str) -> int | None:
    """Rows of the per-case files ``job/<kind>/*.parquet`` (None: the job has no such folder).

    Raises AnalysisInputError naming the first damaged file.
    """
    folder = job / kind
    if not folder.is_dir():
        return None
    return sum(_parquet_rows(p) for p in sorted(folder.glob("*.parquet")))


def _read_cases(job: Path) -> tuple[pd.DataFrame, list[str]]:
    """The job's merged table with a ``job`` column (possibly empty), its per-case files checked,
    and warnings (a merged table older than the per-case files).

    Raises AnalysisInputError naming the file when the merged table or a per-case file is
    damaged, or a column is missing.
    """
    path = job / "cases.parquet"
    try:
        df = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise AnalysisInputError(
            f"{path}: damaged or unreadable ({err}); re-run the job to rebuild it"
        ) from err
    notes = []
    per_case = _per_case_rows(job, "cases")
    if per_case is not None and per_case != len(df):
        notes.append(
            f"WARNING: {path} holds {len(df)} case(s), the per-case files in {job / 'cases'} "
            f"{per_case}: the merged table is out of date (an interrupted run?); re-run the job "
            "to rebuild it"
        )
        log.warning(notes[-1].removeprefix("WARNING: "))
    if df.empty:
        return df, notes
    df = df.assign(**{c: pd.NA for c in _LATER_COLUMNS if c not in df.columns})
    missing = [c for c in _REQUIRED if c not in df.columns]
    if missing:
        raise AnalysisInputError(f"{path}: missing columns {missing}")
    return df.assign(job=str(job)), notes


def check_steps(jobs: Iterable[str | Path], verify=None) -> list[str]:
    """Check that every job folder has a readable ``steps.parquet`` (and undamaged per-case
    files in ``steps/``) before anything reads the steps, and (``verify``, see
    ``VERIFY_MODES``) that it agrees with the per-case files and the manifest.

    Returns
    -------
    list of str
        ``WARNING: UNVERIFIED`` notes (``verify="warn"``).

    Raises
    ------
    AnalysisInputError
        Naming the first file missing or damaged, or (``verify=True``) disagreeing.
    """
    notes: list[str] = []
    for job in map(Path, jobs):
        path = job / "steps.parquet"
        if not path.is_file():
            raise AnalysisInputError(f"{path}: missing")
        _parquet_rows(path)
        _per_case_rows(job, "steps")
        _verified(job, ("steps",), verify, notes)
    return notes


@dataclass(frozen=True)
class Runs:
    """The cases of a set of job folders.

    Attributes
    ----------
    jobs : tuple of Path
        Job folders read that hold cases.
    cases : pandas.DataFrame
        One row per (configuration, case): the columns of ``cases.parquet`` plus ``job``.
        Settings that do not apply to a method are nulls (e.g. ``ni`` of ACP-W).
    notes : tuple of str
        What the merge did (duplicate cases dropped, shards merged, job folders skipped) and
        warnings about the inputs.
    skipped : tuple of Path
        Job folders with zero cases (e.g. a shard with no case of its own), left out.
    verify : True, "warn" or False
        How the job folders were checked (``VERIFY_MODES``); ``steps()`` checks the steps the
        same way.
    """

    jobs: tuple[Path, ...]
    cases: pd.DataFrame
    notes: tuple[str, ...]
    skipped: tuple[Path, ...] = ()
    verify: bool | str = True

    def steps(self) -> pd.DataFrame:
        """Planning steps of the kept cases, with the configuration columns and ``job``.

        Returns
        -------
        pandas.DataFrame
            The columns of ``steps.parquet`` plus :data:`CONFIG_COLUMNS`, ``job`` and ``success``.

        Raises
        ------
        AnalysisInputError
            If a job folder has no readable ``steps.parquet``, or (``verify`` True) one that
            disagrees with its per-case files or manifest (with "warn": a logged warning).
        """
        frames = []
        for job in self.jobs:
            kept = self.cases[self.cases["job"] == str(job)]
            if kept.empty:
                continue
            check_steps([job], self.verify)  # "warn": logged, in a notebook's output
            path = job / "steps.parquet"
            try:
                steps = pd.read_parquet(path)
            except Exception as err:
                raise AnalysisInputError(f"{path}: missing or unreadable ({err})") from err
            keys = kept[["case", *CONFIG_COLUMNS, "job", "success"]]
            # identity columns come from the cases table (steps may repeat some of them)
            steps = steps.drop(columns=[c for c in keys.columns if c != "case" and c in steps])
            frames.append(steps.merge(keys, on="case", how="inner"))
        return pd.concat(frames, ignore_index=True)

    def summary(self) -> str:
        """Job and case counts, one line per configuration (label, ES, cases), then the notes."""
        lines = [f"{len(self.jobs)} job folder(s), {len(self.cases)} case(s)"]
        for _, row in summarise(self.cases).iterrows():
            lines.append(f"  {row['label']} {_shown(row['es'])}: {row['n_cases']} case(s)")
        lines.extend(f"note: {n}" for n in self.notes)
        return "\n".join(lines)


def load_runs(paths: Iterable[str | Path], verify: bool | str | None = None) -> Runs:
    """Read every job folder at or under ``paths`` into one table of cases.

    Cases of one configuration (:data:`CONFIG_COLUMNS`) from several job folders are merged; a
    (configuration, case) seen more than once is kept from the first job folder (sorted by path)
    and the drop is reported in ``notes`` (with a warning in the note when the copies differ).

    Parameters
    ----------
    paths : iterable of str or Path
        Job folders or parents of job folders.

    A job folder with zero cases (e.g. ``shard.count`` > ``cases`` leaves shards without a
    case) is skipped with a logged warning naming it, counted in ``notes`` and listed in
    ``skipped``. A merged table holding fewer cases than the job's per-case files is a warning.

    ``verify`` (``VERIFY_MODES``): each job folder's ``cases.parquet`` is checked against its
    per-case files and manifest (:func:`job_problems`) and refused when they disagree (True),
    read with a ``WARNING: UNVERIFIED`` note (``"warn"``), or not checked (False); None: True,
    or "warn" in a kernel of ``--unverified`` (``VERIFY_ENV``). Its ``steps.parquet`` is checked
    when read (``Runs.steps``, ``check_steps``).

    Returns
    -------
    Runs

    Raises
    ------
    AnalysisInputError
        As :func:`find_jobs`; when a ``cases.parquet`` or a per-case file of ``cases/`` is
        damaged (naming the file), a table lacks a column, or no job folder holds a case.
    """
    verify = _mode(verify)
    jobs = find_jobs(paths)
    frames, kept, skipped, notes = [], [], [], []
    for job in jobs:
        frame, job_notes = _read_cases(job)
        notes += job_notes
        if not frame.empty:
            _verified(job, ("cases",), verify, notes)
        if frame.empty:
            log.warning("%s: no cases (its cases.parquet is empty); skipped", job)
            skipped.append(job)
        else:
            frames.append(frame)
            kept.append(job)
    if not frames:
        raise AnalysisInputError(
            f"no cases in any of the {len(jobs)} job folder(s) found (e.g. {jobs[0]})"
        )
    if skipped:
        names = ", ".join(str(p) for p in skipped[:5]) + (", ..." if len(skipped) > 5 else "")
        notes.append(f"WARNING: skipped {len(skipped)} job folder(s) with zero cases: {names}")
    cases = pd.concat(frames, ignore_index=True)
    key = [*CONFIG_COLUMNS, "case"]
    dup = cases.duplicated(key, keep="first")
    if dup.any():
        copies = cases[cases.duplicated(key, keep=False)]
        metric_cols = ["outcome", *AGGREGATED_METRICS]
        differ = copies.groupby(key, dropna=False)[metric_cols].nunique(dropna=False).gt(1).any()
        dropped_jobs = sorted({Path(j).name for j in cases.loc[dup, "job"]})
        note = (
            f"{int(dup.sum())} case(s) found in more than one job folder were kept once "
            f"(dropped from {', '.join(dropped_jobs)})"
        )
        if differ.any():
            note += f"; WARNING: the copies differ in {list(differ[differ].index)}"
        notes.append(note)
    cases = cases[~dup].reset_index(drop=True)
    jobs_per_config = cases.groupby(list(CONFIG_COLUMNS), dropna=False)["job"].nunique()
    if (jobs_per_config > 1).any():
        notes.append(f"{int((jobs_per_config > 1).sum())} configuration(s) merged from shards")
    return Runs(
        jobs=tuple(kept), cases=cases, notes=tuple(notes), skipped=tuple(skipped), verify=verify
    )


# --------------------------------------------------------------------------- configurations


def _shown(value: object) -> str:
    """A setting as printed: ``-`` for a null (the setting does not apply)."""
    return "-" if pd.isna(value) else str(value)


def _method_label(method: str, ni: object, cs: object) -> str:
    base = METHOD_LABELS.get(method, method)
    parts = [f"{name}={value}" for name, value in (("NI", ni), ("CS", cs)) if pd.notna(value)]
    return f"{base} ({', '.join(parts)})" if parts else base


def varying_columns(frame: pd.DataFrame, exclude: Sequence[str] = ()) -> list[str]:
    """Configuration columns that take several values in ``frame``.

    Method, NI, CS, ES and human_goals (shown by the method label) are left out; nulls (the
    setting does not apply, e.g. the ORCA robot's planner) are not a value.
    """
    fixed = {"method", "ni", "cs", "es", "human_goals", "job_hash", *exclude}
    return [c for c in CONFIG_COLUMNS if c not in fixed and frame[c].nunique(dropna=True) > 1]


def config_labels(frame: pd.DataFrame, exclude: Sequence[str] = ()) -> pd.Series:
    """Short label per row: method with NI/CS, e.g. ``ICP (NI=3, CS=8)``, ``ACP-W``.

    Configuration columns that vary across ``frame`` (other than those in ``exclude``, the
    method's own NI/CS and ES) are appended, e.g. ``ICP (NI=3, CS=8) humans=10``.

    Parameters
    ----------
    frame : pandas.DataFrame
        Rows with :data:`CONFIG_COLUMNS`.
    exclude : sequence of str
        Varying columns not to name (e.g. ``("humans",)`` when humans is a plot axis).

    Returns
    -------
    pandas.Series of str, index of ``frame``
    """
    extra = varying_columns(frame, exclude)

    def label(row: pd.Series) -> str:
        text = _method_label(str(row["method"]), row["ni"], row["cs"])
        return " ".join([text, *(f"{c}={row[c]}" for c in extra if pd.notna(row[c]))])

    if frame.empty:
        return pd.Series([], index=frame.index, dtype=object)
    labels = frame.apply(label, axis=1)
    # Configurations told apart only by a setting outside the named columns (e.g. ACP's γ):
    # name their identity too.
    hashes = frame["job_hash"].astype("string").fillna("?")
    named = [c for c in CONFIG_COLUMNS if c != "job_hash"]
    clash = hashes.groupby([frame[c] for c in named], dropna=False).transform("nunique") > 1
    return labels.where(~clash, labels + " [" + hashes.str[:6] + "]")


def paper_order(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows sorted like Table 1 of the paper.

    Per value of the other varying configuration columns (e.g. humans): ORCA (no execution
    scheme) first, then the PSE block, then the SSE block; in a block Nominal, OffCP, ACP-A,
    ACP-W, ICP; ICP rows by the reference NI=3 first, then the other NI, each with CS=8 first,
    then by CS (ICP1, ICP2..6 = CS sweep, ICP7 = NI 1, ICP8 = NI 10).
    """
    es_rank = frame["es"].map(_ES_RANK).astype("float64").fillna(len(_ES_RANK) + 1)
    key = pd.DataFrame(
        {
            "es": es_rank.mask(frame["es"].isna(), 0.0),  # no execution scheme (ORCA) first
            "method": frame["method"].map(_METHOD_RANK).fillna(len(_METHOD_RANK)),
            "ni_ref": frame["ni"].ne(3).fillna(True).astype(bool),
            "ni": frame["ni"],
            "cs_ref": frame["cs"].ne(8).fillna(True).astype(bool),
            "cs": frame["cs"],
        },
        index=frame.index,
    )
    outer = varying_columns(frame)
    key = pd.concat([frame[outer], key], axis=1)
    order = key.sort_values(list(key.columns), kind="stable").index
    return frame.loc[order].reset_index(drop=True)


# --------------------------------------------------------------------------- aggregation


def summarise(cases: pd.DataFrame, keys: Sequence[str] = CONFIG_COLUMNS) -> pd.DataFrame:
    """SPEC §8 aggregation (:func:`icp_pipeline.eval.metrics.aggregate`) per configuration.

    Parameters
    ----------
    cases : pandas.DataFrame
        One row per case (``Runs.cases``).
    keys : sequence of str
        Columns that define a group (default: a configuration).

    Returns
    -------
    pandas.DataFrame
        One row per group in paper order: ``keys``, ``label``, ``n_cases``, ``jobs`` (number of
        job folders), ``sr`` and, per metric m of nt/pl/itr/sd/cr, ``m_mean, m_std, m_count``
        (successful cases; SD: successful cases with an intrusion) and ``m_mean_all, m_std_all,
        m_count_all`` (all cases where defined); ``fallback_uses`` (mean per case) and
        ``fallback_collisions`` (cases whose collision came within 5 frames after a fallback)
        where the cases hold them.
    """
    rows = []
    for values, group in cases.groupby(list(keys), dropna=False, sort=False):
        agg = aggregate(group)
        row = dict(zip(keys, values, strict=True))
        row["n_cases"] = len(group)
        row["jobs"] = group["job"].nunique() if "job" in group else 1
        row["sr"] = float(agg.loc["sr", "mean"])
        for m in AGGREGATED_METRICS:
            for col in ("mean", "std", "count", "mean_all", "std_all", "count_all"):
                row[f"{m}_{col}"] = agg.loc[m, col]
        if "fallback_uses" in group:
            row["fallback_uses"] = float(group["fallback_uses"].mean())
            row["fallback_collisions"] = int(group["fallback_collision"].sum())
        rows.append(row)
    out = pd.DataFrame(rows)
    for k in keys:  # the key columns keep their (nullable) dtypes
        if k in out and k in cases:
            out[k] = out[k].astype(cases[k].dtype)
    out = paper_order(out) if set(CONFIG_COLUMNS) <= set(out.columns) else out
    if {"method", "ni", "cs"} <= set(out.columns):
        out.insert(len(keys), "label", config_labels(out))
    return out


def _rounded(value: float) -> float:
    return round(float(value), DECIMALS) if np.isfinite(value) else math.nan


def table1(cases: pd.DataFrame) -> pd.DataFrame:
    """Table 1 of the paper from a table of cases, one row per configuration.

    Parameters
    ----------
    cases : pandas.DataFrame
        One row per case (``Runs.cases``).

    Returns
    -------
    pandas.DataFrame
        :func:`summarise` columns (``sr`` as ``sr_mean`` too) plus ``best``: the metrics of
        :data:`BEST` (``;``-separated) for which the row holds the best value, at the displayed
        precision, among the rows with the same execution scheme (PSE or SSE; ORCA, which has
        none, is not ranked) and the same other varying configuration columns. Ties are all
        marked; a group with a single candidate marks nothing.
    """
    t = summarise(cases)
    t["sr_mean"] = t["sr"]
    t["best"] = ""
    ranked = t[t["es"].isin(["pse", "sse"])]
    groups = ["es", *varying_columns(t)]
    for _, block in ranked.groupby(groups, dropna=False, sort=False):
        for m, direction in BEST.items():
            vals = block[f"{m}_mean"].map(_rounded).dropna()
            if len(vals) < 2:
                continue
            target = vals.max() if direction == "max" else vals.min()
            for i in vals.index[vals == target]:
                t.loc[i, "best"] = ";".join(filter(None, [t.loc[i, "best"], m]))
    return t


# --------------------------------------------------------------------------- rendering


def _cells(t: pd.DataFrame, bold) -> tuple[list[str], list[list[str]]]:
    """Header and body of the paper layout; ``bold(text, is_number)`` marks a best cell."""
    extra = varying_columns(t)
    header = [*(c.capitalize() for c in extra), "Method", "NI", "CS", "ES"]
    header += [m.upper() for m in TABLE_METRICS] + ["n", "n_SD"]
    body = []
    for _, r in t.iterrows():
        best = set(str(r["best"]).split(";"))
        cells = [_shown(r[c]) for c in extra]
        cells += [
            METHOD_LABELS.get(r["method"], r["method"]),
            _shown(r["ni"]),
            _shown(r["cs"]),
            _shown(r["es"]).upper(),
        ]
        for m in TABLE_METRICS:
            mean = r[f"{m}_mean"]
            if not np.isfinite(mean):
                cells.append("-")
                continue
            text = f"{mean:.{DECIMALS}f}"
            if m != "sr":
                text += f" ± {r[f'{m}_std']:.{DECIMALS}f}"
            cells.append(bold(text) if m in best else text)
        cells += [str(r["n_cases"]), str(r["sd_count"])]
        body.append(cells)
    return header, body


CAPTION = (
    "mean ± std (ddof 0) over cases: NT, PL, ITR, CR over successful cases, SD over successful "
    "cases with at least one intrusion (n_SD of them); n = cases. Best per execution scheme in "
    "bold (highest SR, SD, CR; lowest ITR, PL, NT; ORCA not ranked)."
)


def table1_markdown(t: pd.DataFrame) -> str:
    """Table 1 (output of :func:`table1`) as a GitHub Markdown table with a caption line."""
    header, body = _cells(t, lambda s: f"**{s}**")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + f"\n\n{CAPTION}\n"


def _tex(text: str) -> str:
    return text.replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")


def table1_latex(t: pd.DataFrame) -> str:
    """Table 1 (output of :func:`table1`) as a booktabs ``table`` environment."""

    def bold(s: str) -> str:
        return "\\mathbf{" + s.replace(" ± ", r" \pm ") + "}"

    header, body = _cells(t, bold)
    rows = []
    for row in body:
        out = []
        for cell in row:
            if "\\mathbf" in cell or "±" in cell:
                out.append("$" + cell.replace(" ± ", r" \pm ") + "$")
            else:
                out.append(_tex(cell))
        rows.append(" & ".join(out) + r" \\")
    n_text = len(header) - len(TABLE_METRICS) - 2
    spec = "l" * n_text + "r" * (len(TABLE_METRICS) + 2)
    return "\n".join(
        [
            r"\begin{table}[t]",
            r"\centering",
            r"\caption{" + _tex(CAPTION).replace("±", r"$\pm$") + "}",
            r"\begin{tabular}{" + spec + "}",
            r"\toprule",
            " & ".join(_tex(h) for h in header) + r" \\",
            r"\midrule",
            *rows,
            r"\bottomrule",
            r"\end{tabular}",
            r"\end{table}",
            "",
        ]
    )


def write_table1(t: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """Write ``table1.csv`` (every number, ``best`` column), ``table1.md`` and ``table1.tex``.

    Parameters
    ----------
    t : pandas.DataFrame
        Output of :func:`table1`.
    out_dir : str or Path
        Folder (created if missing).

    Returns
    -------
    list of Path
        The three files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "table1.csv", out / "table1.md", out / "table1.tex"]
    t.to_csv(paths[0], index=False)
    paths[1].write_text(table1_markdown(t), encoding="utf-8")
    paths[2].write_text(table1_latex(t), encoding="utf-8")
    return paths


# --------------------------------------------------------------------------- pairing


def pair_cases(
    cases: pd.DataFrame,
    left: pd.Series,
    right: pd.Series,
    on: Sequence[str] = ("es", "alpha", "humans", "predictor", "simulator", "planner", "seed"),
) -> pd.DataFrame:
    """Cases of two selections paired by ``case`` index and the scenario columns ``on``.

    Parameters
    ----------
    cases : pandas.DataFrame
        One row per case.
    left, right : pandas.Series of bool, index of ``cases``
        The two selections (e.g. one ICP configuration and ACP-W).
    on : sequence of str
        Columns that must agree besides ``case`` (same crowd, same execution scheme).

    Returns
    -------
    pandas.DataFrame
        One row per pair: ``on``, ``case`` and every other column suffixed ``_left``/``_right``.
    """
    keys = [*on, "case"]
    return cases[left].merge(cases[right], on=keys, how="inner", suffixes=("_left", "_right"))
