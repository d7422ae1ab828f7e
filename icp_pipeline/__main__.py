"""`python -m icp_pipeline [overrides] [-m sweeps]`: the Hydra entry of the experiment pipeline.

With no arguments: a small ICP experiment (10 humans, 10 cases, PSE) that prints its table.
Every configuration is checked before any case runs (every point of a sweep before any job);
a refused one exits 2 with a message naming the key and leaves no folder behind.
"""

from __future__ import annotations

import atexit
import gc
import os
import re
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

import hydra
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import setup_globals
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from icp_pipeline.instantiate import (
    CONFIG_PATH,
    ConfigError,
    build_components,
    check_keys,
    spec_from_config,
    unread_reason,
)

JOBLIB_LAUNCHER = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
# What checking a point gives: (its composed config, None), or (None, why it is refused).
Checked = tuple[DictConfig | None, str | None]


def refuse(error: Exception | str) -> None:
    """Print ``error`` as one line and exit 2 (a refused configuration)."""
    print(f"error: {' '.join(str(error).split())}", file=sys.stderr)
    sys.exit(2)


_HYDRA_NOISE = ("full_key:", "object_type=", "reference_type=", "Set the environment variable")


def composition_message(error: Exception) -> str:
    """One line for an error of Hydra's composition: a key that is not in the configuration
    (Hydra's "not in struct") named with the closest known key, like a key nothing reads
    (``instantiate.check_keys``); any other error's lines joined, the key it names first."""
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    cause = error.__cause__
    text = str(error) if cause is None else f"{error}\n{cause}"
    added = re.search(r"use \+(\S+?)=(.*)$", text, re.MULTILINE)
    override = re.match(r"Could not override '([^']+)'", text)
    if override and isinstance(cause, ConfigKeyError | ConfigAttributeError):
        key = override.group(1)
        value = added.group(2) if added else None
        shown = "" if value is None else f" = {value!r}"
        return f"config key '{key}'{shown}: not in the configuration; {unread_reason(key)}"
    lines, options = [], []
    for line in text.splitlines():
        if line.startswith("Config search path"):
            break
        if line.startswith("\t"):
            options.append(line.strip())
        elif line.strip() and not line.strip().startswith(_HYDRA_NOISE):
            lines.append(line.strip())
    message = "; ".join(lines)
    if options:
        message += " " + ", ".join(options)
    where = re.search(r"full_key: (\S+)", text)
    return f"config key '{where.group(1)}': {message}" if where else message


def report_composition_errors() -> None:
    """Make Hydra's composition errors (an override of a key the configuration has not, a
    wrong type, a missing option) exit 2 with one line (``composition_message``), as every
    refused configuration does, instead of Hydra's several lines and exit 1."""
    import hydra._internal.utils as hydra_utils
    from hydra.errors import ConfigCompositionException, OverrideParseException

    report = hydra_utils.run_and_report
    if getattr(report, "composition_errors_reported", False):
        return

    def run_and_report(func):
        def composing():
            try:
                return func()
            except (ConfigCompositionException, OverrideParseException) as error:
                refuse(composition_message(error))

        return report(composing)

    run_and_report.composition_errors_reported = True
    hydra_utils.run_and_report = run_and_report


def exit_without_final_collection() -> None:
    """Let this process skip the interpreter's last garbage collections when it exits: every
    object then alive moves to the permanent generation (``gc.freeze``), and the system takes
    the memory back. A process that has imported torch, numba and pandas otherwise spends
    ~0.4 s in them, and a sweep waits for its pool's workers to exit. Registered once per
    process however often it is called; the other exit handlers still run."""
    atexit.unregister(gc.freeze)
    atexit.register(gc.freeze)


def sweep_points(config: DictConfig) -> list[list[str]]:
    """The overrides of every job of the sweep of ``config``, in the basic sweeper's order."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    params = [f"{k}={v}" for k, v in (config.hydra.sweeper.get("params") or {}).items()]
    parsed = OverridesParser.create().parse_overrides([*params, *config.hydra.overrides.task])
    return [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]


def check_point(loader, config: DictConfig, overrides: list[str]) -> Checked:
    """Compose one point of the sweep of ``config`` as its job will be composed (the
    launchers' ``load_sweep_config``) and build its components."""
    from hydra.errors import ConfigCompositionException, OverrideParseException

    try:
        cfg = loader.load_sweep_config(config, list(overrides))
        check_keys(cfg)
        choices = OmegaConf.to_container(cfg.hydra.runtime.choices)
        build_components(spec_from_config(cfg, choices))
    except ConfigError as error:
        return None, str(error)
    except (ConfigCompositionException, OverrideParseException) as error:
        return None, composition_message(error)
    except Exception as error:  # any other error of one point
        return None, f"{type(error).__name__}: {error}"
    return cfg, None


def check_point_in_worker(
    singletons: dict, loader, config: DictConfig, overrides: list[str]
) -> Checked:
    """``check_point`` in a worker of the joblib launcher's pool, after setting Hydra's globals
    up as the launcher does before each job there."""
    setup_globals()
    Singleton.set_state(singletons)
    exit_without_final_collection()
    return check_point(loader, config, overrides)


def joblib_settings(config: DictConfig) -> dict:
    """The ``joblib.Parallel`` arguments the joblib launcher runs the jobs of ``config`` with
    (its ``launch``): a pool started with them is the one joblib hands the launcher again."""
    from hydra_plugins.hydra_joblib_launcher._core import process_joblib_cfg

    settings = OmegaConf.to_container(config.hydra.launcher, resolve=True)
    settings.pop("_target_")
    settings["backend"] = "loky"
    process_joblib_cfg(settings)
    return settings


def in_joblib_pool(config: DictConfig) -> bool:
    """Whether the jobs of ``config`` run in a pool of worker processes of the joblib launcher
    (with one job at a time, joblib runs them in this process)."""
    from joblib import effective_n_jobs

    launcher = config.hydra.launcher
    return launcher.get("_target_") == JOBLIB_LAUNCHER and effective_n_jobs(launcher.n_jobs) > 1


def check_points(loader, config: DictConfig, points: list[list[str]]) -> Iterable[Checked]:
    """``check_point`` of every point, in order. When the jobs run in the joblib launcher's
    pool, there, all at once: the workers start (imports, ~2 s each) while they check, and the
    jobs reuse them. Otherwise one by one in this process, up to the first refusal."""
    if not in_joblib_pool(config):
        return (check_point(loader, config, overrides) for overrides in points)
    from joblib import Parallel, delayed

    singletons = Singleton.get_state()
    return Parallel(**joblib_settings(config))(
        delayed(check_point_in_worker)(singletons, loader, config, overrides)
        for overrides in points
    )


class ComposedPoints:
    """Stands in for a config loader's ``load_sweep_config`` while Hydra's basic sweeper
    validates the points the check has just composed (``validate_batch_is_legal``, which
    composes every point again only to catch composition errors): it hands back the check's
    config of each point, once, instead of composing it again (~0.1 s a point). Any other call
    composes as usual. Once every point was handed back the loader's own method is back, and
    it never travels with the loader to a job (it is pickled empty): a job composes its own."""

    def __init__(self, loader, config: DictConfig, composed: dict[tuple[str, ...], DictConfig]):
        self.loader = loader
        self.config = config
        self.composed = composed

    def install(self) -> None:
        vars(self.loader)["load_sweep_config"] = self

    def uninstall(self) -> None:
        vars(self.loader).pop("load_sweep_config", None)

    def __call__(self, master_config: DictConfig, sweep_overrides: list[str]) -> DictConfig:
        key = tuple(sweep_overrides)
        if master_config is self.config and key in self.composed:
            cfg = self.composed.pop(key)
        else:
            cfg = type(self.loader).load_sweep_config(self.loader, master_config, sweep_overrides)
        if not self.composed:
            self.uninstall()
        return cfg

    def __getstate__(self) -> dict:
        return {**vars(self), "config": None, "composed": {}}


class ValidateSweep(Callback):
    """Before a sweep launches any job, compose and check every point of it (see
    ``check_points``); Hydra's sweeper then validates the points with the configs checked."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        loader = GlobalHydra.instance().config_loader()  # the one Hydra's sweeper uses
        points = sweep_points(config)
        composed = {}
        checked = check_points(loader, config, points)
        for overrides, (cfg, problem) in zip(points, checked, strict=True):
            if problem is not None:
                refuse(f"{' '.join(overrides)}: {problem}")
            composed[tuple(overrides)] = cfg
        ComposedPoints(loader, config, composed).install()
        print(f"sweep: {len(points)} configurations checked", file=sys.stderr)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def main(cfg: DictConfig) -> None:
    """One job: check and build its components, run its cases, print its table."""
    from tqdm import tqdm

    from icp_pipeline.jobdir import JobFolder
    from icp_pipeline.pipeline import format_table, run_job

    exit_without_final_collection()
    runtime = HydraConfig.get().runtime
    folder = JobFolder(Path(runtime.output_dir))
    try:
        check_keys(cfg, HydraConfig.get())  # a key nothing reads: before any work
        spec = spec_from_config(cfg, OmegaConf.to_container(runtime.choices))
        components = build_components(spec)
        print(f"job folder: {folder.root}")
        progress = spec.config["progress"]
        cases = run_job(
            spec,
            components,
            folder,
            progress=(lambda todo: tqdm(todo, desc=folder.root.name, unit="case"))
            if progress
            else None,
        )
    except (ConfigError, ValueError) as error:
        folder.discard_if_unused()
        refuse(error)
    print(format_table(cases))


def hoist_multirun_flag(argv: list[str]) -> list[str]:
    """Move -m/--multirun before the overrides: argparse cannot split Hydra's positional
    overrides around a flag, and `python -m icp_pipeline method=icp -m humans=5,10` is the
    documented form."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    return [argv[0], *flags, *(a for a in argv[1:] if a not in ("-m", "--multirun"))]


OUTPUT_DIR_KEYS = ("hydra.run.dir", "hydra.sweep.dir")


def _writable(folder: Path) -> bool:
    """Whether a folder can be made in the existing ``folder``, by trying (a temporary one,
    removed at once): permissions do not stop root, and some file systems (/proc, a read-only
    mount) refuse whatever the permissions say."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".icp_pipeline_probe_", dir=folder))
    except OSError:
        return False
    return True


def check_output_dirs(argv: list[str]) -> None:
    """Refuse (exit 2) an override of ``OUTPUT_DIR_KEYS`` naming a path that is, or lies
    under, something other than a folder, or whose nearest existing folder cannot be written:
    Hydra would stop with a traceback creating it."""
    for arg in argv[1:]:
        key, sep, value = arg.partition("=")
        if sep and key.lstrip("+~") in OUTPUT_DIR_KEYS and value:
            key, path = key.lstrip("+~"), Path(value).expanduser().absolute()
            existing = next(p for p in (path, *path.parents) if p.exists())
            if not existing.is_dir():
                refuse(ConfigError(key, value, f"must be a folder, {existing} is a file"))
            if not _writable(existing):
                refuse(ConfigError(key, value, f"cannot be created: {existing} is not writable"))


def cli() -> None:
    sys.argv = hoist_multirun_flag(sys.argv)
    check_output_dirs(sys.argv)
    report_composition_errors()
    exit_without_final_collection()
    main()


if __name__ == "__main__":
    cli()
