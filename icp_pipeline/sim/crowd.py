"""Batched crowd state and its pure step: the robot by a commanded velocity, the humans by
ORCA or social force.

B episodes advance together; every episode of a batch has the same number N of humans. All
randomness of goal dynamics (random goal shifts, end-goal changes) is drawn when the state is
created, into per-human candidate pools, so that ``step`` is deterministic and the same compiled
step serves single steps and whole calibration rollouts (``rollout``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from icp_pipeline.sim.orca import orca_scene
from icp_pipeline.sim.scenario import Scenario
from icp_pipeline.sim.social_force import social_force_scene

HUMAN_MODELS = ("orca", "social_force")


@dataclass(frozen=True)
class CrowdConfig:
    """How the crowd moves (SPEC §1, §4). Distances in m, times in s.

    ``max_neighbors=None`` means every agent. ``time_limit`` 49 s is the authors' timeout
    (step 196 at 0.25 s). ``goal_shifts``: each human gets 1..``max_goal_shifts`` random goal
    shifts of U[−shift_range, shift_range]² m, each when its remaining distance first falls below
    a threshold sort(U(0,1)^n)·d₀. ``end_goal_changes``: a human at its goal gets a new
    circle-crossing goal and a new id. ``candidates`` bounds the rejection sampling of new goals
    (each draw must clear every other agent's position and goal by ``min_separation``); an event
    with no clear candidate is skipped and counted in ``CrowdState.skipped_goal_events``.
    """

    time_step: float = 0.25
    human_model: str = "orca"
    robot_visible: bool = True
    human_radius: float = 0.4
    robot_radius: float = 0.4
    orca_radius: float = 0.56  # 0.4 body + 0.01 + 0.15 safety space, every agent as ORCA sees it
    neighbor_dist: float = 10.0
    max_neighbors: int | None = None
    time_horizon: float = 5.0
    goal_tolerance: float = 0.4
    time_limit: float = 49.0
    goal_shifts: bool = False
    max_goal_shifts: int = 2
    shift_range: float = 2.0
    end_goal_changes: bool = False
    max_end_goal_changes: int = 4
    circle_radius: float = 6.0
    goal_noise_per_v_pref: float = 2.0
    min_separation: float = 1.05
    candidates: int = 16
    sf_a: float = 2.0
    sf_b: float = 1.0
    sf_ki: float = 1.0

    def __post_init__(self) -> None:
        if self.human_model not in HUMAN_MODELS:
            raise ValueError(f"human_model: {self.human_model!r} is not one of {HUMAN_MODELS}")
        for name in ("time_step", "neighbor_dist", "time_horizon", "time_limit", "sf_b"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        for name in (
            "human_radius",
            "robot_radius",
            "orca_radius",
            "goal_tolerance",
            "shift_range",
            "min_separation",
            "sf_a",
            "sf_ki",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.max_neighbors is not None and self.max_neighbors < 0:
            raise ValueError(f"max_neighbors: must be >= 0 or None, got {self.max_neighbors}")
        if self.max_goal_shifts < 1 or self.max_end_goal_changes < 1 or self.candidates < 1:
            raise ValueError("max_goal_shifts, max_end_goal_changes, candidates: must be >= 1")

    @property
    def max_steps(self) -> int:
        """Number of steps after which an episode times out."""
        return int(round(self.time_limit / self.time_step))


@dataclass(frozen=True)
class CrowdState:
    """B episodes of one robot and N humans at frame ``step``.

    robot_pos, robot_vel, robot_goal: (B, 2); human_pos, human_vel, human_goal: (B, N, 2);
    v_pref: (B, N) human speed limits; human_id: (B, N) int64, a new id after an end-goal change.
    Goal dynamics (S = max shifts, E = max end-goal changes, K = candidates):
    shift_threshold (B, N, S) and shift_pending (B, N, S) bool, largest threshold first;
    shift_candidates (B, N, S, K, 2) goal offsets; goal_candidates (B, N, E, K, 2) new goals;
    goal_changes (B, N) int64 events used; next_id (B,) int64; skipped_goal_events (B,) int64.
    """

    step: int
    robot_pos: np.ndarray
    robot_vel: np.ndarray
    robot_goal: np.ndarray
    human_pos: np.ndarray
    human_vel: np.ndarray
    human_goal: np.ndarray
    v_pref: np.ndarray
    human_id: np.ndarray
    shift_threshold: np.ndarray
    shift_pending: np.ndarray
    shift_candidates: np.ndarray
    goal_candidates: np.ndarray
    goal_changes: np.ndarray
    next_id: np.ndarray
    skipped_goal_events: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.robot_pos.shape[0]

    @property
    def n_humans(self) -> int:
        return self.human_pos.shape[1]


def _draw_goal_dynamics(state_arrays: dict, b: int, config: CrowdConfig, rng: np.random.Generator):
    """Fill episode b's goal-dynamics pools in place from ``rng`` (one episode at a time, so that
    a batch drawn from a generator equals its episodes drawn one after another)."""
    n = state_arrays["human_pos"].shape[1]
    s, k, e = config.max_goal_shifts, config.candidates, config.max_end_goal_changes
    if config.goal_shifts:
        d0 = np.linalg.norm(state_arrays["human_goal"][b] - state_arrays["human_pos"][b], axis=1)
        n_shifts = rng.integers(1, s + 1, size=n)
        thresholds = -np.sort(-rng.random((n, s)), axis=1) * d0[:, None]
        state_arrays["shift_threshold"][b] = thresholds
        state_arrays["shift_pending"][b] = np.arange(s)[None, :] < n_shifts[:, None]
        state_arrays["shift_candidates"][b] = rng.uniform(
            -config.shift_range, config.shift_range, size=(n, s, k, 2)
        )
    if config.end_goal_changes:
        phi = rng.uniform(0.0, 2.0 * np.pi, size=(n, e, k))
        noise = config.goal_noise_per_v_pref * state_arrays["v_pref"][b][:, None, None, None]
        ring = config.circle_radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        state_arrays["goal_candidates"][b] = (
            ring + rng.uniform(-1.0, 1.0, size=(n, e, k, 2)) * noise
        )


def initial_state(
    robot_pos,
    robot_goal,
    human_pos,
    human_goal,
    v_pref,
    config: CrowdConfig,
    rng: np.random.Generator | None = None,
    *,
    robot_vel=None,
    human_vel=None,
    human_id=None,
    step: int = 0,
) -> CrowdState:
    """A crowd state from arrays (shapes as in CrowdState; velocities default to zero).

    ``rng`` draws the goal-dynamics pools, episode after episode; it is required when
    ``config.goal_shifts`` or ``config.end_goal_changes`` is on.
    """
    robot_pos = _checked("robot_pos", robot_pos, (None, 2))
    bsz = robot_pos.shape[0]
    human_pos = _checked("human_pos", human_pos, (bsz, None, 2))
    n = human_pos.shape[1]
    arrays = {
        "robot_pos": robot_pos,
        "robot_goal": _checked("robot_goal", robot_goal, (bsz, 2)),
        "robot_vel": np.zeros((bsz, 2))
        if robot_vel is None
        else _checked("robot_vel", robot_vel, (bsz, 2)),
        "human_pos": human_pos,
        "human_goal": _checked("human_goal", human_goal, (bsz, n, 2)),
        "human_vel": np.zeros((bsz, n, 2))
        if human_vel is None
        else _checked("human_vel", human_vel, (bsz, n, 2)),
        "v_pref": _checked("v_pref", v_pref, (bsz, n)),
    }
    if np.any(arrays["v_pref"] < 0):
        raise ValueError("v_pref: values must be non-negative")
    s, k, e = config.max_goal_shifts, config.candidates, config.max_end_goal_changes
    arrays.update(
        shift_threshold=np.zeros((bsz, n, s)),
        shift_pending=np.zeros((bsz, n, s), dtype=np.bool_),
        shift_candidates=np.zeros((bsz, n, s, k, 2)),
        goal_candidates=np.zeros((bsz, n, e, k, 2)),
    )
    if config.goal_shifts or config.end_goal_changes:
        if rng is None:
            raise ValueError("rng: a generator is required when goal dynamics are on")
        for b in range(bsz):
            _draw_goal_dynamics(arrays, b, config, rng)
    ids = (
        np.tile(np.arange(n, dtype=np.int64), (bsz, 1))
        if human_id is None
        else np.array(human_id, dtype=np.int64)
    )
    if ids.shape != (bsz, n):
        raise ValueError(f"human_id: expected shape {(bsz, n)}, got {ids.shape}")
    return CrowdState(
        step=int(step),
        human_id=ids,
        goal_changes=np.zeros((bsz, n), dtype=np.int64),
        next_id=ids.max(axis=1, initial=-1) + 1,
        skipped_goal_events=np.zeros(bsz, dtype=np.int64),
        **arrays,
    )


def from_scenarios(
    scenarios: Sequence[Scenario], config: CrowdConfig, rng: np.random.Generator | None = None
) -> CrowdState:
    """The initial state (frame 0, all velocities zero) of a batch of scenarios with equal N."""
    if len({s.n_humans for s in scenarios}) != 1:
        raise ValueError("scenarios: every scenario of a batch must have the same number of humans")
    return initial_state(
        np.stack([s.robot_start for s in scenarios]),
        np.stack([s.robot_goal for s in scenarios]),
        np.stack([s.human_starts for s in scenarios]),
        np.stack([s.human_goals for s in scenarios]),
        np.stack([s.v_pref for s in scenarios]),
        config,
        rng,
    )


def _checked(name: str, value, shape: tuple) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)  # a copy: states never share buffers with callers
    if arr.ndim != len(shape) or any(
        w is not None and w != a for w, a in zip(shape, arr.shape, strict=True)
    ):
        want = ", ".join("·" if w is None else str(w) for w in shape)
        raise ValueError(f"{name}: expected shape ({want}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: all values must be finite")
    return arr


@njit(cache=True)
def _clear_of_others(point, i, robot_pos, robot_goal, human_pos, human_goal, min_sep):
    """True when ``point`` clears the robot and every other human (positions and goals)."""
    sq = min_sep * min_sep
    for q in (robot_pos, robot_goal):
        if (point[0] - q[0]) ** 2 + (point[1] - q[1]) ** 2 < sq:
            return False
    for j in range(human_pos.shape[0]):
        if j == i:
            continue
        for q in (human_pos[j], human_goal[j]):
            if (point[0] - q[0]) ** 2 + (point[1] - q[1]) ** 2 < sq:
                return False
    return True


@njit(cache=True)
def _advance(arrays, robot_cmd, params):
    """One step of every episode, in place. ``arrays``: the CrowdState arrays in _MUTABLE order;
    robot_cmd (B, 2); ``params``: _advance_params(config). Humans' new velocities come from the
    pre-move state of everyone."""
    (robot_pos, robot_vel, robot_goal, human_pos, human_vel, human_goal, v_pref, human_id,
     shift_threshold, shift_pending, shift_candidates, goal_candidates, goal_changes, next_id,
     skipped) = arrays  # fmt: skip
    (model, robot_visible, dt, orca_radius, body_human, body_robot, neighbor_dist, max_neighbors,
     time_horizon, goal_shifts, end_goal_changes, goal_tolerance, min_sep, sf_a, sf_b,
     sf_ki) = params  # fmt: skip
    bsz, n = human_pos.shape[0], human_pos.shape[1]
    m = n + 1 if robot_visible else n
    pos = np.empty((m, 2))
    vel = np.empty((m, 2))
    pref = np.zeros((m, 2))
    radii = np.empty(m)
    vmax = np.zeros(m)
    new_vel = np.empty((m, 2))
    work = np.empty((4, max(m, 1), 2))
    nbr_idx = np.empty(max(m, 1), dtype=np.int64)
    nbr_dist = np.empty(max(m, 1))
    tmp = np.empty(2)
    k_nbrs = m - 1 if max_neighbors < 0 else max_neighbors
    for b in range(bsz):
        pos[:n] = human_pos[b]
        vel[:n] = human_vel[b]
        if robot_visible:
            pos[n] = robot_pos[b]
            vel[n] = robot_vel[b]
        if model == 0:
            for i in range(n):
                gx, gy = human_goal[b, i, 0] - pos[i, 0], human_goal[b, i, 1] - pos[i, 1]
                scale = 1.0 / max(np.sqrt(gx * gx + gy * gy), 1.0)
                pref[i, 0], pref[i, 1] = gx * scale, gy * scale
                radii[i] = orca_radius
                vmax[i] = v_pref[b, i]
            if robot_visible:
                radii[n] = orca_radius  # the robot's own ORCA output is not used
            orca_scene(
                pos,
                vel,
                pref,
                radii,
                vmax,
                dt,
                neighbor_dist,
                k_nbrs,
                time_horizon,
                new_vel,
                work,
                nbr_idx,
                nbr_dist,
            )
        else:
            radii[:n] = body_human
            if robot_visible:
                radii[n] = body_robot
            social_force_scene(
                pos, vel, human_goal[b], v_pref[b], radii, n, sf_a, sf_b, sf_ki, dt, new_vel
            )
        for d in range(2):
            robot_vel[b, d] = robot_cmd[b, d]
            robot_pos[b, d] += robot_cmd[b, d] * dt
        for i in range(n):
            for d in range(2):
                human_vel[b, i, d] = new_vel[i, d]
                human_pos[b, i, d] += new_vel[i, d] * dt
        if not (goal_shifts or end_goal_changes):
            continue
        for i in range(n):
            gx, gy = (
                human_goal[b, i, 0] - human_pos[b, i, 0],
                human_goal[b, i, 1] - human_pos[b, i, 1],
            )
            remaining = np.sqrt(gx * gx + gy * gy)
            if goal_shifts:
                for s in range(shift_threshold.shape[2]):
                    if shift_pending[b, i, s]:
                        if remaining < shift_threshold[b, i, s]:
                            shift_pending[b, i, s] = False
                            accepted = False
                            for c in range(shift_candidates.shape[3]):
                                tmp[0] = human_goal[b, i, 0] + shift_candidates[b, i, s, c, 0]
                                tmp[1] = human_goal[b, i, 1] + shift_candidates[b, i, s, c, 1]
                                if _clear_of_others(
                                    tmp,
                                    i,
                                    robot_pos[b],
                                    robot_goal[b],
                                    human_pos[b],
                                    human_goal[b],
                                    min_sep,
                                ):
                                    human_goal[b, i, 0], human_goal[b, i, 1] = tmp[0], tmp[1]
                                    accepted = True
                                    break
                            if not accepted:
                                skipped[b] += 1
                        break  # thresholds are taken in order, one at a time
            if end_goal_changes and remaining < goal_tolerance:
                e = goal_changes[b, i]
                if e >= goal_candidates.shape[2]:
                    continue  # pool used up: the human stays at its goal
                goal_changes[b, i] = e + 1
                accepted = False
                for c in range(goal_candidates.shape[3]):
                    tmp[0], tmp[1] = goal_candidates[b, i, e, c, 0], goal_candidates[b, i, e, c, 1]
                    if _clear_of_others(
                        tmp, i, robot_pos[b], robot_goal[b], human_pos[b], human_goal[b], min_sep
                    ):
                        human_goal[b, i, 0], human_goal[b, i, 1] = tmp[0], tmp[1]
                        human_id[b, i] = next_id[b]
                        next_id[b] += 1
                        accepted = True
                        break
                if not accepted:
                    skipped[b] += 1


_MUTABLE = (
    "robot_pos",
    "robot_vel",
    "robot_goal",
    "human_pos",
    "human_vel",
    "human_goal",
    "v_pref",
    "human_id",
    "shift_threshold",
    "shift_pending",
    "shift_candidates",
    "goal_candidates",
    "goal_changes",
    "next_id",
    "skipped_goal_events",
)


def _advance_params(config: CrowdConfig) -> tuple:
    """The scalar settings of _advance, in its order (model: 0 ORCA, 1 social force)."""
    return (
        HUMAN_MODELS.index(config.human_model),
        config.robot_visible,
        config.time_step,
        config.orca_radius,
        config.human_radius,
        config.robot_radius,
        config.neighbor_dist,
        -1 if config.max_neighbors is None else config.max_neighbors,
        config.time_horizon,
        config.goal_shifts,
        config.end_goal_changes,
        config.goal_tolerance,
        config.min_separation,
        config.sf_a,
        config.sf_b,
        config.sf_ki,
    )


def step(state: CrowdState, robot_velocity, config: CrowdConfig) -> CrowdState:
    """The next state: the robot moves by ``robot_velocity`` (B, 2), the humans by their model.

    All agents move simultaneously from the pre-move state; goal dynamics act after the move.
    """
    cmd = np.asarray(robot_velocity, dtype=np.float64)
    if cmd.shape != (state.batch_size, 2):
        raise ValueError(f"robot_velocity: expected shape {(state.batch_size, 2)}, got {cmd.shape}")
    if not np.all(np.isfinite(cmd)):
        raise ValueError("robot_velocity: all values must be finite")
    new = {name: getattr(state, name).copy() for name in _MUTABLE}
    _advance(tuple(new[name] for name in _MUTABLE), cmd, _advance_params(config))
    return CrowdState(step=state.step + 1, **new)


@dataclass(frozen=True)
class Termination:
    """Per-episode flags on one state, in SPEC §1's order of precedence. Each (B,) bool.

    ``done`` = timeout | collision | reached; a collision counts only where there is no timeout,
    and reaching the goal only where there is neither.
    """

    timeout: np.ndarray
    collision: np.ndarray
    reached: np.ndarray

    @property
    def done(self) -> np.ndarray:
        return self.timeout | self.collision | self.reached


def termination(state: CrowdState, config: CrowdConfig) -> Termination:
    """Timeout, then collision (robot–human centre distance < r_r + r_h), then reach goal."""
    bsz = state.batch_size
    timeout = np.full(bsz, state.step >= config.max_steps)
    if state.n_humans:
        dist = np.linalg.norm(state.human_pos - state.robot_pos[:, None, :], axis=-1).min(axis=1)
    else:
        dist = np.full(bsz, np.inf)
    collision = ~timeout & (dist < config.robot_radius + config.human_radius)
    reached = (
        ~timeout
        & ~collision
        & (np.linalg.norm(state.robot_pos - state.robot_goal, axis=1) < config.goal_tolerance)
    )
    return Termination(timeout=timeout, collision=collision, reached=reached)


@njit(cache=True)
def _rollout(robot_path, arrays, out_robot, out_humans, out_ids, n_frames, params):
    """Advance every episode along robot_path (T+1, 2), recording frames 0..T; an episode stops
    (its n_frames fixed) at the first frame where the robot is within goal_tolerance of its goal.
    ``arrays`` and ``params`` as in _advance; out_* (B, T+1, ...) and n_frames (B,) are filled."""
    robot_pos, robot_goal, human_pos, human_id = arrays[0], arrays[2], arrays[3], arrays[7]
    dt, goal_tolerance = params[2], params[11]
    bsz = robot_pos.shape[0]
    n_steps = robot_path.shape[0] - 1
    cmd = np.empty((bsz, 2))
    active = np.ones(bsz, dtype=np.bool_)
    out_robot[:, 0] = robot_pos
    out_humans[:, 0] = human_pos
    out_ids[:, 0] = human_id
    n_frames[:] = 1
    for t in range(n_steps):
        for b in range(bsz):
            gx, gy = robot_pos[b, 0] - robot_goal[b, 0], robot_pos[b, 1] - robot_goal[b, 1]
            if gx * gx + gy * gy < goal_tolerance * goal_tolerance:
                active[b] = False
        if not active.any():
            break
        for d in range(2):
            cmd[:, d] = (robot_path[t + 1, d] - robot_path[t, d]) / dt
        _advance(arrays, cmd, params)
        for b in range(bsz):
            if active[b]:
                out_robot[b, t + 1] = robot_pos[b]
                out_humans[b, t + 1] = human_pos[b]
                out_ids[b, t + 1] = human_id[b]
                n_frames[b] = t + 2


@dataclass(frozen=True)
class Rollout:
    """Recorded frames of B episodes: robot (B, T+1, 2), humans (B, T+1, N, 2), human_id
    (B, T+1, N) int64; n_frames (B,) frames recorded per episode (later frames are zeros);
    skipped_goal_events (B,) goal events with no clear candidate, counted."""

    robot: np.ndarray
    humans: np.ndarray
    human_id: np.ndarray
    n_frames: np.ndarray
    skipped_goal_events: np.ndarray


def rollout(state: CrowdState, robot_path, config: CrowdConfig) -> Rollout:
    """Move every episode's robot along ``robot_path`` (T+1, 2) (robot_path[0] is where it is)
    with the humans reacting; stop an episode when the path ends or its robot reaches the goal.

    This is the calibration simulator of ICP (SPEC §4): one compiled loop for the whole batch.
    """
    path = np.asarray(robot_path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1:
        raise ValueError(f"robot_path: expected shape (T+1, 2), got {path.shape}")
    if not np.all(np.isfinite(path)):
        raise ValueError("robot_path: all values must be finite")
    bsz, n, t1 = state.batch_size, state.n_humans, path.shape[0]
    new = {name: getattr(state, name).copy() for name in _MUTABLE}
    out_robot = np.zeros((bsz, t1, 2))
    out_humans = np.zeros((bsz, t1, n, 2))
    out_ids = np.zeros((bsz, t1, n), dtype=np.int64)
    n_frames = np.zeros(bsz, dtype=np.int64)
    arrays = tuple(new[name] for name in _MUTABLE)
    _rollout(path, arrays, out_robot, out_humans, out_ids, n_frames, _advance_params(config))
    return Rollout(out_robot, out_humans, out_ids, n_frames, new["skipped_goal_events"])
