"""From a composed Hydra config to a job's spec and components: the one module besides the entry
that touches Hydra.

- ``JobSchema`` types the primary config's own keys; Hydra checks them when it composes.
- ``check_node`` checks a group's node against its ``_target_``'s own signature (unknown or
  missing arguments, scalar types), for our classes and a user's alike, before anything is built.
- ``build_components`` instantiates every group with ``hydra.utils.instantiate``; every error
  becomes a ``ConfigError`` naming the key.

The component modules (torch, numba, pandas: ~2 s) are imported when first needed, not with this
module: the parent process of a sweep that runs its jobs elsewhere (the joblib launcher's pool)
composes configurations and never builds a component, and its pool starts that much sooner.
"""

from __future__ import annotations

import functools
import inspect
import logging
import re
import types
import typing
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra._internal.utils import _locate  # get_object without its error log line
from hydra.core.config_store import ConfigStore
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import MISSING, OmegaConf

from icp_pipeline import trust

if TYPE_CHECKING:
    from icp_pipeline.job import JobSpec
    from icp_pipeline.predict.base import Predictor
    from icp_pipeline.sim.config import CrowdConfig
    from icp_pipeline.sim.scenario import Scenario, ScenarioGenerator

_SOURCE_CONF = Path(__file__).resolve().parents[1] / "conf"
# A source checkout (or editable install) reads the top-level conf/; a wheel ships it inside.
CONFIG_PATH = (
    str(_SOURCE_CONF) if (_SOURCE_CONF / "config.yaml").is_file() else "pkg://icp_pipeline.conf"
)
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent / "predict" / "checkpoints" / "transformer.pt"
log = logging.getLogger(__name__)
GROUPS = ("scenario", "simulator", "predictor", "planner", "method")
HYDRA_KEYS = ("_target_", "_partial_", "_convert_", "_recursive_", "_args_")
# Arguments the pipeline supplies at build time, not the config.
RUNTIME_ARGUMENTS = {
    "method": ("predictor", "planner"),
    "record": ("directory", "case", "metadata"),
}


class ConfigError(ValueError):
    """A configuration value outside what is allowed: names the key, the value, the rule."""

    def __init__(self, key: str, value: object, allowed: str) -> None:
        shown = "" if value is _NO_VALUE else f" = {value!r}"
        super().__init__(f"config key '{key}'{shown}: {allowed}")
        self.key = key


_NO_VALUE = object()


# --------------------------------------------------------------------------- compose-time types


@dataclass
class PhysicsSchema:
    time_step: float = MISSING
    robot_radius: float = MISSING
    human_radius: float = MISSING
    goal_tolerance: float = MISSING
    t_obs: int = MISSING
    t_pred: int = MISSING


@dataclass
class ShardSchema:
    index: int = 0
    count: int = 1


@dataclass
class LimitsSchema:  # bounds that protect the machine (icp_pipeline/limits.py, README "Limits")
    max_steps: int = 10_000
    max_memory: float = 0.25
    max_calibration_episodes: int = 256


@dataclass
class JobSchema:
    """Types of the primary config's keys (values live in conf/config.yaml)."""

    humans: int = MISSING
    ni: int = MISSING
    cs: int = MISSING
    es: str = MISSING
    alpha: float = MISSING
    cases: int = MISSING
    seed: int = MISSING
    physics: PhysicsSchema = field(default_factory=PhysicsSchema)
    name: str = MISSING
    overwrite: bool = False
    progress: bool = True
    allow_mixed_versions: bool = False
    allow_mixed_numerics: bool = False
    shard: ShardSchema = field(default_factory=ShardSchema)
    limits: LimitsSchema = field(default_factory=LimitsSchema)
    scenario: Any = MISSING
    simulator: Any = MISSING
    predictor: Any = MISSING
    planner: Any = MISSING
    method: Any = MISSING
    record: Any = field(default_factory=dict)


ConfigStore.instance().store(name="job_schema", node=JobSchema)


def job_folder(method: str, predictor: str, simulator: str, scenario: str, *, _root_) -> str:
    """The job folder's name (readable settings + identity hash) from the composed config."""
    from icp_pipeline.job import JobSpec

    task = OmegaConf.masked_copy(_root_, [k for k in _root_ if k != "hydra"])
    plain = OmegaConf.to_container(task, resolve=True)
    choices = dict(method=method, predictor=predictor, simulator=simulator, scenario=scenario)
    return JobSpec.from_config(plain, choices).folder_name


OmegaConf.register_new_resolver("job_folder", job_folder, replace=True)
OmegaConf.register_new_resolver("shipped_checkpoint", lambda: str(SHIPPED_CHECKPOINT), replace=True)


def compose_spec(overrides: list[str], config_dirs: list[Path] = ()) -> JobSpec:
    """The JobSpec of ``python -m icp_pipeline OVERRIDES`` composed in-process (no job folder);
    ``config_dirs`` are a user's config folders (like ``hydra.searchpath``)."""
    from hydra import compose, initialize_config_dir, initialize_config_module

    extra = [f"hydra.searchpath=[{','.join(f'file://{Path(d).resolve()}' for d in config_dirs)}]"]
    init = (
        initialize_config_module("icp_pipeline.conf", version_base="1.3")
        if CONFIG_PATH.startswith("pkg://")
        else initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3")
    )
    with init:
        cfg = compose("config", overrides=[*extra, *overrides], return_hydra_config=True)
    return spec_from_config(cfg, OmegaConf.to_container(cfg.hydra.runtime.choices))


def build_node(spec: JobSpec, group: str):
    """Check and build one group of ``spec`` on its own (e.g. the predictor)."""
    check_node(spec.config[group], group, RUNTIME_ARGUMENTS.get(group, ()))
    return _instantiate(spec.config[group], group)


# --------------------------------------------------------------------------- top-level values


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _positive_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and v > 0


@functools.cache
def top_level_rules() -> tuple[tuple[str, typing.Callable, str], ...]:
    """(key, test, what is allowed) of every value of the primary config's own keys."""
    from icp_pipeline.methods.base import EXECUTION_SCHEMES
    from icp_pipeline.predict.base import T_OBS, T_PRED

    return (
        ("humans", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1"),
        ("cases", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1"),
        ("ni", lambda v: _is_int(v) and v >= 0, "must be an integer >= 0"),
        ("cs", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1"),
        ("alpha", lambda v: isinstance(v, int | float) and 0 < v < 1, "must lie in (0, 1)"),
        ("es", lambda v: v in EXECUTION_SCHEMES, f"must be one of {EXECUTION_SCHEMES}"),
        ("seed", lambda v: _is_int(v) and v >= 0, "must be an integer >= 0"),
        (
            "name",
            lambda v: bool(re.fullmatch(r"[\w.=-]+", v)) and v.strip(".") != "",
            "must be a plain folder name under runs/ (letters, digits, _ . = -; not . or ..)",
        ),
        ("physics.time_step", _positive_number, "must be > 0"),
        ("physics.robot_radius", _positive_number, "must be > 0"),
        ("physics.human_radius", _positive_number, "must be > 0"),
        ("physics.goal_tolerance", _positive_number, "must be > 0"),
        ("physics.t_obs", lambda v: v == T_OBS, f"the predictor interface has T_obs = {T_OBS}"),
        ("physics.t_pred", lambda v: v == T_PRED, f"the predictor interface has T_pred = {T_PRED}"),
        ("shard.count", lambda v: _is_int(v) and v >= 1, "must be an integer >= 1"),
    )


def check_top_level(cfg: dict) -> None:
    """The primary config's own values (types were checked at compose time)."""
    for key, ok, allowed in top_level_rules():
        node = cfg
        for part in key.split("."):
            node = node[part]
        if not ok(node):
            raise ConfigError(key, node, allowed)
    index, count = cfg["shard"]["index"], cfg["shard"]["count"]
    if not (_is_int(index) and 0 <= index < count):
        raise ConfigError("shard.index", index, f"must be an integer in [0, shard.count = {count})")
    if cfg["shard"]["count"] > cfg["cases"]:
        raise ConfigError(
            "shard.count", count, f"must be <= cases ({cfg['cases']}): a shard would run no case"
        )


# --------------------------------------------------------------------------- nodes vs signatures


def _target(node: dict, path: str) -> typing.Callable:
    """The callable ``node`` names, looked up through the trust policy (``trust.locate``: under
    the audit's, a target outside it is refused before anything is imported)."""
    if not isinstance(node, dict):
        raise ConfigError(path, node, "must be a component node with a _target_ (dotted path)")
    name = node.get("_target_")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{path}._target_", name, "a component needs a _target_ (dotted path)")
    try:
        return trust.locate(name, f"{path}._target_", finder=_locate)
    except trust.UntrustedTarget as err:
        raise ConfigError(err.key, err.value, err.why) from None
    except Exception as err:  # hydra raises ImportError or a generic error text
        reason = " ".join(str(err).split())  # Hydra's text spans lines
        raise ConfigError(f"{path}._target_", name, f"cannot be imported ({reason})") from None


def _parameters(target) -> tuple[dict[str, inspect.Parameter], dict[str, object], bool]:
    """(parameters by name, resolved annotations, takes **kwargs) of a callable or class."""
    function = target.__init__ if inspect.isclass(target) else target
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):
        return {}, {}, True
    try:
        hints = typing.get_type_hints(target if is_dataclass(target) else function)
    except Exception as err:  # unresolvable annotations: the names are checked, not the types
        log.warning("no type checks for %s: its annotations do not resolve (%s)", target, err)
        hints = {}
    params = {
        n: p
        for n, p in signature.parameters.items()
        if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    }
    variadic = any(p.kind == p.VAR_KEYWORD for p in signature.parameters.values())
    return params, hints, variadic


def _type_ok(value, hint) -> bool:
    """Whether a scalar or list value from YAML fits ``hint`` (unknown hints pass)."""
    origin = typing.get_origin(hint)
    if hint is Any or hint is inspect.Parameter.empty:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return _is_int(value)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin in (tuple, list) or hint in (tuple, list):
        return isinstance(value, list | tuple)
    if isinstance(value, dict):
        return True  # a nested node: checked on its own
    if inspect.isclass(hint):  # a class filled from YAML only through a nested _target_ node
        try:
            return isinstance(value, hint)
        except TypeError:  # a protocol that cannot be checked at run time
            return True
    return True


def _describe(hint) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def check_node(node: dict, path: str, runtime: tuple[str, ...] = ()) -> None:
    """Check ``node`` and its nested ``_target_`` nodes against their targets' signatures:
    every key an argument, every required argument given (or in ``runtime``), scalar types."""
    target = _target(node, path)
    params, hints, variadic = _parameters(target)
    for key, value in node.items():
        if key in HYDRA_KEYS:
            continue
        if key not in params and not variadic:
            allowed = ", ".join(n for n in params if n not in runtime) or "no arguments"
            raise ConfigError(f"{path}.{key}", value, f"not an argument of {node['_target_']} "
                              f"(it takes: {allowed})")  # fmt: skip
        if isinstance(value, dict) and "_target_" in value:
            check_node(value, f"{path}.{key}")
        elif key in params and key in hints and not _type_ok(value, hints[key]):
            raise ConfigError(f"{path}.{key}", value, f"must be of type {_describe(hints[key])}")
    for name, param in params.items():
        if name == "self" or name in runtime or name in node:
            continue
        if param.default is inspect.Parameter.empty:
            raise ConfigError(f"{path}.{name}", _NO_VALUE, f"required by {node['_target_']}")


def _located(path: str, node: dict, error: BaseException) -> ConfigError:
    """A ConfigError at ``path``, or at ``path.key`` when the message of ``error`` starts with
    ``key:`` for a key of the node (our components name the argument first)."""
    message = str(error)
    first = re.match(r"(\w+): ", message)
    if first and isinstance(node, dict) and first.group(1) in node:
        return ConfigError(f"{path}.{first.group(1)}", _NO_VALUE, message[first.end() :])
    return ConfigError(path, _NO_VALUE, f"{type(error).__name__}: {message}")


def _node_at(node: dict, root: str, key: str) -> dict:
    """The sub-node of ``node`` (placed at ``root``) at the dotted ``key``."""
    for part in key.split(".")[len(root.split(".")) :]:
        node = node.get(part, {}) if isinstance(node, dict) else {}
    return node


def _instantiate(node: dict, path: str, **kwargs):
    if trust.active() is not None:  # every target Hydra would import, through the policy
        try:
            trust.check_config(node, trust.active(), path)
            for key, name in trust.targets(node, path):
                trust.locate(name, key, finder=_locate)
        except trust.UntrustedTarget as err:
            raise ConfigError(err.key, err.value, err.why) from None
        except Exception as err:
            raise ConfigError(path, _NO_VALUE, f"cannot be imported ({err})") from None
    try:
        return instantiate(OmegaConf.create({path: node})[path], _convert_="all", **kwargs)
    except InstantiationException as err:
        where = re.search(r"full_key: (\S+)", str(err))
        key = where.group(1) if where else path
        cause = err.__cause__ if err.__cause__ is not None else err
        raise _located(key, _node_at(node, path, key), cause) from None
    except (ValueError, TypeError) as err:
        raise _located(path, node, err) from None


def _call(factory, path: str, node: dict, **runtime):
    """Call a partial with the runtime arguments its target accepts."""
    params, _, variadic = _parameters(factory.func)
    given = {k: v for k, v in runtime.items() if variadic or k in params}
    try:
        return factory(**given)
    except (ValueError, TypeError) as err:
        raise _located(path, node, err) from None


# --------------------------------------------------------------------------- building


@dataclass(frozen=True)
class Components:
    """The built parts of a job. recorders: name -> factory(directory, case, metadata);
    scenarios: every case's scenario of the shard, drawn before any case runs."""

    scenario: ScenarioGenerator
    scenarios: dict[int, Scenario]
    crowd: CrowdConfig
    predictor: Predictor | None
    method: object
    recorders: dict[str, typing.Callable]
    t_pred: int


def check_spec(spec: JobSpec) -> None:
    """Every check that needs no building: top-level values, then every node's signature."""
    cfg = spec.config
    check_top_level(cfg)
    for group in GROUPS:
        check_node(cfg[group], group, RUNTIME_ARGUMENTS.get(group, ()))
    for name, node in (cfg.get("record") or {}).items():
        check_node(node, f"record.{name}", RUNTIME_ARGUMENTS["record"])
    from icp_pipeline.limits import check_limits

    check_limits(cfg)  # steps, memory and calibration sizes (README "Limits")


def build_components(spec: JobSpec) -> Components:
    """Check, then build every component of ``spec``; ConfigError naming the key on any fault.
    Draws every case's scenario too (a crowd too dense to place is refused here)."""
    from icp_pipeline.job import draw_scenarios
    from icp_pipeline.sim.config import CrowdConfig
    from icp_pipeline.sim.scenario import ScenarioGenerator

    check_spec(spec)
    cfg = spec.config
    scenario = _instantiate(cfg["scenario"], "scenario")
    if not isinstance(scenario, ScenarioGenerator):
        raise ConfigError("scenario._target_", cfg["scenario"]["_target_"],
                          "must build an object with humans and sample(rng)")  # fmt: skip
    crowd = _instantiate(cfg["simulator"], "simulator")
    if not isinstance(crowd, CrowdConfig):
        raise ConfigError("simulator._target_", cfg["simulator"]["_target_"],
                          "must build a CrowdConfig")  # fmt: skip
    method_target = cfg["method"]["_target_"]
    predictor = planner = None
    if spec.uses["predictor"]:
        predictor = _instantiate(cfg["predictor"], "predictor")
        if not callable(getattr(predictor, "predict", None)):
            raise ConfigError("predictor._target_", cfg["predictor"]["_target_"],
                              "must build an object with predict(history, valid)")  # fmt: skip
    if spec.uses["planner"]:
        planner = _instantiate(cfg["planner"], "planner")
    factory = _instantiate(cfg["method"], "method", _partial_=True)
    method = _call(factory, "method", cfg["method"], predictor=predictor, planner=planner)
    for attribute in ("reset", "act"):
        if not callable(getattr(method, attribute, None)):
            allowed = "must build an object with reset(context) and act(observation)"
            raise ConfigError("method._target_", method_target, allowed)
    recorders = {
        name: _instantiate(node, f"record.{name}", _partial_=True)
        for name, node in (cfg.get("record") or {}).items()
    }
    try:
        scenarios = draw_scenarios(spec, scenario)
    except (RuntimeError, ValueError) as err:
        raise ConfigError("scenario", _NO_VALUE, str(err)) from None
    return Components(
        scenario, scenarios, crowd, predictor, method, recorders, cfg["physics"]["t_pred"]
    )


def spec_from_config(cfg, choices: dict[str, str]) -> JobSpec:
    """The JobSpec of a composed config (DictConfig or plain dict) and its group choices."""
    from icp_pipeline.job import JobSpec

    if OmegaConf.is_config(cfg):
        task = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
        plain = OmegaConf.to_container(task, resolve=True)
    else:
        plain = {k: v for k, v in cfg.items() if k != "hydra"}
    return JobSpec.from_config(plain, {g: choices.get(g) for g in GROUPS})


__all__ = [
    "CONFIG_PATH",
    "Components",
    "ConfigError",
    "JobSchema",
    "build_components",
    "build_node",
    "compose_spec",
    "check_node",
    "check_spec",
    "spec_from_config",
]
