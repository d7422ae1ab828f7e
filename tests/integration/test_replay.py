"""``python -m icp_pipeline.replay``: mp4 video and PNG snapshot of an episode log, and the
refusal of bad arguments and damaged logs (exit code 2, message naming it, nothing written)."""

import json
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from mcap.writer import CompressionType

from icp_pipeline.record import McapRecorder, load_episode
from icp_pipeline.record.video import HEIGHT, PNG_DPI, SNAPSHOT_SIZE, WIDTH
from icp_pipeline.replay import main as replay_main

from .recorded import DT, planner, record
from .test_record import rewrite

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REFERENCE_RUNS = Path(__file__).resolve().parents[1] / "reference_runs"


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    recorder = McapRecorder(folder, 0, dt=DT, metadata={"run_name": "icp_test"})
    result, _ = record(planner(), recorder)
    return result, recorder.path


def replay_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "icp_pipeline.replay", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def files(folder):
    return sorted(p.name for p in folder.rglob("*") if p.is_file())


def png_size(path):
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_video_is_a_playable_mp4_of_every_frame(log, tmp_path):
    result, path = log
    out = tmp_path / "new" / "folder" / "episode.mp4"  # missing folders are made
    run = replay_cli(path, "--video", out)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == str(out)
    assert "100%" in run.stderr  # the progress bar
    assert files(tmp_path) == ["episode.mp4"]  # no temporary left
    frames = imageio_ffmpeg.read_frames(str(out))
    info = next(frames)
    assert info["codec"] == "h264" and info["size"] == (WIDTH, HEIGHT)
    assert info["fps"] == pytest.approx(1 / DT)  # real time by default
    assert sum(1 for _ in frames) == len(result.decisions)  # one video frame per frame
    check = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(out), "-f", "null", "-"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0 and check.stderr == ""  # decodes without an error


def test_png_snapshot_of_one_frame(log, tmp_path):
    result, path = log
    out = tmp_path / "f.png"
    assert replay_main([str(path), "--png", "3", "--out", str(out), "--quiet"]) == 0
    assert png_size(out) == tuple(round(s * PNG_DPI) for s in SNAPSHOT_SIZE)  # 7 in wide
    copy = tmp_path / "case_00009.mcap"
    copy.write_bytes(path.read_bytes())
    last = len(result.decisions) - 1
    assert replay_main([str(copy), "--png", "-1"]) == 0  # default name beside the log
    assert (tmp_path / f"case_00009_frame{last:04d}.png").is_file()
    assert load_episode(copy).frames[-1].index == last


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--png", "999"], "--png"),
        (["--png", "x"], "--png"),
        (["--png", "1", "--out", "f.jpg"], "--out"),
        (["--out", "f.png"], "--out"),
        (["--video", "v.avi"], "--video"),
        (["--video", "v.mp4", "--fps", "0"], "--fps"),
        (["--fps", "2"], "--fps"),
        (["--save", "r.mcap"], "--save"),
        (["--save", "a.rrd", "--video", "b.mp4"], "--video"),
    ],
)
def test_bad_arguments_are_refused_naming_them(log, tmp_path, args, named):
    _, path = log
    args = [str(tmp_path / a) if a.endswith((".png", ".jpg", ".avi", ".mp4", ".rrd")) else a
            for a in args]  # fmt: skip
    run = replay_cli(path, *args)
    assert run.returncode == 2, run.stderr
    assert named in run.stderr and "Traceback" not in run.stderr
    assert files(tmp_path) == []


def test_the_log_is_never_overwritten(log, tmp_path):
    _, path = log
    before = path.read_bytes()
    for option in ("--save", "--video"):
        run = replay_cli(path, option, path)
        assert run.returncode == 2 and option in run.stderr and "Traceback" not in run.stderr
    same = path.parent / "." / path.name
    run = replay_cli(path, "--png", "0", "--out", same.with_suffix(".png"))
    assert run.returncode == 0
    same.with_suffix(".png").unlink()
    assert replay_main([str(path), "--save", str(same)]) == 2
    assert path.read_bytes() == before
    odd = tmp_path / "log.rrd"  # an MCAP log under an output's name
    odd.write_bytes(before)
    for args in ([odd], [odd, "--save", tmp_path / "." / "log.rrd"]):
        run = replay_cli(*args)
        assert run.returncode == 2 and "is the input log" in run.stderr, run.stderr
    assert odd.read_bytes() == before and files(tmp_path) == ["log.rrd"]


def test_an_output_folder_that_is_a_file_is_refused(log, tmp_path):
    _, path = log
    (tmp_path / "afile").write_text("")
    run = replay_cli(path, "--video", tmp_path / "afile" / "v.mp4")
    assert run.returncode == 2 and "afile" in run.stderr and "is a file" in run.stderr
    run = replay_cli(path, "--save", tmp_path)
    assert run.returncode == 2 and "--save" in run.stderr
    assert files(tmp_path) == ["afile"]


def _damaged(path, tmp_path):
    """The log truncated, with a field missing, and with a frame missing."""
    data = path.read_bytes()
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[: len(data) * 2 // 3])

    def drop_positions(topic, message):
        if topic == "/humans" and message["frame"] == 4:
            del message["positions"]

    no_field = tmp_path / "no_field.mcap"
    rewrite(path, no_field, compression=CompressionType.ZSTD, chunk_size=1 << 20,
            edit=drop_positions)  # fmt: skip

    def bad_shape(topic, message):
        if topic == "/predictions" and message["frame"] == 0:
            message["positions"] = message["positions"][:-1]  # one human fewer

    wrong_shape = tmp_path / "wrong_shape.mcap"
    rewrite(path, wrong_shape, compression=CompressionType.ZSTD, chunk_size=1 << 20,
            edit=bad_shape)  # fmt: skip
    return {
        truncated: "truncated",
        no_field: "/humans message of frame 4 lacks field(s) positions",
        wrong_shape: "/predictions positions of frame 0: expected shape",
    }


@pytest.mark.parametrize("option", ["--save", "--video", "--png"])
def test_damaged_logs_are_refused_before_anything_is_written(log, tmp_path, option):
    _, path = log
    damaged = _damaged(path, tmp_path)
    out_dir = tmp_path / "out"
    for bad, reason in damaged.items():
        out = out_dir / {"--save": "r.rrd", "--video": "v.mp4", "--png": "p.png"}[option]
        args = [option, out] if option != "--png" else ["--png", "0", "--out", out]
        run = replay_cli(bad, *args)
        assert run.returncode == 2, run.stderr
        assert str(bad) in run.stderr and reason in run.stderr, run.stderr
        assert "Traceback" not in run.stderr
    assert not out_dir.exists()  # not even the output folder
    assert files(tmp_path) == sorted(p.name for p in damaged)  # no temporary left


def test_missing_log_is_named(tmp_path, capsys):
    missing = tmp_path / "nope.mcap"
    assert replay_main([str(missing), "--video", str(tmp_path / "v.mp4")]) == 2
    assert f"{missing}: no such MCAP log" in capsys.readouterr().err
    not_json = tmp_path / "meta.mcap"
    not_json.write_text(json.dumps({"a": 1}))
    assert replay_main([str(not_json), "--png", "0"]) == 2
    assert str(not_json) in capsys.readouterr().err
    assert files(tmp_path) == ["meta.mcap"]


def test_png_snapshot_is_fitted_to_the_frame_with_thin_circles_or_why_none(tmp_path):
    """The snapshot of a reference ICP episode: axes fitted to what the frame shows (not the
    arena), the conformal radii as unfilled circles where the frame has radii, and where it has
    none the legend or title says so."""
    from matplotlib.patches import Circle

    from icp_pipeline.record import video

    (source,) = sorted((REFERENCE_RUNS).glob("icp_*/logs/case_00000.mcap"))
    path = tmp_path / "case_00000.mcap"
    path.write_bytes(source.read_bytes())
    episode = load_episode(path)
    hr = episode.human_radius

    def has_radii(k):
        forecast = episode.forecast_at(k)
        return forecast is not None and forecast[1].radii is not None

    with_radii = max(k for k in range(len(episode.frames)) if has_radii(k))
    without = len(episode.frames) - 1
    assert not has_radii(without)  # ICP near its goal plans without radii
    for k in (with_radii, without):
        out = tmp_path / f"f{k}.png"
        assert replay_main([str(path), "--png", str(k), "--out", str(out), "--quiet"]) == 0
        assert png_size(out) == tuple(round(s * PNG_DPI) for s in SNAPSHOT_SIZE)
        figure = video.EpisodeFigure(episode, snapshot=True)
        try:
            figure.draw(k)
            figure.fig.canvas.draw()
            ax, frame = figure.ax, episode.frames[k]
            _, made = episode.forecast_at(k)
            radius = made.radii[-1] if made.radii is not None else 0.0
            shown = [np.array([f.robot for f in episode.frames[: k + 1]]), frame.humans,
                     made.predictions.reshape(-1, 2), frame.goal[None]]  # fmt: skip
            xy = np.concatenate(shown)
            pad = radius + hr + 1.0  # the circles and a margin
            (x0, y0), (x1, y1) = xy.min(axis=0) - pad, xy.max(axis=0) + pad
            (a0, a1), (b0, b1) = ax.get_xlim(), ax.get_ylim()
            # fitted: the view holds what the frame shows and at most the margin around it
            # (whether that is smaller than the arena depends on the episode)
            assert x0 <= a0 and a1 <= x1 and y0 <= b0 and b1 <= y1, (ax.get_xlim(), ax.get_ylim())
            (c0, d0), (c1, d1) = xy.min(axis=0), xy.max(axis=0)
            assert a0 <= c0 and c1 <= a1 and b0 <= d0 and d1 <= b1, (ax.get_xlim(), ax.get_ylim())
            circles = [p for p in ax.patches if isinstance(p, Circle) and not p.get_fill()]
            texts = [ax.get_title(loc="left")]
            texts += [t.get_text() for t in figure.side.get_legend().get_texts()]
            said = any("no radii at this frame" in t for t in texts)
            if k == with_radii:
                assert len(circles) == len(frame.humans) and not said
                assert all(c.get_radius() == pytest.approx(radius + hr) for c in circles)
                assert all(c.get_linewidth() <= 1.0 for c in circles)
            else:
                assert circles == [] and said, texts
        finally:
            figure.close()
