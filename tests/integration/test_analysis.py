"""The analysis command: job folders -> executed notebooks, Table 1 numbers, input errors."""

import logging
import os
import shutil
import subprocess
import sys

import nbformat
import numpy as np
import pandas as pd
import pytest

from icp_pipeline.analysis import notebooks
from icp_pipeline.analysis.__main__ import main as analysis_main
from icp_pipeline.analysis.paper import compare_with_paper
from icp_pipeline.analysis.tables import (
    AnalysisInputError,
    load_runs,
    summarise,
    table1,
    table1_markdown,
)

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
    """ICP, ACP-W and the ORCA robot in PSE and SSE, two 3-human cases each: five job folders,
    since ORCA ignores the execution scheme (es is not one of its settings: one identity)."""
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
    assert len(list(folder.glob("*/cases.parquet"))) == 5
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


def test_table1_numbers_equal_a_direct_pandas_computation(analysis, sweep):
    table = pd.read_csv(analysis[0] / "table1.csv", keep_default_na=False, na_values=[""])
    # one row per configuration
    assert len(table) == 5
    assert (table["n_cases"] == 2).all()
    # paper order: ORCA, then the PSE block, then the SSE block; ACP-W before ICP
    assert list(zip(table["method"], table["es"].fillna("-"), strict=True)) == [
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
        same_es = table["es"].isna() if pd.isna(es) else table["es"] == es
        row = table[(table["method"] == method) & same_es].iloc[0]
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
    assert best[table["es"].isna()].map(lambda b: b == [""]).all()  # ORCA is not ranked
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
    icp_only = [job_of(sweep, "icp", es) for es in ("pse", "sse")]
    out = run(*icp_only, "--out", tmp_path, "--only", "per_case", env=kernel_env)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "per_case.png").is_file()
    assert not (tmp_path / "table1.csv").exists()
    executed = nbformat.read(tmp_path / "per_case.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in executed.cells for o in c.get("outputs", []))
    assert "PSE: no baseline job, row left out." in text


def test_shards_of_one_configuration_are_merged(sweep, tmp_path):
    cases = pd.read_parquet(job_of(sweep, "icp", "pse") / "cases.parquet")
    for k in (0, 1):  # one case per shard folder
        (tmp_path / f"shard{k}").mkdir()
        cases[cases["case"] == k].to_parquet(tmp_path / f"shard{k}" / "cases.parquet")
    runs = load_runs([tmp_path], verify=False)  # hand-made folders: nothing vouches for them
    summary = table1(runs.cases)
    assert len(summary) == 1 and summary["n_cases"].iloc[0] == 2 and summary["jobs"].iloc[0] == 2
    assert any("shards" in note for note in runs.notes)
    # a job folder given twice (directly and through its parent) is read once
    assert len(load_runs([sweep, job_of(sweep, "icp", "pse")]).jobs) == 5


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
    pd.read_parquet(job_of(sweep, "icp", "pse") / "cases.parquet").head(0).to_parquet(
        job / "cases.parquet"
    )
    with pytest.raises(AnalysisInputError, match="no cases"):
        load_runs([tmp_path / "runs"])

    cases = pd.read_parquet(job_of(sweep, "icp", "pse") / "cases.parquet")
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


# --------------------------------------------------------------------------- settings as nulls


def test_settings_that_do_not_apply_are_nulls_and_keep_their_rows(sweep):
    cases = load_runs([sweep]).cases
    acp_orca = cases[cases["method"].isin(["acp_w", "orca"])]
    assert acp_orca["ni"].isna().all() and acp_orca["cs"].isna().all()
    assert cases.loc[cases["method"] == "orca", "planner"].isna().all()
    assert cases.loc[cases["method"] == "orca", "es"].isna().all()
    summary = summarise(cases)
    assert summary["n_cases"].sum() == len(cases) == 10  # no row lost to a null key
    assert summary["label"].tolist() == [
        "ORCA",
        "ACP-W",
        "ICP (NI=1, CS=2)",
        "ACP-W",
        "ICP (NI=1, CS=2)",
    ]
    assert summary["ni"].dtype == cases["ni"].dtype  # nullable dtypes survive the grouping
    markdown = table1_markdown(table1(cases))
    assert "| ORCA | - | - | - |" in markdown and "| ACP-W | - | - | PSE |" in markdown
    assert "<NA>" not in markdown and "nan" not in markdown
    # the paper's rows for ORCA and ACP-W have no NI/CS (nor ES for ORCA): matched by nulls
    comparison = compare_with_paper(table1(cases), cases)
    assert comparison["label"].tolist() == ["ORCA", "ACP-W", "ACP-W"]
    assert comparison["sr_paper"].tolist() == [0.99, 0.98, 0.96]


def test_steps_take_the_settings_of_their_cases(sweep, tmp_path):
    job = copy_job(sweep, "acp_w", tmp_path / "job")
    steps = pd.read_parquet(job / "steps.parquet")
    # a steps table that repeats identity columns (nulls included) merges without duplicates
    steps.assign(method="acp_w", ni=pd.array([None] * len(steps), dtype="Int64")).to_parquet(
        job / "steps.parquet"
    )
    merged = load_runs([job], verify=False).steps()  # (an edited steps table is refused)
    assert len(merged) == len(steps)
    assert not [c for c in merged.columns if c.endswith(("_x", "_y"))]
    assert merged["ni"].isna().all() and (merged["method"] == "acp_w").all()


# --------------------------------------------------------------------------- damaged or empty jobs


def job_of(sweep, method, es):
    """The sweep's job folder of ``method`` with execution scheme ``es``."""
    for path in sorted(sweep.glob("*/cases.parquet")):
        first = pd.read_parquet(path).iloc[0]
        if first["method"] == method and first["es"] == es:
            return path.parent
    raise LookupError(f"no {method} {es} job in {sweep}")


def copy_job(sweep, method, dest):
    """A copy of the sweep's PSE job folder of ``method`` at ``dest``."""
    return shutil.copytree(job_of(sweep, method, "pse"), dest)


@pytest.fixture(scope="module")
def zero_case_shard(tmp_path_factory):
    """A job folder without a finished case (a job stopped before its first case ended): the
    merged table holds the columns and no row. (The pipeline refuses shard.count > cases.)"""
    folder = tmp_path_factory.mktemp("shard") / "icp_shard2"
    out = run(*FAST, "method=icp", "cases=1", f"hydra.run.dir={folder}", module="icp_pipeline")
    assert out.returncode == 0, out.stderr
    cases = pd.read_parquet(folder / "cases.parquet")
    cases.iloc[:0].to_parquet(folder / "cases.parquet", index=False)
    return folder


def test_a_job_folder_with_zero_cases_is_skipped_with_a_warning(
    sweep, zero_case_shard, tmp_path, caplog
):
    runs_dir = tmp_path / "runs"
    copy_job(sweep, "icp", runs_dir / "icp_pse")
    empty = shutil.copytree(zero_case_shard, runs_dir / "icp_shard2")
    no_columns = runs_dir / "no_columns"
    no_columns.mkdir()
    pd.DataFrame().to_parquet(no_columns / "cases.parquet")
    with caplog.at_level(logging.WARNING, logger="icp_pipeline.analysis"):
        runs = load_runs([runs_dir])
    assert runs.jobs == ((runs_dir / "icp_pse").resolve(),) and len(runs.cases) == 2
    assert set(runs.skipped) == {empty.resolve(), no_columns.resolve()}
    assert any("skipped 2 job folder(s) with zero cases" in note for note in runs.notes)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(str(empty.resolve()) in w for w in warned), warned
    assert any(str(no_columns.resolve()) in w for w in warned), warned
    assert "skipped 2 job folder(s)" in runs.summary()

    # the command analyses the rest, saying which folders it left out
    out = run(runs_dir, "--out", tmp_path / "out", "--only", "table1,runtime")
    assert out.returncode == 0, out.stderr
    assert str(empty.resolve()) in out.stderr and "Traceback" not in out.stderr
    assert len(pd.read_csv(tmp_path / "out" / "table1.csv")) == 1

    # nothing but empty folders: a clear error
    with pytest.raises(AnalysisInputError, match="no cases in any of the 2 job folder"):
        load_runs([empty, no_columns])


def truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def assert_refused(argv, argument, capsys, out_dir=None):
    """The analysis command exits 2 naming ``argument`` before writing anything."""
    with pytest.raises(SystemExit) as exit_:
        analysis_main([str(a) for a in argv])
    stdout, stderr = capsys.readouterr()
    assert exit_.value.code == 2
    assert f"error: {argument}" in stderr, stderr
    assert "Traceback" not in stderr and stdout == ""
    if out_dir is not None:
        assert not out_dir.exists()
    return stderr


def test_damaged_tables_are_named_before_any_notebook(sweep, tmp_path, capsys):
    out_dir = tmp_path / "out"
    merged = copy_job(sweep, "icp", tmp_path / "merged")
    truncate(merged / "cases.parquet")
    err = assert_refused([tmp_path / "merged", "--out", out_dir], "RUN", capsys, out_dir)
    assert str(merged / "cases.parquet") in err and "damaged" in err

    per_case = copy_job(sweep, "icp", tmp_path / "per_case")
    truncate(per_case / "cases" / "00001.parquet")
    err = assert_refused([per_case, "--out", out_dir], "RUN", capsys, out_dir)
    assert str(per_case / "cases" / "00001.parquet") in err

    steps = copy_job(sweep, "icp", tmp_path / "steps")
    truncate(steps / "steps.parquet")
    err = assert_refused([steps, "--out", out_dir, "--only", "coverage"], "RUN", capsys, out_dir)
    assert str(steps / "steps.parquet") in err and "--only" in err
    steps_case = copy_job(sweep, "icp", tmp_path / "steps_case")
    truncate(steps_case / "steps" / "00000.parquet")
    err = assert_refused([steps_case, "--out", out_dir, "--only", "runtime"], "RUN", capsys)
    assert str(steps_case / "steps" / "00000.parquet") in err
    assert load_runs([steps]).cases["case"].tolist() == [0, 1]  # table1 alone needs no steps

    out = run(tmp_path / "merged", "--out", out_dir)  # the same, as a user sees it
    assert out.returncode == 2 and str(merged / "cases.parquet") in out.stderr
    assert "Traceback" not in out.stderr and not out_dir.exists()


def test_a_merged_table_older_than_its_per_case_files_is_refused_or_a_warning(sweep, tmp_path):
    job = copy_job(sweep, "icp", tmp_path / "job")
    cases = pd.read_parquet(job / "cases.parquet")
    cases[cases["case"] == 0].to_parquet(job / "cases.parquet")  # as after a killed run
    with pytest.raises(AnalysisInputError, match="1 rows, the per-case files hold 2"):
        load_runs([job])
    runs = load_runs([job], verify="warn")
    assert len(runs.cases) == 1
    assert any("holds 1 case(s)" in n and "out of date" in n for n in runs.notes), runs.notes
    assert any(n.startswith("WARNING: UNVERIFIED") for n in runs.notes), runs.notes


def test_command_line_mistakes_are_refused_before_anything_is_written(sweep, tmp_path, capsys):
    out_dir = tmp_path / "out"
    report = tmp_path / "report.txt"
    report.write_text("an earlier report\n")
    job = job_of(sweep, "icp", "pse")
    assert_refused([sweep, "--out", report], "--out", capsys)
    assert report.read_text() == "an earlier report\n"  # not replaced
    assert_refused([sweep, "--out", report / "out"], "--out", capsys)
    assert_refused([sweep, "--out", job / "analysis"], "--out", capsys, job / "analysis")
    assert_refused([sweep, "--out", out_dir, "--timeout", "0"], "--timeout", capsys, out_dir)
    assert_refused([sweep, "--out", out_dir, "--only", ","], "--only", capsys, out_dir)
    assert_refused([tmp_path / "missing", "--out", out_dir], "RUN", capsys, out_dir)
    assert_refused([report, "--out", out_dir], "RUN", capsys, out_dir)  # not a folder
    (tmp_path / "not_runs").mkdir()
    assert_refused([tmp_path / "not_runs", "--out", out_dir], "RUN", capsys, out_dir)

    out = run(sweep, "--out", report)  # as a user sees it
    assert out.returncode == 2 and "--out" in out.stderr and str(report) in out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert report.read_text() == "an earlier report\n"


def test_stamping_again_replaces_the_stamp_and_nothing_else(tmp_path):
    """A generated Markdown file stamped twice is the file stamped once: one blank line, then
    the stamp, whatever blank lines stood before the old one."""
    from icp_pipeline.analysis.stamp import STAMP_PREFIX, stamp

    results, runs = tmp_path / "results", tmp_path / "runs"
    results.mkdir()
    runs.mkdir()
    page = results / "table.md"
    page.write_text(f"# Table\n\n| a |\n\n\n\n{STAMP_PREFIX}commit old -->\n", encoding="utf-8")
    stamp(results, runs)
    once = page.read_text(encoding="utf-8")
    stamp(results, runs)
    assert page.read_text(encoding="utf-8") == once
    body, last = once.rstrip("\n").rsplit("\n", 1)
    assert last.startswith(STAMP_PREFIX) and "old" not in last
    assert body == "# Table\n\n| a |\n"
