"""Closed-loop behaviour of the navigation methods on short episodes."""

import numpy as np
import pytest

from icp_pipeline.conformal.quantile import radii_per_step
from icp_pipeline.eval.runner import result_metrics, run_episode
from icp_pipeline.methods import Acp, EpisodeContext, Icp, NominalMpc, Observation, OffCp, OrcaRobot
from icp_pipeline.methods.calibration import CalibrationSimulator, calibrate, calibration_state
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.plan.plan import Plan
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.predict.history import windows
from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios, rollout, step

DT = 0.25
CROWD = CrowdConfig()


@pytest.fixture(scope="module")
def planner():
    return ScpOsqpPlanner(MpcConfig())


def run(method, case=0, humans=6):
    scenario = circle_crossing(humans, case_rng(11, case))
    return run_episode(scenario, method, CROWD, method_rng=np.random.default_rng(case))


def test_icp_with_zero_iterations_is_nominal_mpc(planner):
    icp = run(Icp(ConstantVelocity(), planner, es="pse", dt=DT, ni=0))
    nominal = run(NominalMpc(ConstantVelocity(), planner, es="pse", dt=DT))
    np.testing.assert_array_equal(icp.robot, nominal.robot)
    assert icp.outcome == nominal.outcome


def test_pse_executes_five_plan_steps_between_plans(planner):
    result = run(NominalMpc(ConstantVelocity(), planner, es="pse", dt=DT))
    planned = [t for t, d in enumerate(result.decisions) if d.planned]
    assert planned == list(range(0, len(result.decisions), 5))
    first = result.decisions[0].plan  # the plan made at frame 0
    # frames 1..5 are the plan's next points (the robot executes the plan exactly)
    np.testing.assert_allclose(result.robot[1:6], first[1:6], atol=1e-12)
    sse = run(NominalMpc(ConstantVelocity(), planner, es="sse", dt=DT))
    assert all(d.planned for d in sse.decisions)


def test_batched_calibration_equals_episodes_one_by_one(planner):
    simulator = CalibrationSimulator()
    config = simulator.crowd(robot_visible=True)
    scenario = circle_crossing(8, case_rng(4, 0))
    real = from_scenarios([scenario], CROWD)
    for _ in range(6):  # a few frames in, so that humans move
        real = step(real, [[0.5, 0.5]], CROWD)
    path = np.linspace(real.robot_pos[0], scenario.robot_goal, 50)
    predictor = ConstantVelocity()
    batched = calibrate(
        real,
        path,
        predictor,
        simulator,
        robot_visible=True,
        cs=5,
        rng=np.random.default_rng(3),
        alpha=0.1,
        undersized="max",
    )
    rng = np.random.default_rng(3)
    scores, valid = [], []
    for _ in range(5):
        sim = rollout(calibration_state(real, 1, config, rng), path, config)
        w = windows(sim.robot, sim.humans, sim.human_id, sim.n_frames, stride=3)
        scores.append(np.linalg.norm(predictor.predict(w.history, w.valid) - w.target, axis=-1))
        valid.append(w.target_valid)
    one_by_one = radii_per_step(
        np.concatenate(scores).reshape(-1, 5), np.concatenate(valid).reshape(-1, 5), 0.1, "max"
    )
    np.testing.assert_array_equal(batched.radii, one_by_one.radii)
    np.testing.assert_array_equal(batched.n, one_by_one.n)
    assert batched.n[0] == 5 * 14 * 8  # 5 episodes x 14 windows x 8 humans, all valid
    pooled, mask = np.concatenate(scores).reshape(-1, 5), np.concatenate(valid).reshape(-1, 5)
    for tau in range(5):  # the scores themselves, in (window, human) order
        np.testing.assert_array_equal(batched.scores[tau], pooled[mask[:, tau], tau])


def test_repeated_windows_get_the_prediction_of_the_full_batch():
    """Calibration copies repeat windows no goal shift has reached; predicting each distinct
    window once gives the transformer's predictions of the whole batch, within float32 rounding
    (the dense layers' sgemm may block a smaller batch differently: ~5e-7 m seen)."""
    from icp_pipeline.methods.calibration import predict_distinct
    from icp_pipeline.predict.history import distinct_windows
    from icp_pipeline.predict.transformer import TransformerPredictor
    from tests.unit.test_inference import TOLERANCE

    simulator = CalibrationSimulator()
    config = simulator.crowd(robot_visible=True)
    scenario = circle_crossing(8, case_rng(4, 0))
    real = from_scenarios([scenario], CROWD)
    for _ in range(6):
        real = step(real, [[0.5, 0.5]], CROWD)
    path = np.linspace(real.robot_pos[0], scenario.robot_goal, 50)
    sim = rollout(calibration_state(real, 8, config, np.random.default_rng(3)), path, config)
    w = windows(sim.robot, sim.humans, sim.human_id, sim.n_frames, stride=3)
    assert len(distinct_windows(w.history, w.valid)[0]) < len(w.history)  # repeats exist
    predictor = TransformerPredictor.from_checkpoint()
    full = predictor.predict(w.history, w.valid)
    np.testing.assert_allclose(
        predict_distinct(predictor, w.history, w.valid), full, rtol=0, atol=TOLERANCE
    )


def test_calibration_horizon_simulates_the_first_plan_steps_only():
    """horizon K: the copies follow the plan's first K steps only (fewer windows: 6 instead of
    14 per copy at K = 25), as if the plan ended there; None (the default) is the whole plan."""
    scenario = circle_crossing(8, case_rng(4, 0))
    real = from_scenarios([scenario], CROWD)
    for _ in range(6):
        real = step(real, [[0.5, 0.5]], CROWD)
    path = np.linspace(real.robot_pos[0], scenario.robot_goal, 50)

    def run(simulator, plan):
        kw = dict(robot_visible=True, cs=5, alpha=0.1, undersized="max")
        return calibrate(real, plan, ConstantVelocity(), simulator, rng=np.random.default_rng(3),
                         **kw)  # fmt: skip

    assert CalibrationSimulator().horizon is None
    whole = run(CalibrationSimulator(), path)
    assert whole.n[0] == 5 * 14 * 8  # the whole 49-step plan, as before
    np.testing.assert_array_equal(run(CalibrationSimulator(horizon=49), path).radii, whole.radii)
    short = run(CalibrationSimulator(horizon=25), path)
    assert short.n[0] == 5 * 6 * 8  # 26 frames: windows at 0, 3, ..., 15
    np.testing.assert_array_equal(short.radii, run(CalibrationSimulator(), path[:26]).radii)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="horizon"):
            CalibrationSimulator(horizon=bad)


class FirstSolveOnly(ScpOsqpPlanner):
    """A planner that solves once (a straight 3-point plan) and is infeasible afterwards; the
    real planner's clearance."""

    def __init__(self):
        super().__init__(MpcConfig())
        self.calls = 0

    def solve(self, start, goal, predictions, radii, previous=None):
        self.calls += 1
        if self.calls > 1:
            return Plan(
                "infeasible", np.repeat(start[None], 50, 0), np.zeros((49, 2)), np.inf, 1, 0.0
            )
        positions = start + np.arange(50)[:, None] * np.array([0.0, 0.0])
        positions[1:4] += np.array([[0.1, 0.0], [0.2, 0.0], [0.3, 0.0]])
        positions[4:] = positions[3]
        return Plan("solved", positions, np.diff(positions, axis=0) / DT, 0.0, 1, 0.0)


def test_cache_fallback_then_exhausted_cache_stands_still():
    planner = FirstSolveOnly()
    method = NominalMpc(ConstantVelocity(), planner, es="sse", dt=DT, fallback="cache")
    scenario = circle_crossing(3, case_rng(0, 0))
    state = from_scenarios([scenario], CROWD)
    method.reset(EpisodeContext(scenario.robot_goal, 3, np.random.default_rng(0)))
    frames = [state]
    velocities, decisions = [], []
    for _ in range(52):
        robot = np.stack([s.robot_pos[0] for s in frames])
        humans = np.stack([s.human_pos[0] for s in frames])
        ids = np.stack([s.human_id[0] for s in frames])
        decision = method.act(Observation(frames[-1], robot, humans, ids))
        decisions.append(decision)
        velocities.append(decision.velocity)
        frames.append(step(frames[-1], decision.velocity[None], CROWD))
    np.testing.assert_allclose(velocities[0], [0.4, 0.0])
    assert decisions[1].cache_use and decisions[1].infeasible_solves == 1
    np.testing.assert_allclose(velocities[1], [0.4, 0.0])  # the cached plan's next step
    np.testing.assert_allclose(velocities[3], [0.0, 0.0])  # the plan stands still after 3 steps
    assert not any(d.cache_exhausted for d in decisions[:49])
    assert all(d.cache_exhausted for d in decisions[49:])  # 49 cached steps, then nothing left
    assert all(np.all(v == 0) for v in velocities[49:])


@pytest.mark.parametrize("es", ["pse", "sse"])
def test_every_method_finishes_an_episode_with_metrics(planner, es):
    methods = [
        Icp(ConstantVelocity(), planner, es=es, dt=DT, ni=1, cs=2),
        OffCp(ConstantVelocity(), planner, es=es, dt=DT, cs=2),
        Acp(ConstantVelocity(), planner, es=es, dt=DT, aggregation="mean", gamma=0.05),
        Acp(ConstantVelocity(), planner, es=es, dt=DT, aggregation="max", gamma=0.01),
        NominalMpc(ConstantVelocity(), planner, es=es, dt=DT),
        OrcaRobot(),
    ]
    for method in methods:
        result = run(method, case=1, humans=5)
        row = result_metrics(result, t_pred=5)
        assert row["outcome"] in ("reach_goal", "collision", "timeout")
        assert row["frames"] == len(result.decisions)
        if row["success"]:
            assert row["nt"] == pytest.approx(result.robot.shape[0] * DT - DT)
        if method.name in ("icp", "offcp", "acp_a", "acp_w"):
            assert 0.0 <= row["cr"] <= 1.0
        if method.name == "orca":
            assert np.isnan(row["cr"])


def test_offcp_radii_stay_fixed_and_acp_updates_every_frame(planner):
    offcp = run(OffCp(ConstantVelocity(), planner, es="sse", dt=DT, cs=2))
    radii = [d.radii for d in offcp.decisions]
    assert all(np.array_equal(r, radii[0]) for r in radii)
    acp = run(Acp(ConstantVelocity(), planner, es="pse", dt=DT))
    assert all(d.radii is not None for d in acp.decisions)
    assert len({tuple(np.round(d.radii, 9)) for d in acp.decisions}) > 5


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda p: Icp(ConstantVelocity(), p, es="pse", dt=DT, ni=-1), "ni"),
        (lambda p: Icp(ConstantVelocity(), p, es="pse", dt=DT, cs=0), "cs"),
        (lambda p: Icp(ConstantVelocity(), p, es="pse", dt=DT, alpha=1.0), "alpha"),
        (lambda p: Icp(ConstantVelocity(), p, es="xse", dt=DT), "es"),
        (
            lambda p: Icp(ConstantVelocity(), p, es="pse", dt=DT, human_goals="psychic"),
            "human_goals",
        ),
        (
            lambda p: Acp(ConstantVelocity(), p, es="pse", dt=DT, aggregation="median"),
            "aggregation",
        ),
        (lambda p: Acp(ConstantVelocity(), p, es="pse", dt=DT, delta_min=0.5), "delta_min"),
        (lambda p: OffCp(ConstantVelocity(), p, es="pse", dt=DT, fallback="pray"), "fallback"),
        (lambda p: NominalMpc(ConstantVelocity(), p, dt=DT, fallback="stale"), "fallback"),
    ],
)
def test_bad_method_settings_name_the_key(planner, make, key):
    with pytest.raises(ValueError, match=key):
        make(planner)


def test_literal_acp_radii_stay_finite_when_uncalibrated_misses_do_not_update(planner):
    def infinite_share(uncalibrated_update):
        # the literal reconstruction, with the paper's cache fallback
        method = Acp(ConstantVelocity(), planner, es="sse", dt=DT, n_min=0, saturation="inf",
                     uncalibrated_update=uncalibrated_update, fallback="cache")  # fmt: skip
        result = run(method, case=2, humans=8)
        return np.mean([np.isinf(d.radii).any() for d in result.decisions[6:]])

    assert infinite_share(False) < 0.3
    assert infinite_share(True) > 0.7  # SPEC §6 literal: δ collapses after the first frames


def test_bounded_acp_radii_are_finite_and_defined_from_the_first_frame(planner):
    """Bounded ACP (SPEC §6 revised): the offline scores of t = 0 define the radii at once (the
    literal version has radius 0 there), every radius is finite, and few solves fail (with the
    paper's cache fallback, as its Table 1 rows: the evasion takes the robot elsewhere)."""
    acp = Acp(ConstantVelocity(), planner, es="pse", dt=DT, fallback="cache")
    result = run(acp, case=2, humans=8)
    radii = np.stack([d.radii for d in result.decisions])
    assert np.all(np.isfinite(radii))
    assert np.all(radii[0] > 0) and np.all(np.diff(radii[0]) > 0)  # grow with τ
    assert result.decisions[0].calibration_n[0] > 100  # padded with the offline scores
    solves = sum(d.mpc_solves for d in result.decisions)
    assert sum(d.infeasible_solves for d in result.decisions) <= 0.1 * solves
    literal = run(Acp(ConstantVelocity(), planner, es="pse", dt=DT, n_min=0, saturation="inf"),
                  case=2, humans=8)  # fmt: skip
    assert np.all(literal.decisions[0].radii == 0.0)


def test_cr_counts_the_same_planning_instants_for_every_method(planner):
    """SPEC §8: CR over planning instants only; in PSE every 5th frame, ACP included although
    its radii change every frame."""
    from icp_pipeline.eval.metrics import coverage_rate

    result = run(Acp(ConstantVelocity(), planner, es="pse", dt=DT), case=1, humans=6)
    row = result_metrics(result, t_pred=5)
    plan_t = np.array([t for t, d in enumerate(result.decisions) if d.planned])
    assert set(plan_t % 5) == {0}
    last = result.human_id.shape[0] - 1
    ahead = np.minimum(plan_t[:, None] + np.arange(6)[None, :], last)
    same = np.all(result.human_id[ahead] == result.human_id[plan_t][:, None], axis=1)
    expected = coverage_rate(
        plan_t,
        np.stack([result.decisions[t].predictions for t in plan_t]),
        np.stack([result.decisions[t].radii for t in plan_t]),
        same,
        result.humans,
        np.ones(result.humans.shape[:2], bool),
    ).rate
    assert row["cr"] == pytest.approx(expected)
    assert 0.0 <= row["cr_after_start"] <= 1.0


class Recording:
    """A constant-velocity predictor that keeps the input of every call."""

    def __init__(self):
        self.inner, self.calls = ConstantVelocity(), []

    def predict(self, history, valid):
        self.calls.append((history.copy(), valid.copy()))
        return self.inner.predict(history, valid)


@pytest.fixture
def every_window_predicted(monkeypatch):
    """The calibration hands every window to the predictor, repeated ones included (these tests
    look at the windows through the predictor's input)."""

    def all_distinct(history, valid):
        return np.arange(len(history)), np.arange(len(history))

    monkeypatch.setattr("icp_pipeline.methods.calibration.distinct_windows", all_distinct)


@pytest.mark.parametrize("mode", ["anchored", "both", "matched"])
def test_anchored_window_zero_is_the_real_prediction_input(planner, mode, every_window_predicted):
    """Window 0 of every calibration copy holds exactly the history and mask the real prediction
    at that frame got, at t = 0 (one valid frame) and t = 2 (three), also for "both" and
    "matched"; frame 0 gets radii, so CR counts it."""
    cs, humans = 3, 6
    predictor = Recording()
    method = Icp(predictor, planner, es="sse", dt=DT, ni=1, cs=cs, windows=mode)
    scenario = circle_crossing(humans, case_rng(11, 0))
    state = from_scenarios([scenario], CROWD)
    method.reset(EpisodeContext(scenario.robot_goal, humans, np.random.default_rng(0)))
    frames = [state]
    for t in range(3):
        robot = np.stack([s.robot_pos[0] for s in frames])
        people = np.stack([s.human_pos[0] for s in frames])
        ids = np.stack([s.human_id[0] for s in frames])
        predictor.calls.clear()
        decision = method.act(Observation(frames[-1], robot, people, ids))
        (real, real_valid), (calib, calib_valid) = predictor.calls  # real prediction, NI = 1
        assert real.shape[0] == 1 and real_valid[0, 0].sum() == t + 1  # t+1 recorded frames
        assert decision.radii is not None and decision.calibration_n[0] > 0
        if mode == "both":  # the anchored windows first, then the simulated ones
            assert calib.shape[0] > cs
        else:
            assert calib.shape[0] == cs  # one anchored window per copy (matched: t < T_obs)
        for k in range(cs):
            np.testing.assert_array_equal(calib_valid[k], real_valid[0])
            np.testing.assert_array_equal(calib[k][calib_valid[k]], real[0][real_valid[0]])
            np.testing.assert_array_equal(calib[k], real[0])  # padded frames too
        frames.append(step(frames[-1], decision.velocity[None], CROWD))


@pytest.mark.parametrize("make", [
    lambda planner: Icp(ConstantVelocity(), planner, es="pse", dt=DT, ni=2, cs=2, windows="both"),
    lambda planner: OffCp(ConstantVelocity(), planner, es="pse", dt=DT, cs=2, windows="matched"),
])  # fmt: skip
def test_the_real_history_is_built_once_per_planning_frame(planner, make, monkeypatch):
    """The prediction and the windows anchored to the real history share one real input per
    frame (``MpcMethod.real_input``), however many calibrations the frame makes."""
    from icp_pipeline.methods import mpc

    built = []
    original = mpc.real_history

    def counted(observation):
        built.append(observation.t)
        return original(observation)

    monkeypatch.setattr(mpc, "real_history", counted)
    result = run(make(planner), humans=4)
    planned = [t for t, d in enumerate(result.decisions) if d.planned]
    assert built == planned


def test_matched_uses_simulated_windows_once_the_history_is_full(planner):
    method = Icp(Recording(), planner, es="sse", dt=DT, ni=1, cs=2, windows="matched")
    result = run(method, humans=4)
    sizes = [d.calibration_n[0] for d in result.decisions[:8]]
    assert sizes[:4] == [2 * 4] * 4  # t = 0..3: one anchored window per copy and human
    assert all(n > 2 * 4 for n in sizes[4:])  # t >= 4: the simulated windows


def test_acp_scores_every_lagged_prediction_as_defined(planner):
    """Replaying an ACP episode from its decisions with SPEC §6's per-τ scoring (the τ-step
    prediction made at t − τ against frame t, humans whose id is unchanged) gives the same radii
    and calibration sizes, bit for bit, at every frame; the crowd's end-goal changes give humans
    new ids during the episode."""
    from icp_pipeline.conformal.adaptive import AciState, acp_step
    from icp_pipeline.sim.config import GoalDynamics

    method = Acp(ConstantVelocity(), planner, es="pse", dt=DT)
    result = run_episode(
        circle_crossing(8, case_rng(11, 3)),
        method,
        CrowdConfig(goals=GoalDynamics(end_goal_changes=True, circle_radius=2.0)),
        method_rng=np.random.default_rng(3),
        crowd_rng=np.random.default_rng(4),
    )
    assert len(np.unique(result.human_id)) > 8  # some human's id changed
    d = result.decisions
    state = AciState.initial(method.alpha, 5)
    for t in range(len(d)):
        scores, radii_then = [], np.full(5, np.nan)
        for tau in range(1, 6):
            if t < tau:
                scores.append(np.empty(0))
                continue
            same = result.human_id[t - tau] == result.human_id[t]
            made = d[t - tau].predictions[same, tau - 1]
            scores.append(np.linalg.norm(made - result.humans[t][same], axis=-1))
            radii_then[tau - 1] = d[t - tau].radii[tau - 1]
        state, radii = acp_step(state, scores, radii_then, method.gamma, method.alpha, "mean",
                                offline=method.offline, n_min=method.n_min)  # fmt: skip
        assert radii.tobytes() == d[t].radii.tobytes(), t
        assert np.array_equal(state.used_n, d[t].calibration_n), t
