"""Shared fixtures: tiny synthetic crowds, the reference-data folder."""

import functools
import re
from pathlib import Path

import icp_pipeline  # noqa: F401, I001  (first: the numerics contract pins numpy and BLAS)

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
ORCA_REFERENCE = REPO_ROOT.parent / "shared" / "orca_reference"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def compose_spec(*overrides: str):
    """The JobSpec of ``python -m icp_pipeline OVERRIDES`` (no job folder)."""
    from icp_pipeline.instantiate import compose_spec as compose

    return compose(list(overrides))


_SHARED_FIXTURE = re.compile(r"""scope\s*=\s*["'](?:module|class|package)["']""")


@functools.cache
def _shares_a_fixture(path: Path) -> bool:
    """Whether the test file defines a module-, class- or package-scoped fixture."""
    return path.suffix == ".py" and bool(_SHARED_FIXTURE.search(path.read_text(encoding="utf-8")))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """``pytest -n N --dist loadscope`` (make test): a test file that defines a module- or
    class-scoped fixture (a trained checkpoint, a sweep, job folders) goes whole to one worker,
    so the fixture is built once; the tests of every other file go one by one to whichever
    worker is free (a long file such as test_config_cli.py is split). xdist's own loadgroup
    cannot be used: with pytest 9 its group marks are silently ignored."""
    if config.getoption("dist") != "loadscope":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SharedFixtureScheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = nodeid.split("::", 1)[0]
            return path if _shares_a_fixture(config.rootpath / path) else nodeid

    return SharedFixtureScheduling(config, log)
