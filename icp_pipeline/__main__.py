"""`python -m icp_pipeline [overrides] [-m sweeps]`: the Hydra entry of the experiment pipeline.

With no arguments: a small ICP experiment (10 humans, 10 cases, PSE) that prints its table.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from icp_pipeline.instantiate import ConfigError
from icp_pipeline.pipeline import format_table, run_job

_SOURCE_CONF = Path(__file__).resolve().parents[1] / "conf"
# A source checkout (or editable install) reads the top-level conf/; a wheel ships it inside.
CONFIG_PATH = (
    str(_SOURCE_CONF) if (_SOURCE_CONF / "config.yaml").is_file() else "pkg://icp_pipeline.conf"
)


def shard_suffix(index: int, count: int) -> str:
    """The job folder's suffix of a shard: shards of one configuration get folders of their own."""
    return "" if count == 1 else f"_shard{index}of{count}"


OmegaConf.register_new_resolver("shard_suffix", shard_suffix, replace=True)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def main(cfg: DictConfig) -> None:
    plain = OmegaConf.to_container(cfg, resolve=True)
    job_dir = Path(HydraConfig.get().runtime.output_dir)
    print(f"job folder: {job_dir}")

    def progress(cases: list[int]):
        return tqdm(cases, desc=plain["run_name"], unit="case") if plain["progress"] else cases

    try:
        cases = run_job(plain, job_dir, progress=progress)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(format_table(cases))


def hoist_multirun_flag(argv: list[str]) -> list[str]:
    """Move -m/--multirun before the overrides: argparse cannot split Hydra's positional
    overrides around a flag, and `python -m icp_pipeline method=icp -m humans=5,10` is the
    documented form."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    return [argv[0], *flags, *(a for a in argv[1:] if a not in ("-m", "--multirun"))]


def cli() -> None:
    sys.argv = hoist_multirun_flag(sys.argv)
    main()


if __name__ == "__main__":
    cli()
