"""``python -m icp_pipeline.analysis RUN... --out DIR [--only table1,density,...]``: the paper's
table and figures from job folders.

Each RUN is a job folder or a folder searched recursively for job folders (folders holding
``cases.parquet``). The notebooks of the repository's ``analysis/`` folder are executed headless
on them; their outputs (tables, PNG figures) and the executed ``.ipynb`` files land in DIR.
Exit code 2 when an input is missing or holds no cases, or a notebook chosen needs a missing
``steps.parquet`` (all before any notebook runs); 1 when a notebook fails.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from icp_pipeline.analysis.tables import AnalysisInputError, load_runs

try:
    from icp_pipeline.analysis.notebooks import (
        NOTEBOOKS,
        STEP_NOTEBOOKS,
        execute_notebook,
        notebook_dir,
    )
except ImportError as err:  # jupytext, nbclient and ipykernel come with the dev extra
    sys.exit(f"error: {err.name} is not installed: pip install -e '.[dev]'")


def _snapshot(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m icp_pipeline.analysis", description=__doc__)
    parser.add_argument("runs", nargs="+", type=Path, help="job folders or runs/... folders")
    parser.add_argument("--out", type=Path, required=True, help="output folder (created)")
    parser.add_argument(
        "--only",
        default=",".join(NOTEBOOKS),
        help=f"comma-separated notebooks to run (default: all of {','.join(NOTEBOOKS)})",
    )
    parser.add_argument("--timeout", type=int, default=600, help="seconds allowed per cell")
    args = parser.parse_args(argv)

    only = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = [name for name in only if name not in NOTEBOOKS]
    if unknown or not only:
        parser.error(f"--only: unknown notebook(s) {unknown}; allowed: {', '.join(NOTEBOOKS)}")
    try:
        folder = notebook_dir()
        runs = load_runs(args.runs)
        if STEP_NOTEBOOKS & set(only):
            missing = [job for job in runs.jobs if not (job / "steps.parquet").is_file()]
            if missing:
                raise AnalysisInputError(
                    f"{missing[0] / 'steps.parquet'}: missing (needed by "
                    f"{', '.join(sorted(STEP_NOTEBOOKS & set(only)))}; leave them out with --only)"
                )
    except (AnalysisInputError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(runs.summary())

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    params = {"RUNS": [str(p) for p in runs.jobs], "OUT": str(out)}
    failed = []
    for name in NOTEBOOKS:
        if name not in only:
            continue
        before = _snapshot(out)
        start = time.perf_counter()
        target, error = execute_notebook(folder / f"{name}.py", params, out, timeout=args.timeout)
        written = sorted(p for p, t in _snapshot(out).items() if before.get(p) != t)
        files = ", ".join(str(p.relative_to(out)) for p in written)
        print(f"{name}: {time.perf_counter() - start:.1f} s -> {files}")
        if error is not None:
            failed.append(name)
            ename = getattr(error, "ename", type(error).__name__)  # CellExecutionError has both
            reason = f"{ename}: {getattr(error, 'evalue', error)}"
            print(
                f"error: notebook {name} failed (traceback in {target}): {reason}", file=sys.stderr
            )
    print(f"outputs in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
