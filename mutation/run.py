"""``make mutation``: mutmut on the bookkeeping modules, one group of modules at a time with
that group's tests, then the hand mutations of the numba kernels; one report.

Each group runs in its own scratch copy of the checkout (``runs/mutation/<group>``; the
checkout is never written), whose pyproject.toml gets the group's ``only_mutate`` and
``pytest_add_cli_args_test_selection`` over the shared ``[tool.mutmut]`` settings. mutmut then
narrows further by itself: each mutant runs only the selected tests that called its function.
Results stay in the copy (``cd runs/mutation/<group> && mutmut browse``, ``mutmut show NAME``);
the report is ``runs/mutation/report.md`` (and ``report.json``).

    python mutation/run.py                      # every group, then the hand mutations
    python mutation/run.py conformal --files icp_pipeline/conformal/quantile.py --no-hand
    python mutation/run.py --hand-only
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hand_mutations  # noqa: E402
from scratch import REPO, copy_env, link_shared, make_copy  # noqa: E402

# group: (files to mutate, the tests that exercise them). tests/property is issue 25's
# property suite of the bookkeeping; a path that does not exist (yet) is left out.
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "conformal": (
        ["icp_pipeline/conformal/*"],
        ["tests/unit/test_quantile.py", "tests/unit/test_conformal.py",
         "tests/unit/test_correction.py", "tests/integration/test_methods.py",
         "tests/integration/test_aicp.py"],
    ),
    "eval": (
        ["icp_pipeline/eval/*"],
        ["tests/unit/test_metrics.py", "tests/property/test_outcomes.py",
         "tests/integration/test_methods.py", "tests/integration/test_pipeline_tables.py",
         "tests/integration/test_fallback.py", "tests/integration/test_icp_behaviour.py",
         "tests/integration/test_aicp.py"],
    ),
    "methods": (
        ["icp_pipeline/methods/*"],
        ["tests/unit/test_config.py", "tests/unit/test_correction.py",
         "tests/integration/test_methods.py", "tests/integration/test_aicp.py",
         "tests/integration/test_fallback.py", "tests/integration/test_icp_behaviour.py",
         "tests/integration/test_pipeline_tables.py", "tests/integration/test_record.py",
         "tests/property/test_outcomes.py", "tests/property/test_plumbing.py"],
    ),
    "job": (
        ["icp_pipeline/job.py"],
        ["tests/unit/test_config.py", "tests/integration/test_pipeline_tables.py",
         "tests/integration/test_jobdir.py", "tests/integration/test_job_integrity.py",
         "tests/property/test_identity.py", "tests/property/test_seeds.py",
         "tests/property/test_outcomes.py"],
    ),
    "jobdir": (
        ["icp_pipeline/jobdir.py"],
        ["tests/integration/test_jobdir.py", "tests/integration/test_job_integrity.py",
         "tests/integration/test_audit_numerics.py", "tests/integration/test_pipeline_tables.py",
         "tests/property/test_audit.py", "tests/property/test_identity.py"],
    ),
    "audit": (
        ["icp_pipeline/audit.py"],
        ["tests/integration/test_audit_numerics.py", "tests/integration/test_job_integrity.py",
         "tests/integration/test_jobdir.py", "tests/integration/test_received_folder.py",
         "tests/integration/test_reference_runs.py", "tests/integration/test_replay_defaults.py",
         "tests/integration/test_job_limits.py", "tests/property/test_audit.py"],
    ),
    "sim-config": (
        ["icp_pipeline/sim/config.py"],
        ["tests/unit/test_config.py", "tests/unit/test_crowd.py",
         "tests/unit/test_crowd_frame.py", "tests/unit/test_scenario.py",
         "tests/integration/test_methods.py", "tests/integration/test_fallback.py",
         "tests/integration/test_pipeline_tables.py", "tests/property/test_plumbing.py"],
    ),
}  # fmt: skip

# mutmut's exit codes (mutmut.stats.status_by_exit_code), grouped for the score
KILLED = {"killed", "timeout", "caught by type check"}
COUNTED = KILLED | {"survived", "no tests", "suspicious", "segfault"}


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def group_pyproject(text: str, only_mutate: list[str], tests: list[str]) -> str:
    """pyproject.toml's text with its [tool.mutmut] table replaced by the shared settings plus
    the group's files and tests."""
    settings = dict(tomllib.loads(text)["tool"]["mutmut"])
    settings["only_mutate"] = only_mutate
    settings["pytest_add_cli_args_test_selection"] = tests
    table = "[tool.mutmut]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in settings.items())
    pattern = re.compile(r"^\[tool\.mutmut\]\n(?:(?!\[).*\n|\n)*", re.MULTILINE)
    if not pattern.search(text):
        raise SystemExit("pyproject.toml has no [tool.mutmut] table")
    return pattern.sub(lambda _: table + "\n", text, count=1)


def results(copy: Path) -> dict[str, dict[str, str]]:
    """{source file: {mutant name: status}} from the copy's mutmut state (mutants/**/*.meta)."""
    from mutmut.stats import status_by_exit_code

    found = {}
    for meta in sorted((copy / "mutants").rglob("*.py.meta")):
        source = meta.relative_to(copy / "mutants").as_posix().removesuffix(".meta")
        codes = json.loads(meta.read_text()).get("exit_code_by_key", {})
        if codes:
            found[source] = {name: status_by_exit_code[c] for name, c in sorted(codes.items())}
    return found


def run_group(
    name: str, work: Path, files: list[str] | None, max_children: int, debug: bool = False
) -> dict:
    patterns, tests = GROUPS[name]
    copy = make_copy(work / name)
    link_shared(copy)  # the tests run in copy/mutants: REPO_ROOT.parent is the copy
    tests = [t for t in tests if (copy / t).exists()]
    pyproject = copy / "pyproject.toml"
    text = group_pyproject(pyproject.read_text(), files or patterns, tests)
    if debug:  # mutmut prints every pytest run (large logs)
        text = text.replace("[tool.mutmut]\n", "[tool.mutmut]\ndebug = true\n", 1)
    pyproject.write_text(text)
    # on PYTHONPATH (copy_env) so that the tests' subprocesses run the mutants too; made before
    # mutmut starts, which would otherwise cache it as a folder that does not exist
    (copy / "mutants").mkdir()
    mutmut = Path(sys.executable).parent / "mutmut"
    cmd = [str(mutmut), "run", "--max-children", str(max_children)]
    tic = time.monotonic()
    log = work / f"{name}.log"
    with log.open("w") as f:
        proc = subprocess.run(cmd, cwd=copy, env=copy_env(copy / "mutants"), stdout=f,
                              stderr=subprocess.STDOUT)  # fmt: skip
    seconds = time.monotonic() - tic
    found = results(copy)
    return {
        "group": name,
        "files": files or patterns,
        "tests": tests,
        "exit_code": proc.returncode,
        "seconds": round(seconds),
        "log": str(log.relative_to(REPO)) if log.is_relative_to(REPO) else str(log),
        "by_module": {f: dict(Counter(m.values())) for f, m in found.items()},
        "not_killed": sorted(n for m in found.values() for n, s in m.items() if s not in KILLED),
    }


def score(counts: dict[str, int]) -> str:
    counted = sum(n for s, n in counts.items() if s in COUNTED)
    killed = sum(n for s, n in counts.items() if s in KILLED)
    return f"{100 * killed / counted:.0f} %" if counted else "-"


def markdown(groups: list[dict], hand: list | None) -> str:
    lines = [
        "# Mutation report",
        "",
        "Score = killed (timeouts included) / (killed + survived + no tests + suspicious);",
        "equivalent mutants are not yet subtracted (docs/testing.md lists them).",
        "",
        "| module | mutants | killed | survived | no tests | timeout | other | score |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for g in groups:
        for module, c in g["by_module"].items():
            other = sum(n for s, n in c.items() if s not in
                        {"killed", "survived", "no tests", "timeout"})  # fmt: skip
            lines.append(
                f"| {module} | {sum(c.values())} | {c.get('killed', 0)} | "
                f"{c.get('survived', 0)} | {c.get('no tests', 0)} | {c.get('timeout', 0)} | "
                f"{other} | {score(c)} |"
            )
    for g in groups:
        lines += ["", f"## {g['group']}: mutmut exit {g['exit_code']}, {g['seconds']} s",
                  "", f"files: {', '.join(g['files'])}", "",
                  f"tests: {', '.join(g['tests'])}", "", f"log: {g['log']}", "",
                  f"not killed ({len(g['not_killed'])}):", ""]  # fmt: skip
        lines += [f"- `{m}`" for m in g["not_killed"]]
    if hand is not None:
        lines += ["", hand_mutations.markdown(hand)]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="*", help=f"of {', '.join(GROUPS)} (default: all)")
    parser.add_argument("--files", nargs="*", help="only these files of the group (globs)")
    parser.add_argument("--no-hand", action="store_true", help="skip the hand mutations")
    parser.add_argument("--hand-only", action="store_true", help="only the hand mutations")
    parser.add_argument("--max-children", type=int, default=2, help="mutmut's workers")
    parser.add_argument("--debug", action="store_true", help="mutmut's debug output in the logs")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "mutation")
    args = parser.parse_args(argv)
    unknown = set(args.groups) - set(GROUPS)
    if unknown:
        parser.error(f"unknown group(s) {sorted(unknown)}; groups: {', '.join(GROUPS)}")
    if args.files and len(args.groups) != 1:
        parser.error("--files needs exactly one group")
    args.out.mkdir(parents=True, exist_ok=True)
    groups = []
    if not args.hand_only:
        for name in args.groups or list(GROUPS):
            print(f"mutmut: {name} ...", flush=True)
            groups.append(run_group(name, args.out, args.files, args.max_children, args.debug))
            print(f"mutmut: {name}: {groups[-1]['by_module']}", flush=True)
            if groups[-1]["exit_code"] != 0:
                tail = (args.out / f"{name}.log").read_text().splitlines()[-15:]
                print("\n".join(tail), file=sys.stderr)
                print(f"mutmut failed on {name} (exit {groups[-1]['exit_code']})", file=sys.stderr)
    hand = None
    if not args.no_hand:
        hand = hand_mutations.run(args.out / "hand", log=lambda s: print(s, flush=True))
    report = {"groups": groups, "hand": None if hand is None else [vars(o) for o in hand]}
    (args.out / "report.json").write_text(json.dumps(report, indent=1))
    (args.out / "report.md").write_text(markdown(groups, hand))
    print(f"report: {args.out / 'report.md'}")
    return 1 if any(g["exit_code"] != 0 for g in groups) else 0


if __name__ == "__main__":
    sys.exit(main())
