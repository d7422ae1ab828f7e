"""Synthetic crowd states for planner tests and benchmarks (no simulator needed).

Shapes: N humans, T_pred prediction steps.

Circle crossing without interaction: the robot and N humans start on a circle and walk straight
to the antipodal point (humans at 0.5-1.5 m/s, stopping at their goals, the robot at 1 m/s);
the scene is their state at a random time, and predictions extrapolate at constant velocity.
Humans are redrawn until their current position is clear of the robot (1.05 m, SPEC §1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CrowdScene", "random_crowd_scene"]


@dataclass(frozen=True, slots=True)
class CrowdScene:
    """Robot and humans at one planning instant.

    Attributes
    ----------
    robot_position, robot_goal : ndarray, shape (2,)
    human_positions, human_velocities : ndarray, shape (N, 2)
    """

    robot_position: np.ndarray
    robot_goal: np.ndarray
    human_positions: np.ndarray
    human_velocities: np.ndarray

    def predictions(self, n_steps: int, dt: float) -> np.ndarray:
        """Constant-velocity predictions at t + dt .. t + n_steps dt, shape (N, n_steps, 2)."""
        ahead = dt * np.arange(1, n_steps + 1)
        return self.human_positions[:, None] + ahead[None, :, None] * self.human_velocities[:, None]


def random_crowd_scene(
    rng: np.random.Generator,
    n_humans: int,
    *,
    circle_radius: float = 6.0,
    max_time: float = 8.0,
    clearance: float = 1.05,
) -> CrowdScene:
    """A crowd state with N humans at a random time in [0, max_time] s of a crossing."""
    angle = rng.uniform(0.0, 2.0 * np.pi)
    robot_start = circle_radius * np.array([np.cos(angle), np.sin(angle)])
    robot_goal = -robot_start
    time = rng.uniform(0.0, max_time)
    robot = robot_start + min(time / (2.0 * circle_radius), 1.0) * (robot_goal - robot_start)
    positions = np.empty((n_humans, 2))
    velocities = np.empty((n_humans, 2))
    for i in range(n_humans):
        while True:
            phi = rng.uniform(0.0, 2.0 * np.pi)
            start = circle_radius * np.array([np.cos(phi), np.sin(phi)]) + rng.uniform(-0.5, 0.5, 2)
            speed = rng.uniform(0.5, 1.5)
            path = -2.0 * start
            length = float(np.linalg.norm(path))
            walked = min(speed * time, length)
            position = start + walked / length * path
            if np.linalg.norm(position - robot) >= clearance:
                break
        positions[i] = position
        velocities[i] = 0.0 if walked >= length else speed * path / length
    return CrowdScene(robot, robot_goal, positions, velocities)
