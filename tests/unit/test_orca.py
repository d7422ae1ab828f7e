import numpy as np
import pytest

from icp_pipeline.sim.orca import orca_velocities

PARAMS = dict(time_step=0.25, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0)


def random_scenes(rng, b, m):
    pos = rng.uniform(-5, 5, size=(b, m, 2))
    vel = rng.uniform(-1, 1, size=(b, m, 2))
    pref = rng.uniform(-1, 1, size=(b, m, 2))
    return pos, vel, pref, np.full((b, m), 0.56), rng.uniform(0.5, 1.5, size=(b, m))


def test_lone_agent_takes_its_preferred_velocity_clipped_to_max_speed():
    out = orca_velocities([[0.0, 0.0]], [[0.0, 0.0]], [[3.0, 4.0]], [0.56], [1.0], **PARAMS)
    np.testing.assert_allclose(out, [[0.6, 0.8]])
    out = orca_velocities([[0.0, 0.0]], [[0.0, 0.0]], [[0.3, 0.4]], [0.56], [1.0], **PARAMS)
    np.testing.assert_allclose(out, [[0.3, 0.4]])


def test_head_on_agents_deviate_symmetrically_and_slow_down():
    pos = np.array([[-1.5, 0.0], [1.5, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    out = orca_velocities(pos, vel, vel, [0.56, 0.56], [1.0, 1.0], **PARAMS)
    assert out[0, 0] < 1.0 and out[1, 0] > -1.0
    np.testing.assert_allclose(out[0], -out[1], atol=1e-12)  # reciprocity
    assert np.all(np.linalg.norm(out, axis=1) <= 1.0 + 1e-9)


def test_batched_call_equals_per_scene_calls(rng):
    pos, vel, pref, rad, vmax = random_scenes(rng, 6, 9)
    batched = orca_velocities(pos, vel, pref, rad, vmax, **PARAMS)
    for s in range(6):
        single = orca_velocities(pos[s], vel[s], pref[s], rad[s], vmax[s], **PARAMS)
        np.testing.assert_array_equal(batched[s], single)


def test_any_number_of_leading_dimensions(rng):
    pos, vel, pref, rad, vmax = random_scenes(rng, 6, 5)
    flat = orca_velocities(pos, vel, pref, rad, vmax, **PARAMS)
    shaped = orca_velocities(
        *(a.reshape((2, 3) + a.shape[1:]) for a in (pos, vel, pref, rad, vmax)), **PARAMS
    )
    np.testing.assert_array_equal(shaped.reshape(flat.shape), flat)


def test_max_neighbors_limits_the_avoided_agents():
    # Agent 0 heads for agent 2 (far); agent 1 is nearer but off to the side. With one
    # neighbour only agent 1 is avoided, so the path straight to agent 2 is kept.
    pos = np.array([[0.0, 0.0], [0.0, 2.0], [2.0, 0.0]])
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    args = (pos, vel, vel, np.full(3, 0.56), np.ones(3))
    one = orca_velocities(*args, **{**PARAMS, "max_neighbors": 1})
    two = orca_velocities(*args, **{**PARAMS, "max_neighbors": 2})
    np.testing.assert_allclose(one[0], [1.0, 0.0])
    assert not np.allclose(two[0], [1.0, 0.0])


def test_no_neighbours_means_every_agent_takes_its_clipped_preferred_velocity(rng):
    """max_neighbors=0 skips the neighbour search (RVO2's ``if (maxNeighbors_ > 0)``); it once
    ran an out-of-bounds loop."""
    pos, vel, pref, rad, vmax = random_scenes(rng, 8, 11)
    none = orca_velocities(pos, vel, pref, rad, vmax, **{**PARAMS, "max_neighbors": 0})
    blind = orca_velocities(pos, vel, pref, rad, vmax, **{**PARAMS, "neighbor_dist": 1e-9})
    np.testing.assert_array_equal(none, blind)
    speed = np.linalg.norm(pref, axis=-1, keepdims=True)
    np.testing.assert_allclose(none, pref * np.minimum(1.0, vmax[..., None] / speed), atol=1e-12)


@pytest.mark.parametrize(
    ("argument", "change"),
    [
        ("positions", lambda a: a[:, :1]),
        ("velocities", lambda a: a[:-1]),
        ("radii", lambda a: -a),
        ("max_speeds", lambda a: a[:-1]),
        ("pref_velocities", lambda a: np.where(a > 0, np.nan, a)),
        ("positions", lambda a: np.where(a > 0, np.inf, a)),
    ],
)
def test_bad_input_names_the_argument(rng, argument, change):
    names = ["positions", "velocities", "pref_velocities", "radii", "max_speeds"]
    arrays = dict(zip(names, random_scenes(rng, 2, 4), strict=True))
    arrays[argument] = change(arrays[argument])
    with pytest.raises(ValueError, match=argument):
        orca_velocities(*arrays.values(), **PARAMS)


@pytest.mark.parametrize("key", ["time_step", "neighbor_dist", "time_horizon"])
def test_bad_parameters_name_the_parameter(rng, key):
    with pytest.raises(ValueError, match=key):
        orca_velocities(*random_scenes(rng, 1, 3), **{**PARAMS, key: -1.0})
