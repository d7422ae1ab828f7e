import numpy as np
import pytest
import torch

from icp_pipeline.predict import (
    T_OBS,
    T_PRED,
    TIME_STEP,
    ConstantVelocity,
    InteractionTransformer,
    ModelConfig,
    Predictor,
    TransformerPredictor,
    Windows,
    history_from_frames,
    load_checkpoint,
    save_checkpoint,
    windows,
)


def straight_scene(b=3, n=4, seed=0):
    """B scenes of 1+N agents moving on straight lines: history (B, 1+N, 5, 2), velocities."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-5, 5, size=(b, 1 + n, 1, 2))
    vel = rng.uniform(-1.5, 1.5, size=(b, 1 + n, 1, 2))
    t = (np.arange(T_OBS) * TIME_STEP)[None, None, :, None]
    return start + vel * t, vel


@pytest.fixture(scope="module")
def model():
    return InteractionTransformer(ModelConfig(), torch.Generator().manual_seed(3))


@pytest.fixture(scope="module")
def perturbed_model():
    """The model with a non-zero decoder so that offsets depend on the input."""
    m = InteractionTransformer(ModelConfig(), torch.Generator().manual_seed(3))
    with torch.no_grad():
        m.decoder[-1].weight.uniform_(-0.3, 0.3, generator=torch.Generator().manual_seed(4))
    return m


def test_cv_exact_on_straight_lines():
    history, vel = straight_scene()
    valid = np.ones(history.shape[:3], dtype=bool)
    pred = ConstantVelocity().predict(history, valid)
    assert pred.shape == (3, 4, T_PRED, 2) and pred.dtype == np.float64
    tau = (np.arange(1, T_PRED + 1) * TIME_STEP)[None, None, :, None]
    np.testing.assert_allclose(pred, history[:, 1:, -1:] + vel[:, 1:] * tau, atol=1e-12)


def test_cv_uses_last_two_valid_frames_and_degenerate_cases():
    history, vel = straight_scene(b=1, n=3)
    valid = np.ones(history.shape[:3], dtype=bool)
    valid[0, 1, [1, 3]] = False  # gap: frames 2 and 4 valid, still exact
    valid[0, 2, :4] = False  # one valid frame: constant position
    valid[0, 3] = False  # none valid: constant at the last given position
    history[0, 3, :, :] = np.nan
    history[0, 3, -1] = (1.0, 2.0)
    pred = ConstantVelocity().predict(history, valid)
    tau = (np.arange(1, T_PRED + 1) * TIME_STEP)[:, None]
    np.testing.assert_allclose(pred[0, 0], history[0, 1, -1] + vel[0, 1, 0] * tau, atol=1e-12)
    np.testing.assert_allclose(pred[0, 1], np.repeat(history[0, 2, -1:], T_PRED, axis=0))
    np.testing.assert_allclose(pred[0, 2], np.repeat([[1.0, 2.0]], T_PRED, axis=0))


def test_predictors_satisfy_protocol(model):
    assert isinstance(ConstantVelocity(), Predictor)
    assert isinstance(TransformerPredictor(model), Predictor)


@pytest.mark.parametrize("make", [lambda m: ConstantVelocity(), lambda m: TransformerPredictor(m)])
def test_input_validation_names_the_argument(make, model):
    predictor = make(model)
    history, _ = straight_scene(b=2, n=2)
    valid = np.ones(history.shape[:3], dtype=bool)
    with pytest.raises(ValueError, match="history"):
        predictor.predict(history[:, :, :4], valid[:, :, :4])
    with pytest.raises(ValueError, match="valid"):
        predictor.predict(history, valid[:, :2])
    with pytest.raises(ValueError, match="valid"):
        predictor.predict(history, valid.astype(np.int64))
    bad = history.copy()
    bad[0, 1, 2, 0] = np.inf
    with pytest.raises(ValueError, match="history"):
        predictor.predict(bad, valid)
    with pytest.raises(ValueError, match="history"):
        predictor.predict(history.astype(str), valid)
    bad_valid = valid.copy()
    bad_valid[0, 1, 2] = False  # the non-finite entry is not valid: accepted
    assert np.all(np.isfinite(predictor.predict(bad, bad_valid)))


def test_transformer_shapes_finite_on_short_and_invalid_histories(perturbed_model):
    history, _ = straight_scene(b=4, n=5)
    valid = np.ones(history.shape[:3], dtype=bool)
    valid[0, :, :4] = False  # first frame of an episode
    valid[1, 2:, :2] = False  # short histories
    valid[2, 3] = False  # an absent human
    history[2, 3] = np.nan
    valid[3] = False  # nothing valid at all
    history[3] = np.nan
    pred = TransformerPredictor(perturbed_model).predict(history, valid)
    assert pred.shape == (4, 5, T_PRED, 2) and pred.dtype == np.float64
    assert np.all(np.isfinite(pred))
    empty = TransformerPredictor(perturbed_model).predict(history[:, :1], valid[:, :1])
    assert empty.shape == (4, 0, T_PRED, 2)


def test_masked_entries_do_not_influence_predictions(perturbed_model):
    predictor = TransformerPredictor(perturbed_model)
    history, _ = straight_scene(b=2, n=5, seed=1)
    valid = np.ones(history.shape[:3], dtype=bool)
    valid[:, 2] = False  # human 2 (agent 2) fully masked
    valid[:, 4, :3] = False  # human 4 partly masked
    base = predictor.predict(history, valid)
    changed = history.copy()
    changed[:, 2] += np.random.default_rng(0).normal(size=changed[:, 2].shape) * 3.0
    changed[:, 4, :3] = -100.0
    out = predictor.predict(changed, valid)
    others = [0, 2, 3, 4]  # humans other than the masked one (agent 2 = human 1)
    np.testing.assert_array_equal(out[:, others], base[:, others])
    # the masked human's own prediction is its constant position, not something learned from noise
    assert np.all(np.isfinite(out))
    # an unmasked change does move the others (the model is interaction-aware)
    moved = history.copy()
    moved[:, 3] += 0.5
    assert not np.allclose(predictor.predict(moved, valid)[:, 0], base[:, 0])


def test_transformer_is_deterministic_and_rotation_equivariant(perturbed_model):
    predictor = TransformerPredictor(perturbed_model)
    history, _ = straight_scene(b=3, n=4, seed=2)
    valid = np.ones(history.shape[:3], dtype=bool)
    valid[0, 2, :2] = False
    a, b = predictor.predict(history, valid), predictor.predict(history, valid)
    np.testing.assert_array_equal(a, b)
    angle = 0.7  # rotating the scene about the arena centre rotates the predictions
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    rotated = predictor.predict(history @ rot.T, valid)
    np.testing.assert_allclose(rotated, a @ rot.T, atol=1e-4)


def test_untrained_model_predicts_constant_velocity(model):
    history, _ = straight_scene(b=2, n=3, seed=4)
    valid = np.ones(history.shape[:3], dtype=bool)
    np.testing.assert_allclose(
        TransformerPredictor(model).predict(history, valid),
        ConstantVelocity().predict(history, valid),
        atol=1e-12,
    )


def test_checkpoint_round_trip(tmp_path, perturbed_model):
    path = tmp_path / "m.pt"
    save_checkpoint(perturbed_model, path)
    loaded = TransformerPredictor.from_checkpoint(path)
    history, _ = straight_scene(b=2, n=3, seed=5)
    valid = np.ones(history.shape[:3], dtype=bool)
    np.testing.assert_array_equal(
        loaded.predict(history, valid),
        TransformerPredictor(perturbed_model, retain_memory=False).predict(history, valid),
    )
    assert isinstance(torch.load(path, weights_only=True), dict)


def test_missing_or_corrupt_checkpoint_is_a_clear_error(tmp_path, model):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="garbage.pt"):
        load_checkpoint(garbage)
    save_checkpoint(model, tmp_path / "good.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes((tmp_path / "good.pt").read_bytes()[:500])
    with pytest.raises(ValueError, match="truncated.pt"):
        load_checkpoint(truncated)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(ValueError, match="other.pt"):
        load_checkpoint(other)
    broken = tmp_path / "broken.pt"
    payload = torch.load(tmp_path / "good.pt", weights_only=True)
    payload["state_dict"].pop("decoder.0.weight")
    torch.save(payload, broken)
    with pytest.raises(ValueError, match="broken.pt"):
        load_checkpoint(broken)


def test_shipped_checkpoint_loads():
    predictor = TransformerPredictor.from_checkpoint()
    history, _ = straight_scene(b=1, n=10)
    pred = predictor.predict(history, np.ones(history.shape[:3], dtype=bool))
    assert pred.shape == (1, 10, T_PRED, 2) and np.all(np.isfinite(pred))


def test_history_from_frames_pads_and_invalidates_before_id_change():
    t, n = 3, 2
    positions = np.arange(t * (1 + n) * 2, dtype=float).reshape(t, 1 + n, 2)
    ids = np.array([[0, 1], [0, 5], [0, 5]])  # human 1 gets a new id at frame 1
    history, valid = history_from_frames(positions, ids)
    assert history.shape == (1 + n, T_OBS, 2) and valid.shape == (1 + n, T_OBS)
    np.testing.assert_array_equal(valid[0], [False, False, True, True, True])
    np.testing.assert_array_equal(valid[1], [False, False, True, True, True])
    np.testing.assert_array_equal(valid[2], [False, False, False, True, True])
    np.testing.assert_array_equal(history[:, 2:], positions.transpose(1, 0, 2))
    # a recorded prefix: the window ends at the last recorded frame
    frame_valid = np.array([True, True, False])
    history2, valid2 = history_from_frames(positions, ids, frame_valid)
    np.testing.assert_array_equal(history2[:, -2:], positions[:2].transpose(1, 0, 2))
    np.testing.assert_array_equal(valid2[2], [False, False, False, False, True])
    with pytest.raises(ValueError, match="frame_valid"):
        history_from_frames(positions, ids, np.array([True, False, True]))
    with pytest.raises(ValueError, match="human_id"):
        history_from_frames(positions, ids[:, :1])


def test_history_from_frames_equals_the_window_ending_at_the_last_frame():
    """The real predictor input at frame t is the calibration window (``windows``, an
    independent gather) whose last observed frame is t, with id changes and front padding."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        t_all, n = int(rng.integers(T_PRED + 1, 20)), int(rng.integers(0, 5))
        frames = rng.normal(size=(t_all, 1 + n, 2))
        ids = np.cumsum(rng.random((t_all, n)) < 0.2, axis=0) * 10 + np.arange(n)
        w = windows(frames[None, :, 0], frames[None, :, 1:], ids[None], np.array([t_all]),
                    stride=1, min_history=1)  # fmt: skip
        for t in range(t_all - T_PRED):  # window t ends at frame t
            history, valid = history_from_frames(frames[: t + 1], ids[: t + 1])
            np.testing.assert_array_equal(valid, w.valid[t])
            np.testing.assert_array_equal(history, w.history[t])


def test_windows_on_a_hand_built_case():
    b, t, n = 2, 14, 2
    robot = np.zeros((b, t, 2))
    robot[..., 0] = np.arange(t)
    humans = np.zeros((b, t, n, 2))
    humans[..., 1] = np.arange(t)[None, :, None] + 100 * np.arange(n)
    ids = np.zeros((b, t, n), dtype=np.int64)
    ids[:, :, 1] = 1
    ids[0, 6:, 0] = 7  # human 0 of episode 0 changes identity at frame 6
    ids[1, 8:, 1] = 9  # human 1 of episode 1 at frame 8
    n_frames = np.array([14, 12])
    w = windows(robot, humans, ids, n_frames, stride=3)
    # episode 0: starts 0, 3 (need tt + 10 <= 14); episode 1: start 0 (tt + 10 <= 12)
    np.testing.assert_array_equal(w.episode_index, [0, 0, 1])
    assert len(w) == 5  # history, valid, target, target_valid, episode_index
    assert w.history.shape == (3, 1 + n, T_OBS, 2) and w.target.shape == (3, n, T_PRED, 2)
    np.testing.assert_array_equal(w.history[1, 0, :, 0], np.arange(3, 8))
    np.testing.assert_array_equal(w.target[1, 1, :, 1], np.arange(8, 13) + 100)
    # window 0 of episode 0 (frames 0..9): human 0 observed through frame 4, id changes at 6
    np.testing.assert_array_equal(w.valid[0, 1], [True] * 5)
    np.testing.assert_array_equal(w.target_valid[0, 0], [True, False, False, False, False])
    # window 1 (frames 3..12): observed 3..7, change at 6 -> frames 3..5 invalid before it
    np.testing.assert_array_equal(w.valid[1, 1], [False, False, False, True, True])
    assert w.target_valid[1, 0].all()
    # episode 1: human 1 changes at frame 8 (target step 4 of window 0 onward)
    np.testing.assert_array_equal(w.target_valid[2, 1], [True, True, True, False, False])
    assert w.valid.all(axis=-1)[:, 0].all() and w.target_valid[:, 1][:2].all()


def test_windows_counts_and_front_padding():
    b, t, n = 1, 50, 3
    robot = np.random.default_rng(0).normal(size=(b, t, 2))
    humans = np.random.default_rng(1).normal(size=(b, t, n, 2))
    ids = np.zeros((b, t, n), dtype=np.int64)
    w = windows(robot, humans, ids, np.array([50]), stride=3)
    assert len(w.history) == 14  # SPEC §4: a full 49-step episode gives 14 windows
    np.testing.assert_array_equal(w.history[-1, 0], robot[0, 39:44])
    padded = windows(robot, humans, ids, np.array([50]), stride=1, min_history=2)
    assert len(padded.history) == 41 + 3  # three padded windows start at frames -3, -2, -1
    np.testing.assert_array_equal(padded.valid[0, 0], [False, False, False, True, True])
    np.testing.assert_array_equal(padded.history[0, 1, -2:], humans[0, :2, 0])
    assert padded.target_valid[0].all()
    with pytest.raises(ValueError, match="n_frames"):
        windows(robot, humans, ids, np.array([51]))
    with pytest.raises(ValueError, match="humans"):
        windows(robot, humans[:, :10], ids, np.array([50]))


@pytest.mark.parametrize("t", [0, 2, 6])
def test_anchored_windows_are_the_joined_record_seen_from_each_window(t):
    """Anchored windows = history_from_frames of the real record followed by the simulated
    frames, at the last observed frame of each window (an end-goal change in the real record
    and one in the simulation included)."""
    from icp_pipeline.predict.history import anchored_windows

    rng = np.random.default_rng(t)
    n, sim_frames = 3, 20
    real = rng.normal(size=(t + 1, 1 + n, 2))
    real_ids = np.zeros((t + 1, n), dtype=np.int64)
    real_ids[max(t - 1, 0) :, 1] = 1  # human 1 became a new person at frame t-1
    sim_robot = rng.normal(size=(2, sim_frames, 2))
    sim_humans = rng.normal(size=(2, sim_frames, n, 2))
    sim_robot[:, 0], sim_humans[:, 0] = real[-1, 0], real[-1, 1:]  # frame 0 is frame t
    sim_ids = np.repeat(real_ids[-1][None, None], sim_frames, 1).repeat(2, 0)
    sim_ids[1, 8:, 2] = 5  # episode 1: human 2 changes identity at simulated frame 8
    n_frames = np.array([sim_frames, 15])
    history, valid = history_from_frames(real[-5:], real_ids[-5:])
    w = anchored_windows(history, valid, sim_robot, sim_humans, sim_ids, n_frames, 3, count=None)
    first = anchored_windows(history, valid, sim_robot, sim_humans, sim_ids, n_frames, 3)
    assert len(first.episode_index) == 2  # count=1: window 0 of each episode
    for b in range(2):
        joined = np.concatenate(
            [real, np.concatenate([sim_robot[b, 1:, None], sim_humans[b, 1:]], 1)]
        )[: t + n_frames[b]]
        joined_ids = np.concatenate([real_ids, sim_ids[b, 1:]])[: t + n_frames[b]]
        rows = np.flatnonzero(w.episode_index == b)
        assert len(rows) == (n_frames[b] + 4 - 10) // 3 + 1
        for k, row in enumerate(rows):
            last = t + 3 * k  # the window's last observed frame in the joined record
            h, v = history_from_frames(joined[: last + 1], joined_ids[: last + 1])
            np.testing.assert_array_equal(w.valid[row], v)
            np.testing.assert_array_equal(w.history[row][v], h[v])
            future = joined[last + 1 : last + 6, 1:].transpose(1, 0, 2)
            np.testing.assert_array_equal(w.target[row], future)
        np.testing.assert_array_equal(first.history[b], history)
        np.testing.assert_array_equal(first.valid[b], valid)


def windows_reference(robot, humans, human_id, n_frames, stride=3, min_history=T_OBS):
    """``windows`` in plain numpy, the test's reference (shapes as there; no checks): every
    window's frames gathered at once, padded frames repeating frame 0, a human's frame valid
    when the count of its id changes there equals the count at the last observed frame."""
    robot, humans, ids = np.asarray(robot, float), np.asarray(humans, float), np.asarray(human_id)
    span = T_OBS + T_PRED
    starts = np.arange(-(T_OBS - min_history), robot.shape[1] - span + 1, stride)
    episode_index, start_index = np.nonzero(starts[None, :] + span <= np.asarray(n_frames)[:, None])
    frames = starts[start_index][:, None] + np.arange(span)[None, :]  # (W, span)
    inside = frames >= 0
    ep, idx = episode_index[:, None], np.maximum(frames, 0)  # padded frames repeat frame 0
    rob, hum, hid = robot[ep, idx], humans[ep, idx], ids[ep, idx]  # (W, span, [N,] ...)
    changes = np.zeros(hid.shape, dtype=np.int64)  # (W, span, N) id changes so far
    changes[:, 1:] = np.cumsum(hid[:, 1:] != hid[:, :-1], axis=1)
    same = changes == changes[:, T_OBS - 1 : T_OBS]
    history = np.concatenate([rob[:, None, :T_OBS], hum[:, :T_OBS].transpose(0, 2, 1, 3)], axis=1)
    valid = np.concatenate(
        [inside[:, None, :T_OBS], (same[:, :T_OBS] & inside[:, :T_OBS, None]).transpose(0, 2, 1)],
        axis=1,
    )
    return Windows(
        history=history,
        valid=valid,
        target=hum[:, T_OBS:].transpose(0, 2, 1, 3),
        target_valid=same[:, T_OBS:].transpose(0, 2, 1),
        episode_index=episode_index.astype(np.int64),
    )


def test_compiled_windows_equal_the_numpy_reference():
    """``windows`` (compiled gather) returns exactly the arrays of ``windows_reference`` (plain
    numpy, above; a gather, so equal exactly), with id changes, front padding, short records
    and every stride."""
    rng = np.random.default_rng(0)
    for _ in range(150):
        b, t, n = rng.integers(1, 5), rng.integers(1, 40), rng.integers(0, 5)
        robot, humans = rng.normal(size=(b, t, 2)), rng.normal(size=(b, t, n, 2))
        ids = np.cumsum(rng.random((b, t, n)) < 0.1, axis=1) * 10 + np.arange(n)
        args = (robot, humans, ids, rng.integers(0, t + 1, size=b))
        kw = dict(stride=int(rng.integers(1, 4)), min_history=int(rng.integers(1, T_OBS + 1)))
        got, want = windows(*args, **kw), windows_reference(*args, **kw)
        for field in got._fields:
            x, y = getattr(got, field), getattr(want, field)
            assert x.dtype == y.dtype and x.shape == y.shape, field
            np.testing.assert_array_equal(x, y, err_msg=field)


@pytest.mark.parametrize("hashes", ["fnv", "all colliding"])
def test_distinct_windows_groups_bitwise_equal_inputs(hashes):
    """Windows equal in history and validity share one entry; a flipped flag, a -0.0 for 0.0 or
    a last-bit change makes a window distinct; first keeps the order of first appearance. With
    every hash equal, the full comparison alone must tell the windows apart."""
    from icp_pipeline.predict import history as module

    rng = np.random.default_rng(1)
    history = rng.normal(size=(12, 4, T_OBS, 2))
    valid = rng.random((12, 4, T_OBS)) > 0.2
    history[0, 1, 2, 0] = 0.0
    for copy, source in ((3, 1), (7, 1), (9, 2), (10, 0), (11, 0), (5, 0)):
        history[copy], valid[copy] = history[source], valid[source]
    valid[10, 2, 1] = not valid[10, 2, 1]  # a flag: distinct
    history[11, 1, 2, 0] = -0.0  # equal as numbers, not as bits: distinct
    history[5, 3, 4, 1] = np.nextafter(history[5, 3, 4, 1], np.inf)  # the last bit: distinct
    if hashes == "fnv":
        first, inverse = module.distinct_windows(history, valid)
    else:
        words, flags = history.view(np.uint64).reshape(12, -1), valid.view(np.uint8).reshape(12, -1)
        first, inverse = np.empty(12, dtype=np.int64), np.empty(12, dtype=np.int64)
        count = module._distinct_rows(words, flags, np.zeros(12, np.uint64), first, inverse)
        first = first[:count]
    np.testing.assert_array_equal(first, [0, 1, 2, 4, 5, 6, 8, 10, 11])
    np.testing.assert_array_equal(inverse, [0, 1, 2, 1, 3, 4, 5, 1, 6, 2, 7, 8])
    np.testing.assert_array_equal(history[first][inverse], history)
    np.testing.assert_array_equal(valid[first][inverse], valid)
    none, _ = module.distinct_windows(history[:0], valid[:0])
    assert none.shape == (0,)
