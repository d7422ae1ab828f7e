"""``python -m icp_pipeline.replay LOG [OUTPUT]``: an MCAP episode log as a rerun recording, an
mp4 video or a PNG snapshot — headless except ``--spawn``.

Outputs (one per call; default ``--save`` as ``<case>.rrd``):

  --save OUT.rrd          rerun recording (open it with ``rerun OUT.rrd``)
  --spawn                 show it in a new rerun viewer (needs a display)
  --video OUT.mp4         the whole episode as a video (``--fps``, default real time 1/dt)
  --png FRAME [--out P]   one frame (0-based, negative counts from the end) as a PNG
                          (default ``<case>_frameNNNN.png``)
  --figure [--out P]      the episode at a glance as a PNG: paths, predictions and radii at
                          four instants, the outcome (default ``<case>_figure.png``)

Default outputs go beside the log, except for a log in a job folder's ``logs/``: there a new
file would be one the folder's manifest does not list (its next audit fails) or would replace
a recording, so the output goes to the current directory, named after the job folder
(``<job>_case_00000.rrd``), or beside the job folder when the current directory lies inside it.

The whole log is read and checked before anything is written; outputs appear atomically (no
partial file) and never replace the log itself. A temporary that a killed replay left beside
an output (``.<output>.<pid>-<hex>.tmp``, its process gone) is removed by the next replay
writing that output. Exit code 2 for a bad argument or an unreadable log, with a message
naming it.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from pathlib import Path

from icp_pipeline.record.episode import load_episode
from icp_pipeline.record.files import OutputError, check_output
from icp_pipeline.record.mcap_log import McapLogError


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m icp_pipeline.replay",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="an episode log (.mcap) written by McapRecorder")
    target = p.add_mutually_exclusive_group()
    target.add_argument("--save", metavar="OUT.rrd", help="write a rerun recording here")
    target.add_argument("--spawn", action="store_true", help="show it in a new rerun viewer")
    target.add_argument("--video", metavar="OUT.mp4", help="write the episode as an mp4 video")
    target.add_argument(
        "--png", metavar="FRAME", type=int, help="write frame FRAME (0-based, -1 = last) as PNG"
    )
    target.add_argument(
        "--figure", action="store_true", help="write the episode at a glance as PNG"
    )
    p.add_argument("--out", metavar="OUT.png", help="with --png or --figure: the PNG file")
    p.add_argument(
        "--fps", type=_positive_float, help="with --video: frames per second (default 1/dt)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def job_folder_of(log: Path) -> Path | None:
    """The job folder whose ``logs/`` holds ``log``, or None."""
    folder = Path(os.path.realpath(log)).parent
    if folder.name != "logs":
        return None
    job = folder.parent
    return job if any((job / n).is_file() for n in ("config.yaml", "manifest.json")) else None


def default_output(log: Path, name: str) -> Path:
    """Where the output ``name`` of ``log`` goes by default (module docstring): beside the log,
    or for a log of a job folder, outside it — the current directory, or beside the job folder
    when the current directory lies inside it — named ``<job>_<name>``."""
    job = job_folder_of(log)
    if job is None:
        return log.with_name(name)
    here = Path.cwd()
    inside = here.resolve() == job or job in here.resolve().parents
    return (job.parent if inside else here) / f"{job.name}_{name}"


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Remove the temporaries a killed writer of ``out`` left beside it (``atomic_output``'s
    ``.<name>.<pid>-<hex>.tmp`` whose process no longer exists on this machine); returns them."""
    pattern = re.compile(rf"\.{re.escape(out.name)}\.(\d+)-[0-9a-f]{{8}}\.tmp")
    removed = []
    if not out.parent.is_dir():
        return removed
    for path in out.parent.iterdir():
        match = pattern.fullmatch(path.name)
        if match is None or _alive(int(match.group(1))):
            continue
        try:
            path.unlink()
        except FileNotFoundError:
            continue
        removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # another user's process; or not a pid
        return True
    return True


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)  # bad arguments: usage and exit code 2
    if args.out is not None and args.png is None and not args.figure:
        p.error("--out: only with --png FRAME or --figure")
    if args.fps is not None and args.video is None:
        p.error("--fps: only with --video")
    log = Path(args.log)
    try:
        if args.spawn or args.video is None and args.png is None and not args.figure:
            from icp_pipeline.record.rerun_log import replay

            save = None
            if not args.spawn:
                save = args.save or default_output(log, log.with_suffix(".rrd").name)
                # refuse a bad output before reading the log
                check_output(save, option="--save", suffixes=(".rrd",), inputs=(log,), create=False)
                remove_stale_temporaries(Path(save))
            out = replay(log, save=save, spawn=args.spawn)
        elif args.video is not None:
            out = _video(log, args)
        elif args.figure:
            out = _figure(log, args)
        else:
            out = _png(log, args)
    except (McapLogError, OutputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: writing the output failed: {err}", file=sys.stderr)
        return 1
    if out is not None:
        print(out)
    return 0


def _video(log: Path, args) -> Path:
    from tqdm import tqdm

    from icp_pipeline.record.video import write_video

    out = check_output(
        args.video, option="--video", suffixes=(".mp4",), inputs=(log,), create=False
    )
    episode = load_episode(log)
    check_output(out, option="--video", suffixes=(".mp4",), inputs=(log,))
    remove_stale_temporaries(out)
    fps = args.fps if args.fps is not None else 1.0 / episode.dt
    with tqdm(
        total=len(episode.frames), desc=f"video {log.name}", unit="frame", disable=args.quiet
    ) as bar:
        return write_video(episode, out, fps=fps, progress=bar.update)


def _png(log: Path, args) -> Path:
    from icp_pipeline.record.video import default_png_path, write_png

    if args.out is not None:
        check_output(args.out, option="--out", suffixes=(".png",), inputs=(log,), create=False)
    episode = load_episode(log)
    count = len(episode.frames)
    if not -count <= args.png < count:
        raise OutputError(
            f"--png: frame {args.png} is outside the log's {count} frames "
            f"(0..{count - 1}, or -{count}..-1 from the end)"
        )
    k = args.png % count
    if args.out is not None:
        out = Path(args.out)
    else:
        out = default_output(log, default_png_path(log, k).name)
    check_output(out, option="--out", suffixes=(".png",), inputs=(log,))
    remove_stale_temporaries(out)
    return write_png(episode, k, out)


def _figure(log: Path, args) -> Path:
    from icp_pipeline.record.episode_figure import default_figure_path, write_episode_figure

    if args.out is not None:
        out = Path(args.out)
    else:
        out = default_output(log, default_figure_path(log).name)
    check_output(out, option="--out", suffixes=(".png",), inputs=(log,), create=False)
    remove_stale_temporaries(out)
    return write_episode_figure([log], out)


if __name__ == "__main__":
    sys.exit(main())
