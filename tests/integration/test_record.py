"""Episode recording: MCAP logs (mcap library, rerun CLI, content hash, errors), rerun .rrd
recordings (live and replayed from MCAP)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rerun.chunk import RrdReader

from icp_pipeline.eval.runner import result_metrics, run_episode
from icp_pipeline.methods import Icp
from icp_pipeline.methods.base import Decision
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.record import (
    McapLogError,
    McapRecorder,
    RerunRecorder,
    mcap_content_hash,
    read_mcap,
)
from icp_pipeline.replay import main as replay_main
from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios

DT = 0.25
CROWD = CrowdConfig()
TOPICS = {"/robot", "/humans", "/predictions", "/plan", "/radii", "/decision", "/metrics"}
# The venv's `rerun` script keeps the CLI's exit code (`python -m rerun_cli` drops it).
RERUN = Path(sys.executable).with_name("rerun")
# CI=1 turns the CLI's analytics off: it then writes no config under the home folder.
RERUN_ENV = {**os.environ, "CI": "1"}


class _Json(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


class _Tee:
    def __init__(self, *recorders):
        self.recorders = recorders

    def on_step(self, t, state, decision):
        for recorder in self.recorders:
            recorder.on_step(t, state, decision)

    def on_end(self, result, metrics):
        for recorder in self.recorders:
            recorder.on_end(result, metrics)


@pytest.fixture(scope="module")
def planner():
    return ScpOsqpPlanner(MpcConfig())


def record(planner, recorder):
    method = Icp(ConstantVelocity(), planner, "pse", DT, ni=1, cs=2)
    result = run_episode(
        circle_crossing(5, case_rng(0, 0)),
        method,
        CROWD,
        method_rng=np.random.default_rng(0),
        recorder=recorder,
    )
    recorder.on_end(result, result_metrics(result))
    return result


@pytest.fixture(scope="module")
def episode(planner, tmp_path_factory):
    """One ICP episode recorded to MCAP and .rrd at once, and a second MCAP of the same."""
    folder = tmp_path_factory.mktemp("episode")
    mcap, rrd, again = folder / "case_0000.mcap", folder / "live.rrd", folder / "again.mcap"
    metadata = {"seed": 7, "method": "icp", "config": {"ni": 1, "cs": 2}}
    result = record(
        planner,
        _Tee(McapRecorder(mcap, case=0, metadata=metadata, dt=DT), RerunRecorder(rrd, dt=DT)),
    )
    record(planner, McapRecorder(again, case=0, metadata=metadata, dt=DT))
    return result, mcap, rrd, again


def rerun_cli(*args):
    if not RERUN.exists():
        pytest.skip(f"no rerun CLI at {RERUN}")
    return subprocess.run(
        [str(RERUN), *map(str, args)], capture_output=True, text=True, env=RERUN_ENV, timeout=60
    )


def rrd_frames(path):
    """{entity path: set of "frame" values} of the first recording in an .rrd."""
    frames = {}
    for chunk in RrdReader(path).stream().to_chunks():
        values = set()
        if "frame" in chunk.timeline_names:
            values = set(chunk.to_record_batch().column("frame").to_pylist())
        frames.setdefault(chunk.entity_path, set()).update(values)
    return frames


def rewrite(src, dst, *, compression, chunk_size, edit=None):
    """Copy an MCAP log message by message; ``edit(topic, message dict)`` may change one."""
    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f, decoder_factories=[_Json()])
        writer = Writer(out, compression=compression, chunk_size=chunk_size)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            if edit is not None:
                edit(channel.topic, decoded)
            writer.add_message(
                channels[channel.id],
                message.log_time,
                json.dumps(decoded).encode(),
                message.publish_time,
            )
        writer.finish()


def test_mcap_log_holds_every_topic_per_frame_acted_on(episode):
    result, mcap, _, _ = episode
    with mcap.open("rb") as f:
        reader = make_reader(f, decoder_factories=[_Json()])
        summary = reader.get_summary()
        by_topic = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
            by_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {i.compression for i in summary.chunk_indexes} == {"zstd"}
    assert set(by_topic) == TOPICS
    decisions = result.decisions
    expected = {
        "/robot": len(decisions),
        "/humans": len(decisions),
        "/decision": len(decisions),
        "/metrics": 1,
        "/plan": sum(d.plan is not None for d in decisions),
        "/predictions": sum(d.predictions is not None for d in decisions),
        "/radii": sum(d.radii is not None for d in decisions),
    }
    assert {topic: len(messages) for topic, messages in by_topic.items()} == expected
    robot = by_topic["/robot"]
    assert [log_time for log_time, _ in robot] == [round(t * DT * 1e9) for t in range(len(robot))]
    np.testing.assert_allclose([m["position"] for _, m in robot], result.robot[:-1])
    first = next(m for _, m in by_topic["/predictions"])
    np.testing.assert_allclose(first["positions"], decisions[first["frame"]].predictions)
    ((end, metrics),) = by_topic["/metrics"]
    assert end == round(len(decisions) * DT * 1e9)
    assert metrics == result_metrics(result)  # this episode has no NaN metric
    assert metadata["episode"]["case"] == "0" and metadata["episode"]["seed"] == "7"
    assert json.loads(metadata["episode"]["config"]) == {"ni": 1, "cs": 2}
    assert float(metadata["episode"]["dt"]) == DT


def test_non_finite_metrics_are_written_as_null(episode, tmp_path):
    result = episode[0]
    path = tmp_path / "nan.mcap"
    McapRecorder(path, case=3, metadata={}, dt=DT).on_end(
        result, {"nt": float("nan"), "sd": np.float64(np.inf), "outcome": "timeout"}
    )
    assert read_mcap(path)["/metrics"][0][1] == {"nt": None, "sd": None, "outcome": "timeout"}


def test_a_crashed_case_leaves_no_file_under_the_final_name(episode, tmp_path):
    result = episode[0]
    path = tmp_path / "case.mcap"
    recorder = McapRecorder(path, case=0, metadata={}, dt=DT)
    state = from_scenarios([circle_crossing(3, case_rng(0, 0))], CROWD)
    recorder.on_step(0, state, Decision(velocity=np.zeros(2)))
    assert not path.exists() and path.with_suffix(".mcap.tmp").exists()
    recorder.on_end(result, {})
    assert path.exists() and not path.with_suffix(".mcap.tmp").exists()
    assert [len(read_mcap(path)[topic]) for topic in ("/robot", "/plan", "/metrics")] == [1, 0, 1]


def test_rerun_cli_reads_the_mcap_log(episode):
    mcap = episode[1]
    info = rerun_cli("mcap", "info", mcap)
    assert info.returncode == 0, info.stderr
    assert all(topic in info.stdout for topic in TOPICS) and "zstd" in info.stdout
    check = rerun_cli("mcap", "check", mcap)
    assert check.returncode == 0, check.stderr


def test_content_hash_ignores_encoding_and_timings_but_not_content(episode, tmp_path):
    _, mcap, _, again = episode
    digest = mcap_content_hash(mcap)
    assert mcap_content_hash(again) == digest  # same episode, other wall-clock timings
    plain = tmp_path / "plain.mcap"
    rewrite(mcap, plain, compression=CompressionType.NONE, chunk_size=2048)
    assert plain.read_bytes() != mcap.read_bytes()
    assert mcap_content_hash(plain) == digest

    def nudge(topic, message):
        if topic == "/robot" and message["frame"] == 3:
            message["position"][0] += 1e-9

    edited = tmp_path / "edited.mcap"
    rewrite(mcap, edited, compression=CompressionType.ZSTD, chunk_size=1 << 20, edit=nudge)
    assert mcap_content_hash(edited) != digest


def test_unreadable_logs_raise_an_error_naming_the_file(episode, tmp_path):
    data = episode[1].read_bytes()
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(McapLogError, match=f"{truncated}: .*truncated"):
        read_mcap(truncated)
    corrupt = tmp_path / "corrupt.mcap"
    middle = len(data) // 2
    corrupt.write_bytes(data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1 :])
    with pytest.raises(McapLogError, match=f"{corrupt}: corrupt"):
        mcap_content_hash(corrupt)
    with pytest.raises(McapLogError, match="missing.mcap: no such"):
        read_mcap(tmp_path / "missing.mcap")


def test_replay_saves_a_verified_rrd_of_every_frame(episode, tmp_path):
    result, mcap, _, _ = episode
    out = tmp_path / "replay.rrd"
    run = subprocess.run(
        [sys.executable, "-m", "icp_pipeline.replay", str(mcap), "--save", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert out.exists() and not out.with_suffix(".rrd.tmp").exists()
    verify = rerun_cli("rrd", "verify", out)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    frames = rrd_frames(out)
    acted = set(range(len(result.decisions)))
    for entity in ("robot", "robot_trail", "goal", "humans", "plan"):
        assert frames[f"/world/{entity}"] == acted
    planned = {t for t, d in enumerate(result.decisions) if d.predictions is not None}
    assert frames["/world/predictions"] == planned
    t_pred = result.decisions[0].radii.shape[0]
    assert {e for e in frames if e.startswith("/radii/")} == {
        f"/radii/tau_{k}" for k in range(1, t_pred + 1)
    }
    assert "/timings/mpc" in frames and "/metrics" in frames
    assert len(RrdReader(out).blueprints()) == 1


def test_replay_defaults_beside_the_log_and_fails_with_exit_code_2(episode, tmp_path, capsys):
    copy = tmp_path / "case_0007.mcap"
    copy.write_bytes(episode[1].read_bytes())
    assert replay_main([str(copy)]) == 0
    assert (tmp_path / "case_0007.rrd").exists()
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello")
    for bad in (tmp_path / "missing.mcap", not_mcap):
        assert replay_main([str(bad), "--save", str(tmp_path / "bad.rrd")]) == 2
        assert str(bad) in capsys.readouterr().err
    assert not (tmp_path / "bad.rrd").exists()


def test_rerun_recorder_writes_a_valid_rrd(episode, tmp_path):
    result, _, rrd, _ = episode
    assert not rrd.with_suffix(".rrd.tmp").exists()
    verify = rerun_cli("rrd", "verify", rrd)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    frames = rrd_frames(rrd)
    assert frames["/world/robot"] == frames["/world/humans"] == set(range(len(result.decisions)))
    assert "/world/prediction_radii" in frames and "/metrics" in frames
    truncated = tmp_path / "truncated.rrd"  # the verification can fail
    truncated.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    assert rerun_cli("rrd", "verify", truncated).returncode != 0
