"""OccupancyGridObservation: point clouds, observation layout, resets, info,
Dict envs, and the real mappers where this build has them."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import spikemap
import spikemap.envs  # noqa: F401
from mapper_fakes import CountingMapper, DictLidarEnv
from spikemap.envs.mars import MarsExplorerEnv
from spikemap.wrappers import OccupancyGridObservation, resolve_mapper


REAL_MAPPERS = [
    pytest.param(
        name,
        marks=pytest.mark.skipif(name not in spikemap.MAPPERS, reason=f"no {name} in this build"),
    )
    for name in ("vsa", "bhm", "spiking")
]


def mars_with_counting_mapper(layout=None, level=1):
    env = MarsExplorerEnv(level=level)
    mapper = CountingMapper(env.world_bounds, env.map_resolution)
    wrapped = OccupancyGridObservation(env, mapper)
    options = None if layout is None else {"layout": layout}
    return wrapped, mapper, options


def test_point_cloud_of_a_known_layout_matches_hand_computed_points():
    layout = np.zeros((20, 20), dtype=np.uint8)
    layout[3, 0] = 1  # on ray 0 (+x) from the start cell (0, 0), centre (0.5, 0.5)
    layout[2, 2] = 1  # on ray 4 (45 degrees)
    env, mapper, options = mars_with_counting_mapper(layout)
    env.reset(options=options)
    pts, labels = mapper.last_points, mapper.last_labels
    assert pts.shape == (64, 2) and labels.shape == (64,)  # 32 end points + 32 mid points (M = 1)
    # Ray 0 crosses cell (3, 0) from x = 3 to 4: the end point is the chord's
    # middle (3.5, 0.5), occupied; its interpolated point is halfway, (2.0, 0.5), free.
    np.testing.assert_allclose(pts[0], [3.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(pts[32 + 0], [2.0, 0.5], atol=1e-9)
    # Ray 4 (45 degrees) crosses cell (2, 2) through its centre (2.5, 2.5).
    np.testing.assert_allclose(pts[4], [2.5, 2.5], atol=1e-9)
    np.testing.assert_allclose(pts[32 + 4], [1.5, 1.5], atol=1e-9)
    # Ray 8 (+y) hits nothing: end at range 6, (0.5, 6.5), free; mid (0.5, 3.5).
    np.testing.assert_allclose(pts[8], [0.5, 6.5], atol=1e-9)
    np.testing.assert_allclose(pts[32 + 8], [0.5, 3.5], atol=1e-9)
    # Ray 16 (-x) leaves the map: end (-5.5, 0.5), free, dropped by the mapper.
    np.testing.assert_allclose(pts[16], [-5.5, 0.5], atol=1e-9)
    assert labels[0] == 1 and labels[4] == 1
    assert labels[8] == 0 and labels[16] == 0 and not labels[32:].any()
    assert mapper.dropped_points > 0
    # Exactly the rays that hit something are labelled occupied.
    assert labels[:32].sum() == int((env.unwrapped.lidar_scan().ranges < 6.0).sum())
    # After moving to (1, 0), the cloud is translated by the pose.
    env.step(0)
    np.testing.assert_allclose(mapper.last_points[0], [3.5, 0.5], atol=1e-9)  # range 2 now
    np.testing.assert_allclose(mapper.last_points[8], [1.5, 6.5], atol=1e-9)


def test_observation_is_the_half_scaled_grid_with_the_agent_at_one():
    env, mapper, options = mars_with_counting_mapper(np.zeros((20, 20), dtype=np.uint8))
    obs, _ = env.reset(seed=3, options=options)
    for action in [0, 2, 0]:
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    assert obs.shape == (1, 20, 20) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    expected = (0.5 * mapper.grid()).astype(np.float32)
    ix, iy = env.unwrapped.agent_cell()
    expected[ix, iy] = 1.0
    np.testing.assert_array_equal(obs[0], expected)
    assert (ix, iy) == (2, 1)
    others = np.delete(obs.ravel(), ix * 20 + iy)
    assert others.max() <= 0.5 and others.min() >= 0.0


def test_reset_resets_the_mapper_and_info_reports_latency_and_memory():
    layout = np.zeros((20, 20), dtype=np.uint8)
    layout[[4, 0, 9], [1, 4, 9]] = 1
    env, mapper, options = mars_with_counting_mapper(layout)
    _, info = env.reset(seed=0, options=options)
    assert mapper.reset_calls == 1
    first = mapper.hits.sum() + mapper.frees.sum()
    for action in [0, 2]:
        _, _, _, _, info = env.step(action)
    assert mapper.hits.sum() + mapper.frees.sum() > first
    assert "ogm_latency_s" not in info  # opt-in: wall-clock values break determinism
    assert info["ogm_memory_bytes"] == mapper.memory_bytes()
    assert env.ogm_updates == 3 and env.ogm_mean_latency_s > 0.0
    env.reset(seed=0, options=options)
    assert mapper.reset_calls == 2
    assert mapper.hits.sum() + mapper.frees.sum() == first  # same layout, one scan
    timed = OccupancyGridObservation(MarsExplorerEnv(level=1), mapper, record_latency=True)
    _, info = timed.reset(seed=0)
    _, _, _, _, info = timed.step(0)
    assert info["ogm_latency_s"] > 0.0


def test_wrapped_env_passes_the_sb3_checker():
    import warnings

    from stable_baselines3.common.env_checker import check_env

    env, _, _ = mars_with_counting_mapper()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # float (1, N, N) "image"
        check_env(env, warn=True)


@pytest.mark.parametrize("name", ["counting", *REAL_MAPPERS[:2]])
def test_wrapped_env_passes_the_gymnasium_checker(name):
    from gymnasium.utils.env_checker import check_env

    base = gym.make("spikemap/MarsExplorer-v0", level=1)
    if name == "counting":
        env = OccupancyGridObservation(base, CountingMapper(base.unwrapped.world_bounds, 1.0))
    else:
        env = OccupancyGridObservation(base, name)
    check_env(env, skip_render_check=True)


def test_spec_round_trip_keeps_the_mapper_and_its_settings():
    env = OccupancyGridObservation(gym.make("spikemap/MarsExplorer-v0", level=1), "bhm",
                                   length_scale=2.0)
    names = [w.name for w in env.spec.additional_wrappers]
    assert names[-1] == "OccupancyGridObservation"
    again = gym.make(env.spec)
    assert isinstance(again, OccupancyGridObservation)
    assert again.mapper.gamma == pytest.approx(1.0 / 8.0)
    a, _ = env.reset(seed=4)
    b, _ = again.reset(seed=4)
    np.testing.assert_array_equal(a, b)


def test_dict_observations_gain_an_ogm_key_without_agent_mark():
    env = DictLidarEnv()
    mapper = CountingMapper(env.world_bounds, env.map_resolution)
    wrapped = OccupancyGridObservation(env, mapper)
    assert set(wrapped.observation_space.spaces) == {"pose", "ogm"}
    obs, _ = wrapped.reset()
    obs, *_ = wrapped.step(1)
    assert wrapped.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["pose"], [3.0, 3.0, 0.0])
    assert obs["ogm"].shape == (1, 10, 6)
    np.testing.assert_array_equal(obs["ogm"][0], (0.5 * mapper.grid()).astype(np.float32))
    # The wall at x = 6 (cell 6, 3) was hit twice; M = 3 free points per ray.
    assert mapper.hits[6, 3] == 2 and obs["ogm"][0, 6, 3] > 0.25
    assert mapper.last_points.shape == (3 * 4, 2)


def test_envs_without_the_lidar_interface_or_bad_mappers_are_rejected():
    with pytest.raises(TypeError, match="LidarEnv"):
        OccupancyGridObservation(gym.make("CartPole-v1"), CountingMapper((0, 1, 0, 1)))
    env = MarsExplorerEnv(level=1)
    with pytest.raises(spikemap.InvalidParameterError, match="unknown mapper"):
        OccupancyGridObservation(env, "octomap")
    with pytest.raises(spikemap.InvalidParameterError, match="not a mapper"):
        OccupancyGridObservation(env, object())
    with pytest.raises(spikemap.InvalidParameterError, match="cannot be applied"):
        resolve_mapper(CountingMapper(env.world_bounds), env.world_bounds, 1.0, dim=16)
    # An observation larger than any grid: refused before numpy allocates it.
    with pytest.raises(spikemap.InvalidParameterError, match="MAX_GRID_CELLS"):
        OccupancyGridObservation(env, CountingMapper(env.world_bounds), obs_shape=(10**6, 10**6))
    with pytest.raises(spikemap.InvalidParameterError, match="obs_shape"):
        OccupancyGridObservation(env, CountingMapper(env.world_bounds), obs_shape=(0, 3))
    # A fractional shape was truncated (20.5 read as 20) without a word.
    with pytest.raises(spikemap.WrongTypeError, match="obs_shape must be two integers"):
        OccupancyGridObservation(env, CountingMapper(env.world_bounds), obs_shape=(20.5, 20))




@pytest.mark.parametrize("name", REAL_MAPPERS)
def test_real_mappers_map_seen_obstacles_above_seen_free_cells(name):
    env = OccupancyGridObservation(MarsExplorerEnv(level=1), name)
    obs, info = env.reset(seed=7)
    for action in [0, 0, 2, 2, 0, 2]:
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            break
    assert env.observation_space.contains(obs)
    ix, iy = env.unwrapped.agent_cell()
    assert obs[0, ix, iy] == 1.0
    assert info["ogm_memory_bytes"] > 0
    plain = env.unwrapped._core.observation()[0]
    seen_obstacle, seen_free = plain == 1.0, np.isclose(plain, 0.3)
    seen_free[ix, iy] = False
    assert seen_obstacle.any()
    assert obs[0][seen_obstacle].mean() > obs[0][seen_free].mean()


@pytest.mark.parametrize("name", ["vsa", "bhm", "spiking"])
def test_scan_path_maps_exactly_the_wrappers_point_cloud(name):
    """The wrapper feeds mappers through `update_scan`; that must equal feeding
    the point cloud it documents (`scan_points()`) through `update`."""
    env = OccupancyGridObservation(MarsExplorerEnv(level=1), name)
    reference = pickle.loads(pickle.dumps(env.mapper))  # same parameters, same seed
    layout = np.zeros((20, 20), dtype=np.uint8)
    layout[[4, 0, 3], [1, 3, 3]] = 1  # seen along the path, never on it
    env.reset(seed=3, options={"layout": layout})
    for action in [0, 2, 0, 2]:
        reference.update(*env.scan_points())
        env.step(action)
    reference.update(*env.scan_points())
    ours, theirs = env.mapper.heatmaps(), reference.heatmaps()
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 * max(1.0, np.abs(b).max()))


def test_bhm_length_scale_overrides_the_default_gamma():
    env = OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm", length_scale=2.0)
    assert env.mapper.gamma == pytest.approx(1.0 / 8.0)
    assert OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm").mapper.gamma == 6.0


def test_record_latency_is_a_flag_not_a_truthy_value():
    # bool("false") is True: latency would be recorded (which breaks
    # check_env's determinism comparison).
    with pytest.raises(spikemap.WrongTypeError, match="record_latency"):
        OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm", record_latency="false")
