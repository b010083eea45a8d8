"""The paper's policy network, PPO smoke runs per mapper, evaluation and the CLI."""

import json
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import spikemap
from spikemap import cli
from spikemap.evaluation import evaluate
from spikemap.rl import PaperCnn, TrainConfig, make_env, paper_policy_kwargs, train


@pytest.mark.parametrize("n, maps", [(20, (9, 4)), (30, (14, 7)), (40, (19, 9))])
def test_paper_cnn_shapes_follow_the_strided_convolutions(n, maps):
    net = PaperCnn(gym.spaces.Box(0, 1, (1, n, n), dtype=np.float32))
    convs = [m for m in net.cnn if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (8, (3, 3), (2, 2)),
        (16, (2, 2), (2, 2)),
    ]
    assert net.linear[0].in_features == 16 * maps[1] ** 2
    x = torch.rand(3, 1, n, n)
    y = net(x)
    assert y.shape == (3, 256) and (y >= 0).all()
    with pytest.raises(ValueError):
        PaperCnn(gym.spaces.Box(0, 1, (1, 5, 5), dtype=np.float32))


@pytest.mark.parametrize("padding, blind", [(0, 3), (1, 0)])
def test_unpadded_cnn_cannot_see_the_last_three_rows_and_padding_fixes_it(padding, blind):
    from spikemap.rl import cnn_blind_cells

    assert cnn_blind_cells(20, padding) == blind
    torch.manual_seed(0)
    net = PaperCnn(gym.spaces.Box(0, 1, (1, 20, 20), dtype=np.float32), padding=padding)
    base = torch.zeros(1, 1, 20, 20)
    with torch.no_grad():
        ref = net(base)
        for i in range(20):
            moved = base.clone()
            moved[0, 0, i, 10] = 1.0  # e.g. the agent in row i
            seen = not torch.equal(net(moved), ref)
            assert seen == (i < 20 - blind), f"row {i}"


def test_learning_knobs_reach_ppo_and_the_env(tmp_path):
    cfg = TrainConfig(mapper="none", steps=64, n_steps=64, n_epochs=1, out=str(tmp_path),
                      progress_bar=False, cnn_padding=1, normalize_reward=True,
                      ppo_kwargs={"ent_coef": 0.02}, env_kwargs={"max_steps": 7})
    assert make_env(cfg).unwrapped.max_steps == 7
    train(cfg)
    from stable_baselines3 import PPO

    model = PPO.load(tmp_path / "model.zip", device="cpu")
    assert model.ent_coef == 0.02
    assert model.policy.features_extractor.cnn[0].padding == (1, 1)
    for bad in [dict(cnn_padding=2), dict(ppo_kwargs={"gamma": 0.9})]:
        with pytest.raises(spikemap.InvalidParameterError):
            TrainConfig(**bad).validate()


def test_policy_has_four_hidden_relu_layers_of_64_per_head(tmp_path):
    from stable_baselines3 import PPO

    env = make_env(TrainConfig(mapper="none"))
    model = PPO("CnnPolicy", env, policy_kwargs=paper_policy_kwargs(), device="cpu", n_steps=64)
    mlp = model.policy.mlp_extractor
    for head in (mlp.policy_net, mlp.value_net):
        linears = [m for m in head if isinstance(m, torch.nn.Linear)]
        assert [(m.in_features, m.out_features) for m in linears] == [(256, 64)] + [(64, 64)] * 3
        assert sum(isinstance(m, torch.nn.ReLU) for m in head) == 4
    assert model.policy.normalize_images is False


def test_bad_configs_are_rejected():
    for bad in [dict(mapper="octomap"), dict(gamma=1.5), dict(steps=0), dict(env="atari"),
                dict(batch_size=1), dict(n_steps=1, n_envs=1)]:
        with pytest.raises(spikemap.InvalidParameterError):
            TrainConfig(**bad).validate()
    # Values that would pass here and fail after the run folder is made:
    # numpy's 32-bit seeds, the CNN's smallest input, OpenMP's thread limit.
    from spikemap.rl import CNN_MIN_SIDE, MAX_THREADS

    for bad, message in [(dict(seed=2**32), "seed must be <= 4294967295"),
                         (dict(seed=2**32 - 1, n_envs=2), "seed + n_envs - 1 must be <="),
                         (dict(size=CNN_MIN_SIDE - 1, mapper="none"), "size must be at least 6"),
                         (dict(size=CNN_MIN_SIDE - 2, mapper="vsa"), "size must be at least 6"),
                         (dict(ogm_shape=(3, 3), mapper="vsa"), "ogm_shape must be at least 6"),
                         (dict(torch_threads=MAX_THREADS + 1), f"torch_threads must be <= {MAX_THREADS}"),
                         (dict(mapper_threads=10**8), f"mapper_threads must be <= {MAX_THREADS}")]:
        with pytest.raises(spikemap.InvalidParameterError, match=re.escape(message)):
            TrainConfig(**bad).validate()
    TrainConfig(size=CNN_MIN_SIDE, mapper="none", seed=2**32 - 1).validate()
    # What SB3 accepts stays accepted: one step per env over two envs, and
    # batches of one without advantage normalisation.
    TrainConfig(n_steps=1, n_envs=2).validate()
    TrainConfig(batch_size=1, ppo_kwargs={"normalize_advantage": False}).validate()


@pytest.mark.parametrize("field, value, message", [
    ("steps", 1000.5, "steps must be an integer, got 1000.5"),
    ("seed", float("nan"), "seed must be an integer"),
    ("seed", None, "seed must be an integer, got None"),
    ("n_envs", True, "n_envs must be an integer, got True"),
    ("level", 1.5, "level must be an integer"),
    ("gamma", "0.99", "gamma must be a finite number"),
    ("lr", float("inf"), "lr must be a finite number"),
    ("normalize_reward", "false", "normalize_reward must be true or false"),
    ("mapper_kwargs", [("dim", 64)], "mapper_kwargs must be a dict"),
    ("ogm_shape", (20,), "ogm_shape must be two integers"),
    ("ogm_shape", (20, 2.5), "ogm_shape must be two integers, got (20, 2.5)"),
    ("out", 7, "out must be a path"),
])
def test_config_values_of_the_wrong_type_are_refused_not_converted(field, value, message):
    # Converted, 1000.5 steps would train 1000, "false" would be true and a
    # NaN seed a TypeError deep inside numpy.
    with pytest.raises(spikemap.WrongTypeError, match=re.escape(message)) as err:
        TrainConfig(**{field: value}).validate()
    # Caught as bad input and as Python's wrong-type error alike.
    assert isinstance(err.value, spikemap.InvalidParameterError) and isinstance(err.value, TypeError)
    # numpy's scalars are what arrays hand out: they stay accepted, stored
    # as Python's own (JSON and stable-baselines3 take no numpy scalars).
    config = TrainConfig(steps=np.int64(512), gamma=np.float32(0.99), lr=np.float32(3e-4),
                         seed=np.int64(1), normalize_reward=np.bool_(False),
                         ogm_shape=np.array([20, 20]))
    config.validate()
    assert [type(v) for v in (config.steps, config.gamma, config.lr, config.seed,
                              config.normalize_reward)] == [int, float, float, int, bool]
    assert config.ogm_shape == (20, 20) and type(config.ogm_shape[0]) is int


def test_numpy_settings_train_and_write_the_run(tmp_path):
    out = tmp_path / "run"
    summary = train(TrainConfig(mapper="none", steps=np.int64(64), n_steps=np.int64(32),
                                n_epochs=np.int64(1), lr=np.float32(3e-4), seed=np.int64(2),
                                out=str(out), progress_bar=False))
    assert summary["timesteps"] == 64
    assert json.loads((out / "config.json").read_text())["config"]["seed"] == 2


def available(mapper):
    return mapper == "none" or mapper in spikemap.MAPPERS


SMOKE_MAPPERS = [
    pytest.param(m, marks=pytest.mark.skipif(not available(m), reason=f"no {m} mapper in this build"))
    for m in ("none", "vsa", "bhm", "spiking")
]


@pytest.mark.slow
@pytest.mark.parametrize("mapper", SMOKE_MAPPERS)
def test_ppo_smoke_run_writes_the_run_folder_and_evaluates(tmp_path, mapper):
    out = tmp_path / mapper
    steps = 2048
    # The spiking mapper runs its network every step: a small one keeps the
    # smoke run short (the default D 4096 costs about a second a step here).
    small = dict(dim=128, steps_per_cycle=8, readout_cycles=1) if mapper == "spiking" else {}
    summary = train(
        TrainConfig(mapper=mapper, steps=steps, n_steps=512, n_epochs=2, out=str(out),
                    progress_bar=False, mapper_kwargs=small)
    )
    assert summary["timesteps"] == steps
    saved = json.loads((out / "config.json").read_text())
    assert saved["config"]["mapper"] == mapper and saved["config"]["steps"] == steps
    # The code's commit, where the package is a git checkout (as here and in CI).
    commit = saved["versions"]["spikemap_commit"]
    if (Path(spikemap.__file__).parents[2] / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", commit), commit
    if mapper == "none":
        assert saved["ogm_mean_latency_s"] is None
    else:
        assert saved["ogm_mean_latency_s"] > 0 and saved["ogm_updates"] >= steps
        assert saved["ogm_memory_bytes"] > 0
    assert (out / "model.zip").exists()
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    rows = (out / "monitor.csv").read_text().splitlines()
    assert rows[1] == "r,l,t"
    lengths = [int(r.split(",")[1]) for r in rows[2:]]
    assert len(lengths) == saved["episodes"] >= 1 and sum(lengths) <= steps

    result = evaluate(out, 3, seed=1000)
    assert result["seeds"] == [1000, 1001, 1002] and result["unit"] == "layouts"
    assert result["mean_reward"] == pytest.approx(np.mean(result["rewards"]))
    assert result["std_reward"] == pytest.approx(np.std(result["rewards"]))
    assert result["file"] == "eval-l1-det-s1000x3.json"
    assert json.loads((out / result["file"]).read_text()) == result
    # Evaluation is reproducible (same layouts, deterministic policy), and a
    # second evaluation writes its own file instead of overwriting the first.
    again = evaluate(out, 3, seed=1000)
    assert again["rewards"] == result["rewards"] and again["file"] == "eval-l1-det-s1000x3-2.json"
    assert json.loads((out / result["file"]).read_text()) == result


@pytest.mark.slow
def test_cli_train_then_evaluate(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["train", "--mapper", "none", "--steps", "256", "--n-steps", "128",
                   "--n-epochs", "1", "--seed", "3", "--out", str(out), "--no-progress"])
    assert rc == 0 and (out / "model.zip").exists()
    rc = cli.main(["evaluate", "--run", str(out), "--layouts", "2", "--seed", "1000", "--json"])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    printed = json.loads(lines[-1])
    assert printed == json.loads((out / printed["file"]).read_text())
    # One progress line per layout.
    assert sum(line.startswith("layout ") for line in lines) == 2
    # Seeds overlapping the training seed are refused with status 2.
    assert cli.main(["evaluate", "--run", str(out), "--layouts", "5", "--seed", "0"]) == 2
    assert cli.main(["evaluate", "--run", str(tmp_path / "missing")]) == 2


def test_python_dash_m_spikemap_lists_the_subcommands():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "spikemap", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "train" in out and "evaluate" in out
    bad = subprocess.run([sys.executable, "-m", "spikemap", "train", "--mapper", "octomap"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr


@pytest.mark.slow
def test_training_is_reproducible_for_a_seed(tmp_path):
    from stable_baselines3 import PPO

    def run(name, seed):
        out = tmp_path / name
        train(TrainConfig(mapper="none", steps=256, n_steps=128, n_epochs=1, seed=seed,
                          out=str(out), progress_bar=False))
        rewards = [row.split(",")[0] for row in (out / "monitor.csv").read_text().splitlines()[2:]]
        params = PPO.load(out / "model.zip", device="cpu").policy.parameters_to_vector()
        return rewards, params

    a, b, c = run("a", 5), run("b", 5), run("c", 6)
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_episode_endings_name_the_rule_that_ended_the_episode():
    from spikemap.rl import episode_ending

    env = make_env(TrainConfig(mapper="none"))
    layout = np.zeros((20, 20), dtype=np.uint8)
    layout[1, 0] = 1
    env.reset(options={"layout": layout})
    _, _, terminated, _, info = env.step(0)  # into the obstacle at (1, 0)
    assert episode_ending(terminated, info) == "collision"
    env.reset(options={"layout": layout})
    _, _, terminated, _, info = env.step(3)  # y = -1
    assert episode_ending(terminated, info) == "off_map"
    assert episode_ending(True, {"collision": False, "out_of_bounds": False}) == "goal"
    assert episode_ending(False, {"collision": False, "out_of_bounds": False}) == "truncated"


def test_training_into_a_finished_run_is_refused_and_leaves_it_whole(tmp_path):
    out = tmp_path / "run"
    config = TrainConfig(mapper="none", steps=64, n_steps=32, n_epochs=1, out=str(out),
                         progress_bar=False)
    train(config)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(spikemap.InvalidParameterError, match="holds a finished run"):
        train(TrainConfig(**{**config.__dict__, "seed": 5}))
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    # A folder without a finished run (new, or a killed run's) is trained into.
    (tmp_path / "empty").mkdir()
    assert train(TrainConfig(**{**config.__dict__, "out": str(tmp_path / "empty")}))["timesteps"] == 64
