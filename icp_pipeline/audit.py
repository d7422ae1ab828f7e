"""`python -m icp_pipeline.audit <job folder> [--cases K]`: prove that a run reproduces.

Checks every artefact against the manifest's SHA-256, re-executes the stored cases from the
stored configuration and seeds, and compares metrics, steps and MCAP content exactly (timings
excepted). Exit status 0 when everything matches, 1 on any mismatch, 2 on unusable input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from icp_pipeline.record.audit import audit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m icp_pipeline.audit", description=__doc__)
    parser.add_argument("job_dir", type=Path, help="a job folder under runs/")
    parser.add_argument("--cases", type=int, default=None, help="re-execute only the first K cases")
    args = parser.parse_args(argv)
    if args.cases is not None and args.cases < 1:
        parser.error(f"--cases: must be >= 1, got {args.cases}")
    try:
        report = audit(args.job_dir, args.cases)
    except (FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(report.render())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
