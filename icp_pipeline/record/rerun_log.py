"""Episodes as rerun recordings: ``log_frame`` logs one frame from its MCAP messages and serves
both the live ``RerunRecorder`` and ``replay`` (MCAP log -> rerun).

Entities (N humans, T_pred prediction steps, K plan points):
``world/robot`` and ``world/humans`` (bodies of the recorder's radii, humans labelled by id),
``world/robot_trail``, ``world/goal``, ``world/predictions`` (N strips of T_pred points),
``world/prediction_radii`` (a circle of radius r_τ + human radius around each predicted point:
where the human's body lies with probability 1 − α, which the planned robot body kept out of),
``world/plan`` (K points); scalars ``radii/tau_<τ>`` (m) and ``timings/<stage>`` (s);
``metrics`` (static text). Timelines: "frame" (sequence) and "time" (duration, s).
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from icp_pipeline.record.episode import load_episode
from icp_pipeline.record.files import atomic_output, check_output, recording_path, temporary_path
from icp_pipeline.record.mcap_log import BODY_RADIUS, frame_messages, jsonable

if TYPE_CHECKING:  # annotations only: keeps the replay CLI free of numba start-up
    from icp_pipeline.eval.runner import EpisodeResult
    from icp_pipeline.methods.base import Decision
    from icp_pipeline.sim.crowd import CrowdState

APPLICATION_ID = "icp_pipeline"
ROBOT_COLOR, HUMAN_COLOR, GOAL_COLOR = (230, 120, 20), (40, 110, 220), (30, 170, 60)
PREDICTION_COLOR, RADIUS_COLOR, PLAN_COLOR = (120, 160, 240), (120, 160, 240, 110), (220, 40, 40)
_ANGLES = np.linspace(0.0, 2.0 * np.pi, 33)
_UNIT_CIRCLE = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=-1)  # (33, 2)


def blueprint() -> rrb.Blueprint:
    """The crowd in a 2-D view beside time series of the radii and stage timings."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="world", name="crowd"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="radii", name="conformal radii (m)"),
                rrb.TimeSeriesView(origin="timings", name="stage timings (s)"),
                rrb.TextDocumentView(origin="metrics", name="metrics"),
            ),
            column_shares=[2, 1],
        ),
        collapse_panels=True,
    )


def open_recording(name: str, save: Path | None) -> rr.RecordingStream:
    """A new recording named ``name`` streaming to the .rrd ``save``, or to a spawned viewer."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    if save is None:
        rec.spawn(default_blueprint=blueprint())
    else:
        rec.save(save, default_blueprint=blueprint())
    rec.send_recording_name(name)
    return rec


def log_frame(
    rec: rr.RecordingStream,
    messages: dict[str, dict],
    *,
    time: float,
    trail: np.ndarray,
    robot_radius: float = BODY_RADIUS,
    human_radius: float = BODY_RADIUS,
) -> None:
    """Log one frame at ``time`` s from its messages {topic: message dict} as in
    ``record.mcap_log`` (/robot, /humans, /decision required).
    trail (k, 2): robot positions so far; robot_radius, human_radius (m): the bodies."""
    robot, humans = messages["/robot"], messages["/humans"]
    rec.set_time("frame", sequence=robot["frame"])
    rec.set_time("time", duration=time)
    rec.log(
        "world/robot",
        rr.Points2D([robot["position"]], radii=robot_radius, colors=ROBOT_COLOR, labels="robot"),
    )
    rec.log("world/robot_trail", rr.LineStrips2D([trail], colors=ROBOT_COLOR))
    rec.log("world/goal", rr.Points2D([robot["goal"]], radii=0.15, colors=GOAL_COLOR))
    rec.log(
        "world/humans",
        rr.Points2D(
            np.asarray(humans["positions"], float).reshape(-1, 2),
            radii=human_radius,
            colors=HUMAN_COLOR,
            show_labels=True,
            labels=[str(i) for i in humans["ids"]],
        ),
    )
    if "/predictions" in messages:
        predictions = np.asarray(messages["/predictions"]["positions"], float)  # (N, T_pred, 2)
        rec.log("world/predictions", rr.LineStrips2D(predictions, colors=PREDICTION_COLOR))
        if "/radii" in messages:
            radii = np.asarray(messages["/radii"]["radii"], float)  # (T_pred,), inf as nan
            ring = radii + human_radius
            circles = predictions[:, :, None] + ring[None, :, None, None] * _UNIT_CIRCLE
            finite = np.broadcast_to(np.isfinite(radii), predictions.shape[:2])
            rec.log("world/prediction_radii", rr.LineStrips2D(circles[finite], colors=RADIUS_COLOR))
        else:
            rec.log("world/prediction_radii", rr.Clear(recursive=False))
    if "/plan" in messages:
        rec.log("world/plan", rr.LineStrips2D([messages["/plan"]["positions"]], colors=PLAN_COLOR))
    if "/radii" in messages:
        for tau, radius in enumerate(messages["/radii"]["radii"], start=1):
            if radius is not None:
                rec.log(f"radii/tau_{tau}", rr.Scalars(radius))
    for stage, seconds in messages["/decision"]["timings"].items():
        rec.log(f"timings/{stage}", rr.Scalars(seconds))


def log_metrics(rec: rr.RecordingStream, metrics: dict) -> None:
    """Log the episode's flat metrics dict (JSON-ready) as a static text document."""
    rec.log("metrics", rr.TextDocument(json.dumps(metrics, indent=1)), static=True)


def _close(rec: rr.RecordingStream, tmp: Path, path: Path) -> None:
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)


class RerunRecorder:
    """Recorder writing case ``case`` to ``directory / f"case_{case:05d}.rrd"`` (``.path``) as
    it runs (no viewer needed).

    Written under a unique temporary name and moved to ``path`` by ``on_end``, so a crashed case
    leaves nothing under the final name. ``dt`` s: frame period for the "time" timeline; the
    recording is named ``<metadata["run_name"]>/case_NNNNN`` (the file stem without a run name);
    robot_radius, human_radius (m): the bodies drawn.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        case: int,
        *,
        dt: float,
        metadata: dict[str, str],
        robot_radius: float = BODY_RADIUS,
        human_radius: float = BODY_RADIUS,
    ) -> None:
        if not robot_radius > 0 or not human_radius > 0:
            raise ValueError(
                f"robot_radius, human_radius: must be > 0, got {robot_radius}, {human_radius}"
            )
        self.path = recording_path(directory, case, ".rrd", dt)
        self.dt = dt
        self.robot_radius, self.human_radius = float(robot_radius), float(human_radius)
        run_name = metadata.get("run_name")
        name = f"{run_name}/{self.path.stem}" if run_name else self.path.stem
        self._tmp = temporary_path(self.path)
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        self._rec = open_recording(name, self._tmp)
        self._trail: list[list[float]] = []

    def on_step(self, t: int, state: CrowdState, decision: Decision) -> None:
        messages = frame_messages(t, state, decision)
        self._trail.append(messages["/robot"]["position"])
        log_frame(
            self._rec,
            messages,
            time=t * self.dt,
            trail=np.array(self._trail),
            robot_radius=self.robot_radius,
            human_radius=self.human_radius,
        )

    def on_end(self, result: EpisodeResult, metrics: dict) -> None:
        """Log the metrics, close the recording and move it to its final name."""
        log_metrics(self._rec, jsonable(metrics))
        _close(self._rec, self._tmp, self.path)

    def discard(self) -> None:
        """Drop an unfinished recording (its temporary file), even when disconnecting fails."""
        try:
            self._rec.disconnect()
        finally:
            self._tmp.unlink(missing_ok=True)


def replay(
    mcap_path: str | os.PathLike, *, save: str | os.PathLike | None = None, spawn: bool = False
) -> Path | None:
    """Turn an MCAP episode log into a rerun recording: saved to ``save`` (default: the log's
    path with suffix .rrd, written atomically) or, with ``spawn``, shown in a new viewer.

    Returns the .rrd path (None when spawned). The whole log is checked first: McapLogError,
    naming the file, when it is unreadable or incomplete; OutputError, naming ``--save``, when
    ``save`` is the log itself, a folder or not an .rrd. Nothing is written in either case.
    """
    mcap_path = Path(mcap_path)
    episode = load_episode(mcap_path)
    if spawn:
        _log_episode(open_recording(mcap_path.stem, None), episode)
        return None
    out = check_output(
        save if save is not None else mcap_path.with_suffix(".rrd"),
        option="--save",
        suffixes=(".rrd",),
        inputs=(mcap_path,),
    )
    with atomic_output(out) as tmp:
        rec = open_recording(mcap_path.stem, tmp)
        try:
            _log_episode(rec, episode)
        finally:
            rec.flush()
            rec.disconnect()
    return out


def _log_episode(rec: rr.RecordingStream, episode) -> None:
    trail = []
    for frame in episode.frames:
        trail.append(frame.robot)
        log_frame(
            rec,
            frame.messages,
            time=frame.time,
            trail=np.array(trail),
            robot_radius=episode.robot_radius,
            human_radius=episode.human_radius,
        )
    if episode.metrics is not None:
        log_metrics(rec, episode.metrics)
    rec.flush()
