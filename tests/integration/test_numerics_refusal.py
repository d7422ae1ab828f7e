"""A process that breaks the numerics contract does not write results (exit 2, naming what
breaks), unless ``allow_mixed_numerics=true``, which each case's provenance keeps."""

import json
import subprocess
import sys

from tests.conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false", "cases=1"]
# BLAS loaded before icp_pipeline (as in a notebook), with other kernels: the pins come too late
_LATE = """
import sys, runpy
import numpy, scipy.linalg
sys.argv = ["icp_pipeline", *sys.argv[1:]]
runpy.run_module("icp_pipeline", run_name="__main__")
"""


def run_late(*args):
    env = {"OPENBLAS_CORETYPE": "Sandybridge", "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", _LATE, *args], capture_output=True, text=True,
                          cwd=REPO_ROOT, env=env, timeout=600)  # fmt: skip


def test_a_process_outside_the_contract_refuses_to_write(tmp_path):
    job = tmp_path / "job"
    out = run_late(*FAST, f"hydra.run.dir={job}")
    assert out.returncode == 2, out.stdout + out.stderr
    assert "numerics contract" in out.stderr and "Sandybridge" in out.stderr
    assert not list(job.glob("provenance/*.json"))  # no case written


def test_allow_mixed_numerics_writes_and_every_case_keeps_its_breaches(tmp_path):
    job = tmp_path / "job"
    out = run_late(*FAST, f"hydra.run.dir={job}", "allow_mixed_numerics=true")
    assert out.returncode == 0, out.stdout + out.stderr
    (record,) = [json.loads(p.read_text()) for p in job.glob("provenance/*.json")]
    assert any("Sandybridge" in line for line in record["numerics_breaches"])
    assert {b["architecture"] for b in record["numerics"]["blas"]} == {"Sandybridge"}
