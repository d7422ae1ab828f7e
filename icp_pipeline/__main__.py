"""`python -m icp_pipeline`: until the Hydra pipeline lands, a simulator demo.

Runs a few circle-crossing episodes in which the robot is an ORCA agent (SPEC §7) and prints a
summary per episode.
"""

from __future__ import annotations

import numpy as np

from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing, from_scenarios, step, termination
from icp_pipeline.sim.orca_robot import orca_robot_velocity


def main(episodes: int = 5, humans: int = 10, seed: int = 0) -> None:
    config = CrowdConfig()
    print(f"{'case':>4} {'outcome':>10} {'time s':>7} {'min dist m':>10}")
    for case in range(episodes):
        state = from_scenarios([circle_crossing(humans, case_rng(seed, case))], config)
        min_dist = np.inf
        while not (flags := termination(state, config)).done[0]:
            gaps = np.linalg.norm(state.human_pos[0] - state.robot_pos[0], axis=1)
            min_dist = min(min_dist, gaps.min())
            state = step(state, orca_robot_velocity(state, config), config)
        outcome = "timeout" if flags.timeout[0] else "collision" if flags.collision[0] else "reach_goal"
        print(f"{case:>4} {outcome:>10} {state.step * config.time_step:>7.2f} {min_dist:>10.3f}")


if __name__ == "__main__":
    main()
