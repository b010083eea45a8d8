"""Training checkpoints: envs pickle mid-episode, a resumed run ends exactly
as the same run never stopped (MarsExplorer with each mapper, vectorised,
reward-normalised, the race car across a multi-map stage boundary), a run
killed with SIGKILL goes on from its checkpoint, in `train` and in `sweep`,
a run stopped in its evaluations goes on from the next one without
training again, and checkpoints of another configuration are refused."""

import json
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import spikemap
from spikemap.checkpoints import (
    CHECKPOINT_FILE,
    TRAINED_DIR,
    TRAINED_FILE,
    CheckpointError,
    checkpoint_progress,
    load_checkpoint,
    load_trained,
    save_trained,
)
from spikemap.envs.mars import MarsExplorerEnv
from spikemap.envs.racecar import RaceCarEnv
from spikemap.rl import TrainConfig, monitor_files, train


def episodes(run: Path, config: TrainConfig) -> list[list[str]]:
    """(reward, length) of every monitored episode, all stages in order (the
    time column differs between any two runs)."""
    return [line.split(",")[:2] for m in monitor_files(config, run)
            for line in m.read_text().splitlines()[2:]]


def parameters(run: Path) -> dict:
    from stable_baselines3 import PPO

    return PPO.load(run / "model.zip", device="cpu").policy.state_dict()


def same_parameters(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def stopped_and_resumed(tmp_path: Path, **kw) -> tuple[Path, Path, dict, TrainConfig]:
    """A run trained in one go, and the same run resumed from the last
    checkpoint of a run that saved one at every rollout."""
    whole, saving, resumed, ckpt = (tmp_path / n for n in ("whole", "saving", "resumed", "ckpt"))
    config = TrainConfig(out=str(whole), progress_bar=False, **kw)
    train(config)
    train(TrainConfig(out=str(saving), progress_bar=False, **kw), checkpoint_dir=ckpt,
          checkpoint_every_s=0.0)
    summary = train(TrainConfig(out=str(resumed), progress_bar=False, **kw), checkpoint_dir=ckpt)
    return whole, resumed, summary, config


# -- envs ------------------------------------------------------------------------------


def play(env, actions) -> list:
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((np.asarray(obs["lidar"] if isinstance(obs, dict) else obs).tobytes(),
                    reward, terminated, truncated))
        if terminated or truncated:
            break
    return out


def test_mars_explorer_pickles_mid_episode_and_goes_on_the_same() -> None:
    env = MarsExplorerEnv(level=1)
    env.reset(seed=3)
    layout = np.zeros((20, 20), np.uint8)
    layout[5:8, 3:9] = 1
    env.reset(options={"layout": layout})
    assert len(play(env, [0, 2, 0, 2, 0])) == 5
    copy = pickle.loads(pickle.dumps(env))
    assert copy._core.steps == env._core.steps and copy._core.coverage == env._core.coverage
    actions = [0, 2, 2, 0, 1, 2, 0, 0, 2, 3] * 4
    assert play(copy, actions) == play(env, actions)
    # The next layout comes from the same np_random.
    assert np.array_equal(copy.reset()[0], env.reset()[0])


def test_race_car_pickles_mid_episode_and_goes_on_the_same() -> None:
    env = RaceCarEnv(None, lidar_noise=0.02, pose_noise_std=0.05)
    env.reset(seed=5)
    play(env, [np.array([0.1, 0.8], np.float32)] * 30)
    copy = pickle.loads(pickle.dumps(env))
    actions = [np.array([np.sin(k / 5), 0.6], np.float32) for k in range(60)]
    a, b = play(copy, actions), play(env, actions)
    assert a == b and len(a) == 60
    assert copy._sim.info()["progress_m"] == env._sim.info()["progress_m"]


def test_a_mars_state_no_episode_can_reach_is_refused() -> None:
    env = MarsExplorerEnv(level=1)
    env.reset(seed=0)
    core = env._core
    obstacles, explored = core.obstacles(), core.explored_map()
    before = core.observation()
    odd = explored.copy()
    odd[0, 0] = 0.5
    with pytest.raises(spikemap.InvalidParameterError):
        core.restore_episode(obstacles, odd, core.agent_cell(), 0, False)
    with pytest.raises(spikemap.InvalidParameterError):
        core.restore_episode(obstacles, explored, core.agent_cell(), -1, False)
    with pytest.raises(spikemap.ShapeError):
        core.restore_episode(obstacles[:-1], explored, core.agent_cell(), 0, False)
    assert np.array_equal(core.observation(), before)


def test_a_race_car_state_with_a_bad_value_is_refused() -> None:
    env = RaceCarEnv(None)
    env.reset(seed=0)
    state = list(env._sim.episode_state())
    before = env._sim.pose()
    bad_rng = [(0, 0, 0, 0), state[1], *state[2:]]
    bad_steps = [*state[:3], -4, *state[4:]]
    for bad in (bad_rng, bad_steps):
        with pytest.raises(spikemap.InvalidParameterError):
            env._sim.restore_episode(*bad)
    assert env._sim.pose() == before


# -- training ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("mapper", ["none", "vsa", "bhm"])
def test_a_resumed_run_ends_as_the_run_never_stopped(tmp_path, mapper) -> None:
    whole, resumed, summary, config = stopped_and_resumed(
        tmp_path, mapper=mapper, steps=320, n_steps=64, n_epochs=2,
        env_kwargs={"max_steps": 50})
    assert summary["resumed_at_timesteps"] == [256] and summary["timesteps"] == 320
    # The process that trained before the checkpoint is on record (here the
    # same process, so the same versions).
    assert summary["resumed_versions"] == [summary["versions"]]
    first = episodes(whole, config)
    assert len(first) > 3 and episodes(resumed, config) == first
    assert same_parameters(parameters(whole), parameters(resumed))


@pytest.mark.slow
def test_a_vectorised_reward_normalised_run_resumes_exactly(tmp_path) -> None:
    whole, resumed, summary, config = stopped_and_resumed(
        tmp_path, mapper="none", steps=256, n_steps=32, n_envs=2, n_epochs=1,
        normalize_reward=True, env_kwargs={"max_steps": 30})
    assert summary["resumed_at_timesteps"] == [192]
    assert episodes(resumed, config) == episodes(whole, config)
    assert same_parameters(parameters(whole), parameters(resumed))


@pytest.mark.slow
def test_a_multi_map_race_car_run_resumes_in_its_second_stage(tmp_path) -> None:
    whole, resumed, summary, config = stopped_and_resumed(
        tmp_path, env="racecar", level=None, mapper="none", track="procedural,procedural",
        steps=128, n_steps=64, n_epochs=1)
    # The last checkpoint is in the second track's stage; the first stage's
    # monitor file comes back from it.
    assert summary["resumed_at_timesteps"] == [192] and summary["timesteps"] == 256
    assert [m.name for m in monitor_files(config, resumed)] == [
        "0-procedural.monitor.csv", "1-procedural.monitor.csv"]
    assert all(m.exists() for m in monitor_files(config, resumed))
    assert episodes(resumed, config) == episodes(whole, config)
    assert same_parameters(parameters(whole), parameters(resumed))


def test_a_checkpoint_of_another_configuration_is_refused(tmp_path) -> None:
    ckpt = tmp_path / "ckpt"
    config = TrainConfig(mapper="none", steps=96, n_steps=32, n_epochs=1, out=str(tmp_path / "a"),
                         progress_bar=False)
    train(config, checkpoint_dir=ckpt, checkpoint_every_s=0.0)
    assert load_checkpoint(ckpt, config).timesteps == 64
    progress = checkpoint_progress(ckpt)
    assert (progress["timesteps"], progress["total_timesteps"]) == (64, 96)
    other = TrainConfig(mapper="none", steps=96, n_steps=32, n_epochs=1, lr=1e-4,
                        out=str(tmp_path / "b"), progress_bar=False)
    with pytest.raises(CheckpointError, match="another configuration"):
        train(other, checkpoint_dir=ckpt)
    assert not (tmp_path / "b").exists()
    (ckpt / CHECKPOINT_FILE).write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(ckpt, config)
    assert issubclass(CheckpointError, ValueError)


@pytest.mark.parametrize("left, reason", [("another run's", "another configuration"),
                                          ("garbage", "not a readable checkpoint")])
def test_the_runner_discards_a_checkpoint_it_can_not_use_and_trains_anew(
        tmp_path, left, reason) -> None:
    from test_experiments import tiny, write_protocol

    from spikemap.experiments.protocol import load_protocol
    from spikemap.experiments.runner import execute
    from spikemap.experiments.store import RESULT

    spec = load_protocol(write_protocol(tmp_path / "p.toml", tiny())).runs()[0]
    root = tmp_path / "checkpoints"
    ckpt = root / spec.path
    if left == "garbage":
        ckpt.mkdir(parents=True)
        (ckpt / CHECKPOINT_FILE).write_bytes(b"not a checkpoint")
    else:
        train(TrainConfig(mapper="none", steps=96, n_steps=32, n_epochs=1, lr=1e-4,
                          out=str(tmp_path / "other"), progress_bar=False),
              checkpoint_dir=ckpt, checkpoint_every_s=0.0)
        assert (ckpt / CHECKPOINT_FILE).exists()
    done = execute(spec.to_dict(), checkpoint_root=str(root))
    assert done["status"] == "finished", done["summary"]
    result = json.loads(done["files"][RESULT])
    assert reason in result["discarded_checkpoint"]
    assert result["train"]["resumed_at_timesteps"] == []
    assert result["train"]["resumed_versions"] == []
    # Trained anew: the same episodes and evaluation as a run that found
    # no checkpoint, which records no discarded one.
    fresh = execute(spec.to_dict())
    fresh_result = json.loads(fresh["files"][RESULT])
    assert "discarded_checkpoint" not in fresh_result

    def rows(files: dict) -> list[list[str]]:
        return [line.split(",")[:2] for name in sorted(files) if name.endswith("monitor.csv")
                for line in files[name].decode().splitlines()[2:]]

    assert rows(done["files"]) and rows(done["files"]) == rows(fresh["files"])
    assert (result["evaluations"][0]["rewards"]
            == fresh_result["evaluations"][0]["rewards"])


def test_a_run_stopped_in_its_evaluations_goes_on_from_the_next_without_training(
        tmp_path, monkeypatch) -> None:
    from test_experiments import tiny, write_protocol

    import spikemap.evaluation
    import spikemap.rl
    from spikemap.experiments.protocol import load_protocol
    from spikemap.experiments.runner import execute
    from spikemap.experiments.store import RESULT

    # Two evaluations (greedy and sampled actions); the second one fails.
    spec = load_protocol(write_protocol(tmp_path / "p.toml", tiny(stochastic=True))).runs()[0]
    root = tmp_path / "checkpoints"
    ckpt = root / spec.path
    evaluate = spikemap.evaluation.evaluate

    def first_only(run, *args, deterministic=True, **kw):
        if not deterministic:
            raise RuntimeError("killed in the second evaluation")
        return evaluate(run, *args, deterministic=deterministic, **kw)

    monkeypatch.setattr(spikemap.evaluation, "evaluate", first_only)
    stopped = execute(spec.to_dict(), checkpoint_root=str(root), checkpoint_every_s=0.0)
    assert stopped["status"] == "failed" and "second evaluation" in stopped["summary"]
    record = json.loads((ckpt / TRAINED_DIR / TRAINED_FILE).read_text())
    assert len(record["evaluations"]) == 1 and len(record["plan"]) == 2
    assert not (ckpt / CHECKPOINT_FILE).exists()  # the kept trained run replaces it
    progress = checkpoint_progress(ckpt)
    assert (progress["evaluations_done"], progress["evaluations_total"]) == (1, 2)
    assert progress["timesteps"] == record["train"]["timesteps"] == 128

    def no_training(*args, **kw):
        raise AssertionError("a trained run was trained again")

    monkeypatch.setattr(spikemap.evaluation, "evaluate", evaluate)
    monkeypatch.setattr(spikemap.rl, "train", no_training)
    done = execute(spec.to_dict(), checkpoint_root=str(root))
    assert done["status"] == "finished", done["summary"]
    result = json.loads(done["files"][RESULT])
    assert result["evaluations_resumed"] == 1
    monkeypatch.undo()
    fresh = execute(spec.to_dict())
    fresh_result = json.loads(fresh["files"][RESULT])
    assert "evaluations_resumed" not in fresh_result
    # The same files (one per evaluation, no "-2" copy; TensorBoard's are
    # named by time and process) and the same results.
    def names(files: dict) -> list[str]:
        return sorted(name for name in files if not name.startswith("tb/"))

    assert names(done["files"]) == names(fresh["files"])
    assert any(name.startswith("tb/") for name in done["files"])
    for mine, theirs in zip(result["evaluations"], fresh_result["evaluations"]):
        assert mine["rewards"] == theirs["rewards"] and mine["file"] == theirs["file"]
    assert [e["deterministic"] for e in result["evaluations"]] == [True, False]
    assert result["train"] == fresh_result["train"] | {
        k: result["train"][k] for k in ("train_seconds", "train_cpu_seconds", "steps_per_second",
                                        "ogm_mean_latency_s", "ogm_latency_sd_s", "versions")
        if k in result["train"]}


def test_a_kept_trained_run_is_refused_for_another_configuration(tmp_path) -> None:
    run, ckpt = tmp_path / "run", tmp_path / "ckpt"
    (run / "sub").mkdir(parents=True)
    (run / "model.zip").write_bytes(b"model")
    (run / "sub" / "monitor.csv").write_text("rows")
    config = TrainConfig(mapper="none", steps=64, out=str(run))
    summary = {"timesteps": 64}
    plan = [{"episodes": 2, "seed": 1000, "track": None, "render": False}]
    save_trained(ckpt, run, config, summary, [], plan)
    (run / "later.json").write_text("{}")  # written after the record: not restored
    restored = tmp_path / "restored"
    assert load_trained(ckpt, TrainConfig(mapper="none", steps=64, out="elsewhere"),
                        restored, plan) == (summary, [])
    assert sorted(str(p.relative_to(restored)) for p in restored.rglob("*") if p.is_file()) == [
        "model.zip", "sub/monitor.csv"]
    assert (restored / "sub" / "monitor.csv").read_text() == "rows"
    with pytest.raises(CheckpointError, match="another configuration"):
        load_trained(ckpt, TrainConfig(mapper="none", steps=96), restored, plan)
    with pytest.raises(CheckpointError, match="another evaluation plan"):
        load_trained(ckpt, config, restored, [{**plan[0], "episodes": 3}])
    (ckpt / TRAINED_DIR / "model.zip").unlink()
    with pytest.raises(CheckpointError, match="missing: model.zip"):
        load_trained(ckpt, config, restored, plan)
    (ckpt / TRAINED_DIR / TRAINED_FILE).write_text("not json")
    with pytest.raises(CheckpointError, match="not a readable trained-run record"):
        load_trained(ckpt, config, restored, plan)
    assert load_trained(tmp_path / "none", config, restored, plan) is None


def test_scratch_folders_of_dead_processes_are_removed(tmp_path) -> None:
    from spikemap.experiments.runner import _scratch_prefix, remove_orphaned_scratch

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    import os

    dead = tmp_path / f"{_scratch_prefix()}{gone.pid}-abc"
    alive = tmp_path / f"{_scratch_prefix()}{os.getpid()}-abc"
    other_host = tmp_path / f"{_scratch_prefix()}x-{gone.pid}-abc"
    for d in (dead, alive, other_host):
        (d / "tb").mkdir(parents=True)
    assert remove_orphaned_scratch(tmp_path) == [dead]
    assert not dead.exists() and alive.exists() and other_host.exists()


HOLD_LOCK = """
import pathlib, sys, time
from spikemap.experiments.runner import run_lock
folder = pathlib.Path(sys.argv[1])
with run_lock(folder):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
    (folder / "released").write_text("")
"""


def _holder(folder: Path, hold_s: float) -> subprocess.Popen:
    """A process that holds ``folder``'s run lock for ``hold_s`` seconds
    (as a run of a killed sweep does until its watchdog ends it)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(folder), str(hold_s)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_run_waits_for_the_process_holding_its_checkpoint_folder(tmp_path, capsys) -> None:
    from spikemap.experiments.runner import run_lock

    folder = tmp_path / "exp" / "run"
    holder = _holder(folder, 0.5)
    with run_lock(folder):
        # Taken only once the holder let go (it writes the file first).
        assert (folder / "released").exists()
    holder.wait()
    # The wait is said, once; a free folder is taken without a word.
    assert capsys.readouterr().err.count(f"{folder} is held by another process") == 1
    with run_lock(folder):
        pass
    assert capsys.readouterr().err == ""
    # A holder killed outright lets go too (the kernel drops its lock).
    holder = _holder(folder, 600)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with run_lock(folder):
        assert holder.returncode == -signal.SIGKILL
    # No folder, no lock: nothing is made.
    with run_lock(None):
        pass


def test_cli_train_refuses_a_checkpoint_folder_another_process_holds(tmp_path) -> None:
    folder = tmp_path / "ckpt"
    holder = _holder(folder, 600)
    try:
        r = subprocess.run([sys.executable, "-m", "spikemap", "train", *TRAIN_ARGS,
                            "--checkpoint-dir", str(folder), "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=300)
    finally:
        holder.kill()
        holder.wait()
    assert r.returncode != 0 and "held by another process" in r.stderr, r.stderr
    # Refused before training: no run folder, no checkpoint.
    assert not (tmp_path / "run").exists()
    assert not (folder / CHECKPOINT_FILE).exists()


def test_a_run_holds_its_checkpoint_folder_while_it_runs(tmp_path, monkeypatch) -> None:
    import fcntl

    from test_experiments import tiny, write_protocol

    from spikemap.experiments import runner
    from spikemap.experiments.protocol import load_protocol

    spec = load_protocol(write_protocol(tmp_path / "p.toml", tiny())).runs()[0]
    lock = tmp_path / "ckpt" / spec.path / runner.RUN_LOCK
    seen = []

    def fake_run(spec, out, checkpoints, every):
        with open(lock, "a+b") as f:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                seen.append("free")
            except BlockingIOError:
                seen.append("held")
        return {"train": None, "evaluations": []}

    monkeypatch.setattr(runner, "_run", fake_run)
    out = runner.execute(spec.to_dict(), str(tmp_path / "ckpt"), 0.0)
    assert out["status"] == "finished" and seen == ["held"]
    # Without a checkpoint root there is no folder to hold.
    out = runner.execute(spec.to_dict(), None, None)
    assert out["status"] == "finished" and seen == ["held", "free"]


def test_progress_counts_the_steps_ppo_will_train(tmp_path) -> None:
    # 80 steps in rollouts of 32: PPO trains 96, and the progress says so.
    ckpt = tmp_path / "ckpt"
    config = TrainConfig(mapper="none", steps=80, n_steps=32, n_epochs=1, out=str(tmp_path / "a"),
                         progress_bar=False)
    summary = train(config, checkpoint_dir=ckpt, checkpoint_every_s=0.0)
    progress = checkpoint_progress(ckpt)
    assert summary["timesteps"] == progress["total_timesteps"] == 96
    assert progress["timesteps"] == 64


def test_a_checkpoint_without_segment_versions_still_loads(tmp_path) -> None:
    ckpt = tmp_path / "ckpt"
    config = TrainConfig(mapper="none", steps=96, n_steps=32, n_epochs=1, out=str(tmp_path / "a"),
                         progress_bar=False)
    train(config, checkpoint_dir=ckpt, checkpoint_every_s=0.0)
    state = pickle.loads((ckpt / CHECKPOINT_FILE).read_bytes())
    assert len(state["segment_versions"]) == 1
    del state["segment_versions"]
    (ckpt / CHECKPOINT_FILE).write_bytes(pickle.dumps(state))
    assert load_checkpoint(ckpt, config).segment_versions == []
    summary = train(TrainConfig(mapper="none", steps=96, n_steps=32, n_epochs=1,
                                out=str(tmp_path / "b"), progress_bar=False), checkpoint_dir=ckpt)
    assert summary["resumed_at_timesteps"] == [64] and summary["resumed_versions"] == []


@pytest.mark.parametrize("every", [-1.0, float("nan"), float("inf")])
def test_bad_checkpoint_intervals_are_refused_before_anything_is_written(tmp_path, every) -> None:
    config = TrainConfig(mapper="none", steps=64, n_steps=32, out=str(tmp_path / "run"),
                         progress_bar=False)
    with pytest.raises(spikemap.InvalidParameterError, match="checkpoint_every_s"):
        train(config, checkpoint_dir=tmp_path / "ckpt", checkpoint_every_s=every)
    assert not (tmp_path / "run").exists() and not (tmp_path / "ckpt").exists()
    # The command too (it locks the checkpoint folder, after the checks).
    from spikemap.cli import main

    assert main(["train", "--mapper", "none", "--steps", "64", "--n-steps", "32", "--no-progress",
                 "--out", str(tmp_path / "run"), "--checkpoint-dir", str(tmp_path / "ckpt"),
                 "--checkpoint-every", str(every)]) == 2
    assert not (tmp_path / "run").exists() and not (tmp_path / "ckpt").exists()


# -- killed processes --------------------------------------------------------------------------


def wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 300) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    assert path.exists(), "no checkpoint appeared"


TRAIN_ARGS = ["--mapper", "vsa", "--steps", "384", "--n-steps", "64", "--n-epochs", "1",
              "--no-progress"]


@pytest.mark.slow
def test_cli_train_killed_goes_on_from_its_checkpoint(tmp_path) -> None:
    ckpt = tmp_path / "ckpt"
    cmd = [sys.executable, "-m", "spikemap", "train", *TRAIN_ARGS, "--checkpoint-dir", str(ckpt),
           "--checkpoint-every", "0"]
    proc = subprocess.Popen([*cmd, "--out", str(tmp_path / "killed")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(ckpt / CHECKPOINT_FILE, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    subprocess.run([*cmd, "--out", str(tmp_path / "resumed")], check=True,
                   stdout=subprocess.DEVNULL)
    subprocess.run([sys.executable, "-m", "spikemap", "train", *TRAIN_ARGS,
                    "--out", str(tmp_path / "whole")], check=True, stdout=subprocess.DEVNULL)
    summary = json.loads((tmp_path / "resumed" / "config.json").read_text())
    assert summary["resumed_at_timesteps"] and summary["timesteps"] == 384
    # The finished run's checkpoint is gone: the same command trains anew.
    assert not (ckpt / CHECKPOINT_FILE).exists()
    config = TrainConfig(mapper="vsa")
    assert episodes(tmp_path / "resumed", config) == episodes(tmp_path / "whole", config)
    assert same_parameters(parameters(tmp_path / "whole"), parameters(tmp_path / "resumed"))


@pytest.mark.slow
def test_a_killed_sweep_goes_on_from_the_checkpoint_and_then_drops_it(tmp_path) -> None:
    from test_experiments import descendants, ended, tiny, write_protocol

    from spikemap.experiments.executors import LocalExecutor
    from spikemap.experiments.protocol import load_protocol
    from spikemap.experiments.sweep import sweep

    data = tiny()
    # 16 rollouts: the first checkpoint comes after one, and the kill must
    # land before training ends even when the polling test is slow to wake
    # on a loaded machine (with 6 rollouts it sometimes did not).
    data["experiment"][0]["steps"] = 1024
    proto = write_protocol(tmp_path / "p.toml", data)
    run = load_protocol(proto).runs()[0].path
    whole = tmp_path / "whole"
    # A kill that lands after training ended (the test woke late on a
    # loaded machine, or the worker finished before its watchdog ended it)
    # leaves a kept trained run beside or instead of a training checkpoint,
    # and the sweep rightly goes on from the trained run; such an attempt
    # tests nothing here, so it is repeated.
    for attempt in range(3):
        out = tmp_path / f"runs{attempt}"
        proc = subprocess.Popen([sys.executable, "-m", "spikemap", "sweep", str(proto), "--out",
                                 str(out), "--jobs", "1", "--no-progress", "--checkpoint-every",
                                 "0"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for(out / ".checkpoints" / run / CHECKPOINT_FILE, proc)
        helpers = descendants(proc.pid)  # the fork server and the training worker
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        # The worker trains on until its watchdog sees the sweep gone: what
        # it leaves is only known once it has ended.
        assert ended(helpers)
        assert not (out / run / "result.json").exists()
        kept = out / ".checkpoints" / run
        progress = checkpoint_progress(kept)
        if ((kept / CHECKPOINT_FILE).exists() and not (kept / TRAINED_DIR).exists()
                and progress is not None and progress["timesteps"] < progress["total_timesteps"]):
            break
    else:
        pytest.fail("three kills in a row landed after training had ended")
    log: list[str] = []
    counts = sweep(load_protocol(proto), out, LocalExecutor(jobs=1), progress=False,
                   log=log.append, checkpoint_every_s=0.0)
    assert counts["ran"] == 1
    assert any(line.startswith(f"{run} goes on from its checkpoint: ") and "of 1,024 steps" in line
               for line in log), log
    assert not (out / ".checkpoints" / run).exists()
    sweep(load_protocol(proto), whole, LocalExecutor(jobs=1), progress=False,
          log=lambda _: None, checkpoint_every_s=None)
    resumed = json.loads((out / run / "result.json").read_text())
    assert resumed["train"]["resumed_at_timesteps"]
    once = json.loads((whole / run / "result.json").read_text())
    assert once["train"]["resumed_at_timesteps"] == []
    config = TrainConfig()
    assert episodes(out / run, config) == episodes(whole / run, config)
    assert resumed["evaluations"][0]["rewards"] == once["evaluations"][0]["rewards"]


def test_a_checkpoint_folder_s_other_files_survive_the_run(tmp_path) -> None:
    # `--checkpoint-dir DIR` may be a folder of the user's: only spikemap's
    # own files go once the run is written, even a `trained/` of theirs stays.
    from spikemap import cli

    ckpt = tmp_path / "ckpt"
    (ckpt / "trained").mkdir(parents=True)
    (ckpt / "trained" / "mine.txt").write_text("keep")
    (ckpt / "notes.txt").write_text("keep too")
    rc = cli.main(["train", "--mapper", "none", "--steps", "64", "--n-steps", "32",
                   "--n-epochs", "1", "--out", str(tmp_path / "run"), "--no-progress",
                   "--checkpoint-dir", str(ckpt), "--checkpoint-every", "0"])
    assert rc == 0 and (tmp_path / "run" / "config.json").exists()
    assert (ckpt / "trained" / "mine.txt").read_text() == "keep"
    assert (ckpt / "notes.txt").read_text() == "keep too"


def test_discarding_a_kept_trained_run_removes_only_its_listed_files(tmp_path) -> None:
    from spikemap.checkpoints import TRAINED_DIR, TRAINED_FILE, discard_checkpoint

    kept = tmp_path / TRAINED_DIR
    (kept / "sub").mkdir(parents=True)
    (kept / "model.zip").write_bytes(b"m")
    (kept / "sub" / "a.csv").write_text("a")
    (kept / "foreign.txt").write_text("f")
    (kept / TRAINED_FILE).write_text(json.dumps({"files": ["model.zip", "sub/a.csv"]}))
    discard_checkpoint(tmp_path)
    assert sorted(p.name for p in kept.rglob("*")) == ["foreign.txt"]
    (kept / "foreign.txt").unlink()
    (kept / TRAINED_FILE).write_text(json.dumps({"files": []}))
    discard_checkpoint(tmp_path)
    assert not tmp_path.exists()


@pytest.mark.parametrize("content", ["{}", '{"timesteps": 5}', '{"timesteps": "5", "total_timesteps": 9, '
                                     '"wall_seconds": 1}', '{"evaluations_done": 1, "timesteps": 3}',
                                     "[]", "garbage"])
def test_a_malformed_progress_file_reads_as_no_progress(tmp_path, content) -> None:
    from spikemap.checkpoints import PROGRESS_FILE, checkpoint_progress

    (tmp_path / PROGRESS_FILE).write_text(content)
    assert checkpoint_progress(tmp_path) is None
    (tmp_path / PROGRESS_FILE).write_text(
        '{"timesteps": 5, "total_timesteps": 9, "wall_seconds": 1.5, "stage": 0}')
    assert checkpoint_progress(tmp_path)["timesteps"] == 5
