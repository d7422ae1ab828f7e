"""Which ``_target_`` a configuration written by someone else may name: the trust model for
received job folders (README, "Auditing a folder you received").

A run builds whatever the user's own configuration names. The audit builds a configuration
that came with a job folder, so it enforces a ``TargetPolicy`` (``enforcing``): the whole
configuration is checked before anything is built (``check_config``: every ``_target_`` by
name, no interpolation), and each lookup — ``job.takes`` and instantiate's ``_target`` both go
through ``locate`` — checks the name before anything is imported and the object after.

Trusted are the component targets this package's own conf/ names — exact dotted paths, not
every callable under ``icp_pipeline.`` (``icp_pipeline.jobdir.write_json`` writes a file where
it is told) — plus those the user names: exact dotted paths, module prefixes ending in ``.``
(the object must then be defined under that prefix, not merely imported there), and every
target in the yamls of a config folder they give.

No Hydra here: a lookup takes the finder to use (pydoc's or Hydra's).
"""

from __future__ import annotations

import contextlib
import pydoc
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml

__all__ = [
    "TargetPolicy",
    "UntrustedTarget",
    "active",
    "check_config",
    "enforcing",
    "locate",
    "package_conf",
    "package_policy",
    "parse_trust",
    "targets",
    "yaml_targets",
]

DOTTED = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")
MAX_NODES = 100_000  # a job's config.yaml has ~300; more is a (YAML alias) bomb, not a job


class UntrustedTarget(ValueError):
    """A configuration that names a target outside the policy, or cannot be checked; the
    message names the key, the value and what is allowed."""

    def __init__(self, key: str, value: object, why: str) -> None:
        super().__init__(f"config key '{key}' = {value!r}: {why}")
        self.key, self.value, self.why = key, value, why


def package_conf() -> Path:
    """This package's config folder: the checkout's conf/, or the one a wheel ships inside."""
    here = Path(__file__).resolve().parent
    source = here.parent / "conf"
    return source if (source / "config.yaml").is_file() else here / "conf"


def _yaml_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.yaml") if p.is_file())


def yaml_targets(folder: Path, *, skip_hydra: bool = False) -> frozenset[str]:
    """Every ``_target_`` string in the yamls under ``folder`` (``skip_hydra``: not those of
    Hydra's own nodes, a root ``hydra`` key or a file packaged under ``hydra``); ValueError
    naming a file that is not readable YAML."""
    found = set()
    for path in _yaml_files(Path(folder)):
        try:
            text = path.read_text()
            data = yaml.safe_load(text)
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            raise ValueError(f"{path}: not readable YAML ({err})") from None
        if skip_hydra:
            if re.search(r"^#\s*@package\s+hydra\b", text, re.MULTILINE):
                continue
            if isinstance(data, dict):
                data = {k: v for k, v in data.items() if k != "hydra"}
        found.update(v for _, v in targets(data) if isinstance(v, str))
    return frozenset(found)


def targets(node, path: str = "") -> Iterator[tuple[str, object]]:
    """(key, value) of every ``_target_`` in a plain config tree."""
    if isinstance(node, dict):
        for key, value in node.items():
            where = f"{path}.{key}" if path else str(key)
            if key == "_target_":
                yield where, value
            else:
                yield from targets(value, where)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from targets(value, f"{path}[{i}]")


@dataclass(frozen=True)
class TargetPolicy:
    """Trusted targets: ``exact`` dotted paths and module ``prefixes`` (each ending in '.');
    ``user``: what the user added (named in a refusal)."""

    exact: frozenset[str]
    prefixes: tuple[str, ...] = ()
    user: tuple[str, ...] = ()

    def allows(self, name: str) -> bool:
        return name in self.exact or any(name.startswith(p) for p in self.prefixes)

    def refusal(self, name: str) -> str:
        trusted = f"; trusted besides: {', '.join(self.user)}" if self.user else ""
        module = name.rsplit(".", 1)[0] + "." if "." in name else name
        return (
            f"not a trusted target (a received configuration builds only this package's "
            f"components{trusted}): trust it with --trust-target {name}, or its module with "
            f"--trust-target {module}"
        )

    def check(self, name: object, key: str) -> None:
        """Refuse ``name`` at ``key`` (UntrustedTarget) unless trusted; imports nothing."""
        if not isinstance(name, str) or not DOTTED.fullmatch(name):
            raise UntrustedTarget(key, name, "not a dotted path of a trusted target")
        if not self.allows(name):
            raise UntrustedTarget(key, name, self.refusal(name))

    def check_object(self, name: str, found: object, key: str) -> None:
        """A target trusted only by a module prefix must be defined under that prefix (a
        prefix trusts a module's own classes, not what it imported from elsewhere)."""
        if name in self.exact or found is None:
            return
        module = getattr(found, "__module__", None)
        if not isinstance(module, str):
            module = getattr(getattr(found, "__func__", None), "__module__", None) or ""
        matching = [p for p in self.prefixes if name.startswith(p)]
        if not matching:
            raise UntrustedTarget(key, name, self.refusal(name))
        if any((module + ".").startswith(prefix) for prefix in matching):
            return
        raise UntrustedTarget(
            key, name, f"defined in {module or 'an unknown module'}, outside the trusted "
            f"module prefix {', '.join(matching)}"
        )  # fmt: skip


def parse_trust(text: str) -> str:
    """A ``--trust-target`` value: a dotted path, or a module prefix ending in '.';
    ValueError naming the rule."""
    if not DOTTED.fullmatch(text.removesuffix(".")):
        raise ValueError(
            f"{text!r}: must be a dotted path (my_pkg.MyPredictor) or a module prefix ending "
            "in '.' (my_pkg.)"
        )
    return text


def package_policy(trust: Iterable[str] = (), searchpaths: Iterable[Path] = ()) -> TargetPolicy:
    """This package's component targets (its conf/), plus ``trust`` (dotted paths, or module
    prefixes ending in '.') and every target named in the yamls under ``searchpaths``."""
    exact = set(yaml_targets(package_conf(), skip_hydra=True))
    prefixes, user = [], []
    for item in trust:
        if item.endswith("."):
            prefixes.append(item)
        else:
            exact.add(item)
        user.append(item)
    for folder in searchpaths:
        exact.update(yaml_targets(Path(folder)))
        user.append(f"the targets in {folder}")
    return TargetPolicy(frozenset(exact), tuple(prefixes), tuple(user))


_ACTIVE: TargetPolicy | None = None


def active() -> TargetPolicy | None:
    """The policy in force (None: a run of the user's own configuration, nothing enforced)."""
    return _ACTIVE


@contextlib.contextmanager
def enforcing(policy: TargetPolicy) -> Iterator[TargetPolicy]:
    """Enforce ``policy`` on every lookup inside the block."""
    global _ACTIVE
    before, _ACTIVE = _ACTIVE, policy
    try:
        yield policy
    finally:
        _ACTIVE = before


def locate(name: str, key: str = "_target_", finder: Callable[[str], object] = pydoc.locate):
    """The object the dotted path ``name`` (at config key ``key``) names, found by ``finder``
    (it imports what it needs). Under an active policy the name is checked before ``finder``
    imports anything, and the object after (UntrustedTarget)."""
    policy = _ACTIVE
    if policy is not None:
        policy.check(name, key)
    found = finder(name)
    if policy is not None:
        policy.check_object(name, found, key)
    return found


def check_config(config, policy: TargetPolicy, path: str = "") -> None:
    """Check a plain configuration tree before anything of it is built: every ``_target_``
    trusted by name (nothing is imported), no interpolation (a stored configuration is
    resolved; Hydra would evaluate one when building) and a tree of a job's size.
    UntrustedTarget names the first offending key."""
    count = 0
    stack = [(path, config)]
    while stack:
        where, node = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise UntrustedTarget(path or "config", "...", f"more than {MAX_NODES} nodes: not a "
                                  "job configuration")  # fmt: skip
        if isinstance(node, dict):
            inner = [(f"{where}.{key}" if where else str(key), key, v) for key, v in node.items()]
            for name, key, value in inner:
                if key == "_target_" and not (isinstance(value, str) and "${" in value):
                    policy.check(value, name)  # (an interpolation is refused as such below)
            stack.extend((name, value) for name, _, value in reversed(inner))
        elif isinstance(node, list):
            stack.extend((f"{where}[{i}]", v) for i, v in reversed(list(enumerate(node))))
        elif isinstance(node, str) and "${" in node:
            raise UntrustedTarget(
                where, node, "an interpolation; a job folder stores its configuration "
                "resolved, and building would evaluate it"
            )  # fmt: skip
