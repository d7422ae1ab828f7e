"""Where numba caches this package's compiled kernels: a folder per version of their sources.

numba's own cache (``cache=True``) checks only the source file of each compiled function, so a
kernel in ``sim/crowd.py`` keeps running the old ORCA code of ``sim/orca.py`` after orca.py
alone changed (seen here). Keyed by the SHA-256 of every module of the package that holds
kernels, the cache folder changes whenever any of them does, and the kernels are compiled
afresh. Imported by ``icp_pipeline/__init__.py`` before any kernel module; a ``NUMBA_CACHE_DIR``
set by the user is left alone.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
PREFIX = "numba-"


_IMPORTS_NUMBA = re.compile(r"^(from numba\b|import numba\b)", re.MULTILINE)


def kernel_sources(package: Path = PACKAGE) -> list[Path]:
    """The package's modules that import numba, sorted."""
    return sorted(
        p for p in package.rglob("*.py") if _IMPORTS_NUMBA.search(p.read_text(encoding="utf-8"))
    )


def sources_digest(package: Path = PACKAGE) -> str:
    """SHA-256 (hex, 16 digits) over the paths and contents of ``kernel_sources``."""
    digest = hashlib.sha256()
    for path in kernel_sources(package):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def use_versioned_cache(package: Path = PACKAGE) -> Path | None:
    """Point numba at ``<package>/__pycache__/numba-<digest>`` unless NUMBA_CACHE_DIR is set;
    returns the folder, or None when left alone. Folders of other digests stay (a process of
    another version may be using one); ``make clean`` removes them."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    folder = package / "__pycache__" / f"{PREFIX}{sources_digest(package)}"
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # imported before us: make it read the variable again
        from numba.core import config

        config.reload_config()
    return folder
