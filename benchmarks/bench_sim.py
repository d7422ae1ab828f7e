"""Batched ORCA and crowd stepping: µs per call against the DESIGN targets and the figures at
7a5421a (``PREVIOUS_COMMIT``). Each figure is the median of ``--rounds`` rounds of medians.

Run: .venv/bin/python benchmarks/bench_sim.py [--rounds 5]
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import argparse

import numpy as np
from common import figure, load_average, median_time, print_figures

from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios, rollout, step
from icp_pipeline.sim.orca import orca_velocities

ORCA = dict(time_step=0.25, neighbor_dist=10.0, time_horizon=5.0)
TARGET_US = {(8, 11): 20.0}  # DESIGN "Speed"
# µs at 7a5421a on this machine: DESIGN gives 22-34 for 8 x 11 (quiet); the others were measured
# with that commit's code beside this one's (load about 10 on 2 cores: read them as ratios)
PREVIOUS_US = {(8, 11): 22.0}


def crowd_arrays(b: int, m: int) -> tuple[np.ndarray, ...]:
    """Circle-crossing scenes a few steps in: positions, velocities, prefs (B, M, 2)."""
    scenarios = [circle_crossing(m - 1, case_rng(0, k)) for k in range(b)]
    pos = np.stack([np.vstack([s.human_starts, s.robot_start]) for s in scenarios])
    goals = np.stack([np.vstack([s.human_goals, s.robot_goal]) for s in scenarios])
    pref = (goals - pos) / np.maximum(np.linalg.norm(goals - pos, axis=-1, keepdims=True), 1.0)
    return pos, 0.5 * pref, pref


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5, help="rounds of medians (median taken)")
    args = parser.parse_args()
    load = load_average()
    rounds = max(1, args.rounds)

    def us(fn, repeat: int) -> float:
        return 1e6 * float(np.median([median_time(fn, repeat=repeat) for _ in range(rounds)]))

    rows = []
    for b, m in [(1, 11), (8, 11), (8, 21), (64, 11)]:
        pos, vel, pref = crowd_arrays(b, m)
        radii, vmax = np.full((b, m), 0.56), np.ones((b, m))
        value = us(
            lambda pos=pos, vel=vel, pref=pref, radii=radii, vmax=vmax, m=m: orca_velocities(
                pos, vel, pref, radii, vmax, max_neighbors=m, **ORCA
            ),
            repeat=2000,
        )
        rows.append(
            figure(
                f"orca_velocities B={b} M={m}",
                value,
                "µs",
                TARGET_US.get((b, m)),
                PREVIOUS_US.get((b, m)),
            )
        )

    cfg = CrowdConfig()
    state = from_scenarios([circle_crossing(10, case_rng(0, k)) for k in range(8)], cfg)
    zero = np.zeros((8, 2))
    rows.append(figure("crowd step B=8 N=10", us(lambda: step(state, zero, cfg), 2000), "µs"))
    path = np.linspace(state.robot_pos[0], state.robot_goal[0], 50)
    rows.append(
        figure(
            "calibration rollout B=8 N=10, 49 steps",
            us(lambda: rollout(state, path, cfg), 200),
            "µs",
        )
    )
    print_figures(rows, load)


if __name__ == "__main__":
    main()
