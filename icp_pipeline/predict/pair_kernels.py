"""Compiled inference of the transformer's pair stages (``transformer.InteractionTransformer``).

The attention stages work on every (query i, key j) pair of a scene: about twenty elementwise
passes over (B, A, A) tensors in torch, plus stacking, broadcasting and transposing copies, which
cost the 112-scene call of an ICP iteration more than its matmuls. Here one loop over the pairs
computes the pair features, and one the softmax weights (in two layouts) and the pair vectors
they average, in the query's frame. The small matmuls, the exponential and the weighted average
(a batched matmul) stay in torch (vectorised, faster than a compiled scalar loop).

Values agree with the float64 evaluation of ``InteractionTransformer.forward`` (the training
path, the reference) within 5e-6 m, closer than ``forward`` in float32, whose Gram-matrix
distances lose digits (up to 3e-4 m); the geometry here is computed directly in float64
(tests/unit/test_predict.py).

Shapes: ``B`` scenes, ``A`` agents, ``K`` = H·L attention maps, ``F`` = 9 pair features.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# per attention map: the attention-weighted relative position, velocity, closest-approach offset
# and its direction, each a 2-vector in the query's frame
SEEN = 8


@njit(cache=True, error_model="numpy")
def pair_features_kernel(current, velocity, horizon, feats, t_min, d_min):
    """``transformer.pair_features`` into preallocated arrays.

    current, velocity (B, A, 2) float32 (model units); horizon: the closest-approach horizon in
    model time units. Writes feats (F, B, A, A), t_min, d_min (B, A, A) float32.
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
                scale = 1.0 / (dist + 0.1)
                feats[0, b, i, j] = dist
                feats[1, b, i, j] = math.sqrt(speed2)
                feats[2, b, i, j] = dp_dv * scale
                feats[3, b, i, j] = toward_i * scale
                feats[4, b, i, j] = toward_j * scale
                feats[5, b, i, j] = t
                feats[6, b, i, j] = d_min[b, i, j] = math.sqrt(
                    max(dist2 + t * (2.0 * dp_dv + t * speed2), 0.0)
                )
                feats[7, b, i, j] = 1.0 if j == 0 else 0.0
                feats[8, b, i, j] = 1.0
                t_min[b, i, j] = t


@njit(cache=True, error_model="numpy")
def attend_kernel(
    scores, present, current, velocity, heading, t_min, d_min, weights, by_query, pairs
):
    """Normalised attention weights and the pair vectors they average, in the query's frame.

    scores (K, B, A, A) float32: exp of the bounded logits; present (B, A) bool: keys that are
    not present get weight 0, except the query itself (each row keeps a key); current, velocity
    (B, A, 2) float32; heading (B, A) complex64; t_min, d_min (B, A, A) from
    ``pair_features_kernel``. Writes float32 weights (B, K, A, A),
    rows summing to 1, the same as by_query (B, A, K, A), and pairs (B, A, A, 8): for query i and
    key j, (key - query) position and velocity, the closest-approach offset and offset /
    (d_min + 0.1), four 2-vectors rotated by conj(heading) of the query. The attention-weighted
    pair vectors of the model are then one batched matmul, by_query @ pairs.
    """
    n_maps, bsz, n_agents = scores.shape[:3]
    for b in range(bsz):
        for i in range(n_agents):
            hx, hy = np.float64(heading[b, i].real), np.float64(heading[b, i].imag)
            for j in range(n_agents):
                rpx = np.float64(current[b, j, 0]) - current[b, i, 0]
                rpy = np.float64(current[b, j, 1]) - current[b, i, 1]
                rvx = np.float64(velocity[b, j, 0]) - velocity[b, i, 0]
                rvy = np.float64(velocity[b, j, 1]) - velocity[b, i, 1]
                cx, cy = rpx + rvx * t_min[b, i, j], rpy + rvy * t_min[b, i, j]
                inv = 1.0 / (d_min[b, i, j] + 0.1)
                out = pairs[b, i, j]
                # (x + iy)·conj(hx + i·hy) for the four 2-vectors
                out[0], out[1] = rpx * hx + rpy * hy, rpy * hx - rpx * hy
                out[2], out[3] = rvx * hx + rvy * hy, rvy * hx - rvx * hy
                out[4], out[5] = cx * hx + cy * hy, cy * hx - cx * hy
                out[6], out[7] = inv * out[4], inv * out[5]
            for k in range(n_maps):
                total = 0.0
                for j in range(n_agents):
                    if present[b, j] or j == i:
                        total += scores[k, b, i, j]
                inv_total = 1.0 / total
                for j in range(n_agents):
                    w = scores[k, b, i, j] * inv_total if present[b, j] or j == i else 0.0
                    weights[b, k, i, j] = by_query[b, i, k, j] = w
