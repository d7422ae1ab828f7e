"""Job folders under concurrent runs, killed runs, damage and tampering, and the audit that
catches them (issue 14). Small jobs: constant-velocity predictor, 3 humans, NI=1, CS=2."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time

import pandas as pd
import pytest

from icp_pipeline import audit as audit_module
from icp_pipeline.jobdir import JobFolder
from icp_pipeline.record.mcap_log import read_mcap

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false"]
FAKE_COMMIT = "0" * 40

# Recorders a test plugs in with `+record.NAME...` overrides (a user's recorder, as the design
# allows): they write no file; they note each case they are built for and can stall it.
TEST_RECORDERS = textwrap.dedent(
    """
    import os
    import time
    from pathlib import Path


    class Meeting:
        '''Notes "pid case" per case begun; the first case of each process waits until
        `parties` processes have begun one (the runs overlap), every case then takes `pause` s.'''

        def __init__(self, directory, case, metadata, *, meeting, parties=2, pause=0.3):
            folder = Path(meeting)
            with open(folder / "begun.txt", "a") as f:
                f.write(f"{os.getpid()} {case}\\n")
            (folder / f"pid_{os.getpid()}").touch()
            deadline = time.monotonic() + 120
            while len(list(folder.glob("pid_*"))) < parties and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(pause)

        def on_step(self, t, state, decision):
            pass

        def on_end(self, result, metrics):
            pass


    class Stall:
        '''Notes "pid case" per case begun; case `case_to_stall` never ends.'''

        def __init__(self, directory, case, metadata, *, meeting, case_to_stall):
            folder = Path(meeting)
            with open(folder / "begun.txt", "a") as f:
                f.write(f"{os.getpid()} {case}\\n")
            if case == case_to_stall:
                (folder / "stalled").touch()
                time.sleep(600)

        def on_step(self, t, state, decision):
            pass

        def on_end(self, result, metrics):
            pass
    """
)


def cli(*args, module="icp_pipeline", env=None):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=600,
        env=env,
    )


def run(job_dir, *args, env=None):
    return cli(*FAST, *args, f"hydra.run.dir={job_dir}", env=env)


def head() -> str:
    out = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"],
                         capture_output=True, text=True)  # fmt: skip
    return out.stdout.strip()


def rerun(job_dir, *args, env=None):
    """A plain re-run. Should a commit land in this (shared) checkout after the job ran, or its
    code change, the re-run is rightly refused; it then resumes with allow_mixed_versions=true,
    and the test goes on with what it is about."""
    out = run(job_dir, *args, env=env)
    if out.returncode == 2 and "computed by another code version" in out.stderr:
        records = (job_dir / "provenance").glob("*.json")
        recorded = {json.loads(p.read_text())["code"]["commit"] for p in records}
        if recorded != {head()} or "content: recorded" in out.stderr:
            out = run(job_dir, *args, "allow_mixed_versions=true", env=env)
    return out


def audit(job_dir, *args, capsys=None):
    """The audit in this process: (exit status, stdout, stderr)."""
    try:
        status = audit_module.main([str(job_dir), *map(str, args)])
    except SystemExit as exit:  # argparse refusals
        status = exit.code
    out, err = capsys.readouterr()
    return status, out, err


def with_test_recorders(tmp_path):
    """(environment importing the test recorders, meeting folder)."""
    (tmp_path / "test_recorders.py").write_text(TEST_RECORDERS)
    meeting = tmp_path / "meeting"
    meeting.mkdir()
    path = os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path}, meeting


def begun(meeting) -> list[tuple[int, int]]:
    """(pid, case) of every case begun, in order."""
    lines = (meeting / "begun.txt").read_text().split()
    return [(int(p), int(c)) for p, c in zip(lines[::2], lines[1::2], strict=True)]


def provenance(job_dir) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted((job_dir / "provenance").glob("*.json"))}


def temporaries(job_dir) -> list:
    return sorted(p for p in job_dir.rglob("*.tmp"))


def rewrite_manifest_hash(job_dir, name):
    """Update the manifest's SHA-256 of ``name`` as someone covering an edit would."""
    from icp_pipeline.record.manifest import file_sha256

    manifest = json.loads((job_dir / "manifest.json").read_text())
    manifest["artefacts"][name] = file_sha256(job_dir / name)
    (job_dir / "manifest.json").write_text(json.dumps(manifest))


def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """A finished job of two cases with MCAP logs; tests damage copies of it."""
    job_dir = tmp_path_factory.mktemp("jobdir") / "icp"
    out = run(job_dir, "cases=2")
    assert out.returncode == 0, out.stderr
    return job_dir


def copy(job, tmp_path, name="job"):
    target = tmp_path / name
    shutil.copytree(job, target)
    return target


# --------------------------------------------------------------------------- concurrency


def test_two_overlapping_runs_compute_each_case_once_then_a_rerun_changes_nothing(tmp_path, capsys):
    env, meeting = with_test_recorders(tmp_path)
    job_dir = tmp_path / "job"
    meet = ["+record.meet._target_=test_recorders.Meeting", "+record.meet._partial_=true",
            f"+record.meet.meeting={meeting}"]  # fmt: skip
    command = [sys.executable, "-m", "icp_pipeline", *FAST, "cases=6", *meet,
               f"hydra.run.dir={job_dir}"]  # fmt: skip
    procs = [
        subprocess.Popen(
            command,
            cwd=REPO_ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err
    computed = begun(meeting)
    assert sorted(case for _, case in computed) == list(range(6))  # each case once
    assert {pid for pid, _ in computed} == {p.pid for p in procs}  # both did some of them
    before = provenance(job_dir)
    assert len(before) == 6

    out = rerun(job_dir, "cases=6")  # a plain re-run: nothing to do
    assert out.returncode == 0, out.stderr
    assert provenance(job_dir) == before
    cases = pd.read_parquet(job_dir / "cases.parquet")
    assert list(cases["case"]) == list(range(6))
    assert len(pd.read_parquet(job_dir / "steps.parquet")["case"].unique()) == 6
    for case in range(6):
        assert read_mcap(job_dir / "logs" / f"case_{case:05d}.mcap")["/metrics"]
    assert temporaries(job_dir) == []
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 0, out
    assert "audit passed" in out and "cases finished: 6 of 6" in out


def test_a_killed_runs_claim_expires_and_the_next_run_finishes_the_job(tmp_path, capsys):
    env, meeting = with_test_recorders(tmp_path)
    job_dir = tmp_path / "job"
    stall = ["+record.stall._target_=test_recorders.Stall", "+record.stall._partial_=true",
             f"+record.stall.meeting={meeting}", "+record.stall.case_to_stall=1"]  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "icp_pipeline", *FAST, "cases=3", *stall,
         f"hydra.run.dir={job_dir}"],
        cwd=REPO_ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not (meeting / "stalled").exists():
            assert proc.poll() is None and time.monotonic() < deadline, "case 1 never began"
            time.sleep(0.1)
    finally:
        proc.kill()  # SIGKILL while it holds the claim of case 1 (an MCAP half written)
        proc.wait()
    assert (job_dir / "provenance" / "00000.json").is_file()
    assert not (job_dir / "provenance" / "00001.json").exists()
    case0 = (job_dir / "provenance" / "00000.json").read_text()

    start = time.monotonic()
    out = rerun(job_dir, "cases=3")
    assert out.returncode == 0, out.stderr
    assert time.monotonic() - start < 300  # did not wait for the dead claim
    assert (job_dir / "provenance" / "00000.json").read_text() == case0  # not recomputed
    assert list(pd.read_parquet(job_dir / "cases.parquet")["case"]) == [0, 1, 2]
    assert temporaries(job_dir) == []  # the killed run's temporary MCAP is gone
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 0, out

    before = {k: json.loads(v) for k, v in provenance(job_dir).items()}
    out = run(job_dir, "cases=3", "overwrite=true")  # every case again, even under a new commit
    assert out.returncode == 0, out.stderr
    after = {k: json.loads(v) for k, v in provenance(job_dir).items()}
    assert sorted(after) == sorted(before)
    assert all(after[k]["started"] > before[k]["finished"] for k in before)


# --------------------------------------------------------------------------- damage


def test_truncated_table_and_deleted_mcap_fail_the_audit_and_a_rerun_repairs_them(tmp_path, capsys):
    job_dir = tmp_path / "job"  # a fresh job: the re-run resumes under the same commit
    assert run(job_dir, "cases=2").returncode == 0
    original = pd.read_parquet(job_dir / "cases.parquet")
    truncate(job_dir / "cases" / "00001.parquet")
    (job_dir / "logs" / "case_00000.mcap").unlink()
    status, out, err = audit(job_dir, capsys=capsys)
    assert status == 1, out + err
    assert "case 1: cases/00001.parquet: differs from the SHA-256 in its provenance" in out
    assert "case 0: logs/case_00000.mcap: missing" in out
    assert "cases/00001.parquet: SHA-256 differs from the manifest" in out
    assert "logs/case_00000.mcap: listed in the manifest but missing" in out
    assert "case 1: not re-executed" in out and "cases/00001.parquet" in out

    out = rerun(job_dir, "cases=2")
    assert out.returncode == 0, out.stderr
    assert "case 0 is computed again: logs/case_00000.mcap" in out.stdout + out.stderr
    assert "case 1 is computed again: cases/00001.parquet" in out.stdout + out.stderr
    assert read_mcap(job_dir / "logs" / "case_00000.mcap")["/metrics"]
    timings = ["wall_time", "plan_time_mean"]
    pd.testing.assert_frame_equal(
        pd.read_parquet(job_dir / "cases.parquet").drop(columns=timings),
        original.drop(columns=timings),
    )
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 0, out


def test_the_merge_leaves_out_a_damaged_case_and_names_its_file(job, tmp_path):
    job_dir = copy(job, tmp_path)
    truncate(job_dir / "steps" / "00001.parquet")
    folder = JobFolder(job_dir)
    with folder.lock():
        cases, problems = folder.collect()
    assert list(cases["case"]) == [0]
    assert len(problems) == 1 and "steps/00001.parquet" in problems[0]
    (job_dir / "provenance" / "00000.json").write_text("{trunc")
    with folder.lock():
        cases, problems = folder.collect()
    assert cases.empty and "provenance/00000.json: not readable JSON" in problems[0]


def test_a_missing_recording_matters_only_when_the_record_group_asks_for_it(job, tmp_path):
    job_dir = copy(job, tmp_path)
    (job_dir / "logs" / "case_00000.mcap").unlink()
    folder = JobFolder(job_dir)
    assert folder.case_problems(0) == []  # record=none: the case stands
    assert folder.case_problems(0, (".mcap",)) == ["logs/case_00000.mcap: missing"]
    assert folder.case_problems(1, (".mcap", ".rrd")) == ["logs/case_00001.rrd: missing"]


def test_a_merged_table_edited_with_its_manifest_hash_fails_the_audit(job, tmp_path, capsys):
    job_dir = copy(job, tmp_path)
    cases = pd.read_parquet(job_dir / "cases.parquet")
    cases.loc[1, "pl"] += 0.01
    cases.to_parquet(job_dir / "cases.parquet", index=False)
    rewrite_manifest_hash(job_dir, "cases.parquet")
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 1
    assert "MISMATCH: cases.parquet: column(s) pl differ from the per-case files" in out
    assert "SHA-256 differs" not in out  # the manifest vouches for it: the comparison catches it


def test_an_edited_recorded_commit_is_reported_and_a_resume_refused(tmp_path, capsys):
    job_dir = tmp_path / "job"  # a fresh job: only the edit makes its versions differ
    assert run(job_dir, "cases=2").returncode == 0
    path = job_dir / "provenance" / "00000.json"
    record = json.loads(path.read_text())
    record["code"]["commit"] = FAKE_COMMIT
    path.write_text(json.dumps(record))
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 1  # the edit itself: the record no longer matches the manifest
    assert f"WARNING: commit: recorded '{FAKE_COMMIT}' (case 0)" in out
    assert "provenance/00000.json: SHA-256 differs from the manifest" in out

    before = head()
    out = run(job_dir, "cases=3")  # resuming under "another" version
    running = {before, head()}  # (a commit may land meanwhile in a shared checkout)
    assert out.returncode == 2
    assert f"commit: recorded '{FAKE_COMMIT}' (case 0)" in out.stderr
    assert any(f"running '{commit}'" in out.stderr for commit in running), out.stderr
    assert "allow_mixed_versions=true" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (job_dir / "cases" / "00002.parquet").exists()

    out = run(job_dir, "cases=3", "allow_mixed_versions=true")
    assert out.returncode == 0, out.stderr
    assert json.loads(path.read_text())["code"]["commit"] == FAKE_COMMIT  # never rewritten
    new = json.loads((job_dir / "provenance" / "00002.json").read_text())
    assert new["code"]["commit"] not in (None, FAKE_COMMIT)
    manifest = json.loads((job_dir / "manifest.json").read_text())
    assert "commit" in manifest["provenance"]["mixed"]
    assert manifest["provenance"]["versions"]["commit"][FAKE_COMMIT] == [0]
    assert manifest["provenance"]["cases"]["2"]["commit"] == new["code"]["commit"]
    status, out, _ = audit(job_dir, capsys=capsys)
    assert status == 0, out  # a version difference alone is a warning
    assert f"WARNING: commit: recorded '{FAKE_COMMIT}' (case 0)" in out


# --------------------------------------------------------------------------- the audit's input


def test_the_audit_reexecutes_a_seeded_sample(job, capsys):
    status, out, _ = audit(job, "--cases", 1, "--seed", 3, capsys=capsys)
    assert status == 0, out
    assert "cases re-executed (a sample of 1 of 2, seed 3): 1" in out
    again = audit(job, "--cases", 1, "--seed", 3, capsys=capsys)[1]
    assert again.splitlines()[3] == out.splitlines()[3]  # the same sample


@pytest.mark.parametrize(
    ("damage", "status", "named"),
    [
        ("manifest_malformed", 1, "manifest.json: not readable JSON"),
        ("manifest_truncated", 1, "manifest.json: not readable JSON"),
        ("manifest_list", 1, "manifest.json: not a manifest of icp_pipeline"),
        ("config_malformed", 2, "config.yaml: not readable YAML"),
        ("config_list", 2, "config.yaml: not a job configuration"),
        ("config_incomplete", 2, "config.yaml: not a complete job configuration"),
        ("steps_truncated", 1, "steps/00000.parquet"),
        ("mcap_truncated", 1, "logs/case_00000.mcap"),
        ("provenance_truncated", 1, "provenance/00000.json: not readable JSON"),
        ("zero_cases", 1, "no finished case"),
    ],
)
def test_a_damaged_folder_is_named_never_a_traceback(job, tmp_path, capsys, damage, status, named):
    job_dir = copy(job, tmp_path)
    if damage == "manifest_malformed":
        (job_dir / "manifest.json").write_text("{not json")
    elif damage == "manifest_truncated":
        truncate(job_dir / "manifest.json")
    elif damage == "manifest_list":
        (job_dir / "manifest.json").write_text("[1, 2]")
    elif damage == "config_malformed":
        (job_dir / "config.yaml").write_text("method: [unclosed\n")
    elif damage == "config_list":
        (job_dir / "config.yaml").write_text("- a\n- b\n")
    elif damage == "config_incomplete":
        (job_dir / "config.yaml").write_text("choices: {method: icp}\ncases: 2\n")
    elif damage == "steps_truncated":
        truncate(job_dir / "steps" / "00000.parquet")
    elif damage == "mcap_truncated":
        truncate(job_dir / "logs" / "case_00000.mcap")
    elif damage == "provenance_truncated":
        truncate(job_dir / "provenance" / "00000.json")
    elif damage == "zero_cases":
        for name in ("cases", "steps", "logs", "provenance"):
            shutil.rmtree(job_dir / name)
        for name in ("cases.parquet", "steps.parquet", "manifest.json"):
            (job_dir / name).unlink()
    got, out, err = audit(job_dir, capsys=capsys)
    assert got == status, out + err
    assert named in (out if status == 1 else err)
    if status == 2:
        assert str(job_dir / "config.yaml") in err


def test_audit_mistakes_are_refused_naming_the_argument(job, tmp_path, capsys):
    for argv, named in [
        ([tmp_path / "nothing"], "JOB: "),
        ([job / "config.yaml"], "is not a folder"),
        ([tmp_path], "no config.yaml"),
        ([job, "--cases", 0], "argument --cases: must be an integer >= 1, got 0"),
        ([job, "--cases", "all"], "argument --cases: must be an integer >= 1, got 'all'"),
        ([job, "--seed", -1], "argument --seed: must be an integer >= 0, got -1"),
    ]:
        status, out, err = audit(*argv, capsys=capsys)
        assert status == 2, (argv, out, err)
        assert named in err, (argv, err)
    out = cli(tmp_path / "nothing", module="icp_pipeline.audit")  # as a user sees it
    assert out.returncode == 2 and str(tmp_path / "nothing") in out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""


def test_a_folder_holding_another_job_or_a_damaged_config_is_refused(job, tmp_path):
    other = copy(job, tmp_path)
    out = run(other, "cases=2", "humans=4")
    assert out.returncode == 2 and "holds another configuration" in out.stderr
    (other / "config.yaml").write_text("method: [unclosed\n")
    out = run(other, "cases=2")
    assert out.returncode == 2 and f"{other / 'config.yaml'}: not readable YAML" in out.stderr
    assert "Traceback" not in out.stderr


def test_merging_in_arrow_equals_concatenating_the_frames(tmp_path):
    """``concat_tables`` gives ``pd.concat`` of the read frames: nullable, string, float and
    empty tables alike, and tables whose columns differ (cases of another code version)."""
    import pyarrow as pa

    from icp_pipeline.jobdir import concat_tables, read_arrow, write_parquet

    frames = [
        pd.DataFrame({"case": [k], "method": pd.array(["icp"], dtype="string"),
                      "ni": pd.array([None if k == 1 else 3], dtype="Int64"),
                      "cr": [0.5 + k], "outcome": ["reach_goal"]})
        for k in range(3)
    ]  # fmt: skip
    frames.append(frames[0].iloc[:0])  # a case with no planning step
    paths = []
    for k, frame in enumerate(frames):
        write_parquet(pa.Table.from_pandas(frame, preserve_index=False), tmp_path / f"{k}.parquet")
        paths.append(tmp_path / f"{k}.parquet")
    tables = [read_arrow(p) for p in paths]
    want = pd.concat([t.to_pandas() for t in tables], ignore_index=True)
    pd.testing.assert_frame_equal(concat_tables(tables).to_pandas(), want, check_exact=True)
    other = pa.Table.from_pandas(frames[0].assign(extra=1.0), preserve_index=False)
    mixed = [*tables, other]
    want = pd.concat([t.to_pandas() for t in mixed], ignore_index=True)
    pd.testing.assert_frame_equal(concat_tables(mixed).to_pandas(), want, check_exact=True)
    assert concat_tables([]).to_pandas().empty


def test_only_code_and_configs_make_a_checkout_dirty(tmp_path):
    """The recorded dirty flag and stamps count changes to icp_pipeline/, conf/ and
    pyproject.toml only: `make results` rewrites docs/results while its runs are computed."""
    from icp_pipeline.analysis.stamp import commit
    from icp_pipeline.record.manifest import _git_state

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    for name in ("icp_pipeline/a.py", "conf/b.yaml", "docs/results/c.md", "pyproject.toml"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("x\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    clean = _git_state(tmp_path)
    assert clean["dirty"] is False and not commit(tmp_path).endswith("(dirty)")
    (tmp_path / "docs/results/c.md").write_text("regenerated\n")
    (tmp_path / "docs/new.md").write_text("new\n")
    assert _git_state(tmp_path)["dirty"] is False and not commit(tmp_path).endswith("(dirty)")
    (tmp_path / "conf/b.yaml").write_text("changed\n")
    assert _git_state(tmp_path)["dirty"] is True and commit(tmp_path).endswith("(dirty)")
    git("checkout", "--", "conf")
    (tmp_path / "icp_pipeline/new.py").write_text("untracked code\n")
    state = _git_state(tmp_path)
    assert state["dirty"] is True and state["changes_sha256"] != clean["changes_sha256"]
