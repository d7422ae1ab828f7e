"""The job folder's stored configuration and its manifest (versions, git state, artefact hashes)."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import yaml

from icp_pipeline.instantiate import shard_cases

# Keys that change how a job runs, not what it computes: left out of the hash.
VOLATILE_KEYS = ("overwrite", "progress", "shard")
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


def config_hash(cfg: dict) -> str:
    """SHA-256 of the resolved configuration in canonical JSON, without VOLATILE_KEYS."""
    kept = {k: v for k, v in cfg.items() if k not in VOLATILE_KEYS}
    return hashlib.sha256(json.dumps(kept, sort_keys=True, default=str).encode()).hexdigest()


def write_config(cfg: dict, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(cfg, sort_keys=False))
    os.replace(tmp, path)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def artefacts(job_dir: Path) -> list[Path]:
    """Every file of the job folder the manifest vouches for (all but itself and temporaries)."""
    return sorted(
        p
        for p in job_dir.rglob("*")
        if p.is_file()
        and p.name != MANIFEST
        and not p.name.endswith(".tmp")
        and ".hydra" not in p.parts
    )


def _versions() -> dict[str, str | None]:
    found = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def _git_state() -> dict[str, object]:
    root = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", "-C", str(root), *args],
                capture_output=True,
                text=True,
                timeout=10,
                check=True,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def write_manifest(cfg: dict, job_dir: Path) -> dict:
    """Write manifest.json for the folder's current contents (atomically) and return it."""
    job_dir = Path(job_dir)
    manifest = {
        "config_hash": config_hash(cfg),
        "base_seed": cfg["seed"],
        "case_seeds": {str(k): [cfg["seed"], k] for k in shard_cases(cfg)},
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "packages": _versions(),
        "git": _git_state(),
        "artefacts": {str(p.relative_to(job_dir)): file_sha256(p) for p in artefacts(job_dir)},
    }
    tmp = job_dir / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    os.replace(tmp, job_dir / MANIFEST)
    return manifest
