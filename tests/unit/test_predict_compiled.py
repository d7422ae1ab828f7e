"""The compiled small-batch inference (``predict.compiled``): ``infer``'s floats, bit for bit."""

import logging

import numpy as np
import pytest
import torch

from icp_pipeline.predict import T_OBS, InteractionTransformer, ModelConfig, TransformerPredictor
from icp_pipeline.predict import compiled as module
from icp_pipeline.predict.transformer import COMPILED_MAX_BATCH, model_input

# The replay was measured with this CPU capability and MKL build (predict/compiled.py); on other
# machines a shape may give other bits and stay on infer, which costs speed, not correctness.
MEASURED_HERE = (
    torch.backends.cpu.get_cpu_capability() == "AVX512"
    and "Math Kernel Library Version 2024.2" in torch.__config__.show()
)


@pytest.fixture(scope="module")
def predictor():
    return TransformerPredictor.from_checkpoint()


def scenes(rng, b, a, absent=True):
    """B scenes of A agents: smooth motion, partly observed, one agent absent when ``absent``,
    one standing still."""
    history = rng.normal(0, 3, (b, a, 1, 2)) + np.cumsum(rng.normal(0, 0.3, (b, a, T_OBS, 2)), 2)
    valid = rng.random((b, a, T_OBS)) < 0.85
    if a > 2:
        history[:, -1] = history[:, -1, :1]  # standing still
        if absent:
            valid[:, a // 2] = False
    return history, valid


def infer_reference(model, history, valid):
    inputs, cv = model_input(history, valid)
    return cv + model.infer(inputs).numpy().astype(np.float64)


@pytest.mark.parametrize("n_agents", [2, 4, 6, 7, 11, 16, 21])
def test_compiled_inference_gives_the_bits_of_infer(predictor, n_agents):
    """Every batch size it serves, absent, partly observed and standing agents: where ``agrees``
    accepts a shape the compiled path gives ``infer``'s floats on every input, and on the
    machine the replay was measured on it accepts the crowds of 5 to 20 humans (MKL's unfused
    and fused small matmuls); the predictor gives ``infer``'s floats for every shape."""
    compiled = module.CompiledInference(predictor.model, predictor.compiled.horizon,
                                        predictor.compiled.bound)  # fmt: skip
    rng = np.random.default_rng(n_agents)
    for b in range(1, COMPILED_MAX_BATCH + 1):
        for k in range(3):
            history, valid = scenes(rng, b, n_agents)
            inputs, cv = model_input(history, valid)
            want = infer_reference(predictor.model, history, valid)
            if k == 0 and MEASURED_HERE:
                assert compiled.agrees(inputs, cv) or n_agents < 6
            if compiled.agrees(inputs, cv):
                np.testing.assert_array_equal(compiled.predict(inputs, cv), want)
            np.testing.assert_array_equal(predictor.predict(history, valid), want)


def test_a_lone_scene_is_predicted_as_inside_a_batch(predictor):
    """The real prediction (one scene, compiled) equals that scene's prediction in a batch of
    calibration windows (``infer``): a calibration window that repeats the real input gets the
    real prediction."""
    history, valid = scenes(np.random.default_rng(0), 88, 11)
    batch = predictor.predict(history, valid)
    alone = np.concatenate([predictor.predict(history[k : k + 1], valid[k : k + 1])
                            for k in range(len(history))])  # fmt: skip
    np.testing.assert_array_equal(alone, batch)


def test_weights_follow_in_place_changes_of_the_model():
    """An optimiser step or load_state_dict changes parameters in place; the compiled path uses
    the new values at its next call."""
    model = InteractionTransformer(ModelConfig(), torch.Generator().manual_seed(3)).eval()
    predictor = TransformerPredictor(model, retain_memory=False)
    history, valid = scenes(np.random.default_rng(1), 1, 11)
    before = predictor.predict(history, valid)
    with torch.no_grad():
        model.decoder[-1].weight.uniform_(-0.3, 0.3, generator=torch.Generator().manual_seed(4))
    after = predictor.predict(history, valid)
    assert not np.array_equal(before, after)
    np.testing.assert_array_equal(after, infer_reference(model, history, valid))


def test_a_shape_it_cannot_replay_is_left_to_infer(caplog):
    """A width that is not a multiple of 8 (the layer norm's lanes) gives other bits: ``agrees``
    says so once, logs and counts it, and the predictor serves that shape with ``infer``."""
    model = InteractionTransformer(ModelConfig(width=36, heads=4), torch.Generator().manual_seed(5))
    with torch.no_grad():
        model.decoder[-1].weight.uniform_(-0.3, 0.3, generator=torch.Generator().manual_seed(6))
    predictor = TransformerPredictor(model.eval(), retain_memory=False)
    history, valid = scenes(np.random.default_rng(2), 1, 11)
    with caplog.at_level(logging.WARNING, logger=module.__name__):
        got = predictor.predict(history, valid)
        predictor.predict(history, valid)
    np.testing.assert_array_equal(got, infer_reference(model, history, valid))
    assert predictor.compiled.disagreements == 1
    assert sum("stays on infer" in r.getMessage() for r in caplog.records) == 1
    inputs, cv = model_input(history, valid)
    assert not np.array_equal(predictor.compiled.predict(inputs, cv), got)


@pytest.mark.parametrize("shape", [(8, 6, 8), (6, 6, 8), (8, 11, 8), (11, 11, 8), (21, 21, 8)])
def test_matmul_rounding_reproduces_torch_bmm(shape):
    """The rounding the probe reports for a shape reproduces torch.bmm on other matrices (and on
    the machine the replay was measured on, it finds one for the model's shapes)."""
    fused = module.matmul_rounding(*shape)
    if fused is None:
        assert not MEASURED_HERE
        pytest.skip(f"this MKL rounds {shape} unlike both compiled loops")
    m, k, n = shape
    rng = np.random.default_rng(7)
    a = rng.standard_normal((5, m, k), dtype=np.float32)
    b = rng.standard_normal((5, k, n), dtype=np.float32)
    want = torch.bmm(torch.from_numpy(a), torch.from_numpy(b)).numpy()
    np.testing.assert_array_equal(module._probe_matmul(a, b, fused), want)
