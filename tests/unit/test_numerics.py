"""The numerics contract (icp_pipeline/numerics.py): the environment is the lock, the pins act,
and what breaks the contract is named."""

import copy
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from icp_pipeline import numerics

LOCK = Path(__file__).resolve().parents[2] / "requirements.lock"


def _locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name] = version
    return pins


def test_every_installed_package_is_at_the_locked_version():
    pins = _locked()
    assert {"numpy", "numba", "scipy", "torch", "osqp", "threadpoolctl"} <= set(pins)
    wrong = {
        name: (version, metadata.version(name))
        for name, version in pins.items()
        if metadata.version(name) != version
    }
    assert not wrong, f"installed versions differ from requirements.lock: {wrong}"


def test_this_process_is_within_the_contract():
    """pytest imports tests/conftest.py, which imports icp_pipeline before numpy."""
    current = numerics.effective()
    assert numerics.breaches(current) == []
    assert set(current["numpy_targets"]) <= numerics.NUMPY_TARGETS
    assert {b["architecture"] for b in current["blas"]} == {"Haswell"}
    assert {b["threads"] for b in current["blas"]} == {1}


def test_the_pins_leave_no_numpy_target_above_x86_v3_on_any_cpu():
    """numpy's build dispatches to targets this CPU may lack (an Intel or AMD machine with
    AVX-512 has them): every dispatch target of the build, found here or not, is either one
    the contract allows or disabled by the pins, so every AVX2 machine runs the same loops.
    Read from the build, not from this CPU."""
    import numpy as np

    simd = np.show_config(mode="dicts")["SIMD Extensions"]
    build = set(simd["found"]) | set(simd["not found"])
    disabled = set(numerics.PINNED_ENV["NPY_DISABLE_CPU_FEATURES"].split())
    allowed = {t.removeprefix("baseline(").removesuffix(")") for t in numerics.NUMPY_TARGETS}
    assert build - allowed, "the build has no target above the contract's: nothing to check"
    assert build - allowed <= disabled, (
        f"dispatch targets left enabled: {build - allowed - disabled}"
    )


def _effective_in_child(code_before: str, env: dict[str, str]) -> str:
    program = f"{code_before}\nimport icp_pipeline.numerics as n\nprint(n.breaches(n.effective()))"
    out = subprocess.run([sys.executable, "-c", program], env={**os.environ, **env},
                         capture_output=True, text=True, check=True)  # fmt: skip
    return out.stdout


def test_pins_override_the_environment_when_icp_pipeline_comes_first():
    env = {"OPENBLAS_CORETYPE": "Sandybridge", "OPENBLAS_NUM_THREADS": "2",
           "NPY_DISABLE_CPU_FEATURES": ""}  # fmt: skip
    assert _effective_in_child("", env).strip() == "[]"


def test_a_process_that_loaded_blas_first_is_named_as_breaking_the_contract():
    out = _effective_in_child("import numpy", {"OPENBLAS_CORETYPE": "Sandybridge"})
    assert "blas:" in out and "Sandybridge" in out


def test_breaches_and_differences_name_the_field():
    good = numerics.effective()
    bad = copy.deepcopy(good)
    bad["numpy_targets"] = [*good["numpy_targets"], "X86_V4"]
    bad["denormals"] = {"results_kept": False, "inputs_kept": True}
    bad["cpu"]["flags"]["fma"] = False
    found = numerics.breaches(bad)
    assert any(line.startswith("numpy: dispatches to X86_V4") for line in found)
    assert any(line.startswith("denormals:") for line in found)
    assert any("lacks fma" in line for line in found)
    assert numerics.differences(good, copy.deepcopy(good)) == []
    other_cpu = copy.deepcopy(good)
    other_cpu["cpu"] = {"model": "Intel Xeon", "flags": {"avx2": True, "fma": True,
                                                         "avx512f": True}}  # fmt: skip
    assert numerics.differences(good, other_cpu) == []  # another CPU: within the contract
    other_blas = copy.deepcopy(good)
    other_blas["blas"][0]["version"] = "0.0.1"
    assert [line.split(":")[0] for line in numerics.differences(good, other_blas)] == ["blas"]
    assert numerics.differences(None, good)[0].startswith("numerics: not recorded")


@pytest.mark.parametrize("key", sorted(numerics.PINNED_ENV))
def test_every_pin_is_set_in_this_process(key):
    assert os.environ[key] == numerics.PINNED_ENV[key]


_PREDICT = """
import hashlib, numpy as np
from icp_pipeline.predict.transformer import TransformerPredictor
rng = np.random.default_rng(0)
h = np.cumsum(rng.normal(0, 0.3, (112, 11, 5, 2)), 2) + rng.uniform(-6, 6, (112, 11, 1, 2))
out = TransformerPredictor.from_checkpoint().predict(h, rng.random((112, 11, 5)) > 0.1)
print(hashlib.sha256(out.tobytes()).hexdigest())
"""


def _prediction_digest(before: str, env: dict[str, str]) -> str:
    program = f"{before}\nimport icp_pipeline\n{_PREDICT}"
    out = subprocess.run([sys.executable, "-c", program], env={**os.environ, **env},
                         capture_output=True, text=True, check=True)  # fmt: skip
    return out.stdout.strip()


def test_the_blas_pins_decide_the_predictions_bits():
    """With the pins (icp_pipeline imported first) a hostile environment changes nothing; with
    BLAS loaded first, another kernel set (Sandybridge: no FMA) or two threads change the bits
    of the sgemm-based inference: the pins are what makes them equal."""
    pinned = _prediction_digest("", {})
    hostile = {"OPENBLAS_CORETYPE": "Sandybridge", "OPENBLAS_NUM_THREADS": "2"}
    assert _prediction_digest("", hostile) == pinned
    late = "import numpy, scipy.linalg  # BLAS loaded before icp_pipeline's pins"
    assert _prediction_digest(late, {"OPENBLAS_CORETYPE": "Sandybridge",
                                     "OPENBLAS_NUM_THREADS": "1"}) != pinned  # fmt: skip
    assert _prediction_digest(late, {"OPENBLAS_NUM_THREADS": "2"}) != pinned


def test_a_blas_another_package_loaded_is_not_part_of_the_numerics():
    """scs (a cvxpy solver: the reference planner only) bundles its own OpenBLAS; loading it
    must not make this process's numerics differ from a process that did not."""
    program = (
        "import icp_pipeline.numerics as n\nbefore = n.effective()['blas']\nimport scs\n"
        "print(n.effective()['blas'] == before, len(before))"
    )
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.split() == ["True", "2"]
