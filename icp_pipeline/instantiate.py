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

import dataclasses
import difflib
import functools
import inspect
import logging
import re
import types
import typing
from collections.abc import Iterator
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
    fallback: str = MISSING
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
    record = cfg.get("record") or {}
    if not isinstance(record, dict):
        raise ConfigError("record", record, "must be a mapping of recorder name to node")
    for name, node in record.items():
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


# --------------------------------------------------------------------------- consumed keys

COMPONENT_NODES = (*GROUPS, "record")
SHORTHANDS = ("humans", "ni", "cs", "es", "alpha", "cases", "seed")
# The name components give a key of the primary config (``dt: ${physics.time_step}``): the
# key suggested for one that nothing reads, before difflib's closest.
ALIASES = {"dt": "time_step", "timestep": "time_step", "step": "time_step"}
_REFERENCE = re.compile(r"\$\{\s*([A-Za-z_][\w-]*(?:\.[\w-]+)*)\s*\}")  # ${a.b}, not ${f:x}


@dataclass(frozen=True)
class KeySet:
    """Keys that something reads: ``keys`` (dotted key -> what reads it) and ``nodes`` (dotted
    key -> what reads every key below it)."""

    keys: dict[str, str] = field(default_factory=dict)
    nodes: dict[str, str] = field(default_factory=dict)

    def __contains__(self, name: str) -> bool:
        return self.reads(name)

    def reads(self, name: str) -> bool:
        return name in self.keys or any(
            name == node or name.startswith(node + ".") for node in self.nodes
        )

    def holds_below(self, name: str) -> bool:
        """Whether some key read lies below ``name`` (its children are then looked at)."""
        return any(k.startswith(name + ".") for k in (*self.keys, *self.nodes))

    def __or__(self, other: KeySet) -> KeySet:
        return KeySet({**self.keys, **other.keys}, {**self.nodes, **other.nodes})


@dataclass(frozen=True)
class KeyRegistry:
    """Every key of a composed configuration that something reads: the one list that the check
    of a configuration (``unknown_keys``, before any work) and the tests enumerate.

    ``task``: the primary config's own keys (shorthands, physics, the job's settings; from
    ``JobSchema``) and its component nodes (checked against their targets' signatures by
    ``check_node``); ``hydra``: Hydra's own (``HydraConf``; its open mappings — logging,
    callbacks, environment, sweep parameters — read whatever they hold); ``launchers`` and
    ``sweepers``: per plugin ``_target_``, its keys under ``hydra.launcher`` / ``hydra.sweeper``
    (only the selected one's are read); ``switches``: the config groups selected on the command
    line (``method=icp``). A key that an interpolation of the configuration references is read
    too (``${physics.time_step}``)."""

    task: KeySet
    hydra: KeySet
    launchers: dict[str, KeySet]
    sweepers: dict[str, KeySet]
    switches: dict[str, str]

    @property
    def keys(self) -> dict[str, str]:
        """Every key and node read whatever the plugins (dotted key -> what reads it)."""
        every = self.task | self.hydra
        return {**every.keys, **every.nodes}

    def reading(self, config: dict) -> KeySet:
        """What reads the keys of ``config`` (a plain composed configuration): the task's and
        Hydra's keys, the selected launcher's and sweeper's, every interpolated reference."""
        found = self.task | self.hydra
        hydra = config.get("hydra") if isinstance(config.get("hydra"), dict) else {}
        for group, plugins in (("launcher", self.launchers), ("sweeper", self.sweepers)):
            node = hydra.get(group)
            target = node.get("_target_") if isinstance(node, dict) else None
            found = found | plugins.get(
                target, KeySet(nodes={f"hydra.{group}": f"the {group} plugin {target}"})
            )
        references = {r: "an interpolation" for r in _references(config)}
        return found | KeySet(nodes=references)


def _schema_keys(schema, prefix: str, reader, found: KeySet, skip=()) -> None:
    """Add the fields of the dataclass ``schema`` under ``prefix`` to ``found``: a nested
    dataclass field key by key, a mapping field as a node; ``reader(name)`` says who reads."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        if f.name in skip:
            continue
        name = f"{prefix}.{f.name}" if prefix else f.name
        hint = hints.get(f.name, Any)
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(inner) == 1:
            hint = inner[0]  # Optional[X]
        if is_dataclass(hint):
            _schema_keys(hint, name, reader, found)
        elif hint is dict or typing.get_origin(hint) is dict:
            found.nodes[name] = f"{reader(name)} (any key below)"
        else:
            found.keys[name] = reader(name)


def _task_reader(name: str) -> str:
    top = name.split(".")[0]
    if top in SHORTHANDS:
        return "shorthand, interpolated into the groups (conf/config.yaml)"
    if top == "physics":
        return "physical constant, interpolated into its consumers (conf/config.yaml)"
    return f"job setting (JobSchema.{name})"


def _plugins(group: str) -> dict[str, KeySet]:
    """Per installed Hydra plugin of ``group`` (launcher, sweeper): its ``_target_`` -> keys."""
    from hydra.core.plugins import Plugins

    Plugins.instance()  # imports the installed plugins, which store their configs
    found = {}
    for entry in ConfigStore.instance().repo.get("hydra", {}).get(group, {}).values():
        node = getattr(entry, "node", None)
        if not OmegaConf.is_dict(node) or "_target_" not in node:
            continue
        target, schema, keys = node["_target_"], OmegaConf.get_type(node), KeySet()
        if is_dataclass(schema):
            _schema_keys(schema, f"hydra.{group}", lambda _, t=target: t, keys)
        else:
            keys.keys.update({f"hydra.{group}.{k}": target for k in node})
        found[target] = keys
    return found


@functools.cache
def key_registry() -> KeyRegistry:
    """The registry of every key something reads (``KeyRegistry``), built once per process."""
    from hydra.conf import HydraConf

    from icp_pipeline.trust import package_conf

    task = KeySet()
    _schema_keys(JobSchema, "", _task_reader, task, skip=COMPONENT_NODES)
    for group in GROUPS:
        task.nodes[group] = f"the {group} component: each key an argument of its _target_"
    task.nodes["record"] = "the recorders: each a node of a recorder _target_"
    hydra = KeySet()
    _schema_keys(HydraConf, "hydra", lambda _: "Hydra", hydra, skip=("launcher", "sweeper"))
    for entry in HydraConf().defaults:  # Hydra's own config groups (hydra/env: an empty node)
        for group in entry if isinstance(entry, dict) else ():
            if f"hydra.{group}" not in hydra.keys and group not in ("launcher", "sweeper"):
                hydra.nodes.setdefault(f"hydra.{group}", f"Hydra's config group hydra/{group}")
    conf = package_conf()
    switches = {
        p.name: f"selects conf/{p.name}/<option>.yaml"
        for p in sorted(conf.iterdir())
        if p.is_dir() and not p.name.startswith(("_", "."))
    }
    return KeyRegistry(task, hydra, _plugins("launcher"), _plugins("sweeper"), switches)


def _plain(cfg) -> dict:
    if OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=False, throw_on_missing=False)
    return dict(cfg)


def _references(node) -> Iterator[str]:
    """The keys that interpolations in a plain configuration tree reference."""
    if isinstance(node, dict):
        for value in node.values():
            yield from _references(value)
    elif isinstance(node, list):
        for value in node:
            yield from _references(value)
    elif isinstance(node, str) and "${" in node:
        yield from _REFERENCE.findall(node)


def _unread(node: dict, prefix: str, reading: KeySet) -> Iterator[tuple[str, object]]:
    for key, value in node.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if reading.reads(name):
            continue
        if isinstance(value, dict) and reading.holds_below(name):
            yield from _unread(value, name, reading)
        else:
            yield name, value


def unknown_keys(cfg, hydra=None) -> list[str]:
    """The dotted keys of ``cfg`` (a composed configuration, DictConfig or plain; its Hydra
    node inside it or given as ``hydra``) that nothing reads (``key_registry``), in order."""
    return [name for name, _ in _unread_items(cfg, hydra)[0]]


def _unread_items(cfg, hydra=None) -> tuple[list[tuple[str, object]], KeySet, dict]:
    plain = _plain(cfg)
    if hydra is not None:
        plain["hydra"] = _plain(hydra)
    reading = key_registry().reading(plain)
    return list(_unread(plain, "", reading)), reading, plain


def unread_reason(name: str, reading: KeySet | None = None) -> str:
    """Why ``name`` is refused: nothing reads it, the closest key something reads (a name the
    components use for it first, else difflib's), the keys its parent holds."""
    registry = key_registry()
    reading = reading if reading is not None else registry.task | registry.hydra
    known = sorted({*reading.keys, *reading.nodes, *registry.switches})
    parent, _, last = name.rpartition(".")
    closest = None
    alias = ALIASES.get(last)
    if alias is not None and (f"{parent}.{alias}" if parent else alias) in known:
        closest = f"{parent}.{alias}" if parent else alias
    if closest is None:
        match = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        closest = match[0] if match else None
    text = "no component, shorthand or setting reads this key"
    others = [t for t, keys in registry.launchers.items() if name in keys.keys]
    if others:
        text += f" (a setting of the launcher {others[0]}, not of the one selected)"
    elif closest is not None:
        text += f" (closest known key: '{closest}')"
    siblings = [k.rpartition(".")[2] for k in reading.keys if k.rpartition(".")[0] == parent]
    siblings = siblings if parent else []
    if siblings:
        text += f"; {parent} holds: {', '.join(siblings)}"
    return text


def check_keys(cfg, hydra=None) -> None:
    """Refuse (ConfigError naming the key, its value and the closest known key) the first key
    of ``cfg`` that nothing reads (``unknown_keys``); before any work."""
    found, reading, _ = _unread_items(cfg, hydra)
    if found:
        name, value = found[0]
        raise ConfigError(name, value, unread_reason(name, reading))


__all__ = [
    "CONFIG_PATH",
    "Components",
    "ConfigError",
    "JobSchema",
    "KeyRegistry",
    "check_keys",
    "build_components",
    "build_node",
    "compose_spec",
    "check_node",
    "check_spec",
    "key_registry",
    "spec_from_config",
    "unknown_keys",
    "unread_reason",
]
