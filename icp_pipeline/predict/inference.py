"""The transformer's inference: ``InteractionTransformer.forward`` in numba and OpenBLAS, float32,
every operation's order written out here or pinned by the numerics contract. This is the one
implementation of the predictor on the results path.

torch's CPU kernels choose their arithmetic by CPU (MKL's sgemm and ATen's vector loops differ
between AVX-512 and AVX2 machines, and between Intel and AMD), so the same checkpoint would give
other predictions, and other episodes, on another machine. Here the arithmetic is written out:

- every dense layer is one OpenBLAS sgemm (2-4x a compiled loop here), then the bias: its
  kernels choose their order by CPU, so the contract pins them (``OPENBLAS_CORETYPE=Haswell``,
  one thread; numerics.py);
- the attention-weighted sums accumulate each output from 0 over the keys in index order, one
  fused multiply-add per term;
- the softmax's exponential is ``_exp``, a polynomial in float64 (no libm, no SVML), its logits
  bounded to ±30 (the model's own bound), masked keys weight 0;
- the pair geometry and the rotations are computed in float64 and rounded to float32 once;
- the layer norm's moments are float64 sums in index order.

Apart from sgemm, IEEE arithmetic with no reassociation (no ``fastmath``) gives the same bits
whichever CPU numba compiles for (numerics.py). Accuracy: against a float64 torch forward of
the same checkpoint (tests/unit/test_inference.py).

Shapes: ``B`` scenes, ``A`` = 1+N agents, ``N`` humans, ``D`` width, ``E`` pair hidden width,
``K`` = H·L attention maps, ``F`` = 9 pair features, ``P`` = B·A·A pairs, ``T_pred``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import types
from numba.extending import intrinsic

# per attention map: the attention-weighted relative position, velocity, closest-approach offset
# and its direction, each a 2-vector in the query's frame (``_attention`` sums the eight in
# registers)
SEEN = 8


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


@intrinsic
def _bits_to_float(typingctx, bits):
    """The float64 whose IEEE bits are the int64 ``bits``."""
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(bits), codegen


_LOG2E = 1.4426950408889634
_LN2_HI = 0.6931471803691238  # ln 2 split so that n·_LN2_HI is exact for |n| < 2**20
_LN2_LO = 1.9082149292705877e-10
# 1/k! for k = 11 down to 2 (Horner; the last two terms, 1 and 1, are written out)
_C11, _C10, _C9, _C8, _C7, _C6, _C5, _C4, _C3, _C2 = (
    1.0 / math.factorial(k) for k in range(11, 1, -1)
)


@njit(cache=True, inline="always")
def _exp(x):
    """exp(x) for float64 x with |x| <= 44: 2**n · p(r), n = round(x / ln 2), r = x - n·ln 2
    (two steps), p the Taylor polynomial of degree 11 by Horner's rule with fused multiply-adds
    (straight-line code: a loop over x vectorises). Relative error below 1e-14."""
    n = np.floor(x * _LOG2E + 0.5)
    r = fma(n, -_LN2_HI, x)
    r = fma(n, -_LN2_LO, r)
    p = fma(fma(fma(fma(fma(_C11, r, _C10), r, _C9), r, _C8), r, _C7), r, _C6)
    p = fma(fma(fma(fma(fma(fma(p, r, _C5), r, _C4), r, _C3), r, _C2), r, 1.0), r, 1.0)
    return p * _bits_to_float((np.int64(n) + 1023) << 52)  # 2**n


@njit(cache=True)
def _dense(x, wt, bias, out, relu):
    """out (M, N) = x (M, K) @ wt (K, N) + bias (N,), then ReLU when ``relu``; x, wt, out
    C-contiguous float32. The product is OpenBLAS's sgemm (scipy's build, through numba's
    ``np.dot``), whose kernels and thread count the numerics contract pins."""
    np.dot(x, wt, out)
    for q in range(out.shape[0]):
        for j in range(out.shape[1]):
            value = out[q, j] + bias[j]
            out[q, j] = value if not relu or value > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _pair_features(current, velocity, horizon, feats, t_min, d_min):
    """``transformer.pair_features`` into preallocated arrays, the geometry in float64.

    current, velocity (B, A, 2) float32 (model units); horizon: the closest-approach horizon in
    model time units. Writes feats (B, A, A, F), t_min, d_min (B, A, A) float32.
    """
    bsz, n_agents = current.shape[:2]
    for b in range(bsz):
        for i in range(n_agents):
            pix, piy = np.float64(current[b, i, 0]), np.float64(current[b, i, 1])
            vix, viy = np.float64(velocity[b, i, 0]), np.float64(velocity[b, i, 1])
            for j in range(n_agents):
                dpx, dpy = current[b, j, 0] - pix, current[b, j, 1] - piy
                dvx, dvy = velocity[b, j, 0] - vix, velocity[b, j, 1] - viy
                dist2 = dpx * dpx + dpy * dpy
                speed2 = dvx * dvx + dvy * dvy
                toward_i = dpx * vix + dpy * viy  # (p_j - p_i)·v_i
                toward_j = dpx * velocity[b, j, 0] + dpy * velocity[b, j, 1]
                dp_dv = toward_j - toward_i
                t = min(max(-dp_dv / (speed2 + 1e-3), 0.0), horizon)
                dist = math.sqrt(dist2)
                out = feats[b, i, j]
                scale = 1.0 / (dist + 0.1)
                out[0] = dist
                out[1] = math.sqrt(speed2)
                out[2] = dp_dv * scale
                out[3] = toward_i * scale
                out[4] = toward_j * scale
                out[5] = t
                out[6] = d_min[b, i, j] = math.sqrt(
                    max(dist2 + t * (2.0 * dp_dv + t * speed2), 0.0)
                )
                out[7] = 1.0 if j == 0 else 0.0
                out[8] = 1.0
                t_min[b, i, j] = t


@njit(cache=True)
def _attention(current, velocity, heading, present, hidden_weight, logits_weight, horizon, bound):
    """Attention weights (B, A, A, K) float32 of query i on key j in map k, and the
    attention-weighted pair vectors (B·A, K·SEEN) float32 in the query's frame.

    current, velocity, heading (B, A, 2) float32 (model units; heading a unit vector), present
    (B, A) bool. The logits are relu(features (P, F) @ hidden_weight (F, E)) @ logits_weight
    (E, K) (``_pair_features``; ``_dense`` with a zero bias), clamped to ±bound; weights
    exp(logit) · (1 / Σ over the keys that are present, and the query itself), others 0. The
    pair vectors of query i and key j are (key - query) position and velocity, the
    closest-approach offset and offset / (d_min + 0.1), rotated by the query's heading; each
    map's weighted sum runs over j in order.
    """
    bsz, n_agents = present.shape
    n_maps = logits_weight.shape[1]
    t_min = np.empty((bsz, n_agents, n_agents), dtype=np.float32)
    d_min = np.empty_like(t_min)
    n_pairs = bsz * n_agents * n_agents
    feats = np.empty((n_pairs, hidden_weight.shape[0]), dtype=np.float32)
    _pair_features(current, velocity, horizon, feats.reshape((*t_min.shape, -1)), t_min, d_min)
    hidden = np.empty((n_pairs, hidden_weight.shape[1]), dtype=np.float32)
    _dense(feats, hidden_weight, np.zeros(hidden.shape[1], np.float32), hidden, True)
    logits = np.empty((n_pairs, n_maps), dtype=np.float32)
    _dense(hidden, logits_weight, np.zeros(n_maps, np.float32), logits, False)
    flat = logits.reshape(-1)
    scores = np.empty(flat.shape[0])
    for p in range(flat.shape[0]):  # one vectorised pass over every pair; masked keys below
        scores[p] = _exp(min(max(np.float64(flat[p]), -bound), bound))
    scores = scores.reshape((bsz, n_agents, n_agents, n_maps))
    weights = np.empty((bsz, n_agents, n_agents, n_maps), dtype=np.float32)
    seen = np.zeros((bsz * n_agents, n_maps * SEEN), dtype=np.float32)
    pairs = np.empty((n_agents, SEEN), dtype=np.float32)
    kept = np.empty((n_agents, n_maps))
    totals = np.empty(n_maps)
    for b in range(bsz):
        for i in range(n_agents):
            hx, hy = np.float64(heading[b, i, 0]), np.float64(heading[b, i, 1])
            for j in range(n_agents):
                rpx = np.float64(current[b, j, 0]) - current[b, i, 0]
                rpy = np.float64(current[b, j, 1]) - current[b, i, 1]
                rvx = np.float64(velocity[b, j, 0]) - velocity[b, i, 0]
                rvy = np.float64(velocity[b, j, 1]) - velocity[b, i, 1]
                cx, cy = rpx + rvx * t_min[b, i, j], rpy + rvy * t_min[b, i, j]
                inv = 1.0 / (d_min[b, i, j] + 0.1)
                # (x + iy)·conj(hx + i·hy) for the four 2-vectors
                ox, oy = cx * hx + cy * hy, cy * hx - cx * hy
                pairs[j, 0], pairs[j, 1] = rpx * hx + rpy * hy, rpy * hx - rpx * hy
                pairs[j, 2], pairs[j, 3] = rvx * hx + rvy * hy, rvy * hx - rvx * hy
                pairs[j, 4], pairs[j, 5] = ox, oy
                pairs[j, 6], pairs[j, 7] = inv * ox, inv * oy
            totals[:] = 0.0  # every map's sum over the keys, j in order
            for j in range(n_agents):
                keep = present[b, j] or j == i
                for k in range(n_maps):
                    kept[j, k] = scores[b, i, j, k] if keep else 0.0
                    totals[k] += kept[j, k]
            for k in range(n_maps):
                totals[k] = 1.0 / totals[k]
            for j in range(n_agents):
                for k in range(n_maps):
                    weights[b, i, j, k] = np.float32(kept[j, k] * totals[k])
            out = seen[b * n_agents + i]
            for k in range(n_maps):  # each map's sum over the keys in order (in registers)
                s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = np.float32(0.0)
                for j in range(n_agents):
                    w = weights[b, i, j, k]
                    s0, s1 = fma(w, pairs[j, 0], s0), fma(w, pairs[j, 1], s1)
                    s2, s3 = fma(w, pairs[j, 2], s2), fma(w, pairs[j, 3], s3)
                    s4, s5 = fma(w, pairs[j, 4], s4), fma(w, pairs[j, 5], s5)
                    s6, s7 = fma(w, pairs[j, 6], s6), fma(w, pairs[j, 7], s7)
                at = k * SEEN
                out[at], out[at + 1], out[at + 2], out[at + 3] = s0, s1, s2, s3
                out[at + 4], out[at + 5], out[at + 6], out[at + 7] = s4, s5, s6, s7
    return weights, seen


@njit(cache=True)
def _mix(weights, value, heads, n_agents, out):
    """out (B·A, D) = per head h, the weights (B, A, A, H) of map h @ that head's slice of value
    (B·A, D), accumulated over the keys in order with fused multiply-adds from 0."""
    width = value.shape[1] // heads
    out[:] = 0.0
    for r in range(out.shape[0]):
        b, i = r // n_agents, r % n_agents
        for h in range(heads):
            at = h * width
            for j in range(n_agents):
                w, key = weights[b, i, j, h], b * n_agents + j
                for c in range(at, at + width):
                    out[r, c] = fma(w, value[key, c], out[r, c])


@njit(cache=True)
def _layer_norm(x, gamma, beta, eps, out):
    """The rows of x (M, D) normalised: (x - mean) / sqrt(var + eps) · gamma + beta, the moments
    float64 sums over the row in order (the biased variance, as torch's layer norm)."""
    width = x.shape[1]
    for r in range(x.shape[0]):
        total = 0.0
        for j in range(width):
            total += x[r, j]
        mean = total / width
        square = 0.0
        for j in range(width):
            d = x[r, j] - mean
            square += d * d
        rstd = 1.0 / math.sqrt(square / width + eps)
        for j in range(width):
            out[r, j] = (x[r, j] - mean) * rstd * gamma[j] + beta[j]


@njit(cache=True)
def _forward(motion, current, velocity, heading, present, cv, horizon, bound, pair_hidden,
             pair_logits, encoder, geometry, layers, heads, norm, decoder):  # fmt: skip
    """Predictions (B, N, T_pred, 2) float64: cv (B, N, T_pred, 2) plus the model's offsets,
    rotated to the world frame. Model input as ``transformer.model_arrays``; weights as
    ``Weights`` (dense weights transposed (in, out))."""
    bsz, n_agents = present.shape
    n_rows = bsz * n_agents
    weights, seen = _attention(current, velocity, heading, present, pair_hidden, pair_logits,
                               horizon, bound)  # fmt: skip
    d = geometry[0].shape[1]
    hidden = np.empty((n_rows, encoder[0].shape[1]), dtype=np.float32)
    _dense(motion.reshape((n_rows, -1)), encoder[0], encoder[1], hidden, True)
    x = np.empty((n_rows, d), dtype=np.float32)
    _dense(hidden, encoder[2], encoder[3], x, False)
    gathered = np.empty((n_rows, d), dtype=np.float32)
    _dense(seen, geometry[0], geometry[1], gathered, False)
    x += gathered
    value = np.empty((n_rows, d), dtype=np.float32)
    joined = np.empty((n_rows, 2 * d), dtype=np.float32)  # (x, mixed)
    mixed = np.empty((n_rows, d), dtype=np.float32)
    for layer in range(len(layers)):
        value_wt, value_b, ffn0_wt, ffn0_b, ffn1_wt, ffn1_b = layers[layer]
        _dense(x, value_wt, value_b, value, False)
        _mix(weights[..., layer * heads : (layer + 1) * heads], value, heads, n_agents, mixed)
        joined[:, :d] = x
        joined[:, d:] = mixed
        ffn = np.empty((n_rows, ffn0_wt.shape[1]), dtype=np.float32)
        _dense(joined, ffn0_wt, ffn0_b, ffn, True)
        _dense(ffn, ffn1_wt, ffn1_b, gathered, False)
        x += gathered
    normed = np.empty_like(x)
    _layer_norm(x, norm[0], norm[1], norm[2], normed)
    hidden = np.empty((n_rows, decoder[0].shape[1]), dtype=np.float32)
    _dense(normed, decoder[0], decoder[1], hidden, True)
    offsets = np.empty((n_rows, decoder[2].shape[1]), dtype=np.float32)
    _dense(hidden, decoder[2], decoder[3], offsets, False)
    out = np.empty_like(cv)
    for b in range(bsz):
        for i in range(cv.shape[1]):
            row = offsets[b * n_agents + i + 1]
            hr, hi = np.float64(heading[b, i + 1, 0]), np.float64(heading[b, i + 1, 1])
            for t in range(cv.shape[2]):
                ar, ai = np.float64(row[2 * t]), np.float64(row[2 * t + 1])
                out[b, i, t, 0] = cv[b, i, t, 0] + (ar * hr - ai * hi)
                out[b, i, t, 1] = cv[b, i, t, 1] + (ar * hi + ai * hr)
    return out


class Weights(NamedTuple):
    """A model's parameters as float32 numpy arrays, dense weights transposed (in, out)."""

    pair_hidden: np.ndarray  # (F, E)
    pair_logits: np.ndarray  # (E, K)
    encoder: tuple[np.ndarray, ...]  # (w0t, b0, w1t, b1)
    geometry: tuple[np.ndarray, np.ndarray]  # (wt, b)
    layers: tuple[tuple[np.ndarray, ...], ...]  # per layer (value wt, b, ffn w0t, b0, w1t, b1)
    decoder: tuple[np.ndarray, ...]  # (w0t, b0, w1t, b1)
    norm: tuple[np.ndarray, np.ndarray, float]  # the layer norm's weight, bias and eps


def _linear(module) -> tuple[np.ndarray, np.ndarray]:
    """(weight transposed (in, out), bias) of an ``nn.Linear`` as contiguous float32 copies."""
    weight = module.weight.detach().numpy()
    return np.ascontiguousarray(weight.T), module.bias.detach().numpy().copy()


def _padded(weight_t: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A dense layer's outputs padded with zero columns to a multiple of 8 (whole SIMD vectors
    for the last layer's 2·T_pred outputs; the padding is never read)."""
    extra = -weight_t.shape[1] % 8
    return np.pad(weight_t, ((0, 0), (0, extra))), np.pad(bias, (0, extra))


def weights_of(model) -> Weights:
    """The ``Weights`` of an ``InteractionTransformer`` (copies)."""
    layers = tuple(
        (*_linear(layer.value), *_linear(layer.ffn[0]), *_linear(layer.ffn[2]))
        for layer in model.layers
    )
    return Weights(
        pair_hidden=np.ascontiguousarray(model.pair_hidden.weight.detach().numpy().T),
        pair_logits=np.ascontiguousarray(model.pair_logits.weight.detach().numpy().T),
        encoder=(*_linear(model.encoder[0]), *_linear(model.encoder[2])),
        geometry=_linear(model.geometry),
        layers=layers,
        decoder=(*_linear(model.decoder[0]), *_padded(*_linear(model.decoder[2]))),
        norm=(
            model.norm.weight.detach().numpy().copy(),
            model.norm.bias.detach().numpy().copy(),
            float(model.norm.eps),
        ),
    )


class Inference:
    """Predictions of one ``InteractionTransformer`` through ``_forward``.

    horizon: the closest-approach horizon and bound: the logit bound, in the model's units; heads
    per layer. The weights are copied when first needed and again after a parameter changed in
    place (torch's version counters: optimiser steps, ``load_state_dict``).
    """

    def __init__(self, model, horizon: float, bound: float) -> None:
        self.model, self.horizon, self.bound = model, float(horizon), float(bound)
        self._parameters = list(model.parameters())
        self._versions: list[int] = []
        self._weights: Weights | None = None

    def weights(self) -> Weights:
        """The current weights (copied again when a parameter changed)."""
        versions = [p._version for p in self._parameters]
        if self._weights is None or versions != self._versions:
            self._weights, self._versions = weights_of(self.model), versions
        return self._weights

    def predict(self, arrays, cv: np.ndarray) -> np.ndarray:
        """Predictions (B, N, T_pred, 2) float64 of ``transformer.ModelArrays`` of B scenes and
        cv (B, N, T_pred, 2) float64, the constant-velocity positions."""
        w = self.weights()
        return _forward(*arrays, cv, self.horizon, self.bound, w.pair_hidden, w.pair_logits,
                        w.encoder, w.geometry, w.layers, self.model.config.heads, w.norm,
                        w.decoder)  # fmt: skip
