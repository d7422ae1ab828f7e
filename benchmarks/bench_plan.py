"""MPC solve times, OSQP SCP beside the cvxpy reference, and the share of infeasible solves.

Run: .venv/bin/python benchmarks/bench_plan.py

Two families of crowd states, 60 per crowd size, radii growing 0.05 m per prediction step (a
conformal-like margin), constant-velocity predictions:
- "loop": planning instants of closed-loop circle-crossing episodes (SPEC §1, ORCA humans
  reacting to the robot) in which the robot executes the first velocity of the OSQP plan: the
  realistic states;
- "cross": ``plan.scenes.random_crowd_scene``, everyone walking straight through the circle
  with no avoidance: harder, with humans close to the robot.
Per state and planner, three solves are timed:
- cold: radii r, no previous plan;
- warm (ICP): ICP's pattern within one planning instant, i.e. the nominal plan with radii 0
  first (untimed), then radii r with previous = that plan (regularised and warm-started);
- warm (same): radii r again with previous = the cold plan of the same problem.
Medians are over all states; the first solve per crowd size (structure build) is not timed.
Infeasible verdicts are cross-checked by a multi-start SLSQP search for any plan meeting the
collision constraints (only p_1..p_5 matter), to count verdicts that a feasible plan refutes
(tests/slow/test_planner_oracle.py is the stronger, IPOPT-based check).

The headline figures (DESIGN "Speed": MPC solve at N = 10, warm (ICP pattern) <= 1 ms, cold
<= 2 ms median) are printed beside their targets and beside the figures before the speed-up
(``BEFORE``: commit 7a5421a), with the machine load: the machine is shared, so compare runs
at similar load.
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import os

import numpy as np
from common import print_table
from scipy.optimize import minimize

from icp_pipeline.plan import CvxpyPlanner, MpcConfig, Plan, Planner, ScpOsqpPlanner
from icp_pipeline.plan.scenes import random_crowd_scene
from icp_pipeline.sim import (
    CrowdConfig,
    case_rng,
    circle_crossing,
    from_scenarios,
    step,
    termination,
)

CROWDS = (5, 10, 15, 20)
EPISODES = 4
STATES = 60  # planning instants per crowd size, spread over the episodes
T_PRED = 5
RADII = 0.05 * np.arange(1, T_PRED + 1)
SHARES = ("nominal_infeasible", "infeasible", "icp_infeasible")  # radii 0, radii r, ICP
# DESIGN "Speed" targets: median MPC solve (ms) at N = 10.
TARGETS_MS = {"warm(ICP)": 1.0, "cold": 2.0}
# Before the speed-up, at commit 7a5421a: the DESIGN table's figures (warm (ICP) / cold, N = 10)
# and this benchmark's own medians per state family at that commit, measured here at load
# 0.6-3.0 (1-min average) alongside other work.
BEFORE_COMMIT = "7a5421a"
BEFORE_MS = {"warm(ICP)": 1.4, "cold": 3.0}
BEFORE_BENCH_MS = {
    ("loop", "warm(ICP)"): 0.355,
    ("loop", "cold"): 1.15,
    ("cross", "warm(ICP)"): 0.438,
    ("cross", "cold"): 2.13,
}


def crowd_states(n_humans: int, config: MpcConfig) -> list[tuple[np.ndarray, ...]]:
    """(start (2,), goal (2,), predictions (N, T_pred, 2)) of closed-loop planning instants."""
    crowd = CrowdConfig()
    planner = ScpOsqpPlanner(config)
    states = []
    for episode in range(EPISODES):
        state = from_scenarios([circle_crossing(n_humans, case_rng(7, episode))], crowd)
        cache: Plan | None = None
        cache_step = 0
        while not termination(state, crowd).done[0]:
            start, goal = state.robot_pos[0], state.robot_goal[0]
            ahead = crowd.time_step * np.arange(1, T_PRED + 1)
            predictions = (
                state.human_pos[0][:, None] + ahead[None, :, None] * state.human_vel[0][:, None]
            )
            states.append((start, goal, predictions))
            plan = planner.solve(start, goal, predictions, RADII)
            if plan.status != "infeasible":
                cache, cache_step = plan, 0
            else:
                cache_step += 1  # SPEC §3 fallback: follow the last feasible plan
            if cache is None or cache_step >= config.horizon:
                velocity = np.zeros(2)
            else:
                velocity = cache.velocities[cache_step]
            state = step(state, velocity[None], crowd)
    picks = np.linspace(0, len(states) - 1, STATES).round().astype(int)
    return [states[k] for k in picks]


def crossing_states(n_humans: int, config: MpcConfig) -> list[tuple[np.ndarray, ...]]:
    """(start (2,), goal (2,), predictions (N, T_pred, 2)) of synthetic crossing scenes."""
    rng = np.random.default_rng(n_humans)
    scenes = [random_crowd_scene(rng, n_humans) for _ in range(STATES)]
    return [(s.robot_position, s.robot_goal, s.predictions(T_PRED, config.dt)) for s in scenes]


def timed_solves(planner: Planner, states: list[tuple[np.ndarray, ...]]) -> dict[str, np.ndarray]:
    """Solve times (s) and SCP iterations of the cold and the two warm solves, per state."""
    start, goal, predictions = states[0]
    nominal = planner.solve(start, goal, predictions, np.zeros(T_PRED))
    planner.solve(start, goal, predictions, RADII, previous=nominal)  # build both structures
    rows = []
    for start, goal, predictions in states:
        cold = planner.solve(start, goal, predictions, RADII)
        nominal = planner.solve(start, goal, predictions, np.zeros(T_PRED))
        icp = same = None
        if nominal.status != "infeasible":
            icp = planner.solve(start, goal, predictions, RADII, previous=nominal)
        if cold.status != "infeasible":
            same = planner.solve(start, goal, predictions, RADII, previous=cold)
        rows.append((cold, nominal, icp, same))
    nan = float("nan")
    return {
        "cold": np.array([r[0].solve_time for r in rows]),
        "cold_iter": np.array([r[0].iterations for r in rows]),
        "icp": np.array([nan if r[2] is None else r[2].solve_time for r in rows]),
        "icp_iter": np.array([nan if r[2] is None else r[2].iterations for r in rows]),
        "same": np.array([nan if r[3] is None else r[3].solve_time for r in rows]),
        "infeasible": np.array([r[0].status == "infeasible" for r in rows]),
        "nominal_infeasible": np.array([r[1].status == "infeasible" for r in rows]),
        "icp_infeasible": np.array(
            [r[2] is not None and r[2].status == "infeasible" for r in rows]
        ),
    }


def feasible_plan_exists(
    start: np.ndarray, predictions: np.ndarray, radii: np.ndarray, config: MpcConfig
) -> bool:
    """Multi-start SLSQP search for velocities v_0..v_{C-1} meeting every collision distance."""
    steps = config.collision.n_collision_steps
    needed = config.collision.distance + radii[:steps]

    def gaps(v: np.ndarray) -> np.ndarray:
        p = start + np.cumsum(v.reshape(steps, 2) * config.dt, axis=0)
        return (np.linalg.norm(p[None] - predictions[:, :steps], axis=-1) - needed).ravel()

    rng = np.random.default_rng(0)
    bounds = [(-config.limits.v_max, config.limits.v_max)] * (2 * steps)
    for _ in range(30):
        result = minimize(
            lambda v: 0.0,
            rng.uniform(-config.limits.v_max, config.limits.v_max, 2 * steps),
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": gaps}],
        )
        if np.min(gaps(np.clip(result.x, -config.limits.v_max, config.limits.v_max))) >= 0.0:
            return True
    return False


def load() -> str:
    """The machine's 1, 5 and 15-minute load averages."""
    return "load average " + " / ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    config = MpcConfig()
    print(f"start: {load()} ({os.cpu_count()} cores)")
    timing_rows, status_rows, headline = [], [], {}
    for n_humans in CROWDS:
        families = {
            "loop": crowd_states(n_humans, config),
            "cross": crossing_states(n_humans, config),
        }
        for family, states in families.items():
            fast = timed_solves(ScpOsqpPlanner(config), states)
            reference = timed_solves(CvxpyPlanner(config), states)
            row: list[object] = [n_humans, family]
            for kind in ("cold", "icp", "same"):
                fast_ms, ref_ms = (
                    1e3 * np.nanmedian(fast[kind]),
                    1e3 * np.nanmedian(reference[kind]),
                )
                row += [fast_ms, ref_ms, f"{ref_ms / fast_ms:.1f}x"]
                if n_humans == 10 and kind in ("cold", "icp"):
                    headline[(family, "cold" if kind == "cold" else "warm(ICP)")] = fast_ms
            row.append(f"{np.mean(fast['cold_iter']):.1f} / {np.nanmean(fast['icp_iter']):.1f}")
            timing_rows.append(row)
            infeasible = [x for x, bad in zip(states, fast["infeasible"], strict=True) if bad]
            refuted = sum(feasible_plan_exists(s, p, RADII, config) for s, _, p in infeasible)
            shares = [f"{100 * np.mean(fast[k]):.1f} %" for k in SHARES]
            agree = np.mean(fast["infeasible"] == reference["infeasible"])
            verdict_ms = fast["cold"][fast["infeasible"]]
            status_rows.append(
                [
                    n_humans,
                    family,
                    *shares,
                    f"{refuted} / {len(infeasible)}",
                    f"{100 * agree:.0f} %",
                    f"{1e3 * np.median(verdict_ms):.2f}" if verdict_ms.size else "-",
                ]
            )
    print(f"Median solve time (ms) over {STATES} states, OSQP SCP vs cvxpy/CLARABEL, same states")
    header = ["N", "states"]
    for kind in ("cold", "warm(ICP)", "warm(same)"):
        header += [f"{kind} osqp", f"{kind} cvxpy", "ratio"]
    print_table([*header, "SCP iter cold / warm(ICP)"], timing_rows)
    print(f"\nShare of infeasible solves (OSQP), radii r = {RADII[0]:.2f}..{RADII[-1]:.2f} m")
    print_table(
        [
            "N",
            "states",
            "radii 0",
            "radii r",
            "ICP re-solve",
            "refuted by SLSQP",
            "= cvxpy's",
            "verdict ms (restarts incl.)",
        ],
        status_rows,
    )
    print(f"\nHeadline (DESIGN targets), N=10, OSQP SCP; before = commit {BEFORE_COMMIT}")
    rows = []
    for (family, kind), now in headline.items():
        target, before, bench = TARGETS_MS[kind], BEFORE_MS[kind], BEFORE_BENCH_MS[family, kind]
        rows.append(
            [
                f"{kind} {family}",
                now,
                f"<= {target:g}",
                "met" if now <= target else "NOT met",
                before,
                f"{before / now:.1f}x",
                bench,
                f"{bench / now:.1f}x",
            ]
        )
    print_table(
        [
            "median solve (ms)",
            "now",
            "target",
            "verdict",
            "before (DESIGN)",
            "speed-up",
            "before (this bench)",
            "speed-up",
        ],
        rows,
    )
    print(f"end: {load()}")


if __name__ == "__main__":
    main()
