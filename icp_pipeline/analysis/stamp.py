"""``python -m icp_pipeline.analysis.stamp RESULTS --runs RUNS``: stamp generated results with
the commit and the seeds they came from.

Every Markdown file under RESULTS except the hand-written ``README.md`` gets (or has replaced) a
last line ``<!-- stamp: ... -->`` naming the commit of the checkout (with a dirty flag) and the
base seeds of the cases under RUNS; ``RESULTS/PROVENANCE.md`` lists every file (tables,
figures, CSVs) with its SHA-256, the same commit and seeds, so files that cannot carry a stamp
(PNG, CSV) are covered too. Used by ``make results``.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
from pathlib import Path

import pandas as pd

from icp_pipeline.record.manifest import CODE_PATHS

STAMP_PREFIX = "<!-- stamp: "
HAND_WRITTEN = ("README.md", "PROVENANCE.md")


def commit(repo: Path) -> str:
    """Short commit of ``repo``, with " (dirty)" when tracked files of the code (``CODE_PATHS``:
    what results depend on, not the results being written) differ from it."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True,
            check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
            cwd=repo, capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" (dirty)" if dirty else "")


def seeds(runs: Path) -> list[int]:
    """Base seeds of every case table under ``runs``."""
    found: set[int] = set()
    for path in runs.rglob("cases.parquet"):
        frame = pd.read_parquet(path, columns=["seed"])
        found.update(int(s) for s in frame["seed"].dropna().unique())
    return sorted(found)


def stamp(results: Path, runs: Path) -> list[Path]:
    """Stamp the Markdown files of ``results`` and write its PROVENANCE.md; returns the files
    stamped."""
    repo = Path(__file__).resolve().parents[2]
    line = f"{STAMP_PREFIX}commit {commit(repo)}, base seeds {seeds(runs)} (case k: " \
        "SeedSequence([seed, k])), runs " + str(runs) + " -->"  # fmt: skip
    stamped = []
    for md in sorted(results.rglob("*.md")):
        if md.name in HAND_WRITTEN:
            continue
        text = md.read_text(encoding="utf-8").rstrip("\n").split("\n")
        text = [t for t in text if not t.startswith(STAMP_PREFIX)]
        while text and not text[-1].strip():  # the blank line before an earlier stamp
            text.pop()
        md.write_text("\n".join([*text, "", line]) + "\n", encoding="utf-8")
        stamped.append(md)
    rows = ["# Provenance of the generated results", "", line, "",
            "| file | SHA-256 |", "|---|---|"]  # fmt: skip
    for path in sorted(p for p in results.rglob("*") if p.is_file()):
        if path.name in HAND_WRITTEN or path.suffix == ".ipynb":
            continue
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        rows.append(f"| `{path.relative_to(results)}` | `{digest[:16]}` |")
    (results / "PROVENANCE.md").write_text("\n".join(rows) + "\n", encoding="utf-8")
    return stamped


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m icp_pipeline.analysis.stamp")
    parser.add_argument("results", type=Path, help="results folder (e.g. docs/results)")
    parser.add_argument("--runs", type=Path, required=True, help="the runs it was built from")
    args = parser.parse_args(argv)
    if not args.results.is_dir():
        parser.error(f"results: {args.results} is not a folder")
    if not args.runs.is_dir():
        parser.error(f"--runs: {args.runs} is not a folder")
    for path in stamp(args.results, args.runs):
        print("stamped", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
