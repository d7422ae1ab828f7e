"""Batched crowd state and its pure step: the robot by a commanded velocity, the humans by
their human model (ORCA, social force, or a user's Python model).

B episodes advance together; every episode of a batch has the same number N of humans. All
randomness of goal dynamics (random goal shifts, end-goal changes) is drawn when the state is
created, into per-human candidate pools, so that ``step`` is deterministic and the same compiled
step serves single steps and whole calibration rollouts (``rollout``).

The crowd's settings are in ``sim.config``. The built-in human models run inside one compiled
loop; a Python model is called once per step for the batch (slower: one interpreter round trip
per step).
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from icp_pipeline.sim.config import (
    CrowdConfig,
    GoalDynamics,
    OrcaHumans,
    SocialForceHumans,
)
from icp_pipeline.sim.orca import orca_scene
from icp_pipeline.sim.scenario import Scenario
from icp_pipeline.sim.social_force import social_force_scene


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


def _goal_draw_count(n: int, config: GoalDynamics) -> int:
    """Raw 64-bit outputs one episode of ``n`` humans takes from the generator (S, K, E as in
    CrowdState): N·(1 + S + 2·S·K) with goal shifts on, plus 3·N·E·K with end-goal changes on."""
    s, k, e = config.max_goal_shifts, config.candidates, config.max_end_goal_changes
    count = 0
    if config.goal_shifts:
        count += n * (1 + s + 2 * s * k)
    if config.end_goal_changes:
        count += 3 * n * e * k
    return count


def _draw_goal_dynamics(arrays: dict, config: GoalDynamics, rng: np.random.Generator):
    """Fill every episode's goal-dynamics pools in place from ``rng``: for each episode in turn
    ``_goal_draw_count(N, config)`` raw 64-bit outputs of ``rng.bit_generator.random_raw`` (any
    numpy bit generator), mapped to the pools by ``_goal_pools``. The generator advances by
    exactly B·count outputs (nothing else of its state changes), and a batch of B equals B
    single-episode draws from the same generator in order. The end-goal ring's cos and sin are
    taken here, in numpy. arrays: human_pos, human_goal (B, N, 2), v_pref (B, N) and the pools
    of CrowdState, filled in place."""
    bsz, n = arrays["human_pos"].shape[:2]
    s, k, e = config.max_goal_shifts, config.candidates, config.max_end_goal_changes
    per_episode = _goal_draw_count(n, config)
    raw = rng.bit_generator.random_raw(bsz * per_episode).reshape(bsz, per_episode)
    ends = (bsz, n, e, k) if config.end_goal_changes else (0, 0, 0, 0)  # unused when off
    phi, noise_u = np.empty(ends), np.empty((*ends, 2))
    _goal_pools(
        raw, s, k, e, bool(config.goal_shifts), bool(config.end_goal_changes),
        float(config.shift_range), arrays["human_pos"], arrays["human_goal"],
        arrays["shift_threshold"], arrays["shift_pending"], arrays["shift_candidates"],
        phi, noise_u,
    )  # fmt: skip
    if config.end_goal_changes:
        noise = config.noise_per_v_pref * arrays["v_pref"][:, :, None, None, None]
        ring = config.circle_radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        arrays["goal_candidates"][...] = ring + noise_u * noise


_DOUBLE_SCALE = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def _unit_double(x):
    """A double in [0, 1) from a raw 64-bit output x: its top 53 bits times 2⁻⁵³ (exact)."""
    return np.float64(x >> np.uint64(11)) * _DOUBLE_SCALE


@njit(cache=True)
def _goal_pools(raw, s, k, e, goal_shifts, end_goal_changes, shift_range, human_pos, human_goal,
                shift_threshold, shift_pending, shift_candidates, phi, noise_u):  # fmt: skip
    """The goal-dynamics pools of B episodes from raw (B, P) uint64, P = ``_goal_draw_count``:
    episode b's row, in this order, with u(x) = (x >> 11)·2⁻⁵³ in [0, 1):

    - goal shifts on: N outputs, human i's number of shifts n_i = 1 + ((x >> 32)·S >> 32) in
      1..S (the top 32 bits scaled to S, no rejection: each value has probability ⌊2³²/S⌋
      or ⌈2³²/S⌉ over 2³², within 2⁻³² of 1/S); N·S outputs (N, S), human i's first n_i
      thresholds u, sorted largest first, times d0 = sqrt(dx² + dy²) of human_goal − human_pos
      (B, N, 2), the unused slots 0 and not pending, into shift_threshold, shift_pending
      (B, N, S); N·S·K·2 outputs (N, S, K, 2), shift_candidates = −r + 2r·u, r = shift_range;
    - end-goal changes on: N·E·K outputs (N, E, K), phi = 2π·u into (B, N, E, K); N·E·K·2
      outputs (N, E, K, 2), noise_u = −1 + 2·u into (B, N, E, K, 2) (the caller makes goals).
    """
    bsz, n = human_pos.shape[:2]
    n_shifts = np.empty(n, dtype=np.int64)  # one episode's draws
    draws = np.empty((n, s))
    s64 = np.uint64(s)
    span = 2.0 * shift_range
    low = -shift_range
    two_pi = 2.0 * np.pi
    for b in range(bsz):
        at = 0
        if goal_shifts:
            for i in range(n):
                n_shifts[i] = 1 + np.int64(((raw[b, at] >> np.uint64(32)) * s64) >> np.uint64(32))
                at += 1
            for i in range(n):
                for j in range(s):
                    draws[i, j] = _unit_double(raw[b, at])
                    at += 1
            _shift_thresholds(human_pos[b], human_goal[b], n_shifts, draws,
                              shift_threshold[b], shift_pending[b])  # fmt: skip
            for i in range(n):
                for j in range(s):
                    for c in range(k):
                        for d in range(2):
                            shift_candidates[b, i, j, c, d] = low + span * _unit_double(raw[b, at])
                            at += 1
        if end_goal_changes:
            for i in range(n):
                for j in range(e):
                    for c in range(k):
                        phi[b, i, j, c] = two_pi * _unit_double(raw[b, at])
                        at += 1
            for i in range(n):
                for j in range(e):
                    for c in range(k):
                        for d in range(2):
                            noise_u[b, i, j, c, d] = -1.0 + 2.0 * _unit_double(raw[b, at])
                            at += 1


@njit(cache=True)
def _shift_thresholds(human_pos, human_goal, n_shifts, draws, threshold, pending):
    """One episode's goal-shift thresholds: human i's first n_shifts[i] (N,) draws (N, S)
    sorted largest first, times d0 = sqrt(dx² + dy²) of human_goal − human_pos (N, 2), the
    unused slots 0 and not pending; fills threshold (N, S) and pending (N, S) bool."""
    s = draws.shape[1]
    for i in range(human_pos.shape[0]):
        dx = human_goal[i, 0] - human_pos[i, 0]
        dy = human_goal[i, 1] - human_pos[i, 1]
        d0 = np.sqrt(dx * dx + dy * dy)
        m = n_shifts[i]
        for j in range(s):  # insertion sort, largest first, of the m used draws (S is small)
            v = draws[i, j] if j < m else 0.0
            at = j
            while at > 0 and threshold[i, at - 1] < v:
                threshold[i, at] = threshold[i, at - 1]
                at -= 1
            threshold[i, at] = v
            pending[i, j] = j < m
        for j in range(s):
            threshold[i, j] *= d0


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
    ``config.goals`` has goal shifts or end-goal changes on.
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
    ids = (
        np.tile(np.arange(n, dtype=np.int64), (bsz, 1))
        if human_id is None
        else np.array(human_id, dtype=np.int64)
    )
    if ids.shape != (bsz, n):
        raise ValueError(f"human_id: expected shape {(bsz, n)}, got {ids.shape}")
    return _fresh_state(arrays, ids, int(step), config.goals, rng)


def copies(
    state: CrowdState,
    cs: int,
    config: CrowdConfig,
    rng: np.random.Generator | None = None,
    *,
    human_goal=None,
    v_pref=None,
) -> CrowdState:
    """``cs`` copies of episode 0 of ``state``, each a fresh start at its frame: its positions,
    velocities, goals, speeds and ids, no goal event used yet, and goal-dynamics pools drawn
    from ``rng`` episode after episode — the state ``initial_state`` makes of the tiled arrays,
    without checking again what a state holds. human_goal (N, 2) and v_pref (N,) replace
    episode 0's when given (checked)."""
    if isinstance(cs, bool) or int(cs) != cs or cs < 1:
        raise ValueError(f"cs: must be an integer >= 1, got {cs}")
    n = state.n_humans

    def tile(a: np.ndarray) -> np.ndarray:
        return np.repeat(a[None], cs, axis=0)

    if human_goal is not None:
        human_goal = _checked("human_goal", human_goal, (n, 2))
    if v_pref is not None:
        v_pref = _checked("v_pref", v_pref, (n,))
        if np.any(v_pref < 0):
            raise ValueError("v_pref: values must be non-negative")
    arrays = {
        "robot_pos": tile(state.robot_pos[0]),
        "robot_goal": tile(state.robot_goal[0]),
        "robot_vel": tile(state.robot_vel[0]),
        "human_pos": tile(state.human_pos[0]),
        "human_goal": tile(state.human_goal[0] if human_goal is None else human_goal),
        "human_vel": tile(state.human_vel[0]),
        "v_pref": tile(state.v_pref[0] if v_pref is None else v_pref),
    }
    return _fresh_state(arrays, tile(state.human_id[0]), state.step, config.goals, rng)


def _fresh_state(
    arrays: dict, ids: np.ndarray, step: int, goals: GoalDynamics, rng: np.random.Generator | None
) -> CrowdState:
    """The state of checked arrays (B episodes of N humans: robot_pos ... v_pref, ids (B, N))
    with no goal event used yet and its goal-dynamics pools drawn from ``rng``."""
    bsz, n = ids.shape
    s, k, e = goals.max_goal_shifts, goals.candidates, goals.max_end_goal_changes
    arrays.update(
        shift_threshold=np.zeros((bsz, n, s)),
        shift_pending=np.zeros((bsz, n, s), dtype=np.bool_),
        shift_candidates=np.zeros((bsz, n, s, k, 2)),
        goal_candidates=np.zeros((bsz, n, e, k, 2)),
    )
    if goals.any:
        if rng is None:
            raise ValueError("rng: a generator is required when goal dynamics are on")
        _draw_goal_dynamics(arrays, goals, rng)
    return CrowdState(
        step=step,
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
def _clear_of_others(x, y, b, i, robot_pos, robot_goal, human_pos, human_goal, min_sep):
    """True when the point (x, y) clears episode b's robot and every other human (positions and
    goals)."""
    sq = min_sep * min_sep
    if (x - robot_pos[b, 0]) ** 2 + (y - robot_pos[b, 1]) ** 2 < sq:
        return False
    if (x - robot_goal[b, 0]) ** 2 + (y - robot_goal[b, 1]) ** 2 < sq:
        return False
    for j in range(human_pos.shape[1]):
        if j == i:
            continue
        if (x - human_pos[b, j, 0]) ** 2 + (y - human_pos[b, j, 1]) ** 2 < sq:
            return False
        if (x - human_goal[b, j, 0]) ** 2 + (y - human_goal[b, j, 1]) ** 2 < sq:
            return False
    return True


# The mutable arrays of a CrowdState as the compiled step sees them (shapes as there): every
# field but ``step``, in the same order.
KernelState = NamedTuple(  # noqa: UP014  (the fields come from CrowdState, not a class body)
    "KernelState", [(f.name, np.ndarray) for f in fields(CrowdState) if f.name != "step"]
)


class KernelParams(NamedTuple):
    """The scalar settings of the compiled step. model: 0 ORCA, 1 social force, 2 velocities
    given (a Python model); max_neighbors −1 = every agent."""

    model: int
    robot_visible: bool
    dt: float
    orca_radius: float
    body_human: float
    body_robot: float
    neighbor_dist: float
    max_neighbors: int
    time_horizon: float
    goal_shifts: bool
    end_goal_changes: bool
    goal_tolerance: float
    min_separation: float
    sf_a: float
    sf_b: float
    sf_ki: float


# the unused model's settings (built once: kernel_params runs on every step and rollout)
_DEFAULT_ORCA, _DEFAULT_FORCE = OrcaHumans(), SocialForceHumans()


def kernel_params(config: CrowdConfig) -> KernelParams:
    model = config.human_model
    orca = model if isinstance(model, OrcaHumans) else _DEFAULT_ORCA
    force = model if isinstance(model, SocialForceHumans) else _DEFAULT_FORCE
    kind = 0 if isinstance(model, OrcaHumans) else 1 if isinstance(model, SocialForceHumans) else 2
    return KernelParams(
        model=kind,
        robot_visible=bool(config.robot_visible),
        dt=float(config.time_step),
        orca_radius=float(config.bodies.human_radius + orca.safety_margin),
        body_human=float(config.bodies.human_radius),
        body_robot=float(config.bodies.robot_radius),
        neighbor_dist=float(orca.neighbor_dist),
        max_neighbors=-1 if orca.max_neighbors is None else int(orca.max_neighbors),
        time_horizon=float(orca.time_horizon),
        goal_shifts=bool(config.goals.goal_shifts),
        end_goal_changes=bool(config.goals.end_goal_changes),
        goal_tolerance=float(config.limits.goal_tolerance),
        min_separation=float(config.goals.min_separation),
        sf_a=float(force.a),
        sf_b=float(force.b),
        sf_ki=float(force.ki),
    )


_state_arrays = operator.attrgetter(*KernelState._fields)


def _kernel_state(state: CrowdState) -> KernelState:
    """Copies of the state's arrays (the compiled step works in place)."""
    return KernelState(*[array.copy() for array in _state_arrays(state)])


# The compiled step below works on whole batches, one helper call per step (not per episode),
# reads and writes arrays element by element (no views) and gets its buffers from the caller:
# every array that crosses a call or is sliced costs atomic reference-count updates, and every
# allocation a call into numba's runtime.


class Scratch(NamedTuple):
    """Buffers of the compiled step (``_scratch``): one scene of M = N (+ 1 with a visible
    robot) agents — pos, vel, pref, out (M, 2), radii, vmax (M,), ORCA's work (4, M, 2),
    nbr_idx (M,) int64, nbr_dist (M,) — and new_vel (B, N, 2), every episode's new human
    velocities."""

    pos: np.ndarray
    vel: np.ndarray
    pref: np.ndarray
    radii: np.ndarray
    vmax: np.ndarray
    out: np.ndarray
    work: np.ndarray
    nbr_idx: np.ndarray
    nbr_dist: np.ndarray
    new_vel: np.ndarray


@njit(cache=True)
def _scratch(bsz, n, p):
    """``Scratch`` for B episodes of N humans, allocated once per ``step`` or ``rollout``."""
    m = n + 1 if p.robot_visible else n
    return Scratch(np.empty((m, 2)), np.empty((m, 2)), np.zeros((m, 2)), np.empty(m),
                   np.zeros(m), np.empty((m, 2)), np.empty((4, m, 2)),
                   np.empty(m, dtype=np.int64), np.empty(m), np.empty((bsz, n, 2)))  # fmt: skip


@njit(cache=True, inline="always")
def _human_velocities(s, p, scratch):
    """Every episode's humans' new velocities into scratch's new_vel (B, N, 2) by the built-in
    model p.model (0 ORCA, 1 social force), each from its episode's pre-move state."""
    pos, vel, pref, radii, vmax, out, work, nbr_idx, nbr_dist, new_vel = scratch
    robot_pos, robot_vel = s.robot_pos, s.robot_vel
    human_pos, human_vel, human_goal, v_pref = s.human_pos, s.human_vel, s.human_goal, s.v_pref
    bsz, n = human_pos.shape[0], human_pos.shape[1]
    # the same radii for every episode (the robot's own ORCA output is not used)
    for i in range(n):
        radii[i] = p.orca_radius if p.model == 0 else p.body_human
    if p.robot_visible:
        radii[n] = p.orca_radius if p.model == 0 else p.body_robot
    k_nbrs = pos.shape[0] - 1 if p.max_neighbors < 0 else p.max_neighbors
    for b in range(bsz):
        for i in range(n):
            for d in range(2):
                pos[i, d] = human_pos[b, i, d]
                vel[i, d] = human_vel[b, i, d]
        if p.robot_visible:
            for d in range(2):
                pos[n, d] = robot_pos[b, d]
                vel[n, d] = robot_vel[b, d]
        if p.model == 0:
            for i in range(n):
                gx, gy = human_goal[b, i, 0] - pos[i, 0], human_goal[b, i, 1] - pos[i, 1]
                scale = 1.0 / max(np.sqrt(gx * gx + gy * gy), 1.0)
                pref[i, 0], pref[i, 1] = gx * scale, gy * scale
                vmax[i] = v_pref[b, i]
            # the humans' velocities only (the robot's own ORCA output would not be used)
            orca_scene(pos, vel, pref, radii, vmax, p.dt, p.neighbor_dist, k_nbrs,
                       p.time_horizon, out, work, nbr_idx, nbr_dist, n)  # fmt: skip
        else:
            social_force_scene(pos, vel, human_goal[b], v_pref[b], radii, n, p.sf_a, p.sf_b,
                               p.sf_ki, p.dt, out)  # fmt: skip
        for i in range(n):
            for d in range(2):
                new_vel[b, i, d] = out[i, d]


@njit(cache=True, inline="always")
def _move(s, robot_cmd, new_vel, dt):
    """Move every episode's robot by robot_cmd (B, 2) and its humans by new_vel (B, N, 2)."""
    robot_pos, robot_vel, human_pos, human_vel = s.robot_pos, s.robot_vel, s.human_pos, s.human_vel
    for b in range(human_pos.shape[0]):
        for d in range(2):
            robot_vel[b, d] = robot_cmd[b, d]
            robot_pos[b, d] += robot_cmd[b, d] * dt
        for i in range(human_pos.shape[1]):
            for d in range(2):
                human_vel[b, i, d] = new_vel[b, i, d]
                human_pos[b, i, d] += new_vel[b, i, d] * dt


@njit(cache=True)
def _goal_events(s, p):
    """Goal shifts and end-goal changes of every episode after its move, in place."""
    robot_pos, robot_goal = s.robot_pos, s.robot_goal
    human_pos, human_goal = s.human_pos, s.human_goal
    threshold, pending, shift_candidates = s.shift_threshold, s.shift_pending, s.shift_candidates
    goal_candidates, goal_changes = s.goal_candidates, s.goal_changes
    human_id, next_id, skipped = s.human_id, s.next_id, s.skipped_goal_events
    sep = p.min_separation
    for b in range(human_pos.shape[0]):
        for i in range(human_pos.shape[1]):
            gx = human_goal[b, i, 0] - human_pos[b, i, 0]
            gy = human_goal[b, i, 1] - human_pos[b, i, 1]
            remaining = np.sqrt(gx * gx + gy * gy)
            if p.goal_shifts:
                for k in range(threshold.shape[2]):
                    if pending[b, i, k]:
                        if remaining < threshold[b, i, k]:
                            pending[b, i, k] = False
                            accepted = False
                            for c in range(shift_candidates.shape[3]):
                                x = human_goal[b, i, 0] + shift_candidates[b, i, k, c, 0]
                                y = human_goal[b, i, 1] + shift_candidates[b, i, k, c, 1]
                                if _clear_of_others(x, y, b, i, robot_pos, robot_goal, human_pos,
                                                    human_goal, sep):  # fmt: skip
                                    human_goal[b, i, 0], human_goal[b, i, 1] = x, y
                                    accepted = True
                                    break
                            if not accepted:
                                skipped[b] += 1
                        break  # thresholds are taken in order, one at a time
            if p.end_goal_changes and remaining < p.goal_tolerance:
                e = goal_changes[b, i]
                if e >= goal_candidates.shape[2]:
                    continue  # pool used up: the human stays at its goal
                goal_changes[b, i] = e + 1
                accepted = False
                for c in range(goal_candidates.shape[3]):
                    x, y = goal_candidates[b, i, e, c, 0], goal_candidates[b, i, e, c, 1]
                    if _clear_of_others(x, y, b, i, robot_pos, robot_goal, human_pos, human_goal,
                                        sep):  # fmt: skip
                        human_goal[b, i, 0], human_goal[b, i, 1] = x, y
                        human_id[b, i] = next_id[b]
                        next_id[b] += 1
                        accepted = True
                        break
                if not accepted:
                    skipped[b] += 1


@njit(cache=True, inline="always")
def _advance(s, robot_cmd, given_vel, p, scratch):
    """One step of every episode, in place: the humans' new velocities from the pre-move state,
    the move, then the goal dynamics. s: KernelState; robot_cmd (B, 2); given_vel (B, N, 2) the
    humans' new velocities when p.model == 2 (a Python model), else unused; scratch: ``Scratch``."""
    if p.model == 2:
        new_vel = given_vel
    else:
        _human_velocities(s, p, scratch)
        new_vel = scratch.new_vel
    _move(s, robot_cmd, new_vel, p.dt)
    if p.goal_shifts or p.end_goal_changes:
        _goal_events(s, p)


@njit(cache=True)
def _step(arrays, robot_cmd, given_vel, params):
    """``_advance`` with its own buffers (one step). arrays: a KernelState's arrays and params:
    KernelParams' values, as plain tuples (numba works out a plain tuple argument's type in C,
    a named tuple's in Python: about 3 µs more a call)."""
    s, p = KernelState(*arrays), KernelParams(*params)
    _advance(s, robot_cmd, given_vel, p, _scratch(s.human_pos.shape[0], s.human_pos.shape[1], p))


def _as_state(arrays: KernelState, step_index: int) -> CrowdState:
    return CrowdState(step_index, *arrays)  # KernelState: CrowdState's fields after step


_last_params: tuple[CrowdConfig, tuple] | None = None


def _step_params(config: CrowdConfig) -> tuple:
    """``kernel_params(config)`` as a plain tuple, built again only when ``config`` is another
    object than at the last call (a runner steps with one config frame after frame)."""
    global _last_params
    if _last_params is None or _last_params[0] is not config:
        _last_params = (config, tuple(kernel_params(config)))
    return _last_params[1]


def _python_velocities(config: CrowdConfig, arrays: KernelState, step_index: int) -> np.ndarray:
    """A Python human model's new velocities (B, N, 2), checked."""
    n_shape = arrays.human_pos.shape
    new = np.asarray(config.human_model.velocities(_as_state(arrays, step_index), config), float)
    if new.shape != n_shape or not np.all(np.isfinite(new)):
        raise ValueError(
            f"human_model.velocities: expected finite values of shape {n_shape}, got {new.shape}"
        )
    return new


_NO_VELOCITIES = np.zeros((0, 0, 2))


def step(state: CrowdState, robot_velocity, config: CrowdConfig) -> CrowdState:
    """The next state: the robot moves by ``robot_velocity`` (B, 2), the humans by their model.

    All agents move simultaneously from the pre-move state; goal dynamics act after the move.
    """
    cmd = np.asarray(robot_velocity, dtype=np.float64)
    if cmd.shape != (state.batch_size, 2):
        raise ValueError(f"robot_velocity: expected shape {(state.batch_size, 2)}, got {cmd.shape}")
    if not np.isfinite(cmd).all():
        raise ValueError("robot_velocity: all values must be finite")
    arrays = _kernel_state(state)
    given = _NO_VELOCITIES if config.compiled else _python_velocities(config, arrays, state.step)
    _step(tuple(arrays), cmd, given, _step_params(config))
    return _as_state(arrays, state.step + 1)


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


@njit(cache=True)
def _termination_flags(timed_out, robot_pos, robot_goal, human_pos, collision_distance,
                       goal_tolerance, flags):  # fmt: skip
    """``termination``'s flags into flags (3, B) bool — rows timeout, collision, reached — from
    robot_pos, robot_goal (B, 2) and human_pos (B, N, 2); timed_out: the state's step is the
    timeout's."""
    for b in range(robot_pos.shape[0]):
        collision = False
        for i in range(human_pos.shape[1]):
            dx, dy = human_pos[b, i, 0] - robot_pos[b, 0], human_pos[b, i, 1] - robot_pos[b, 1]
            collision = collision or np.sqrt(dx * dx + dy * dy) < collision_distance
        gx, gy = robot_pos[b, 0] - robot_goal[b, 0], robot_pos[b, 1] - robot_goal[b, 1]
        reached = np.sqrt(gx * gx + gy * gy) < goal_tolerance
        flags[0, b] = timed_out
        flags[1, b] = not timed_out and collision
        flags[2, b] = not timed_out and not collision and reached


def termination(state: CrowdState, config: CrowdConfig) -> Termination:
    """Timeout, then collision (robot–human centre distance < r_r + r_h), then reach goal."""
    flags = np.empty((3, state.batch_size), dtype=np.bool_)
    _termination_flags(state.step >= config.max_steps, state.robot_pos, state.robot_goal,
                       state.human_pos, float(config.bodies.collision_distance),
                       float(config.limits.goal_tolerance), flags)  # fmt: skip
    return Termination(timeout=flags[0], collision=flags[1], reached=flags[2])


@njit(cache=True, inline="always")
def _rollout_step(t, robot_path, s, given_vel, out_robot, out_humans, out_ids, n_frames, active,
                  p, cmd, scratch):  # fmt: skip
    """Path step t -> t+1 of a rollout: episodes whose robot is within goal_tolerance of its goal
    stop (their n_frames fixed); the others advance and record frame t+1. Returns False when
    every episode has stopped (nothing moved). cmd (B, 2) and scratch (``Scratch``) are
    buffers."""
    robot_pos, robot_goal, human_pos, human_id = s.robot_pos, s.robot_goal, s.human_pos, s.human_id
    bsz, n = human_pos.shape[0], human_pos.shape[1]
    tol2 = p.goal_tolerance * p.goal_tolerance
    for b in range(bsz):
        gx, gy = robot_pos[b, 0] - robot_goal[b, 0], robot_pos[b, 1] - robot_goal[b, 1]
        if gx * gx + gy * gy < tol2:
            active[b] = False
    if not active.any():
        return False
    for b in range(bsz):
        for d in range(2):
            cmd[b, d] = (robot_path[t + 1, d] - robot_path[t, d]) / p.dt
    _advance(s, cmd, given_vel, p, scratch)
    for b in range(bsz):
        if active[b]:
            for d in range(2):
                out_robot[b, t + 1, d] = robot_pos[b, d]
            for i in range(n):
                for d in range(2):
                    out_humans[b, t + 1, i, d] = human_pos[b, i, d]
                out_ids[b, t + 1, i] = human_id[b, i]
            n_frames[b] = t + 2
    return True


@njit(cache=True)
def _rollout(robot_path, s, out_robot, out_humans, out_ids, n_frames, active, p):
    """Every step of a rollout with a built-in human model, in one compiled loop."""
    cmd = np.empty((s.robot_pos.shape[0], 2))
    scratch = _scratch(s.human_pos.shape[0], s.human_pos.shape[1], p)
    for t in range(robot_path.shape[0] - 1):
        if not _rollout_step(t, robot_path, s, _NO_VELOCITIES, out_robot, out_humans, out_ids,
                             n_frames, active, p, cmd, scratch):  # fmt: skip
            break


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

    This is the calibration simulator of ICP (SPEC §4): one compiled loop for the whole batch
    with a built-in human model, a Python loop over steps with a Python one.
    """
    path = np.asarray(robot_path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1:
        raise ValueError(f"robot_path: expected shape (T+1, 2), got {path.shape}")
    if not np.all(np.isfinite(path)):
        raise ValueError("robot_path: all values must be finite")
    bsz, n, t1 = state.batch_size, state.n_humans, path.shape[0]
    arrays = _kernel_state(state)
    out_robot = np.zeros((bsz, t1, 2))
    out_humans = np.zeros((bsz, t1, n, 2))
    out_ids = np.zeros((bsz, t1, n), dtype=np.int64)
    out_robot[:, 0], out_humans[:, 0] = arrays.robot_pos, arrays.human_pos
    out_ids[:, 0] = arrays.human_id
    n_frames = np.ones(bsz, dtype=np.int64)
    active = np.ones(bsz, dtype=np.bool_)
    params = kernel_params(config)
    outputs = (out_robot, out_humans, out_ids, n_frames, active)
    if config.compiled:
        _rollout(path, arrays, *outputs, params)
    else:
        buffers = (np.empty((bsz, 2)), _scratch(bsz, n, params))
        for t in range(t1 - 1):
            given = _python_velocities(config, arrays, state.step + t)
            if not _rollout_step(t, path, arrays, given, *outputs, params, *buffers):
                break
    return Rollout(out_robot, out_humans, out_ids, n_frames, arrays.skipped_goal_events)
