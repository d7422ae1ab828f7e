"""Predictor input from recorded frames (SPEC §2, §4): observation histories and windows.

A human is observed at a frame when the frame was recorded and the human has the same identity
there as at the last observed frame t: ``human_id`` changes on an end-goal change, and the human
counts as a new person from then on, so frames before the change are invalid. The robot is
observed at every recorded frame. Frames before the start of the record are padded at the front
(with the earliest frame in the window) and marked invalid.

Window rule (ICP calibration): a window starting at frame ``tt`` observes frames tt..tt+T_obs-1
and targets frames tt+T_obs..tt+T_obs+T_pred-1. A target step is valid when the human's id there
equals its id at the last observed frame (no end-goal change in between), so a human whose
identity changes inside the target keeps its valid prefix; an id change inside the observed part
only invalidates the history before the change.

Shapes: ``B`` episodes, ``T`` frames, ``N`` humans, ``W`` windows, ``T_obs`` = ``T_pred`` = 5.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from icp_pipeline.predict.base import T_OBS, T_PRED


class Windows(NamedTuple):
    """W prediction windows (a tuple: history, valid, target, target_valid, episode_index).

    history (W, 1+N, T_obs, 2) float64, agent 0 the robot; valid (W, 1+N, T_obs) bool;
    target (W, N, T_pred, 2) float64 true human positions; target_valid (W, N, T_pred) bool;
    episode_index (W,) int64 episode of each window.
    """

    history: np.ndarray
    valid: np.ndarray
    target: np.ndarray
    target_valid: np.ndarray
    episode_index: np.ndarray


def history_from_frames(
    positions: np.ndarray, human_id: np.ndarray, frame_valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The predictor input at the last recorded frame t of one episode.

    positions: (T, 1+N, 2) robot (agent 0) and humans per frame; human_id: (T, N) int;
    frame_valid: (T,) bool recorded frames, a prefix of recorded frames (default all);
    t = the last recorded frame.
    Returns history (1+N, T_obs, 2) float64 (frames t-T_obs+1..t, padded at the front) and
    valid (1+N, T_obs) bool.
    """
    pos = np.asarray(positions, dtype=np.float64)
    ids = np.asarray(human_id)
    if pos.ndim != 3 or pos.shape[0] < 1 or pos.shape[2] != 2:
        raise ValueError(f"positions: expected shape (T, 1+N, 2), got {pos.shape}")
    if ids.shape != (pos.shape[0], pos.shape[1] - 1):
        raise ValueError(
            f"human_id: expected shape {(pos.shape[0], pos.shape[1] - 1)}, got {ids.shape}"
        )
    fv = np.ones(pos.shape[0], dtype=bool) if frame_valid is None else np.asarray(frame_valid)
    if fv.shape != (pos.shape[0],) or fv.dtype != np.bool_:
        raise ValueError(
            f"frame_valid: expected bool of shape ({pos.shape[0]},), got {fv.shape} {fv.dtype}"
        )
    t = int(fv.sum()) - 1
    if t < 0 or not np.all(fv[: t + 1]):
        raise ValueError("frame_valid: must mark a non-empty prefix of the frames")
    history = np.empty((pos.shape[1], T_OBS, 2))
    valid = np.empty((pos.shape[1], T_OBS), dtype=bool)
    _gather_history(pos, np.ascontiguousarray(ids, dtype=np.int64), t, history, valid)
    return history, valid


@njit(cache=True)
def _gather_history(positions, ids, t, history, valid):
    """Frames t-T_obs+1..t of positions (T, 1+N, 2) into history (1+N, T_obs, 2) and valid
    (1+N, T_obs): frames before 0 repeat frame 0 and are unobserved; a human's frame is valid
    when its id does not change between it and frame t (ids (T, N))."""
    t_obs = history.shape[1]
    first = t - t_obs + 1
    for k in range(t_obs):
        f = max(first + k, 0)
        for a in range(positions.shape[1]):
            history[a, k, 0] = positions[f, a, 0]
            history[a, k, 1] = positions[f, a, 1]
        valid[0, k] = first + k >= 0
    for i in range(ids.shape[1]):
        same = True  # no id change between this frame and t, walking back from t
        for k in range(t_obs - 1, -1, -1):
            f = first + k
            if f < 0:
                valid[1 + i, k] = False
                continue
            if f < t and ids[f, i] != ids[f + 1, i]:
                same = False
            valid[1 + i, k] = same


def windows(
    robot: np.ndarray,
    humans: np.ndarray,
    human_id: np.ndarray,
    n_frames: np.ndarray,
    stride: int = 3,
    min_history: int = T_OBS,
) -> Windows:
    """All windows of B recorded episodes, built at once.

    robot: (B, T, 2); humans: (B, T, N, 2); human_id: (B, T, N) int; n_frames: (B,) recorded
    frames per episode (later frames are ignored). Windows start at tt = -(T_obs - min_history)
    + k·stride, k = 0, 1, ..., and need frames up to tt+T_obs+T_pred-1 inside n_frames; with
    ``min_history`` < T_obs the first windows are padded at the front (early in an episode, with
    at least ``min_history`` observed frames). The default T_obs gives ICP's windows (SPEC §4:
    14 windows of a 50-frame episode at stride 3).
    Returns ``Windows`` with W windows ordered by episode, then start frame (window k of an
    episode starts at frame -(T_obs - min_history) + k·stride).
    """
    robot = np.asarray(robot, dtype=np.float64)
    humans = np.asarray(humans, dtype=np.float64)
    ids = np.asarray(human_id)
    n_frames = np.asarray(n_frames)
    if robot.ndim != 3 or robot.shape[2] != 2:
        raise ValueError(f"robot: expected shape (B, T, 2), got {robot.shape}")
    bsz, t_all = robot.shape[:2]
    if humans.ndim != 4 or humans.shape[:2] != (bsz, t_all) or humans.shape[3] != 2:
        raise ValueError(f"humans: expected shape ({bsz}, {t_all}, N, 2), got {humans.shape}")
    if ids.shape != humans.shape[:3]:
        raise ValueError(f"human_id: expected shape {humans.shape[:3]}, got {ids.shape}")
    if n_frames.shape != (bsz,) or np.any(n_frames < 0) or np.any(n_frames > t_all):
        raise ValueError(f"n_frames: expected ({bsz},) values in [0, {t_all}], got {n_frames}")
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride: must be a positive integer, got {stride}")
    if int(min_history) != min_history or not 1 <= min_history <= T_OBS:
        raise ValueError(f"min_history: must be an integer in [1, {T_OBS}], got {min_history}")
    span = T_OBS + T_PRED
    first = -(T_OBS - min_history)
    starts = np.arange(first, t_all - span + 1, stride)
    ok = starts[None, :] + span <= n_frames[:, None]  # (B, S)
    episode_index, start_index = np.nonzero(ok)
    tt = starts[start_index]
    n_win, n = len(tt), humans.shape[2]
    history = np.empty((n_win, 1 + n, T_OBS, 2))
    valid = np.empty((n_win, 1 + n, T_OBS), dtype=bool)
    target = np.empty((n_win, n, T_PRED, 2))
    target_valid = np.empty((n_win, n, T_PRED), dtype=bool)
    _gather_windows(
        robot,
        humans,
        np.ascontiguousarray(ids, dtype=np.int64),
        episode_index,
        tt,
        history,
        valid,
        target,
        target_valid,
    )
    return Windows(
        history=history,
        valid=valid,
        target=target,
        target_valid=target_valid,
        episode_index=episode_index.astype(np.int64),
    )


def anchored_windows(
    history: np.ndarray,
    valid: np.ndarray,
    robot: np.ndarray,
    humans: np.ndarray,
    human_id: np.ndarray,
    n_frames: np.ndarray,
    stride: int = 3,
    count: int | None = 1,
) -> Windows:
    """Windows of B simulated episodes with the real observed history prepended (ICP's
    ``windows: anchored``).

    history (1+N, T_obs, 2), valid (1+N, T_obs): the real predictor input at frame t (agent 0 the
    robot; ``history_from_frames`` of the real record), whose last frame is every episode's
    frame 0; robot (B, T, 2), humans (B, T, N, 2), human_id (B, T, N), n_frames (B,) as in
    ``windows``. Frames t-T_obs+1..t-1 of the real history, with their validity (padded frames
    early in an episode and frames before an id change stay invalid), go in front of each
    episode; windows of the joined episode start at its first frame, every ``stride`` frames, so
    window 0 of every episode is exactly the real prediction's input (real history -> simulated
    t+1..t+T_pred). ``count``: windows kept per episode from the front (None: all).
    Returns ``Windows`` ordered by episode, then start frame.
    """
    history = np.asarray(history, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    humans = np.asarray(humans, dtype=np.float64)
    if humans.ndim != 4:
        raise ValueError(f"humans: expected shape (B, T, N, 2), got {humans.shape}")
    bsz, _, n = humans.shape[:3]
    if history.shape != (1 + n, T_OBS, 2) or valid.shape != (1 + n, T_OBS):
        raise ValueError(
            f"history/valid: expected shapes {(1 + n, T_OBS, 2)} and {(1 + n, T_OBS)}, "
            f"got {history.shape} and {valid.shape}"
        )
    if count is not None and (int(count) != count or count < 1):
        raise ValueError(f"count: must be an integer >= 1 or None, got {count}")
    lead = T_OBS - 1
    ids = np.asarray(human_id)
    robot_ext = np.concatenate([np.broadcast_to(history[0, :lead], (bsz, lead, 2)), robot], 1)
    past = history[1:, :lead].transpose(1, 0, 2)  # (lead, N, 2)
    humans_ext = np.concatenate([np.broadcast_to(past, (bsz, lead, n, 2)), humans], 1)
    # the prepended frames carry the ids of frame t (episode frame 0); their own validity,
    # id changes in the real record included, comes from ``valid``
    ids_ext = np.concatenate([np.repeat(ids[:, :1], lead, axis=1), ids], 1)
    w = windows(robot_ext, humans_ext, ids_ext, np.asarray(n_frames) + lead, stride=stride)
    seen = np.ones((1 + n, robot_ext.shape[1]), dtype=bool)  # (1+N, lead+T) observed frames
    seen[:, :lead] = valid[:, :lead]
    first = np.searchsorted(w.episode_index, w.episode_index)  # first window of each episode
    k = np.arange(len(w.episode_index)) - first  # window number within its episode
    frames = k[:, None] * stride + np.arange(T_OBS)[None, :]  # (W, T_obs)
    w_valid = w.valid & seen[:, frames].transpose(1, 0, 2)
    keep = np.ones(len(k), dtype=bool) if count is None else k < count
    return Windows(
        history=w.history[keep],
        valid=w_valid[keep],
        target=w.target[keep],
        target_valid=w.target_valid[keep],
        episode_index=w.episode_index[keep],
    )


@njit(cache=True)
def _gather_windows(robot, humans, ids, episode_index, tt, history, valid, target, target_valid):
    """Fill the windows starting at frames tt (W,) of episodes episode_index (W,): frames before
    0 repeat frame 0 and are unobserved; a human's frame is valid when its id does not change
    between it and the last observed frame (counting id changes along the window)."""
    t_obs, t_pred = history.shape[2], target.shape[2]
    span = t_obs + t_pred
    n = humans.shape[2]
    changes = np.empty(span, dtype=np.int64)
    for w in range(tt.shape[0]):
        e, t0 = episode_index[w], tt[w]
        for k in range(t_obs):
            f = max(t0 + k, 0)
            history[w, 0, k, 0] = robot[e, f, 0]
            history[w, 0, k, 1] = robot[e, f, 1]
            valid[w, 0, k] = t0 + k >= 0
        for i in range(n):
            changes[0] = 0
            for k in range(1, span):
                f, g = max(t0 + k, 0), max(t0 + k - 1, 0)
                changes[k] = changes[k - 1] + (1 if ids[e, f, i] != ids[e, g, i] else 0)
            ref = changes[t_obs - 1]
            for k in range(t_obs):
                f = max(t0 + k, 0)
                history[w, 1 + i, k, 0] = humans[e, f, i, 0]
                history[w, 1 + i, k, 1] = humans[e, f, i, 1]
                valid[w, 1 + i, k] = changes[k] == ref and t0 + k >= 0
            for k in range(t_pred):
                f = t0 + t_obs + k
                target[w, i, k, 0] = humans[e, f, i, 0]
                target[w, i, k, 1] = humans[e, f, i, 1]
                target_valid[w, i, k] = changes[t_obs + k] == ref


def distinct_windows(history: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct predictor inputs among W windows, so that each is predicted once.

    history (W, A, T_obs, 2) float64, valid (W, A, T_obs) bool. Two windows are the same when
    both arrays agree bit for bit. Returns first (U,) int64: the first window of each distinct
    input, in order; inverse (W,) int64: for every window, its input's position in ``first``
    (history[first][inverse] equals history). ICP's calibration copies differ only by goal
    shifts, so windows that no shift has reached yet repeat across copies (21 % of ICP's
    calibration windows, 27 % with ``windows: matched``; docs/results/speed.md).
    """
    n_windows = len(history)
    row, row_flags = math.prod(history.shape[1:]), math.prod(valid.shape[1:])
    words = np.ascontiguousarray(history).view(np.uint64).reshape(n_windows, row)
    flags = np.ascontiguousarray(valid).view(np.uint8).reshape(n_windows, row_flags)
    first = np.empty(n_windows, dtype=np.int64)
    inverse = np.empty(n_windows, dtype=np.int64)
    count = _distinct_rows(words, flags, _row_hashes(words, flags), first, inverse)
    return first[:count], inverse


@njit(cache=True)
def _row_hashes(words, flags):
    """FNV-1a hash (W,) uint64 of each row of words (W, K) uint64 and flags (W, M) uint8."""
    hashes = np.empty(words.shape[0], dtype=np.uint64)
    for w in range(words.shape[0]):
        h = np.uint64(14695981039346656037)
        for k in range(words.shape[1]):
            h = (h ^ words[w, k]) * np.uint64(1099511628211)
        for k in range(flags.shape[1]):
            h = (h ^ np.uint64(flags[w, k])) * np.uint64(1099511628211)
        hashes[w] = h
    return hashes


@njit(cache=True)
def _distinct_rows(words, flags, hashes, first, inverse):
    """Fill first[:U] and inverse (see ``distinct_windows``) for rows of words (W, K) uint64 and
    flags (W, M) uint8 with hashes (W,); returns U. Rows are compared in full only when their
    hashes agree."""
    n_rows = words.shape[0]
    order = np.argsort(hashes, kind="mergesort")  # equal hashes in row order
    rep = np.empty(n_rows, dtype=np.int64)  # the first row equal to each row
    start = 0
    while start < n_rows:
        stop = start + 1
        while stop < n_rows and hashes[order[stop]] == hashes[order[start]]:
            stop += 1
        for a in range(start, stop):
            w = order[a]
            rep[w] = w
            for b in range(start, a):  # earlier rows of the same hash
                other = order[b]
                if rep[other] == other and _same_row(words, flags, w, other):
                    rep[w] = other
                    break
        start = stop
    count = 0
    for w in range(n_rows):
        if rep[w] == w:
            first[count] = w
            inverse[w] = count
            count += 1
        else:
            inverse[w] = inverse[rep[w]]
    return count


@njit(cache=True, inline="always")
def _same_row(words, flags, a, b):
    """Whether rows a and b of words and of flags are equal."""
    return np.array_equal(words[a], words[b]) and np.array_equal(flags[a], flags[b])
