"""The reference runs (tests/reference_runs) re-audited under every alternative dispatch this
CPU offers, each in a fresh process: bit for bit wherever the numerics contract says a source is
pinned (numpy's SIMD targets, OpenBLAS's kernels and threads: the package overrides the
variables) or irrelevant (torch's ATen capability and MKL, off the results path; numba's target
CPU, with no fastmath; numba's and torch's thread counts)."""

import os
import subprocess
import sys

import pytest

from tests.integration.test_reference_runs import FOLDERS

ALTERNATIVES = {
    "aten default": {"ATEN_CPU_CAPABILITY": "default"},
    "aten avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "mkl compatible, onednn avx2": {"MKL_CBWR": "COMPATIBLE", "ONEDNN_MAX_CPU_ISA": "AVX2"},
    "openblas sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "openblas prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "numpy down to avx2": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"},
    "numpy baseline": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},
    "numba generic": {"NUMBA_CPU_NAME": "generic"},
    "1 thread": {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                 "NUMBA_NUM_THREADS": "1"},
    "2 threads": {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2",
                  "NUMBA_NUM_THREADS": "2"},
}  # fmt: skip

_AUDIT_ALL = """
import sys
from icp_pipeline import numerics
from icp_pipeline.audit import main
print("effective:", numerics.summary(numerics.effective()))
sys.exit(max(main([folder]) for folder in sys.argv[1:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ALTERNATIVES))
def test_the_reference_runs_audit_bit_for_bit_under(name, tmp_path):
    env = {**os.environ, **ALTERNATIVES[name]}
    if "NUMBA_CPU_NAME" in ALTERNATIVES[name]:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")  # compiled afresh for that target
    out = subprocess.run([sys.executable, "-c", _AUDIT_ALL, *map(str, FOLDERS)], env=env,
                         capture_output=True, text=True, timeout=1800)  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.count("cases re-executed (all):") == len(FOLDERS)
    effective = out.stdout.split("effective:", 1)[1].splitlines()[0]
    assert "numpy X86_V3/baseline(X86_V2); OpenBLAS Haswell×1, Haswell×1" in effective  # pinned
    if "NUMBA_CPU_NAME" in ALTERNATIVES[name]:
        assert "numba generic" in effective
    if "ATEN_CPU_CAPABILITY" in ALTERNATIVES[name]:  # not pinned: torch is off the results path
        assert f"torch {ALTERNATIVES[name]['ATEN_CPU_CAPABILITY'].upper()}" in effective
