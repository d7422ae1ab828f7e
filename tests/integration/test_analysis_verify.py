"""The analysis checks what it reads (issue 24, item 10): a merged table that disagrees with the
job folder's per-case files or its manifest is refused before any notebook runs, and
``--unverified`` proceeds with a warning in every output."""

import json
import os
import shutil

import nbformat
import pandas as pd
import pytest

from icp_pipeline.analysis.__main__ import main as analysis_main
from icp_pipeline.analysis.tables import AnalysisInputError, check_steps, load_runs
from icp_pipeline.record.manifest import file_sha256

from .test_jobdir import cli

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false", "record=none"]


@pytest.fixture(scope="module")
def grown(tmp_path_factory):
    """(a job folder of three cases, the merged steps.parquet and manifest.json it had at two)."""
    root = tmp_path_factory.mktemp("verify")
    job = root / "icp"
    assert cli(*FAST, "cases=2", f"hydra.run.dir={job}").returncode == 0
    before = root / "before"
    before.mkdir()
    for name in ("steps.parquet", "manifest.json"):
        shutil.copy(job / name, before / name)
    out = cli(*FAST, "cases=3", "allow_mixed_versions=true", f"hydra.run.dir={job}")
    assert out.returncode == 0, out.stderr
    return job, before


def copy(grown, tmp_path, name="job"):
    return shutil.copytree(grown[0], tmp_path / name)


def rehash(job, name):
    """Update the manifest's SHA-256 of ``name``, as someone covering an edit would."""
    manifest = json.loads((job / "manifest.json").read_text())
    manifest["artefacts"][name] = file_sha256(job / name)
    (job / "manifest.json").write_text(json.dumps(manifest))


def refused(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        analysis_main([str(a) for a in argv])
    _, stderr = capsys.readouterr()
    assert exit_.value.code == 2 and "error: RUN: " in stderr, stderr
    assert "Traceback" not in stderr
    return stderr


def test_a_consistent_folder_is_read(grown):
    job, _ = grown
    assert load_runs([job]).cases["case"].tolist() == [0, 1, 2]
    check_steps([job])
    assert len(load_runs([job]).steps()) > 0


def test_an_edited_merged_table_is_refused_even_with_its_manifest_rehashed(grown, tmp_path, capsys):
    job = copy(grown, tmp_path)
    cases = pd.read_parquet(job / "cases.parquet")
    cases.loc[1, "pl"] += 1.0
    cases.to_parquet(job / "cases.parquet", index=False)
    rehash(job, "cases.parquet")
    with pytest.raises(AnalysisInputError, match="per-case files") as error:
        load_runs([job])
    assert str(job / "cases.parquet") in str(error.value) and "pl" in str(error.value)
    out_dir = tmp_path / "out"
    stderr = refused([job, "--out", out_dir, "--only", "table1"], capsys)
    assert str(job / "cases.parquet") in stderr and "--unverified" in stderr
    assert not out_dir.exists()

    # who means it proceeds, and every output says so
    env = {**os.environ, "IPYTHONDIR": str(tmp_path / "ipython")}
    out = cli(job, "--out", out_dir, "--only", "table1,density", "--unverified",
              module="icp_pipeline.analysis", env=env)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "WARNING: UNVERIFIED" in out.stdout and str(job) in out.stdout, out.stdout
    for name in ("table1", "density"):  # one prints its summary, the other only logs
        executed = nbformat.read(out_dir / f"{name}.ipynb", as_version=4)
        text = "".join(o.get("text", "") for c in executed.cells for o in c.get("outputs", []))
        assert "UNVERIFIED" in text and "cases.parquet" in text, (name, text)
    assert "cases.parquet" in (out_dir / "UNVERIFIED.txt").read_text()
    assert load_runs([job], verify="warn").notes  # the library's own switch

    # a later verified analysis into the same folder drops the warning file
    good = shutil.copytree(grown[0], tmp_path / "good")
    out = cli(good, "--out", out_dir, "--only", "table1", module="icp_pipeline.analysis", env=env)
    assert out.returncode == 0, out.stderr
    assert not (out_dir / "UNVERIFIED.txt").exists() and "UNVERIFIED" not in out.stdout


def test_a_half_written_merged_pair_is_refused(grown, tmp_path, capsys):
    """Killed between the merged cases.parquet and steps.parquet: new cases, old steps, the
    old manifest. Refused for the cases (the manifest) and for the steps (the per-case files),
    also once the manifest is re-hashed over the mix."""
    job, before = copy(grown, tmp_path), grown[1]
    shutil.copy(before / "steps.parquet", job / "steps.parquet")
    shutil.copy(before / "manifest.json", job / "manifest.json")
    with pytest.raises(AnalysisInputError, match="manifest.json") as error:
        load_runs([job])
    assert str(job / "cases.parquet") in str(error.value)
    with pytest.raises(AnalysisInputError, match="per-case files") as error:
        check_steps([job])
    assert str(job / "steps.parquet") in str(error.value)
    for name in ("cases.parquet", "steps.parquet"):
        rehash(job, name)
    manifest = json.loads((job / "manifest.json").read_text())
    manifest.update(cases=[0, 1, 2])  # (the seeds still list two cases)
    (job / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(AnalysisInputError, match="case_seeds"):
        load_runs([job])
    with pytest.raises(AnalysisInputError, match="per-case files"):
        check_steps([job])

    # the last manifest, re-hashed over the old steps: the cases agree, the steps do not
    job = copy(grown, tmp_path, "rehashed")
    shutil.copy(before / "steps.parquet", job / "steps.parquet")
    rehash(job, "steps.parquet")
    runs = load_runs([job])
    with pytest.raises(AnalysisInputError, match="per-case files"):
        check_steps([job])
    with pytest.raises(AnalysisInputError, match="steps.parquet"):
        runs.steps()  # as a notebook reads them
    stderr = refused([job, "--out", tmp_path / "out", "--only", "runtime"], capsys)
    assert str(job / "steps.parquet") in stderr and "runtime" in stderr


def test_a_folder_that_nothing_vouches_for_is_refused(grown, tmp_path):
    job = tmp_path / "bare"
    job.mkdir()
    shutil.copy(grown[0] / "cases.parquet", job / "cases.parquet")
    with pytest.raises(AnalysisInputError, match="neither manifest.json nor per-case files"):
        load_runs([job])
    assert len(load_runs([job], verify=False).cases) == 3
