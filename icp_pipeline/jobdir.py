"""The layout of a job folder, one object used by the pipeline, the audit and analysis.

config.yaml            the resolved configuration (JobSpec.config)
cases/NNNNN.parquet    the table row of case NNNNN
steps/NNNNN.parquet    one row per planning step of that case
logs/case_NNNNN.*      recordings, one file per recorder and case
provenance/NNNNN.json  who computed case NNNNN (code commit and dirty flag, package versions,
                       checkpoint hashes, host, times) and the SHA-256 of each of its files;
                       written last, never rewritten unless the case is computed again
cases.parquet, steps.parquet   the finished cases merged, rebuilt when a run ends
manifest.json          identity, seeds, the cases' provenance aggregated, SHA-256 of every file
.locks/                job.lock (held while the folder is prepared or merged) and
                       case_NNNNN.lock (the claim of the process computing that case)

A case is *finished* when its provenance file is readable and lists its two tables and the
recordings the record group asks for, each present with its recorded SHA-256. Anything else — a
missing, truncated or edited table or log, a case interrupted before its provenance — is
computed again by the next run. Every file is written under a unique temporary name and
renamed into place; locks are ``flock`` locks, released by the system when their process dies,
so a claim of a killed run expires with it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import yaml
from filelock import FileLock, Timeout

from icp_pipeline.job import JobSpec

log = logging.getLogger(__name__)

TABLES = ("cases", "steps")
PROVENANCE = "provenance"
LOCKS = ".locks"
LOCK_TIMEOUT = 600.0  # s a process waits for another one's short section (prepare, merge)
# Recorders whose files the pipeline knows (target -> suffix of logs/case_NNNNN.<suffix>); the
# files of other recorders are checked through the provenance once written.
LOG_SUFFIXES = {
    "icp_pipeline.record.mcap_log.McapRecorder": ".mcap",
    "icp_pipeline.record.rerun_log.RerunRecorder": ".rrd",
}
# No dictionary pages nor statistics: for a case's few rows they cost more time (a fifth of
# the writing) than they save space, and the merged tables are as small without them.
PARQUET_OPTIONS = {"use_dictionary": False, "write_statistics": False}
_CASE_FILE = re.compile(r"^(?:case_)?(\d+)\.")  # NNNNN.parquet, NNNNN.json, case_NNNNN.mcap


class JobFolderError(ValueError):
    """A job folder that cannot be used as asked (damaged, busy, not writable, another job);
    the message names the file."""


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def temporary_name(path: Path) -> Path:
    """A unique hidden name beside ``path`` (same folder: the rename is atomic), ending .tmp."""
    return path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp_path)`` on a uniquely named file beside ``path``, then rename it over
    ``path``: readers see the old or the new file, never a part."""
    tmp = temporary_name(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def table_difference(merged: pd.DataFrame, expected: pd.DataFrame) -> str:
    """How a merged table differs from the concatenation of the per-case files it merges."""
    if len(merged) != len(expected):
        return f"{len(merged)} rows, the per-case files hold {len(expected)}"
    if list(merged.columns) != list(expected.columns):
        return "its columns differ from the per-case files'"
    changed = [c for c in merged.columns if not merged[c].equals(expected[c])]
    if changed:
        return f"column(s) {', '.join(map(str, changed))} differ from the per-case files"
    return "its column types differ from the per-case files'"


def write_parquet(table: pa.Table, path: Path) -> None:
    """Write ``table``, an Arrow table with the pandas metadata of its frame: for
    ``pa.Table.from_pandas(frame, preserve_index=False)`` the file ``frame.to_parquet(path,
    index=False, **PARQUET_OPTIONS)`` writes."""
    atomic_write(path, lambda tmp: pq.write_table(table, tmp, **PARQUET_OPTIONS))


def write_json(data: dict, path: Path) -> None:
    text = json.dumps(data, indent=1, sort_keys=True)
    atomic_write(path, lambda tmp: tmp.write_text(text))


def read_json(path: Path) -> dict:
    """A JSON object from ``path``; JobFolderError naming the file when it is missing, unreadable
    or not an object."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise JobFolderError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise JobFolderError(f"{path}: not readable JSON ({err})") from None
    if not isinstance(data, dict):
        raise JobFolderError(f"{path}: not a JSON object")
    return data


def read_parquet(path: Path) -> pd.DataFrame:
    """A table from ``path``; JobFolderError naming the file when it is missing or damaged."""
    return read_arrow(path).to_pandas()


def read_arrow(path: Path) -> pa.Table:
    """``read_parquet`` as an Arrow table (with the pandas metadata that restores the frame)."""
    try:
        with pq.ParquetFile(path) as file:
            return file.read()
    except FileNotFoundError:
        raise JobFolderError(f"{path}: missing") from None
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise JobFolderError(f"{path}: not a readable parquet table ({err})") from None


def concat_tables(parts: list[pa.Table]) -> pa.Table:
    """``parts`` concatenated: a table whose ``to_pandas()`` is
    ``pd.concat(ignore_index=True)`` of each one's ``to_pandas()``. Tables of one schema, the
    usual case, are joined in Arrow, several times faster for a job's hundreds of one-case
    files; others (cases of another code version) through pandas."""
    if not parts:
        return pa.Table.from_pandas(pd.DataFrame(), preserve_index=False)
    if all(part.schema.equals(parts[0].schema, check_metadata=True) for part in parts):
        return pa.concat_tables(parts).combine_chunks()
    frame = pd.concat([part.to_pandas() for part in parts], ignore_index=True)
    return pa.Table.from_pandas(frame, preserve_index=False)


def expected_logs(spec: JobSpec) -> tuple[str, ...]:
    """Suffixes of the recordings the spec's record group writes for every case."""
    record = spec.config.get("record") or {}
    return tuple(
        LOG_SUFFIXES[node["_target_"]]
        for node in record.values()
        if isinstance(node, dict) and node.get("_target_") in LOG_SUFFIXES
    )


class JobFolder:
    """Paths, locks, atomic writes and checks of one job folder ``root``.

    It keeps the tables of the cases it wrote, each with the SHA-256 of its file, so that
    ``collect`` takes a table from memory instead of reading back a file that still holds
    exactly it (a job's hundreds of small files)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._written: dict[Path, tuple[str, pa.Table]] = {}  # file -> (SHA-256, its table)

    # -- paths ----------------------------------------------------------------------------------
    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    def merged(self, table: str) -> Path:
        return self.root / f"{table}.parquet"

    def case_file(self, table: str, case: int) -> Path:
        return self.root / table / f"{case:05d}.parquet"

    def provenance_file(self, case: int) -> Path:
        return self.root / PROVENANCE / f"{case:05d}.json"

    def log_file(self, case: int, suffix: str) -> Path:
        return self.logs / f"case_{case:05d}{suffix}"

    def log_files(self, case: int) -> list[Path]:
        if not self.logs.is_dir():
            return []
        return sorted(p for p in self.logs.glob(f"case_{case:05d}.*") if p.suffix != ".tmp")

    def relative(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    # -- locks ----------------------------------------------------------------------------------
    def _lock(self, name: str) -> FileLock:
        folder = self.root / LOCKS
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise JobFolderError(f"{folder}: cannot create the lock folder ({err})") from None
        return FileLock(folder / name)

    @contextlib.contextmanager
    def lock(self, timeout: float = LOCK_TIMEOUT) -> Iterator[None]:
        """Hold the folder's lock (short sections: prepare, merge and manifest)."""
        lock = self._lock("job.lock")
        try:
            lock.acquire(timeout=timeout)
        except Timeout:
            raise JobFolderError(
                f"{lock.lock_file}: another process has held this job folder's lock for "
                f"{timeout:.0f} s; try again when it has finished"
            ) from None
        except OSError as err:
            raise JobFolderError(f"{lock.lock_file}: cannot lock ({err})") from None
        try:
            yield
        finally:
            lock.release()

    def claim(self, case: int, wait: bool = False) -> FileLock | None:
        """The claim of case ``case`` (an acquired lock; release it when the case is written),
        or None when another process holds it (``wait``: block until it is released)."""
        lock = self._lock(f"case_{case:05d}.lock")
        try:
            lock.acquire(blocking=wait)
        except Timeout:
            return None
        except OSError as err:
            raise JobFolderError(f"{lock.lock_file}: cannot lock ({err})") from None
        return lock

    # -- the configuration ----------------------------------------------------------------------
    def stored_spec(self) -> JobSpec | None:
        """The spec stored in config.yaml (None for a new folder); JobFolderError naming the
        file when it is not readable or not a job configuration."""
        if not self.config.exists():
            return None
        try:
            config = yaml.safe_load(self.config.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            raise JobFolderError(f"{self.config}: not readable YAML ({err})") from None
        if not isinstance(config, dict) or not isinstance(config.get("choices"), dict):
            raise JobFolderError(f"{self.config}: not a job configuration of icp_pipeline")
        spec = JobSpec(config)
        try:
            spec.job_hash, spec.case_ids, spec.columns()  # noqa: B018  (every key they read)
        except (KeyError, TypeError, AttributeError, ValueError) as err:
            raise JobFolderError(
                f"{self.config}: not a complete job configuration ({type(err).__name__}: {err})"
            ) from None
        return spec

    def check_identity(self, spec: JobSpec) -> JobSpec | None:
        """The stored spec, refused (JobFolderError) when it is another configuration."""
        stored = self.stored_spec()
        if stored is not None and stored.job_hash != spec.job_hash:
            raise JobFolderError(
                f"{self.root} holds another configuration (identity {stored.job_hash}, this "
                f"one {spec.job_hash}); choose another name or remove the folder"
            )
        return stored

    def prepare(self, spec: JobSpec) -> None:
        """Create the folder's subfolders, store the configuration (``cases`` never shrinks:
        the stored config describes every case the folder holds) and remove temporaries left
        by killed runs. Call it holding ``lock()`` after ``check_identity``."""
        stored = self.stored_spec()
        config = dict(spec.config)
        if stored is not None and stored.cases > spec.cases:
            config["cases"] = stored.cases
        try:
            for folder in (*TABLES, PROVENANCE):
                (self.root / folder).mkdir(parents=True, exist_ok=True)
            text = yaml.safe_dump(config, sort_keys=False)
            atomic_write(self.config, lambda tmp: tmp.write_text(text))
        except OSError as err:
            raise JobFolderError(f"{self.root}: cannot write the job folder ({err})") from None
        self.remove_stale_temporaries()

    def remove_stale_temporaries(self) -> None:
        """Delete temporaries whose writer is gone: the folder's own (call holding ``lock()``)
        and each case's whose claim is free."""
        for tmp in self.root.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        by_case: dict[int, list[Path]] = {}
        for folder in (*TABLES, PROVENANCE, "logs"):
            for tmp in (self.root / folder).glob(".*.tmp"):
                match = _CASE_FILE.match(tmp.name[1:])
                if match:
                    by_case.setdefault(int(match.group(1)), []).append(tmp)
        for case, files in by_case.items():
            claim = self.claim(case)
            if claim is None:  # being written right now
                continue
            try:
                for tmp in files:
                    tmp.unlink(missing_ok=True)
            finally:
                claim.release()

    # -- cases ----------------------------------------------------------------------------------
    def stored_cases(self) -> list[int]:
        """Every case with a file in cases/, steps/ or provenance/ (finished or not)."""
        found = set()
        for folder in (*TABLES, PROVENANCE):
            for path in (self.root / folder).glob("*.*"):
                match = _CASE_FILE.match(path.name)
                if match and path.suffix in (".parquet", ".json"):
                    found.add(int(match.group(1)))
        return sorted(found)

    def has_files(self, case: int) -> bool:
        return self.provenance_file(case).exists() or any(
            self.case_file(t, case).exists() for t in TABLES
        )

    def read_provenance(self, case: int) -> dict:
        """The provenance record of a case; JobFolderError naming the file when it is missing,
        not readable or lacks its list of files."""
        path = self.provenance_file(case)
        record = read_json(path)
        files = record.get("artefacts")
        if not isinstance(files, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in files.items()
        ):
            raise JobFolderError(f"{path}: no list of the case's files ('artefacts')")
        return record

    def case_problems(
        self, case: int, logs: Iterable[str] = (), every_file: bool = False
    ) -> list[str]:
        """Why case ``case`` is not finished (empty: it is), each naming a file: its provenance
        missing or unreadable, or one of its tables or recordings with a suffix in ``logs`` (the
        record group's) missing, changed or not among the files of the case's run.
        ``every_file``: every file the provenance lists must be intact (the audit)."""
        try:
            record = self.read_provenance(case)
        except JobFolderError as err:
            if not self.provenance_file(case).exists():
                if not self.has_files(case):
                    return [f"case {case}: not computed"]
                return [f"{self.relative(self.provenance_file(case))}: missing (the case was "
                        "interrupted before it was completely written, or its folder predates "
                        "per-case provenance)"]  # fmt: skip
            return [str(err)]
        problems = []
        files = record["artefacts"]
        required = [self.case_file(t, case) for t in TABLES]
        required += [self.log_file(case, suffix) for suffix in logs]
        for path in required:
            if self.relative(path) not in files:
                state = "missing" if not path.exists() else "not written by this case's run"
                problems.append(f"{self.relative(path)}: {state}")
        checked = {self.relative(p) for p in required}
        for name, digest in sorted(files.items()):
            if not every_file and name not in checked:
                continue
            path = self.root / name
            if not path.is_file():
                problems.append(f"{name}: missing")
            elif file_sha256(path) != digest:
                problems.append(f"{name}: differs from the SHA-256 in its provenance (damaged "
                                "or edited)")  # fmt: skip
        return problems

    def finished(self, case: int, logs: Iterable[str] = ()) -> bool:
        return not self.case_problems(case, logs)

    def finished_cases(self) -> list[int]:
        return [k for k in self.stored_cases() if self.finished(k)]

    def write_case(
        self,
        case: int,
        row: pa.Table,
        steps: pa.Table,
        provenance: dict,
        logs: Iterable[Path] = (),
    ) -> dict:
        """Write a case's tables (its row of the cases table and its steps, Arrow tables with
        their pandas metadata), then its provenance with the SHA-256 of the tables and of its
        recordings ``logs`` (already written): the case counts as finished once the provenance
        exists. Call it holding the case's claim. Returns the provenance written."""
        tables = {self.case_file("steps", case): steps, self.case_file("cases", case): row}
        try:
            for path, table in tables.items():
                write_parquet(table, path)
            digests = {p: file_sha256(p) for p in [*tables, *logs]}
            record = {
                **provenance,
                "case": case,
                "artefacts": {self.relative(p): digest for p, digest in digests.items()},
            }
            write_json(record, self.provenance_file(case))
        except OSError as err:
            raise JobFolderError(f"{self.root}: cannot write case {case} ({err})") from None
        self._written.update({p: (digests[p], table) for p, table in tables.items()})
        return record

    def case_table(self, table: str, case: int) -> pa.Table:
        """Table ``table`` of case ``case``: the one this object wrote when the file still
        holds it (the same SHA-256), otherwise read from the file; JobFolderError naming the
        file when it is missing or damaged."""
        path = self.case_file(table, case)
        digest, written = self._written.get(path, (None, None))
        try:
            unchanged = written is not None and file_sha256(path) == digest
        except OSError:  # missing or unreadable: read_arrow names it
            unchanged = False
        return written if unchanged else read_arrow(path)

    def collect(self) -> tuple[pd.DataFrame, list[str]]:
        """Rebuild cases.parquet and steps.parquet from the finished cases (call it holding
        ``lock()``). A damaged case is left out and named in the returned problems (and the job
        log) — unless another process is writing it. Returns (cases table, problems)."""
        problems, parts = [], {t: [] for t in TABLES}
        for case in self.stored_cases():
            found = self.case_problems(case)
            frames = {}
            if not found:
                try:
                    frames = {t: self.case_table(t, case) for t in TABLES}
                except JobFolderError as err:
                    found = [str(err)]
            if found:
                claim = self.claim(case)
                if claim is None:
                    continue  # another process is computing it; it merges when done
                claim.release()
                message = f"case {case} left out of the merged tables: {'; '.join(found)}"
                log.warning("%s (the next run computes it again)", message)
                problems.append(message)
                continue
            for table in TABLES:
                parts[table].append(frames[table])
        merged = {}
        for table in TABLES:
            merged[table] = concat_tables(parts[table])
            try:
                write_parquet(merged[table], self.merged(table))
            except OSError as err:
                raise JobFolderError(f"{self.merged(table)}: cannot write ({err})") from None
        return merged["cases"].to_pandas(), problems

    def discard_if_unused(self) -> None:
        """Remove the folder (and an emptied parent) when it holds no job yet, e.g. after a
        refused configuration; Hydra's job log and the lock folder are all it may hold."""
        if not self.root.is_dir() or self.config.exists():
            return
        locks = self.root / LOCKS
        if any(p.suffix != ".log" and locks not in (p, *p.parents) for p in self.root.rglob("*")):
            return
        for p in self.root.glob("*.log"):
            p.unlink()
        if locks.is_dir():
            for p in locks.iterdir():
                p.unlink()
            locks.rmdir()
        self.root.rmdir()
        remove_empty_parents(self.root)


def remove_empty_parents(path: Path) -> None:
    """Remove the emptied folders above ``path`` that Hydra created for it: its parent, and
    every empty folder on its way (``runs/<name>/``, or ``runs/`` for ``runs/../job``) that lies
    inside the current folder. A folder holding anything stays."""
    here = Path.cwd().resolve()
    candidates = [path.resolve().parent, *Path(path).absolute().parents]
    for folder in candidates:
        if folder.name == "..":
            continue
        folder = folder.resolve()
        inside = here in folder.parents or folder == path.resolve().parent
        if inside and folder.is_dir() and not any(folder.iterdir()):
            with contextlib.suppress(OSError):
                folder.rmdir()
