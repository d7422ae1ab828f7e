"""Bounds that protect the machine, checked with the configuration before any work.

A configuration whose episodes would take too many steps, whose cases would plan arrays larger
than a share of this machine's memory, or whose calibrations would simulate too many episodes is
refused (``ConfigError``: exit 2 naming the key, its value and the limit) before a job folder is
created. Each bound has one override key under ``limits`` (conf/config.yaml, README "Limits"):

- ``limits.max_steps`` (10 000): steps per test episode, ``simulator.limits.time_limit /
  physics.time_step`` (the default 49 s at 0.25 s is 196);
- ``limits.max_memory`` (0.25): the share of this machine's RAM (or of the memory limit of its
  control group, if lower) that the arrays a case plans may take (``planned_bytes``);
- ``limits.max_calibration_episodes`` (256): episodes simulated per calibration, the methods'
  ``cs`` (ICP per iteration, OffCP) and ``offline_cs`` (ACP), 4x the paper's largest (64).

No Hydra here: the checks take the resolved configuration as a plain dict.
"""

from __future__ import annotations

import os
from pathlib import Path

DEFAULTS = {"max_steps": 10_000, "max_memory": 0.25, "max_calibration_episodes": 256}
# Settings of the configuration read below, with the defaults of their classes (a user's yaml
# may leave them out): EpisodeLimits.time_limit, MpcConfig.horizon, CalibrationSimulator.stride.
TIME_LIMIT, PLAN_HORIZON, STRIDE = 49.0, 49, 3
CALIBRATION_KEYS = ("cs", "offline_cs")  # method settings that count calibration episodes
GIB = 1 << 30

__all__ = ["DEFAULTS", "check_limits", "episode_steps", "planned_bytes", "ram_bytes"]


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _positive(value) -> bool:
    return _number(value) and value > 0


def _node(config: dict, *keys: str) -> dict:
    for key in keys:
        config = config.get(key) if isinstance(config, dict) else None
    return config if isinstance(config, dict) else {}


def limits(config: dict) -> dict:
    """The configuration's limits: ``DEFAULTS`` overridden by its ``limits`` node."""
    return {**DEFAULTS, **_node(config, "limits")}


def episode_steps(config: dict) -> tuple[int, str, float] | None:
    """(steps of a test episode, the key that sets its time step or length, that key's value),
    or None when the test crowd's time step or time limit is not a positive number (the
    crowd's own checks refuse it)."""
    simulator = _node(config, "simulator")
    physics = _node(config, "physics")
    time_step = simulator.get("time_step", physics.get("time_step"))
    time_limit = _node(simulator, "limits").get("time_limit", TIME_LIMIT)
    if not (_positive(time_step) and _positive(time_limit)):
        return None
    steps = round(time_limit / time_step)
    if time_limit != TIME_LIMIT:
        return steps, "simulator.limits.time_limit", time_limit
    if time_step == physics.get("time_step"):
        return steps, "physics.time_step", time_step
    return steps, "simulator.time_step", time_step


def _count(value, default: int) -> int:
    return int(value) if _positive(value) else default


def calibration_episodes(config: dict) -> dict[str, int]:
    """The method's calibration sizes by key (``method.cs``, ``method.offline_cs``)."""
    method = _node(config, "method")
    return {
        f"method.{key}": int(method[key]) for key in CALIBRATION_KEYS if _positive(method.get(key))
    }


def planned_bytes(config: dict) -> int:
    """Bytes of the arrays a case of ``config`` allocates (float64 positions, int64 ids), from
    its sizes: F = steps + 1 frames, N humans (A = 1 + N agents), H plan steps, T_obs/T_pred,
    C calibration episodes of H_c + 1 frames with W windows each.

    - the episode (``eval.runner``): positions F x A x 2 and ids F x N, and one decision per
      frame (predictions N x T_pred x 2, the plan (H + 1) x 2 and its H velocities, radii and
      calibration sizes T_pred each), kept until the case is written;
    - one calibration (``methods.calibration``): the rollout of C episodes (positions,
      velocities, goals and preferred velocities, ids: C x (H_c + 1) x A x 7) and its C x W
      windows (history and validity A x T_obs, target, validity and prediction N x T_pred).

    The predictor's own working memory is not counted (a user's predictor is unknown here)."""
    physics = _node(config, "physics")
    humans = _count(_node(config, "scenario").get("humans", config.get("humans")), 1)
    agents = 1 + humans
    t_obs, t_pred = _count(physics.get("t_obs"), 5), _count(physics.get("t_pred"), 5)
    steps = episode_steps(config)
    frames = (steps[0] if steps else 0) + 1
    horizon = _count(_node(config, "planner", "config").get("horizon"), PLAN_HORIZON)
    decision = 8 * (humans * t_pred * 2 + (2 * horizon + 1) * 2 + 2 * t_pred + 8)
    episode = frames * (8 * (agents * 2 + humans) + decision)
    calibration = _node(config, "method", "calibration")
    copies = max(calibration_episodes(config).values(), default=0)
    simulated = _count(calibration.get("horizon"), horizon) + 1
    stride = _count(calibration.get("stride"), STRIDE)
    windows = simulated // stride + 2  # simulated windows, and one anchored to the real history
    rollout = copies * simulated * agents * 7 * 8
    window = agents * t_obs * (2 * 8 + 1) + humans * t_pred * (2 * 8 * 2 + 1)
    return int(episode + rollout + copies * windows * window)


def ram_bytes() -> int:
    """This machine's memory: its physical RAM, or its control group's limit when lower."""
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            ram = min(ram, int(text))
    return ram


def _gib(n: float) -> str:
    return f"{n / GIB:.3g} GiB"


def check_limits(config: dict) -> None:
    """Refuse (``ConfigError`` naming the key, its value and the limit) a configuration beyond
    its limits (module docstring); the limits' own values are checked first."""
    from icp_pipeline.instantiate import ConfigError

    bounds = limits(config)
    for key in ("max_steps", "max_calibration_episodes"):
        value = bounds[key]
        if not (_number(value) and int(value) == value and value >= 1):
            raise ConfigError(f"limits.{key}", value, "must be an integer >= 1")
    if not _positive(bounds["max_memory"]):
        raise ConfigError("limits.max_memory", bounds["max_memory"],
                          "must be > 0 (a share of this machine's RAM)")  # fmt: skip
    steps = episode_steps(config)
    if steps is not None and steps[0] > bounds["max_steps"]:
        count, key, value = steps
        raise ConfigError(
            key, value, f"an episode would take {count} steps (simulator.limits.time_limit / "
            f"its time step), more than limits.max_steps = {bounds['max_steps']}; raise "
            "limits.max_steps if you mean it"
        )  # fmt: skip
    for key, value in calibration_episodes(config).items():
        if value > bounds["max_calibration_episodes"]:
            raise ConfigError(
                key, value, f"more calibration episodes than limits.max_calibration_episodes = "
                f"{bounds['max_calibration_episodes']}; raise it if you mean it"
            )  # fmt: skip
    need, ram = planned_bytes(config), ram_bytes()
    allowed = bounds["max_memory"] * ram
    if need > allowed:
        raise ConfigError(
            "limits.max_memory", bounds["max_memory"], f"the arrays a case plans take "
            f"{_gib(need)} ({steps[0] + 1 if steps else 0} frames), more than this share of "
            f"this machine's {_gib(ram)} of RAM ({_gib(allowed)}); lower the time step, the "
            "episode's time limit or the humans, or raise limits.max_memory if you mean it"
        )  # fmt: skip
