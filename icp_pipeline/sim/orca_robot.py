"""The robot as one more ORCA agent among the humans (SPEC §7; also a training-data behaviour)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from icp_pipeline.sim.config import CrowdConfig, OrcaHumans
from icp_pipeline.sim.crowd import CrowdState
from icp_pipeline.sim.orca import orca_scene


@njit(cache=True, error_model="numpy")
def _robot_velocities(robot_pos, robot_vel, robot_goal, human_pos, human_vel, v_pref,
                      max_speed, radius, time_step, neighbor_dist, max_neighbors, time_horizon,
                      out):  # fmt: skip
    """Every episode's robot's ORCA velocity into out (B, 2): robot_pos, robot_vel, robot_goal
    (B, 2), human_pos, human_vel (B, N, 2), v_pref (B, N); every agent has ORCA radius
    ``radius``, the humans prefer standing still, max_neighbors −1 = every agent.

    One scene of M = N + 1 agents per episode with the robot as agent 0, so that ORCA works out
    its velocity alone: an agent's velocity depends on the others only through its neighbours,
    sorted by distance with ties in index order, and the humans keep their order.
    """
    m = human_pos.shape[1] + 1
    pos, vel, pref = np.empty((m, 2)), np.empty((m, 2)), np.zeros((m, 2))
    radii, speeds = np.full(m, radius), np.empty(m)
    scene_out, work = np.empty((m, 2)), np.empty((4, m, 2))
    nbr_idx, nbr_dist = np.empty(m, dtype=np.int64), np.empty(m)
    k_nbrs = m - 1 if max_neighbors < 0 else max_neighbors
    for b in range(robot_pos.shape[0]):
        gx, gy = robot_goal[b, 0] - robot_pos[b, 0], robot_goal[b, 1] - robot_pos[b, 1]
        scale = max(np.sqrt(gx * gx + gy * gy), 1.0)
        pref[0, 0], pref[0, 1] = gx / scale, gy / scale
        speeds[0] = max_speed
        for d in range(2):
            pos[0, d], vel[0, d] = robot_pos[b, d], robot_vel[b, d]
        for i in range(m - 1):
            speeds[i + 1] = v_pref[b, i]
            for d in range(2):
                pos[i + 1, d], vel[i + 1, d] = human_pos[b, i, d], human_vel[b, i, d]
        orca_scene(pos, vel, pref, radii, speeds, time_step, neighbor_dist, k_nbrs, time_horizon,
                   scene_out, work, nbr_idx, nbr_dist, 1)  # fmt: skip
        out[b, 0], out[b, 1] = scene_out[0, 0], scene_out[0, 1]


def orca_robot_velocity(
    state: CrowdState, config: CrowdConfig, max_speed: float = 1.0
) -> np.ndarray:
    """The robot's ORCA velocity (B, 2) with ``config``'s ORCA parameters (its human model must
    be ``OrcaHumans``), preferred velocity toward its goal, among the humans of ``state``.

    The humans' own ORCA velocities are not computed; they move by ``crowd.step``.
    """
    orca = config.human_model
    if not isinstance(orca, OrcaHumans):
        raise ValueError(f"human_model: the ORCA robot needs OrcaHumans, got {orca!r}")
    if not (math.isfinite(max_speed) and max_speed >= 0):
        raise ValueError(f"max_speed: must be finite and non-negative, got {max_speed}")
    max_neighbors = -1 if orca.max_neighbors is None else int(orca.max_neighbors)
    out = np.empty((state.batch_size, 2))
    _robot_velocities(state.robot_pos, state.robot_vel, state.robot_goal, state.human_pos,
                      state.human_vel, state.v_pref, float(max_speed), float(config.orca_radius),
                      float(config.time_step), float(orca.neighbor_dist), max_neighbors,
                      float(orca.time_horizon), out)  # fmt: skip
    return out
