"""Episodes as rerun recordings: ``log_frame`` logs one frame from its MCAP messages and serves
both the live ``RerunRecorder`` and ``replay`` (MCAP log -> rerun).

Entities (N humans, T_pred prediction steps, K plan points):
``world/robot`` and ``world/humans`` (bodies of radius 0.4 m, humans labelled by id),
``world/robot_trail``, ``world/goal``, ``world/predictions`` (N strips of T_pred points),
``world/prediction_radii`` (a circle of radius r_τ around each predicted point),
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

from icp_pipeline.record.mcap_log import McapLogError, frame_messages, jsonable, read_mcap

if TYPE_CHECKING:  # annotations only: keeps the replay CLI free of numba start-up
    from icp_pipeline.eval.runner import EpisodeResult
    from icp_pipeline.methods.base import Decision
    from icp_pipeline.sim.crowd import CrowdState

APPLICATION_ID = "icp_pipeline"
BODY_RADIUS = 0.4  # m, robot and human bodies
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
    rec: rr.RecordingStream, messages: dict[str, dict], *, time: float, trail: np.ndarray
) -> None:
    """Log one frame at ``time`` s from its messages {topic: message dict} as in
    ``record.mcap_log`` (/robot, /humans, /decision required).
    trail (k, 2): robot positions so far."""
    robot, humans = messages["/robot"], messages["/humans"]
    rec.set_time("frame", sequence=robot["frame"])
    rec.set_time("time", duration=time)
    rec.log(
        "world/robot",
        rr.Points2D([robot["position"]], radii=BODY_RADIUS, colors=ROBOT_COLOR, labels="robot"),
    )
    rec.log("world/robot_trail", rr.LineStrips2D([trail], colors=ROBOT_COLOR))
    rec.log("world/goal", rr.Points2D([robot["goal"]], radii=0.15, colors=GOAL_COLOR))
    rec.log(
        "world/humans",
        rr.Points2D(
            np.asarray(humans["positions"], float).reshape(-1, 2),
            radii=BODY_RADIUS,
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
            circles = predictions[:, :, None] + radii[None, :, None, None] * _UNIT_CIRCLE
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
    """Recorder writing one episode to the .rrd ``path`` as it runs (no viewer needed).

    Written as ``<path>.tmp`` and renamed by ``on_end``, so a crashed case leaves nothing under
    the final name. ``dt`` s: frame period for the "time" timeline; ``name``: recording name
    (default the file stem).
    """

    def __init__(self, path: str | os.PathLike, *, dt: float, name: str | None = None) -> None:
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"path: must end in .rrd, got {str(path)!r}")
        if not dt > 0:
            raise ValueError(f"dt: must be > 0, got {dt}")
        self.dt = dt
        self._tmp = self.path.with_suffix(".rrd.tmp")
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        self._rec = open_recording(name or self.path.stem, self._tmp)
        self._trail: list[list[float]] = []

    def on_step(self, t: int, state: CrowdState, decision: Decision) -> None:
        messages = frame_messages(t, state, decision)
        self._trail.append(messages["/robot"]["position"])
        log_frame(self._rec, messages, time=t * self.dt, trail=np.array(self._trail))

    def on_end(self, result: EpisodeResult, metrics: dict) -> None:
        """Log the metrics, close the recording and move it to its final name."""
        log_metrics(self._rec, jsonable(metrics))
        _close(self._rec, self._tmp, self.path)


def replay(
    mcap_path: str | os.PathLike, *, save: str | os.PathLike | None = None, spawn: bool = False
) -> Path | None:
    """Turn an MCAP episode log into a rerun recording: saved to ``save`` (default: the log's
    path with suffix .rrd, written atomically) or, with ``spawn``, shown in a new viewer.

    Returns the .rrd path (None when spawned). Raises McapLogError, naming the file, before
    anything is written when the log is unreadable or holds no episode.
    """
    mcap_path = Path(mcap_path)
    log = read_mcap(mcap_path)
    for topic in ("/robot", "/humans", "/decision"):
        if not log.get(topic):
            raise McapLogError(f"{mcap_path}: no {topic} messages, not an icp_pipeline episode log")
    frames: dict[int, dict[str, dict]] = {}
    for topic, messages in log.items():
        if topic != "/metrics":
            for _, message in messages:
                frames.setdefault(message["frame"], {})[topic] = message
    times = {message["frame"]: log_time * 1e-9 for log_time, message in log["/robot"]}
    out = None if spawn else Path(save) if save is not None else mcap_path.with_suffix(".rrd")
    tmp = None if out is None else out.with_suffix(".rrd.tmp")
    rec = open_recording(mcap_path.stem, tmp)
    trail = []
    for frame in sorted(frames):
        trail.append(frames[frame]["/robot"]["position"])
        log_frame(rec, frames[frame], time=times[frame], trail=np.array(trail))
    for _, metrics in log.get("/metrics", ()):
        log_metrics(rec, metrics)
    if out is None:
        rec.flush()
    else:
        _close(rec, tmp, out)
    return out
