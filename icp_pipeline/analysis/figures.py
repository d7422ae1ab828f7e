"""The figures of docs/results, drawn from the tables of the analysis (``Runs.cases``,
``Runs.steps()``) in the style of :mod:`icp_pipeline.analysis.style`.

Every function returns the figure (and the notes a notebook prints): the notebooks save them,
the tests inspect them. Intervals are 95 %: Wilson for a success rate, the percentile bootstrap
of the mean (:func:`icp_pipeline.analysis.stats.bootstrap_mean`, cases resampled) for every
other mean. A drawn series carries its method (``style.tag``); a method of the runs a figure
cannot show is named in its legend with the reason (``style.absent``).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from icp_pipeline.analysis import style
from icp_pipeline.analysis.stats import bootstrap_mean
from icp_pipeline.analysis.tables import (
    CONFIG_COLUMNS,
    STAGES,
    config_labels,
    pair_cases,
    paper_order,
)

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
N_BOOT = 10_000


def add_caption(fig, text: str, fontsize: float = 8.5) -> None:
    """Write ``text`` under the panels, wrapped to the figure's width; the panels keep clear."""
    width_in, height_in = fig.get_size_inches()
    wrapped = textwrap.fill(text, int(width_in * 72 / (0.56 * fontsize)))
    strip = ((wrapped.count("\n") + 1) * fontsize * 1.4 + 10) / (height_in * 72)
    fig.text(0.01, 0.01, wrapped, fontsize=fontsize, va="bottom", ha="left")
    fig.get_layout_engine().set(rect=(0, strip, 1, 1 - strip))


# --------------------------------------------------------------------------- statistics


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float, float]:
    """Success rate ``successes / n`` and its Wilson score interval; NaNs for n = 0."""
    if n == 0:
        return math.nan, math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return p, max(0.0, centre - half), min(1.0, centre + half)


def mean_interval(values, rng: np.random.Generator, n_boot: int = N_BOOT):
    """Mean of the finite ``values`` and its bootstrap 95 % interval (NaNs when none)."""
    values = np.asarray(values, dtype=np.float64)
    return bootstrap_mean(values[np.isfinite(values)], rng, n_boot)


def ratio_interval(sums, counts, rng: np.random.Generator, n_boot: int = N_BOOT):
    """``sum(sums) / sum(counts)`` (e.g. the mean time per planning step over every step of
    every case) and its percentile bootstrap 95 % interval, whole cases resampled (the steps of
    one case are not independent). sums, counts (n_cases,)."""
    sums, counts = np.asarray(sums, dtype=np.float64), np.asarray(counts, dtype=np.float64)
    if len(sums) == 0 or counts.sum() == 0:
        return math.nan, math.nan, math.nan
    estimates = np.empty(n_boot)
    chunk = max(1, 2_000_000 // len(sums))
    for start in range(0, n_boot, chunk):
        k = rng.integers(0, len(sums), size=(min(chunk, n_boot - start), len(sums)))
        estimates[start : start + len(k)] = sums[k].sum(axis=1) / counts[k].sum(axis=1)
    lo, hi = np.percentile(estimates, [2.5, 97.5])
    return float(sums.sum() / counts.sum()), float(lo), float(hi)


def time_step(jobs: Sequence[str | Path], cases: pd.DataFrame | None = None) -> float:
    """The frame period (s) of the runs: ``physics.time_step`` of every job's ``config.yaml``
    (one value), else NT / t_goal of the successful cases.

    Raises ValueError when the jobs disagree or no source gives it.
    """
    import yaml

    values = set()
    for job in map(Path, jobs):
        path = job / "config.yaml"
        if path.is_file():
            config = yaml.safe_load(path.read_text()) or {}
            value = (config.get("physics") or {}).get("time_step")
            if value is not None:
                values.add(round(float(value), 12))
    if not values and cases is not None and {"nt", "t_goal"} <= set(cases.columns):
        ok = cases[cases["success"] & (cases["t_goal"] > 0)]
        values = set((ok["nt"] / ok["t_goal"]).round(9).dropna())
    if len(values) != 1:
        raise ValueError(f"the runs' frame period is not one value: {sorted(values) or 'none'}")
    return float(values.pop())


# --------------------------------------------------------------------------- configurations


def configurations(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration of ``frame`` (cases or steps), in paper order."""
    return paper_order(frame.drop_duplicates(list(CONFIG_COLUMNS))[list(CONFIG_COLUMNS)])


def is_reference(frame: pd.DataFrame, ni: int, cs: int) -> pd.Series:
    """Rows whose NI and CS are the reference ones (or do not apply, e.g. ACP's)."""
    ni_ok = frame["ni"].isna() | (frame["ni"] == ni)
    cs_ok = frame["cs"].isna() | (frame["cs"] == cs)
    return (ni_ok & cs_ok).fillna(False).astype(bool)


def reference_configurations(
    frame: pd.DataFrame, ni: int, cs: int, by: Sequence[str] = ("method", "es", "humans")
) -> pd.DataFrame:
    """Per value of ``by``: the configurations with the reference NI and CS, else the first one
    in paper order (the configurations of ``frame``, one row each)."""
    configs = configurations(frame)
    keep = []
    for _, group in configs.groupby(list(by), dropna=False, sort=False):
        wanted = group[is_reference(group, ni, cs)]
        keep.append(wanted if not wanted.empty else group.head(1))
    return paper_order(pd.concat(keep)) if keep else configs


def select(frame: pd.DataFrame, config: pd.Series) -> pd.Series:
    """Mask of the rows of ``frame`` in configuration ``config`` (nulls match nulls)."""
    mask = pd.Series(True, index=frame.index)
    for column in CONFIG_COLUMNS:
        value = config[column]
        mask &= frame[column].isna() if pd.isna(value) else (frame[column] == value)
    return mask.fillna(False).astype(bool)


def setting_text(config: pd.Series, columns: Sequence[str]) -> str:
    """The settings ``columns`` of one configuration in words: "PSE, NI=3, CS=8, 10 humans"."""
    parts = []
    for column in columns:
        value = config[column]
        if pd.isna(value):
            continue
        if column == "es":
            parts.append(str(value).upper())
        elif column in ("ni", "cs"):
            parts.append(f"{column.upper()}={value}")
        elif column == "humans":
            parts.append(f"{value} humans")
        else:
            parts.append(f"{column}={value}")
    return ", ".join(parts)


def varying(frame: pd.DataFrame, columns: Sequence[str] = CONFIG_COLUMNS) -> list[str]:
    """The columns of ``columns`` that take several values in ``frame`` (job_hash and seed
    left out: they only tell configurations apart)."""
    return [
        c for c in columns if c not in ("job_hash", "method") and frame[c].nunique(dropna=False) > 1
    ]


def _ramp(method: str, k: int, count: int):
    """The method's colour, lightened for the first of ``count`` values (k = 0) and full for
    the last: a lightness order when one method has several crowd sizes."""
    from matplotlib.colors import to_rgb

    base = np.array(to_rgb(style.color(method)))
    share = 0.55 * (1 - k / (count - 1)) if count > 1 else 0.0  # 0.55 white for the first
    return tuple(base + (1 - base) * share)


def _no_data(ax, text: str) -> None:
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, wrap=True)


# --------------------------------------------------------------------------- per case


PER_CASE_METRICS = ("cr", "nt", "itr")


def bulk_range(values: np.ndarray, extra: Sequence[float] = (), share: float = 0.02):
    """(lo, hi) spanning the central ``1 − 2·share`` of ``values``, 0 and ``extra`` (e.g. the
    ends of the intervals drawn), padded: the few values outside are drawn on the edge."""
    values = np.asarray(values, dtype=float)
    ends = [0.0, *extra]
    if len(values):
        ends += list(np.quantile(values, [share, 1 - share]))
    low, high = min(ends), max(ends)
    pad = 0.06 * (high - low) if high > low else 0.05
    return low - pad, high + pad


def _paired_baseline(cases, icp_mask, config, es):
    """Cases of the baseline ``config`` paired with the ICP cases of scheme ``es`` (the ORCA
    robot has no scheme: it pairs with both)."""
    mask = select(cases, config)
    if pd.isna(config["es"]):
        on = ("humans", "simulator", "seed")
    else:
        on = ("es", "alpha", "humans", "predictor", "simulator", "planner", "seed")
    return pair_cases(cases, icp_mask, mask, on=on)


def per_case_figure(
    cases: pd.DataFrame,
    *,
    ni: int = 3,
    cs: int = 8,
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
    share: float = 0.02,
):
    """ICP against every other MPC method, case by case: per execution scheme (rows) and metric
    (CR, NT, ITR; columns), the per-case differences ICP − baseline on the same crowd (dots),
    their mean and its bootstrap 95 % interval (black), zero marked, and the side where ICP is
    better shaded. Pairs count where both runs reached the goal. The x axis spans the central
    ``1 − 2·share`` of the differences; the few outside sit on its edge as triangles with their
    count. The ORCA robot (no predictor,
    another planner) is left out and the legend says so. Returns (fig, notes)."""
    import matplotlib.pyplot as plt

    style.apply()
    notes, rows = [], []
    methods = style.ordered(cases["method"])
    icp_configs = reference_configurations(
        cases[cases["method"] == "icp"], ni, cs, ("es", "humans")
    )
    mpc = cases["method"].isin(set(methods) - {"icp", "orca"})
    for es in ("pse", "sse"):
        icp_here = icp_configs[icp_configs["es"] == es]
        if icp_here.empty:
            if (cases["es"] == es).any():
                notes.append(f"{es.upper()}: no ICP job, row left out.")
            continue
        others = reference_configurations(cases[mpc & (cases["es"] == es)], ni, cs)
        baselines = []
        for method in style.ordered(others["method"]):
            name, found = style.name(method), []
            for _, icp_config in icp_here.iterrows():  # one ICP configuration per crowd size
                same = others[
                    (others["method"] == method) & (others["humans"] == icp_config["humans"])
                ]
                for _, config in same.iterrows():
                    icp_mask, base_mask = select(cases, icp_config), select(cases, config)
                    pairs = pair_cases(cases, icp_mask, base_mask)
                    unpaired = int(icp_mask.sum()) + int(base_mask.sum()) - 2 * len(pairs)
                    if unpaired and not pairs.empty:
                        notes.append(
                            f"{es.upper()}: {unpaired} case(s) of ICP or {name} without a pair."
                        )
                    found.append(pairs)
            pairs = pd.concat(found, ignore_index=True) if found else pd.DataFrame()
            if pairs.empty:
                notes.append(f"{es.upper()}: no case ran with both ICP and {name}.")
                continue
            both = (pairs["success_left"] & pairs["success_right"]).fillna(False).astype(bool)
            baselines.append((method, pairs[both]))
        if not baselines:
            notes.append(f"{es.upper()}: no baseline job, row left out.")
            continue
        rows.append((es, icp_here.iloc[0], baselines))
    shown = {m for _, _, b in rows for m, _ in b}
    height = 0.5 + 0.3 * max((len(b) for _, _, b in rows), default=1)
    fig, axes = style.figure(
        style.TWO_COLUMNS,
        0.95 + height * max(len(rows), 1),
        nrows=max(len(rows), 1),
        ncols=len(PER_CASE_METRICS),
        squeeze=False,
        sharex="col",
        sharey="row",
    )
    if not rows:
        for ax in axes.flat:
            ax.remove()
        fig.text(0.5, 0.5, "Nothing to compare: no ICP job with a baseline.", ha="center")
        return fig, notes
    jitter = np.random.default_rng(0)  # vertical spread of the dots only (not the data)
    for c, metric in enumerate(PER_CASE_METRICS):
        diffs = [
            (p[f"{metric}_left"] - p[f"{metric}_right"]).astype(float).dropna().to_numpy()
            for _, _, b in rows
            for _, p in b
        ]
        values = np.concatenate(diffs) if diffs else np.empty(0)
        intervals = [mean_interval(d, rng, n_boot) for d in diffs]
        lo, hi = bulk_range(values, [v for i in intervals for v in i[1:] if np.isfinite(v)], share)
        intervals = iter(intervals)
        metric_name, unit = style.METRIC_LABELS[metric].split(" (", 1)
        better_right = style.BETTER[metric] == "max"
        for r, (es, _, baselines) in enumerate(rows):
            ax = axes[r, c]
            ax.set_xlim(lo, hi)
            ax.axvspan(0, hi if better_right else lo, color=style.color("icp"), alpha=0.07, lw=0)
            ax.axvline(0, color=style.GREY, lw=0.8, zorder=1)
            for k, (method, pairs) in enumerate(baselines):
                d = (pairs[f"{metric}_left"] - pairs[f"{metric}_right"]).astype(float)
                d = d.dropna().to_numpy()
                y = len(baselines) - 1 - k
                mean, mlo, mhi = next(intervals)
                if len(d) == 0:
                    continue
                inside = (d >= lo) & (d <= hi)
                yy = y + jitter.uniform(-0.22, 0.22, len(d))
                style.tag(
                    ax.scatter(
                        d[inside],
                        yy[inside],
                        s=5,
                        color=style.color(method),
                        alpha=0.45,
                        lw=0,
                        zorder=2,
                    ),
                    method,
                )
                for side, mark, edge, dx in ((d < lo, "<", lo, 6), (d > hi, ">", hi, -6)):
                    if side.any():
                        ax.scatter(
                            [edge],
                            [y],
                            marker=mark,
                            s=18,
                            color=style.color(method),
                            clip_on=False,
                            zorder=4,
                        )
                        ax.annotate(
                            f"{int(side.sum())}",
                            (edge, y),
                            xytext=(dx, 0),
                            textcoords="offset points",
                            va="center",
                            ha="left" if dx > 0 else "right",
                            fontsize=8,
                        )
                ax.errorbar(
                    [mean],
                    [y],
                    xerr=[[mean - mlo], [mhi - mean]],
                    fmt="D",
                    ms=4,
                    mfc=style.color(method),
                    mec="black",
                    ecolor="black",
                    elinewidth=1.2,
                    capsize=2.5,
                    zorder=5,
                )
            ax.set_ylim(-0.6, len(baselines) - 0.4)
            ax.grid(axis="y", visible=False)
            ax.set_title(f"{es.upper()}: Δ{metric_name}", loc="left")
            ax.set_title(
                "ICP better →" if better_right else "← ICP better",
                loc="right",
                color=style.color("icp"),
                fontsize=8,
            )
            if c == 0:
                ticks = [len(baselines) - 1 - k for k in range(len(baselines))]
                names = [f"{style.name(m)} (n={len(p)})" for m, p in baselines]
                ax.set_yticks(ticks, names)
                for tick, (method, _) in zip(ax.get_yticklabels(), baselines, strict=True):
                    tick.set_color(style.color(method))
            if r == len(rows) - 1:
                ax.set_xlabel(f"Δ{metric_name} ({unit}")
    icp_label = setting_text(rows[0][1], ("ni", "cs"))
    handles = [
        style.patch_handle(
            f"ICP ({icp_label}) better: Δ = ICP − baseline", style.color("icp"), 0.15
        ),
        plt.Line2D(
            [],
            [],
            ls="none",
            marker="D",
            mfc="white",
            mec="black",
            ms=4,
            label="mean, 95 % bootstrap interval",
        ),
    ]
    style.tag(handles[0], "icp")
    handles += [
        style.absent(m, "not paired (no predictor, another planner)")
        for m in methods
        if m == "orca"
    ]
    handles += [
        style.absent(m, "no paired case") for m in methods if m not in shown | {"icp", "orca"}
    ]
    style.legend(fig, handles, loc="outside lower center", ncols=2)
    return fig, notes


# --------------------------------------------------------------------------- runtime


def runtime_by_case(steps: pd.DataFrame) -> pd.DataFrame:
    """Per (configuration, case): planning steps and the summed seconds of every stage and of
    the total (``time_<stage>``), from the steps with the first step of each job left out."""
    first = steps.sort_values(["case", "t"]).groupby("job").head(1).index  # start-up step
    steps = steps.drop(index=first)
    columns = [f"time_{s}" for s in STAGES] + ["time_total"]
    grouped = steps.groupby([*CONFIG_COLUMNS, "case"], dropna=False)
    table = grouped[columns].sum().join(grouped.size().rename("steps"))
    return table.reset_index()


def runtime_intervals(
    by_case: pd.DataFrame, rng: np.random.Generator, n_boot: int = N_BOOT
) -> pd.DataFrame:
    """Per configuration: mean ms per planning step of every stage and the total (over every
    step), with the total's bootstrap 95 % interval (cases resampled): ``time_total_lo/hi``."""
    rows = []
    for values, group in by_case.groupby(list(CONFIG_COLUMNS), dropna=False, sort=False):
        row = dict(zip(CONFIG_COLUMNS, values, strict=True))
        count = group["steps"].sum()
        for stage in [*STAGES, "total"]:
            row[f"time_{stage}"] = 1e3 * group[f"time_{stage}"].sum() / count
        _, lo, hi = ratio_interval(1e3 * group["time_total"], group["steps"], rng, n_boot)
        row.update(time_total_lo=lo, time_total_hi=hi, steps=int(count), cases=len(group))
        rows.append(row)
    out = pd.DataFrame(rows)
    for column in CONFIG_COLUMNS:
        out[column] = out[column].astype(by_case[column].dtype)
    return paper_order(out)


BUDGET_MS = {"pse": 1250.0, "sse": 250.0}  # the replanning period of each scheme


def runtime_figure(stats: pd.DataFrame):
    """Planning time by stage: per method a panel of stacked horizontal bars (one per
    configuration) of the mean ms per planning step of every stage, the total's 95 % interval
    and value at the bar's end; linear scale, shared by the panels. ``stats``: the output of
    :func:`runtime_intervals`. Returns (fig, notes)."""
    import matplotlib.pyplot as plt

    style.apply()
    notes = []
    methods = style.ordered(stats["method"])
    used = [s for s in STAGES if stats[f"time_{s}"].fillna(0).gt(0).any()]
    bars = {m: stats[stats["method"] == m] for m in methods}
    counts = [max(len(b), 1) for b in bars.values()]
    fig, axes = style.figure(
        style.TWO_COLUMNS,
        1.05 + 0.2 * sum(counts) + 0.32 * len(methods),
        nrows=max(len(methods), 1),
        sharex=True,
        squeeze=False,
        gridspec_kw={"height_ratios": [c + 0.9 for c in counts] or [1]},
    )
    axes = axes[:, 0]
    top = float(np.nanmax(stats["time_total_hi"])) if len(stats) else 1.0
    for ax, method in zip(axes, methods, strict=True):
        frame = bars[method]
        inner = varying(frame) or ["es"]
        labels = [setting_text(row, inner) or "no scheme" for _, row in frame.iterrows()]
        y = np.arange(len(frame))[::-1]
        left = np.zeros(len(frame))
        for stage in used:
            width = frame[f"time_{stage}"].fillna(0.0).to_numpy()
            style.tag(
                ax.barh(y, width, left=left, height=0.7, color=style.STAGE_COLORS[stage], lw=0),
                method,
            )
            left += width
        total = frame["time_total"].to_numpy()
        ax.errorbar(
            total,
            y,
            xerr=[total - frame["time_total_lo"], frame["time_total_hi"] - total],
            fmt="none",
            ecolor="black",
            elinewidth=0.9,
            capsize=2,
        )
        for yy, value, hi in zip(y, total, frame["time_total_hi"], strict=True):
            text = f"{value:.2f} ms" if value >= 0.1 else f"{value:.3f} ms"
            ax.annotate(
                text,
                (max(hi, value), yy),
                xytext=(4, 0),
                textcoords="offset points",
                va="center",
                fontsize=8,
            )
        ax.set_yticks(y, labels)
        ax.set_ylim(-0.6, len(frame) - 0.4)
        ax.grid(axis="y", visible=False)
        ax.set_title(style.name(method), loc="left", color=style.color(method), fontweight="bold")
    axes[-1].set_xlim(0, 1.18 * top)
    axes[-1].set_xlabel("mean time per planning step (ms)")
    schemes = [es for es in ("pse", "sse") if (stats["es"] == es).any()]
    handles = [style.patch_handle(style.STAGE_NAMES[s], style.STAGE_COLORS[s], 1.0) for s in used]
    handles.append(
        plt.Line2D(
            [],
            [],
            color="black",
            marker="|",
            ms=6,
            lw=0.9,
            label="95 % interval of the mean total (cases resampled)",
        )
    )
    if schemes:
        budget = ", ".join(f"{BUDGET_MS[es]:.0f} ms ({es.upper()})" for es in schemes)
        handles.append(
            plt.Line2D([], [], ls="none", label=f"real-time budget: {budget}, off the scale")
        )
    style.legend(fig, handles, loc="outside upper center", ncols=2, title="stage")
    return fig, notes


# --------------------------------------------------------------------------- coverage per τ


FALLBACK_STYLES = {"evade": "-", "cache": (0, (4, 2))}  # line style per method.fallback
FALLBACK_LABELS = {"evade": "fallback: evade", "cache": "fallback: cache (the paper's)"}


def fallback_dashes(frame: pd.DataFrame) -> dict:
    """Line style per ``fallback`` when ``frame`` holds both (issue 26: the methods' colours
    stay, the fallback is the dash); empty when it holds one, whose lines stay solid."""
    present = set(frame["fallback"].dropna()) if "fallback" in frame else set()
    return {f: FALLBACK_STYLES.get(f, "-") for f in sorted(present)} if len(present) > 1 else {}


def fallback_handles(dashes: dict) -> list:
    """Legend entries of ``fallback_dashes``."""
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color=style.GREY, ls=ls, label=FALLBACK_LABELS.get(f, f"fallback: {f}"))
        for f, ls in dashes.items()
    ]


def coverage_tau_intervals(
    cases: pd.DataFrame, rng: np.random.Generator, n_boot: int = N_BOOT
) -> pd.DataFrame:
    """Per configuration and τ: the mean coverage over successful cases with a CR, and its
    bootstrap 95 % interval (columns cr_tau<k>, cr_tau<k>_lo, cr_tau<k>_hi, n)."""
    taus = sorted(int(c.removeprefix("cr_tau")) for c in cases.columns if c.startswith("cr_tau"))
    covered = cases[cases["success"].fillna(False).astype(bool)].dropna(subset=["cr"])
    rows = []
    for values, group in covered.groupby(list(CONFIG_COLUMNS), dropna=False, sort=False):
        row = dict(zip(CONFIG_COLUMNS, values, strict=True))
        row["n"] = len(group)
        for k in taus:
            mean, lo, hi = mean_interval(group[f"cr_tau{k}"], rng, n_boot)
            row.update({f"cr_tau{k}": mean, f"cr_tau{k}_lo": lo, f"cr_tau{k}_hi": hi})
        rows.append(row)
    out = pd.DataFrame(rows)
    if out.empty:
        return pd.DataFrame(columns=[*CONFIG_COLUMNS, "n"])
    for column in CONFIG_COLUMNS:
        out[column] = out[column].astype(cases[column].dtype)
    return paper_order(out)


def coverage_tau_figure(
    per_tau: pd.DataFrame, cases: pd.DataFrame, *, dt: float, ni: int = 3, cs: int = 8
):
    """Coverage per prediction step τ, one panel per method: the mean over successful cases of
    each configuration with its 95 % interval band (the reference NI, CS; other NI, CS as thin
    lines without a band), PSE solid and SSE dashed, crowd sizes from light to dark, the target
    1 − α in every panel. ``per_tau``: :func:`coverage_tau_intervals`. Returns (fig, notes)."""
    import matplotlib.pyplot as plt

    style.apply()
    notes = []
    taus = sorted(
        int(c.removeprefix("cr_tau"))
        for c in per_tau.columns
        if c.startswith("cr_tau") and c[6:].isdigit()
    )
    methods = style.ordered(cases["method"])
    shown = style.ordered(per_tau["method"]) if len(per_tau) else []
    ncols = min(max(len(shown), 1), 4)
    nrows = -(-max(len(shown), 1) // ncols)
    fig, axes = style.figure(
        style.TWO_COLUMNS,
        0.95 + 1.75 * nrows,
        nrows=nrows,
        ncols=ncols,
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    for ax in axes.flat[len(shown) :]:
        ax.remove()
    alphas = sorted(per_tau["alpha"].dropna().unique()) if len(per_tau) else []
    humans_all = sorted(per_tau["humans"].dropna().unique()) if len(per_tau) else []
    schemes = [es for es in ("pse", "sse") if (per_tau.get("es") == es).any()]
    dashes = fallback_dashes(per_tau) if len(schemes) <= 1 else {}  # SSE has the dash otherwise
    any_thin = False
    low = min((1 - a for a in alphas), default=1.0)
    for ax, method in zip(axes.flat, shown, strict=False):
        frame = per_tau[per_tau["method"] == method]
        ref = is_reference(frame, ni, cs)
        for _, row in frame.iterrows():
            mean = row[[f"cr_tau{k}" for k in taus]].to_numpy(float)
            lo = row[[f"cr_tau{k}_lo" for k in taus]].to_numpy(float)
            hi = row[[f"cr_tau{k}_hi" for k in taus]].to_numpy(float)
            k = humans_all.index(row["humans"]) if row["humans"] in humans_all else 0
            colour = _ramp(method, k, len(humans_all))
            ls = dashes.get(row["fallback"], "-") if dashes else "--" if row["es"] == "sse" else "-"
            if ref[row.name]:
                ax.fill_between(taus, lo, hi, color=colour, alpha=0.22, lw=0)
                line = ax.plot(taus, mean, ls=ls, color=colour, marker=style.marker(method), ms=3)
                low = min(low, np.nanmin(lo))
            else:
                any_thin = True
                line = ax.plot(taus, mean, ls=ls, color=colour, lw=0.6, alpha=0.7)
                low = min(low, np.nanmin(mean))
            style.tag(line[0], method)
        for alpha in alphas:
            ax.axhline(1 - alpha, color=style.TARGET, lw=0.9, ls=":", zorder=1)
        n = frame["n"]
        n_text = f"n={n.min()}" if n.min() == n.max() else f"n={n.min()}–{n.max()}"
        ax.set_title(f"{style.name(method)} ({n_text})", loc="left", color=style.color(method))
        ax.set_xticks(taus)
    for ax in axes.flat[: len(shown)]:
        ax.set_xlabel(f"step ahead τ (× {dt:g} s)")
    for ax in axes[:, 0]:
        ax.set_ylabel("coverage at τ (fraction)")
    if shown:
        axes.flat[0].set_ylim(max(0.0, low - 0.01), 1.0)
    handles = []
    for alpha in alphas:
        handles.append(
            plt.Line2D(
                [], [], color=style.TARGET, ls=":", lw=0.9, label=f"target 1 − α = {1 - alpha:.2f}"
            )
        )
    handles.append(style.patch_handle("95 % interval of the mean"))
    if len(schemes) > 1:
        handles += [
            plt.Line2D([], [], color=style.GREY, ls="-", label="PSE"),
            plt.Line2D([], [], color=style.GREY, ls="--", label="SSE"),
        ]
    handles += fallback_handles(dashes)
    if any_thin:
        handles.append(
            plt.Line2D(
                [], [], color=style.GREY, lw=0.6, label=f"thin: NI, CS other than {ni}, {cs}"
            )
        )
    if len(humans_all) > 1:
        for k, humans in enumerate(humans_all):
            handles.append(
                plt.Line2D(
                    [], [], color=_ramp("orca", k, len(humans_all)), label=f"{humans} humans"
                )
            )
    for method in methods:
        if method not in shown:
            why = "no coverage (no predictions)" if method == "orca" else "no successful case"
            handles.append(style.absent(method, why))
    style.legend(fig, handles, loc="outside lower center", ncols=3)
    return fig, notes


# --------------------------------------------------------------------------- radii over time


def coverage_radii_figure(
    steps: pd.DataFrame,
    *,
    dt: float,
    taus: Sequence[int] = (1, 5),
    ni: int = 3,
    cs: int = 8,
    min_share: float = 0.5,
):
    """Conformal radii against time in the episode: rows τ (``taus``), columns the execution
    schemes or crowd sizes; per method (reference configuration) the median radius over the
    cases planning at that time and their interquartile range. Times where fewer than
    ``min_share`` of the cases still plan are left out; infinite radii are not drawn. Returns
    (fig, notes)."""
    import matplotlib.pyplot as plt

    style.apply()
    notes = []
    methods = style.ordered(steps["method"])
    radius_cols = [f"radius_tau{k}" for k in taus]
    finite = steps[radius_cols].replace([np.inf, -np.inf], np.nan).notna().any(axis=1)
    with_radii = steps[finite]
    configs = reference_configurations(with_radii, ni, cs) if len(with_radii) else None
    shown = style.ordered(configs["method"]) if configs is not None else []
    dashes = fallback_dashes(configs) if configs is not None else {}
    panel_keys = []
    if configs is not None:
        columns = [c for c in ("es", "humans") if configs[c].nunique(dropna=True) > 1]
        if not columns:
            columns = ["es"]
        for _, config in configs.iterrows():
            key = tuple(config[c] for c in columns)
            if key not in panel_keys:
                panel_keys.append(key)
        panel_keys.sort(key=lambda k: tuple(-1 if pd.isna(v) else str(v).zfill(4) for v in k))
    ncols = max(len(panel_keys), 1)
    fig, axes = style.figure(
        style.TWO_COLUMNS if ncols > 1 else style.ONE_COLUMN,
        0.95 + 1.55 * len(taus),
        nrows=len(taus),
        ncols=ncols,
        squeeze=False,
        sharex=True,
        sharey="row",
    )
    if configs is None:
        for ax in axes.flat:
            _no_data(ax, "no radii in these runs")
        return fig, notes
    for c, key in enumerate(panel_keys):
        title = setting_text(pd.Series(dict(zip(columns, key, strict=True))), columns)
        for r, tau in enumerate(taus):
            ax = axes[r, c]
            for _, config in configs.iterrows():
                if tuple(config[col] for col in columns) != key:
                    continue
                method = str(config["method"])
                group = with_radii[select(with_radii, config)]
                n_cases = len(group[["job", "case"]].drop_duplicates())
                radii = group[["t", f"radius_tau{tau}"]].replace([np.inf, -np.inf], np.nan)
                per_frame = radii.groupby("t")[f"radius_tau{tau}"]
                counts = per_frame.size()
                q = per_frame.quantile([0.25, 0.5, 0.75]).unstack()
                q = q[counts.reindex(q.index) >= max(1, min_share * n_cases)]
                t = q.index.to_numpy(float) * dt
                ax.fill_between(t, q[0.25], q[0.75], color=style.color(method), alpha=0.18, lw=0)
                ls = dashes.get(config["fallback"], "-") if dashes else "-"
                line = ax.plot(t, q[0.5], color=style.color(method), lw=1.1, ls=ls)
                style.tag(line[0], method)
            if r == 0:
                ax.set_title(title or "all runs", loc="left")
            if c == 0:
                ax.set_ylabel(f"radius r$_{{{tau}}}$, τ = {tau} (m)")
            if r == len(taus) - 1:
                ax.set_xlabel("time in the episode (s)")
    for ax in axes[:, 0]:
        ax.set_ylim(0, None)  # once every panel of the row is drawn (autoscaled top)
    handles = [style.method_handle(m, marker="") for m in shown]
    handles += fallback_handles(dashes)
    handles.append(style.patch_handle("median and interquartile range over cases"))
    for method in methods:
        if method not in shown:
            why = "no radii (no predictions)" if method == "orca" else "no finite radius"
            handles.append(style.absent(method, why))
    setting = f"NI={ni}, CS={cs}" if "icp" in shown or "aicp" in shown else ""
    if setting:
        handles.append(
            plt.Line2D([], [], ls="none", label=f"ICP: {setting}; no radii once the goal is near")
        )
    style.legend(fig, handles, loc="outside lower center", ncols=min(len(handles), 3))
    return fig, notes


# --------------------------------------------------------------------------- density


DENSITY_METRICS = ("sr", "cr", "nt", "itr")


def density_intervals(
    cases: pd.DataFrame, rng: np.random.Generator, n_boot: int = N_BOOT
) -> pd.DataFrame:
    """Per configuration (crowd size included): SR with its Wilson interval, and the mean of CR,
    NT, ITR over successful cases with their bootstrap 95 % intervals (``<m>``, ``<m>_lo``,
    ``<m>_hi``, ``<m>_n``; SR's n is every case)."""
    rows = []
    for values, group in cases.groupby(list(CONFIG_COLUMNS), dropna=False, sort=False):
        row = dict(zip(CONFIG_COLUMNS, values, strict=True))
        success = group["success"].fillna(False).astype(bool)
        row["sr"], row["sr_lo"], row["sr_hi"] = wilson(int(success.sum()), len(group))
        row["sr_n"] = len(group)
        for metric in DENSITY_METRICS[1:]:
            v = group.loc[success, metric].astype(float).dropna()
            row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"] = mean_interval(v, rng, n_boot)
            row[f"{metric}_n"] = len(v)
        rows.append(row)
    out = pd.DataFrame(rows)
    for column in CONFIG_COLUMNS:
        out[column] = out[column].astype(cases[column].dtype)
    return paper_order(out)


def density_figure(stats: pd.DataFrame, cases: pd.DataFrame, *, es: str = "pse"):
    """SR, CR, NT and ITR against the number of humans, one panel per metric, a line per method
    configuration run at several crowd sizes with its 95 % interval band (Wilson for SR,
    bootstrap for the means over successful cases), the target 1 − α on CR. ``stats``:
    :func:`density_intervals`. Returns (fig, notes)."""
    import matplotlib.pyplot as plt

    style.apply()
    notes = []
    stats = stats[(stats["es"] == es) | stats["es"].isna()]
    line_key = [c for c in CONFIG_COLUMNS if c not in ("humans", "job_hash")]
    sizes = stats.groupby(line_key, dropna=False)["humans"].transform("nunique")
    lines = stats[sizes > 1]
    single = stats[sizes <= 1]
    if len(single):
        names = ", ".join(config_labels(single, exclude=("humans",)))
        notes.append(f"left out (one crowd size only): {names}")
    methods = style.ordered(cases["method"])
    fig, axes = style.figure(style.TWO_COLUMNS, 4.6, nrows=2, ncols=2, sharex=True)
    xs = sorted(lines["humans"].unique()) if len(lines) else []
    dashes = fallback_dashes(lines)
    drawn_in: dict[str, set[str]] = {m: set() for m in DENSITY_METRICS}
    for ax, metric in zip(axes.flat, DENSITY_METRICS, strict=True):
        groups = [g for _, g in lines.groupby(line_key, dropna=False, sort=False)]
        groups = [g.sort_values("humans") for g in groups]
        groups.sort(key=lambda g: style.ordered(methods).index(g["method"].iloc[0]))
        for group in groups:
            group = group.dropna(subset=[metric])
            if group.empty:
                continue
            method = str(group["method"].iloc[0])
            x = group["humans"].to_numpy(float)
            ax.fill_between(
                x,
                group[f"{metric}_lo"],
                group[f"{metric}_hi"],
                lw=0,
                color=style.color(method),
                alpha=0.07 if method == "orca" else 0.13,
            )
            ls = dashes.get(group["fallback"].iloc[0], "-") if dashes else "-"
            style.tag(
                ax.plot(
                    x,
                    group[metric],
                    color=style.color(method),
                    marker=style.marker(method),
                    ms=3.5,
                    ls=ls,
                )[0],
                method,
            )
            drawn_in[metric].add(method)
        if metric == "cr":
            for alpha in sorted(stats["alpha"].dropna().unique()):
                ax.axhline(1 - alpha, color=style.TARGET, lw=0.9, ls=":", zorder=1)
                ax.annotate(
                    f"target 1 − α = {1 - alpha:.2f}",
                    (0.98, 1 - alpha),
                    xycoords=("axes fraction", "data"),
                    xytext=(0, -2),
                    textcoords="offset points",
                    va="top",
                    ha="right",
                    fontsize=8,
                    color=style.TARGET,
                )
        if metric == "sr":
            ax.set_ylim(top=1.005)
        ax.set_ylabel(style.METRIC_LABELS[metric])
        ax.set_xticks(xs)
        label = style.METRIC_LABELS[metric].split(" (")[0]
        better = "higher" if style.BETTER[metric] == "max" else "lower"
        ax.set_title(f"{label} ({better} is better)", loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("crowd size (humans)")
    shown = style.ordered(set().union(*drawn_in.values()))
    handles = []
    for method in shown:
        first = lines[lines["method"] == method].iloc[0]
        setting = setting_text(first, ("ni", "cs"))
        label = f"{style.name(method)} ({setting})" if setting else style.name(method)
        handles.append(style.method_handle(method, label))
    handles += fallback_handles(dashes)
    handles.append(style.patch_handle("95 % interval (SR: Wilson; others: bootstrap)"))
    for metric in DENSITY_METRICS:
        for method in shown:
            if method not in drawn_in[metric]:
                why = "no CR (no predictions)" if metric == "cr" else f"no {metric.upper()}"
                handles.append(plt.Line2D([], [], ls="none", label=f"{style.name(method)}: {why}"))
    for method in methods:
        if method not in shown:
            handles.append(style.absent(method, f"not run at several crowd sizes in {es.upper()}"))
    style.legend(fig, handles, loc="outside lower center", ncols=3)
    return fig, notes


def save(fig, path: str | Path) -> Path:
    """Save ``fig`` as a PNG at the style's resolution and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fig.savefig(path, dpi=style.DPI)
    plt.close(fig)
    return path
