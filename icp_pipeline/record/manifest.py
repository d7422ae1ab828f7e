"""Provenance and the job folder's manifest.

Each case's provenance (``provenance/NNNNN.json``, written by the run that computed the case and
never by another) records the running code: git commit and dirty flag (with a hash of the
uncommitted changes), the SHA-256 of the package's content (``content_sha256``: its modules, its
configs and its checkpoints, in a checkout or an installed wheel alike), package versions,
Python, platform, host, the SHA-256 of every file the configuration names (checkpoints), and
when the case ran. The manifest aggregates them — which
cases each commit, dirty state and package version computed — beside the identity hash, the
seeds and the SHA-256 of every artefact; it is rebuilt from the folder's contents by every run,
so it never attributes old results to the code of a later run.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import subprocess
import sys
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path

from icp_pipeline import numerics
from icp_pipeline.job import JobSpec
from icp_pipeline.jobdir import (
    LOCKS,
    JobFolder,
    JobFolderError,
    file_sha256,
    write_json,
)

__all__ = [
    "MixedNumericsError",
    "MixedVersionsError",
    "aggregate",
    "artefacts",
    "case_provenance",
    "check_numerics",
    "check_versions",
    "content_sha256",
    "file_sha256",
    "manifest_problems",
    "running_provenance",
    "version_fields",
    "write_manifest",
]

PACKAGES = (
    "icp_pipeline",
    "numpy",
    "numba",
    "torch",
    "osqp",
    "cvxpy",
    "scipy",
    "pandas",
    "pyarrow",
    "mcap",
    "rerun-sdk",
    "hydra-core",
    "omegaconf",
)
MANIFEST = "manifest.json"
# Version fields whose difference refuses a resume (without allow_mixed_versions): the commit,
# the package's content and every package; the dirty flag, the uncommitted changes and Python
# are only reported. A case recorded before contents were hashed has no content to compare.
REFUSING = ("commit", "content")
PACKAGE = Path(__file__).resolve().parents[1]  # the icp_pipeline package that runs
CHECKPOINTS = Path("predict") / "checkpoints"  # inside the package: its shipped checkpoints


class MixedVersionsError(JobFolderError):
    """A resume under another code or package version than the one that computed the cases."""


class MixedNumericsError(JobFolderError):
    """A process whose effective numerics break the contract (``numerics.breaches``)."""


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def artefacts(job_dir: Path) -> list[Path]:
    """Every file of the job folder the manifest vouches for (all but itself, temporaries, the
    job log and the locks)."""
    return sorted(
        p
        for p in job_dir.rglob("*")
        if p.is_file()
        and p.name != MANIFEST
        and not p.name.endswith(".tmp")
        and p.suffix != ".log"  # the job log grows with every run
        and ".hydra" not in p.parts
        and LOCKS not in p.relative_to(job_dir).parts
    )


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(root), *args],
            capture_output=True,
            timeout=30,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.decode(errors="replace")


# What a run's results can depend on in the checkout: the package, its configs and its
# requirements. Documentation (docs/results is rewritten by `make results` while it runs),
# notebooks and tests are not counted as uncommitted changes of the code.
CODE_PATHS = ("icp_pipeline", "conf", "pyproject.toml")


def _git_state(root: Path | None = None) -> dict[str, object]:
    """Commit, dirty flag and a hash of the uncommitted changes of the source checkout the
    package runs from (``root``, default this package's checkout; all None when it is not one,
    e.g. an installed wheel). Dirty: a tracked file under ``CODE_PATHS`` changed, or an untracked
    one appeared there."""
    root = Path(__file__).resolve().parents[2] if root is None else Path(root).resolve()
    none = {"commit": None, "dirty": None, "changes_sha256": None}
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top.strip()).resolve() != root:
        return none
    commit = _git(root, "rev-parse", "HEAD")
    diff = _git(root, "diff", "HEAD", "--binary", "--", *CODE_PATHS)
    untracked = _git(root, "ls-files", "--others", "--exclude-standard", "--", *CODE_PATHS)
    if commit is None or diff is None or untracked is None:
        return none
    digest = hashlib.sha256(diff.encode())
    new_files = sorted(line for line in untracked.splitlines() if line)
    for name in new_files:
        digest.update(f"\0{name}\0".encode())
        with open(root / name, "rb") as f:
            digest.update(f.read())
    dirty = bool(diff) or bool(new_files)
    return {
        "commit": commit.strip(),
        "dirty": dirty,
        "changes_sha256": digest.hexdigest() if dirty else None,
    }


def config_dir() -> Path:
    """The configs this process composes: the checkout's conf/, or a wheel's icp_pipeline/conf."""
    from icp_pipeline.instantiate import CONFIG_PATH

    return PACKAGE / "conf" if CONFIG_PATH.startswith("pkg://") else Path(CONFIG_PATH)


def content_files(package: Path, conf: Path) -> dict[str, Path]:
    """The files whose content is the code's: ``icp_pipeline/**/*.py`` (byte code and the
    configs' own package left out), ``conf/**/*.yaml`` and the shipped checkpoints, by a name
    that is the same in a source checkout (conf/ beside the package) and in an installed wheel
    (conf/ inside it)."""
    package, conf = Path(package), Path(conf)
    found = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package).parts
        if "__pycache__" in parts or path.is_relative_to(conf):
            continue
        found[f"icp_pipeline/{'/'.join(parts)}"] = path
    for path in conf.rglob("*.yaml"):
        found[f"conf/{path.relative_to(conf).as_posix()}"] = path
    checkpoints = package / CHECKPOINTS
    for path in checkpoints.iterdir() if checkpoints.is_dir() else ():
        if path.is_file() and path.suffix not in (".py", ".pyc"):
            found[f"icp_pipeline/{CHECKPOINTS.as_posix()}/{path.name}"] = path
    return dict(sorted(found.items()))


def content_sha256(package: Path = PACKAGE, conf: Path | None = None) -> str:
    """SHA-256 of ``content_files`` (sorted names, each with its size and bytes): the code's
    content, whatever git knows of it. Not part of the job identity (a job's results are
    expected not to change with it; the audit re-executes to find out)."""
    digest = hashlib.sha256()
    for name, path in content_files(package, config_dir() if conf is None else conf).items():
        data = path.read_bytes()
        digest.update(f"{name}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def _named_files(identity, path: str = "") -> dict[str, str]:
    """Settings that name a file (replaced by its SHA-256 in the job identity), by key."""
    if isinstance(identity, dict):
        found = {}
        for key, value in identity.items():
            found.update(_named_files(value, f"{path}.{key}" if path else str(key)))
        return found
    if isinstance(identity, list):
        found = {}
        for i, value in enumerate(identity):
            found.update(_named_files(value, f"{path}[{i}]"))
        return found
    if isinstance(identity, str) and identity.startswith("sha256:"):
        return {path: identity.removeprefix("sha256:")}
    return {}


@functools.lru_cache(maxsize=1)
def running_provenance() -> dict:
    """The running process's code and environment (computed once per process)."""
    return {
        "code": {**_git_state(), "content_sha256": content_sha256()},
        "packages": numerics.package_versions(PACKAGES),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "host": platform.node(),
        "numerics": numerics.effective(),
    }


def check_numerics(running: dict, allowed: bool) -> list[str]:
    """The running process's contract breaches (``numerics.breaches``); refused
    (MixedNumericsError) unless ``allowed``, when they are returned to be kept per case."""
    found = numerics.breaches(running["numerics"])
    if found and not allowed:
        raise MixedNumericsError(
            "this process breaks the numerics contract, so its results would not be comparable "
            f"bit for bit ({'; '.join(found)}). Start it afresh through icp_pipeline (python -m "
            "icp_pipeline, or import icp_pipeline before numpy), or pass "
            "allow_mixed_numerics=true to write anyway (each case records its breaches)"
        )
    return found


def case_provenance(spec: JobSpec, started: str, breaches: list[str] = ()) -> dict:
    """The provenance of a case of ``spec`` computed now by this process (its files' hashes
    are added when it is written); ``breaches`` of the numerics contract it was allowed."""
    return {
        **running_provenance(),
        "numerics_breaches": list(breaches),
        "job_hash": spec.job_hash,
        "checkpoints": _named_files(spec.identity),
        "pid": os.getpid(),
        "started": started,
        "finished": now(),
    }


def version_fields(record: dict) -> dict[str, object]:
    """The versions of a provenance record, flat by name: commit, dirty, changes (the hash of
    the uncommitted changes), content (the package's content hash; only in records that have
    it), python and each package."""
    code = record.get("code") if isinstance(record.get("code"), dict) else {}
    packages = record.get("packages") if isinstance(record.get("packages"), dict) else {}
    content = {"content": code["content_sha256"]} if "content_sha256" in code else {}
    return {
        "commit": code.get("commit"),
        "dirty": code.get("dirty"),
        "changes": code.get("changes_sha256"),
        **content,
        "python": record.get("python"),
        **packages,
    }


def _cases_text(cases: list[int]) -> str:
    shown = ", ".join(str(k) for k in cases[:8])
    return f"case{'s' if len(cases) > 1 else ''} {shown}{', ...' if len(cases) > 8 else ''}"


def version_differences(
    recorded: dict[int, dict], running: dict, fields: tuple[str, ...] | None = None
) -> list[str]:
    """One line per version field (``fields``, default every one) where a recorded case
    differs from the running process: 'name: recorded X (cases ...), running Y'."""
    now_fields = version_fields(running)
    by_field: dict[str, dict[object, list[int]]] = {}
    for case, record in sorted(recorded.items()):
        for name, value in version_fields(record).items():
            if (fields is None or name in fields) and value != now_fields.get(name):
                by_field.setdefault(name, {}).setdefault(value, []).append(case)
    for name in now_fields:
        if fields is not None and name not in fields:
            continue
        for case, record in sorted(recorded.items()):  # a package the recorded run lacked
            if name not in version_fields(record) and now_fields[name] is not None:
                by_field.setdefault(name, {}).setdefault(None, []).append(case)
    lines = []
    for name, values in by_field.items():
        shown = "; ".join(f"{value!r} ({_cases_text(cases)})" for value, cases in values.items())
        lines.append(f"{name}: recorded {shown}, running {now_fields.get(name)!r}")
    return lines


def check_versions(
    folder: JobFolder, running: dict, allowed: bool, replaced: Iterable[int] = ()
) -> None:
    """Refuse (MixedVersionsError) to add cases to a folder whose finished cases were computed
    under another commit, code content or package version, unless ``allowed``; cases in
    ``replaced`` (about to be computed again, e.g. with overwrite) do not count, nor the
    content of a case recorded before contents were hashed (its commit still does)."""
    recorded = {}
    for case in sorted(set(folder.stored_cases()) - set(replaced)):
        try:
            recorded[case] = folder.read_provenance(case)
        except JobFolderError:
            continue  # an unreadable provenance: that case is computed again
    refusing = (*(f for f in REFUSING if f != "content"), *(running.get("packages") or {}))
    hashed = {k: r for k, r in recorded.items() if version_fields(r).get("content") is not None}
    lines = version_differences(recorded, running, refusing)
    lines += version_differences(hashed, running, ("content",))
    if lines and not allowed:
        raise MixedVersionsError(
            f"{folder.root}: its cases were computed by another code version than this one "
            f"({'; '.join(lines)}). Resume it under the recorded version, choose another "
            "folder (name=...), or pass allow_mixed_versions=true to add cases anyway (each "
            "case keeps the version that computed it, in provenance/ and manifest.json)"
        )


def aggregate(records: dict[int, dict]) -> dict:
    """The manifest's view of the cases' provenance: per version field, which cases each value
    computed; the fields with more than one value; a short record per case."""
    versions: dict[str, dict[str, list[int]]] = {}
    for case, record in sorted(records.items()):
        for name, value in version_fields(record).items():
            versions.setdefault(name, {}).setdefault(str(value), []).append(case)
    return {
        "versions": versions,
        "mixed": sorted(name for name, values in versions.items() if len(values) > 1),
        "cases": {
            str(case): {
                "commit": version_fields(record)["commit"],
                "dirty": version_fields(record)["dirty"],
                "host": record.get("host"),
                "started": record.get("started"),
                "finished": record.get("finished"),
            }
            for case, record in sorted(records.items())
        },
    }


def write_manifest(spec: JobSpec, folder: JobFolder) -> dict:
    """Write manifest.json for the folder's current contents (atomically; call it holding the
    folder's lock) and return it.

    It describes the folder, whatever this run asked for: ``cases`` and ``case_seeds`` every
    finished case the folder holds, ``configured_cases`` the folder's ``cases`` (config.yaml:
    the largest any run asked for), ``run`` what the run that wrote it asked for (``cases``,
    its shard's ``case_ids``) and the finished cases among them it ``reported``. Lowering
    ``cases`` never makes it inconsistent (``manifest_problems``)."""
    job_dir = folder.root
    records = {}
    for case in folder.finished_cases():
        try:
            records[case] = folder.read_provenance(case)
        except JobFolderError:  # damaged since: left out (and named by the merge)
            continue
    try:
        stored = folder.stored_spec() or spec
    except JobFolderError:
        stored = spec
    manifest = {
        "config_hash": spec.job_hash,
        "base_seed": spec.seed,
        "case_seeds": {str(k): [spec.seed, k] for k in sorted(records)},
        "cases": sorted(records),
        "configured_cases": max(stored.cases, spec.cases),
        "run": {
            "cases": spec.cases,
            "case_ids": list(spec.case_ids),
            "reported": [k for k in spec.case_ids if k in records],
        },
        "provenance": aggregate(records),
        "written": now(),
        "written_by": running_provenance(),
        "artefacts": {
            p.relative_to(job_dir).as_posix(): file_sha256(p) for p in artefacts(job_dir)
        },
    }
    try:
        write_json(manifest, folder.manifest)
    except OSError as err:
        raise JobFolderError(f"{folder.manifest}: cannot write ({err})") from None
    return manifest


def _case_list(value) -> bool:
    return (
        isinstance(value, list)
        and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in value)
        and value == sorted(set(value))
    )


def manifest_problems(
    folder: JobFolder, manifest: dict | None = None, finished: Iterable[int] | None = None
) -> list[str]:
    """Why the manifest (``manifest``, default the folder's manifest.json) does not describe the
    folder (empty: it does), one line per finding naming the manifest and the field: ``cases``
    not the folder's finished cases (``finished``, default ``folder.finished_cases()``),
    ``case_seeds`` not one [base_seed, k] per listed case, ``base_seed`` not config.yaml's seed,
    ``configured_cases`` not config.yaml's ``cases`` or below a listed case (or a case outside
    the folder's shard), ``run`` reporting a case it did not ask for or the folder does not
    hold, the provenance summary's cases not the listed ones. Fields a manifest written before
    they existed lacks (``configured_cases``, ``run``) are not required. The hashes of the
    artefacts and the summary's content are the audit's ``check_manifest``."""
    path = folder.manifest
    if manifest is None:
        try:
            manifest = json.loads(path.read_text())
        except FileNotFoundError:
            return [f"{path}: missing"]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            return [f"{path}: not readable JSON ({err})"]
    if not isinstance(manifest, dict):
        return [f"{path}: not a JSON object"]
    try:
        spec = folder.stored_spec()
    except JobFolderError as err:
        return [str(err)]
    problems = []

    def problem(text: str) -> None:
        problems.append(f"{path}: {text}")

    cases = manifest.get("cases")
    if not _case_list(cases):
        problem(f"'cases' = {cases!r} is not a sorted list of distinct case numbers")
        return problems
    held = sorted(folder.finished_cases() if finished is None else finished)
    if cases != held:
        problem(f"'cases' lists {_cases_text(cases) if cases else 'no case'}, the folder's "
                f"finished cases are {_cases_text(held) if held else 'none'}")  # fmt: skip
    seed = manifest.get("base_seed")
    if spec is not None and seed != spec.seed:
        problem(f"'base_seed' = {seed!r}, config.yaml's seed is {spec.seed!r}")
    seeds = manifest.get("case_seeds")
    if not isinstance(seeds, dict):
        problem(f"'case_seeds' = {seeds!r} is not a mapping of case to seeds")
    else:
        listed = sorted(int(k) if str(k).isdigit() else -1 for k in seeds)
        if listed != cases:
            problem(f"'case_seeds' covers {_cases_text(listed) if listed else 'no case'}, "
                    f"'cases' lists {_cases_text(cases) if cases else 'no case'}")  # fmt: skip
        for key, value in sorted(seeds.items()):
            if str(key).isdigit() and value != [seed, int(key)]:
                problem(f"'case_seeds'[{key!r}] = {value!r}, not [base_seed, case] = "
                        f"{[seed, int(key)]!r}")  # fmt: skip
    configured = manifest.get("configured_cases", None)
    if "configured_cases" in manifest:
        if spec is not None and configured != spec.cases:
            problem(f"'configured_cases' = {configured!r}, config.yaml's cases is {spec.cases!r}")
        if isinstance(configured, int) and cases and cases[-1] >= configured:
            problem(f"'configured_cases' = {configured!r}, but it lists case {cases[-1]}")
    if spec is not None:
        shard = spec.config["shard"]
        outside = [k for k in cases if k % shard["count"] != shard["index"]]
        if outside:
            problem(f"'cases' lists {_cases_text(outside)} outside the folder's shard "
                    f"({shard['index']} of {shard['count']})")  # fmt: skip
    run = manifest.get("run")
    if "run" in manifest:
        reported = run.get("reported") if isinstance(run, dict) else None
        asked = run.get("case_ids") if isinstance(run, dict) else None
        if not (_case_list(reported) and _case_list(asked)):
            problem(f"'run' = {run!r} does not list the cases it asked for and reported")
        else:
            extra = sorted((set(reported) - set(asked)) | (set(reported) - set(cases)))
            if extra:
                problem(f"'run' reported {_cases_text(extra)}, which it did not ask for or the "
                        "folder does not hold")  # fmt: skip
    summary = manifest.get("provenance")
    summary_cases = summary.get("cases") if isinstance(summary, dict) else None
    if not isinstance(summary_cases, dict) or sorted(summary_cases) != sorted(map(str, cases)):
        problem("'provenance' does not summarise exactly the cases 'cases' lists")
    return problems
