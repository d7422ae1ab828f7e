"""The committed reference job folders (``make reference``: ICP with its MCAP logs, OffCP and
AICP; transformer, 6 humans, 4 cases) audit bit for bit. On another CPU within the numerics
contract (README) this is the check that the contract holds."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REFERENCE = Path(__file__).resolve().parents[1] / "reference_runs"
FOLDERS = sorted(p for p in REFERENCE.iterdir() if (p / "manifest.json").is_file())


def audit(folder: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "icp_pipeline.audit", str(folder)],
                          capture_output=True, text=True, env=env, timeout=900)  # fmt: skip


def test_the_reference_runs_cover_icp_offcp_and_aicp_with_the_transformer_and_stay_small():
    methods = set()
    for folder in FOLDERS:
        config = yaml.safe_load((folder / "config.yaml").read_text())
        methods.add(config["method"]["_target_"].rsplit(".", 1)[-1])
        assert "TransformerPredictor" in config["predictor"]["_target_"]
        assert 5 <= config["humans"] <= 10
    assert methods == {"Icp", "OffCp", "Aicp"}
    assert any((folder / "logs").is_dir() for folder in FOLDERS)  # log content is audited too
    assert sum(f.stat().st_size for f in REFERENCE.rglob("*") if f.is_file()) < 700_000
    assert all(not (folder / ".locks").exists() for folder in FOLDERS)  # as make reference left


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name.split("_")[0])
def test_the_reference_run_audits_bit_for_bit(folder):
    out = audit(folder)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "cases re-executed (all): 0 [" not in out.stdout


def test_the_reference_runs_do_not_depend_on_the_cpu_that_recorded_them(tmp_path):
    """The folders record the CPU they were made on (model and flags, torch's capability, MKL):
    description only, outside the contract's fields. Recorded as if by an Intel machine with
    AVX-512, the audit here is still bit-exact and names no numerics difference."""
    import json
    import shutil

    from icp_pipeline.record.manifest import file_sha256

    folder = shutil.copytree(next(f for f in FOLDERS if f.name.startswith("icp_")), tmp_path / "j")
    manifest = json.loads((folder / "manifest.json").read_text())
    for path in sorted((folder / "provenance").glob("*.json")):
        record = json.loads(path.read_text())
        record["numerics"]["cpu"] = {
            "model": "Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz",
            "flags": {"avx2": True, "fma": True, "avx512f": True},
        }
        record["numerics"]["torch"] = {
            "cpu_capability": "AVX512",
            "mkl": True,
            "float32_matmul_precision": "highest",
            "threads": 2,
        }
        path.write_text(json.dumps(record))
        manifest["artefacts"][path.relative_to(folder).as_posix()] = file_sha256(path)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    out = audit(folder)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "NUMERICS" not in out.stdout and "bit for bit" in out.stdout.splitlines()[-1]
