"""``python -m icp_pipeline.replay <case.mcap> [--save out.rrd | --spawn]``: an MCAP episode log
as a rerun recording (default: saved beside the log as ``<case>.rrd``). Exit code 2 when the log
is missing or unreadable."""

from __future__ import annotations

import argparse
import sys

from icp_pipeline.record import McapLogError, replay


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m icp_pipeline.replay", description=__doc__)
    parser.add_argument("mcap", help="an episode log written by McapRecorder")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--save", metavar="OUT.rrd", help="write the recording here")
    target.add_argument("--spawn", action="store_true", help="show it in a new rerun viewer")
    args = parser.parse_args(argv)
    try:
        out = replay(args.mcap, save=args.save, spawn=args.spawn)
    except McapLogError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if out is not None:
        print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
