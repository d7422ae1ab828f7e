"""Episode pictures without a display: one frame as a PNG, the whole episode as an mp4.

Drawn with matplotlib's Agg backend in the manner of the paper's Figure 5: the robot (orange
disc of its radius, velocity arrow) with its trail and its goal, the humans (blue discs of their
radius, labelled by id) with short trails, each human's predicted track, the conformal circles
around every predicted point (radius r_τ + human radius: where the human's body lies with
probability 1 − α, which the planned robot body kept out of; paler further ahead) and the plan in
force (red). A side panel holds the legend and the frame's numbers. The forecast shown is the
latest one computed (PSE replans every few frames and follows the plan made from it).

The PNG snapshot is a figure for a paper (``analysis/style.py``): 7 in wide, no font below 8 pt,
the axes fitted to that frame (robot path so far, humans, forecast with its circles, plan, goal)
instead of the whole episode's arena; the predicted tracks are thin lines with a marker per
prediction step, the conformal circle is drawn at the last step τ = T_pred only, and a frame whose
forecast carries no radii says so and why (from what the log records). The video keeps the whole
arena (fixed axes from frame to frame).

The mp4 (H.264, yuv420p) is encoded by the ffmpeg binary that imageio-ffmpeg ships.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # noqa: E402 — before pyplot: no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, FancyArrow  # noqa: E402

from icp_pipeline.analysis import style  # noqa: E402
from icp_pipeline.record.episode import EpisodeLog, Frame  # noqa: E402
from icp_pipeline.record.files import atomic_output  # noqa: E402

WIDTH, HEIGHT, VIDEO_DPI = 1280, 800, 100  # px; multiples of 16 (H.264 macro blocks)
PNG_DPI = style.DPI
SNAPSHOT_SIZE = (style.TWO_COLUMNS, 4.4)  # in: the PNG snapshot, a two-column figure
FRAME_MARGIN = 0.4  # m around what a snapshot shows
HUMAN_TRAIL = 8  # frames of trail behind each human
ROBOT, ROBOT_EDGE = "#f28e2b", "#b35806"
HUMAN, HUMAN_EDGE = "#a6c8ec", "#1f5fa8"
PREDICTION, PLAN, GOAL = "#2b6cc4", "#d62728", "#2ca02c"
RADIUS_CMAP = plt.get_cmap("Blues")


def radius_color(tau: int, t_pred: int):
    """Colour of the circles at prediction step τ (1..t_pred): darker for nearer steps."""
    return RADIUS_CMAP(0.85 - 0.45 * (tau - 1) / max(t_pred - 1, 1))


def scene_bounds(episode: EpisodeLog, margin: float = 0.6) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1): a square around every robot, human and goal position of the episode."""
    points = [f.robot[None] for f in episode.frames] + [f.goal[None] for f in episode.frames]
    points += [f.humans for f in episode.frames if f.humans.size]
    xy = np.concatenate(points)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 + margin + episode.human_radius
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def frame_bounds(
    episode: EpisodeLog, k: int, margin: float = FRAME_MARGIN
) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) around what frame position ``k`` shows: the robot's path so far (bodies),
    the humans' bodies, the goal, the forecast in force (its predicted points with their conformal
    circle r + human radius) and the plan, plus ``margin`` m."""
    frame, hr = episode.frames[k], episode.human_radius
    robot_path = np.array([f.robot for f in episode.frames[: k + 1]])
    parts = [(robot_path, episode.robot_radius), (frame.goal[None], 0.3)]
    if frame.humans.size:
        parts.append((frame.humans, hr))
    forecast = episode.forecast_at(k)
    if forecast is not None:
        made = forecast[1]
        radii = made.radii[np.isfinite(made.radii)] if made.radii is not None else np.zeros(0)
        parts.append((made.predictions.reshape(-1, 2), hr + (radii.max() if radii.size else 0.0)))
    if frame.plan is not None:
        parts.append((frame.plan, 0.0))
    lo = np.min([(xy - pad).min(axis=0) for xy, pad in parts], axis=0) - margin
    hi = np.max([(xy + pad).max(axis=0) for xy, pad in parts], axis=0) + margin
    return lo[0], hi[0], lo[1], hi[1]


def no_radii_reason(episode: EpisodeLog, k: int) -> str | None:
    """Why frame position ``k`` shows no conformal radii, from what the log records (None when
    its forecast in force has radii)."""
    forecast = episode.forecast_at(k)
    if forecast is None:
        if all(f.predictions is None for f in episode.frames):
            return "the method makes no predictions"
        return "no forecast made yet"
    j, made = forecast
    if made.radii is not None and np.isfinite(made.radii).any():
        return None
    when = f"forecast of frame {made.index} ({made.time:g} s)"
    if made.radii is not None:
        return f"{when}: every radius infinite"
    if all(f.radii is None for f in episode.frames):
        return "the method computes none"
    timings = made.decision.get("timings", {})
    if "simulate" in timings and "quantile" not in timings:
        return f"{when}: calibration rollouts filled no window (goal too near)"
    return f"{when} has none"


class EpisodeFigure:
    """A reusable figure drawing frame ``k`` of ``episode`` (``draw(k)``): the video's frame, or
    with ``snapshot`` the PNG figure (7 in wide, axes fitted to the frame)."""

    def __init__(self, episode: EpisodeLog, snapshot: bool = False) -> None:
        self.episode = episode
        self.snapshot = snapshot
        if snapshot:
            self.fig = plt.figure(figsize=SNAPSHOT_SIZE, dpi=VIDEO_DPI)
            self.ax = self.fig.add_axes((0.075, 0.1, 0.5, 0.82))
            self.side = self.fig.add_axes((0.6, 0.02, 0.39, 0.96))
            f = style.FONT_SIZE
            self.font = {"title": f + 1, "text": f, "small": f, "label": f, "goal": 12, "body": 6}
        else:
            self.fig = plt.figure(figsize=(WIDTH / VIDEO_DPI, HEIGHT / VIDEO_DPI), dpi=VIDEO_DPI)
            # Fixed axes positions: every frame has the same size and layout.
            self.ax = self.fig.add_axes((0.055, 0.075, 0.58, 0.85))
            self.side = self.fig.add_axes((0.66, 0.04, 0.33, 0.92))
            self.font = {"title": 11, "text": 9, "small": 7, "label": 8, "goal": 18, "body": 11}
        self.bounds = scene_bounds(episode)
        self.t_pred = next(
            (f.predictions.shape[1] for f in episode.frames if f.predictions is not None), 0
        )
        self.title = episode.metadata.get("run_name", "")

    def close(self) -> None:
        plt.close(self.fig)

    def draw(self, k: int) -> None:
        episode, ax = self.episode, self.ax
        frame = episode.frames[k]
        ax.cla()
        x0, x1, y0, y1 = frame_bounds(episode, k) if self.snapshot else self.bounds
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=self.font["label"])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.25, lw=0.6)
        ax.set_axisbelow(True)
        self._draw_trails(k)
        ax.plot(
            *frame.goal,
            marker="*",
            ms=self.font["goal"],
            color=GOAL,
            mec="white",
            mew=0.8,
            zorder=6.5,
        )
        ax.annotate(
            "goal",
            frame.goal,
            xytext=(0, 11),
            textcoords="offset points",
            ha="center",
            fontsize=self.font["text"],
            color=GOAL,
            zorder=3,
        )
        forecast = episode.forecast_at(k)
        if forecast is not None:
            self._draw_forecast(forecast[1])
        if frame.plan is not None:
            ax.plot(*frame.plan.T, color=PLAN, lw=1.6, zorder=6)
            ax.plot(*frame.plan.T, ".", color=PLAN, ms=3.5, zorder=6)
        for (hx, hy), hid in zip(frame.humans, frame.ids, strict=True):
            ax.add_patch(
                Circle((hx, hy), episode.human_radius, fc=HUMAN, ec=HUMAN_EDGE, lw=1.2, zorder=7)
            )
            ax.text(
                hx,
                hy,
                str(hid),
                ha="center",
                va="center",
                fontsize=self.font["label"],
                zorder=8,
                color="#0b2e59",
                fontweight="bold",
                path_effects=[patheffects.withStroke(linewidth=2.5, foreground=HUMAN)],
            )
        ax.add_patch(
            Circle(frame.robot, episode.robot_radius, fc=ROBOT, ec=ROBOT_EDGE, lw=1.5, zorder=9)
        )
        v = np.nan_to_num(frame.robot_velocity)
        if np.hypot(*v) > 1e-3:
            ax.add_patch(
                FancyArrow(
                    *frame.robot,
                    *(v * 0.8),
                    width=0.04,
                    head_width=0.18,
                    head_length=0.15,
                    length_includes_head=True,
                    color=ROBOT_EDGE,
                    zorder=10,
                )
            )
        title = f"{episode.name}   frame {frame.index} of {len(episode.frames) - 1}"
        title += f"   t = {frame.time:.2f} s"
        if no_radii_reason(episode, k) is not None:
            title += "   (no radii)"
        ax.set_title(title, fontsize=self.font["title"], loc="left")
        self._draw_side(k, forecast)

    def _draw_trails(self, k: int) -> None:
        episode, ax = self.episode, self.ax
        robot = np.array([f.robot for f in episode.frames[: k + 1]])
        ax.plot(*robot.T, color=ROBOT, lw=2.0, alpha=0.8, zorder=4, solid_capstyle="round")
        start = max(0, k - HUMAN_TRAIL)
        window = episode.frames[start : k + 1]
        if len(window) < 2 or any(f.ids.shape != window[-1].ids.shape for f in window):
            return
        positions = np.stack([f.humans for f in window])  # (W, N, 2)
        same = np.stack([f.ids == window[-1].ids for f in window])  # (W, N): same person
        for i in range(positions.shape[1]):
            kept = np.flatnonzero(same[:, i])
            first = kept[0] if kept.size and np.all(np.diff(kept) == 1) else len(window) - 1
            ax.plot(*positions[first:, i].T, color=HUMAN_EDGE, lw=1.0, alpha=0.35, zorder=4)

    def _draw_forecast(self, frame: Frame) -> None:
        ax, hr = self.ax, self.episode.human_radius
        predicted = frame.predictions  # (N, T_pred, 2)
        t_pred = predicted.shape[1]
        if self.snapshot:
            self._draw_forecast_thin(frame)
            return
        if frame.radii is not None:
            for tau in range(t_pred, 0, -1):  # nearer steps drawn on top
                radius = frame.radii[tau - 1]
                if not np.isfinite(radius):
                    continue
                color = radius_color(tau, t_pred)
                for centre in predicted[:, tau - 1]:
                    ax.add_patch(
                        Circle(
                            centre,
                            radius + hr,
                            fill=False,
                            ec=color,
                            lw=1.0,
                            alpha=0.9,
                            ls="--" if tau > 1 else "-",
                            zorder=5,
                        )
                    )
        tracks = np.concatenate([frame.humans[:, None], predicted], axis=1)  # from where they were
        for track in tracks:  # above the bodies: a short track would hide under them
            ax.plot(*track.T, color=PREDICTION, lw=1.2, alpha=0.9, zorder=7.5)
        ax.plot(*predicted.reshape(-1, 2).T, "o", color=PREDICTION, ms=2.5, zorder=7.5)

    def _draw_forecast_thin(self, frame: Frame) -> None:
        """The snapshot's forecast: thin tracks with a marker per step, one unfilled thin circle
        r_T + human radius at the last step τ = T_pred."""
        ax, hr = self.ax, self.episode.human_radius
        predicted = frame.predictions
        t_pred = predicted.shape[1]
        radius = frame.radii[-1] if frame.radii is not None else np.nan
        if np.isfinite(radius):
            for centre in predicted[:, -1]:
                circle = Circle(centre, radius + hr, fill=False, ec=PREDICTION, lw=0.7, zorder=5)
                ax.add_patch(circle).set_gid(f"conformal tau={t_pred}")
        tracks = np.concatenate([frame.humans[:, None], predicted], axis=1)
        for track in tracks:
            ax.plot(*track.T, color=PREDICTION, lw=0.7, zorder=7.5)
        ax.plot(*predicted.reshape(-1, 2).T, "o", color=PREDICTION, ms=1.8, mew=0, zorder=7.5)
        ax.plot(*predicted[:, -1].T, "o", mfc="white", mec=PREDICTION, ms=3, mew=0.7, zorder=7.6)

    def _draw_side(self, k: int, forecast) -> None:
        side, episode = self.side, self.episode
        side.cla()
        side.set_axis_off()
        handles = [
            Line2D(
                [],
                [],
                marker="o",
                ls="",
                ms=11,
                mfc=ROBOT,
                mec=ROBOT_EDGE,
                label=f"robot (radius {episode.robot_radius:g} m), velocity",
            ),
            Line2D([], [], color=ROBOT, lw=2, label="robot trail"),
            Line2D([], [], marker="*", ls="", ms=13, color=GOAL, label="robot goal"),
            Line2D(
                [],
                [],
                marker="o",
                ls="",
                ms=11,
                mfc=HUMAN,
                mec=HUMAN_EDGE,
                label=f"human with id (radius {episode.human_radius:g} m)",
            ),
            Line2D(
                [], [], color=HUMAN_EDGE, alpha=0.4, label=f"human trail ({HUMAN_TRAIL} frames)"
            ),
            Line2D([], [], color=PREDICTION, marker="o", ms=3, label="predicted track"),
        ]
        dt, t_pred = self.episode.dt, self.t_pred
        reason = no_radii_reason(episode, k)
        if self.snapshot:
            body = self.font["body"]
            for handle in handles:
                if handle.get_marker() == "o" and handle.get_markersize() == 11:
                    handle.set_markersize(body)
            handles[-1] = Line2D(
                [],
                [],
                color=PREDICTION,
                lw=0.7,
                marker="o",
                ms=1.8,
                label=f"predicted track, a dot every {dt:g} s\n"
                f"(τ = 1..{t_pred}), ○ at τ = {t_pred}: +{t_pred * dt:g} s",
            )
            handles.append(
                Line2D(
                    [],
                    [],
                    color=PREDICTION,
                    lw=0.7,
                    marker="o",
                    ms=9,
                    mfc="none",
                    ls="",
                    label=f"conformal circle at +{t_pred * dt:g} s:\nr_{t_pred} + human radius",
                )
            )
            if reason is not None:
                handles.append(
                    Line2D([], [], ls="", label="no radii at this frame:\n" + _wrap(reason, 34))
                )
        elif self.t_pred:
            for tau in (1, self.t_pred):
                handles.append(
                    Line2D(
                        [],
                        [],
                        color=radius_color(tau, self.t_pred),
                        ls="-" if tau == 1 else "--",
                        label=f"conformal circle τ = {tau}: r_τ + human radius",
                    )
                )
        handles.append(Line2D([], [], color=PLAN, marker=".", label="plan in force"))
        side.legend(
            handles=handles,
            loc="upper left",
            fontsize=self.font["text"],
            frameon=False,
            borderaxespad=0.0,
        )
        side.text(
            0.0,
            0.3 if self.snapshot else 0.66,
            "\n".join(
                _wrap(line, 40) if self.snapshot else line for line in self._info_lines(k, forecast)
            ),
            va="top",
            ha="left",
            fontsize=self.font["text"],
            family="monospace",
            transform=side.transAxes,
        )
        if self.title:
            side.text(
                0.0,
                0.0,
                self.title,
                fontsize=self.font["small"],
                color="grey",
                va="bottom",
                transform=side.transAxes,
                wrap=True,
            )

    def _info_lines(self, k: int, forecast) -> list[str]:
        episode = self.episode
        frame = episode.frames[k]
        decision = frame.decision
        distance = (
            np.min(np.linalg.norm(frame.humans - frame.robot, axis=1))
            if frame.humans.size
            else np.inf
        )
        clearance = distance - episode.robot_radius - episode.human_radius
        if decision["planned"]:
            status = decision["mpc_status"] or "no status"
            solve = f"planned: MPC {status}, {decision['iterations']} SCP iteration(s)"
        else:
            solve = "no planning at this frame: follows the plan"
        lines = [
            solve,
            f"nearest human {distance:.2f} m (gap {clearance:.2f} m)",
        ]
        if forecast is None:
            lines.append("no forecast yet")
        else:
            j, made = forecast
            lines.append(f"forecast made at frame {made.index}")
            if made.radii is not None:
                lines.append(
                    "r_τ (m): "
                    + " ".join("inf" if not np.isfinite(r) else f"{r:.2f}" for r in made.radii)
                )
            if made.calibration_n is not None:
                lines.append("calibration n: " + " ".join(str(int(n)) for n in made.calibration_n))
        counters = {}
        for f in episode.frames[: k + 1]:
            for name, value in f.decision["counters"].items():
                counters[name] = counters.get(name, 0) + int(value)
        if counters:
            lines.append(
                "so far: "
                + ", ".join(
                    f"{name.replace('_', ' ')} {value}" for name, value in counters.items() if value
                )
                or "so far: no fallback"
            )
        if k == len(episode.frames) - 1 and episode.metrics is not None:
            m = episode.metrics
            lines.append("")
            lines.append(f"episode: {m.get('outcome', '?')}")
            for key, label in (
                ("nt", "NT (s)"),
                ("pl", "PL (m)"),
                ("cr", "CR"),
                ("itr", "ITR"),
                ("min_dist", "min distance (m)"),
            ):
                value = m.get(key)
                if value is not None:
                    lines.append(f"  {label} = {value:.3g}")
        return lines

    def rgb(self) -> np.ndarray:
        """The figure as an (HEIGHT, WIDTH, 3) uint8 image."""
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()


def write_png(episode: EpisodeLog, k: int, out: Path) -> Path:
    """Frame position ``k`` of ``episode`` as a PNG at ``out`` (written atomically)."""
    figure = EpisodeFigure(episode, snapshot=True)
    try:
        figure.draw(k)
        with atomic_output(out) as tmp:
            figure.fig.savefig(tmp, format="png", dpi=PNG_DPI)
    finally:
        figure.close()
    return out


def write_video(
    episode: EpisodeLog,
    out: Path,
    *,
    fps: float,
    progress: Callable[[int], object] | None = None,
) -> Path:
    """Every frame of ``episode`` as an H.264 mp4 at ``out`` (written atomically), ``fps``
    frames per second; ``progress(1)`` is called after each frame."""
    import imageio_ffmpeg

    figure = EpisodeFigure(episode)
    try:
        with atomic_output(out) as tmp:
            writer = imageio_ffmpeg.write_frames(
                str(tmp),
                (WIDTH, HEIGHT),
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=16,
                ffmpeg_log_level="error",
                output_params=["-f", "mp4", "-movflags", "+faststart"],
            )
            writer.send(None)  # start ffmpeg
            try:
                for k in range(len(episode.frames)):
                    figure.draw(k)
                    writer.send(figure.rgb())
                    if progress is not None:
                        progress(1)
            finally:
                writer.close()
    finally:
        figure.close()
    return out


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def default_png_path(log: Path, k: int) -> Path:
    return log.with_name(f"{log.stem}_frame{k:04d}.png")
