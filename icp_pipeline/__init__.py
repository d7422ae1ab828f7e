"""Interaction-aware conformal prediction for crowd navigation: the experiment pipeline."""

# First, before numpy, scipy or numba is imported: the numerics contract (numerics.py).
from icp_pipeline.numerics import pin as _pin_numerics

_pin_numerics()

from icp_pipeline.numba_cache import use_versioned_cache  # noqa: E402

use_versioned_cache()
