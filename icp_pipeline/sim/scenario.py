"""Circle-crossing scenarios (SPEC §1): robot and humans start near a circle, goals antipodal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CircleCrossingConfig:
    """Parameters of the circle-crossing generator.

    ``min_separation`` is 0.4 + 0.4 + 0.25 m: a start is rejected within that distance of any
    earlier agent's position or goal (robot included).
    """

    circle_radius: float = 6.0
    v_pref_low: float = 0.5
    v_pref_high: float = 1.5
    noise_per_v_pref: float = 2.0  # start noise u ~ U(-2 v_pref, 2 v_pref) per axis
    min_separation: float = 1.05
    max_tries: int = 10_000

    def __post_init__(self) -> None:
        if not (self.circle_radius > 0):
            raise ValueError(f"circle_radius: must be > 0, got {self.circle_radius}")
        if not (0 < self.v_pref_low <= self.v_pref_high):
            raise ValueError(
                f"v_pref_low, v_pref_high: need 0 < low <= high, got {self.v_pref_low}, "
                f"{self.v_pref_high}"
            )
        if self.noise_per_v_pref < 0 or self.min_separation < 0:
            raise ValueError("noise_per_v_pref, min_separation: must be non-negative")


@dataclass(frozen=True)
class Scenario:
    """One episode's initial conditions. N humans.

    robot_start, robot_goal: (2,); human_starts, human_goals: (N, 2); v_pref: (N,).
    """

    robot_start: np.ndarray
    robot_goal: np.ndarray
    human_starts: np.ndarray
    human_goals: np.ndarray
    v_pref: np.ndarray

    @property
    def n_humans(self) -> int:
        return self.human_starts.shape[0]


def draw_clear_point(
    rng: np.random.Generator,
    center_radius: float,
    noise: float,
    occupied: np.ndarray,
    min_separation: float,
    max_tries: int,
) -> np.ndarray | None:
    """A point c·(cos φ, sin φ) + U(-noise, noise)² at least ``min_separation`` from ``occupied``.

    occupied: (K, 2) points to keep clear of. Returns (2,) or None after ``max_tries`` rejections.
    """
    for _ in range(max_tries):
        phi = rng.uniform(0.0, 2.0 * np.pi)
        point = center_radius * np.array([np.cos(phi), np.sin(phi)]) + rng.uniform(
            -noise, noise, size=2
        )
        if (
            occupied.shape[0] == 0
            or np.min(np.linalg.norm(occupied - point, axis=1)) >= min_separation
        ):
            return point
    return None


def circle_crossing(
    n_humans: int, rng: np.random.Generator, config: CircleCrossingConfig | None = None
) -> Scenario:
    """Draw one circle-crossing scenario with ``n_humans`` humans (placed one at a time)."""
    config = config or CircleCrossingConfig()
    if int(n_humans) != n_humans or n_humans < 0:
        raise ValueError(f"n_humans: must be a non-negative integer, got {n_humans}")
    theta = rng.uniform(0.0, 2.0 * np.pi)
    robot_start = config.circle_radius * np.array([np.cos(theta), np.sin(theta)])
    occupied = [robot_start, -robot_start]  # earlier agents' positions and goals
    starts, v_prefs = [], []
    for i in range(n_humans):
        v_pref = rng.uniform(config.v_pref_low, config.v_pref_high)
        start = draw_clear_point(
            rng,
            config.circle_radius,
            config.noise_per_v_pref * v_pref,
            np.asarray(occupied),
            config.min_separation,
            config.max_tries,
        )
        if start is None:
            raise RuntimeError(
                f"circle_crossing: no clear start for human {i} of {n_humans} after "
                f"{config.max_tries} tries; lower the number of humans or min_separation"
            )
        starts.append(start)
        v_prefs.append(v_pref)
        occupied += [start, -start]
    human_starts = np.asarray(starts, dtype=np.float64).reshape(n_humans, 2)
    return Scenario(
        robot_start=robot_start,
        robot_goal=-robot_start,
        human_starts=human_starts,
        human_goals=-human_starts,
        v_pref=np.asarray(v_prefs, dtype=np.float64),
    )


def case_rng(base_seed: int, case: int) -> np.random.Generator:
    """The generator of case ``case`` of a configuration: SeedSequence([base_seed, case])."""
    return np.random.default_rng(np.random.SeedSequence([int(base_seed), int(case)]))
