"""The shipped configurations as the pipeline composes them, their leaves, and one-leaf edits.

A configuration is the default one or the default with one group option swapped
(``method=offcp``, ``predictor=cv``, ...): every option of every component group, so a new
yaml in conf/ is enumerated without touching the tests. Edits go into the composed config
before it is resolved, so a shorthand (``alpha``) or a physical constant reaches every node
it is interpolated into, as on the command line.
"""

from __future__ import annotations

import copy
import functools
import re

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from icp_pipeline.instantiate import CONFIG_PATH, GROUPS, spec_from_config
from icp_pipeline.job import JobSpec

from ..conftest import REPO_ROOT

_REFERENCE = re.compile(r"\$\{\s*([A-Za-z_][\w.-]*)\s*\}")  # ${a.b}, not ${f:x}


def options(group: str) -> list[str]:
    """The option names of a config group (conf/GROUP/*.yaml)."""
    return sorted(p.stem for p in (REPO_ROOT / "conf" / group).glob("*.yaml"))


@functools.cache
def configurations() -> list[tuple[str, ...]]:
    """Overrides of every configuration enumerated: the default, then one group option
    swapped for each other option of each component group."""
    default = composed(())
    swapped = [
        (f"{group}={option}",)
        for group in GROUPS
        for option in options(group)
        if option != default.hydra.runtime.choices[group]
    ]
    return [(), *swapped]


@functools.cache
def composed(overrides: tuple[str, ...]):
    """The composed DictConfig (Hydra node included) of ``python -m icp_pipeline OVERRIDES``."""
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=True)


def label(overrides: tuple[str, ...]) -> str:
    return " ".join(overrides) or "default"


def task(cfg) -> dict:
    """The task part of a composed config (what the job folder's config.yaml holds), resolved."""
    return spec_from_config(cfg, {}).config


def leaves(cfg) -> dict[str, object]:
    """Every leaf of the task config, dotted path -> resolved value (a list is one leaf)."""
    found = {}

    def walk(node, prefix):
        for key, value in node.items():
            name = f"{prefix}.{key}" if prefix else key
            if isinstance(value, dict) and value:
                walk(value, name)
            else:
                found[name] = value

    walk({k: v for k, v in task(cfg).items() if k != "choices"}, "")
    return found


@functools.cache
def _raw(cfg) -> dict:
    """The task part of ``cfg`` unresolved, as plain containers (interpolations as text)."""
    return OmegaConf.to_container(
        OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]), resolve=False
    )


def spec(cfg, changes: dict[str, object] | None = None) -> JobSpec:
    """The JobSpec the pipeline builds from ``cfg`` with each dotted leaf of ``changes`` set
    before resolution (interpolations of an edited key follow it, as on the command line)."""
    raw = copy.deepcopy(_raw(cfg))
    for key, value in (changes or {}).items():
        *parents, last = key.split(".")
        node = functools.reduce(dict.__getitem__, parents, raw)
        assert last in node, f"{key}: not a key of the configuration"
        node[last] = value
    plain = OmegaConf.to_container(OmegaConf.create(raw), resolve=True)
    return spec_from_config(plain, OmegaConf.to_container(cfg.hydra.runtime.choices))


# Alternatives of the string settings (the allowed values their yaml comments name).
CHOICES = {
    "name": ("default", "other"),
    "es": ("pse", "sse"),
    "velocity_limit": ("box", "norm"),
    "windows": ("matched", "simulated", "anchored", "both"),
    "undersized": ("max", "inf"),
    "human_goals": ("true", "inferred"),
    "aggregation": ("mean", "max"),
    "saturation": ("max", "bound", "inf"),
    "correction": ("offset", "level", "scale"),
    "fallback": ("cache", "evade"),
    "relax": ("correction", "margins", "none"),
}
# Settings whose null means "all" or "whole": a value that restricts them.
NULL_ALTERNATIVES = {"max_neighbors": 2, "horizon": 10, "gamma_start": 0.2, "delta_min": 0.01}


def other_value(path: str, value: object) -> object:
    """A different value of the same type for the leaf at ``path`` (valid where the leaf's
    rule allows one). KeyError for a leaf of a kind nobody has given an alternative to."""
    name = path.rpartition(".")[2]
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 2 if name == "polygon_sides" else value + 1  # polygon_sides: even
    if isinstance(value, float):
        return value * 1.25 if value else 0.1
    if value is None:
        return NULL_ALTERNATIVES[name]
    if isinstance(value, list):
        return [other_value(path, value[0]), *value[1:]]
    if name in CHOICES:
        return next(v for v in CHOICES[name] if v != value)
    if name == "_target_" or name == "scenario":  # a target name: another component
        return value + "Variant"
    if name == "checkpoint":  # a file: counted by content (test_identity checks both ways)
        raise KeyError(f"{path}: a file; see the checkpoint tests")
    raise KeyError(f"{path} = {value!r}: no alternative value known (add one to CHOICES)")


def interpolated(cfg) -> set[str]:
    """The keys that the config's interpolations reference (``${alpha}`` -> alpha): the
    shorthands and constants that act through the nodes they are interpolated into."""
    raw, found = _raw(cfg), set()

    def walk(node):
        if isinstance(node, dict):
            node = list(node.values())
        if isinstance(node, list):
            for value in node:
                walk(value)
        elif isinstance(node, str):
            found.update(_REFERENCE.findall(node))

    walk(raw)
    return found
