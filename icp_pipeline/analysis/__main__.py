"""``python -m icp_pipeline.analysis RUN... --out DIR [--only table1,density,...]``: the paper's
table and figures from job folders.

Each RUN is a job folder or a folder searched recursively for job folders (folders holding
``cases.parquet``). The notebooks of the repository's ``analysis/`` folder are executed headless
on them; their outputs (tables, PNG figures) and the executed ``.ipynb`` files land in DIR.

The whole input is checked before any notebook runs or anything is written: exit code 2, with a
message naming the argument, when a RUN is missing, is not a folder or holds no job folder, a
table is damaged (named), no job folder holds a case, a notebook chosen needs a missing or
damaged ``steps.parquet``, ``--out`` is a file or lies in a job folder, ``--only`` names an
unknown notebook or ``--timeout`` is not positive. A job folder with zero cases (e.g. a shard
without a case) is skipped with a warning naming it. Exit code 1 when a notebook fails.

Every job folder's merged tables are checked against its per-case files and its manifest
(``tables.job_problems``; the steps when a notebook chosen reads them) and a folder where they
disagree is refused (exit 2, naming the file): an edited table, or a pair half rewritten by a
killed run. ``--unverified`` analyses it anyway: the command's summary, every notebook's output
and ``UNVERIFIED.txt`` in DIR then name each finding (a later verified run removes the file).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from icp_pipeline.analysis.tables import (
    UNVERIFIED,
    AnalysisInputError,
    Runs,
    check_steps,
    load_runs,
    verify_runs,
)

try:
    from icp_pipeline.analysis.notebooks import (
        NOTEBOOKS,
        OPT_IN_NOTEBOOKS,
        STEP_NOTEBOOKS,
        execute_notebook,
        notebook_dir,
    )
except ImportError as err:  # jupytext, nbclient and ipykernel come with the dev extra
    sys.exit(f"error: {err.name} is not installed: pip install -e '.[dev]'")


@dataclass(frozen=True)
class Arguments:
    """The checked command line: the runs read, the notebooks chosen and where they write."""

    runs: Runs
    out: Path
    only: list[str]
    timeout: int
    notebooks: Path
    unverified: tuple[str, ...] = ()  # the findings analysed anyway (--unverified)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m icp_pipeline.analysis", description=__doc__)
    parser.add_argument(
        "runs", nargs="+", type=Path, metavar="RUN", help="job folders or runs/... folders"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (created; outputs replaced)"
    )
    parser.add_argument(
        "--only",
        default=",".join(n for n in NOTEBOOKS if n not in OPT_IN_NOTEBOOKS),
        help=f"comma-separated notebooks to run, of {','.join(NOTEBOOKS)} (default: all but "
        f"{','.join(sorted(OPT_IN_NOTEBOOKS))})",
    )
    parser.add_argument("--timeout", type=int, default=600, help="seconds allowed per cell")
    parser.add_argument(
        "--unverified",
        action="store_true",
        help="analyse job folders whose merged tables disagree with their per-case files or "
        "manifest (refused otherwise); every output names each finding",
    )
    return parser


def _out_problem(out: Path) -> str | None:
    """Why ``out`` cannot be the output folder (None: it can): a file, under a file, or in a job
    folder (whose artefacts the manifest lists)."""
    out = out.absolute()
    if out.exists() and not out.is_dir():
        return f"{out} is a file, not a folder"
    for folder in (out, *out.parents):
        if folder.exists() and not folder.is_dir():
            return f"{folder} is a file, not a folder"
        if (folder / "cases.parquet").is_file():
            return f"{out} is inside the job folder {folder}; write the outputs elsewhere"
    return None


def parse_arguments(argv: list[str] | None = None) -> Arguments:
    """Parse and check the whole command line and read the runs, before anything is written;
    a mistake exits with status 2 and a message naming the argument."""
    parser = build_parser()
    args = parser.parse_args(argv)
    only = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = [name for name in only if name not in NOTEBOOKS]
    if unknown or not only:
        parser.error(f"--only: unknown notebook(s) {unknown}; allowed: {', '.join(NOTEBOOKS)}")
    if args.timeout < 1:
        parser.error(f"--timeout: must be >= 1 (seconds per cell), got {args.timeout}")
    problem = _out_problem(args.out)
    if problem:
        parser.error(f"--out: {problem}")
    try:
        folder = notebook_dir()
    except FileNotFoundError as err:
        parser.error(str(err))
    try:  # what is missing or damaged first, then whether the merged tables can be trusted
        runs = load_runs(args.runs, verify=False)
    except AnalysisInputError as err:
        parser.error(f"RUN: {err}")
    needs_steps = sorted(STEP_NOTEBOOKS & set(only))
    needed = f" (needed by {', '.join(needs_steps)}; leave them out with --only)"
    if needs_steps:
        try:
            check_steps(runs.jobs, verify=False)
        except AnalysisInputError as err:
            parser.error(f"RUN: {err}{needed}")
    tables = ("cases", "steps") if needs_steps else ("cases",)
    try:
        unverified = verify_runs(runs.jobs, tables, "warn" if args.unverified else True)
    except AnalysisInputError as err:
        parser.error(f"RUN: {err}{needed if 'steps.parquet' in str(err) else ''}")
    runs = dataclasses.replace(runs, notes=(*runs.notes, *unverified), verify=True)
    return Arguments(runs, args.out.resolve(), only, args.timeout, folder, tuple(unverified))


def _snapshot(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(format="%(levelname)s: %(message)s", level=logging.WARNING)
    args = parse_arguments(argv)
    runs, out = args.runs, args.out
    print(runs.summary())

    out.mkdir(parents=True, exist_ok=True)
    marker = out / "UNVERIFIED.txt"
    if args.unverified:
        marker.write_text(
            "These outputs were computed with --unverified from job folders whose merged "
            "tables disagree with their per-case files or manifest:\n"
            + "".join(f"{note}\n" for note in args.unverified)
        )
    else:
        marker.unlink(missing_ok=True)
    # The notebooks check again only what this command let through with --unverified (so
    # that their outputs say so); what it verified they read without checking it twice.
    verify = "warn" if args.unverified else False
    params = {"RUNS": [str(p) for p in runs.jobs], "OUT": str(out), "VERIFY": verify}
    failed = []
    for name in NOTEBOOKS:
        if name not in args.only:
            continue
        before = _snapshot(out)
        start = time.perf_counter()
        target, error = execute_notebook(
            args.notebooks / f"{name}.py", params, out, timeout=args.timeout
        )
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
    print(f"outputs in {out}" + (f" ({UNVERIFIED}: see {marker})" if args.unverified else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
