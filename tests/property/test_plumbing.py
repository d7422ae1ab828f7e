"""Plumbing: every configured parameter of every component reaches the computation it
configures. In a stated configuration where the parameter is active, changing it changes that
component's output, observed where the runner sees it: the components are built from the
composed config as the pipeline builds them (``build_components``) and case 0 is played as a
job plays it (``pipeline.play_case``); no kernel is called directly.

``ROWS`` is the table: (leaf, new value, the configuration's overrides beyond ``BASE``, the
output observed). Every leaf of every component group of every shipped configuration is in a
row or in ``NOT_PLUMBED`` with the reason (``test_every_component_leaf_has_a_row_or_a_reason``).
"""

from __future__ import annotations

import functools
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from icp_pipeline.instantiate import ConfigError, build_components
from icp_pipeline.pipeline import play_case

from . import configs

# A small, short closed loop: 5 humans, 6 s (24 frames), ICP with NI = 1, CS = 2.
BASE = ("humans=5", "ni=1", "cs=2", "record=none", "simulator.limits.time_limit=6.0")
# Stated configurations where a parameter is active.
NEAR_GOAL = ("scenario.circle_radius=2.0", "simulator.limits.time_limit=8.0")  # reached at ~4 s
END_GOALS = (  # fast humans on a small circle reach their goals and draw new ones
    "simulator.goals.end_goal_changes=true", "scenario.circle_radius=3.0",
    "scenario.v_pref_low=1.4", "scenario.v_pref_high=1.5", "simulator.limits.time_limit=8.0",
)  # fmt: skip
SHIFTS = ("simulator.goals.goal_shifts=true",)
# the shipped checkpoint's card names the circle crossing: the square one predicts by cv
SQUARE = ("scenario=square_crossing", "predictor=cv")
# End-goal settings of the calibration copies for which no short loop moved the radii.
NOT_FOUND_ACTIVE = ("circle_radius", "noise_per_v_pref")
UNDERSIZED = ("cs=1", "alpha=0.001")  # the rank ⌈(n+1)(1−α)⌉ exceeds n
CALIBRATING = ("method=icp", "method=offcp", "method=acp_a", "method=aicp")


@dataclass(frozen=True)
class Row:
    """``leaf`` set to ``value`` in ``BASE + where`` changes the output ``observe`` (a key of
    ``observed``)."""

    leaf: str
    value: object
    observe: str
    where: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        return f"{self.leaf}={self.value}" + (f" [{' '.join(self.where)}]" if self.where else "")


def rows(prefix: str, values: dict[str, object], observe: str, *where: str) -> list[Row]:
    """One row per ``prefix + key`` of ``values``, all observed alike in one configuration."""
    return [Row(prefix + key, value, observe, where) for key, value in values.items()]


ORCA = {"neighbor_dist": 1.0, "max_neighbors": 1, "time_horizon": 1.0, "safety_margin": 0.5}
CALIBRATION_GOALS = {  # the calibration crowd shifts goals by default
    "goal_shifts": False, "max_goal_shifts": 1, "shift_range": 1.0, "min_separation": 2.0,
    "candidates": 1,
}  # fmt: skip
END_GOAL_DYNAMICS = {
    "max_end_goal_changes": 1, "circle_radius": 4.0, "noise_per_v_pref": 0.5,
    "min_separation": 6.0, "candidates": 1,
}  # fmt: skip
PLANNER = {
    "horizon": 30, "dt": 0.2, "weights.w_goal": 2.0, "weights.w_smooth": 1.0,
    "weights.w_reg": 3.0, "limits.v_max": 0.7, "limits.velocity_limit": "norm",
    "collision.robot_radius": 0.7, "collision.human_radius": 0.7,
    "collision.n_collision_steps": 2, "collision.margin": 0.3, "solver.scp_tol": 0.3,
    "solver.scp_max_iter": 1, "solver.osqp_eps_rough": 0.3, "solver.osqp_max_iter": 25,
    "solver.osqp_polishing": False,
}  # fmt: skip
UNPOLISHED = ("planner.config.solver.osqp_polishing=false",)  # polishing makes a QP exact
CALIBRATION = {
    **{f"human_model.{k}": v for k, v in ORCA.items()},
    **{f"goals.{k}": v for k, v in CALIBRATION_GOALS.items()},
    "time_step": 0.3, "bodies.human_radius": 0.6, "stride": 2, "horizon": 10,
}  # fmt: skip
ACP = {
    "alpha": 0.3, "gamma": 0.5, "window": 4, "n_min": 0, "offline_cs": 3,
    "robot_in_predictor": False, "dt": 0.3,
}  # fmt: skip
AICP = {
    "correction": "scale", "gamma": 0.5, "gamma_start": None, "aggregation": "mean",
    "bound_speed": 0.1, "theta_min": 0.05, "feedback_from": 4,
}  # fmt: skip
ACP_FALLING = ("method=acp_a", "method.gamma=0.5")  # δ moves fast: it falls below α
WIDE_ROBOT = ("planner.config.collision.robot_radius=1.5",)
AICP_GROWING = ("method.gamma=1.0", "method.bound_speed=6.0", "humans=10")

ROWS = [
    # scenario: the drawn scenarios (too few tries to place 12 humans: refused)
    *rows("scenario.", {"humans": 4, "circle_radius": 5.0, "v_pref_low": 0.8, "v_pref_high": 1.2,
                        "noise_per_v_pref": 1.0, "min_separation": 2.0}, "scenario"),
    Row("scenario.max_tries", 1, "build", ("humans=12",)),
    *rows("scenario.", {"humans": 4, "square_width": 8.0, "robot_distance": 3.0,
                        "v_pref_low": 0.8, "v_pref_high": 1.2, "min_separation": 2.0},
          "scenario", *SQUARE),
    Row("scenario.max_tries", 1, "build", (*SQUARE, "humans=12")),
    # the test crowd: the humans' motion (and the episode's end)
    *rows("simulator.human_model.", ORCA, "humans"),
    *rows("simulator.human_model.", {"a": 4.0, "b": 0.5, "ki": 2.0}, "humans",
          "simulator=social_force"),
    Row("simulator.time_step", 0.2, "humans"),
    Row("simulator.robot_visible", False, "humans"),
    Row("simulator.bodies.human_radius", 0.6, "humans"),  # ORCA's radius: body + margin
    Row("simulator.bodies.robot_radius", 6.0, "outcome"),  # a collision from the start
    Row("simulator.limits.time_limit", 5.0, "outcome"),
    Row("simulator.limits.goal_tolerance", 1.5, "outcome", NEAR_GOAL),
    Row("simulator.goals.goal_shifts", True, "humans"),
    *rows("simulator.goals.", {"max_goal_shifts": 1, "shift_range": 1.0}, "humans", *SHIFTS),
    Row("simulator.goals.end_goal_changes", True, "humans", END_GOALS[1:]),
    *rows("simulator.goals.", END_GOAL_DYNAMICS, "humans", *END_GOALS),
    # the predictor: settings checked against the checkpoint's card (another value: refused)
    *rows("predictor.", {"time_step": 0.2, "t_obs": 4, "t_pred": 4,
                         "scenario": "icp_pipeline.sim.SquareCrossing"}, "build"),
    # the planner: the robot's path
    *rows("planner.config.", PLANNER, "robot"),
    *rows("planner.config.solver.", {"osqp_eps_abs": 0.05, "osqp_eps_rel": 0.05}, "robot",
          *UNPOLISHED),
    Row("planner.config.limits.polygon_sides", 32, "robot",
        ("planner.config.limits.velocity_limit=norm",)),
    # ICP: the radii it calibrates (the execution scheme: the robot's path)
    *rows("method.", {"ni": 2, "cs": 3, "alpha": 0.3, "human_goals": "inferred",
                      "robot_visible": False, "robot_in_predictor": False,
                      "windows": "simulated", "dt": 0.3}, "radii"),
    Row("method.es", "sse", "robot"),
    Row("method.undersized", "inf", "radii", UNDERSIZED),
    Row("method.v_pref_range", [1.0, 1.1], "radii", ("method.human_goals=inferred",)),
    # the methods' calibration simulator, for every method that calibrates
    *[row for method in CALIBRATING for row in rows("method.calibration.", CALIBRATION, "radii",
                                                   method)],
    Row("method.calibration.goals.end_goal_changes", True, "radii", END_GOALS[1:]),
    *rows("method.calibration.goals.",
          {k: v for k, v in END_GOAL_DYNAMICS.items() if k not in NOT_FOUND_ACTIVE},
          "radii", *END_GOALS[1:], "method.calibration.goals.end_goal_changes=true",
          "method.alpha=0.5"),  # a central quantile: it moves with the scores
    # OffCP (calibrated once: its step acts on the plan's execution)
    *rows("method.", {"cs": 3, "alpha": 0.3, "robot_in_predictor": False,
                      "windows": "matched"}, "radii", "method=offcp"),
    *rows("method.", {"dt": 0.3, "es": "sse"}, "robot", "method=offcp"),
    Row("method.undersized", "inf", "radii", ("method=offcp", *UNDERSIZED)),
    # ACP-A and ACP-W
    *rows("method.", {**ACP, "aggregation": "max"}, "radii", "method=acp_a"),
    *rows("method.", {**ACP, "aggregation": "mean"}, "radii", "method=acp_w"),
    Row("method.es", "sse", "robot", ("method=acp_a",)),
    Row("method.delta_min", 0.05, "radii", ACP_FALLING),
    Row("method.uncalibrated_update", False, "radii", ("method=acp_a", "method.n_min=0")),
    Row("method.saturation", "bound", "radii", ACP_FALLING),
    Row("method.bound_speed", 0.5, "radii", (*ACP_FALLING, "method.saturation=bound")),
    # the fallback: a robot too wide for the crowd finds no feasible plan; AICP's retries act
    # when its corrected radii (a large step, a high bound) leave none
    Row("method.fallback", "cache", "robot", ("method=nominal", *WIDE_ROBOT)),
    Row("method.relax", "none", "robot", ("method=aicp", *AICP_GROWING)),
    # AICP, with an offset free to fall below ICP's radius
    *rows("method.", AICP, "radii", "method=aicp", "method.theta_min=-0.5"),
    # the ORCA robot: the robot's path (ORCA's time step acts on agents that overlap)
    *rows("method.crowd.human_model.", ORCA, "robot", "method=orca"),
    *rows("method.", {"max_speed": 0.5, "crowd.bodies.human_radius": 0.8}, "robot",
          "method=orca"),
    Row("method.crowd.time_step", 0.5, "robot",
        ("method=orca", "method.crowd.bodies.human_radius=2.0")),
]  # fmt: skip


# Leaves without a row, and why.
NOT_PLUMBED = {
    "_target_": "which component is built: every option is a configuration of its own",
    "_partial_": "how Hydra builds the node (the pipeline adds the predictor and planner)",
    "predictor.checkpoint": "a file: test_the_configured_checkpoint_is_the_one_that_predicts",
    **dict.fromkeys(
        (f"planner.config.solver.{k}" for k in ("escape_restart", "search_restart", "search_cell")),
        "acts only after a failed solve (no short episode has one)",
    ),
    "planner.config.solver.feasibility_tol": "acts only on a plan violating a true constraint "
    "(the conservative linearisation left none, down to 1e-12, in a short episode)",
    **dict.fromkeys(
        (f"method.calibration.goals.{k}" for k in NOT_FOUND_ACTIVE),
        "where a calibration human's new end goal lies: no short closed loop found in which it "
        "moves the radii (the test crowd's rows show these GoalDynamics fields reach the crowd)",
    ),
    # Found inert (no change at any value tried): settings of a shared crowd node that the
    # method's simulator does not read. Reported; the nodes are not this test's to change.
    **dict.fromkeys(
        ("method.calibration.limits.time_limit", "method.calibration.limits.goal_tolerance",
         "method.calibration.bodies.robot_radius"),
        "inert in the calibration copies: they end with the plan, collisions are ignored and "
        "ORCA sees every agent with the human radius (tried: 1.0 s, 1.5 m, 1.0 m)",
    ),
    **dict.fromkeys(
        ("method.crowd.bodies.robot_radius", "method.crowd.robot_visible",
         "method.crowd.limits.time_limit", "method.crowd.limits.goal_tolerance",
         "method.crowd.goals.end_goal_changes",
         *(f"method.crowd.goals.{k}" for k in CALIBRATION_GOALS.keys() | END_GOAL_DYNAMICS)),
        "inert: the ORCA robot reads only the human model, the human radius and the time step "
        "of its crowd node (conf/method/orca.yaml reuses the simulator group)",
    ),
}  # fmt: skip


def _observed(spec) -> dict[str, object]:
    """Every output a row can observe, for case 0 of ``spec`` built and played as a job
    does; ``build``: the refusal, when the components cannot be built."""
    try:
        components = build_components(spec)
    except ConfigError as err:
        return {"build": err.key}
    scenario = components.scenarios[0]
    _, result = play_case(spec, components, 0, [])
    decisions = [d for d in result.decisions if d.radii is not None]
    return {
        "build": None,
        "scenario": np.concatenate(
            [
                np.ravel(getattr(scenario, f))
                for f in ("robot_start", "robot_goal", "human_starts", "human_goals", "v_pref")
            ]
        ),  # fmt: skip
        "humans": result.humans,
        "robot": result.robot,
        "outcome": (result.outcome, result.robot.shape[0]),
        "radii": np.stack([d.radii for d in decisions]) if decisions else None,
        "predictions": np.stack([d.predictions for d in decisions]) if decisions else None,
    }


@functools.cache
def observed(where: tuple[str, ...], changes: tuple[tuple[str, object], ...] = ()) -> dict:
    """``_observed`` of ``BASE + where`` with ``changes`` (leaf, value) set; cached, so a
    configuration's unchanged case is played once (a list value comes as a tuple)."""
    cfg = configs.composed((*BASE, *where))
    return _observed(
        configs.spec(cfg, {k: list(v) if isinstance(v, tuple) else v for k, v in changes})
    )


def differs(a, b) -> bool:
    """Whether two observed outputs differ (arrays: in shape or in any value)."""
    arrays = isinstance(a, np.ndarray) + isinstance(b, np.ndarray)
    if arrays == 2:
        return a.shape != b.shape or not np.array_equal(a, b)
    return arrays == 1 or a != b


@pytest.mark.parametrize("row", ROWS, ids=lambda r: r.id)
def test_a_configured_parameter_changes_its_components_output(row):
    base = observed(row.where)
    value = tuple(row.value) if isinstance(row.value, list) else row.value  # hashable
    changed = observed(row.where, ((row.leaf, value),))
    assert base["build"] is None, f"the stated configuration is refused: {base['build']}"
    if row.observe == "build":  # a value the component checks and refuses
        assert changed["build"] is not None
        return
    assert changed["build"] is None, f"the new value is refused: {changed['build']}"
    assert differs(base[row.observe], changed[row.observe])


def test_every_component_leaf_has_a_row_or_a_reason():
    """The table covers the enumeration: a leaf of a component group in some shipped
    configuration is changed by a row or listed in NOT_PLUMBED; nothing listed is stale."""
    tested = {row.leaf for row in ROWS}
    every = set()
    for overrides in configs.configurations():
        every |= {
            p
            for p in configs.leaves(configs.composed(overrides))
            if p.split(".")[0] in configs.GROUPS
        }
    uncovered = [
        p for p in sorted(every)
        if p not in tested and p not in NOT_PLUMBED and p.rpartition(".")[2] not in NOT_PLUMBED
    ]  # fmt: skip
    assert uncovered == []
    assert [k for k in NOT_PLUMBED if "." in k and k not in every] == []


def test_the_configured_checkpoint_is_the_one_that_predicts(tmp_path):
    """Another checkpoint (the shipped one with one weight scaled, its card beside it) at the
    configured path changes the predictions the method plans with."""
    shipped = Path(configs.spec(configs.composed(BASE)).config["predictor"]["checkpoint"])
    payload = torch.load(shipped, map_location="cpu", weights_only=True)
    name = next(iter(payload["state_dict"]))
    payload["state_dict"][name] = payload["state_dict"][name] * 1.5
    other = tmp_path / "other.pt"
    torch.save(payload, other)
    shutil.copy(shipped.with_suffix(".json"), other.with_suffix(".json"))
    changed = observed((), (("predictor.checkpoint", str(other)),))
    assert differs(observed(())["predictions"], changed["predictions"])
