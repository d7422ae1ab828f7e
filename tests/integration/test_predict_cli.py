import json
import subprocess
import sys

import pytest

from icp_pipeline.predict import TransformerPredictor


def run(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def train_tiny(out):
    """Train on two episodes for one epoch (seed 3) into ``out``."""
    return run("icp_pipeline.predict.train", "--seed", "3", "--episodes", "2", "--epochs", "1",
               "--out", str(out))  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("predictor")
    proc = train_tiny(out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_train_writes_checkpoint_and_card(trained):
    out, proc = trained
    card = json.loads((out / "transformer.json").read_text())
    assert card["seed"] == 3 and card["data"]["train_episodes"] == 2
    assert set(card["validation"]) >= {"cv", "transformer", "ratio"}
    assert card["validation"]["cv"]["ade"] > 0 and card["torch_version"]
    TransformerPredictor.from_checkpoint(out / "transformer.pt")
    assert json.loads(proc.stdout.strip().splitlines()[-1])["out"] == str(out)


def test_same_seed_same_validation_metrics(trained, tmp_path):
    out, _ = trained
    proc = train_tiny(tmp_path)
    assert proc.returncode == 0, proc.stderr
    first = json.loads((out / "transformer.json").read_text())["validation"]
    assert json.loads((tmp_path / "transformer.json").read_text())["validation"] == first


def test_evaluate_prints_json_last(trained):
    out, _ = trained
    proc = run(
        "icp_pipeline.predict.evaluate",
        "--seed",
        "11",
        "--episodes",
        "2",
        "--humans",
        "5,7",
        "--checkpoint",
        str(out / "transformer.pt"),
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in ("cv", "transformer"):
        assert result[name]["ade"] > 0 and result[name]["fde"] >= result[name]["ade"] * 0.5
    assert set(result["per_humans"]) == {"5", "7"}
    assert result["per_humans"]["5"]["human_windows"] > 0


def test_cli_errors_are_clear(tmp_path):
    proc = run(
        "icp_pipeline.predict.evaluate",
        "--seed",
        "1",
        "--episodes",
        "1",
        "--checkpoint",
        str(tmp_path / "missing.pt"),
    )
    assert proc.returncode != 0 and "missing.pt" in proc.stderr
    proc = run("icp_pipeline.predict.evaluate", "--seed", "1", "--episodes", "1", "--humans", "0")
    assert proc.returncode == 2 and "--humans" in proc.stderr
