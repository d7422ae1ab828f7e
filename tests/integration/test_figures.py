"""The figures of docs/results, rendered on a small folder and checked as a reviewer would:
every axis has data, one series per method of the folder (a method the figure cannot show is
named in its legend with the reason), a unit on every axis label, no font below 8 pt, one- or
two-column widths. Also the episode figure from the committed MCAP logs, through its own command
and the replay's ``--figure``."""

import re
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import Collection, LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from icp_pipeline.analysis import figures as F  # noqa: E402
from icp_pipeline.analysis import load_runs, style  # noqa: E402
from icp_pipeline.analysis.episode_case import choose  # noqa: E402
from icp_pipeline.record.episode import load_episode  # noqa: E402
from icp_pipeline.record.episode_figure import episode_figure  # noqa: E402
from icp_pipeline.record.episode_figure import main as figure_main  # noqa: E402

from ..conftest import REPO_ROOT  # noqa: E402

REFERENCE = REPO_ROOT / "tests" / "reference_runs"
ICP_JOB = next(REFERENCE.glob("icp_pse_*"))
LOGS = sorted((ICP_JOB / "logs").glob("case_*.mcap"))
UNIT = re.compile(r"\([^()]+\)$")  # a label ends with its unit in parentheses
N_BOOT = 200

# method, settings, crowd sizes: ICP at its reference NI/CS in PSE and SSE and one NI variant,
# OffCP, ACP-W, the ORCA robot (no predictor: no CR, no radii, no execution scheme)
CONFIGS = [
    ("icp", dict(es="pse", ni=3, cs=8), (5, 10)),
    ("icp", dict(es="pse", ni=1, cs=8), (10,)),
    ("icp", dict(es="sse", ni=3, cs=8), (10,)),
    ("offcp", dict(es="pse", ni=pd.NA, cs=8), (5, 10)),
    ("acp_w", dict(es="pse", ni=pd.NA, cs=pd.NA), (5, 10)),
    ("orca", dict(es=pd.NA, ni=pd.NA, cs=pd.NA, predictor=pd.NA, planner=pd.NA, alpha=pd.NA),
     (5, 10)),
]  # fmt: skip
METHODS = {"icp", "offcp", "acp_w", "orca"}


def _set(frame, column, value):
    frame[column] = pd.Series([value] * len(frame), index=frame.index, dtype=frame[column].dtype)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """Job folders made from the committed ICP reference job (its 2 cases plus a third, values
    perturbed per configuration): each configuration of CONFIGS at each of its crowd sizes."""
    root = tmp_path_factory.mktemp("figures")
    cases0 = pd.read_parquet(ICP_JOB / "cases.parquet")
    steps0 = pd.read_parquet(ICP_JOB / "steps.parquet")
    extra_cases = cases0[cases0["case"] == 0].assign(case=2)
    extra_steps = steps0[steps0["case"] == 0].assign(case=2)
    cases0 = pd.concat([cases0, extra_cases], ignore_index=True)
    steps0 = pd.concat([steps0, extra_steps], ignore_index=True)
    rng = np.random.default_rng(7)
    k = 0
    for method, settings, sizes in CONFIGS:
        for humans in sizes:
            cases, steps = cases0.copy(), steps0.copy()
            k += 1
            for frame in (cases, steps):
                _set(frame, "method", method)
                _set(frame, "humans", humans)
                _set(frame, "job_hash", f"{k:010d}")
                for column, value in settings.items():
                    _set(frame, column, value)
            n = len(cases)
            taus = [f"cr_tau{t}" for t in range(1, 6)]
            if method == "orca":
                cases[["cr", "cr_after_start", *taus]] = np.nan
                steps[[c for c in steps if c.startswith("radius_tau")]] = np.nan
            else:
                shift = rng.normal(0, 0.02, n)
                for column in ["cr", "cr_after_start", *taus]:
                    cases[column] = np.clip(cases[column] + shift, 0, 1)
                radius = [c for c in steps if c.startswith("radius_tau")]
                steps[radius] = steps[radius] * rng.uniform(0.7, 1.3)
            cases["nt"] = cases["nt"] + rng.choice([-0.25, 0.0, 0.25, 0.5], n)
            cases["itr"] = np.clip(cases["itr"] + rng.normal(0, 0.02, n), 0, 1)
            times = [c for c in steps if c.startswith("time_")]
            steps[times] = steps[times] * rng.uniform(0.5, 1.5, (len(steps), 1))
            job = root / f"job{k:02d}"
            job.mkdir()
            cases.to_parquet(job / "cases.parquet")
            steps.to_parquet(job / "steps.parquet")
            (job / "config.yaml").write_text("physics:\n  time_step: 0.25\n")
    return root


@pytest.fixture(scope="module")
def runs(folder):
    return load_runs([folder], verify=False)  # hand-made folders: no manifest vouches for them


def _has_data(artist) -> bool:
    if isinstance(artist, Line2D):
        return bool(np.isfinite(np.asarray(artist.get_xydata(), float)).all(axis=1).any())
    if isinstance(artist, LineCollection):
        return any(len(s) for s in artist.get_segments())
    if isinstance(artist, Collection):
        offsets = np.asarray(artist.get_offsets(), float)
        return bool(len(offsets) and np.isfinite(offsets).all(axis=1).any())
    if isinstance(artist, Rectangle):
        return bool(np.isfinite(artist.get_width()) and artist.get_width() > 0)
    return False


def _numeric(texts) -> bool:
    for text in texts:
        try:
            float(text.replace("−", "-"))
            return True
        except ValueError:
            continue
    return False


def check_figure(fig, methods: set[str], absent: set[str] = frozenset()):
    """The checks of the issue ("Done when"), on a drawn figure."""
    fig.canvas.draw()
    width = fig.get_size_inches()[0]
    assert width in (style.ONE_COLUMN, style.TWO_COLUMNS), f"width {width} in"
    small = [
        (t.get_text(), t.get_fontsize())
        for t in fig.findobj(Text)
        if t.get_visible() and t.get_text().strip() and t.get_fontsize() < style.FONT_SIZE
    ]
    assert not small, f"fonts below {style.FONT_SIZE} pt: {small}"
    panels = [ax for ax in fig.axes if ax.axison]
    assert panels, "no panel"
    for ax in panels:
        tagged = ax.findobj(lambda a: (a.get_gid() or "").startswith("method="))
        assert any(_has_data(a) for a in tagged), f"panel {ax.get_title(loc='left')!r}: no data"
        for axis, shared in (("x", ax.get_shared_x_axes()), ("y", ax.get_shared_y_axes())):
            ticks = [
                t.get_text()
                for t in getattr(ax, f"get_{axis}ticklabels")()
                if t.get_visible() and t.get_text()
            ]
            if not _numeric(ticks):
                continue  # categories (methods, configurations) or no tick labels
            labels = [getattr(a, f"get_{axis}label")() for a in shared.get_siblings(ax)]
            labels = [label for label in labels if label]
            assert labels, f"panel {ax.get_title(loc='left')!r}: {axis} axis without a label"
            for label in labels:
                assert UNIT.search(label), f"{axis} label {label!r} carries no unit"
    drawn, missing = style.methods_drawn(fig)
    assert drawn | missing == methods, (drawn, missing)
    assert not drawn & missing, drawn & missing
    assert missing == set(absent), missing
    assert len(drawn) == len(methods) - len(missing)  # one series per method shown
    legend_text = " ".join(t.get_text() for made in fig.legends for t in made.get_texts())
    for method in missing:  # the absence is stated, with its reason
        assert re.search(rf"{re.escape(style.name(method))}: \w", legend_text), method


def test_per_case(runs):
    fig, notes = F.per_case_figure(runs.cases, rng=np.random.default_rng(0), n_boot=N_BOOT)
    check_figure(fig, METHODS, absent={"orca"})
    # a row per scheme with ICP and a baseline (SSE has ICP only: left out, and said),
    # CR/NT/ITR columns of differences ICP − baseline, zero marked
    assert [ax.get_title(loc="left") for ax in fig.axes] == ["PSE: ΔCR", "PSE: ΔNT", "PSE: ΔITR"]
    assert notes == ["SSE: no baseline job, row left out."]
    for ax in fig.axes:
        assert any(tuple(line.get_xdata()) == (0, 0) for line in ax.get_lines())
    plt.close(fig)


def test_runtime(runs):
    stats = F.runtime_intervals(F.runtime_by_case(runs.steps()), np.random.default_rng(0), N_BOOT)
    fig, _ = F.runtime_figure(stats)
    check_figure(fig, METHODS)
    # the stages in words, a linear scale, ms per planning step
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "MPC solves" in legend and not any("_" in text for text in legend)
    assert all(ax.get_xscale() == "linear" for ax in fig.axes)
    # stacked: the stage means add up to the mean total of every configuration
    stages = stats[[f"time_{s}" for s in F.STAGES]].sum(axis=1)
    assert np.allclose(stages, stats["time_total"], rtol=1e-9)
    assert (stats["time_total_lo"] <= stats["time_total"]).all()
    assert (stats["time_total"] <= stats["time_total_hi"]).all()
    plt.close(fig)


def test_coverage_tau(runs):
    per_tau = F.coverage_tau_intervals(runs.cases, np.random.default_rng(0), N_BOOT)
    fig, _ = F.coverage_tau_figure(per_tau, runs.cases, dt=0.25)
    check_figure(fig, METHODS, absent={"orca"})
    # one panel per method, the target 1 − α drawn in every one
    assert len(fig.axes) == 3
    for ax in fig.axes:
        targets = [line for line in ax.get_lines() if line.get_ydata()[0] == pytest.approx(0.95)]
        assert targets, ax.get_title(loc="left")
    plt.close(fig)


def test_coverage_radii(runs):
    fig, _ = F.coverage_radii_figure(runs.steps(), dt=0.25)
    check_figure(fig, METHODS, absent={"orca"})
    # x in seconds: the last planning frame of the runs at t·dt
    last = runs.steps()["t"].max() * 0.25
    xmax = max(np.nanmax(line.get_xdata()) for ax in fig.axes for line in ax.get_lines())
    assert xmax <= last and fig.axes[-1].get_xlabel() == "time in the episode (s)"
    plt.close(fig)


def test_density(runs):
    stats = F.density_intervals(runs.cases, np.random.default_rng(0), N_BOOT)
    fig, notes = F.density_figure(stats, runs.cases)
    check_figure(fig, METHODS)
    # one panel per metric; CR's target drawn; ORCA's missing CR stated
    assert [ax.get_ylabel().split(" (")[0] for ax in fig.axes] == ["SR", "CR", "NT", "ITR"]
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert "ORCA: no CR (no predictions)" in legend
    assert notes == ["left out (one crowd size only): ICP (NI=1, CS=8)"]
    # SR's interval is Wilson's: inside [0, 1], around the rate
    assert ((stats["sr_lo"] <= stats["sr"]) & (stats["sr"] <= stats["sr_hi"])).all()
    assert (stats["sr_hi"] <= 1).all() and (stats["sr_lo"] >= 0).all()
    plt.close(fig)


def test_figures_of_the_committed_reference_runs():
    """The real runs of tests/reference_runs (ICP, OffCP, AICP; 6 humans, 1-2 cases)."""
    runs = load_runs([REFERENCE])
    methods = set(runs.cases["method"])
    assert methods == {"icp", "offcp", "aicp"}
    fig, _ = F.per_case_figure(runs.cases, rng=np.random.default_rng(0), n_boot=N_BOOT)
    check_figure(fig, methods)
    stats = F.runtime_intervals(F.runtime_by_case(runs.steps()), np.random.default_rng(0), N_BOOT)
    check_figure(F.runtime_figure(stats)[0], methods)
    per_tau = F.coverage_tau_intervals(runs.cases, np.random.default_rng(0), N_BOOT)
    check_figure(F.coverage_tau_figure(per_tau, runs.cases, dt=0.25)[0], methods)
    check_figure(F.coverage_radii_figure(runs.steps(), dt=0.25)[0], methods)
    plt.close("all")


def test_wilson_interval():
    p, lo, hi = F.wilson(98, 100)
    assert (
        p == 0.98
        and lo == pytest.approx(0.9299, abs=1e-4)
        and hi == pytest.approx(0.9945, abs=1e-4)
    )
    assert F.wilson(100, 100)[2] == 1.0 and F.wilson(0, 100)[1] == pytest.approx(0.0, abs=1e-12)


def test_the_episode_case_is_the_largest_paired_coverage_difference(runs):
    case, note = choose(runs.cases)  # ICP (NI=3, CS=8) and OffCP, PSE, the first crowd size
    cases = runs.cases
    icp, offcp = (
        cases[cases["job_hash"] == h].set_index("case") for h in ("0000000001", "0000000005")
    )
    both = icp["success"] & offcp["success"]
    d = (icp["cr"] - offcp["cr"])[both]
    assert case == int(d.idxmax()) and f"Case {case} of 3 paired cases (5 humans, PSE" in note


def test_episode_figure_side_by_side(tmp_path):
    episodes = [load_episode(p) for p in LOGS]
    fig = episode_figure(episodes)
    check_figure(fig, {"icp"})
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert all(t.startswith("ICP (NI=3, CS=8, PSE): goal reached in ") for t in titles)
    plt.close(fig)
    out = tmp_path / "side.png"
    assert figure_main([*map(str, LOGS), "--out", str(out), "--note", "how it was chosen"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_draws_the_episode_figure(tmp_path):
    def replay(*args):
        return subprocess.run(
            [sys.executable, "-m", "icp_pipeline.replay", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=300,
        )

    out = tmp_path / "one.png"
    done = replay(LOGS[0], "--figure", "--out", out)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(out) and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = replay(LOGS[0], "--figure", "--png", "0")  # one output per call
    assert refused.returncode == 2 and "not allowed with argument" in refused.stderr
    refused = replay(LOGS[0], "--figure", "--out", tmp_path / "one.jpg")
    assert refused.returncode == 2 and "--out" in refused.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.png"]
