"""The replay's outputs and a job folder (issue 24, item 11): a default output of a log in a job
folder's logs/ goes outside the folder (one added to it would fail the next audit: "present but
not in the manifest"), and a temporary that a killed replay left is removed by the next replay
writing that output."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from icp_pipeline import audit as audit_module
from icp_pipeline.record.manifest import artefacts
from icp_pipeline.replay import main as replay_main

from ..conftest import REPO_ROOT

REFERENCE = next((REPO_ROOT / "tests" / "reference_runs").glob("icp_*"))  # the one with MCAP logs


@pytest.fixture
def job(tmp_path):
    """A copy of the reference ICP job (two cases with MCAP logs), named evilrun."""
    target = tmp_path / "received" / "evilrun"
    shutil.copytree(REFERENCE, target)
    return target


def test_a_replay_by_default_writes_outside_the_job_folder(job, tmp_path, capsys):
    """--png and --save without an output, run from elsewhere: the files land in the current
    directory named after the job folder, and the folder still audits bit for bit."""
    received = job
    before = artefacts(received)
    cwd = tmp_path / "here"
    cwd.mkdir()
    previous = Path.cwd()
    os.chdir(cwd)
    try:
        assert replay_main([str(received / "logs" / "case_00000.mcap"), "--png", "2"]) == 0
        assert replay_main([str(received / "logs" / "case_00001.mcap"), "--quiet"]) == 0
    finally:
        os.chdir(previous)
    printed = capsys.readouterr().out.split()
    assert printed == [str(cwd / "evilrun_case_00000_frame0002.png"),
                       str(cwd / "evilrun_case_00001.rrd")]  # fmt: skip
    assert all(Path(p).is_file() for p in printed)
    assert artefacts(received) == before  # nothing new in the job folder
    status = audit_module.main([str(received)])
    out, err = capsys.readouterr()
    assert status == 0, out + err


def test_a_killed_video_replay_leaves_no_temporary_for_long(job, tmp_path):
    """SIGKILL while the video is encoded leaves its temporary; the next replay of the same
    output removes it, and keeps a live writer's and any other file."""
    out = tmp_path / "video" / "episode.mp4"
    log = job / "logs" / "case_00000.mcap"
    command = [sys.executable, "-m", "icp_pipeline.replay", str(log), "--video", str(out),
               "--quiet", "--fps", "1"]  # fmt: skip
    proc = subprocess.Popen(command, cwd=REPO_ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not list(out.parent.glob(".*.tmp")):
            assert proc.poll() is None and time.monotonic() < deadline, "no temporary seen"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    stale = list(out.parent.glob(".*.tmp"))
    assert stale and not out.exists()
    busy = out.parent / f".episode.mp4.{os.getpid()}-0123abcd.tmp"  # a live writer's: kept
    busy.write_bytes(b"")
    other = out.parent / ".notes.txt.1-0123abcd.tmp"  # not replay's naming: kept
    other.write_bytes(b"")
    done = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == sorted(
        ["episode.mp4", busy.name, other.name]
    )
