"""Learning quality on MarsExplorer: PPO's eval reward on unseen layouts.

For each learning config (see :data:`CONFIGS`), mapper and seed it trains
PPO (``spikemap.rl.train``) and evaluates the deterministic policy on the
25 unseen layouts (reset seeds 1000..1024, ``spikemap.evaluation.evaluate``). Every
run lives in its own folder ``OUT/<config>/<mapper>/s<seed>/``; a run whose
``eval.json`` exists is skipped, so an interrupted sweep resumes where it
stopped. ``report`` adds the random-valid-walk and uniform-random baselines
on the same layouts, a Markdown table (``OUT/summary.md``, also printed),
``OUT/summary.json`` and learning curves (``OUT/curves.png``: training
episode reward, rolling mean over 50 episodes, mean over seeds).

``auc`` measures how well each observation ranks the obstacles next to the
agent: ROC AUC of the observation value over the in-map cells of the 3 x 3
and 5 x 5 neighbourhood (agent cell excluded), along random valid walks on
the eval layouts.

    .venv/bin/python benches/learning.py run --configs paper,tuned --mappers none,vsa,bhm \\
        --seeds 0,1,2 --steps 100000 --out results/learning
    .venv/bin/python benches/learning.py report --out results/learning
    .venv/bin/python benches/learning.py auc
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import warnings
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from spikemap.experiments.protocol import PAPER_GAMMAS, PAPER_LRS

#: Learning configs: overrides of :class:`spikemap.rl.TrainConfig`.
#: ``paper`` is the paper's stated protocol (SB3 PPO defaults, the paper's
#: CNN without padding, gamma 0.99, lr 3e-4); the others change one thing
#: at a time, and ``tuned`` combines those that helped.
CONFIGS: dict[str, dict[str, Any]] = {
    "paper": {},
    # The env's random mode (2 x 2 blocks, about 10%) instead of the level's grid.
    "random_layout": {"env_kwargs": {"layout": "random", "block_size": [2, 2]}},
    "pad": {"cnn_padding": 1},
    "ent": {"ppo_kwargs": {"ent_coef": 0.01}},
    "normrew": {"normalize_reward": True},
    "nsteps512": {"n_steps": 512},
    # VSA-OGM with length scale 1: ranks the obstacles next to the agent
    # better than the paper's 3 (see ``auc``); only meaningful with mapper vsa.
    "vsa_ls1": {"mapper_kwargs": {"length_scale": 1.0}},
    "tuned": {"cnn_padding": 1, "normalize_reward": True, "ppo_kwargs": {"ent_coef": 0.01}},
    # The paper's protocol on 8 vectorised envs (rollouts of 8 x 256 steps,
    # the same 2048 per update): do the curves match one env's?
    "n8": {"n_envs": 8},
}


def paper_config_name(gamma: float, lr: float) -> str:
    """Name of the paper's (gamma, lr) config, as ``spikemap sweep`` names runs.

    >>> paper_config_name(0.95, 3e-4)
    'g0.95-lr3.00e-04'
    """
    return f"g{gamma:g}-lr{lr:.2e}"


# The paper's nine configs (its gammas x lrs, from the sweep protocol), each
# otherwise the paper's protocol; ``paper`` is the one that is SB3's default.
CONFIGS.update(
    {paper_config_name(g, lr): {"gamma": g, "lr": lr} for g in PAPER_GAMMAS for lr in PAPER_LRS}
)

#: The eval layouts: reset seeds EVAL_SEED .. EVAL_SEED + EVAL_LAYOUTS - 1.
EVAL_SEED = 1000
EVAL_LAYOUTS = 25

def baseline_episode(
    env: Any, seed: int, policy: Callable[[Any, np.random.Generator], int]
) -> tuple[float, dict[str, Any]]:
    """Total reward and last info of one episode of ``policy`` (``(env, rng)
    -> action``) on the layout of reset seed ``seed``."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    total, done = 0.0, False
    info: dict[str, Any] = {}
    while not done:
        _, reward, terminated, truncated, info = env.step(policy(env, rng))
        total += float(reward)
        done = terminated or truncated
    return total, info


def baselines(level: int = 1) -> dict[str, dict[str, float]]:
    """Mean and std reward of the random valid walk and of uniform random
    actions on the eval layouts."""
    from spikemap.envs.mars import MarsExplorerEnv

    env = MarsExplorerEnv(level=level)
    policies = {
        "random valid walk": lambda e, rng: int(rng.choice(e.unwrapped.valid_actions())),
        "uniform random": lambda e, rng: int(rng.integers(4)),
    }
    out = {}
    for name, policy in policies.items():
        rewards = [
            baseline_episode(env, s, policy)[0]
            for s in range(EVAL_SEED, EVAL_SEED + EVAL_LAYOUTS)
        ]
        out[name] = {"mean_reward": float(np.mean(rewards)), "std_reward": float(np.std(rewards))}
    return out


def run_dir(out: Path, config: str, mapper: str, seed: int) -> Path:
    return out / config / mapper / f"s{seed}"


def run_one(out: Path, config: str, mapper: str, seed: int, steps: int, level: int) -> dict:
    """Trains and evaluates one run unless its ``eval.json`` exists."""
    from spikemap.evaluation import evaluate
    from spikemap.rl import TrainConfig, train

    folder = run_dir(out, config, mapper, seed)
    done = folder / "eval.json"
    if done.exists():
        return json.loads(done.read_text())
    overrides = json.loads(json.dumps(CONFIGS[config]))  # deep copy
    train(
        TrainConfig(mapper=mapper, level=level, seed=seed, steps=steps, out=str(folder),
                    progress_bar=False, **overrides)
    )
    result = evaluate(folder, episodes=EVAL_LAYOUTS, seed=EVAL_SEED)
    # The bench's own summary of the run (its marker of a finished run).
    done.write_text(json.dumps(result, indent=2))
    return result


def _monitor_rewards(folder: Path) -> Optional[np.ndarray]:
    path = folder / "monitor.csv"
    if not path.exists():
        return None
    data = np.genfromtxt(path, delimiter=",", skip_header=2, usecols=(0, 1))
    data = np.atleast_2d(data)
    return data  # columns: episode reward, episode length


def rollout_curve_mean(mon: np.ndarray, n_steps: int, window: int = 100) -> float:
    """Mean over PPO's rollouts of SB3's logged ``ep_rew_mean`` (the mean
    reward of the last ``window`` finished episodes at the end of each
    rollout of ``n_steps`` env steps): the average height of the training
    curve TensorBoard shows. ``mon`` holds (episode reward, episode length)
    rows in the order the episodes ended.

    >>> mon = np.array([[1.0, 2], [3.0, 2], [5.0, 4]])
    >>> rollout_curve_mean(mon, n_steps=4, window=2)  # (1 + 3) / 2, then (3 + 5) / 2
    3.0
    """
    ends = np.cumsum(mon[:, 1])
    heights = []
    for boundary in range(n_steps, int(ends[-1]) + 1, n_steps):
        done = int(np.searchsorted(ends, boundary, side="right"))
        if done:
            heights.append(float(np.mean(mon[max(0, done - window):done, 0])))
    return float(np.mean(heights)) if heights else float("nan")


def report(out: Path, level: int = 1) -> str:
    """Summary table of every finished run under ``out`` plus the
    baselines; writes ``summary.md``, ``summary.json`` and ``curves.png``."""
    from spikemap._core import mars_level_size
    from spikemap.rl import INVALID_ENDINGS, cnn_blind_cells

    rows = []
    curves: dict[str, list[np.ndarray]] = {}
    for cfg_dir in sorted(p for p in out.iterdir() if p.is_dir()):
        for mapper_dir in sorted(p for p in cfg_dir.iterdir() if p.is_dir()):
            evals, steps, last100, wall, curve, every = [], None, [], [], [], []
            for run in sorted(mapper_dir.glob("s*")):
                ev = run / "eval.json"
                if not ev.exists():
                    continue
                result = json.loads(ev.read_text())
                summary = json.loads((run / "config.json").read_text())
                steps = summary["config"]["steps"]
                evals.append(result)
                if summary.get("mean_last_100_episode_reward") is not None:
                    last100.append(summary["mean_last_100_episode_reward"])
                wall.append(summary["train_seconds"])
                mon = _monitor_rewards(run)
                if mon is not None and len(mon) > 0:
                    # Env steps per rollout, over all of the run's envs.
                    rollout = (summary.get("n_steps") or summary["config"]["n_steps"]) * int(
                        summary["config"].get("n_envs") or 1)
                    curve.append(rollout_curve_mean(mon, rollout))
                    every.append(float(np.mean(mon[:, 0])))
                    curves.setdefault(f"{cfg_dir.name}/{mapper_dir.name}", []).append(mon)
            if not evals:
                continue
            means = [e["mean_reward"] for e in evals]
            endings = [x for e in evals for x in e.get("endings", [])]
            cells = [c for e in evals for c in e.get("end_cells", [])]
            # First row/column the unpadded CNN cannot see.
            band = mars_level_size(level) - cnn_blind_cells(mars_level_size(level))
            lengths = [x for e in evals for x in e.get("episode_steps", e.get("lengths", []))]
            rows.append({
                "config": cfg_dir.name,
                "mapper": mapper_dir.name,
                "steps": steps,
                "seeds": len(evals),
                "mean_reward": float(np.mean(means)),
                "seed_std": float(np.std(means, ddof=1)) if len(means) > 1 else 0.0,
                "per_seed": means,
                "best_seed": float(np.max(means)),
                "coverage": float(np.mean([c for e in evals for c in e["coverage"]])),
                "invalid_fraction": (sum(x in INVALID_ENDINGS for x in endings) / len(endings))
                if endings else None,
                "off_map_fraction": (endings.count("off_map") / len(endings)) if endings else None,
                "end_in_blind_band_fraction": (
                    sum(max(c) >= band for c in cells) / len(cells)) if cells else None,
                "goal_fraction": (endings.count("goal") / len(endings)) if endings else None,
                "truncated_fraction": (endings.count("truncated") / len(endings))
                if endings else None,
                "mean_length": float(np.mean(lengths)) if lengths else None,
                # Three readings of the stochastic policy's training reward:
                # the paper's Table II ("training results") does not say
                # which average it reports.
                "train_last_100": float(np.mean(last100)) if last100 else None,
                "train_all_episodes": float(np.mean(every)) if every else None,
                "train_curve_mean": float(np.mean(curve)) if curve else None,
                "train_seconds": float(np.mean(wall)),
            })
    base = baselines(level)
    lines = [
        "| config | mapper | steps | seeds | eval reward (mean over seeds +- sd, n - 1) | per seed "
        "| coverage | ends invalid (off map) | ends where the unpadded CNN is blind "
        "| reaches 95% | truncated (step limit) | length | training reward: all episodes / rollout ep_rew_mean averaged / last 100 "
        "| train wall s/run |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        inv = "" if r["invalid_fraction"] is None else (
            f"{100 * r['invalid_fraction']:.0f}% ({100 * r['off_map_fraction']:.0f}%)")
        blind = ("" if r["end_in_blind_band_fraction"] is None
                 else f"{100 * r['end_in_blind_band_fraction']:.0f}%")
        goal = "" if r["goal_fraction"] is None else f"{100 * r['goal_fraction']:.0f}%"
        trunc = ("" if r["truncated_fraction"] is None
                 else f"{100 * r['truncated_fraction']:.0f}%")
        length = "" if r["mean_length"] is None else f"{r['mean_length']:.0f}"
        per_seed = ", ".join(f"{m:.1f}" for m in r["per_seed"])
        last = " / ".join(
            "-" if r[k] is None else f"{r[k]:.1f}"
            for k in ("train_all_episodes", "train_curve_mean", "train_last_100"))
        lines.append(
            f"| {r['config']} | {r['mapper']} | {r['steps']} | {r['seeds']} | "
            f"{r['mean_reward']:.1f} +- {r['seed_std']:.1f} | {per_seed} | "
            f"{100 * r['coverage']:.0f}% | {inv} | {blind} | {goal} | {trunc} | {length} | {last} "
            f"| {r['train_seconds']:.0f} |"
        )
    for name, b in base.items():
        lines.append(
            f"| {name} | - | - | - | {b['mean_reward']:.1f} (+- {b['std_reward']:.1f} over layouts) "
            f"| | | | | | | | | |"
        )
    table = "\n".join(lines)
    (out / "summary.md").write_text(table + "\n")
    (out / "summary.json").write_text(json.dumps({"runs": rows, "baselines": base}, indent=2))
    if curves:
        _plot_curves(curves, out / "curves.png")
    return table


def _plot_curves(curves: dict[str, list[np.ndarray]], path: Path, window: int = 50) -> None:
    """One panel per mapper, one line per config (mean over its seeds of
    the rolling mean of ``window`` training episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mappers = sorted({name.split("/")[1] for name in curves})
    # One colour per config in every panel.
    configs = sorted({name.split("/")[0] for name in curves})
    colour = {c: plt.get_cmap("tab10")(i % 10) for i, c in enumerate(configs)}
    fig, axes = plt.subplots(1, len(mappers), figsize=(5.5 * len(mappers), 4.5), sharey=True,
                             squeeze=False)
    for ax, mapper in zip(axes[0], mappers):
        for name, runs in sorted(curves.items()):
            config, run_mapper = name.split("/")
            if run_mapper != mapper:
                continue
            grid = None
            ys = []
            for mon in runs:
                x = np.cumsum(mon[:, 1])
                y = (np.convolve(mon[:, 0], np.ones(window) / window, mode="valid")
                     if len(mon) >= window else mon[:, 0])
                x = x[len(x) - len(y):]
                grid = np.linspace(0, x[-1], 200) if grid is None else grid
                ys.append(np.interp(grid, x, y, left=np.nan))
            with warnings.catch_warnings():  # grid points before any seed's first window
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(ys, axis=0)
            ax.plot(grid, mean, color=colour[config], label=f"{config} ({len(runs)} seeds)")
        ax.set_title(f"mapper {mapper}")
        ax.set_xlabel("environment steps")
        ax.axhline(117.0, color="grey", ls="--", lw=0.8)
        ax.text(0, 119, "paper level 1 (BHM 117.0)", color="grey", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"training episode reward (rolling mean of {window})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """ROC AUC of ``scores`` for binary ``labels`` (ties count half)."""
    labels = labels.astype(bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    # Average ranks (1-based), ties sharing the mean of their positions.
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    ranks = (ends - (counts - 1) / 2.0)[inverse]
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def neighbourhood_auc(mapper: str, radii: tuple[int, ...] = (1, 2), level: int = 1,
                      layouts: int = 10, **mapper_kwargs: Any
                      ) -> tuple[list[float], dict[str, float]]:
    """ROC AUC of the observation over the ``(2 r + 1)^2`` cells around the
    agent (in the map, agent cell excluded) for obstacle vs free, one per
    radius ``r``, along a random valid walk of 100 steps on each of the
    first ``layouts`` eval layouts, and the mean observation value of the
    unexplored, explored-free and explored-obstacle cells (agent cell
    excluded). ``mapper="none"`` scores the env's own observation (unseen
    obstacles score 0, as unknown cells)."""
    from spikemap.envs.mars import MarsExplorerEnv
    from spikemap.wrappers import OccupancyGridObservation

    env: Any = MarsExplorerEnv(level=level, max_steps=100)
    if mapper != "none":
        env = OccupancyGridObservation(env, mapper, **mapper_kwargs)
    # Mean observation value of the unexplored, explored-free and
    # explored-obstacle cells (explored as the plain env has it).
    sums = {"unknown": [0.0, 0], "free": [0.0, 0], "obstacle": [0.0, 0]}
    scores: dict[int, list[float]] = {r: [] for r in radii}
    labels: dict[int, list[int]] = {r: [] for r in radii}
    for s in range(EVAL_SEED, EVAL_SEED + layouts):
        rng = np.random.default_rng(s)
        obs, _ = env.reset(seed=s)
        blocked = env.unwrapped.obstacles()
        n = blocked.shape[0]
        done = False
        while not done:
            ix, iy = env.unwrapped.agent_cell()
            plain = env.unwrapped._core.observation()[0]
            grid = obs[0].copy()
            grid[ix, iy] = np.nan
            for key, mask in (("unknown", plain == 0.0), ("free", np.isclose(plain, 0.3)),
                              ("obstacle", plain == 1.0)):
                vals = grid[mask]
                vals = vals[~np.isnan(vals)]
                sums[key][0] += float(vals.sum())
                sums[key][1] += vals.size
            for r in radii:
                for dx in range(-r, r + 1):
                    for dy in range(-r, r + 1):
                        x, y = ix + dx, iy + dy
                        if (dx, dy) != (0, 0) and 0 <= x < n and 0 <= y < n:
                            scores[r].append(float(obs[0, x, y]))
                            labels[r].append(int(blocked[x, y]))
            valid = env.unwrapped.valid_actions()
            if len(valid) == 0:  # boxed in (dense levels): the walk ends here
                break
            obs, _, terminated, truncated, _ = env.step(int(rng.choice(valid)))
            done = terminated or truncated
    aucs = [roc_auc(np.asarray(scores[r]), np.asarray(labels[r])) for r in radii]
    return aucs, {k: v[0] / max(v[1], 1) for k, v in sums.items()}


#: Observations scored by ``auc``: (label, mapper, mapper keyword arguments).
AUC_OBSERVATIONS = [
    ("plain", "none", {}),
    ("vsa (paper: length scale 3)", "vsa", {}),
    ("vsa length scale 1", "vsa", {"length_scale": 1.0}),
    ("bhm (paper: gamma 6)", "bhm", {}),
]


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run", help="train + evaluate (skips finished runs)")
    p.add_argument("--configs", default="paper")
    p.add_argument("--mappers", default="none")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--level", type=int, default=1)
    p.add_argument("--out", default="results/learning")
    p = sub.add_parser("report", help="table + curves of finished runs")
    p.add_argument("--out", default="results/learning")
    p.add_argument("--level", type=int, default=1)
    p = sub.add_parser("auc", help="obstacle-ranking ROC AUC of each observation")
    p.add_argument("--layouts", type=int, default=10)
    p.add_argument("--level", type=int, default=1)
    args = parser.parse_args(argv)

    if args.cmd == "run":
        import torch

        torch.set_num_threads(1)
        out = Path(args.out)
        for cfg in args.configs.split(","):
            if cfg not in CONFIGS:
                parser.error(f"unknown config {cfg!r}; choose from {sorted(CONFIGS)}")
        for cfg in args.configs.split(","):
            for mapper in args.mappers.split(","):
                for seed in (int(s) for s in args.seeds.split(",")):
                    r = run_one(out, cfg, mapper, seed, args.steps, args.level)
                    print(f"{cfg} {mapper} s{seed}: eval {r['mean_reward']:.1f}, endings "
                          f"{dict(collections.Counter(r['endings']))}", flush=True)
        return 0
    if args.cmd == "report":
        print(report(Path(args.out), args.level))
        return 0
    print("| observation | AUC 3x3 | AUC 5x5 | mean obs: unexplored | free | obstacle |")
    print("|---|---|---|---|---|---|")
    for label, mapper, kwargs in AUC_OBSERVATIONS:
        (a3, a5), means = neighbourhood_auc(mapper, level=args.level, layouts=args.layouts, **kwargs)
        print(f"| {label} | {a3:.3f} | {a5:.3f} | {means['unknown']:.3f} | {means['free']:.3f} "
              f"| {means['obstacle']:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
