"""The audit across machines (issue 23, item 3): numerics recorded in a job folder that differ
from the auditing process's beyond the contract are named first and the re-execution is compared
statistically (exit 3 when every metric's paired 95 % interval lies within its tolerance, 1 when
one does not); cases recorded under breached numerics are warned of and never bit-exact.

One small job (constant-velocity predictor, 3 humans, NI=1, CS=2, four cases) is computed once;
each test edits a copy as someone moving it to another machine would see it, re-hashing what it
edits (the case's provenance and the manifest) so that only the intended difference remains."""

import json
import shutil

import pandas as pd
import pytest

from icp_pipeline import audit as audit_module
from icp_pipeline.audit import load_tolerances, paired_interval, tolerance_for
from icp_pipeline.record.manifest import file_sha256

from .test_jobdir import audit, run

CASES = 4
OTHER_BLAS = "SkylakeX"  # another OpenBLAS kernel set (the contract pins Haswell)


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    job_dir = tmp_path_factory.mktemp("numerics") / "icp"
    out = run(job_dir, f"cases={CASES}")
    assert out.returncode == 0, out.stderr
    return job_dir


@pytest.fixture
def copy(job, tmp_path):
    target = tmp_path / "job"
    shutil.copytree(job, target)
    return target


def rehash(job_dir, *names):
    """Rewrite the manifest's SHA-256 of every file in ``names``."""
    path = job_dir / "manifest.json"
    manifest = json.loads(path.read_text())
    for name in names:
        manifest["artefacts"][name] = file_sha256(job_dir / name)
    path.write_text(json.dumps(manifest))


def edit_provenance(job_dir, case, edit):
    """Apply ``edit`` to the provenance record of ``case`` and re-hash it in the manifest."""
    name = f"provenance/{case:05d}.json"
    record = json.loads((job_dir / name).read_text())
    edit(record)
    (job_dir / name).write_text(json.dumps(record))
    rehash(job_dir, name)


def other_blas(record):
    for blas in record["numerics"]["blas"]:
        blas["architecture"] = OTHER_BLAS


def shift_metric(job_dir, metric, by, cases=range(CASES)):
    """Add ``by`` to ``metric`` in the per-case tables of ``cases`` and in cases.parquet, the
    per-case hashes in their provenance and the manifest rewritten to match."""
    for case in cases:
        name = f"cases/{case:05d}.parquet"
        row = pd.read_parquet(job_dir / name)
        row.loc[0, metric] += by
        row.to_parquet(job_dir / name, index=False)

        def rehash_table(record, name=name):
            record["artefacts"][name] = file_sha256(job_dir / name)

        edit_provenance(job_dir, case, rehash_table)
        rehash(job_dir, name)
    merged = pd.concat(
        [pd.read_parquet(job_dir / f"cases/{k:05d}.parquet") for k in range(CASES)],
        ignore_index=True,
    )
    merged.to_parquet(job_dir / "cases.parquet", index=False)
    rehash(job_dir, "cases.parquet")


def interval_line(out, metric):
    """The line of ``metric`` in the printed table of intervals."""
    return next(line for line in out.splitlines() if line.split()[:1] == [metric])


# --------------------------------------------------------------------------- the four outcomes


def test_a_fresh_job_reproduces_bit_for_bit(job, capsys):
    status, out, _ = audit(job, capsys=capsys)
    assert status == 0, out
    assert "NUMERICS" not in out and "statistical comparison" not in out
    assert out.splitlines()[-1].startswith("audit passed: the run reproduces bit for bit")


def test_numerics_of_another_blas_are_named_first_and_compared_statistically(copy, capsys):
    for case in range(CASES):
        edit_provenance(copy, case, other_blas)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 3, out
    lines = out.splitlines()
    assert lines[1].startswith("NUMERICS: numerics differ beyond the contract")
    assert lines[2].startswith("  blas: recorded [") and OTHER_BLAS in lines[2]
    assert "here [" in lines[2] and "(cases 0, 1, 2, 3)" in lines[2]
    assert "MISMATCH" not in out
    # the re-execution is in fact identical: every interval is [0, 0] and says so
    for metric in ("success", "nt", "pl", "itr", "cr", "min_dist", "cr_tau1"):
        assert interval_line(out, metric).split()[-1] == "within", interval_line(out, metric)
    assert "wall_time" not in out and "outcome " not in out  # timings, a string: not metrics
    assert lines[-1] == (
        "audit passed: statistically equivalent (numerics differ: blas; numerics contract "
        f"breached in cases 0, 1, 2, 3; {CASES} of {CASES} re-executed cases identical bit for "
        f"bit; {len([x for x in lines if x.startswith('WARNING')])} warning(s) above)"
    )


def test_a_metric_moved_beyond_its_tolerance_fails_naming_it(copy, capsys):
    for case in range(CASES):
        edit_provenance(copy, case, other_blas)
    tolerance = tolerance_for("pl", load_tolerances())
    shift_metric(copy, "pl", 5 * tolerance)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 1, out
    assert out.splitlines()[1].startswith("NUMERICS: numerics differ beyond the contract")
    assert "SHA-256" not in out and "differ from the per-case files" not in out  # only pl moved
    assert f"MISMATCH: pl: re-executed − stored {-5 * tolerance:+.4g}" in out
    assert f"not within ±{tolerance:g}" in out
    assert interval_line(out, "pl").split()[-1] == "outside"
    assert interval_line(out, "nt").split()[-1] == "within"
    assert out.splitlines()[-1].startswith(
        "audit FAILED: 1 problem(s); metric(s) outside their tolerance: pl (numerics differ: blas"
    )


def test_a_case_recorded_with_breaches_is_warned_of_and_never_bit_exact(copy, capsys):
    breach = "blas: libscipy_openblas.so runs Zen kernels on 2 threads (a test's record)"

    def breached(record):
        record["numerics_breaches"] = [breach]

    edit_provenance(copy, 2, breached)
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 3, out  # identical bits, but the record says they need not be
    lines = out.splitlines()
    assert lines[1].startswith("NUMERICS: numerics breach the contract")
    assert lines[2] == "  contract breached when computed: case 2"
    assert f"WARNING: case 2: computed under numerics that break the contract, so never " \
        f"bit-exact: {breach}" in lines  # fmt: skip
    assert sum("computed under numerics that break" in line for line in lines) == 1
    assert "numerics contract breached in case 2" in lines[-1]


def test_where_the_numerics_match_a_case_must_still_be_bit_exact(copy, capsys):
    for case in (0, 1):
        edit_provenance(copy, case, other_blas)
    shift_metric(copy, "pl", 1e-9, cases=[3])  # far inside the tolerance, but case 3 matches
    status, out, _ = audit(copy, capsys=capsys)
    assert status == 1, out
    assert "(cases 0, 1)" in out.splitlines()[2]
    assert "MISMATCH: case 3: pl stored" in out
    assert interval_line(out, "pl").split()[-1] == "within"  # the statistics alone would pass


# --------------------------------------------------------------------------- pieces


def test_the_exit_codes_are_documented_in_help(capsys):
    with pytest.raises(SystemExit) as exit:
        audit_module.main(["--help"])
    assert exit.value.code == 0
    text = capsys.readouterr().out
    for line in ("0  bit-exact", "3  statistically equivalent", "1  differs or damaged",
                 "2  unusable input"):  # fmt: skip
        assert line in text
    assert "audit_tolerances.yaml" in text


def test_every_metric_column_of_a_job_has_a_declared_tolerance(job):
    tolerances = load_tolerances()
    row = pd.read_parquet(job / "cases" / "00000.parquet").iloc[0].to_dict()
    metrics = audit_module.metric_columns([(0, row, row)], {"case", *_identity(job)})
    assert {"success", "nt", "pl", "itr", "sd", "cr", "min_dist", "cr_tau5"} <= set(metrics)
    assert not {"outcome", "wall_time", "plan_time_mean", "method", "case"} & set(metrics)
    assert [m for m in metrics if tolerance_for(m, tolerances) is None] == []
    assert tolerance_for("success", tolerances) == 0.03 and tolerance_for("nt", tolerances) == 0.1


def _identity(job):
    from icp_pipeline.jobdir import JobFolder

    return JobFolder(job).stored_spec().identity_table.column_names


def test_the_paired_interval_is_students_t():
    mean, low, high = paired_interval([0.0, 0.1, -0.1, 0.2])  # s = 0.1291, t_3 = 3.1824
    assert mean == pytest.approx(0.05)
    assert (low, high) == pytest.approx((0.05 - 0.2054, 0.05 + 0.2054), abs=1e-4)
    assert paired_interval([0.0, 0.0, 0.0]) == (0.0, 0.0, 0.0)
    one = paired_interval([0.3])
    assert one[0] == 0.3 and all(map(pd.isna, one[1:]))
