"""Audit a job folder: artefacts match the manifest, and re-executed cases reproduce exactly.

Wall-clock figures (timings) are the only values that legitimately differ between runs; they
are left out of every comparison.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import yaml

from icp_pipeline.instantiate import job_parts, make_method, make_predictor, shard_cases, validate
from icp_pipeline.pipeline import run_case
from icp_pipeline.record.manifest import MANIFEST, artefacts, config_hash, file_sha256

TIMING_COLUMNS = ("wall_time", "plan_time_mean")


@dataclass
class AuditReport:
    """What was checked and every mismatch found (empty ``problems`` = the audit passed)."""

    checked_files: int = 0
    checked_cases: list[int] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def render(self) -> str:
        lines = [
            f"artefacts checked: {self.checked_files}",
            f"cases re-executed: {len(self.checked_cases)} {self.checked_cases}",
        ]
        lines += [f"MISMATCH: {p}" for p in self.problems] or ["audit passed: the run reproduces"]
        return "\n".join(lines)


def load_job_config(job_dir: Path) -> dict:
    path = Path(job_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not a job folder of icp_pipeline (no config.yaml)")
    return yaml.safe_load(path.read_text())


def check_manifest(job_dir: Path, cfg: dict, report: AuditReport) -> None:
    path = job_dir / MANIFEST
    if not path.is_file():
        report.problems.append(f"{path} is missing")
        return
    manifest = json.loads(path.read_text())
    if manifest["config_hash"] != config_hash(cfg):
        report.problems.append("config.yaml does not match the manifest's config hash")
    listed = manifest["artefacts"]
    present = {str(p.relative_to(job_dir)) for p in artefacts(job_dir)}
    for name in sorted(set(listed) - present):
        report.problems.append(f"{name}: listed in the manifest but missing")
    for name in sorted(present - set(listed)):
        report.problems.append(f"{name}: present but not in the manifest")
    for name in sorted(set(listed) & present):
        report.checked_files += 1
        if file_sha256(job_dir / name) != listed[name]:
            report.problems.append(f"{name}: SHA-256 differs from the manifest")


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare_rows(case: int, stored: dict, fresh: dict, report: AuditReport) -> None:
    for key in sorted(set(stored) | set(fresh)):
        if key in TIMING_COLUMNS:
            continue
        if key not in stored or key not in fresh or not _same(stored[key], fresh[key]):
            report.problems.append(
                f"case {case}: {key} stored {stored.get(key)!r}, re-executed {fresh.get(key)!r}"
            )


def compare_steps(
    case: int, stored: pd.DataFrame, fresh: pd.DataFrame, report: AuditReport
) -> None:
    keep = [c for c in stored.columns if not c.startswith("time_")]
    if list(fresh.columns) != list(stored.columns) or len(fresh) != len(stored):
        report.problems.append(f"case {case}: steps table shape differs")
        return
    if not stored[keep].equals(fresh[keep]):
        report.problems.append(f"case {case}: steps differ from the stored steps")


def _through_parquet(frame: pd.DataFrame, tmp: str) -> pd.DataFrame:
    """The frame as it reads back from parquet (the stored tables' dtypes)."""
    path = Path(tmp) / "roundtrip.parquet"
    frame.to_parquet(path, index=False)
    return pd.read_parquet(path)


def audit(job_dir: Path, max_cases: int | None = None) -> AuditReport:
    """Check the manifest, then re-execute the first ``max_cases`` stored cases (all by default)."""
    job_dir = Path(job_dir)
    cfg = load_job_config(job_dir)
    validate(cfg)
    report = AuditReport()
    check_manifest(job_dir, cfg, report)
    stored_cases = [
        k for k in shard_cases(cfg) if (job_dir / "cases" / f"{k:05d}.parquet").exists()
    ]
    if max_cases is not None:
        stored_cases = stored_cases[:max_cases]
    parts = job_parts(cfg)
    method = make_method(cfg, make_predictor(cfg))
    with tempfile.TemporaryDirectory() as tmp:
        for k in stored_cases:
            recorders = []
            stored_log = job_dir / "logs" / f"case_{k:05d}.mcap"
            if stored_log.exists():
                from icp_pipeline.record.mcap_log import McapRecorder, mcap_content_hash

                fresh_log = Path(tmp) / stored_log.name
                recorders.append(
                    McapRecorder(fresh_log, case=k, metadata={}, dt=parts.crowd.time_step)
                )
            row, steps, _ = run_case(cfg, k, method, parts, recorders)
            stored_row = pd.read_parquet(job_dir / "cases" / f"{k:05d}.parquet").iloc[0].to_dict()
            compare_rows(
                k, stored_row, _through_parquet(pd.DataFrame([row]), tmp).iloc[0].to_dict(), report
            )
            compare_steps(
                k,
                pd.read_parquet(job_dir / "steps" / f"{k:05d}.parquet"),
                _through_parquet(steps, tmp),
                report,
            )
            if recorders and mcap_content_hash(stored_log) != mcap_content_hash(fresh_log):
                report.problems.append(f"case {k}: MCAP log content differs")
            report.checked_cases.append(k)
    return report
