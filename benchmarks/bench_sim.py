"""Batched ORCA and crowd stepping: µs per call against the DESIGN targets.

Run: .venv/bin/python benchmarks/bench_sim.py
"""

from __future__ import annotations

import numpy as np
from common import median_time, print_table

from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios, rollout, step
from icp_pipeline.sim.orca import orca_velocities

ORCA = dict(time_step=0.25, neighbor_dist=10.0, time_horizon=5.0)
TARGET_US = {(8, 11): 50.0}


def crowd_arrays(b: int, m: int) -> tuple[np.ndarray, ...]:
    """Circle-crossing scenes a few steps in: positions, velocities, prefs (B, M, 2)."""
    scenarios = [circle_crossing(m - 1, case_rng(0, k)) for k in range(b)]
    pos = np.stack([np.vstack([s.human_starts, s.robot_start]) for s in scenarios])
    goals = np.stack([np.vstack([s.human_goals, s.robot_goal]) for s in scenarios])
    pref = (goals - pos) / np.maximum(np.linalg.norm(goals - pos, axis=-1, keepdims=True), 1.0)
    return pos, 0.5 * pref, pref


def main() -> None:
    rows = []
    for b, m in [(1, 11), (8, 11), (8, 21), (64, 11)]:
        pos, vel, pref = crowd_arrays(b, m)
        radii, vmax = np.full((b, m), 0.56), np.ones((b, m))
        us = 1e6 * median_time(
            lambda pos=pos, vel=vel, pref=pref, radii=radii, vmax=vmax, m=m: orca_velocities(
                pos, vel, pref, radii, vmax, max_neighbors=m, **ORCA
            ),
            repeat=2000,
        )
        target = TARGET_US.get((b, m))
        rows.append(
            [
                f"orca_velocities B={b} M={m}",
                us,
                target or "-",
                f"{us / target:.2f}" if target else "-",
            ]
        )

    cfg = CrowdConfig()
    state = from_scenarios([circle_crossing(10, case_rng(0, k)) for k in range(8)], cfg)
    zero = np.zeros((8, 2))
    rows.append(
        [
            "crowd step B=8 N=10",
            1e6 * median_time(lambda: step(state, zero, cfg), repeat=2000),
            "-",
            "-",
        ]
    )
    path = np.linspace(state.robot_pos[0], state.robot_goal[0], 50)
    rows.append(
        [
            "calibration rollout B=8 N=10, 49 steps",
            1e6 * median_time(lambda: rollout(state, path, cfg), repeat=200),
            "-",
            "-",
        ]
    )
    print_table(["what", "median µs", "target µs", "ratio"], rows)


if __name__ == "__main__":
    main()
