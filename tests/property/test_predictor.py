"""Predictor semantics, by effect: who is in the transformer's input matters the way an
interaction-aware predictor must. Its predictions of the humans are equivariant under a
permutation of the humans (within 1e-5 m), change when the robot moves, and change for the
others when one human is removed.

The predictor is the one the default configuration builds (the shipped checkpoint); the input
is a real crowd: frames 8..12 (T_obs = 5) of case 0 of a short 5-human job, humans close
enough to interact.
"""

import functools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_pipeline.instantiate import build_components
from icp_pipeline.pipeline import play_case

from . import configs

TOLERANCE = 1e-5  # m
N = 5
WINDOW = slice(8, 13)  # T_obs frames


@functools.cache
def setup():
    """(predictor, history (1, 1+N, T_obs, 2), valid (1, 1+N, T_obs))."""
    small = ("ni=1", "cs=2", "record=none", "simulator.limits.time_limit=4.0")
    cfg = configs.composed((f"humans={N}", "scenario.circle_radius=3.0", *small))
    spec = configs.spec(cfg)
    built = build_components(spec)
    _, result = play_case(spec, built, 0, [])
    agents = np.concatenate([result.robot[:, None], result.humans], axis=1)[WINDOW]
    history = agents.transpose(1, 0, 2)[None].copy()
    return built.predictor, history, np.ones(history.shape[:3], dtype=bool)


def predict(history: np.ndarray) -> np.ndarray:
    """(1, 1+M, T_obs, 2) -> (M, T_pred, 2)."""
    predictor, _, _ = setup()
    return predictor.predict(history, np.ones(history.shape[:3], dtype=bool))[0]


@settings(max_examples=20, deadline=None)
@given(st.permutations(range(N)))
def test_predictions_follow_a_permutation_of_the_humans(order):
    _, history, _ = setup()
    permuted = history[:, [0, *(1 + i for i in order)]]  # the robot stays agent 0
    assert np.abs(predict(permuted) - predict(history)[list(order)]).max() <= TOLERANCE


@settings(max_examples=10, deadline=None)
@given(st.floats(0.3, 1.0), st.floats(0, 2 * np.pi))
def test_predictions_change_when_the_robot_moves(distance, angle):
    _, history, _ = setup()
    moved = history.copy()
    moved[:, 0] += distance * np.array([np.cos(angle), np.sin(angle)])
    assert np.abs(predict(moved) - predict(history)).max() > 10 * TOLERANCE


@given(st.integers(0, N - 1))
@settings(max_examples=N, deadline=None)
def test_removing_a_human_changes_the_others_predictions(removed):
    _, history, _ = setup()
    kept = [i for i in range(N) if i != removed]
    without = history[:, [0, *(1 + i for i in kept)]]
    assert np.abs(predict(without) - predict(history)[kept]).max() > 10 * TOLERANCE
