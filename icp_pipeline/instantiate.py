"""From a resolved job configuration (a plain dict, as Hydra composes it) to core objects.

The only place that knows the config's layout; everything it builds takes plain arguments.
``validate`` runs first and names the key, the value and what is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from icp_pipeline.methods import Acp, Icp, Method, NominalMpc, OffCp, OrcaRobot
from icp_pipeline.methods.base import EXECUTION_SCHEMES
from icp_pipeline.plan import CvxpyPlanner, MpcConfig, ScpOsqpPlanner
from icp_pipeline.predict.base import Predictor
from icp_pipeline.sim.crowd import HUMAN_MODELS, CrowdConfig
from icp_pipeline.sim.scenario import CircleCrossingConfig

MPC_METHODS = {"icp": Icp, "offcp": OffCp, "acp_a": Acp, "acp_w": Acp, "nominal": NominalMpc}
METHODS = (*MPC_METHODS, "orca")
PREDICTORS = ("cv", "transformer")
PLANNERS = ("scp_osqp", "cvxpy")


class ConfigError(ValueError):
    """A configuration value outside what is allowed: names the key, the value, the rule."""

    def __init__(self, key: str, value: object, allowed: str) -> None:
        super().__init__(f"config key '{key}' = {value!r}: {allowed}")
        self.key = key


def _check(cfg: dict, key: str, ok, allowed: str) -> None:
    node = cfg
    for part in key.split("."):
        node = node[part]
    if not ok(node):
        raise ConfigError(key, node, allowed)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate(cfg: dict) -> None:
    """Check every user-facing value before any case runs (DESIGN "Errors")."""
    _check(cfg, "humans", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1")
    _check(cfg, "cases", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1")
    _check(cfg, "ni", lambda v: _is_int(v) and v >= 0, "must be an integer >= 0")
    _check(cfg, "cs", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1")
    _check(cfg, "alpha", lambda v: isinstance(v, int | float) and 0 < v < 1, "must lie in (0, 1)")
    _check(cfg, "es", lambda v: v in EXECUTION_SCHEMES, f"must be one of {EXECUTION_SCHEMES}")
    _check(cfg, "seed", _is_int, "must be an integer")
    _check(cfg, "method.name", lambda v: v in METHODS, f"must be one of {METHODS}")
    _check(cfg, "predictor.name", lambda v: v in PREDICTORS, f"must be one of {PREDICTORS}")
    _check(cfg, "planner.name", lambda v: v in PLANNERS, f"must be one of {PLANNERS}")
    _check(
        cfg, "simulator.human_model", lambda v: v in HUMAN_MODELS, f"must be one of {HUMAN_MODELS}"
    )
    _check(cfg, "shard.count", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1")
    _check(
        cfg,
        "shard.index",
        lambda v: _is_int(v) and 0 <= v < cfg["shard"]["count"],
        "must be an integer in [0, shard.count)",
    )
    if cfg["predictor"]["name"] == "transformer" and cfg["predictor"].get("checkpoint"):
        _check(cfg, "predictor.checkpoint", lambda v: Path(v).is_file(), "no such file")


@dataclass(frozen=True)
class JobParts:
    """What a job needs, built from its config: the test crowd, the method's internal
    simulator, the scenario generator's settings, and factories for predictor and method."""

    crowd: CrowdConfig
    method_crowd: CrowdConfig
    scenario: CircleCrossingConfig
    n_humans: int
    cases: int
    seed: int


def job_parts(cfg: dict) -> JobParts:
    sim = cfg["simulator"]
    crowd = CrowdConfig(
        human_model=sim["human_model"],
        goal_shifts=sim["goal_shifts"],
        end_goal_changes=sim["end_goal_changes"],
    )
    sc = cfg["scenario"]
    scenario = CircleCrossingConfig(
        circle_radius=sc["circle_radius"],
        v_pref_low=sc["v_pref_low"],
        v_pref_high=sc["v_pref_high"],
    )
    return JobParts(
        crowd=crowd,
        method_crowd=CrowdConfig(),
        scenario=scenario,
        n_humans=cfg["humans"],
        cases=cfg["cases"],
        seed=cfg["seed"],
    )


def make_predictor(cfg: dict) -> Predictor:
    spec = cfg["predictor"]
    if spec["name"] == "cv":
        from icp_pipeline.predict.cv import ConstantVelocity

        return ConstantVelocity()
    import torch

    from icp_pipeline.predict.transformer import TransformerPredictor

    torch.set_num_threads(spec["threads"])
    return TransformerPredictor.from_checkpoint(spec.get("checkpoint"))


def make_method(cfg: dict, predictor: Predictor) -> Method:
    m, dt = cfg["method"], CrowdConfig().time_step
    if m["name"] == "orca":
        return OrcaRobot(max_speed=m["max_speed"])
    p = cfg["planner"]
    mpc = MpcConfig(velocity_limit=p["velocity_limit"], horizon=p["horizon"], dt=dt)
    planner = (ScpOsqpPlanner if p["name"] == "scp_osqp" else CvxpyPlanner)(mpc)
    # The method group's keys are the constructor's keyword arguments, name and es aside.
    options = {k: v for k, v in m.items() if k not in ("name", "es")}
    return MPC_METHODS[m["name"]](predictor, planner, m["es"], dt, **options)


def shard_cases(cfg: dict) -> list[int]:
    """The cases this job runs: k in 0..cases-1 with k % shard.count == shard.index."""
    return [k for k in range(cfg["cases"]) if k % cfg["shard"]["count"] == cfg["shard"]["index"]]


def method_settings(cfg: dict) -> dict:
    """The settings that identify a configuration, as columns of cases.parquet."""
    m = cfg["method"]
    return {
        "method": m["name"],
        "es": m.get("es", "-"),
        "ni": m.get("ni", -1) if m["name"] == "icp" else -1,
        "cs": m.get("cs", -1) if m["name"] in ("icp", "offcp") else -1,
        "alpha": float(cfg["alpha"]),
        "humans": cfg["humans"],
        "predictor": cfg["predictor"]["name"],
        "simulator": cfg["simulator"]["name"],
        "planner": cfg["planner"]["name"] if m["name"] != "orca" else "-",
        "human_goals": m.get("human_goals", "-"),
        "uncalibrated_update": str(m.get("uncalibrated_update", "-")),
    }
