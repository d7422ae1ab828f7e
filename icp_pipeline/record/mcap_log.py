"""MCAP episode logs: one zstd-compressed .mcap per case with JSON-schema topics, and its reader.

One message per topic per frame t at which the method acted, log_time = t·dt in ns (N humans,
T_pred prediction steps, K plan points):

- ``/robot``: frame, position (2,), velocity (2,), goal (2,)
- ``/humans``: frame, positions (N, 2), velocities (N, 2), ids (N,)
- ``/predictions``: frame, positions (N, T_pred, 2) — frames with a forecast
- ``/plan``: frame, positions (K, 2) of the plan in force — frames with a plan
- ``/radii``: frame, radii (T_pred,), calibration_n (T_pred,) or null — frames with radii
- ``/decision``: frame, velocity (2,), planned, mpc_status, iterations,
  counters {name: int | bool}, timings {stage: s}
- ``/metrics``: the flat metrics dict, once, at the last frame T_e

Non-finite floats are written as null: JSON has neither NaN nor infinity.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import struct
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zstandard
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

if TYPE_CHECKING:  # annotations only: keeps the replay CLI free of numba start-up
    from icp_pipeline.eval.runner import EpisodeResult
    from icp_pipeline.methods.base import Decision
    from icp_pipeline.sim.crowd import CrowdState


MAGIC = b"\x89MCAP0\r\n"  # opens and closes every complete MCAP file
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
    """Recorder writing one case to ``path`` (an .mcap, zstd chunks, JSON messages).

    The file is written as ``<path>.tmp`` and renamed to ``path`` by ``on_end``, so a case that
    crashes leaves nothing under the final name. ``metadata`` (seed, config, ...) goes into the
    file's "episode" metadata record with ``case`` and ``dt``: strings as they are, other values
    as JSON. ``dt`` s is the frame period behind log_time = t·dt.
    """

    def __init__(self, path: str | os.PathLike, *, case: int, metadata: dict, dt: float) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise ValueError(f"path: must end in .mcap, got {str(path)!r}")
        if not dt > 0:
            raise ValueError(f"dt: must be > 0, got {dt}")
        self.dt = dt
        self._tmp = self.path.with_suffix(".mcap.tmp")
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        self._file = self._tmp.open("wb")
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
        info = {**metadata, "case": case, "dt": dt}
        self._writer.add_metadata(
            "episode",
            {
                str(k): v if isinstance(v, str) else json.dumps(jsonable(v), allow_nan=False)
                for k, v in info.items()
            },
        )

    def on_step(self, t: int, state: CrowdState, decision: Decision) -> None:
        for topic, message in frame_messages(t, state, decision).items():
            self._write(topic, t, message)

    def on_end(self, result: EpisodeResult, metrics: dict) -> None:
        """Write /metrics at the last frame, finish the file and move it to its final name."""
        self._write("/metrics", result.robot.shape[0] - 1, jsonable(metrics))
        self._writer.finish()
        self._file.close()
        os.replace(self._tmp, self.path)

    def _write(self, topic: str, t: int, message: dict) -> None:
        log_time = round(t * self.dt * 1e9)
        data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        self._writer.add_message(
            self._channels[topic], log_time=log_time, data=data, publish_time=log_time
        )


class _JsonDecoder(DecoderFactory):
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable | None:
        return json.loads if message_encoding == MessageEncoding.JSON else None


def read_mcap(path: str | os.PathLike) -> dict[str, list[tuple[int, dict]]]:
    """Every message of an MCAP log: {topic: [(log_time ns, message dict), ...]} in log-time
    order, every channel listed (possibly with no messages).

    Raises McapLogError, naming the file, when it is missing, not an MCAP, truncated or corrupt
    (chunk CRCs are checked).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise McapLogError(f"{path}: no such MCAP log") from None
    except OSError as err:
        raise McapLogError(f"{path}: unreadable ({err})") from err
    if len(data) < 2 * len(MAGIC) or not data.startswith(MAGIC) or not data.endswith(MAGIC):
        raise McapLogError(f"{path}: not a complete MCAP file (truncated or not MCAP)")
    try:
        reader = make_reader(
            io.BytesIO(data), validate_crcs=True, decoder_factories=[_JsonDecoder()]
        )
        summary = reader.get_summary()
        log = {c.topic: [] for c in summary.channels.values()} if summary else {}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            log.setdefault(channel.topic, []).append((message.log_time, decoded))
    except (McapError, ValueError, KeyError, struct.error, zstandard.ZstdError) as err:
        raise McapLogError(f"{path}: corrupt MCAP log ({type(err).__name__}: {err})") from err
    return log


def mcap_content_hash(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of an MCAP log's decoded messages, independent of compression and chunking.

    Each message becomes the canonical JSON (sorted keys, compact) of [topic, log_time, payload]
    with its VOLATILE (wall-clock) fields dropped; the sorted lines are hashed. Two recordings of
    one episode hash equal; any change to a message changes the hash.
    """
    lines = []
    for topic, messages in read_mcap(path).items():
        drop = VOLATILE.get(topic, ())
        for log_time, payload in messages:
            kept = {k: v for k, v in payload.items() if k not in drop}
            lines.append(
                json.dumps(
                    [topic, log_time, kept], sort_keys=True, separators=(",", ":"), allow_nan=False
                )
            )
    return hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest()
