"""An episode at a glance: the figure a crowd-navigation paper opens with, from MCAP logs.

One panel per log (side by side: e.g. ICP and OffCP on the same case), in the style of
:mod:`icp_pipeline.analysis.style`:

- the robot's path (in its method's colour) and the humans' paths (grey), both fading in from
  the start: pale early, full late, with a dot every second;
- at 3–4 instants (spread over the planning instants with radii, first and last included): the
  robot's body and, for each human within NEAR m of it, the position, predicted track and
  conformal circle at the last
  prediction step (radius r_T + human radius: where the body lies with probability 1 − α),
  shaded from light (early) to dark (late), with the instant's time beside the robot;
- the start (square) and the goal (star);
- the outcome in the title (reached the goal at NT s, collision, timeout; CR, closest gap).

``python -m icp_pipeline.record.episode_figure LOG [LOG ...] --out OUT.png`` draws it; the
replay's ``--figure`` draws one log.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # noqa: E402 — before pyplot: no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from icp_pipeline.analysis import style  # noqa: E402
from icp_pipeline.record.episode import EpisodeLog, load_episode  # noqa: E402
from icp_pipeline.record.files import OutputError, atomic_output, check_output  # noqa: E402
from icp_pipeline.record.mcap_log import McapLogError  # noqa: E402

INSTANTS = 4
NEAR = 3.0  # m: at an instant, the humans this close to the robot are drawn with their forecast
HUMAN = "#555555"
OUTCOMES = {"reach_goal": "goal reached", "collision": "collision", "timeout": "timeout"}


def describe(episode: EpisodeLog) -> dict[str, str]:
    """Method key, its settings in words ("NI=3, CS=8, PSE") and the case: from the job
    folder's ``cases.parquet`` beside the log's ``logs/`` folder, else from the job folder's
    name in the log's metadata (``<method>_<es>_ni<k>_cs<k>_h<n>_...``)."""
    case = episode.metadata.get("case", "")
    table = episode.path.parent.parent / "cases.parquet"
    if episode.path.parent.name == "logs" and table.is_file() and case.isdigit():
        import pandas as pd

        try:
            rows = pd.read_parquet(table, columns=["case", "method", "es", "ni", "cs"])
        except Exception:  # an unreadable table: fall back on the folder's name
            rows = None
        if rows is not None and (rows["case"] == int(case)).any():
            row = rows[rows["case"] == int(case)].iloc[0]
            settings = [f"{k.upper()}={row[k]}" for k in ("ni", "cs") if pd.notna(row[k])]
            settings += [str(row["es"]).upper()] if pd.notna(row["es"]) else []
            return {"method": str(row["method"]), "settings": ", ".join(settings), "case": case}
    run = episode.metadata.get("run_name", "")
    method = next(
        (m for m in sorted(style.METHOD_NAMES, key=len, reverse=True) if run.startswith(m + "_")),
        run.split("_")[0] if run else "?",
    )
    rest = run[len(method) + 1 :].split("_")
    settings = [f"{p[:2].upper()}={p[2:]}" for p in rest if re.fullmatch(r"(ni|cs)\d+", p)]
    settings += [p.upper() for p in rest if p in ("pse", "sse")]
    return {"method": method, "settings": ", ".join(settings), "case": case or episode.name}


def radii_frames(episode: EpisodeLog) -> list[int]:
    """Positions of the frames with predictions and at least one finite radius."""
    return [
        k
        for k, f in enumerate(episode.frames)
        if f.predictions is not None and f.radii is not None and np.isfinite(f.radii).any()
    ]


def choose_instants(episode: EpisodeLog, count: int = INSTANTS) -> list[float]:
    """``count`` times (s) spread evenly over the episode's planning instants with radii, the
    first and the last included (episodes of one case may last very different times)."""
    times = sorted({round(episode.frames[k].time, 6) for k in radii_frames(episode)})
    if len(times) <= count:
        return times
    picks = np.linspace(0, len(times) - 1, count).round().astype(int)
    return [times[k] for k in dict.fromkeys(picks)]


def scene_limits(episodes: Sequence[EpisodeLog], margin: float = 0.3):
    """(x0, x1, y0, y1) around every robot, human and goal position of the episodes."""
    points = []
    for e in episodes:
        points += [f.robot[None] for f in e.frames] + [f.goal[None] for f in e.frames]
        points += [f.humans for f in e.frames if f.humans.size]
    xy = np.concatenate(points)
    pad = margin + max(e.human_radius for e in episodes)
    (x0, y0), (x1, y1) = xy.min(axis=0) - pad, xy.max(axis=0) + pad
    return x0, x1, y0, y1


def _faded(ax, xy: np.ndarray, colour, lw: float, low: float, high: float, z: float):
    """A path (T, 2) whose opacity rises from ``low`` at its first point to ``high`` at its
    last (of the episode: ``xy`` may be shorter)."""
    if len(xy) < 2:
        return None
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    alpha = np.linspace(low, high, len(segments))
    colours = [to_rgba(colour, a) for a in alpha]
    lines = LineCollection(segments, colors=colours, linewidths=lw, capstyle="round", zorder=z)
    ax.add_collection(lines)
    return lines


def _shade(k: int, count: int) -> str:
    """Grey of instant k of ``count``: light for the first, black for the last."""
    level = 0.62 * (1 - k / (count - 1)) if count > 1 else 0.0
    return matplotlib.colors.to_hex((level, level, level))


def human_paths(episode: EpisodeLog) -> dict[int, np.ndarray]:
    """Each human's positions (T_i, 2) by id, in frame order (an id missing from a frame ends
    its path there)."""
    paths: dict[int, list] = {}
    for f in episode.frames:
        for hid, xy in zip(f.ids, f.humans, strict=True):
            paths.setdefault(int(hid), []).append(xy)
    return {hid: np.array(p) for hid, p in paths.items()}


def draw_episode(ax, episode: EpisodeLog, instants: Sequence[float]) -> dict[str, str]:
    """Draw ``episode`` on ``ax`` (see the module docstring); returns :func:`describe`."""
    info = describe(episode)
    method = info["method"]
    colour = style.color(method)
    dt = episode.dt
    per_second = max(1, round(1.0 / dt))
    for path in human_paths(episode).values():
        _faded(ax, path, HUMAN, 0.8, 0.12, 0.55, 2)
        marks = path[per_second::per_second]
        ax.plot(*marks.T, ".", ms=2.2, color=HUMAN, alpha=0.6, zorder=2)
    robot = np.array([f.robot for f in episode.frames])
    style.tag(_faded(ax, robot, colour, 1.8, 0.3, 1.0, 4), method)
    marks = np.arange(per_second, len(robot), per_second)
    ax.plot(*robot[marks].T, "o", ms=2.6, color=colour, mec="white", mew=0.4, zorder=5)
    by_time = {round(f.time, 6): k for k, f in enumerate(episode.frames)}
    hr, rr = episode.human_radius, episode.robot_radius
    for j, t in enumerate(instants):
        k = by_time.get(round(t, 6))
        if k is None:
            continue
        frame, shade = episode.frames[k], _shade(j, len(instants))
        ax.add_patch(Circle(frame.robot, rr, fc=to_rgba(colour, 0.18), ec=colour, lw=0.9, zorder=6))
        ax.annotate(
            f"{frame.time:g} s",
            frame.robot,
            xytext=(0, 9),
            textcoords="offset points",
            ha="center",
            fontsize=8,
            color=shade,
            fontweight="bold",
            zorder=9,
        )
        near = np.linalg.norm(frame.humans - frame.robot, axis=1) <= NEAR
        ax.plot(*frame.humans[near].T, "o", ms=3.2, color=shade, zorder=7)
        if frame.predictions is None:
            continue
        for start, track in zip(frame.humans[near], frame.predictions[near], strict=True):
            ax.plot(*np.vstack([start, track]).T, color=shade, lw=0.8, zorder=7)
        radius = frame.radii[-1] if frame.radii is not None else np.nan
        if np.isfinite(radius):
            for centre in frame.predictions[near, -1]:
                ax.add_patch(
                    Circle(centre, radius + hr, fill=False, ec=shade, lw=0.7, ls="--", zorder=6)
                )
    start, goal = episode.frames[0].robot, episode.frames[-1].goal
    ax.plot(*start, "s", ms=6, color=colour, mec="black", mew=0.6, zorder=8)
    ax.plot(
        *goal, "*", ms=11, color=style.OKABE_ITO["bluish_green"], mec="black", mew=0.5, zorder=8
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title(episode, info), loc="left", fontsize=style.FONT_SIZE)
    return info


def title(episode: EpisodeLog, info: dict[str, str]) -> str:
    """ "ICP (NI=3, CS=8, PSE): goal reached in 9.75 s", a line of metrics, and when the
    method stopped having radii (if it did before the end)."""
    head = style.name(info["method"])
    if info["settings"]:
        head += f" ({info['settings']})"
    m = episode.metrics or {}
    outcome = OUTCOMES.get(m.get("outcome"), m.get("outcome") or "episode not finished")
    if m.get("outcome") == "reach_goal" and m.get("nt") is not None:
        outcome += f" in {m['nt']:g} s"
    elif m.get("outcome") in ("collision", "timeout"):
        outcome += f" at {episode.frames[-1].time:g} s"
    metrics = []
    if m.get("cr") is not None:
        metrics.append(f"CR {m['cr']:.2f}")
    if m.get("min_dist") is not None:
        gap = m["min_dist"] - episode.robot_radius - episode.human_radius
        metrics.append(f"closest gap {gap:.2f} m")
    if m.get("itr") is not None:
        metrics.append(f"ITR {m['itr']:.2f}")
    lines = [f"{head}: {outcome}"]
    if metrics:
        lines.append(", ".join(metrics))
    with_radii = radii_frames(episode)
    if with_radii and with_radii[-1] < len(episode.frames) - 1:
        last = episode.frames[with_radii[-1]].time
        lines.append(f"no radii after {last:g} s (goal too near to calibrate)")
    return "\n".join(lines)


def episode_figure(episodes: Sequence[EpisodeLog], instants: int = INSTANTS, note: str = ""):
    """The figure of ``episodes`` side by side (one column for one episode, two for more)."""
    style.apply()
    count = len(episodes)
    width = style.ONE_COLUMN if count == 1 else style.TWO_COLUMNS
    x0, x1, y0, y1 = scene_limits(episodes)
    panel = (width - 0.55) / count  # the y axis' labels take the rest
    legend_rows = 10 if count == 1 else 5
    extra = 0.5 + 0.35 + 0.17 * legend_rows + 0.15 + (0.17 if note else 0.0)
    fig, axes = style.figure(
        width, panel * (y1 - y0) / (x1 - x0) + extra, ncols=count, squeeze=False
    )
    methods = []
    for ax, episode in zip(axes[0], episodes, strict=True):
        methods.append(draw_episode(ax, episode, choose_instants(episode, instants))["method"])
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    for ax in axes[0, 1:]:  # the same scene: one y axis is enough
        ax.set_ylabel("")
        ax.tick_params(labelleft=False)
    hr = episodes[0].human_radius
    t_pred = next(
        (f.predictions.shape[1] for f in episodes[0].frames if f.predictions is not None), 0
    )
    ahead = t_pred * episodes[0].dt
    handles = [
        style.method_handle(m, f"robot path, {style.name(m)}", marker="", lw=1.8)
        for m in dict.fromkeys(methods)
    ]
    handles += [
        Line2D([], [], color=HUMAN, lw=0.8, alpha=0.6, label="human paths (pale: early)"),
        Line2D([], [], ls="none", marker="o", ms=2.6, color=style.GREY, label="a dot every 1 s"),
        Line2D(
            [],
            [],
            ls="none",
            marker="s",
            ms=5,
            color=style.GREY,
            mec="black",
            mew=0.6,
            label="start",
        ),
        Line2D(
            [],
            [],
            ls="none",
            marker="*",
            ms=9,
            color=style.OKABE_ITO["bluish_green"],
            mec="black",
            mew=0.5,
            label="goal",
        ),
        Line2D(
            [],
            [],
            ls="none",
            marker="o",
            ms=7,
            mfc="none",
            mec=style.GREY,
            label="robot at an instant (its time beside)",
        ),
        Line2D(
            [],
            [],
            color="black",
            lw=0.8,
            marker="o",
            ms=3,
            label=f"humans within {NEAR:g} m then, predicted {ahead:g} s ahead",
        ),
        Line2D(
            [],
            [],
            color="black",
            lw=0.7,
            ls="--",
            label=f"conformal circle at τ = {t_pred}: r$_{{{t_pred}}}$ + {hr:g} m",
        ),
    ]
    handles.append(Line2D([], [], ls="none", label="instants: light (early) to dark (late)"))
    style.legend(
        fig, handles, loc="outside lower center", ncols=2 if count > 1 else 1, title=note or None
    )
    _fit_height(fig, axes[0, 0], (y1 - y0) / (x1 - x0))
    return fig


def _fit_height(fig, ax, aspect: float, rounds: int = 4) -> None:
    """Set the figure's height so that the panels' boxes have the scene's ``aspect`` (height
    over width): the equal-aspect panels then fill them, with no empty band beside them."""
    for _ in range(rounds):
        fig.canvas.draw()
        width, height = fig.get_size_inches()
        box = ax.get_position(original=True)
        change = box.width * width * aspect - box.height * height
        if abs(change) < 0.01:
            return
        fig.set_size_inches(width, height + change)


def write_episode_figure(
    logs: Sequence[str | Path], out: str | Path, *, instants: int = INSTANTS, note: str = ""
) -> Path:
    """Read and check every log, then write their figure to ``out`` (PNG, atomically)."""
    logs = [Path(p) for p in logs]
    out = check_output(out, option="--out", suffixes=(".png",), inputs=tuple(logs), create=False)
    episodes = [load_episode(p) for p in logs]
    check_output(out, option="--out", suffixes=(".png",), inputs=tuple(logs))
    fig = episode_figure(episodes, instants, note)
    try:
        with atomic_output(out) as tmp:
            fig.savefig(tmp, format="png", dpi=style.DPI)
    finally:
        plt.close(fig)
    return out


def default_figure_path(log: Path) -> Path:
    return log.with_name(f"{log.stem}_figure.png")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m icp_pipeline.record.episode_figure",
        description="Episode logs (.mcap) side by side: paths, predictions and radii at a few "
        "instants, outcome in the title.",
    )
    p.add_argument("logs", metavar="LOG", nargs="+", help="episode logs (.mcap), one panel each")
    p.add_argument("--out", metavar="OUT.png", required=True, help="the PNG file")
    p.add_argument("--instants", type=int, default=INSTANTS, help="instants drawn (default 4)")
    p.add_argument(
        "--note", default="", help="a line above the panels (e.g. how the case was chosen)"
    )
    args = p.parse_args(argv)
    if not 1 <= args.instants <= 8:
        p.error("--instants: from 1 to 8")
    try:
        out = write_episode_figure(args.logs, args.out, instants=args.instants, note=args.note)
    except (McapLogError, OutputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: writing the output failed: {err}", file=sys.stderr)
        return 1
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
