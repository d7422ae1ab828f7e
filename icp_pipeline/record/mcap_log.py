"""MCAP episode logs: one zstd-compressed .mcap per case with JSON-schema topics, and its reader.

One message per topic per frame t at which the method acted, log_time = t·dt in ns (N humans,
T_pred prediction steps, K plan points):

- ``/robot``: frame, position (2,), velocity (2,), goal (2,)
- ``/humans``: frame, positions (N, 2), velocities (N, 2), ids (N,)
- ``/predictions``: frame, positions (N, T_pred, 2) — frames with a forecast
- ``/plan``: frame, positions (K, 2) of the plan in force — frames with a plan
- ``/radii``: frame, radii (T_pred,), calibration_n (T_pred,) or null — frames with radii
- ``/decision``: frame, velocity (2,), planned, mpc_status, iterations, fallback ("" | "cache"
  | "evade" | "relax"), clearance (T_pred,) or null, counters {name: int | bool}, timings
  {stage: s}
- ``/metrics``: the flat metrics dict, once, at the last frame T_e

- ``/scene``: a ``foxglove.SceneUpdate`` (protobuf, schema from foxglove-sdk) per frame
  0..T_e, the whole scene for Foxglove's 3D panel (see ``record.scene``)

Non-finite floats are written as null: JSON has neither NaN nor infinity. The "episode" metadata
record holds the recorder's metadata with case, dt, robot_radius and human_radius.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from icp_pipeline.record.files import recording_path, temporary_path
from icp_pipeline.record.scene import SCENE_TOPIC, SceneBuilder, scene_schema

if TYPE_CHECKING:  # annotations only: keeps the replay CLI free of numba start-up
    from icp_pipeline.eval.runner import EpisodeResult
    from icp_pipeline.methods.base import Decision
    from icp_pipeline.sim.crowd import CrowdState


MAGIC = b"\x89MCAP0\r\n"  # opens and closes every complete MCAP file
BODY_RADIUS = 0.4  # m, default robot and human radius of the recorders
COUNTERS = (
    "mpc_solves",
    "infeasible_solves",
    "cache_use",
    "cache_exhausted",
    "undersized",
    "skipped_goal_events",
)
# Wall-clock fields, different on every run: left out of the content hash.
VOLATILE = {"/decision": ("timings",), "/metrics": ("wall_time", "plan_time_mean")}

_NUMBER = {"type": ["number", "null"]}
_INTEGER = {"type": "integer"}
_VEC2 = {"type": "array", "items": _NUMBER, "minItems": 2, "maxItems": 2}


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def _object(title: str, **properties: dict) -> dict:
    return {
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


_FRAME = {"type": "integer", "minimum": 0}
SCHEMAS: dict[str, dict] = {
    "/robot": _object(
        "icp_pipeline.Robot", frame=_FRAME, position=_VEC2, velocity=_VEC2, goal=_VEC2
    ),
    "/humans": _object(
        "icp_pipeline.Humans",
        frame=_FRAME,
        positions=_array(_VEC2),
        velocities=_array(_VEC2),
        ids=_array(_INTEGER),
    ),
    "/predictions": _object(
        "icp_pipeline.Predictions", frame=_FRAME, positions=_array(_array(_VEC2))
    ),
    "/plan": _object("icp_pipeline.Plan", frame=_FRAME, positions=_array(_VEC2)),
    "/radii": _object(
        "icp_pipeline.Radii",
        frame=_FRAME,
        radii=_array(_NUMBER),
        calibration_n={"type": ["array", "null"], "items": _INTEGER},
    ),
    "/decision": _object(
        "icp_pipeline.Decision",
        frame=_FRAME,
        velocity=_VEC2,
        planned={"type": "boolean"},
        mpc_status={"type": "string"},
        iterations=_INTEGER,
        fallback={"type": "string"},
        clearance={"type": ["array", "null"], "items": _NUMBER},
        counters={"type": "object", "additionalProperties": {"type": ["integer", "boolean"]}},
        timings={"type": "object", "additionalProperties": _NUMBER},
    ),
    "/metrics": {
        "title": "icp_pipeline.Metrics",
        "type": "object",
        "additionalProperties": {"type": ["number", "string", "boolean", "null"]},
    },
}


class McapLogError(ValueError):
    """An MCAP log that cannot be read (missing, truncated, corrupt); the message names the file."""


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as lists and Python scalars, dict keys as str and
    non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def frame_messages(t: int, state: CrowdState, decision: Decision) -> dict[str, dict]:
    """The JSON-ready messages of frame ``t`` by topic (see the module docstring); ``state`` is a
    batch of one. Topics without data at this frame are absent."""
    messages: dict[str, dict] = {
        "/robot": {
            "frame": t,
            "position": state.robot_pos[0],
            "velocity": state.robot_vel[0],
            "goal": state.robot_goal[0],
        },
        "/humans": {
            "frame": t,
            "positions": state.human_pos[0],
            "velocities": state.human_vel[0],
            "ids": state.human_id[0],
        },
        "/decision": {
            "frame": t,
            "velocity": decision.velocity,
            "planned": decision.planned,
            "mpc_status": decision.mpc_status,
            "iterations": decision.iterations,
            "fallback": decision.fallback,
            "clearance": decision.clearance,
            "counters": {name: getattr(decision, name) for name in COUNTERS},
            "timings": decision.timings,
        },
    }
    if decision.predictions is not None:
        messages["/predictions"] = {"frame": t, "positions": decision.predictions}
    if decision.plan is not None:
        messages["/plan"] = {"frame": t, "positions": decision.plan}
    if decision.radii is not None:
        messages["/radii"] = {
            "frame": t,
            "radii": decision.radii,
            "calibration_n": decision.calibration_n,
        }
    return jsonable(messages)


class McapRecorder:
    """Recorder writing case ``case`` to ``directory / f"case_{case:05d}.mcap"`` (``.path``):
    zstd chunks, JSON messages and the protobuf /scene channel.

    The file is written under a unique temporary name beside it and moved to ``path`` by
    ``on_end``, so a case that crashes leaves nothing under the final name (``discard`` removes
    the temporary file). ``metadata`` (seed, run name, ...) goes into the file's "episode"
    metadata record with ``case``, ``dt``, ``robot_radius`` and ``human_radius``: strings as
    they are, other values as JSON. ``dt`` s is the frame period behind log_time = t·dt;
    robot_radius, human_radius (m) the bodies drawn in the scene.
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
        self.path = recording_path(directory, case, ".mcap", dt)
        self.dt = dt
        self._scene = SceneBuilder(robot_radius=robot_radius, human_radius=human_radius)
        self._tmp = temporary_path(self.path)
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        self._file = self._tmp.open("wb")
        try:
            self._start(case, metadata, robot_radius, human_radius)
        except BaseException:
            self.discard()  # e.g. a full disk: no temporary left behind
            raise

    def _start(self, case: int, metadata: dict, robot_radius: float, human_radius: float) -> None:
        """The file's header: its schemas, channels and the "episode" metadata record."""
        dt = self.dt
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="icp_pipeline")
        self._channels = {}
        for topic, schema in SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name=schema["title"],
                encoding=SchemaEncoding.JSONSchema,
                data=json.dumps(schema).encode(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
            )
        name, encoding, data = scene_schema()
        self._channels[SCENE_TOPIC] = self._writer.register_channel(
            topic=SCENE_TOPIC,
            message_encoding=MessageEncoding.Protobuf,
            schema_id=self._writer.register_schema(name=name, encoding=encoding, data=data),
        )
        info = {
            **metadata,
            "case": int(case),
            "dt": dt,
            "robot_radius": float(robot_radius),
            "human_radius": float(human_radius),
        }
        self._writer.add_metadata(
            "episode",
            {
                str(k): v if isinstance(v, str) else json.dumps(jsonable(v), allow_nan=False)
                for k, v in info.items()
            },
        )

    def on_step(self, t: int, state: CrowdState, decision: Decision) -> None:
        messages = frame_messages(t, state, decision)
        for topic, message in messages.items():
            self._write(topic, t, message)
        scene = self._scene.frame(messages, self._log_time(t))
        self._write_bytes(SCENE_TOPIC, t, scene.encode())

    def on_end(self, result: EpisodeResult, metrics: dict) -> None:
        """Write /metrics and the last /scene at the last frame T_e, finish the file and move it
        to its final name."""
        end = result.robot.shape[0] - 1
        metrics = jsonable(metrics)
        self._write("/metrics", end, metrics)
        final = jsonable(
            {
                "robot": {"frame": end, "position": result.robot[-1], "goal": result.robot_goal},
                "humans": {"positions": result.humans[-1], "ids": result.human_id[-1]},
            }
        )
        scene = self._scene.end(
            final["robot"], final["humans"], metrics, result.outcome, self._log_time(end)
        )
        self._write_bytes(SCENE_TOPIC, end, scene.encode())
        self._writer.finish()
        self._file.close()
        os.replace(self._tmp, self.path)

    def discard(self) -> None:
        """Drop an unfinished recording (its temporary file); nothing is left behind, even when
        closing it fails (a full disk)."""
        try:
            if not self._file.closed:
                self._file.close()
        except OSError:
            pass
        finally:
            self._tmp.unlink(missing_ok=True)

    def _log_time(self, t: int) -> int:
        return round(t * self.dt * 1e9)

    def _write(self, topic: str, t: int, message: dict) -> None:
        self._write_bytes(
            topic, t, json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        )

    def _write_bytes(self, topic: str, t: int, data: bytes) -> None:
        log_time = self._log_time(t)
        self._writer.add_message(
            self._channels[topic], log_time=log_time, data=data, publish_time=log_time
        )


def _read(path: str | os.PathLike) -> tuple[Path, bytes]:
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise McapLogError(f"{path}: no such MCAP log") from None
    except IsADirectoryError:
        raise McapLogError(f"{path}: is a folder, not an MCAP log") from None
    except OSError as err:
        raise McapLogError(f"{path}: unreadable ({err})") from err
    if len(data) < 2 * len(MAGIC) or not data.startswith(MAGIC) or not data.endswith(MAGIC):
        raise McapLogError(f"{path}: not a complete MCAP file (truncated or not MCAP)")
    return path, data


_CORRUPT = (McapError, ValueError, KeyError, struct.error, zstandard.ZstdError, EOFError)


def read_mcap(path: str | os.PathLike) -> dict[str, list[tuple[int, dict | bytes]]]:
    """Every message of an MCAP log: {topic: [(log_time ns, payload), ...]} in log-time order,
    every channel listed (possibly with no messages). JSON messages are decoded to dicts; other
    encodings (the protobuf /scene) are kept as their bytes.

    Raises McapLogError, naming the file, when it is missing, not an MCAP, truncated or corrupt
    (chunk CRCs are checked, every JSON message must be an object).
    """
    path, data = _read(path)
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True)
        summary = reader.get_summary()
        log = {c.topic: [] for c in summary.channels.values()} if summary else {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            payload: dict | bytes = bytes(message.data)
            if channel.message_encoding == MessageEncoding.JSON:
                payload = json.loads(payload)
                if not isinstance(payload, dict):
                    raise ValueError(f"a {channel.topic} message is not a JSON object")
            log.setdefault(channel.topic, []).append((message.log_time, payload))
    except _CORRUPT as err:
        raise McapLogError(f"{path}: corrupt MCAP log ({type(err).__name__}: {err})") from err
    return log


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """The metadata records of an MCAP log: {record name: {key: value}} (e.g. "episode")."""
    path, data = _read(path)
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except _CORRUPT as err:
        raise McapLogError(f"{path}: corrupt MCAP log ({type(err).__name__}: {err})") from err


def mcap_content_hash(path: str | os.PathLike, *, exclude_topics: tuple[str, ...] = ()) -> str:
    """SHA-256 (hex) of an MCAP log's decoded messages, independent of compression and chunking.

    Each JSON message becomes the canonical JSON (sorted keys, compact) of [topic, log_time,
    payload] with its VOLATILE (wall-clock) fields dropped, each binary message (/scene)
    [topic, log_time, SHA-256 of its bytes]; the sorted lines are hashed. Two recordings of one
    episode hash equal; any change to a message changes the hash. ``exclude_topics`` are left
    out (e.g. ``("/scene",)`` to compare with a log written before the scene existed).
    """
    lines = []
    for topic, messages in read_mcap(path).items():
        if topic in exclude_topics:
            continue
        drop = VOLATILE.get(topic, ())
        for log_time, payload in messages:
            if isinstance(payload, bytes):
                kept = {"sha256": hashlib.sha256(payload).hexdigest()}
            else:
                kept = {k: v for k, v in payload.items() if k not in drop}
            lines.append(
                json.dumps(
                    [topic, log_time, kept], sort_keys=True, separators=(",", ":"), allow_nan=False
                )
            )
    return hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest()
