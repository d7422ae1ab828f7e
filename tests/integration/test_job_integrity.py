"""What a job folder claims stays true (issue 24): the code's content counts as a version (item
5), an I/O failure while writing a case is a clean error that leaves nothing claiming completeness
(item 7), and the manifest describes the folder after `cases` is lowered (item 9). Small jobs:
constant-velocity predictor, 3 humans, NI=1, CS=2."""

import errno
import json
import os
import pathlib
import shutil
import subprocess
import sys

import pandas as pd
import pytest

from icp_pipeline import audit as audit_module
from icp_pipeline.jobdir import JobFolder, JobFolderError

from ..conftest import REPO_ROOT, compose_spec

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false"]
FAKE_CONTENT = "f" * 64


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "icp_pipeline", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=600,
    )


def run(job_dir, *args):
    return cli(*FAST, *args, f"hydra.run.dir={job_dir}")


def audit(job_dir, capsys, *args):
    status = audit_module.main([str(job_dir), *map(str, args)])
    return status, capsys.readouterr().out


def temporaries(job_dir):
    return sorted(p for p in job_dir.rglob("*.tmp"))


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """A finished job of two cases with MCAP logs; tests change copies of it."""
    job_dir = tmp_path_factory.mktemp("integrity") / "icp"
    out = run(job_dir, "cases=2")
    assert out.returncode == 0, out.stderr
    return job_dir


def copy(job, tmp_path, name="job"):
    return shutil.copytree(job, tmp_path / name)


# --------------------------------------------------------------------------- item 5: content


def test_the_content_hash_counts_code_configs_and_checkpoints_in_either_layout(tmp_path):
    from icp_pipeline.record.manifest import PACKAGE, content_sha256, running_provenance

    conf = REPO_ROOT / "conf"
    here = content_sha256(PACKAGE, conf)
    assert running_provenance()["code"]["content_sha256"] == here
    # an installed wheel: the configs inside the package (icp_pipeline/conf, with __init__.py)
    site = tmp_path / "site" / "icp_pipeline"
    shutil.copytree(PACKAGE, site, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(conf, site / "conf")
    assert content_sha256(site, site / "conf") == here
    # what does not count: byte code, notes, other files
    (site / "__pycache__").mkdir(exist_ok=True)
    (site / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"\0")
    (site / "NOTES.txt").write_text("not code\n")
    (site / "conf" / "README.md").write_text("not a config\n")
    assert content_sha256(site, site / "conf") == here
    # what counts: a module, a config, a checkpoint; each byte of them
    for name in ("sim/orca.py", "conf/method/icp.yaml", "predict/checkpoints/transformer.pt"):
        path = site / name
        original = path.read_bytes()
        path.write_bytes(original + b" ")
        assert content_sha256(site, site / "conf") != here, name
        path.write_bytes(original)
    (site / "sim" / "extra.py").write_text("")
    assert content_sha256(site, site / "conf") != here


def test_a_resume_under_other_code_content_is_refused_and_warned_by_the_audit(
    job, tmp_path, capsys
):
    """As if case 0 had been computed by edited, uncommitted code (same commit): the resume
    is refused naming the content hash, allowed with allow_mixed_versions=true, and the audit
    warns of it; the job identity does not change."""
    job_dir = copy(job, tmp_path)
    path = job_dir / "provenance" / "00000.json"
    record = json.loads(path.read_text())
    running = record["code"]["content_sha256"]
    assert len(running) == 64
    record["code"]["content_sha256"] = FAKE_CONTENT
    path.write_text(json.dumps(record))

    out = run(job_dir, "cases=3")
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"content: recorded '{FAKE_CONTENT}' (case 0)" in out.stderr, out.stderr
    assert "allow_mixed_versions=true" in out.stderr and "Traceback" not in out.stderr
    assert not (job_dir / "cases" / "00002.parquet").exists()

    out = run(job_dir, "cases=3", "allow_mixed_versions=true")
    assert out.returncode == 0, out.stderr
    new = json.loads((job_dir / "provenance" / "00002.json").read_text())
    assert new["code"]["content_sha256"] not in (None, FAKE_CONTENT)
    manifest = json.loads((job_dir / "manifest.json").read_text())
    assert "content" in manifest["provenance"]["mixed"]
    assert manifest["provenance"]["versions"]["content"][FAKE_CONTENT] == [0]
    # not part of the identity: one job hash for the cases of both contents
    assert pd.read_parquet(job_dir / "cases.parquet")["job_hash"].nunique() == 1

    status, text = audit(job_dir, capsys)
    assert f"WARNING: content: recorded '{FAKE_CONTENT}' (case 0)" in text, text
    assert "MISMATCH: provenance/00000.json: SHA-256 differs from the manifest" not in text
    assert status == 0, text  # the edit of the record was re-hashed by the last run


# --------------------------------------------------------------------------- item 7: I/O errors


def test_a_logs_folder_that_cannot_be_written_is_a_clean_error(job, tmp_path):
    """logs/ replaced by a file (as root, chmod would not stop the writes): the resume exits 2
    naming the path and the OS reason, and no case, temporary or table claims to be done."""
    job_dir = copy(job, tmp_path)
    shutil.rmtree(job_dir / "logs")
    (job_dir / "logs").write_text("not a folder\n")
    out = run(job_dir, "cases=3", "allow_mixed_versions=true")  # (code may change meanwhile)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    error = [line for line in out.stderr.splitlines() if line.startswith("error: ")]
    assert len(error) == 1, out.stderr
    assert str(job_dir / "logs") in error[0], error
    assert os.strerror(errno.EEXIST) in error[0] or os.strerror(errno.ENOTDIR) in error[0]
    assert not (job_dir / "cases" / "00002.parquet").exists()
    assert not (job_dir / "provenance" / "00002.json").exists()
    assert temporaries(job_dir) == []
    manifest = json.loads((job_dir / "manifest.json").read_text())
    assert 2 not in manifest["cases"]


def _job(tmp_path, *overrides):
    from icp_pipeline.instantiate import build_components

    spec = compose_spec(*FAST, *overrides)
    return spec, build_components(spec), JobFolder(tmp_path / "job")


def test_a_full_disk_while_a_case_records_is_a_clean_error(tmp_path, monkeypatch):
    """ENOSPC from the MCAP writer in case 1: JobFolderError naming the log and the reason;
    case 0 stays finished, case 1 leaves no file, no temporary, no row."""
    from icp_pipeline.pipeline import run_job
    from icp_pipeline.record import mcap_log

    spec, components, folder = _job(tmp_path, "cases=2", "record=mcap")
    write = mcap_log.McapRecorder._write_bytes

    def full_disk(self, topic, t, data):
        if self.path.name == "case_00001.mcap" and t == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(self, topic, t, data)

    monkeypatch.setattr(mcap_log.McapRecorder, "_write_bytes", full_disk)
    with pytest.raises(JobFolderError) as refused:
        run_job(spec, components, folder)
    message = str(refused.value)
    assert str(folder.log_file(1, ".mcap")) in message, message
    assert os.strerror(errno.ENOSPC) in message and "case 1" in message
    assert folder.finished_cases() == [0]
    assert not folder.has_files(1) and not folder.log_file(1, ".mcap").exists()
    assert temporaries(folder.root) == []
    assert pd.read_parquet(folder.merged("cases"))["case"].tolist() == [0]
    assert json.loads(folder.manifest.read_text())["cases"] == [0]


def test_a_recorder_that_cannot_open_its_temporary_file_is_a_clean_error(tmp_path, monkeypatch):
    """The issue's PermissionError from the MCAP recorder's temporary file (fault injected at
    the file's opening, the recorder's own code path)."""
    from icp_pipeline.pipeline import run_job

    spec, components, folder = _job(tmp_path, "cases=1", "record=mcap")
    opening = pathlib.Path.open

    def denied(self, mode="r", *args, **kwargs):
        if self.parent.name == "logs" and self.name.endswith(".tmp"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return opening(self, mode, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "open", denied)
    with pytest.raises(JobFolderError) as refused:
        run_job(spec, components, folder)
    message = str(refused.value)
    assert str(folder.logs) in message and os.strerror(errno.EACCES) in message, message
    assert folder.stored_cases() == [] and temporaries(folder.root) == []


def test_a_full_disk_while_merging_leaves_no_manifest_claiming_the_folder(
    job, tmp_path, monkeypatch
):
    """ENOSPC writing the merged steps.parquet after cases.parquet was replaced (the pair half
    written): the error names the file, and the old manifest, which no longer describes the
    folder, is gone; the next run rebuilds both."""
    from icp_pipeline import jobdir
    from icp_pipeline.pipeline import run_job

    job_dir = copy(job, tmp_path)
    spec, components, _ = _job(tmp_path, "cases=3", "record=mcap", "allow_mixed_versions=true")
    folder = JobFolder(job_dir)
    write = jobdir.write_parquet

    def full_disk(table, path):
        if path == folder.merged("steps"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(table, path)

    monkeypatch.setattr(jobdir, "write_parquet", full_disk)
    with pytest.raises(JobFolderError) as refused:
        run_job(spec, components, folder)
    assert str(folder.merged("steps")) in str(refused.value)
    assert os.strerror(errno.ENOSPC) in str(refused.value)
    assert not folder.manifest.exists()
    assert temporaries(job_dir) == []
    monkeypatch.undo()
    run_job(spec, components, JobFolder(job_dir))
    assert json.loads(folder.manifest.read_text())["cases"] == [0, 1, 2]


# --------------------------------------------------------------------------- item 9: lowering


def test_lowering_cases_keeps_the_manifest_describing_the_folder(tmp_path, capsys):
    from icp_pipeline.record.manifest import manifest_problems

    job_dir = tmp_path / "job"
    assert run(job_dir, "cases=8", "record=none").returncode == 0
    out = run(job_dir, "cases=3", "record=none")
    assert out.returncode == 0, out.stderr
    manifest = json.loads((job_dir / "manifest.json").read_text())
    assert manifest["cases"] == list(range(8))
    assert sorted(map(int, manifest["case_seeds"])) == list(range(8))
    assert manifest["configured_cases"] == 8
    assert manifest["run"]["reported"] == [0, 1, 2]
    assert "cases 3:" in out.stdout and "the folder holds 8 cases" in out.stdout, out.stdout
    folder = JobFolder(job_dir)
    assert manifest_problems(folder) == []

    # a manifest edited into inconsistency is named, field by field
    def forged(change):
        edited = json.loads(json.dumps(manifest))
        change(edited)
        return manifest_problems(folder, edited)

    assert any("case_seeds" in p for p in forged(lambda m: m["case_seeds"].pop("5")))
    assert any("case_seeds" in p for p in forged(lambda m: m["case_seeds"].update({"4": [1, 4]})))
    assert any("configured_cases" in p for p in forged(lambda m: m.update(configured_cases=3)))
    assert any("'cases'" in p for p in forged(lambda m: m.update(cases=list(range(10)))))
    assert any("reported" in p for p in forged(lambda m: m["run"].update(reported=[9])))
    assert any("base_seed" in p for p in forged(lambda m: m.update(base_seed=7)))
    assert all(p.startswith(str(folder.manifest)) for p in forged(lambda m: m.update(cases=[])))
    status, text = audit(job_dir, capsys, "--cases", 2)
    assert status == 0, text
    # the audit checks the manifest's own consistency (the manifest is not among its artefacts)
    edited = json.loads(json.dumps(manifest))
    edited["case_seeds"].pop("5")
    (job_dir / "manifest.json").write_text(json.dumps(edited))
    status, text = audit(job_dir, capsys, "--cases", 2)
    assert status == 1 and "case_seeds" in text, text
