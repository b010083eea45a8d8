"""The MarsExplorer gymnasium env: spaces, seeding, LiDAR, rewards, rendering."""

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest

import spikemap
import spikemap.envs  # noqa: F401  (registers the ids)
from spikemap.envs import LidarEnv
from spikemap.envs.mars import MarsExplorerEnv


def layout_with(size, cells):
    layout = np.zeros((size, size), dtype=np.uint8)
    for c in cells:
        layout[c] = 1
    return layout


def test_registered_env_has_the_documented_spaces_for_each_level():
    for level, n in [(1, 20), (5, 30), (10, 40)]:
        env = gym.make(spikemap.envs.MARS_LEVEL_IDS[level])
        assert env.observation_space.shape == (1, n, n)
        assert env.observation_space.dtype == np.float32
        assert env.action_space == gym.spaces.Discrete(4)
        obs, _ = env.reset(seed=1)
        assert obs.shape == (1, n, n) and obs.dtype == np.float32
        assert set(np.unique(obs)) <= {np.float32(v) for v in (0.0, 0.3, 0.6, 1.0)}
        assert obs[0, 0, 0] == np.float32(0.6)
        assert isinstance(env.unwrapped, LidarEnv)
    assert MarsExplorerEnv(size=25).observation_space.shape == (1, 25, 25)


def test_gymnasium_and_sb3_env_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("spikemap/MarsExplorer-v0", level=1, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    with warnings.catch_warnings():
        # SB3 warns that float (1, N, N) is not a uint8 image; we use our own extractor.
        warnings.simplefilter("ignore", UserWarning)
        sb3_check_env(MarsExplorerEnv(level=1), warn=True)


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(spikemap.InvalidParameterError):
        MarsExplorerEnv(level=2)
    with pytest.raises(spikemap.InvalidParameterError):
        MarsExplorerEnv(level=1, size=20)
    with pytest.raises(spikemap.InvalidParameterError):
        MarsExplorerEnv(reward="generous")
    with pytest.raises(spikemap.InvalidParameterError):
        MarsExplorerEnv(render_mode="human")
    with pytest.raises(spikemap.InvalidParameterError):
        MarsExplorerEnv(size=20, margin=-1)
    env = MarsExplorerEnv(level=1)
    env.reset(seed=0)
    with pytest.raises(spikemap.InvalidParameterError):
        env.step(4)
    with pytest.raises(spikemap.ShapeError):
        env.reset(options={"layout": np.zeros((5, 5))})
    with pytest.raises(spikemap.InvalidParameterError):
        env.reset(options={"layout": layout_with(20, [(0, 0)])})


@pytest.mark.parametrize("kwargs, message", [
    (dict(level=1.5), "level must be an integer, got 1.5"),
    (dict(size=20.0), "size must be an integer, got 20.0"),
    (dict(size=20, n_rays=32.7), "n_rays must be an integer"),
    (dict(size=20, lidar_range=float("inf")), "lidar_range must be a finite number"),
    (dict(size=20, start=(0.5, 0)), "start must be two integers, got (0.5, 0)"),
    (dict(size=20, start=0), "start must be two integers"),
    (dict(size=20, block_size=(2,)), "block_size must be two integers"),
    (dict(size=20, cell_pixels=None), "cell_pixels must be an integer"),
])
def test_arguments_of_the_wrong_type_are_refused_never_truncated(kwargs, message):
    # int(1.5) would make level 1 and int(32.7) 32 rays without a word.
    with pytest.raises(spikemap.WrongTypeError, match=re.escape(message)):
        MarsExplorerEnv(**kwargs)
    # numpy's integers and 1-d arrays stay accepted.
    assert MarsExplorerEnv(size=np.int64(20), start=np.array([0, 0])).size == 20


@pytest.mark.parametrize("kwargs, field", [
    (dict(size=20, n_blocks=10**9), "n_blocks"),        # a reset listed 16 GB of anchors
    (dict(size=4096, n_blocks=2**22 + 1, block_size=(8, 8)), "n_blocks"),  # 2.7e8 cells painted
    (dict(size=20, block_size=(1, 21)), "block_size"),  # blocks wider than the map
])
def test_layouts_a_reset_could_not_paint_in_time_are_refused(kwargs, field):
    with pytest.raises(spikemap.InvalidParameterError, match=f"`{field}`"):
        MarsExplorerEnv(**kwargs)


def test_seeded_resets_reproduce_layouts_and_unseeded_ones_vary():
    a, b = MarsExplorerEnv(level=1), MarsExplorerEnv(level=1)
    a.reset(seed=42)
    b.reset(seed=42)
    np.testing.assert_array_equal(a.obstacles(), b.obstacles())
    first = a.obstacles().copy()
    a.reset()
    assert not np.array_equal(first, a.obstacles())
    b.reset(seed=43)
    assert not np.array_equal(first, b.obstacles())
    random_layout = MarsExplorerEnv(size=20)
    densities, level_counts = [], []
    for seed in range(100):
        a.reset(seed=seed)
        random_layout.reset(seed=seed)
        assert a.obstacles()[0, 0] == 0 and random_layout.obstacles()[0, 0] == 0
        level_counts.append(int(a.obstacles().sum()))
        densities.append(random_layout.obstacles().mean())
    # Random mode: about 10%; level 1: nine single cells (eight when one
    # anchor lands on the cleared start cell).
    assert 0.08 < np.mean(densities) < 0.12
    assert set(level_counts) <= {8, 9} and 9 in level_counts
    assert a._core.layout == {"kind": "grid", "grid": (3, 3), "noise": 1, "block_size": (1, 1)}
    assert random_layout._core.layout["kind"] == "random"


def test_steps_take_only_integer_actions_and_never_round():
    env = MarsExplorerEnv(level=1)
    env.reset(options={"layout": layout_with(20, [])})
    for bad in [1.7, 1.0, np.float32(2.0), True, np.bool_(False), "0", None,
                np.array([0, 1]), np.array(0.0), -1, 4, np.int64(7)]:
        with pytest.raises(spikemap.InvalidParameterError):
            env.step(bad)
        assert env.agent_cell() == (0, 0) and env._core.steps == 0  # nothing changed
    for good, cell in [(np.int64(0), (1, 0)), (np.array(2), (1, 1)), (np.array([0]), (2, 1)), (3, (2, 0))]:
        env.step(good)
        assert env.agent_cell() == cell


def test_layouts_must_be_square_zero_one_arrays():
    env = MarsExplorerEnv(level=1)
    env.reset(seed=0)
    before = env.obstacles().copy()
    bad_values = [np.full((20, 20), 2), np.full((20, 20), np.nan), np.full((20, 20), 0.5),
                  np.full((20, 20), "a")]
    for bad in bad_values:
        with pytest.raises(spikemap.InvalidParameterError):
            env.reset(options={"layout": bad})
    # (10, 40) has the 400 cells of a 20 x 20 layout: refused by its shape,
    # not read as another layout.
    for shape in [(20, 21), (10, 40), (400,)]:
        with pytest.raises(spikemap.ShapeError):
            env.reset(options={"layout": np.zeros(shape)})
    np.testing.assert_array_equal(env.obstacles(), before)
    env.reset(options={"layout": layout_with(20, [(3, 3)]).astype(bool)})
    assert env.obstacles().sum() == 1


def test_valid_moves_reward_newly_explored_cells_minus_half():
    env = MarsExplorerEnv(level=1)
    obs, _ = env.reset(seed=5, options={"layout": layout_with(20, [(9, 9)])})
    for action in [0, 0, 2, 0, 2]:
        explored_before = np.count_nonzero(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        new = np.count_nonzero(obs) - explored_before
        assert new > 0
        assert reward == pytest.approx(new - 0.5)
        assert info["new_cells"] == new
        assert not (terminated or truncated)
    assert info["agent_cell"] == (3, 2)
    assert obs[0, 3, 2] == np.float32(0.6)


@pytest.mark.parametrize("reward_mode, penalty", [("paper", -100.0), ("original", -400.0)])
def test_invalid_moves_end_the_episode_with_the_penalty(reward_mode, penalty):
    env = MarsExplorerEnv(level=1, reward=reward_mode)
    env.reset(options={"layout": layout_with(20, [(1, 0)])})
    obs, reward, terminated, truncated, info = env.step(0)  # into the obstacle
    assert (reward, terminated, truncated, info["collision"]) == (penalty, True, False, True)
    assert info["agent_cell"] == (0, 0)
    env.reset(options={"layout": layout_with(20, [])})
    _, reward, terminated, _, info = env.step(1)  # off the map (x = -1)
    assert (reward, terminated, info["out_of_bounds"]) == (penalty, True, True)


def test_original_move_cost_is_a_fifth():
    env = MarsExplorerEnv(level=1, reward="original")
    obs, _ = env.reset(options={"layout": layout_with(20, [])})
    before = np.count_nonzero(obs)
    obs, reward, *_ = env.step(2)
    assert reward == pytest.approx(np.count_nonzero(obs) - before - 0.2)


def test_truncation_at_the_step_limit_and_default_limit_scales_with_area():
    assert MarsExplorerEnv(level=1).max_steps == 400
    assert MarsExplorerEnv(level=10).max_steps == 1600
    env = MarsExplorerEnv(level=1, max_steps=4)
    env.reset(options={"layout": layout_with(20, [])})
    flags = [env.step(a)[2:4] for a in [0, 1, 0, 1]]
    assert flags == [(False, False)] * 3 + [(False, True)]


def test_lidar_ranges_end_in_seen_obstacles_and_misses_read_max_range():
    env = MarsExplorerEnv(level=10)
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for action in [0, 2, 0, 2]:
            obs, _, terminated, _, _ = env.step(action)
            if terminated:
                break
        scan = env.lidar_scan()
        assert scan.ranges.shape == scan.angles.shape == (32,)
        np.testing.assert_allclose(np.diff(scan.angles), 2 * np.pi / 32)
        x, y, yaw = scan.pose
        assert (int(x), int(y)) == env.agent_cell() and yaw == 0.0
        hit = scan.ranges < scan.max_range
        assert np.all(scan.ranges[~hit] == 6.0)
        ex = np.floor(x + scan.ranges[hit] * np.cos(scan.angles[hit])).astype(int)
        ey = np.floor(y + scan.ranges[hit] * np.sin(scan.angles[hit])).astype(int)
        assert np.all(env.obstacles()[ex, ey] == 1)
        assert np.all(obs[0, ex, ey] == 1.0)
        # Seen obstacles are real obstacles; unseen cells stay unknown.
        assert np.all(env.obstacles()[obs[0] == 1.0] == 1)


def test_render_shows_the_agent_at_its_cell_with_y_up():
    env = MarsExplorerEnv(level=1, render_mode="rgb_array", cell_pixels=4)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (80, 80, 3) and img.dtype == np.uint8
    blue = (img[..., 2] > 200) & (img[..., 0] < 100)
    rows, cols = np.nonzero(blue)
    # Cell (0, 0) is the bottom-left 4 x 4 block.
    assert rows.min() == 76 and rows.max() == 79 and cols.min() == 0 and cols.max() == 3
    assert MarsExplorerEnv(level=1).render() is None


def test_valid_actions_are_exactly_the_moves_that_are_not_invalid():
    env = MarsExplorerEnv(level=1)
    for seed in range(4):
        env.reset(seed=seed)
        layout, history = env.obstacles(), []
        for _ in range(12):
            valid = env.valid_actions()
            for a in range(4):
                probe = MarsExplorerEnv(level=1)
                probe.reset(options={"layout": layout})
                for h in history:
                    probe.step(h)
                *_, info = probe.step(a)
                assert (a in valid) == (not (info["collision"] or info["out_of_bounds"]))
            history.append(valid[seed % len(valid)])
            _, _, terminated, truncated, _ = env.step(history[-1])
            if terminated or truncated:
                break


def test_reaching_95_percent_adds_the_bonus_and_coverage_counts_seen_obstacles():
    # A column sweep over an empty level-1 map with one obstacle: every step
    # before the goal pays new cells - 0.5; the step that reaches 95%
    # coverage pays new cells - 0.5 + 100 and terminates (not truncates).
    obstacle = (10, 5)
    env = MarsExplorerEnv(level=1)
    obs, info = env.reset(options={"layout": layout_with(20, [obstacle])})
    # The first scan at reset is explored but not rewarded.
    assert 0.0 < info["coverage"] < 0.95
    route = [2] * 19 + [0] * 6 + [3] * 19 + [0] * 6 + [2] * 19 + [0] * 6 + [3] * 19
    goal_step = None
    for i, action in enumerate(route):
        before = np.count_nonzero(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        new = np.count_nonzero(obs) - before
        assert not truncated and not info["collision"] and not info["out_of_bounds"]
        # Coverage is the explored fraction, seen obstacles included.
        assert info["coverage"] == pytest.approx(np.count_nonzero(obs) / 400)
        if terminated:
            assert info["coverage"] >= 0.95 and goal_step is None
            assert reward == pytest.approx(new - 0.5 + 100.0)
            goal_step = i
            break
        assert info["coverage"] < 0.95
        assert reward == pytest.approx(new - 0.5)
    assert goal_step is not None, "the sweep covers the map"
    assert obs[0][obstacle] == np.float32(1.0)
    assert env.obstacles()[obstacle] == 1


def test_counts_are_integers_not_bools_or_floats():
    for kwargs in ({"size": 20, "n_blocks": True}, {"level": 1, "max_steps": True}):
        with pytest.raises(spikemap.WrongTypeError):
            MarsExplorerEnv(**kwargs)
    for level in (True, 5.0):
        with pytest.raises(spikemap.WrongTypeError, match="level"):
            gym.make("spikemap/MarsExplorer-v0" if level is True else "spikemap/MarsExplorer-Level5-v0",
                     level=level)
