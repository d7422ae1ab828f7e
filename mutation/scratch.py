"""Scratch copies of the checkout for mutation testing: mutants are never written into the
working tree (the checkout may be shared, and a running job would import a mutant)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# tests/integration/test_orca_reference.py reads REPO_ROOT.parent / "shared" / "orca_reference"
SHARED = REPO.parent / "shared"


def tracked_files(repo: Path = REPO) -> list[Path]:
    """The checkout's files that git tracks or would track (untracked, not ignored), as they
    are in the working tree; deleted ones left out."""
    out = subprocess.run(
        ["git", "-C", str(repo), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        check=True,
    )
    names = sorted({n for n in out.stdout.decode().split("\0") if n})
    return [Path(n) for n in names if (repo / n).is_file()]


def make_copy(dest: Path, repo: Path = REPO) -> Path:
    """A fresh copy of the checkout's files at ``dest`` (removed first), modification times
    kept; returns dest."""
    if dest.exists():
        shutil.rmtree(dest)
    for name in tracked_files(repo):
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(repo / name, target)
    return dest


def link_shared(folder: Path) -> None:
    """``folder/shared`` -> the checkout's ../shared, when there is one (the ORCA reference
    trajectories; their tests skip without it)."""
    link = folder / "shared"
    if SHARED.is_dir() and not link.exists():
        link.symlink_to(SHARED, target_is_directory=True)


def copy_env(root: Path) -> dict[str, str]:
    """The environment for the tests of a scratch copy whose package lies at ``root``: it comes
    first on PYTHONPATH, so that the tests' subprocesses (``python -m icp_pipeline`` from a
    temporary folder) import it too rather than the checkout's editable install; the numba
    cache is the copy's own (icp_pipeline/numba_cache.py picks it when NUMBA_CACHE_DIR is
    unset)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(root)
    return env
