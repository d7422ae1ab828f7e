"""ORCA conformance against trajectories of the RVO2 C++ library (../shared/orca_reference)."""

import numpy as np
import pytest

from icp_pipeline.sim.orca import orca_velocities

from ..conftest import ORCA_REFERENCE

FILES = sorted(ORCA_REFERENCE.glob("*.npz")) if ORCA_REFERENCE.is_dir() else []
pytestmark = pytest.mark.skipif(
    not FILES, reason=f"RVO2 reference data not found at {ORCA_REFERENCE}"
)


def _params(data):
    return dict(
        time_step=float(data["time_step"]),
        neighbor_dist=float(data["neighbor_dist"]),
        max_neighbors=int(data["max_neighbors"]),
        time_horizon=float(data["time_horizon"]),
    )


def _agents(data, lead):
    m = int(data["n_agents"])
    return np.full(lead + (m,), float(data["radius"])), np.full(
        lead + (m,), float(data["max_speed"])
    )


def one_step_errors(path):
    """|v_ours − v_RVO2| for every agent-step, from RVO2's own states: (T, M)."""
    data = np.load(path)
    pos, vel, pref = data["positions"][:-1], data["velocities"][:-1], data["pref_velocities"]
    radii, vmax = _agents(data, pos.shape[:1])
    ours = orca_velocities(pos, vel, pref, radii, vmax, **_params(data))
    return np.linalg.norm(ours - data["velocities"][1:], axis=-1)


def test_one_step_velocities_match_rvo2():
    errors = np.concatenate([one_step_errors(f).ravel() for f in FILES])
    assert len(FILES) == 40
    assert np.mean(errors < 1e-4) >= 0.999, f"only {np.mean(errors < 1e-4):.5f} within 1e-4"
    assert errors.max() <= 0.05


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_rollout_from_start_matches_rvo2_for_ten_steps(path):
    data = np.load(path)
    pos = data["positions"][0].copy()
    vel = np.zeros_like(pos)
    radii, vmax = _agents(data, ())
    for t in range(10):
        to_goal = data["goals"] - pos
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        pref = to_goal / np.maximum(dist, 1.0)
        vel = orca_velocities(pos, vel, pref, radii, vmax, **_params(data))
        pos = pos + vel * float(data["time_step"])
        np.testing.assert_allclose(pos, data["positions"][t + 1], atol=1e-3, rtol=0)
