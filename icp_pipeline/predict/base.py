"""The predictor protocol (SPEC §2) and the validation of its inputs.

Shapes: ``B`` scenes, ``N`` humans, ``1 + N`` agents with agent 0 the robot, ``T_obs`` observed
frames (oldest first), ``T_pred`` predicted frames, last dim 2 = (x, y) in metres.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

T_OBS = 5
T_PRED = 5
TIME_STEP = 0.25  # s between frames


@runtime_checkable
class Predictor(Protocol):
    """Deterministic trajectory predictor for the humans of B scenes."""

    def predict(self, history: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Predict human positions at t+1..t+T_pred.

        history: (B, 1+N, T_obs, 2) float positions, agent 0 the robot; frame T_obs-1 is t.
        valid: (B, 1+N, T_obs) bool, which entries of ``history`` are observations.
        Returns (B, N, T_pred, 2) float64 positions of the N humans.
        """
        ...


def check_input(history: object, valid: object) -> tuple[np.ndarray, np.ndarray]:
    """Validate predictor input and return it as (float64 history, bool valid).

    history: (B, 1+N, T_obs, 2) real-valued, finite wherever ``valid``; entries that are not
    valid may hold anything (NaN included). valid: (B, 1+N, T_obs) bool.
    Raises ValueError naming the argument on a wrong shape, dtype or a non-finite valid entry.
    """
    hist = np.asarray(history)
    mask = np.asarray(valid)
    if hist.ndim != 4 or hist.shape[1] < 1 or hist.shape[2:] != (T_OBS, 2):
        raise ValueError(f"history: expected shape (B, 1+N, {T_OBS}, 2), got {hist.shape}")
    if not (np.issubdtype(hist.dtype, np.floating) or np.issubdtype(hist.dtype, np.integer)):
        raise ValueError(f"history: expected a real dtype, got {hist.dtype}")
    if mask.shape != hist.shape[:3]:
        raise ValueError(f"valid: expected shape {hist.shape[:3]}, got {mask.shape}")
    if mask.dtype != np.bool_:
        raise ValueError(f"valid: expected dtype bool, got {mask.dtype}")
    hist = hist.astype(np.float64, copy=False)
    if np.any(mask & ~np.isfinite(hist).all(axis=-1)):
        raise ValueError("history: every valid entry must be finite")
    return hist, mask
