"""Audit: a re-executed value that differs from the stored one is reported, for every table
of the job folder and every column of it, and a tampered artefact of any kind is named.

One small job is computed once (tests/integration/test_jobdir.py's settings: constant-velocity
predictor, 3 humans, NI = 1, CS = 2, two cases, MCAP logs) with the code under test, so that its
audit is clean before any tampering; each test edits a copy. A value edit re-hashes what it
edits (per-case file, provenance, merged table, manifest), so that only the re-execution can
tell; an artefact edit does not, so that the hashes must tell.
"""

import json
import shutil

import pandas as pd
import pytest

from icp_pipeline.jobdir import TABLES
from icp_pipeline.record.manifest import file_sha256

from ..integration.test_audit_numerics import edit_provenance, rehash
from ..integration.test_jobdir import audit, run

CASES = 2
TIMINGS = ("wall_time", "plan_time_mean")  # wall-clock: never compared (audit.TIMING_COLUMNS)


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    job_dir = tmp_path_factory.mktemp("audited") / "job"
    out = run(job_dir, f"cases={CASES}")
    assert out.returncode == 0, out.stderr
    return job_dir


@pytest.fixture
def copy(job, tmp_path):
    return shutil.copytree(job, tmp_path / "job")


def other(column: pd.Series) -> pd.Series:
    """Every value of ``column`` replaced by another of its dtype (missing ones by a value)."""
    if pd.api.types.is_bool_dtype(column):
        return ~column.fillna(False).astype(bool)
    if pd.api.types.is_numeric_dtype(column):
        return column.fillna(0) + (1 if pd.api.types.is_integer_dtype(column) else 0.5)
    return column.fillna("").astype(str) + "x"


def tamper_table(job_dir, table: str, case: int, columns) -> None:
    """Change ``columns`` of case ``case``'s ``table`` file, re-hashing the file in its
    provenance and the manifest, and rebuild the merged table from the per-case files."""
    name = f"{table}/{case:05d}.parquet"
    frame = pd.read_parquet(job_dir / name)
    for c in columns:
        frame[c] = other(frame[c]).astype(frame[c].dtype)
    frame.to_parquet(job_dir / name, index=False)

    def rehash_file(record):
        record["artefacts"][name] = file_sha256(job_dir / name)

    edit_provenance(job_dir, case, rehash_file)
    merged = pd.concat(
        [pd.read_parquet(job_dir / f"{table}/{k:05d}.parquet") for k in range(CASES)],
        ignore_index=True,
    )
    merged.to_parquet(job_dir / f"{table}.parquet", index=False)
    rehash(job_dir, name, f"{table}.parquet")


def columns_of(job_dir, table: str) -> list[str]:
    return list(pd.read_parquet(job_dir / f"{table}/00000.parquet").columns)


def test_the_fresh_job_audits_clean_and_holds_the_tables_the_audit_knows(job, capsys):
    status, out, _ = audit(job, capsys=capsys)
    assert status == 0, out
    assert set(TABLES) == {p.stem for p in job.glob("*.parquet")}


def test_every_column_of_the_cases_table_changed_is_named_by_the_audit(copy, capsys):
    compared = [c for c in columns_of(copy, "cases") if c not in TIMINGS]
    tamper_table(copy, "cases", 0, compared)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 1
    assert [c for c in compared if f"case 0: {c} stored" not in out] == []
    assert "case 1:" not in out  # the untouched case reproduces


def test_every_column_of_the_steps_table_changed_is_named_by_the_audit(copy, capsys):
    compared = [c for c in columns_of(copy, "steps") if not c.startswith("time_")]
    tamper_table(copy, "steps", 1, compared)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 1
    line = next(x for x in out.splitlines() if "case 1: steps differ" in x)
    assert [c for c in compared if repr(c) not in line] == []


@pytest.mark.parametrize("table", TABLES)
def test_changed_wall_clock_timings_alone_still_audit_clean(copy, capsys, table):
    """The two-sided check: the comparison that names a changed value excepts only timings."""
    timing = [c for c in columns_of(copy, table) if c in TIMINGS or c.startswith("time_")]
    tamper_table(copy, table, 0, timing)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 0, out


def _artefacts(job_dir) -> list[str]:
    """One file of each kind the manifest lists (case 0's where per case), and the manifest."""
    listed = json.loads((job_dir / "manifest.json").read_text())["artefacts"]
    kinds = {}
    for rel in sorted(listed):
        folder = rel.rpartition("/")[0]
        kind = (folder, rel.rpartition(".")[2]) if folder else rel  # per-case files: one each
        kinds.setdefault(kind, rel)
    return sorted({*kinds.values(), "manifest.json"})


def test_every_artefact_kind_tampered_is_named_by_the_audit(job, tmp_path, capsys):
    names = _artefacts(job)
    assert {"cases.parquet", "steps.parquet", "manifest.json", "config.yaml"} <= set(names)
    assert {n.split("/")[0] for n in names} >= {"cases", "steps", "provenance", "logs"}
    missed = []
    for name in names:
        folder = shutil.copytree(job, tmp_path / name.replace("/", "_"))
        data = bytearray((folder / name).read_bytes())
        data[len(data) // 2] ^= 0x01  # one bit, in the middle
        (folder / name).write_bytes(bytes(data))
        status, out, err = audit(folder, capsys=capsys)
        if status == 0 or name not in out + err:
            missed.append(f"{name}: exit {status}")
    assert missed == []
