"""The spec of one job: the resolved configuration, frozen, with what identifies its results.

A ``JobSpec`` is built once from the composed config (``instantiate.spec_from_config``) and
taken by the pipeline, the audit and the result tables. It knows nothing of Hydra.

Identity: every setting that changes results — the seed and the nodes of the scenario, the test
crowd, the method and (when the method takes them) the predictor and planner — with every
setting that names a file replaced by the file's SHA-256 (a checkpoint counts by content, not
path). ``cases``, the shard, ``record`` and the run options do not change a case's result; the
shorthands and ``physics`` act only through the nodes they are interpolated into.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import pydoc
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from icp_pipeline import trust
from icp_pipeline.sim.scenario import Scenario

GROUPS = ("scenario", "simulator", "predictor", "planner", "method")
# Column dtypes of settings that some methods have and others not (null where not applicable).
COLUMN_DTYPES = {
    "job_hash": "string",
    "method": "string",
    "predictor": "string",
    "planner": "string",
    "simulator": "string",
    "scenario": "string",
    "humans": "Int64",
    "seed": "Int64",
    "es": "string",
    "ni": "Int64",
    "cs": "Int64",
    "alpha": "Float64",
    "undersized_rule": "string",
    "human_goals": "string",
    "aggregation": "string",
    "gamma": "Float64",
    "window": "Int64",
    "uncalibrated_update": "boolean",
    "n_min": "Int64",
    "offline_cs": "Int64",
    "saturation": "string",
    "bound_speed": "Float64",
    "delta_min": "Float64",
    "robot_visible": "boolean",
    "robot_in_predictor": "boolean",
    "correction": "string",
    "gamma_start": "Float64",
    "theta_min": "Float64",
    "feedback_from": "Int64",
    "relax": "string",
    "fallback": "string",
}
_INFERRED = {bool: "boolean", int: "Int64", float: "Float64", str: "string"}
_NOT_SETTINGS = ("_target_", "_partial_", "dt")
# Method settings whose name is taken by a result column (the count of undersized quantiles).
_SETTING_COLUMNS = {"undersized": "undersized_rule"}


def takes(target_name: str, argument: str) -> bool:
    """Whether the callable named ``target_name`` (a dotted path, the method's) accepts
    ``argument``. The lookup is the trust policy's (``trust.locate``): under the audit's, a
    target outside it is refused before anything is imported."""
    target = trust.locate(target_name, "method._target_", finder=pydoc.locate)
    if target is None:
        return False
    try:
        params = inspect.signature(target).parameters
    except (TypeError, ValueError):
        return True
    return argument in params or any(p.kind == p.VAR_KEYWORD for p in params.values())


def _file_contents(value):
    """``value`` with every string naming an existing file replaced by its content hash."""
    if isinstance(value, dict):
        return {k: _file_contents(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_file_contents(v) for v in value]
    if isinstance(value, str) and ("/" in value or "\\" in value) and Path(value).is_file():
        digest = hashlib.sha256(Path(value).read_bytes()).hexdigest()
        return f"sha256:{digest}"
    return value


@dataclass(frozen=True)
class JobSpec:
    """One job. ``config``: the resolved task config as stored in the job folder's config.yaml,
    with ``choices`` (group -> option name) among its keys."""

    config: dict

    @classmethod
    def from_config(cls, config: dict, choices: dict[str, str | None]) -> JobSpec:
        return cls({**{k: v for k, v in config.items() if k != "choices"}, "choices": choices})

    # -- the run --------------------------------------------------------------------------------
    @property
    def choices(self) -> dict[str, str | None]:
        return self.config["choices"]

    @property
    def cases(self) -> int:
        return self.config["cases"]

    @property
    def seed(self) -> int:
        return self.config["seed"]

    @property
    def case_ids(self) -> list[int]:
        """The cases of this shard: k in 0..cases-1 with k % shard.count == shard.index."""
        shard = self.config["shard"]
        return [k for k in range(self.cases) if k % shard["count"] == shard["index"]]

    # -- identity -------------------------------------------------------------------------------
    @cached_property
    def uses(self) -> dict[str, bool]:
        """Which of predictor and planner the method takes."""
        target = self.config["method"].get("_target_", "")
        return {group: takes(target, group) for group in ("predictor", "planner")}

    @cached_property
    def identity(self) -> dict:
        """Every setting that changes a case's result (see the module docstring)."""
        kept = {"seed": self.seed}
        for group in GROUPS:
            if self.uses.get(group, True):
                kept[group] = self.config[group]
        return _file_contents(kept)

    @cached_property
    def job_hash(self) -> str:
        text = json.dumps(self.identity, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:10]

    @property
    def folder_name(self) -> str:
        """Readable settings plus the identity hash (and the shard, when sharded)."""
        method = self.config["method"]
        parts = [self.choices.get("method") or "method"]
        for key in ("es", "ni", "cs", "fallback"):
            if key in method:
                named = key in ("es", "fallback")  # their values name themselves
                parts.append(str(method[key]) if named else f"{key}{method[key]}")
        humans = self.config["scenario"].get("humans")
        if humans is not None:
            parts.append(f"h{humans}")
        for group in ("predictor", "simulator"):
            if self.uses.get(group, True) and self.choices.get(group):
                parts.append(self.choices[group])
        if self.choices.get("scenario") not in (None, "circle_crossing"):
            parts.append(self.choices["scenario"])
        parts.append(self.job_hash)
        shard = self.config["shard"]
        if shard["count"] > 1:
            parts.append(f"shard{shard['index']}of{shard['count']}")
        return "_".join(parts)

    @cached_property
    def identity_table(self) -> pa.Table:
        """``identity_frame`` of ``columns()``, one row, as an Arrow table whose pandas metadata
        restores the nullable dtypes (built once: it costs milliseconds). ``take`` repeats it:
        ``identity_table.take(np.zeros(rows, np.int64)).to_pandas()`` is
        ``identity_frame(self.columns(), rows)``."""
        return pa.Table.from_pandas(identity_frame(self.columns(), 1), preserve_index=False)

    def columns(self) -> dict[str, object]:
        """The identity columns of the result tables: group choices, humans, seed, the hash and
        every scalar setting of the method (None where a setting does not apply)."""
        values = dict.fromkeys(COLUMN_DTYPES)
        values.update(
            job_hash=self.job_hash,
            seed=self.seed,
            humans=self.config["scenario"].get("humans"),
            **{g: self.choices.get(g) for g in GROUPS if self.uses.get(g, True)},
        )
        for key, value in self.config["method"].items():
            if key not in _NOT_SETTINGS and isinstance(value, bool | int | float | str):
                values[_SETTING_COLUMNS.get(key, key)] = value
        return values


def identity_frame(columns: dict[str, object], rows: int) -> pd.DataFrame:
    """``rows`` rows of the identity columns in pandas nullable dtypes."""
    data = {}
    for key, value in columns.items():
        dtype = COLUMN_DTYPES.get(key) or _INFERRED.get(type(value), "object")
        data[key] = pd.array([value] * rows, dtype=dtype)
    return pd.DataFrame(data)


def case_generators(seed: int, case: int) -> tuple[np.random.Generator, ...]:
    """Scenario, method and test-crowd generators of case ``case``: the scenario's is
    SeedSequence([seed, case]) (every method sees the same scenarios), the others are keyed
    apart from it."""
    return tuple(
        np.random.default_rng(np.random.SeedSequence([seed, case, *tag]))
        for tag in ((), (1,), (2,))
    )


def draw_scenarios(spec: JobSpec, generator) -> dict[int, Scenario]:
    """Every case's scenario of this shard, drawn before any case runs."""
    return {k: generator.sample(case_generators(spec.seed, k)[0]) for k in spec.case_ids}
