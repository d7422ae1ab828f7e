"""The analysis command: job folders -> executed notebooks, Table 1 numbers, input errors."""

import os
import subprocess
import sys

import nbformat
import numpy as np
import pandas as pd
import pytest

from icp_pipeline.analysis import notebooks
from icp_pipeline.analysis.tables import AnalysisInputError, load_runs, table1

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "cases=2", "progress=false", "record=none"]
FILES = {
    "table1": ["table1.csv", "table1.md", "table1.tex"],
    "density": ["density.png"],
    "per_case": ["per_case.png"],
    "runtime": ["runtime.png", "runtime.csv"],
    "coverage": ["coverage_tau.png", "coverage_radii.png"],
}


def run(*args, module="icp_pipeline.analysis", env=None):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=600,
        env=env,
    )


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """ICP, ACP-W and the ORCA robot in PSE and SSE, two 3-human cases each (six job folders;
    the two ORCA folders hold the same cases, since ORCA ignores the execution scheme)."""
    folder = tmp_path_factory.mktemp("analysis") / "fx"
    out = run(
        *FAST,
        "name=fx",
        f"hydra.sweep.dir={folder}",
        "-m",
        "method=icp,acp_w,orca",
        "es=pse,sse",
        module="icp_pipeline",
    )
    assert out.returncode == 0, out.stderr
    assert len(list(folder.glob("*/cases.parquet"))) == 6
    return folder


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """The environment of the analysis command, with IPython's profile in a temporary folder."""
    return {**os.environ, "IPYTHONDIR": str(tmp_path_factory.mktemp("ipython"))}


@pytest.fixture(scope="module")
def analysis(sweep, kernel_env, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("out")
    out = run(sweep, "--out", out_dir, env=kernel_env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Parent appears to have exited" not in out.stderr  # every kernel was shut down
    return out_dir, out.stdout


def test_every_notebook_executes_and_writes_its_files(analysis):
    out_dir, stdout = analysis
    for name, files in FILES.items():
        executed = nbformat.read(out_dir / f"{name}.ipynb", as_version=4)
        injected = [
            c for c in executed.cells if "injected-parameters" in c.metadata.get("tags", [])
        ]
        assert len(injected) == 1 and "RUNS = [" in injected[0].source, name
        errors = [
            o for c in executed.cells for o in c.get("outputs", []) if o.output_type == "error"
        ]
        assert not errors, (name, errors)
        assert f"{name}: " in stdout
        for file in files:
            path = out_dir / file
            assert path.is_file() and path.stat().st_size > 0, file
            if file.endswith(".png"):
                assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", file
            assert file in stdout, file
    assert "kept once" in stdout  # the ORCA duplicate is reported


def test_table1_numbers_equal_a_direct_pandas_computation(analysis, sweep):
    table = pd.read_csv(analysis[0] / "table1.csv", keep_default_na=False, na_values=[""])
    # one row per configuration: the two ORCA job folders hold the same two cases
    assert len(table) == 5
    assert (table["n_cases"] == 2).all()
    # paper order: ORCA, then the PSE block, then the SSE block; ACP-W before ICP
    assert list(zip(table["method"], table["es"], strict=True)) == [
        ("orca", "-"),
        ("acp_w", "pse"),
        ("icp", "pse"),
        ("acp_w", "sse"),
        ("icp", "sse"),
    ]
    for path in sorted(sweep.glob("*/cases.parquet")):
        cases = pd.read_parquet(path)
        ok = cases[cases["success"]]
        method, es = cases["method"].iloc[0], cases["es"].iloc[0]
        row = table[(table["method"] == method) & (table["es"] == es)].iloc[0]
        assert row["sr"] == pytest.approx(cases["success"].mean())
        for metric in ("nt", "pl", "itr", "cr"):
            values = ok[metric].dropna()
            assert row[f"{metric}_count"] == len(values), (path.parent.name, metric)
            if values.empty:
                assert np.isnan(row[f"{metric}_mean"])
                continue
            assert row[f"{metric}_mean"] == pytest.approx(values.mean(), rel=1e-12)
            assert row[f"{metric}_std"] == pytest.approx(values.std(ddof=0), rel=1e-12, abs=1e-15)
        sd = ok.loc[ok["n_intrusion"] > 0, "sd"].dropna()
        assert row["sd_count"] == len(sd)
        if len(sd):
            assert row["sd_mean"] == pytest.approx(sd.mean(), rel=1e-12)
    assert np.isnan(table.loc[table["method"] == "orca", "cr_mean"]).all()


def test_table1_marks_the_best_value_per_execution_scheme(analysis):
    out_dir = analysis[0]
    table = pd.read_csv(out_dir / "table1.csv", keep_default_na=False, na_values=[""])
    best = table["best"].fillna("").str.split(";")
    assert best[table["es"] == "-"].map(lambda b: b == [""]).all()  # ORCA is not ranked
    for es in ("pse", "sse"):
        block = table[table["es"] == es]
        nt = block["nt_mean"].round(2)
        for i in block.index:
            assert ("nt" in best[i]) == (nt[i] == nt.min()), (es, i)
    markdown = (out_dir / "table1.md").read_text()
    assert markdown.startswith("| Method | NI | CS | ES | SR | ITR | SD | PL | NT | CR |")
    assert "**" in markdown and " ± " in markdown
    tex = (out_dir / "table1.tex").read_text()
    assert r"\begin{tabular}" in tex and r"\mathbf{" in tex and r"\pm" in tex


def test_per_case_says_which_pairs_are_missing(sweep, kernel_env, tmp_path):
    icp_only = [p for p in sweep.iterdir() if p.name.startswith("icp_")]
    out = run(*icp_only, "--out", tmp_path, "--only", "per_case", env=kernel_env)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "per_case.png").is_file()
    assert not (tmp_path / "table1.csv").exists()
    executed = nbformat.read(tmp_path / "per_case.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in executed.cells for o in c.get("outputs", []))
    assert "PSE: no ACP-W job: nothing to pair" in text


def test_shards_of_one_configuration_are_merged(sweep, tmp_path):
    cases = pd.read_parquet(next(sweep.glob("icp_pse*/cases.parquet")))
    for k in (0, 1):  # one case per shard folder
        (tmp_path / f"shard{k}").mkdir()
        cases[cases["case"] == k].to_parquet(tmp_path / f"shard{k}" / "cases.parquet")
    runs = load_runs([tmp_path])
    summary = table1(runs.cases)
    assert len(summary) == 1 and summary["n_cases"].iloc[0] == 2 and summary["jobs"].iloc[0] == 2
    assert any("shards" in note for note in runs.notes)
    # a job folder given twice (directly and through its parent) is read once
    assert len(load_runs([sweep, next(sweep.glob("icp_pse*"))]).jobs) == 6


def test_missing_or_empty_inputs_are_clear_errors_before_any_notebook(sweep, tmp_path):
    missing = tmp_path / "no_such_run"
    out = run(missing, "--out", tmp_path / "out")
    assert out.returncode == 2
    assert str(missing) in out.stderr and "no such folder" in out.stderr
    assert not (tmp_path / "out").exists()

    empty = tmp_path / "empty"
    empty.mkdir()
    out = run(sweep, empty, "--out", tmp_path / "out")
    assert out.returncode == 2
    assert str(empty) in out.stderr and "no job folder" in out.stderr

    job = tmp_path / "runs" / "job"
    job.mkdir(parents=True)
    pd.read_parquet(next(sweep.glob("icp_pse*/cases.parquet"))).head(0).to_parquet(
        job / "cases.parquet"
    )
    with pytest.raises(AnalysisInputError, match="no cases"):
        load_runs([tmp_path / "runs"])

    cases = pd.read_parquet(next(sweep.glob("icp_pse*/cases.parquet")))
    cases.to_parquet(job / "cases.parquet")  # a job folder without steps.parquet
    out = run(job, "--out", tmp_path / "out", "--only", "table1,runtime")
    assert out.returncode == 2 and str(job / "steps.parquet") in out.stderr
    assert not (tmp_path / "out").exists()

    out = run(sweep, "--out", tmp_path / "out", "--only", "table1,figure9")
    assert out.returncode == 2 and "figure9" in out.stderr


def test_parameters_are_injected_after_the_parameters_cell():
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import os"), nbformat.v4.new_code_cell("RUNS = []")]
    nb.cells[1].metadata["tags"] = ["parameters"]
    nb.cells.append(nbformat.v4.new_code_cell("print(RUNS)"))
    notebooks.inject_parameters(nb, {"RUNS": ["/a b/c"], "OUT": "/o"})
    assert nb.cells[2].source.splitlines()[1:] == ["RUNS = ['/a b/c']", "OUT = '/o'"]
    assert nb.cells[3].source == "print(RUNS)"


def test_notebooks_outside_a_checkout_are_a_clear_error(monkeypatch, tmp_path):
    assert notebooks.notebook_dir() == REPO_ROOT / "analysis"
    monkeypatch.setattr(notebooks, "_PACKAGE_ROOT", tmp_path / "site-packages" / "icp_pipeline")
    with pytest.raises(FileNotFoundError, match="analysis/"):
        notebooks.notebook_dir()
