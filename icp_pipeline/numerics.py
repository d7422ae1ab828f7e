"""The numerics contract: the same lock file, the same glibc and any x86-64 CPU with AVX2 and FMA
(Intel or AMD, with or without AVX-512) give bit-identical results.

What the libraries choose by CPU, and what this module does about it:

- numpy's SIMD loops (sin, cos, exp, reductions, x86-simd-sort): pinned at x86-64-v3 (AVX2 +
  FMA) by ``NPY_DISABLE_CPU_FEATURES`` (its AVX-512 targets off), read back per ufunc;
- OpenBLAS (numpy's and scipy's own builds: numpy's ``@``, scipy's banded Cholesky): its kernels
  pinned to ``Haswell`` and one thread, read back through threadpoolctl;
- numba: irrelevant by construction, and tested so: no kernel uses ``fastmath`` or ``parallel``,
  so LLVM may neither reassociate nor contract, and IEEE arithmetic is the same whichever target
  (``NUMBA_CPU_NAME``) it compiles for; Intel's SVML (vector transcendentals) is switched off;
- torch (ATen's CPU capability, MKL and its CBWR branch, oneDNN's ISA, float32 matmul
  precision, intra-op threads): off the results path. The predictor's inference is numba
  (``predict.inference``); torch only reads the checkpoint and trains. Recorded, not pinned;
- glibc's libm (exp, sin, cos of numba kernels and numpy's scalar loops): the contract names one
  glibc, whose FMA variants are selected on every CPU with AVX2 and FMA;
- OSQP: no CPU dispatch; its rho adaptation is pinned to iteration counts (``plan.osqp_scp``);
- denormals: the process must not flush them (a library built with -ffast-math can set FTZ/DAZ
  when loaded): checked by arithmetic;
- thread counts: every result computation is single-threaded; BLAS and OpenMP pools are pinned
  to 1 (a joblib/loky worker inherits the variables, and ``pin`` overrides loky's own).

``pin`` sets the variables; it runs first when the package is imported (``icp_pipeline/__init__``),
which is before numpy in every entry point and worker this package starts. A process that
imported numpy first (a notebook, say) may break the contract: ``effective`` reads the numerics
back from the libraries and ``breaches`` says what breaks, so that such a process does not write
results unless ``allow_mixed_numerics=true``.
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

# Set before numpy, scipy and numba are imported (each reads its variable once, at import).
PINNED_ENV = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Haswell",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_DISABLE_INTEL_SVML": "1",
}
# numpy dispatch targets the contract allows (x86-64-v3 and the build's baseline)
NUMPY_TARGETS = frozenset({"X86_V3", "baseline(X86_V2)"})
BLAS_CORE = "Haswell"
REQUIRED_CPU_FLAGS = ("avx2", "fma")
# Packages whose version is part of the contract (the lock pins every package; these compute).
PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "osqp", "torch")
# Fields of ``effective`` that must be equal for two processes to give the same bits.
CONTRACT_FIELDS = ("machine", "glibc", "packages", "numpy_targets", "blas", "numba_svml")


def pin() -> None:
    """Set ``PINNED_ENV`` in this process's environment (its children inherit it). A variable
    set after its library loaded acts no more: ``effective`` and ``breaches`` tell."""
    os.environ.update(PINNED_ENV)


def _cpu() -> dict:
    """CPU model and the flags the contract is about, from /proc/cpuinfo (Linux)."""
    model, flags = platform.processor() or None, set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and model in (None, "", platform.machine()):
                    model = value.strip()
                elif key.strip() == "flags":
                    flags = set(value.split())
                    break
    except OSError:
        pass
    interesting = (*REQUIRED_CPU_FLAGS, "avx512f")
    return {"model": model, "flags": {f: f in flags for f in interesting}}


def _numpy_targets() -> list[str]:
    """The SIMD targets numpy's ufunc loops dispatch to in this process (read back per loop)."""
    import numpy as np

    targets = set()
    for signatures in np.lib.introspect.opt_func_info().values():
        for entry in signatures.values():
            targets.add(entry["current"])
    return sorted(targets)


def _blas() -> list[dict]:
    """numpy's and scipy's BLAS libraries with kernel set and threads: those on the results
    path. Others a process may have loaded (a solver wheel's own OpenBLAS, used by the cvxpy
    reference planner only) are left out: they would make two processes that compute the same
    bits look different."""
    import numpy
    import scipy
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS)
    from threadpoolctl import threadpool_info

    homes = [Path(m.__file__).resolve().parent for m in (numpy, scipy)]
    homes += [h.with_name(h.name + ".libs") for h in homes]  # where the wheels keep their libs
    found = []
    for info in threadpool_info():
        library = Path(info.get("filepath", "")).resolve()
        if info.get("user_api") != "blas" or not any(library.is_relative_to(h) for h in homes):
            continue
        found.append(
            {
                "library": os.path.basename(info.get("filepath", "")),
                "api": info.get("internal_api"),
                "version": info.get("version"),
                "architecture": info.get("architecture"),
                "threads": info.get("num_threads"),
            }
        )
    return sorted(found, key=lambda b: b["library"])


def _denormals() -> dict:
    """Whether denormal results and inputs survive (no FTZ / DAZ), by arithmetic."""
    import numpy as np

    tiny = np.array([1e-300, 1e-310])
    produced = float((tiny[:1] * 1e-10)[0])  # a denormal result (FTZ flushes it to 0)
    read = float((tiny[1:] * 1.0)[0])  # a denormal input (DAZ reads it as 0)
    return {"results_kept": produced != 0.0, "inputs_kept": read != 0.0}


def _torch() -> dict | None:
    """torch's dispatch, when torch is loaded (it is off the results path: recorded only)."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    return {
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "mkl": torch.backends.mkl.is_available(),
        "float32_matmul_precision": torch.get_float32_matmul_precision(),
        "threads": torch.get_num_threads(),
    }


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    """The installed version of each distribution in ``names`` (None when absent)."""
    from importlib import metadata

    found = {}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def effective() -> dict:
    """This process's numerics, read back from the libraries (JSON-ready)."""
    from numba.core import config as numba_config

    return {
        "machine": platform.machine(),
        "glibc": "-".join(platform.libc_ver()) or None,
        "cpu": _cpu(),
        "packages": package_versions(),
        "numpy_targets": _numpy_targets(),
        "blas": [
            {k: b[k] for k in ("library", "version", "architecture", "threads")} for b in _blas()
        ],  # fmt: skip
        "numba_svml": bool(numba_config.USING_SVML),
        "numba_cpu": numba_config.CPU_NAME or "host",
        "denormals": _denormals(),
        "torch": _torch(),
    }


def breaches(numerics: dict) -> list[str]:
    """What in ``numerics`` (as from ``effective``) breaks the contract, one line each."""
    found = []
    if numerics["machine"] != "x86_64":
        found.append(f"machine: {numerics['machine']}; the contract covers x86-64")
    missing = [f for f in REQUIRED_CPU_FLAGS if not numerics["cpu"]["flags"].get(f)]
    if missing:
        found.append(f"cpu: lacks {', '.join(missing)}; the contract needs AVX2 and FMA")
    extra = sorted(set(numerics["numpy_targets"]) - NUMPY_TARGETS)
    if extra:
        found.append(
            f"numpy: dispatches to {', '.join(extra)} (numpy was imported before icp_pipeline "
            "could set NPY_DISABLE_CPU_FEATURES)"
        )
    for blas in numerics["blas"]:
        if blas["architecture"] != BLAS_CORE or blas["threads"] != 1:
            found.append(
                f"blas: {blas['library']} runs {blas['architecture']} kernels on "
                f"{blas['threads']} threads, the contract pins {BLAS_CORE} on 1 (it was loaded "
                "before icp_pipeline set OPENBLAS_CORETYPE / OPENBLAS_NUM_THREADS)"
            )
    if numerics["numba_svml"]:
        found.append("numba: uses Intel SVML (set NUMBA_DISABLE_INTEL_SVML=1 before numba)")
    if not all(numerics["denormals"].values()):
        found.append(f"denormals: flushed ({numerics['denormals']}): a loaded library set FTZ/DAZ")
    return found


def differences(recorded: dict | None, current: dict) -> list[str]:
    """The contract fields in which two ``effective`` records differ (one line each); a record
    made before the contract (None) differs in everything."""
    if not isinstance(recorded, dict):
        return ["numerics: not recorded (made before the numerics contract)"]
    found = []
    for key in CONTRACT_FIELDS:
        if recorded.get(key) != current.get(key):
            found.append(f"{key}: recorded {recorded.get(key)!r}, here {current.get(key)!r}")
    return found


def summary(numerics: dict) -> str:
    """One line naming the CPU and what was read back."""
    blas = ", ".join(f"{b['architecture']}×{b['threads']}" for b in numerics["blas"])
    torch = numerics["torch"]
    return (
        f"{numerics['cpu']['model']} ({numerics['machine']}, "
        f"AVX-512 {'yes' if numerics['cpu']['flags'].get('avx512f') else 'no'}); numpy "
        f"{'/'.join(numerics['numpy_targets'])}; OpenBLAS {blas}; numba "
        f"{numerics['numba_cpu']}; torch {torch['cpu_capability'] if torch else 'not loaded'}"
    )
