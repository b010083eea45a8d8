"""The race-car gymnasium env: API checks, spaces, determinism, protocol,
reward, episode ends, rendering and the racecar_gym track maps."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spikemap
import spikemap.envs
from spikemap._core import fov_angles
from spikemap.envs import LidarEnv
from spikemap.envs.racecar import RaceCarEnv, find_track

TRACKS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "tracks"
needs_tracks = pytest.mark.skipif(not TRACKS.is_dir(), reason="../shared/data/tracks not present")


def test_gymnasium_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make("spikemap/RaceCar-v0", render_mode="rgb_array")
    check_env(env.unwrapped)


def test_stable_baselines3_check_env_passes() -> None:
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(RaceCarEnv(), warn=True)


def test_observations_stay_in_their_spaces_and_have_the_paper_layout() -> None:
    env = RaceCarEnv(track_seed=3)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"lidar", "pose", "velocity"}
    assert obs["lidar"].shape == (1080,) and obs["lidar"].dtype == np.float32
    assert obs["pose"].shape == (3,) and obs["velocity"].shape == (3,)
    rng = np.random.default_rng(0)
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        assert env.observation_space.contains(obs)
        assert math.isfinite(reward)
        if terminated or truncated:
            obs, info = env.reset()
    assert env.action_space.shape == (2,)


def test_same_seed_same_episode_and_seeds_change_the_noise() -> None:
    def run(seed: int) -> np.ndarray:
        env = RaceCarEnv()
        env.reset(seed=seed)
        out = []
        for k in range(60):
            obs, *_ = env.step([0.3 * math.sin(k / 10), 0.6])
            out.append(obs["lidar"])
        return np.stack(out)

    a = run(4)
    np.testing.assert_array_equal(a, run(4))
    assert not np.array_equal(a, run(5))


def test_lidar_env_protocol_and_beam_angles() -> None:
    env = gym.make("spikemap/RaceCar-v0")
    base = env.unwrapped
    assert isinstance(base, LidarEnv)
    env.reset(seed=1)
    scan = base.lidar_scan()
    np.testing.assert_allclose(scan.angles, fov_angles(1080, 2.36, 4.71, True), atol=1e-12)
    assert scan.max_range == 15.0 and scan.ranges.shape == (1080,)
    assert base.lidar_interpolation == 20 and base.map_resolution == 1.0
    x0, x1, y0, y1 = base.world_bounds
    assert all(float(b).is_integer() for b in base.world_bounds)
    px, py, yaw = scan.pose
    assert x0 < px < x1 and y0 < py < y1
    # The sensor sits 0.065 m ahead of the centre of mass.
    cx, cy, _ = base.true_pose()
    assert math.isclose(math.hypot(px - cx, py - cy), 0.065, rel_tol=1e-9)
    ix, iy = base.agent_cell()
    assert (ix, iy) == (math.floor(cx - x0), math.floor(cy - y0))
    # Beam ~540 looks straight ahead along the start straight; beams 181 and
    # 901 look left and right, where the walls are within a track width.
    assert scan.ranges[181] + scan.ranges[901] < 2.2


def test_reward_is_the_sum_of_the_paper_terms() -> None:
    env = RaceCarEnv(time_limit_s=0.05)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert info["r_velocity"] == -1.0 and info["r_steering"] == 0.1
    assert math.isclose(info["r_obstacle"], info["clearance_m"] - 0.4)
    parts = info["r_velocity"] + info["r_steering"] + info["r_obstacle"] + info["r_collision"]
    assert math.isclose(reward, parts)
    for _ in range(3):
        *_, truncated, info = env.step([-0.9, 0.0])
        assert not truncated
        assert math.isclose(info["r_steering"], -0.9 / 15)
    *_, terminated, truncated, _ = env.step([0.0, 0.0])
    assert truncated and not terminated


def test_driving_into_a_wall_terminates_with_the_collision_penalty() -> None:
    env = RaceCarEnv()
    env.reset(seed=0)
    for _ in range(2000):
        obs, reward, terminated, truncated, info = env.step([1.0, 1.0])
        if terminated:
            break
    assert terminated and info["collision"] and reward < -90


def test_random_reset_mode_moves_the_start() -> None:
    env = RaceCarEnv(reset_mode="random")
    poses = {tuple(np.round(env.reset(seed=s)[0]["pose"], 3)) for s in range(5)}
    assert len(poses) == 5
    obs, _ = env.reset(seed=0, options={"mode": "grid"})
    assert np.allclose(obs["pose"][:2], 0.0)


def test_bad_inputs_raise_value_errors() -> None:
    with pytest.raises(spikemap.InvalidParameterError):
        RaceCarEnv(render_mode="human")
    with pytest.raises(spikemap.InvalidParameterError):
        RaceCarEnv(lidar_noise=-0.1)
    with pytest.raises(FileNotFoundError):
        find_track("no-such-track", tracks_dir="/nonexistent")
    env = RaceCarEnv()
    env.reset(seed=0)
    with pytest.raises(spikemap.InvalidParameterError):
        env.step([0.0])
    with pytest.raises(spikemap.NonFiniteError):
        env.step([float("nan"), 0.0])
    with pytest.raises(ValueError):
        env.reset(options={"mode": "teleport"})


def test_rgb_render_draws_track_beams_and_car() -> None:
    env = RaceCarEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img is not None and img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert (225, 225, 225) in colours and (45, 45, 50) in colours  # track, walls
    assert (30, 80, 220) in {tuple(c) for c in img.reshape(-1, 3)}  # car
    assert (255, 160, 60) in colours  # beams
    assert RaceCarEnv().render() is None


@needs_tracks
def test_racecar_gym_tracks_load_by_name() -> None:
    env = RaceCarEnv("berlin", tracks_dir=TRACKS)
    assert env.track_name == "berlin"
    assert 55.0 < env.lap_length_m < 61.0
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    # circle_ccw is driven counter-clockwise: the start faces -x.
    env = RaceCarEnv("circle_ccw", tracks_dir=TRACKS)
    obs, _ = env.reset(seed=0)
    assert abs(abs(float(obs["pose"][2])) - math.pi) < 1e-5
    # A YAML path works as well.
    env = RaceCarEnv(str(TRACKS / "austria.yaml"))
    assert env.track_name == "austria"


def test_occupancy_grid_wrapper_adds_an_ogm_key() -> None:
    wrappers = pytest.importorskip("spikemap.wrappers")
    base = RaceCarEnv()
    env = wrappers.OccupancyGridObservation(base, "bhm")
    x0, x1, y0, y1 = base.world_bounds
    shape = (1, int(round(x1 - x0)), int(round(y1 - y0)))
    assert env.observation_space["ogm"].shape == shape
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step([0.0, 0.5])
    ogm = obs["ogm"]
    assert ogm.shape == shape and ogm.dtype == np.float32
    assert ogm.min() >= 0.0 and ogm.max() <= 0.5
    # The scans have moved the grid away from "unknown" somewhere.
    assert np.ptp(ogm) > 0.05
    assert set(obs) == {"lidar", "pose", "velocity", "ogm"}


@pytest.mark.slow
def test_cli_trains_and_evaluates_on_the_race_car(tmp_path, capsys) -> None:
    import json

    from stable_baselines3 import PPO

    from spikemap import cli

    out = tmp_path / "run"
    rc = cli.main(["train", "--env", "racecar", "--mapper", "none", "--steps", "256",
                   "--n-steps", "128", "--n-epochs", "1", "--seed", "3", "--out", str(out),
                   "--no-progress"])
    assert rc == 0 and (out / "model.zip").exists()
    saved = json.loads((out / "config.json").read_text())
    assert saved["config"]["env"] == "racecar" and saved["timesteps"] == 256
    # The paper's multi-input policy: lidar + pose + velocity flattened, then
    # 4 x 64 ReLU layers per head.
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    model = PPO.load(out / "model.zip", device="cpu")
    assert isinstance(model.policy, MultiInputActorCriticPolicy)
    for head in (model.policy.mlp_extractor.policy_net, model.policy.mlp_extractor.value_net):
        linears = [m for m in head if hasattr(m, "out_features")]
        assert [(m.in_features, m.out_features) for m in linears] == [(1086, 64)] + [(64, 64)] * 3
    rc = cli.main(["evaluate", "--run", str(out), "--starts", "2", "--seed", "1000", "--json"])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert len(result["laps"]) == 2 and len(result["rewards"]) == 2
    assert result["unit"] == "starts" and result["starts"] == 2
    assert sum(line.startswith("start ") for line in lines) == 2
    assert "2 starts of procedural" in lines[-2]
    assert cli.main(["train", "--env", "racecar", "--track", "no-such-track",
                     "--tracks-dir", str(tmp_path), "--out", str(tmp_path / "x")]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("mapper, kwargs", [("bhm", {}), ("vsa", {"dim": 512, "tiles": 2})])
def test_mapped_race_car_training_adds_the_grid_to_the_policy_input(tmp_path, mapper, kwargs) -> None:
    import json

    from stable_baselines3 import PPO

    from spikemap.rl import TrainConfig, train

    if mapper not in spikemap.MAPPERS:
        pytest.skip(f"no {mapper} mapper in this build")
    out = tmp_path / mapper
    summary = train(TrainConfig(env="racecar", mapper=mapper, steps=64, n_steps=64, n_epochs=1,
                                out=str(out), progress_bar=False, mapper_kwargs=kwargs))
    assert summary["ogm_updates"] >= 64 and summary["ogm_mean_latency_s"] > 0
    base = RaceCarEnv()
    x0, x1, y0, y1 = base.world_bounds
    cells = int(round(x1 - x0)) * int(round(y1 - y0))
    model = PPO.load(out / "model.zip", device="cpu")
    first = model.policy.mlp_extractor.policy_net[0]
    assert first.in_features == 1086 + cells
    assert json.loads((out / "config.json").read_text())["config"]["mapper"] == mapper


def test_compiled_race_car_docstring_example_runs() -> None:
    import doctest

    from spikemap._core import RaceCarSim

    finder = doctest.DocTestFinder(recurse=False)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(RaceCarSim, "RaceCarSim", globs={})
    assert sum(len(t.examples) for t in tests) > 0
    for t in tests:
        runner.run(t)
    assert runner.failures == 0


@needs_tracks
def test_a_map_yaml_in_block_style_loads_the_same_track(tmp_path):
    import shutil

    from spikemap._core import RaceCarSim

    shutil.copy(TRACKS / "circle_cw.png", tmp_path / "circle_cw.png")
    (tmp_path / "circle_cw.yaml").write_text(
        "image: 'circle_cw.png'\nresolution: 0.05\norigin:\n  - -50.0\n  - -50.0\n  - 0.0\n"
        "negate: false\noccupied_thresh: 0.65\nfree_thresh: 0.35\nmode: trinary\n"
    )
    block = RaceCarSim(str(tmp_path / "circle_cw.yaml"))
    flow = RaceCarSim(str(TRACKS / "circle_cw.yaml"))
    assert block.lap_length_m == flow.lap_length_m
    np.testing.assert_array_equal(block.walls()[0], flow.walls()[0])


def test_the_simulator_reads_its_defaults_from_rust() -> None:
    """`RaceCarSim`'s settings default to None, resolved from the Rust
    defaults that `racecar_defaults()` reports: passing those values
    explicitly drives the very same episode."""
    import inspect

    from spikemap._core import RaceCarSim, racecar_defaults

    d = racecar_defaults()
    params = inspect.signature(RaceCarSim).parameters
    settings = {k: v for k, v in d.items() if k in params}
    assert len(settings) == 12 and all(params[k].default is None for k in settings)
    a = RaceCarSim(None, procedural_seed=3, seed=5)
    b = RaceCarSim(None, procedural_seed=3, seed=5, **settings)
    for sim in (a, b):
        sim.reset(seed=5)
    for k in range(150):
        out_a = a.step(0.2 * math.sin(k / 10.0), 0.8)
        assert out_a == b.step(0.2 * math.sin(k / 10.0), 0.8)
        np.testing.assert_array_equal(a.lidar(), b.lidar())
    assert a.lidar().shape == (d["lidar_beams"],)
    assert a.pose() == b.pose() and a.info() == b.info()


@needs_tracks
def test_the_observation_space_is_the_same_on_every_track() -> None:
    # A plain policy trains on several tracks in turn and is evaluated on
    # others: SB3 refuses a model whose env changes its space.
    spaces = {name: RaceCarEnv(track=name, tracks_dir=str(TRACKS)).observation_space
              for name in ("austria", "berlin")}
    spaces["procedural"] = RaceCarEnv().observation_space
    assert spaces["austria"] == spaces["berlin"] == spaces["procedural"]
    env = RaceCarEnv(track="berlin", tracks_dir=str(TRACKS))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    x0, x1, y0, y1 = env.world_bounds
    assert x0 <= obs["pose"][0] <= x1 and y0 <= obs["pose"][1] <= y1


@needs_tracks
def test_a_track_beyond_the_pose_limit_is_refused(tmp_path):
    import shutil

    from spikemap.envs.racecar import POSE_LIMIT_M

    shutil.copy(TRACKS / "circle_cw.png", tmp_path / "circle_cw.png")
    (tmp_path / "far.yaml").write_text(
        f"image: circle_cw.png\nresolution: 0.05\norigin: [{2 * POSE_LIMIT_M - 50}, -50.0, 0.0]\n"
        "negate: false\noccupied_thresh: 0.65\nfree_thresh: 0.35\n"
    )
    # circle_cw itself, moved 2 POSE_LIMIT_M along x (start pose with it).
    with pytest.raises(spikemap.InvalidParameterError, match="poses are observed within"):
        RaceCarEnv(str(tmp_path / "far.yaml"), start_pose=(2 * POSE_LIMIT_M, 0.0, 0.0))


def test_a_long_simulator_run_stops_on_ctrl_c_within_a_second(interrupted) -> None:
    from spikemap._core import RaceCarSim

    sim = RaceCarSim(None, procedural_seed=0)
    # A minute or more of steps, stopped by the interrupt, not by the end
    # of the run (a handler can only run once the call returns, so without
    # the checks the interrupt would still come, but late).
    after_interrupt_s, call_s = interrupted(lambda: sim.run(10**6, 0.0, 1.0))
    assert after_interrupt_s < 1.0 and call_s < 2.0
    # The simulator is usable afterwards, and a short run counts its episodes.
    sim.reset(0)
    assert sim.run(20, 0.0, 1.0) == 0
    assert sim.info()["speed_mps"] > 0


def _ring_map(folder: Path, resolution: float, name: str = "ring") -> Path:
    """A 200 x 200 px ring track (free annulus of radii 50..80 px) as a
    map_server PNG + YAML, its centre at the world origin."""
    from PIL import Image

    n = 200
    y, x = np.mgrid[0:n, 0:n]
    d = np.hypot(x - 99.5, y - 99.5)
    img = np.zeros((n, n), np.uint8)
    img[(d > 50) & (d < 80)] = 255
    Image.fromarray(img).save(folder / f"{name}.png")
    yaml = folder / f"{name}.yaml"
    yaml.write_text(f"image: {name}.png\nresolution: {resolution}\n"
                    f"origin: [{-100 * resolution}, {-100 * resolution}, 0.0]\n")
    return yaml


def test_wrongly_typed_settings_are_refused_not_converted() -> None:
    # bool("false") is true, int(2.5) is 2: each would change a setting silently.
    for kwargs in ({"terminate_on_collision": "false"}, {"lidar_parallel": "false"},
                   {"track_seed": 2.5}, {"lidar_every_n_steps": 2.5}, {"lidar_interpolation": 2.5},
                   {"laps": True}, {"time_limit_s": "60"}, {"map_resolution": True},
                   {"stall_timeout_s": True}, {"track_seed": "3"}):
        with pytest.raises(spikemap.WrongTypeError):
            RaceCarEnv(**kwargs)
    for bad in (-1, spikemap._core.MAX_INTERPOLATION + 1, 10**9):
        with pytest.raises(spikemap.InvalidParameterError, match="lidar_interpolation must lie in"):
            RaceCarEnv(lidar_interpolation=bad)
    assert RaceCarEnv(lidar_interpolation=np.int64(3), laps=np.float32(2.0)).lidar_interpolation == 3


def test_a_refused_reset_changes_nothing() -> None:
    env = RaceCarEnv()
    env.reset(seed=1)
    before = env.np_random.bit_generator.state
    for options in ({"mode": "bogus"}, "random"):
        with pytest.raises(spikemap.InvalidParameterError):
            env.reset(seed=999, options=options)
        assert env.np_random.bit_generator.state == before


def test_a_pickled_env_finds_its_track_from_another_folder_and_refuses_an_edited_one(tmp_path, monkeypatch):
    import pickle

    (tmp_path / "maps").mkdir()
    _ring_map(tmp_path / "maps", 0.05)
    monkeypatch.chdir(tmp_path)
    env = RaceCarEnv("maps/ring.yaml", start_pose=(0.0, -3.25, 0.0))
    env.reset(seed=0)
    for _ in range(20):
        env.step([0.0, 1.0])
    blob = pickle.dumps(env)
    monkeypatch.chdir("/")
    copy = pickle.loads(blob)
    for _ in range(10):
        a, b = env.step([0.1, 0.5]), copy.step([0.1, 0.5])
        np.testing.assert_array_equal(a[0]["lidar"], b[0]["lidar"])
        assert a[1:4] == b[1:4]
    # The same file with another start: not the track the episode ran on.
    yaml = tmp_path / "maps" / "ring.yaml"
    yaml.write_text(yaml.read_text() + "free_thresh: 0.3\noccupied_thresh: 0.9\n")
    pickle.loads(blob)  # thresholds that change no cell: the same track
    _ring_map(tmp_path / "maps", 0.051)
    with pytest.raises(spikemap.InvalidParameterError, match="not the one this env was pickled on"):
        pickle.loads(blob)
    yaml.unlink()
    with pytest.raises(FileNotFoundError, match="ring.yaml"):
        pickle.loads(blob)


def test_a_map_much_finer_than_the_car_is_refused_not_an_abort(tmp_path) -> None:
    # At 2e-5 m cells the collision check would sample 54 M footprint
    # points a step, and the allocation would abort the process.
    yaml = _ring_map(tmp_path, 2e-5)
    with pytest.raises(spikemap.InvalidParameterError, match="too fine for the car"):
        RaceCarEnv(str(yaml), start_pose=(0.0, -65 * 2e-5, 0.0))
