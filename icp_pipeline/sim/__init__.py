"""Crowd simulation: circle-crossing scenarios, batched ORCA, social force, crowd stepping."""

from icp_pipeline.sim.crowd import (
    CrowdConfig,
    CrowdState,
    Rollout,
    Termination,
    from_scenarios,
    initial_state,
    rollout,
    step,
    termination,
)
from icp_pipeline.sim.orca import orca_velocities
from icp_pipeline.sim.orca_robot import orca_robot_velocity
from icp_pipeline.sim.scenario import CircleCrossingConfig, Scenario, case_rng, circle_crossing

__all__ = [
    "CircleCrossingConfig",
    "CrowdConfig",
    "CrowdState",
    "Rollout",
    "Scenario",
    "Termination",
    "case_rng",
    "circle_crossing",
    "from_scenarios",
    "initial_state",
    "orca_robot_velocity",
    "orca_velocities",
    "rollout",
    "step",
    "termination",
]
