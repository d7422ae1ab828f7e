"""Interaction-aware conformal prediction for crowd navigation: the experiment pipeline."""

from icp_pipeline.numba_cache import use_versioned_cache

use_versioned_cache()
