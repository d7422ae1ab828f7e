"""Compiled inference of ``InteractionTransformer`` for small batches, bit for bit ``infer``.

One scene through ``infer`` is about thirty torch operations of a few microseconds each, more
when the dispatcher's code has left the caches between planning steps (11 agents: 0.2 ms warm,
0.5 ms inside the closed loop). Here two numba kernels around one torch call (the exponential,
MKL's vector math: not reproducible by hand) replay the float32 arithmetic of torch's CPU
kernels, measured on this machine's torch 2.13 / MKL 2024.2:
- dense layers and the pair MLP (MKL's sgemm): every output accumulated in order over the
  shared axis with fused multiply-adds from zero, then the bias (or the added matrix) added;
- the attention-weighted averages (MKL's batched matmul): the same, except that for small
  shapes (m·k·n below about 400: 384 unfused, 440 fused) every product is rounded before it is
  added; ``matmul_rounding`` asks torch once per shape which of the two it does;
- the layer norm (ATen): Welford moments in 8 lanes folded lane by lane, then
  (x - mean)·rstd·gamma + beta with the last product fused;
- the decoder's rotation (torch's complex product): the first step of each human unfused, the
  others with fused multiply-adds.

``CompiledInference.agrees`` checks each new (batch, agents) shape once against ``infer`` on the
input at hand; a shape that does not give the same bits stays on ``infer`` (counted in
``disagreements``, logged). Which path serves a batch is therefore a matter of speed only
(tests/unit/test_predict_compiled.py).

Shapes: ``B`` scenes, ``A`` = 1+N agents, ``D`` width, ``E`` pair hidden width, ``K`` = H·L
attention maps, ``P`` = B·A·A pairs, ``T_pred``.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np
import torch
from llvmlite import ir
from numba import njit
from numba.core import types
from numba.extending import intrinsic

from icp_pipeline.predict.pair_kernels import SEEN, attend_kernel, pair_features_kernel

log = logging.getLogger(__name__)


@intrinsic
def fma(typingctx, a, b, c):
    """a·b + c rounded once (LLVM's fma), in the float type of its three arguments (the same)."""
    if not (isinstance(a, types.Float) and a == b == c):
        return None
    sig = a(a, b, c)

    def codegen(context, builder, signature, args):
        kind = context.get_value_type(signature.return_type)
        fn = builder.module.declare_intrinsic("llvm.fma", [kind], ir.FunctionType(kind, [kind] * 3))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True, inline="always")
def _accumulate(row, w, source, fused):
    """row += w · source (n,), each term with a fused multiply-add or rounded first."""
    if fused:
        for c in range(row.shape[0]):
            row[c] = fma(w, source[c], row[c])
    else:
        for c in range(row.shape[0]):
            row[c] = row[c] + w * source[c]


@njit(cache=True, inline="always")
def _dense_row(x, wt, out):
    """out (N,) = x (K,) @ wt (K, N) as MKL accumulates it: in order over k, fused, from 0."""
    out[:] = 0.0
    for k in range(x.shape[0]):
        xk = x[k]
        for j in range(out.shape[0]):
            out[j] = fma(xk, wt[k, j], out[j])


@njit(cache=True)
def _dense(x, wt, bias, out, relu):
    """out (M, N) = x (M, K) @ wt (K, N) + bias (N,), then ReLU when ``relu``: torch's
    ``addmm(bias, x, wt)`` (``nn.Linear`` with weight wt.T) and ``relu_``."""
    for r in range(x.shape[0]):
        row = out[r]
        _dense_row(x[r], wt, row)
        for j in range(row.shape[0]):
            value = row[j] + bias[j]
            row[j] = 0.0 if relu and value <= 0.0 else value


@njit(cache=True)
def _left_matmul(weight, x, out, relu):
    """out (M, P) = weight (M, K) @ x (K, P) (torch's matmul, in order over k, fused, from 0),
    then ReLU when ``relu``."""
    n_out, n_in = weight.shape
    out[:] = 0.0
    for m in range(n_out):
        row = out[m]
        for k in range(n_in):
            w = weight[m, k]
            xk = x[k]
            for p in range(row.shape[0]):
                row[p] = fma(w, xk[p], row[p])
        if relu:
            for p in range(row.shape[0]):
                if row[p] <= 0.0:
                    row[p] = 0.0


@njit(cache=True)
def _bounded_logits(current, velocity, horizon, hidden_weight, logits_weight, bound):
    """The attention logits (K, P) of every pair, clamped to ±bound, before the exponential:
    logits_weight (K, E) @ relu(hidden_weight (E, F) @ features (F, P)); and the closest
    approach t_min, d_min (B, A, A) (``pair_features_kernel``). current, velocity (B, A, 2)."""
    bsz, n_agents = current.shape[:2]
    t_min = np.empty((bsz, n_agents, n_agents), dtype=np.float32)
    d_min = np.empty_like(t_min)
    logits = np.empty((logits_weight.shape[0], bsz * n_agents * n_agents), dtype=np.float32)
    feats = np.empty((hidden_weight.shape[1], logits.shape[1]), dtype=np.float32)
    pair_features_kernel(current, velocity, horizon, feats.reshape((-1, *t_min.shape)), t_min,
                         d_min)  # fmt: skip
    hidden = np.empty((hidden_weight.shape[0], logits.shape[1]), dtype=np.float32)
    _left_matmul(hidden_weight, feats, hidden, True)
    _left_matmul(logits_weight, hidden, logits, False)
    for m in range(logits.shape[0]):
        for p in range(logits.shape[1]):
            logits[m, p] = min(max(logits[m, p], -bound), bound)
    return logits, t_min, d_min


@njit(cache=True)
def _encode(scores, present, current, velocity, heading, t_min, d_min, motion, encoder, geometry,
            layers, heads, fused, x):  # fmt: skip
    """The agent encodings after the interaction layers, before the norm, into x (B·A, D).

    scores (K, B, A, A), the exponentials of the bounded logits; present (B, A); current,
    velocity (B, A, 2); heading (B, A) complex64; t_min, d_min (B, A, A) (see ``attend_kernel``);
    motion (B, A, 3·T_obs+5); encoder = (w0t, b0, w1t, b1), geometry = (wt, b); layers: per
    layer (value wt, b, ffn w0t, b0, w1t, b1); dense weights transposed (in, out); fused: how
    MKL rounds the attention-weighted pair vectors and the mixing (``matmul_rounding``).
    """
    n_maps, bsz, n_agents = scores.shape[:3]
    n_rows, d = x.shape
    weights = np.empty((bsz, n_maps, n_agents, n_agents), dtype=np.float32)
    by_query = np.empty((bsz, n_agents, n_maps, n_agents), dtype=np.float32)
    pairs = np.empty((bsz, n_agents, n_agents, SEEN), dtype=np.float32)
    attend_kernel(scores, present, current, velocity, heading, t_min, d_min, weights, by_query,
                  pairs)  # fmt: skip
    by_query = by_query.reshape((n_rows, n_maps, n_agents))
    pairs = pairs.reshape((n_rows, n_agents, SEEN))
    seen = np.zeros((n_rows, n_maps, SEEN), dtype=np.float32)
    for r in range(n_rows):  # by_query @ pairs, in order over the keys
        for k in range(n_maps):
            for j in range(n_agents):
                _accumulate(seen[r, k], by_query[r, k, j], pairs[r, j], fused[0])
    seen = seen.reshape((n_rows, n_maps * SEEN))
    hidden = np.empty((n_rows, encoder[0].shape[1]), dtype=np.float32)
    _dense(motion.reshape((n_rows, -1)), encoder[0], encoder[1], hidden, True)
    _dense(hidden, encoder[2], encoder[3], x, False)
    gathered = np.empty(d, dtype=np.float32)
    for r in range(n_rows):  # addmm(x, seen, geometry): the product, then x, then the bias
        _dense_row(seen[r], geometry[0], gathered)
        for j in range(d):
            x[r, j] = (gathered[j] + x[r, j]) + geometry[1][j]
    width = d // heads
    joined = np.empty((n_rows, 2 * d), dtype=np.float32)  # (x, mixed) as the layer's torch.cat
    value = np.empty((n_rows, d), dtype=np.float32)
    update = np.empty((n_rows, d), dtype=np.float32)
    for layer in range(len(layers)):
        value_wt, value_b, ffn0_wt, ffn0_b, ffn1_wt, ffn1_b = layers[layer]
        _dense(x, value_wt, value_b, value, False)
        joined[:, :d] = x
        for r in range(n_rows):  # weights @ value per head, in order over the keys
            b, i = r // n_agents, r % n_agents
            joined[r, d:] = 0.0
            for h in range(heads):
                mixed = joined[r, d + h * width : d + (h + 1) * width]
                for j in range(n_agents):
                    source = value[b * n_agents + j, h * width : (h + 1) * width]
                    _accumulate(mixed, weights[b, layer * heads + h, i, j], source, fused[1])
        ffn = np.empty((n_rows, ffn0_wt.shape[1]), dtype=np.float32)
        _dense(joined, ffn0_wt, ffn0_b, ffn, True)
        _dense(ffn, ffn1_wt, ffn1_b, update, False)
        for r in range(n_rows):
            for j in range(d):
                x[r, j] = x[r, j] + update[r, j]


@njit(cache=True)
def _layer_norm(x, gamma, beta, eps, out):
    """torch.layer_norm of the rows of x (M, D) float32 as ATen rounds it: each row's moments by
    Welford's updates in 8 lanes (element l, l+8, ... in lane l) folded lane by lane, then
    (x - mean)·rstd·gamma + beta with the last product fused. For D a multiple of 8 up to 128
    (one chunk of ATen's cascade)."""
    lanes = 8
    n_steps = x.shape[1] // lanes
    m1 = np.empty(lanes, dtype=np.float32)
    m2 = np.empty(lanes, dtype=np.float32)
    for r in range(x.shape[0]):
        row = x[r]
        m1[:] = 0.0
        m2[:] = 0.0
        for j in range(n_steps):
            weight = np.float32(1.0) / np.float32(j + 1)
            for lane in range(lanes):
                value = row[j * lanes + lane]
                delta = value - m1[lane]
                m1[lane] = fma(weight, delta, m1[lane])
                m2[lane] = fma(delta, value - m1[lane], m2[lane])
        count, mean, m2_sum = 0, np.float32(0.0), np.float32(0.0)
        for lane in range(lanes):  # ATen's AddMoments, lane after lane
            total = count + n_steps
            weight = np.float32(n_steps) / np.float32(total)
            delta = (np.float32(0.0) + m1[lane]) - mean
            mean = fma(weight, delta, mean)
            m2_sum = m2_sum + fma(
                delta * delta * weight, np.float32(count), np.float32(0.0) + m2[lane]
            )
            count = total
        rstd = np.float32(1.0) / np.sqrt(m2_sum / np.float32(row.shape[0]) + eps)
        for j in range(row.shape[0]):
            out[r, j] = fma((row[j] - mean) * rstd, gamma[j], beta[j])


@njit(cache=True)
def _decode(normed, decoder, heading, cv, out):
    """World-frame predictions (B, N, T_pred, 2) float64: cv (B, N, T_pred, 2) plus the decoder's
    offsets of normed (B·A, D), rotated by the unit headings (B, 2A) float32 (re, im pairs) as
    torch's complex product rounds them. decoder = (w0t, b0, w1t, b1)."""
    n_rows = normed.shape[0]
    bsz, n_humans, t_pred = cv.shape[:3]
    n_agents = n_humans + 1
    hidden = np.empty((n_rows, decoder[0].shape[1]), dtype=np.float32)
    offsets = np.empty((n_rows, decoder[2].shape[1]), dtype=np.float32)
    _dense(normed, decoder[0], decoder[1], hidden, True)
    _dense(hidden, decoder[2], decoder[3], offsets, False)
    for b in range(bsz):
        for i in range(n_humans):
            row = offsets[b * n_agents + i + 1]
            hr, hi = heading[b, 2 * i + 2], heading[b, 2 * i + 3]
            for t in range(t_pred):
                ar, ai = row[2 * t], row[2 * t + 1]
                if t == 0:
                    re, im = ar * hr - ai * hi, ar * hi + ai * hr
                else:
                    re, im = fma(ar, hr, -(ai * hi)), fma(ar, hi, ai * hr)
                out[b, i, t, 0] = cv[b, i, t, 0] + np.float64(re)
                out[b, i, t, 1] = cv[b, i, t, 1] + np.float64(im)


@njit(cache=True)
def _predict_kernel(scores, present, current, velocity, heading, t_min, d_min, motion, encoder,
                    geometry, layers, heads, fused, norm, decoder, cv):  # fmt: skip
    """Predictions (B, N, T_pred, 2) float64 from the attention scores (K, B, A, A) on: the
    interaction layers (``_encode``), the layer norm (norm = (gamma, beta, eps)) and the
    decoder (``_decode``); arguments as there."""
    bsz, n_agents = present.shape
    x = np.empty((bsz * n_agents, geometry[0].shape[1]), dtype=np.float32)
    _encode(scores, present, current, velocity, heading, t_min, d_min, motion, encoder, geometry,
            layers, heads, fused, x)  # fmt: skip
    normed = np.empty_like(x)
    _layer_norm(x, norm[0], norm[1], norm[2], normed)
    out = np.empty_like(cv)
    _decode(normed, decoder, heading.view(np.float32).reshape((bsz, 2 * n_agents)), cv, out)
    return out


_ROUNDING: dict[tuple[int, int, int], bool | None] = {}  # (m, k, n) -> matmul_rounding


def matmul_rounding(m: int, k: int, n: int) -> bool | None:
    """Whether torch's (MKL's) batched matmul of (m, k) @ (k, n) float32 matrices fuses its
    multiply-adds (True), rounds every product first (False, MKL's kernels for small shapes),
    or neither (None: the compiled path then gives other bits, and ``agrees`` keeps the shape on
    ``infer``), asked once per shape on random matrices."""
    shape = (m, k, n)
    if shape not in _ROUNDING:
        rng = np.random.default_rng(0)
        a = rng.standard_normal((2, m, k), dtype=np.float32)
        b = rng.standard_normal((2, k, n), dtype=np.float32)
        reference = torch.bmm(torch.from_numpy(a), torch.from_numpy(b)).numpy()
        _ROUNDING[shape] = None
        for fused in (True, False):
            if np.array_equal(_probe_matmul(a, b, fused), reference):
                _ROUNDING[shape] = fused
    return _ROUNDING[shape]


@njit(cache=True)
def _probe_matmul(a, b, fused):
    """a (G, m, k) @ b (G, k, n) accumulated as ``_accumulate`` does."""
    out = np.zeros((a.shape[0], a.shape[1], b.shape[2]), dtype=np.float32)
    for g in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                _accumulate(out[g, i], a[g, i, k], b[g, k], fused)
    return out


class _Weights(NamedTuple):
    """The model's parameters as float32 numpy arrays, dense weights transposed (in, out)."""

    pair_hidden: np.ndarray
    pair_logits: np.ndarray
    encoder: tuple[np.ndarray, ...]
    geometry: tuple[np.ndarray, np.ndarray]
    layers: tuple[tuple[np.ndarray, ...], ...]
    decoder: tuple[np.ndarray, ...]
    norm: tuple[np.ndarray, np.ndarray, np.float32]  # the layer norm's weight, bias and eps


def _linear(module: torch.nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(weight transposed (in, out), bias) of ``module`` as contiguous float32 copies."""
    weight = module.weight.detach().numpy()
    return np.ascontiguousarray(weight.T), module.bias.detach().numpy().copy()


class CompiledInference:
    """``cv + model.infer(inputs)`` through compiled loops, for one model.

    horizon: the closest-approach horizon and bound: the logit bound, in the model's units. The
    weights are copied when first needed and again after a parameter changed in place (torch's
    version counters: optimiser steps, ``load_state_dict``).
    """

    def __init__(self, model, horizon: float, bound: float) -> None:
        self.model, self.horizon, self.bound = model, float(horizon), float(bound)
        self.disagreements = 0  # shapes left to ``infer`` because the bits differed
        self._parameters = list(model.parameters())
        self._versions: list[int] = []
        self._weights: _Weights | None = None
        self._agrees: dict[tuple[int, int], bool] = {}

    def agrees(self, inputs, cv: np.ndarray) -> bool:
        """Whether this path gives ``infer``'s bits for the shape of ``inputs`` (B scenes of A
        agents; ``ModelInput``, cv (B, N, T_pred, 2) float64): checked on the first input of
        each shape, a disagreement logged and counted."""
        shape = tuple(inputs.present.shape)
        known = self._agrees.get(shape)
        if known is None:
            reference = cv + self.model.infer(inputs).numpy().astype(np.float64)
            known = self._agrees[shape] = np.array_equal(self.predict(inputs, cv), reference)
            if not known:
                self.disagreements += 1
                log.warning("compiled inference differs from infer for %s scenes of %s agents; "
                            "that shape stays on infer", *shape)  # fmt: skip
        return known

    def weights(self) -> _Weights:
        """The current weights (copied again when a parameter changed)."""
        versions = [p._version for p in self._parameters]
        if self._weights is None or versions != self._versions:
            self._weights, self._versions = self._copy(), versions
        return self._weights

    def _copy(self) -> _Weights:
        m = self.model
        layers = tuple(
            (*_linear(layer.value), *_linear(layer.ffn[0]), *_linear(layer.ffn[2]))
            for layer in m.layers
        )
        return _Weights(
            pair_hidden=m.pair_hidden.weight.detach().numpy().copy(),
            pair_logits=m.pair_logits.weight.detach().numpy().copy(),
            encoder=(*_linear(m.encoder[0]), *_linear(m.encoder[2])),
            geometry=_linear(m.geometry),
            layers=layers,
            decoder=(*_linear(m.decoder[0]), *_linear(m.decoder[2])),
            norm=(
                m.norm.weight.detach().numpy().copy(),
                m.norm.bias.detach().numpy().copy(),
                np.float32(m.norm.eps),
            ),
        )

    def predict(self, inputs, cv: np.ndarray) -> np.ndarray:
        """Predictions (B, N, T_pred, 2) float64 = cv + ``infer(inputs)``: ``ModelInput`` of B
        scenes, cv (B, N, T_pred, 2) float64 the constant-velocity positions."""
        w = self.weights()
        motion, current, velocity, heading, present = (t.numpy() for t in inputs)
        n_agents = present.shape[1]
        config = self.model.config
        logits, t_min, d_min = _bounded_logits(current, velocity, self.horizon, w.pair_hidden,
                                               w.pair_logits, self.bound)  # fmt: skip
        scores = torch.from_numpy(logits).exp_().numpy().reshape(-1, *t_min.shape)
        head_width = config.width // config.heads
        fused = (bool(matmul_rounding(len(scores), n_agents, SEEN)),
                 bool(matmul_rounding(n_agents, n_agents, head_width)))  # fmt: skip
        return _predict_kernel(scores, present, current, velocity, heading, t_min, d_min, motion,
                               w.encoder, w.geometry, w.layers, config.heads, fused, w.norm,
                               w.decoder, cv)  # fmt: skip
