"""Shared fixtures: tiny synthetic crowds, the reference-data folder."""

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
