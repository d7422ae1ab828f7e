"""Constant-velocity prediction (SPEC §2 ``cv``) and the extrapolation the transformer refines.

Per agent, from its last two valid frames l2 < l1 (not necessarily adjacent): velocity
v = (x[l1] - x[l2]) / ((l1 - l2)·Δt), prediction x[l1] + v·(t + τ - l1)·Δt for τ = 1..T_pred.
One valid frame: constant position x[l1]. No valid frame: constant at the last given position
history[..., T_obs-1, :] (non-finite values read as 0); such an agent carries no information.

Shapes: ``B`` scenes, ``A`` = 1+N agents (agent 0 the robot), ``T_obs``, ``T_pred``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from icp_pipeline.predict.base import T_OBS, T_PRED, TIME_STEP, check_input


class Extrapolation(NamedTuple):
    """Constant-velocity summary of each agent's history.

    anchor (B, A, 2) last valid position; velocity (B, A, 2) m/s; age (B, A) int64 frames from
    the anchor frame to the last frame t; n_valid (B, A) int64 valid frames.
    """

    anchor: np.ndarray
    velocity: np.ndarray
    age: np.ndarray
    n_valid: np.ndarray

    def positions(self) -> np.ndarray:
        """(B, A, T_pred, 2) constant-velocity positions at t+1..t+T_pred."""
        steps = self.age[..., None] + np.arange(1, T_PRED + 1)  # (B, A, T_pred)
        return (
            self.anchor[..., None, :] + (steps * TIME_STEP)[..., None] * self.velocity[..., None, :]
        )


def extrapolation(history: np.ndarray, valid: np.ndarray) -> Extrapolation:
    """Constant-velocity summary of validated input (history (B, A, T_obs, 2) float64, valid
    (B, A, T_obs) bool, as returned by ``check_input``)."""
    if valid.all():  # the common case, same values as the general one
        shape = valid.shape[:2]
        velocity = (history[..., -1, :] - history[..., -2, :]) / TIME_STEP
        return Extrapolation(
            history[..., -1, :], velocity, np.zeros(shape, np.int64), np.full(shape, T_OBS)
        )
    frame = np.arange(T_OBS)
    last1 = np.where(valid, frame, -1).max(axis=-1)  # (B, A), -1 when none
    valid2 = valid & (frame != last1[..., None])
    last2 = np.where(valid2, frame, -1).max(axis=-1)
    given = history[..., -1, :]
    given = np.where(np.isfinite(given), given, 0.0)
    clean = np.where(valid[..., None], history, 0.0)
    x1 = np.take_along_axis(clean, np.maximum(last1, 0)[..., None, None], axis=-2)[..., 0, :]
    x2 = np.take_along_axis(clean, np.maximum(last2, 0)[..., None, None], axis=-2)[..., 0, :]
    anchor = np.where((last1 >= 0)[..., None], x1, given)
    two = last2 >= 0
    gap = np.where(two, last1 - last2, 1) * TIME_STEP
    velocity = np.where(two[..., None], (x1 - x2) / gap[..., None], 0.0)
    age = np.where(last1 >= 0, T_OBS - 1 - last1, 0).astype(np.int64)
    return Extrapolation(anchor, velocity, age, valid.sum(axis=-1).astype(np.int64))


class ConstantVelocity:
    """The constant-velocity predictor (deterministic, no parameters)."""

    def predict(self, history: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """history (B, 1+N, T_obs, 2), valid (B, 1+N, T_obs) bool -> (B, N, T_pred, 2) float64."""
        hist, mask = check_input(history, valid)
        return extrapolation(hist[:, 1:], mask[:, 1:]).positions()
