"""Evaluation: race-car seeding from np_random, the stall cap, the random
baseline, vectorised training, trajectories."""

import json
import math
import re

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import spikemap
from spikemap.envs.racecar import STALL_MIN_PROGRESS_M, RaceCarEnv, available_tracks
from spikemap.evaluation import evaluate, evaluate_random, unique_path
from spikemap.rl import ROLLOUT_BATCH, TrainConfig, make_vec_env, train


def start_pose(env: RaceCarEnv, **reset) -> tuple:
    obs, _ = env.reset(options={"mode": "random"}, **reset)
    return tuple(np.round(obs["pose"], 4))


def test_race_car_starts_come_from_np_random() -> None:
    # A seed reproduces the start; unseeded envs (fresh entropy) differ, and
    # an env's successive unseeded resets move on.
    assert start_pose(RaceCarEnv(), seed=7) == start_pose(RaceCarEnv(), seed=7)
    unseeded = {start_pose(RaceCarEnv()) for _ in range(4)}
    assert len(unseeded) > 1
    env = RaceCarEnv()
    first = start_pose(env, seed=3)
    assert start_pose(env) != first
    # Vectorised copies seeded seed + i start at different spots.
    vec = DummyVecEnv([lambda: RaceCarEnv(reset_mode="random") for _ in range(2)])
    vec.seed(0)
    obs = vec.reset()
    assert not np.allclose(obs["pose"][0], obs["pose"][1])


def test_stall_cap_ends_an_episode_of_a_car_that_does_not_move() -> None:
    env = RaceCarEnv(stall_timeout_s=1.0)
    env.reset(seed=0)
    steps, truncated, info = 0, False, {}
    while not truncated:
        _, _, terminated, truncated, info = env.step([0.0, 0.0])
        steps += 1
        assert not terminated and steps < 1000
    assert info["stalled"] and info["time_s"] == pytest.approx(1.0, abs=0.011)
    # A car that keeps going is not stopped by the cap.
    env.reset(seed=0)
    for _ in range(250):
        _, _, terminated, truncated, info = env.step([0.0, 1.0])
        if terminated:
            break
        assert not info["stalled"]
    assert info["progress_m"] > STALL_MIN_PROGRESS_M
    with pytest.raises(spikemap.InvalidParameterError):
        RaceCarEnv(stall_timeout_s=0.0)


def test_walls_are_the_ground_truth_of_the_track() -> None:
    env = RaceCarEnv()
    env.reset(seed=0)
    walls, (x0, y0), res = env.walls()
    assert walls.dtype == np.uint8 and set(np.unique(walls)) == {0, 1}
    x, y, _ = env.true_pose()
    assert walls[int((x - x0) / res), int((y - y0) / res)] == 0  # the car is on the road
    assert walls[0, 0] == 1  # the raster's corner is off the road


def test_random_baseline_is_reproducible_and_names_its_unit(tmp_path) -> None:
    cfg = TrainConfig(env="racecar", mapper="vsa")
    a = evaluate_random(cfg, tmp_path, episodes=2, seed=1000)
    b = evaluate_random(cfg, tmp_path, episodes=2, seed=1000)
    assert a["rewards"] == b["rewards"] and a["unit"] == "starts" and a["policy"] == "random"
    assert a["file"] == "eval-procedural-random-s1000x2.json"
    assert b["file"] == "eval-procedural-random-s1000x2-2.json"
    assert all(s for s in a["episode_steps"])
    assert json.loads((tmp_path / a["file"]).read_text())["rewards"] == a["rewards"]


def test_the_random_baseline_refuses_episodes_and_seeds_it_can_not_use(tmp_path) -> None:
    cfg = TrainConfig(mapper="none")
    for kwargs, message in [(dict(episodes=2.5), "episodes must be an integer, got 2.5"),
                            (dict(episodes=True), "episodes must be an integer, got True"),
                            (dict(episodes=2, seed=None), "seed must be an integer, got None"),
                            (dict(episodes=2, seed=-1), "seed must be >= 0, got -1")]:
        with pytest.raises(spikemap.InvalidParameterError, match=re.escape(message)):
            evaluate_random(cfg, tmp_path, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_unique_path_never_reuses_a_name(tmp_path) -> None:
    names = []
    for _ in range(3):
        p = unique_path(tmp_path, "eval-x", ".json")
        p.write_text("{}")
        names.append(p.name)
    assert names == ["eval-x.json", "eval-x-2.json", "eval-x-3.json"]


def test_two_writers_never_pick_the_same_evaluation_file(tmp_path) -> None:
    # Each name is reserved when it is picked, not when it is written: two
    # evaluations of one run that end together get two files.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(8) as pool:
        paths = list(pool.map(lambda _: unique_path(tmp_path, "eval-y", ".json"), range(32)))
    assert len(set(paths)) == 32 and all(p.exists() for p in paths)


def test_evaluation_sizes_and_seeds_are_capped_before_any_episode(tmp_path) -> None:
    from spikemap.evaluation import MAX_EPISODES

    cfg = TrainConfig(mapper="none")
    for kwargs, message in [(dict(episodes=10**12), f"<= {MAX_EPISODES}"),
                            (dict(episodes=2**64), f"<= {MAX_EPISODES}"),
                            (dict(episodes=1, seed=2**32), "seed must be <= 4294967295"),
                            (dict(episodes=2, seed=2**32 - 1), "seed + episodes - 1 must be <=")]:
        with pytest.raises(spikemap.InvalidParameterError, match=re.escape(message)):
            evaluate_random(cfg, tmp_path, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_available_tracks_lists_map_files(tmp_path) -> None:
    for name in ("b.yaml", "a.yaml", "c.png"):
        (tmp_path / name).write_text("")
    assert available_tracks(tmp_path) == ["a", "b"]
    assert available_tracks(tmp_path / "missing") == []


def test_rollout_batch_is_kept_across_env_counts() -> None:
    for n in (1, 4, 8):
        cfg = TrainConfig(n_envs=n)
        assert cfg.rollout_steps() * n == ROLLOUT_BATCH
    assert TrainConfig(n_envs=4, n_steps=100).rollout_steps() == 100
    assert list(TrainConfig(n_envs=3, seed=5).training_seeds()) == [5, 6, 7]
    for bad in (dict(n_envs=0), dict(n_steps=0), dict(track="austria")):
        with pytest.raises(spikemap.InvalidParameterError):
            TrainConfig(**bad).validate()


def test_vectorised_envs_each_have_their_own_mapper() -> None:
    vec = make_vec_env(TrainConfig(mapper="vsa", n_envs=3))
    mappers = [e.mapper for e in vec.envs]
    assert len({id(m) for m in mappers}) == 3
    vec.seed(0)
    obs = vec.reset()
    assert obs.shape == (3, 1, 20, 20)
    # Seeds 0, 1, 2: different layouts, so different first grids.
    assert not np.array_equal(obs[0], obs[1])


@pytest.mark.slow
def test_vectorised_training_and_rendered_evaluation(tmp_path) -> None:
    out = tmp_path / "run"
    summary = train(TrainConfig(mapper="vsa", steps=512, n_envs=4, n_steps=64, n_epochs=1,
                                out=str(out), progress_bar=False))
    assert summary["timesteps"] == 512 and summary["n_steps"] == 64
    # Episodes of all four envs land in the one monitor file.
    rows = (out / "monitor.csv").read_text().splitlines()[2:]
    assert len(rows) == summary["episodes"] and sum(int(r.split(",")[1]) for r in rows) <= 512
    # Four mappers' updates: at least one per step and env.
    assert summary["ogm_updates"] >= 512 and summary["ogm_latency_sd_s"] >= 0
    with pytest.raises(spikemap.InvalidParameterError, match="training seeds"):
        evaluate(out, 2, seed=2)  # seeds 2, 3 are env 2 and 3's training seeds
    # The overlap is found without listing the evaluation's seeds.
    from spikemap.evaluation import MAX_EPISODES

    with pytest.raises(spikemap.InvalidParameterError, match="include the training seeds \\[1, 2, 3\\]"):
        evaluate(out, MAX_EPISODES, seed=1)
    for kwargs, message in [(dict(episodes=2.5), "episodes must be an integer"),
                            (dict(episodes=2, seed=1000.0), "seed must be an integer"),
                            (dict(episodes=2, seed=-4), "seed must be >= 0")]:
        with pytest.raises(spikemap.InvalidParameterError, match=message):
            evaluate(out, **kwargs)
    result = evaluate(out, 2, seed=1000, render=True)
    traj = np.load(out / result["trajectory"])
    assert traj["truth"].shape == (20, 20) and traj["grid"].shape == (20, 20)
    assert len(traj["path"]) == result["episode_steps"][0] + 1
    # The path moves in unit steps over the grid's cells.
    steps = np.abs(np.diff(traj["path"], axis=0)).sum(axis=1)
    assert set(np.round(steps, 6)) <= {0.0, 1.0}
    assert (out / result["trajectory"].replace(".npz", ".png")).stat().st_size > 1000
    assert math.isfinite(result["mean_reward"])


def test_obs_shape_pads_and_crops_the_grid_with_unknown() -> None:
    from spikemap.envs.mars import MarsExplorerEnv
    from spikemap.wrappers import OccupancyGridObservation

    plain = OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm")
    big = OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm", obs_shape=(25, 18))
    a, _ = plain.reset(seed=0)
    b, _ = big.reset(seed=0)
    assert b.shape == (1, 25, 18) and big.observation_space.contains(b)
    np.testing.assert_array_equal(b[0, :20, :18], a[0, :20, :18])
    assert (b[0, 20:, :] == 0.25).all()
    with pytest.raises(spikemap.InvalidParameterError):
        OccupancyGridObservation(MarsExplorerEnv(level=1), "bhm", obs_shape=(0, 3))


TRACKS = __import__("pathlib").Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "tracks"


@pytest.mark.slow
@pytest.mark.skipif(not (TRACKS / "berlin.yaml").exists(), reason="no ../shared/data/tracks")
def test_a_mapped_policy_evaluates_on_another_track_through_one_grid_shape(tmp_path) -> None:
    from spikemap.rl import racecar_grid_shape

    shape = racecar_grid_shape(["austria", "berlin"], str(TRACKS))
    out = tmp_path / "run"
    train(TrainConfig(env="racecar", track="austria", tracks_dir=str(TRACKS), mapper="vsa",
                      mapper_kwargs={"dim": 256, "tiles": 2}, ogm_shape=shape, steps=64,
                      n_steps=64, n_epochs=1, out=str(out), progress_bar=False))
    result = evaluate(out, 1, track="berlin", stall_timeout_s=1.0)
    assert result["target"] == "berlin" and result["unit"] == "starts"
    assert result["file"] == "eval-berlin-det-s1000x1.json"


@pytest.mark.slow
def test_multi_map_training_goes_on_with_one_model_over_the_tracks(tmp_path) -> None:
    out = tmp_path / "run"
    summary = train(TrainConfig(env="racecar", track="procedural, procedural", mapper="none",
                                steps=64, n_steps=64, n_epochs=1, out=str(out),
                                progress_bar=False))
    # `steps` per track, one model: the step count carries on across stages.
    assert summary["timesteps"] == 128
    assert summary["monitor_files"] == ["0-procedural.monitor.csv", "1-procedural.monitor.csv"]
    assert all((out / f).exists() for f in summary["monitor_files"])


@pytest.mark.slow
def test_a_vsa_policy_can_observe_the_spiking_maps(tmp_path) -> None:
    out = tmp_path / "run"
    train(TrainConfig(mapper="vsa", steps=64, n_steps=64, n_epochs=1, out=str(out),
                      progress_bar=False))
    own = evaluate(out, 1)
    via = evaluate(out, 1, mapper="spiking")
    # Its own file and labels, never mistaken for the run's own evaluation.
    assert own["file"] == "eval-l1-det-s1000x1.json"
    assert via["file"] == "eval-l1-det-via-spiking-s1000x1.json"
    assert (own["mapper"], own["trained_mapper"]) == ("vsa", "vsa")
    assert (via["mapper"], via["trained_mapper"]) == ("spiking", "vsa")
    assert via["seeds"] == own["seeds"] and math.isfinite(via["mean_reward"])
    with pytest.raises(spikemap.InvalidParameterError, match="mapper must be one of"):
        evaluate(out, 1, mapper="exact")
    assert sorted(p.name for p in out.glob("eval-*.json")) == [own["file"], via["file"]]


@pytest.mark.slow
def test_a_policy_can_not_observe_a_mapper_of_another_observation_space(tmp_path) -> None:
    out = tmp_path / "run"
    train(TrainConfig(env="racecar", mapper="none", steps=64, n_steps=64, n_epochs=1,
                      out=str(out), progress_bar=False))
    with pytest.raises(spikemap.InvalidParameterError, match="policy was trained on"):
        evaluate(out, 1, mapper="vsa", stall_timeout_s=1.0)
    assert not list(out.glob("eval-*.json"))


@pytest.mark.slow
@pytest.mark.skipif(not (TRACKS / "berlin.yaml").exists(), reason="no ../shared/data/tracks")
def test_a_policy_is_not_evaluated_on_a_track_whose_grid_it_can_not_read(tmp_path) -> None:
    # Trained on austria's grid alone (no common shape): berlin's grid has
    # another shape, so the evaluation is refused before any episode.
    out = tmp_path / "run"
    train(TrainConfig(env="racecar", track="austria", tracks_dir=str(TRACKS), mapper="vsa",
                      mapper_kwargs={"dim": 256, "tiles": 2}, steps=64, n_steps=64, n_epochs=1,
                      out=str(out), progress_bar=False))
    with pytest.raises(spikemap.InvalidParameterError, match="on berlin observes"):
        evaluate(out, 1, track="berlin", stall_timeout_s=1.0)
    assert not list(out.glob("eval-*.json"))


def test_a_damaged_run_folder_is_named_not_a_traceback(tmp_path) -> None:
    import shutil

    from spikemap.runfiles import RunFileError

    run = tmp_path / "run"
    train(TrainConfig(mapper="none", steps=64, n_steps=32, n_epochs=1, out=str(run), progress_bar=False))
    assert len(evaluate(run, episodes=1, log=None)["rewards"]) == 1
    cases = {
        "config.json": ("garbage", "is not valid JSON"),
        "config.json ": ('{"env": "mars"}', "holds no `config` table"),
        "model.zip": ("garbage", "is not a model stable-baselines3 can load"),
    }
    for name, (text, message) in cases.items():
        bad = tmp_path / f"bad-{len(message)}"
        shutil.copytree(run, bad)
        (bad / name.strip()).write_text(text)
        with pytest.raises(RunFileError, match=message):
            evaluate(bad, episodes=1, log=None)
    # A whole zip with a damaged member: the policy's weights are garbage.
    import zipfile

    damaged = tmp_path / "bad-member"
    shutil.copytree(run, damaged)
    with zipfile.ZipFile(run / "model.zip") as src, \
            zipfile.ZipFile(damaged / "model.zip", "w") as dst:
        for item in src.namelist():
            dst.writestr(item, b"garbage" if item == "policy.pth" else src.read(item))
    with pytest.raises(RunFileError, match="is not a model stable-baselines3 can load"):
        evaluate(damaged, episodes=1, log=None)
    # Edited settings of the right type but no valid value name the file.
    for key, value, message in [("env", "moon", "env must be one of"),
                                ("ogm_shape", 5, "ogm_shape must be two integers")]:
        edited = json.loads((run / "config.json").read_text())
        edited["config"][key] = value
        bad = tmp_path / f"bad-{key}"
        shutil.copytree(run, bad)
        (bad / "config.json").write_text(json.dumps(edited))
        with pytest.raises(RunFileError, match=f"config.json: {message}"):
            evaluate(bad, episodes=1, log=None)
    # numpy integers are counts like any other: stored as plain ints.
    result = evaluate(run, episodes=np.int64(1), seed=np.int64(1000), log=None)
    assert json.loads((run / result["file"]).read_text())["seeds"] == [1000]
    config = json.loads((run / "config.json").read_text())
    edited = json.loads(json.dumps(config))
    edited["config"]["steps"] = "64"
    (tmp_path / "bad-type").mkdir()
    shutil.copy(run / "model.zip", tmp_path / "bad-type")
    (tmp_path / "bad-type" / "config.json").write_text(json.dumps(edited))
    with pytest.raises(RunFileError, match="config.json: steps must be an integer, got '64'"):
        evaluate(tmp_path / "bad-type", episodes=1, log=None)
    config["config"]["future_knob"] = 1
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(RunFileError, match="future_knob"):
        evaluate(run, episodes=1, log=None)
