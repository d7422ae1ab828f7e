"""The predictor's one inference path (``predict.inference``) against independent references:
a float64 torch forward pass of the same model, numpy's float64 exponential, and a plain numpy
formulation of the model input."""

from copy import deepcopy

import numpy as np
import pytest
import torch

from icp_pipeline.predict import T_OBS, T_PRED, InteractionTransformer, ModelConfig
from icp_pipeline.predict import inference as module
from icp_pipeline.predict.cv import extrapolation
from icp_pipeline.predict.transformer import (
    ARENA_RADIUS,
    ModelInput,
    TransformerPredictor,
    load_checkpoint,
    model_arrays,
    model_input,
)
from icp_pipeline.predict.transformer import DEFAULT_CHECKPOINT as SHIPPED

# Float32 keeps ~7 significant digits: positions of a few metres round at ~5e-7 m per operation,
# and the measured deviation of this path from the float64 forward is ~1e-6 m (shipped model,
# 112 scenes). 1e-5 m leaves a 10x margin; a plain float32 torch forward deviates by ~2e-4 m
# (its Gram-matrix distances lose digits), and the rule is that the tolerance stays below 10x
# that deviation (asserted below).
TOLERANCE = 1e-5


def _perturbed() -> InteractionTransformer:
    m = InteractionTransformer(ModelConfig(), torch.Generator().manual_seed(3))
    with torch.no_grad():
        m.decoder[-1].weight.uniform_(-0.3, 0.3, generator=torch.Generator().manual_seed(4))
    return m


def _scenes(rng, b, a):
    history = rng.normal(0, 3, (b, a, 1, 2)) + np.cumsum(rng.normal(0, 0.3, (b, a, T_OBS, 2)), 2)
    valid = rng.random((b, a, T_OBS)) < 0.8
    valid[:, a // 2] = False  # an absent agent
    return history, valid


def _forward(model, history, valid, dtype):
    """cv + ``model.forward`` evaluated in ``dtype`` (torch.float64 or float32)."""
    inputs, cv = model_input(history, valid)
    if dtype == torch.float64:
        model = deepcopy(model).double()
        inputs = ModelInput(
            *(
                x.to(torch.complex128) if x.is_complex() else x.double()
                if x.is_floating_point() else x
                for x in inputs
            )
        )  # fmt: skip
    with torch.no_grad():
        return cv + model(inputs).double().numpy()


@pytest.mark.parametrize("which", ["shipped", "perturbed"])
def test_inference_is_the_float64_forward_within_float32_rounding(which):
    model = load_checkpoint(SHIPPED) if which == "shipped" else _perturbed()
    predictor = TransformerPredictor(model)
    rng = np.random.default_rng(5)
    worst_torch32 = 0.0
    for b, a in ((1, 1), (1, 11), (112, 11), (9, 21), (3, 2)):
        history, valid = _scenes(rng, b, a)
        want = _forward(model, history, valid, torch.float64)
        got = predictor.predict(history, valid)
        assert got.dtype == np.float64 and got.shape == want.shape == (b, a - 1, T_PRED, 2)
        np.testing.assert_allclose(got, want, rtol=0, atol=TOLERANCE)
        torch32 = _forward(model, history, valid, torch.float32)
        worst_torch32 = max(worst_torch32, float(np.abs(torch32 - want).max(initial=0.0)))
    assert 10 * worst_torch32 >= TOLERANCE


def test_inference_is_deterministic_and_a_scene_does_not_depend_on_its_batch():
    """The same input gives the same bits; a scene predicted alone is its batch's row within
    rounding (sgemm may block a batch differently)."""
    predictor = TransformerPredictor(load_checkpoint(SHIPPED))
    history, valid = _scenes(np.random.default_rng(7), 40, 11)
    batch = predictor.predict(history, valid)
    np.testing.assert_array_equal(predictor.predict(history, valid), batch)
    for b in (0, 17, 39):
        alone = predictor.predict(history[b : b + 1], valid[b : b + 1])[0]
        np.testing.assert_allclose(alone, batch[b], rtol=0, atol=TOLERANCE)


def test_weights_follow_in_place_changes_of_the_model():
    model = _perturbed()
    predictor = TransformerPredictor(model)
    history, valid = _scenes(np.random.default_rng(2), 4, 6)
    before = predictor.predict(history, valid)
    with torch.no_grad():
        model.decoder[-1].bias.add_(0.1)  # in place, as an optimiser step
    after = predictor.predict(history, valid)
    assert np.abs(after - before).max() > 0.05
    np.testing.assert_array_equal(after, TransformerPredictor(model).predict(history, valid))
    np.testing.assert_allclose(
        after, _forward(model, history, valid, torch.float64), rtol=0, atol=TOLERANCE
    )


def test_exponential_within_float64_rounding_of_numpy():
    """``_exp`` on the bounded logits' range (±30, and beyond to ±44): relative error < 1e-14
    against numpy's float64 exp (both are within a few ulp of the true value)."""
    from numba import njit

    @njit
    def exp_all(x, out):
        for k in range(x.shape[0]):
            out[k] = module._exp(x[k])

    x = np.concatenate([np.linspace(-44.0, 44.0, 200_001), [0.0, -0.0, 1e-300, 30.0, -30.0]])
    x = np.concatenate([x, np.random.default_rng(0).uniform(-44, 44, 100_000)])
    got = np.empty_like(x)
    exp_all(x, got)
    np.testing.assert_allclose(got, np.exp(x), rtol=1e-14, atol=0)


def _model_input_reference(history, valid):
    """The model input of ``ModelArrays`` in plain float64 numpy (2-vectors as complex numbers),
    and the constant-velocity positions."""
    ex = extrapolation(history, valid)
    vel = ex.velocity[..., 0] + 1j * ex.velocity[..., 1]
    speed = np.sqrt(ex.velocity[..., 0] ** 2 + ex.velocity[..., 1] ** 2)
    moving = speed > 1e-6
    heading = np.where(moving, vel / np.where(moving, speed, 1.0), 1.0)
    offsets = history - ex.anchor[..., None, :]
    rel = np.where(valid, offsets[..., 0] + 1j * offsets[..., 1], 0.0) * heading.conj()[..., None]
    arena = (ex.anchor[..., 0] + 1j * ex.anchor[..., 1]) * heading.conj() / ARENA_RADIUS
    robot = np.zeros(valid.shape[:2] + (1,))
    robot[:, 0] = 1.0
    motion = np.concatenate(
        [rel.view(np.float64), valid, speed[..., None], 0 * robot,
         arena[..., None].view(np.float64), robot],
        axis=-1,
    )  # fmt: skip
    present = ex.n_valid > 0
    now = ex.anchor + (ex.age * 0.25)[..., None] * ex.velocity
    current = np.where(present[..., None], (now - now[:, :1]) / 4.0, 0.0)
    heading = np.stack([heading.real, heading.imag], axis=-1)
    return (motion, current, ex.velocity, heading, present), ex.positions()[:, 1:]


def test_model_input_is_the_float64_formulation_rounded_to_float32():
    """Random scenes with NaN in invalid entries, agents standing still or with no valid frame:
    every float32 field within one float32 rounding of the float64 reference, cv within 1e-12."""
    rng = np.random.default_rng(1)
    for k in range(120):
        b, a = rng.integers(1, 15), rng.integers(1, 12)
        h = rng.normal(0, 3, (b, a, T_OBS, 2))
        if k % 3 == 0:  # smooth motion
            h[..., 1:, :] = h[..., :1, :] + np.cumsum(rng.normal(0, 0.2, (b, a, 4, 2)), axis=-2)
        if k % 5 == 0:
            h[:, :, 3:] = h[:, :, 2:3]  # standing still
        v = np.ones((b, a, T_OBS), bool) if k % 4 == 0 else rng.random((b, a, T_OBS)) < 0.6
        h[~v] = np.where(rng.random(h[~v].shape) < 0.3, np.nan, h[~v])
        got, got_cv = model_arrays(h, v)
        want, want_cv = _model_input_reference(h, v)
        for name, x, y in zip(got._fields, got, want, strict=True):
            assert x.shape == y.shape, name
            if name == "present":
                np.testing.assert_array_equal(x, y)
            else:
                assert x.dtype == np.float32, name
                np.testing.assert_allclose(x, y, rtol=2**-23, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(got_cv, want_cv, rtol=1e-12, atol=1e-12)
    h, v = np.zeros((1, 2, T_OBS, 2)), np.ones((1, 2, T_OBS), bool)
    h[0, 1, 2, 0] = np.inf
    with pytest.raises(ValueError, match="history"):
        model_arrays(h, v)
