"""One job: the test cases of one configuration, written to a job folder case by case.

Layout of a job folder:
  config.yaml          the resolved configuration (its hash names what the folder holds)
  cases/NNNNN.parquet  one row per finished case, written atomically (resume skips these)
  steps/NNNNN.parquet  one row per planning step of that case
  logs/case_NNNNN.mcap, logs/case_NNNNN.rrd   recordings (per the record group)
  cases.parquet, steps.parquet   all finished cases, rebuilt when a run ends (or a case fails)
  manifest.json        config hash, seeds, versions, git state, SHA-256 of every artefact
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from icp_pipeline.eval.metrics import aggregate
from icp_pipeline.eval.runner import EpisodeResult, result_metrics, run_episode
from icp_pipeline.instantiate import (
    ConfigError,
    job_parts,
    make_method,
    make_predictor,
    method_settings,
    shard_cases,
    validate,
)
from icp_pipeline.record.manifest import config_hash, write_config, write_manifest
from icp_pipeline.sim.scenario import circle_crossing

log = logging.getLogger(__name__)
FALLBACKS = ("infeasible_solves", "cache_uses", "cache_exhausted", "undersized",
             "skipped_goal_events")  # fmt: skip
STAGES = ("predict", "simulate", "predict_calibration", "quantile", "mpc", "orca")


def case_generators(seed: int, case: int) -> tuple[np.random.Generator, ...]:
    """Scenario, method and test-crowd generators of case ``case``: the scenario's is
    SeedSequence([seed, case]) (every method sees the same scenarios), the others are keyed
    apart from it."""
    return tuple(
        np.random.default_rng(np.random.SeedSequence([seed, case, *tag]))
        for tag in ((), (1,), (2,))
    )


def _atomic_parquet(frame: pd.DataFrame, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)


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


def run_case(
    cfg: dict, case: int, method, parts, recorders: list
) -> tuple[dict, pd.DataFrame, EpisodeResult]:
    """Run test case ``case``; ``recorders`` get every step and the end. Returns its table row,
    its steps and the episode."""
    scenario_rng, method_rng, crowd_rng = case_generators(cfg["seed"], case)
    scenario = circle_crossing(parts.n_humans, scenario_rng, parts.scenario)
    fanout = _Fanout(recorders)
    result = run_episode(
        scenario,
        method,
        parts.crowd,
        method_crowd=parts.method_crowd,
        method_rng=method_rng,
        crowd_rng=crowd_rng,
        recorder=fanout,
    )
    metrics = result_metrics(result)
    fanout.on_end(result, metrics)
    row = {"case": case, "seed": cfg["seed"], **method_settings(cfg), **metrics}
    return row, steps_frame(result, case), result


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


def make_recorders(cfg: dict, job_dir: Path, case: int, dt: float) -> list:
    logs = job_dir / "logs"
    meta = {"case": str(case), "seed": str(cfg["seed"]), "run_name": str(cfg["run_name"])}
    recorders = []
    if cfg["record"]["mcap"] or cfg["record"]["rerun"]:
        logs.mkdir(exist_ok=True)
    if cfg["record"]["mcap"]:
        from icp_pipeline.record.mcap_log import McapRecorder

        recorders.append(
            McapRecorder(logs / f"case_{case:05d}.mcap", case=case, metadata=meta, dt=dt)
        )
    if cfg["record"]["rerun"]:
        from icp_pipeline.record.rerun_log import RerunRecorder

        recorders.append(
            RerunRecorder(
                logs / f"case_{case:05d}.rrd", dt=dt, name=f"{cfg['run_name']}/case_{case:05d}"
            )
        )
    return recorders


def log_fallbacks(row: dict) -> None:
    """Every fallback of a case reaches the job log (the counts are in cases.parquet too)."""
    counted = {key: row[key] for key in FALLBACKS if row[key]}
    if counted:
        log.warning("case %d: %s", row["case"], ", ".join(f"{k} {v}" for k, v in counted.items()))


def collect(job_dir: Path) -> pd.DataFrame:
    """Rebuild cases.parquet and steps.parquet from the per-case files; returns the cases."""
    tables = {}
    for kind in ("cases", "steps"):
        parts = sorted((job_dir / kind).glob("*.parquet"))
        frame = (
            pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
            if parts
            else pd.DataFrame()
        )
        _atomic_parquet(frame, job_dir / f"{kind}.parquet")
        tables[kind] = frame
    return tables["cases"]


def prepare_job_dir(cfg: dict, job_dir: Path) -> None:
    """Create the folder or check that it holds this configuration (a resume)."""
    job_dir.mkdir(parents=True, exist_ok=True)
    (job_dir / "cases").mkdir(exist_ok=True)
    (job_dir / "steps").mkdir(exist_ok=True)
    stored = job_dir / "config.yaml"
    if stored.exists():
        import yaml

        old = yaml.safe_load(stored.read_text())
        if config_hash(old) != config_hash(cfg):
            raise ConfigError(
                "name",
                cfg["name"],
                f"the job folder {job_dir} holds another "
                "configuration; choose another name or remove the folder",
            )
    write_config(cfg, stored)


def run_job(cfg: dict, job_dir: Path, progress: Callable | None = None) -> pd.DataFrame:
    """Validate, then run every case of this shard that has no result yet (all of them with
    ``overwrite``); returns the job's cases table. Finished cases stay written if one fails."""
    validate(cfg)
    job_dir = Path(job_dir)
    prepare_job_dir(cfg, job_dir)
    parts = job_parts(cfg)
    method = make_method(cfg, make_predictor(cfg))
    todo = [
        k
        for k in shard_cases(cfg)
        if cfg["overwrite"] or not (job_dir / "cases" / f"{k:05d}.parquet").exists()
    ]
    try:
        for k in progress(todo) if progress else todo:
            row, steps, _ = run_case(
                cfg, k, method, parts, make_recorders(cfg, job_dir, k, parts.crowd.time_step)
            )
            _atomic_parquet(steps, job_dir / "steps" / f"{k:05d}.parquet")
            _atomic_parquet(pd.DataFrame([row]), job_dir / "cases" / f"{k:05d}.parquet")
            log_fallbacks(row)
    finally:
        cases = collect(job_dir)
        write_manifest(cfg, job_dir)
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
