"""`python -m icp_pipeline.audit JOB [--cases K] [--seed S]`: prove that a run reproduces.

Checks, reporting every finding by the file or case it concerns:

- the numerics each case recorded (``provenance/NNNNN.json``: ``numerics``,
  ``numerics_breaches``) against this process's (``numerics.differences``): when they differ
  beyond the numerics contract, or a case was computed under numerics that break it
  (``allow_mixed_numerics=true``), this is said first, naming the fields, and the re-executed
  cases are compared statistically (below) instead of bit for bit; a case with recorded
  breaches gets a warning line of its own;
- every artefact against the manifest's SHA-256 (none missing, none unlisted), the manifest's
  identity hash against config.yaml and its provenance summary against the per-case records;
- every case of the configuration finished: its provenance readable, every file it lists
  intact, the recordings the record group asks for present (a job with no finished case fails);
- the merged cases.parquet and steps.parquet equal to the per-case files they merge;
- the code and package versions recorded per case against the running ones (a difference is a
  warning naming the version, e.g. "commit", not a failure);
- a re-execution of the cases — all of them, or a random sample of K drawn with seed S — from the
  stored configuration and seeds. Where the numerics match, it is compared exactly with the
  stored row, steps and MCAP content (wall-clock timings excepted). Where they differ, the run
  is statistically equivalent when, for every metric column of cases.parquet (success,
  collision, timeout, nt, pl, itr, sd, cr, cr_tau*, min_dist and the counters behind them;
  timings excepted), the 95 % paired t-interval of the mean per-case difference
  (re-executed − stored) lies within ± that metric's tolerance, declared in
  icp_pipeline/audit_tolerances.yaml; the identity columns (configuration, case) must still be
  equal, steps and MCAP content are not compared. Cases whose numerics match count with their
  (exact, verified) zero differences; each must still reproduce bit for bit.

A received folder is data (README, "Auditing a folder you received"): before anything is built,
every path the audit reads is confined to the folder (a symbolic link leading out, a FIFO or
device, or a path a manifest or provenance lists outside the folder is a mismatch line and is
never opened) and every ``_target_`` of config.yaml is checked by name against the trusted ones
(``trust.TargetPolicy``: this package's components, plus ``--trust-target PATH`` or
``--trust-target MODULE.`` and the yamls of ``--searchpath DIR``); an untrusted one is refused
before it is imported. Started with ``python -m``, the audit first drops the current directory
from ``sys.path`` (``python -P`` or ``PYTHONSAFEPATH=1`` keeps it off from the start).

Exit status:

  0  bit-exact: the numerics match the contract's and every re-executed case reproduces bit
     for bit, every artefact intact (warnings allowed);
  3  statistically equivalent: numerics differ beyond the contract (or breach it), every
     metric's interval lies within its tolerance, nothing is damaged or missing;
  1  differs or damaged: a mismatch where bit-exactness is expected, an interval outside its
     tolerance (or a metric without one), a damaged, missing or unlisted artefact;
  2  unusable input: a missing folder, an unreadable config.yaml (or one that is a link leading
     out of the folder) or tolerance file, an untrusted target, a bad argument, with a message
     naming the file, the key or the argument.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":
    # First, before anything that could import a target: `python -m` put the current
    # directory first on sys.path, where a received folder's modules would be found.
    _cwd = os.path.realpath(os.getcwd())
    sys.path[:] = [p for p in sys.path if p and os.path.realpath(p) != _cwd]

import argparse
import fnmatch
import functools
import json
import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd
import yaml

from icp_pipeline import numerics, trust
from icp_pipeline.instantiate import ConfigError, build_components
from icp_pipeline.job import JobSpec
from icp_pipeline.jobdir import (
    TABLES,
    JobFolder,
    JobFolderError,
    expected_logs,
    read_parquet,
    table_difference,
)
from icp_pipeline.limits import DEFAULTS as LIMITS
from icp_pipeline.limits import check_limits
from icp_pipeline.pipeline import run_case
from icp_pipeline.record.manifest import (
    aggregate,
    artefacts,
    file_sha256,
    manifest_problems,
    running_provenance,
    version_differences,
)
from icp_pipeline.record.mcap_log import McapRecorder, mcap_content_hash

TIMING_COLUMNS = ("wall_time", "plan_time_mean")
# Shipped as package data (pyproject: "*" = ["*.yaml"]); beside this module rather than in
# conf/, where every folder is a Hydra config group a job could select.
TOLERANCES = Path(__file__).with_name("audit_tolerances.yaml")
CONFIDENCE = 0.95
BIT_EXACT, DIFFERS, UNUSABLE, EQUIVALENT = 0, 1, 2, 3  # exit statuses (module docstring)


class AuditInputError(ValueError):
    """A job folder the audit cannot start on; the message names the file or argument."""


@dataclass(frozen=True)
class MetricInterval:
    """The paired comparison of one metric column over the re-executed cases.

    ``pairs``: cases where both values are defined (NaN marks an undefined metric, e.g. NT of
    a failed case), over which ``mean`` and the 95 % interval [``low``, ``high``] of the mean
    difference (re-executed − stored, the metric's unit) are taken (NaN below 2 pairs);
    ``one_sided``: cases where only one of the two is defined (shown; the change of
    definedness is itself a metric: success for NT/PL/ITR, n_intrusion for SD)."""

    metric: str
    tolerance: float | None
    pairs: int
    one_sided: int
    mean: float
    low: float
    high: float

    @property
    def verdict(self) -> str:
        """'within', 'outside', 'no tolerance', 'not tested' (fewer than 2 pairs, none beyond
        the tolerance) or 'undefined' (in every case, on both sides)."""
        if self.tolerance is None:
            return "no tolerance"
        if self.pairs == 0 and self.one_sided == 0:
            return "undefined"
        if self.pairs < 2:
            return "outside" if abs(self.mean) > self.tolerance else "not tested"
        inside = -self.tolerance <= self.low and self.high <= self.tolerance
        return "within" if inside else "outside"


@dataclass
class AuditReport:
    """What was checked, every mismatch (``problems``: the audit fails) and every version
    difference (``warnings``: reported only). ``numerics``: the contract fields in which the
    recorded numerics differ from this process's, one line each naming the cases;
    ``statistical``: the audit compares statistically (numerics differ or were breached);
    ``intervals`` then holds one comparison per metric and ``identical`` the re-executed cases
    that reproduced bit for bit all the same."""

    job_dir: Path
    checked_files: int = 0
    finished_cases: list[int] = field(default_factory=list)
    expected_cases: int = 0
    checked_cases: list[int] = field(default_factory=list)
    sample: str = "all"
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    numerics: list[str] = field(default_factory=list)
    numerics_fields: list[str] = field(default_factory=list)
    breached_cases: list[int] = field(default_factory=list)
    statistical: bool = False
    intervals: list[MetricInterval] = field(default_factory=list)
    identical: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def status(self) -> int:
        """The exit status: BIT_EXACT, EQUIVALENT or DIFFERS (module docstring)."""
        if self.problems:
            return DIFFERS
        return EQUIVALENT if self.statistical else BIT_EXACT

    def numerics_reason(self) -> str:
        """'numerics differ: blas, glibc; contract breached in case 3', or ''."""
        parts = []
        if self.numerics_fields:
            parts.append(f"numerics differ: {', '.join(self.numerics_fields)}")
        if self.breached_cases:
            parts.append(f"numerics contract breached in {_cases_text(self.breached_cases)}")
        return "; ".join(parts)

    def render(self) -> str:
        lines = [f"job folder: {self.job_dir}"]
        lines += self.render_numerics()
        lines += [
            f"artefacts checked against the manifest: {self.checked_files}",
            f"cases finished: {len(self.finished_cases)} of {self.expected_cases}",
            f"cases re-executed ({self.sample}): {len(self.checked_cases)} {self.checked_cases}",
        ]
        lines += [f"WARNING: {w}" for w in self.warnings]
        lines += [f"MISMATCH: {p}" for p in self.problems]
        if self.statistical and self.intervals:
            lines += render_intervals(self.intervals, len(self.checked_cases))
        lines.append(self.final_line())
        return "\n".join(lines)

    def render_numerics(self) -> list[str]:
        """The numerics finding, said before every other: the differing contract fields and
        the cases computed under breached numerics (each also a warning)."""
        if not self.statistical:
            return []
        how = "the re-executed cases are compared statistically, not bit for bit"
        if self.numerics:
            lines = [f"NUMERICS: numerics differ beyond the contract ({how}):"]
            lines += [f"  {line}" for line in self.numerics]
        else:
            lines = [f"NUMERICS: numerics breach the contract ({how}):"]
        if self.breached_cases:
            lines.append(f"  contract breached when computed: {_cases_text(self.breached_cases)}")
        return lines

    def final_line(self) -> str:
        if self.problems:
            outside = [i.metric for i in self.intervals if i.verdict in ("outside", "no tolerance")]
            named = f"; metric(s) outside their tolerance: {', '.join(outside)}" if outside else ""
            reason = f" ({self.numerics_reason()})" if self.statistical else ""
            return f"audit FAILED: {len(self.problems)} problem(s){named}{reason}"
        warned = f"{len(self.warnings)} warning(s) above" if self.warnings else ""
        if not self.statistical:
            return "audit passed: the run reproduces bit for bit" + (
                f" ({warned})" if warned else ""
            )
        same = f"{len(self.identical)} of {len(self.checked_cases)} re-executed cases identical"
        return (
            f"audit passed: statistically equivalent ({self.numerics_reason()}; {same} bit for "
            f"bit{'; ' + warned if warned else ''})"
        )


def _cases_text(cases: list[int]) -> str:
    shown = ", ".join(str(k) for k in cases[:8])
    return f"case{'s' if len(cases) > 1 else ''} {shown}{', ...' if len(cases) > 8 else ''}"


def render_intervals(intervals: list[MetricInterval], cases: int) -> list[str]:
    """The per-metric comparison as a small table (one line per metric, the metric's unit)."""
    lines = [
        f"statistical comparison over {cases} re-executed case(s): mean difference "
        f"re-executed − stored with its {CONFIDENCE * 100:g} % paired t-interval",
        f"  {'metric':<20} {'tolerance':>9} {'pairs':>5} {'mean':>10}  {'interval':<22} verdict",
    ]
    for i in intervals:
        tol = "-" if i.tolerance is None else f"±{i.tolerance:g}"
        mean = "-" if math.isnan(i.mean) else f"{i.mean:+.3g}"
        span = "-" if math.isnan(i.low) else f"[{i.low:+.3g}, {i.high:+.3g}]"
        verdict = i.verdict + (f" ({i.one_sided} one-sided)" if i.one_sided else "")
        lines.append(f"  {i.metric:<20} {tol:>9} {i.pairs:>5} {mean:>10}  {span:<22} {verdict}")
    return lines


# --------------------------------------------------------------------------- loading


class Confinement:
    """Every path the audit reads from a job folder, confined to it: no entry of the folder may
    be a symbolic link leading out of it or anything but a file or folder (a FIFO, socket or
    device), and a path that the manifest or a case's provenance lists must name a file inside
    (relative, without '..', resolving inside). Each violation is a mismatch line (a damaged or
    forged folder: exit 1) and the path is never opened; a case with such a file is not checked
    further (``tainted``)."""

    def __init__(self, root: Path, report: AuditReport) -> None:
        self.given = Path(root)
        self.root = self.given.resolve()
        self.report = report
        self.blocked: set[str] = set()  # relative names never to be read
        self.tainted: set[int] = set()  # cases with a file outside or blocked
        for folder, subfolders, files in os.walk(self.root):  # links are not followed
            subfolders.sort()
            for name in sorted([*subfolders, *files]):
                path = Path(folder) / name
                if path.is_symlink():
                    if not self._inside(path):
                        self._block(path, f"a symbolic link leading out of the job folder (to "
                                    f"{os.readlink(path)}): not read")  # fmt: skip
                elif not (path.is_dir() or path.is_file()):
                    self._block(path, "not a file or folder (a FIFO, socket or device): not read")

    def _inside(self, path: Path) -> bool:
        try:
            real = Path(os.path.realpath(path))
        except (OSError, ValueError):  # an embedded NUL, a name too long: not a file inside
            return False
        return real == self.root or self.root in real.parents

    def _block(self, path: Path, why: str) -> None:
        name = path.relative_to(self.root).as_posix()
        self.blocked.add(name)
        self.report.problems.append(f"{name}: {why}")

    def _is_blocked(self, name: str) -> bool:
        return any(name == b or name.startswith(b + "/") for b in self.blocked)

    def outside(self, name: str) -> bool:
        """Whether a listed ``name`` leads out of the folder (absolute, '..', resolving out)."""
        pure = PurePosixPath(name)
        if not name or "\\" in name or pure.is_absolute() or ".." in pure.parts:
            return True
        return not self._inside(self.root / pure)

    def unusable(self, name: str) -> str | None:
        """Why the system cannot even look ``name`` up in the folder (a name too long), or None
        (a missing file is reported where it is expected)."""
        try:
            os.lstat(self.root / name)
        except (FileNotFoundError, NotADirectoryError):
            return None
        except (OSError, ValueError) as err:
            return err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        return None

    def readable(self, path: Path) -> bool:
        """Whether the audit may open ``path`` (under the folder as given)."""
        try:
            name = Path(path).relative_to(self.given).as_posix()
        except ValueError:
            return False
        return not (self._is_blocked(name) or self.outside(name) or self.unusable(name))

    def listed(self, owner: str, names: Iterable[str]) -> bool:
        """Check the names a file ``owner`` lists: each leading out of the folder (or that
        cannot be looked up) is a mismatch line; True when all may be read."""
        ok = True
        for name in names:
            shown = repr(name if len(name) <= 120 else f"{name[:80]}...{name[-20:]}")
            if self.outside(name):
                self.report.problems.append(
                    f"{owner}: lists {shown}, a path outside the job folder (not read)"
                )
                ok = False
            elif self.unusable(name):
                self.report.problems.append(
                    f"{owner}: lists {shown}, not a usable path ({self.unusable(name)}; not read)"
                )
                ok = False
            elif self._is_blocked(name):
                ok = False  # its own line says why
        return ok

    def check_cases(self, folder: JobFolder, cases: Iterable[int], logs: tuple[str, ...]) -> None:
        """Taint every case whose provenance, tables or recordings, or a file its provenance
        lists, may not be read."""
        for case in cases:
            own = [folder.provenance_file(case), *(folder.case_file(t, case) for t in TABLES)]
            own += [folder.log_file(case, suffix) for suffix in logs]
            if not all(self.readable(p) for p in own):
                self.tainted.add(case)
                continue
            try:
                record = folder.read_provenance(case)
            except JobFolderError:
                continue  # reported with the case
            owner = folder.relative(folder.provenance_file(case))
            if not self.listed(owner, record["artefacts"]):
                self.tainted.add(case)


def _job_folder(job_dir: Path) -> JobFolder:
    if not job_dir.exists():
        raise AuditInputError(f"JOB: {job_dir} does not exist")
    if not job_dir.is_dir():
        raise AuditInputError(f"JOB: {job_dir} is not a folder")
    return JobFolder(job_dir)


def load_spec(folder: JobFolder, guard: Confinement, policy: trust.TargetPolicy) -> JobSpec:
    """The folder's stored spec, once config.yaml is confined to the folder and every target
    it names is trusted (``trust.check_config``: by name, nothing imported or built);
    AuditInputError naming the file and key otherwise."""
    config = folder.config
    if not config.is_file() and not config.is_symlink():
        raise AuditInputError(
            f"JOB: {folder.root} is not a job folder of icp_pipeline (no config.yaml)"
        )
    if not guard.readable(config):
        raise AuditInputError(
            f"{config}: a symbolic link leading out of the job folder, or not a file: not read"
        )
    try:
        stored = yaml.safe_load(config.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        reason = " ".join(str(err).split())
        raise AuditInputError(f"{config}: not readable YAML ({reason})") from None
    try:
        trust.check_config(stored, policy)
    except trust.UntrustedTarget as err:
        raise AuditInputError(f"{config}: {err}") from None
    try:
        spec = folder.stored_spec()
    except JobFolderError as err:
        raise AuditInputError(str(err)) from None
    if spec is None:
        raise AuditInputError(
            f"JOB: {folder.root} is not a job folder of icp_pipeline (no config.yaml)"
        )
    try:  # this machine's bounds, not the ones a received config.yaml may have raised
        check_limits({**spec.config, "limits": dict(LIMITS)})
    except ConfigError as err:
        raise AuditInputError(
            f"{config}: {err} (the audit applies this machine's default limits, not the folder's)"
        ) from None
    return spec


def build(folder: JobFolder, spec: JobSpec):
    """The components of ``spec`` (under the trust policy in force); AuditInputError naming
    the file and key when they cannot be built."""
    try:
        return build_components(spec)
    except ConfigError as err:
        raise AuditInputError(f"{folder.config}: {err}") from None


def load(job_dir: Path, policy: trust.TargetPolicy | None = None):
    """(folder, spec, components) of a job folder under ``policy`` (default: this package's
    targets only); AuditInputError naming the file when it cannot be used."""
    policy = trust.package_policy() if policy is None else policy
    with trust.enforcing(policy):
        folder = _job_folder(Path(job_dir))
        guard = Confinement(folder.root, AuditReport(folder.root))
        spec = load_spec(folder, guard, policy)
        return folder, spec, build(folder, spec)


def _read_table(folder: JobFolder, path: Path) -> pd.DataFrame:
    """``read_parquet``, any failure a JobFolderError naming the file (a flipped byte in the
    pandas metadata fails after pyarrow read the file, as a UnicodeDecodeError)."""
    try:
        return read_parquet(path)
    except JobFolderError:
        raise
    except Exception as err:
        raise JobFolderError(
            f"{folder.relative(path)}: not a readable parquet table ({type(err).__name__}: "
            f"{' '.join(str(err).split())})"
        ) from None


# --------------------------------------------------------------------------- folder checks


def check_manifest(
    folder: JobFolder, spec: JobSpec, finished: list[int], report, guard: Confinement
) -> None:
    """The manifest's hashes against the files, its identity and provenance summary against
    config.yaml and the per-case records (only files inside the folder are read)."""
    job_dir, path = folder.root, folder.manifest
    if not guard.readable(path):
        return  # the link's own line says why
    if not path.is_file():
        report.problems.append(f"{path}: missing")
        return
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        report.problems.append(f"{path}: not readable JSON ({err})")
        return
    listed = manifest.get("artefacts") if isinstance(manifest, dict) else None
    if not isinstance(listed, dict) or not all(isinstance(v, str) for v in listed.values()):
        report.problems.append(f"{path}: not a manifest of icp_pipeline (no 'artefacts' list)")
        return
    if manifest.get("config_hash") != spec.job_hash:
        report.problems.append(
            f"{path}: config hash {manifest.get('config_hash')!r} does not match config.yaml "
            f"({spec.job_hash!r})"
        )
    guard.listed(folder.relative(path), listed)
    listed = {k: v for k, v in listed.items() if guard.readable(job_dir / k)}
    present = {p.relative_to(job_dir).as_posix() for p in artefacts(job_dir)}
    present = {name for name in present if guard.readable(job_dir / name)}
    for name in sorted(set(listed) - present):
        report.problems.append(f"{name}: listed in the manifest but missing")
    for name in sorted(present - set(listed)):
        report.problems.append(f"{name}: present but not in the manifest")
    for name in sorted(set(listed) & present):
        report.checked_files += 1
        if file_sha256(job_dir / name) != listed[name]:
            report.problems.append(f"{name}: SHA-256 differs from the manifest")
    records = {}
    for case in finished:
        try:
            records[case] = folder.read_provenance(case)
        except JobFolderError:
            continue  # reported with the case
    summary = json.loads(json.dumps(aggregate(records)))
    if manifest.get("provenance") != summary:
        report.problems.append(
            f"{path}: its provenance summary differs from the per-case records in provenance/"
        )
    # its own consistency: the cases and seeds it lists are the folder's finished ones
    report.problems.extend(manifest_problems(folder, manifest, finished))


def check_cases(
    folder: JobFolder, spec: JobSpec, report: AuditReport, guard: Confinement
) -> list[int]:
    """Every case of the configuration (and any other the folder holds) finished with every
    file it lists intact and the recordings the record group asks for; returns the cases whose
    tables are intact (those the merged tables hold). A case with a file outside the folder
    (``guard``) is not finished, and none of its files is read."""
    logs = expected_logs(spec)
    cases = sorted(set(spec.case_ids) | set(folder.stored_cases()))
    report.expected_cases = len(cases)
    guard.check_cases(folder, cases, logs)
    for case in cases:
        if case in guard.tainted:
            continue  # its files' lines say why
        problems = folder.case_problems(case, logs, every_file=True)
        if problems:
            report.problems.extend(p if p.startswith("case ") else f"case {case}: {p}"
                                   for p in problems)  # fmt: skip
        else:
            report.finished_cases.append(case)
    merged = [k for k in cases if k not in guard.tainted and folder.finished(k)]
    if not merged:
        report.problems.append(f"{folder.root}: no finished case: nothing was computed here")
    return merged


def check_merged(
    folder: JobFolder, finished: list[int], report: AuditReport, guard: Confinement
) -> None:
    """cases.parquet and steps.parquet equal the concatenation of the finished cases' files (a
    table that cannot be read is a mismatch naming it)."""
    for table in TABLES:
        if not guard.readable(folder.merged(table)):
            continue  # the link's own line says why
        try:
            merged = _read_table(folder, folder.merged(table))
            parts = [_read_table(folder, folder.case_file(table, k)) for k in finished]
        except JobFolderError as err:
            report.problems.append(str(err))
            continue
        expected = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
        if not merged.equals(expected):
            report.problems.append(
                f"{folder.relative(folder.merged(table))}: {table_difference(merged, expected)}"
            )


def check_versions(folder: JobFolder, finished: list[int], report: AuditReport) -> None:
    """Warn of every recorded version (commit, dirty flag, changes, Python, each package)
    that differs from the running one."""
    records = {}
    for case in finished:
        try:
            records[case] = folder.read_provenance(case)
        except JobFolderError:
            continue
    for line in version_differences(records, running_provenance()):
        report.warnings.append(f"{line} (results may differ; the re-execution decides)")


# --------------------------------------------------------------------------- numerics


def recorded_breaches(record: dict) -> list[str]:
    """The contract breaches of a case's provenance: those it recorded (``numerics_breaches``,
    kept under ``allow_mixed_numerics=true``) and any its recorded numerics show."""
    kept = record.get("numerics_breaches")
    found = [str(b) for b in kept] if isinstance(kept, list) else []
    if kept is not None and not isinstance(kept, list):
        found.append(f"numerics_breaches: not a list ({kept!r})")
    recorded = record.get("numerics")
    if isinstance(recorded, dict):
        try:
            found += [b for b in numerics.breaches(recorded) if b not in found]
        except (KeyError, TypeError, AttributeError):
            found.append("numerics: the record is malformed")
    return found


def check_numerics(folder: JobFolder, cases: list[int], report: AuditReport) -> set[int]:
    """The recorded numerics of ``cases`` against this process's: fills ``report.numerics``
    (each differing contract field with the cases it concerns), warns per case computed under
    breached numerics and of this process's own breaches, and sets ``report.statistical``.
    Returns the cases that cannot be expected to reproduce bit for bit. A case whose
    provenance is unreadable (reported with the case) is expected to."""
    current = running_provenance()["numerics"]
    own = numerics.breaches(current)
    if own:
        report.warnings.append(
            f"this process breaks the numerics contract ({'; '.join(own)}): start the audit "
            "afresh with python -m icp_pipeline.audit"
        )
    by_line: dict[str, list[int]] = {}
    differing = set()
    for case in cases:
        try:
            record = folder.read_provenance(case)
        except JobFolderError:
            continue
        lines = numerics.differences(record.get("numerics"), current)
        breached = recorded_breaches(record)
        for line in lines:
            by_line.setdefault(line, []).append(case)
        if breached:
            report.breached_cases.append(case)
            report.warnings.append(
                f"case {case}: computed under numerics that break the contract, so never "
                f"bit-exact: {'; '.join(breached)}"
            )
        if lines or breached:
            differing.add(case)
    report.numerics = [f"{line} ({_cases_text(found)})" for line, found in by_line.items()]
    report.numerics_fields = list(dict.fromkeys(line.split(":")[0] for line in by_line))
    report.statistical = bool(differing)
    return differing


def load_tolerances(path: Path = TOLERANCES) -> dict[str, float]:
    """Tolerance per metric column name or fnmatch pattern (the metric's unit), from ``path``;
    AuditInputError naming the file when it is missing or not such a mapping."""
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise AuditInputError(f"{path}: not a readable tolerance file ({err})") from None
    if not isinstance(data, dict) or not data:
        raise AuditInputError(f"{path}: not a mapping of metric to tolerance")
    tolerances = {}
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise AuditInputError(f"{path}: tolerance of {key!r} must be a number >= 0, got "
                                  f"{value!r}")  # fmt: skip
        tolerances[str(key)] = float(value)
    return tolerances


def tolerance_for(metric: str, tolerances: dict[str, float]) -> float | None:
    """The tolerance of column ``metric``: its own key, else the first pattern it matches."""
    if metric in tolerances:
        return tolerances[metric]
    for pattern, value in tolerances.items():
        if fnmatch.fnmatchcase(metric, pattern):
            return value
    return None


# --------------------------------------------------------------------------- re-execution


def _missing(v) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v))


def _same(a, b) -> bool:
    if _missing(a) or _missing(b):
        return _missing(a) and _missing(b)
    return bool(a == b)


def row_problems(case: int, stored: dict, fresh: dict) -> list[str]:
    """Every column (timings excepted) in which two rows of the cases table differ."""
    return [
        f"case {case}: {key} stored {stored.get(key)!r}, re-executed {fresh.get(key)!r}"
        for key in sorted(set(stored) | set(fresh))
        if key not in TIMING_COLUMNS
        and (key not in stored or key not in fresh or not _same(stored[key], fresh[key]))
    ]


def steps_problems(case: int, stored: pd.DataFrame, fresh: pd.DataFrame) -> list[str]:
    """How two steps tables differ (their ``time_*`` columns excepted); empty when equal."""
    keep = [c for c in stored.columns if not c.startswith("time_")]
    if list(fresh.columns) != list(stored.columns) or len(fresh) != len(stored):
        return [f"case {case}: steps table shape differs"]
    if not stored[keep].equals(fresh[keep]):
        changed = [c for c in keep if not stored[c].equals(fresh[c])]
        return [f"case {case}: steps differ from the stored steps ({changed})"]
    return []


def _through_parquet(frame: pd.DataFrame, tmp: str) -> pd.DataFrame:
    """The frame as it reads back from parquet (the stored tables' dtypes)."""
    path = Path(tmp) / "roundtrip.parquet"
    frame.to_parquet(path, index=False)
    return pd.read_parquet(path)


def _mcap_factory(spec: JobSpec, components):
    """The configured MCAP recorder, or one built from the physics (a log recorded under
    another record group is compared too)."""
    for factory in components.recorders.values():
        if getattr(factory, "func", None) is McapRecorder:
            return factory
    physics = spec.config["physics"]
    return functools.partial(
        McapRecorder,
        dt=physics["time_step"],
        robot_radius=physics["robot_radius"],
        human_radius=physics["human_radius"],
    )


def sample_cases(candidates: list[int], k: int | None, seed: int) -> list[int]:
    """All ``candidates`` or ``k`` of them drawn without replacement by ``seed``, sorted."""
    if k is None or k >= len(candidates):
        return list(candidates)
    rng = np.random.default_rng(seed)
    return sorted(int(c) for c in rng.choice(candidates, size=k, replace=False))


def reexecute(
    folder,
    spec,
    components,
    cases: list[int],
    differing: set[int],
    report: AuditReport,
    guard: Confinement | None = None,
) -> list[tuple[int, dict, dict]]:
    """Re-execute ``cases`` and compare each bit for bit with its stored row, steps and MCAP
    content: a difference is a problem unless the case is among ``differing`` (its numerics
    differ from this process's). Returns (case, stored row, re-executed row) per case
    re-executed, rows as column -> value with the stored tables' dtypes."""
    factory = _mcap_factory(spec, components)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in cases:
            try:
                stored_row = _read_table(folder, folder.case_file("cases", k)).iloc[0].to_dict()
                stored_steps = _read_table(folder, folder.case_file("steps", k))
            except (JobFolderError, IndexError) as err:
                report.problems.append(f"case {k}: not re-executed: {err}")
                continue
            stored_log = folder.log_file(k, ".mcap")
            recorders = [factory(directory=Path(tmp), case=k, metadata={})]
            try:
                row, steps, _ = run_case(spec, components, k, recorders)
            except Exception as err:
                report.problems.append(f"case {k}: re-execution failed ({type(err).__name__}: "
                                       f"{err})")  # fmt: skip
                continue
            report.checked_cases.append(k)
            fresh_row = _through_parquet(row, tmp).iloc[0].to_dict()
            rows.append((k, stored_row, fresh_row))
            found = row_problems(k, stored_row, fresh_row)
            found += steps_problems(k, stored_steps, _through_parquet(steps, tmp))
            if stored_log.exists() and (guard is None or guard.readable(stored_log)):
                try:
                    same = mcap_content_hash(stored_log) == mcap_content_hash(recorders[0].path)
                except ValueError as err:  # McapLogError names the file: damage, not numerics
                    report.problems.append(f"case {k}: {err}")
                    continue
                if not same:
                    found.append(f"case {k}: MCAP log content differs")
            if not found:
                report.identical.append(k)
            elif k not in differing:
                report.problems.extend(found)
    return rows


# --------------------------------------------------------------------------- statistics


def paired_interval(differences: np.ndarray) -> tuple[float, float, float]:
    """Mean of the per-case differences (n,) and its two-sided ``CONFIDENCE`` Student-t
    interval, mean ± t_{n-1} · s / √n; the interval is NaN below 2 differences (the mean too
    for none).

    A t-interval rather than the project's percentile bootstrap (``analysis.stats``): an audit
    often re-executes a handful of cases, where the percentile bootstrap is too narrow (its
    half-width is about z · s · √((n−1)/n) / √n against t_{n−1} · s / √n: half of it at n = 4),
    which would let a sample look equivalent too easily — for an equivalence verdict the wider
    interval errs on the safe side. It is also exact without a seed (the same folder gives the
    same verdict), and the two agree once n is in the tens."""
    from scipy import stats

    d = np.asarray(differences, dtype=np.float64)
    n = len(d)
    if n < 2:
        return (float(d[0]) if n else math.nan), math.nan, math.nan
    mean = float(d.mean())
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * d.std(ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half


def _number(v) -> bool:
    return _missing(v) or isinstance(v, bool | int | float | np.bool_ | np.integer | np.floating)


def metric_columns(rows: list[tuple[int, dict, dict]], exact: set[str]) -> list[str]:
    """The metric columns of the cases table: every column of the rows (stored or re-executed)
    but the ``exact`` ones and the timings whose values are numbers or bools. ``outcome`` (a
    string) is left out: its content is the success, collision and timeout columns."""
    names = list(dict.fromkeys(key for _, stored, fresh in rows for key in (*stored, *fresh)))
    return [
        name
        for name in names
        if name not in exact
        and name not in TIMING_COLUMNS
        and all(_number(row.get(name)) for _, stored, fresh in rows for row in (stored, fresh))
    ]


def metric_interval(
    metric: str, rows: list[tuple[int, dict, dict]], tolerance: float | None
) -> MetricInterval:
    """The paired comparison of ``metric`` over ``rows`` (a column missing from a row counts
    as undefined there; bools as 0/1)."""
    stored = np.array([np.nan if _missing(s.get(metric)) else float(s[metric]) for _, s, _ in rows])
    fresh = np.array([np.nan if _missing(f.get(metric)) else float(f[metric]) for _, _, f in rows])
    both = ~np.isnan(stored) & ~np.isnan(fresh)
    one_sided = int(np.count_nonzero(np.isnan(stored) != np.isnan(fresh)))
    mean, low, high = paired_interval(fresh[both] - stored[both])
    return MetricInterval(metric, tolerance, int(both.sum()), one_sided, mean, low, high)


def compare_statistically(
    rows: list[tuple[int, dict, dict]], spec: JobSpec, report: AuditReport
) -> None:
    """The statistical comparison of the re-executed cases (module docstring): the identity
    columns equal, every metric's interval within its tolerance (``report.intervals``)."""
    exact = {*spec.identity_table.column_names, "case"}
    for case, stored, fresh in rows:
        report.problems.extend(
            f"case {case}: {key} stored {stored.get(key)!r}, re-executed {fresh.get(key)!r}"
            for key in sorted(exact)
            if not _same(stored.get(key), fresh.get(key))
        )
    if len(rows) < 2:
        report.problems.append(
            f"the statistical comparison needs at least 2 re-executed cases, {len(rows)} were "
            "(re-execute more with --cases K, or audit on a machine with the recorded numerics)"
        )
        return
    tolerances = load_tolerances()
    for metric in metric_columns(rows, exact):
        found = metric_interval(metric, rows, tolerance_for(metric, tolerances))
        report.intervals.append(found)
        if found.verdict == "no tolerance":
            report.problems.append(f"{metric}: no tolerance declared in {TOLERANCES}")
        elif found.verdict == "outside" and found.pairs >= 2:
            report.problems.append(
                f"{metric}: re-executed − stored {found.mean:+.4g}, its {CONFIDENCE * 100:g} % "
                f"interval [{found.low:+.4g}, {found.high:+.4g}] over {found.pairs} cases is "
                f"not within ±{found.tolerance:g}"
            )
        elif found.verdict == "outside":
            report.problems.append(
                f"{metric}: re-executed − stored {found.mean:+.4g} in the one case where it "
                f"is defined, beyond ±{found.tolerance:g}"
            )
        elif found.verdict == "not tested":
            report.warnings.append(
                f"{metric}: defined on both sides in {found.pairs} re-executed case(s), too few "
                "for an interval (not tested)"
            )


# --------------------------------------------------------------------------- entry


def audit(
    job_dir: Path,
    max_cases: int | None = None,
    seed: int = 0,
    policy: trust.TargetPolicy | None = None,
) -> AuditReport:
    """Audit a job folder (see the module docstring); ``max_cases``: re-execute a random
    sample of that many cases (all by default), drawn with ``seed``; ``policy``: the targets
    its configuration may build (default: this package's components only). AuditInputError
    when the folder cannot be audited at all."""
    policy = trust.package_policy() if policy is None else policy
    with trust.enforcing(policy):
        return _audit(Path(job_dir), max_cases, seed, policy)


def _audit(job_dir: Path, max_cases: int | None, seed: int, policy) -> AuditReport:
    folder = _job_folder(job_dir)
    report = AuditReport(folder.root)
    guard = Confinement(folder.root, report)  # first: nothing outside the folder is read
    spec = load_spec(folder, guard, policy)  # nothing untrusted is imported
    finished = check_cases(folder, spec, report, guard)  # the hashes, before building
    check_manifest(folder, spec, finished, report, guard)
    check_merged(folder, finished, report, guard)
    check_versions(folder, finished, report)
    cases = sorted(set(spec.case_ids) | set(folder.stored_cases()))
    differing = check_numerics(folder, [k for k in cases if k not in guard.tainted], report)
    components = build(folder, spec)
    candidates = [
        k
        for k in cases
        if k not in guard.tainted and all(folder.case_file(t, k).is_file() for t in TABLES)
    ]
    chosen = sample_cases(candidates, max_cases, seed)
    if max_cases is not None and len(chosen) < len(candidates):
        report.sample = f"a sample of {max_cases} of {len(candidates)}, seed {seed}"
    rows = reexecute(folder, spec, components, chosen, differing, report, guard)
    if report.statistical:
        if not differing & set(report.checked_cases):
            report.warnings.append(
                "no re-executed case is one whose numerics differ: the statistical comparison "
                "rests on cases computed under this process's numerics"
            )
        compare_statistically(rows, spec, report)
    return report


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m icp_pipeline.audit",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("job_dir", type=Path, metavar="JOB", help="a job folder under runs/")
    parser.add_argument(
        "--cases", type=_positive, default=None, metavar="K",
        help="re-execute a random sample of K cases (default: every case)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=_seed, default=0, metavar="S", help="seed of the sample (default 0)"
    )
    parser.add_argument(
        "--trust-target", type=_trust, action="append", default=[], metavar="TARGET",
        help="also build this _target_: a dotted path (my_pkg.MyPredictor), or every target "
        "defined under a module prefix ending in '.' (my_pkg.); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--searchpath", type=_config_folder, action="append", default=[], metavar="DIR",
        help="a config folder of yours (as hydra.searchpath): trust every _target_ its yamls "
        "name; repeatable",
    )  # fmt: skip
    return parser


def _trust(text: str) -> str:
    try:
        return trust.parse_trust(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _config_folder(text: str) -> Path:
    path = Path(text.removeprefix("file://")).expanduser()
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: not a folder")
    return path


def _keep_folder_off_sys_path(job_dir: Path) -> str | None:
    """Drop every sys.path entry inside the audited folder; the name of a module already
    imported from inside it (python -m ran from the folder without -P), or None."""
    root = Path(os.path.realpath(job_dir))

    def inside(path: str) -> bool:
        real = Path(os.path.realpath(path))
        return real == root or root in real.parents

    sys.path[:] = [p for p in sys.path if p and not inside(p)]
    for name, module in list(sys.modules.items()):
        file = getattr(module, "__file__", None)
        if isinstance(file, str) and os.path.isabs(file) and inside(file):  # torch.ops: "_ops.py"
            return name
    return None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    imported = _keep_folder_off_sys_path(args.job_dir) if args.job_dir.is_dir() else None
    if imported is not None:
        print(f"error: {args.job_dir}: module {imported!r} was imported from inside the job "
              "folder before the audit began; run the audit with python -P (or "
              "PYTHONSAFEPATH=1) from outside the folder", file=sys.stderr)  # fmt: skip
        return UNUSABLE
    try:
        policy = trust.package_policy(args.trust_target, args.searchpath)
    except ValueError as error:
        print(f"error: --searchpath: {' '.join(str(error).split())}", file=sys.stderr)
        return UNUSABLE
    try:
        report = audit(args.job_dir, args.cases, args.seed, policy)
    except AuditInputError as error:
        message = " ".join(str(error).split())
        if message.startswith("JOB:"):
            parser.error(message)
        print(f"error: {message}", file=sys.stderr)
        return UNUSABLE
    except Exception as error:  # a damaged folder must never end in a traceback
        print(
            f"error: {args.job_dir}: the audit could not continue ({type(error).__name__}: "
            f"{' '.join(str(error).split())})",
            file=sys.stderr,
        )
        return UNUSABLE
    print(report.render())
    return report.status


if __name__ == "__main__":
    sys.exit(main())
