"""``spikemap report RUNS/ --out REPORT/``: tables, tests and figures of a
sweep, regenerated from its run folders alone.

``REPORT/report.md`` holds, per experiment:

* the training table (the paper's Table II for MarsExplorer, Table III for
  the race car): per mapper and level/track the mean training episode
  reward over configurations and seeds with its 95% confidence interval,
  the OGM latency per update (mean +- sd over all updates) and the mapper's
  memory;
* the evaluation (generalisation) table: mean reward on the unseen layouts
  or starts per mapper, evaluation target and policy, with 95% CIs, next to
  the random policy's (an experiment without random-policy runs of its own
  shows those of another experiment of its env evaluated the same way). The sweep evaluates the deterministic policy
  (``det``); an evaluation added later to a run folder by ``spikemap
  evaluate --run FOLDER`` (for example ``--stochastic``, policy ``stoch``)
  is read from its ``eval-*.json`` and reported beside it; an evaluation
  through another mapper than the training one (``spikemap evaluate
  --mapper spiking`` on a VSA run) is its own row, mapper ``vsa→spiking``
  (:func:`eval_mapper_label`);
* the claims: VSA vs BHM, spiking vs exact VSA (trained with each, and
  the same VSA policies observing the spiking maps), and each mapper vs none,
  per evaluation target (and policy) and over all targets: relative difference of the
  mean evaluation reward, its bootstrap 95% CI and a permutation test's p
  (:mod:`spikemap.experiments.stats`; the runs are the samples);
* figures (PNG): learning curves per mapper, generalisation bars, and the
  trajectory of the best run of each mapper over the ground truth next to
  its grid.

After the experiments, per env, the claims whose two mappers were trained
in different experiments (the spiking runs beside the exact ones), over the
evaluations both have on the same targets, episodes and seeds.

Also written: ``runs.csv`` and ``evaluations.csv`` (one row per run and per
evaluation), so other tools can start from the same numbers.

Example:
    >>> import tempfile
    >>> from spikemap.experiments.report import load_runs
    >>> runs, evals = load_runs(tempfile.mkdtemp())
    >>> len(runs), len(evals)
    (0, 0)
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from spikemap.experiments.figures import (
    bars_figure,
    learning_curves_figure,
    load_trajectory,
    save_trajectory_png,
)
from spikemap.experiments.protocol import RunSpec
from spikemap.experiments.stats import compare, mean_ci
from spikemap.experiments.store import RESULT, SWEEP_FILE, finished_runs
from spikemap.runfiles import RunFileError, check_folder, read_json, write_atomic

#: The comparisons the report tests: (A, B) reads "A against B".
CLAIMS = (("vsa", "bhm"), ("spiking", "vsa"), ("vsa→spiking", "vsa"), ("vsa", "none"),
          ("bhm", "none"), ("spiking", "none"))
#: Evaluation policies in tables, and what each means.
POLICY_ORDER = ("det", "stoch")
POLICY_WORDS = {
    "det": "the trained policy's most likely action (the protocol's evaluation)",
    "stoch": "actions sampled from the trained policy (`spikemap evaluate --stochastic`)",
}
#: Mapper order in tables and figures.
MAPPER_ORDER = ("none", "vsa", "spiking", "vsa→spiking", "bhm")
#: Points of a learning curve.
CURVE_POINTS = 20


def load_runs(root: Union[str, Path]) -> tuple[Any, Any]:
    """Two DataFrames from the finished runs under ``root``: ``runs`` (one
    row per run) and ``evals`` (one row per evaluation of a run)."""
    import pandas as pd

    rows, evals = [], []
    for result_file in (folder / RESULT for folder in finished_runs(root)):
        try:
            row, run_evals = _result_rows(result_file)
        except RunFileError:
            raise
        except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
            # Parses, but is not what a finished run writes (edited, or from
            # another version): named, not a traceback from inside pandas.
            raise RunFileError(
                f"{result_file} (or an eval-*.json beside it) lacks what a finished run holds "
                f"({type(exc).__name__}: {exc}): rerun the run or move its folder away"
            ) from None
        rows.append(row)
        evals += run_evals
    return pd.DataFrame(rows), pd.DataFrame(evals)


def _result_rows(result_file: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The ``runs`` row of one ``result.json`` and the ``evals`` rows of
    its evaluations."""
    evals: list[dict[str, Any]] = []
    r = read_json(result_file)
    spec, train = r["spec"], r.get("train") or {}
    row = {
        "path": r["path"], "folder": str(result_file.parent), "experiment": spec["experiment"],
        "env": spec["env"], "kind": spec["kind"],
        "target": RunSpec.from_dict(spec).target,
        "mapper": "random" if spec["kind"] == "random" else spec["mapper"],
        "gamma": spec["gamma"], "lr": spec["lr"], "seed": spec["seed"], "steps": spec["steps"],
        "n_envs": spec["n_envs"],
        "train_reward": train.get("mean_episode_reward"),
        "episodes": train.get("episodes"),
        "ogm_latency_s": train.get("ogm_mean_latency_s"),
        "ogm_latency_sd_s": train.get("ogm_latency_sd_s"),
        "ogm_updates": train.get("ogm_updates"),
        "ogm_memory_bytes": train.get("ogm_memory_bytes"),
        "train_seconds": train.get("train_seconds"),
        "steps_per_second": train.get("steps_per_second"),
        "wall_seconds": r.get("wall_seconds"),
    }
    for e in _run_evaluations(result_file.parent, r["evaluations"]):
        evals.append({
            **{k: row[k] for k in ("path", "folder", "experiment", "env", "kind", "target",
                                   "gamma", "lr", "seed")},
            "mapper": eval_mapper_label(row["mapper"], e.get("mapper")),
            "eval_target": e["target"], "unit": e["unit"], "policy": policy_of(e),
            "episodes": len(e["rewards"]),
            "eval_seed": (e.get("seeds") or [None])[0],
            "mean_reward": float(e["mean_reward"]), "std_reward": float(e["std_reward"]),
            "score": float(np.mean(e.get("coverage", e.get("laps", [math.nan])))),
            "trajectory": e.get("trajectory"), "file": e.get("file"),
        })
    return row, evals


def eval_mapper_label(trained: str, observed: Optional[str]) -> str:
    """The mapper column of an evaluation: the training mapper, or
    ``trained→observed`` when the policy observed another mapper's grids
    (``spikemap evaluate --mapper``), so the two never pool.

    Example:
        >>> eval_mapper_label("vsa", "spiking"), eval_mapper_label("vsa", None)
        ('vsa→spiking', 'vsa')
    """
    return trained if observed is None or observed == trained else f"{trained}→{observed}"


def policy_of(evaluation: dict[str, Any]) -> str:
    """How an evaluation chose its actions: ``"det"`` (the trained policy's
    most likely action, the protocol's evaluation), ``"stoch"`` (sampled from
    the trained policy) or ``"random"`` (uniform, the baseline)."""
    if evaluation.get("policy") == "random":
        return "random"
    return "det" if evaluation.get("deterministic", True) else "stoch"


def _run_evaluations(folder: Path, recorded: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The sweep's evaluations of a run, then every later one that
    ``spikemap evaluate --run`` wrote into its folder (``eval-*.json`` not
    named by ``result.json``), in file-name order."""
    seen = {e.get("file") for e in recorded}
    later = [read_json(p) for p in sorted(folder.glob("eval-*.json"))
             if p.name not in seen]
    return list(recorded) + later


def learning_curve(folder: Union[str, Path], points: int = CURVE_POINTS) -> Optional[Any]:
    """Mean episode reward in ``points`` equal bins of training steps (all
    stages in order; empty bins carry the previous value), or None without
    episodes. Returns ``(bin ends, values)``."""
    folder = Path(folder)
    path = folder / "config.json"
    config = read_json(path)
    timesteps = config.get("timesteps") if isinstance(config, dict) else None
    files = config.get("monitor_files") if isinstance(config, dict) else None
    files = files or ["monitor.csv"]
    if (isinstance(timesteps, bool) or not isinstance(timesteps, int)
            or not isinstance(files, list) or not all(isinstance(f, str) for f in files)):
        raise RunFileError(f"{path} holds no training summary (`timesteps`, `monitor_files`): "
                           "edited or damaged; restore it or remove the run folder")
    rewards, lengths = [], []
    for name in files:
        p = folder / name
        if not p.exists():
            continue
        for k, line in enumerate(p.read_text().splitlines()[2:], start=3):
            if line:
                try:
                    r, n = line.split(",")[:2]
                    rewards.append(float(r))
                    lengths.append(int(n))
                except ValueError:
                    raise RunFileError(
                        f"{p}, line {k}: {line[:80]!r} is not a monitor row (reward,length,time): "
                        "edited or damaged; restore it or remove the run folder") from None
    if not rewards:
        return None
    ends = np.cumsum(lengths)
    edges = np.linspace(0, max(timesteps, int(ends[-1])), points + 1)
    which = np.clip(np.searchsorted(edges, ends, side="left") - 1, 0, points - 1)
    values = np.full(points, np.nan)
    for b in range(points):
        sel = np.asarray(rewards)[which == b]
        if sel.size:
            values[b] = sel.mean()
    for b in range(1, points):  # carry forward over bins without episode ends
        if np.isnan(values[b]):
            values[b] = values[b - 1]
    return edges[1:], values


def _fmt(x: Any, digits: int = 1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _ci_cell(values: Any) -> str:
    m, lo, hi = mean_ci(list(values))
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.1f} [{_fmt(lo)}, {_fmt(hi)}]" if math.isfinite(lo) else f"{m:.1f}"


def _latency_cell(group: Any) -> str:
    """Mean +- sd of the latency over all updates of the group's runs."""
    g = group.dropna(subset=["ogm_latency_s"])
    if g.empty:
        return "-"
    n = g["ogm_updates"].to_numpy(float)
    mean = g["ogm_latency_s"].to_numpy(float)
    sd = g["ogm_latency_sd_s"].fillna(0.0).to_numpy(float)
    grand = float(np.sum(n * mean) / np.sum(n))
    var = float(np.sum(n * (sd ** 2 + mean ** 2)) / np.sum(n) - grand ** 2)
    return f"{grand * 1e3:.3f} +- {math.sqrt(max(var, 0.0)) * 1e3:.3f} ms"


def _ordered(mappers: Any) -> list[str]:
    ms = list(dict.fromkeys(mappers))
    return sorted(ms, key=lambda m: (MAPPER_ORDER.index(m) if m in MAPPER_ORDER else 99, m))


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows]


def report(root: Union[str, Path], out: Union[str, Path]) -> Path:
    """Writes ``out/report.md`` with its figures and CSVs; returns the
    Markdown's path.

    Raises:
        FileNotFoundError: when ``root`` is not a folder or holds no
            finished run.
        spikemap.InvalidParameterError: when ``out`` is a file or inside one.
        spikemap.runfiles.RunFileError: when a run's or the sweep's file
            (``config.json``, ``monitor.csv``, ``sweep.json``...) is damaged,
            naming it; ``report.md`` and the CSVs are then not written (the
            figures made before it may be).
    """
    plt_close = _closer()
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise FileNotFoundError(f"sweep folder {root} does not exist or is not a folder")
    check_folder(out, "out")
    runs, evals = load_runs(root)
    if runs.empty:
        raise FileNotFoundError(f"no finished runs under {root} (run `spikemap sweep` first)")
    sweep_file = root / SWEEP_FILE
    sweep = read_json(sweep_file) if sweep_file.exists() else {}
    if not isinstance(sweep, dict) or not isinstance(sweep.get("runs", []), list):
        raise RunFileError(f"{sweep_file} is not a sweep's run list (a table with a `runs` "
                           "list): edited or damaged; rerun `spikemap sweep` to rewrite it")
    out.mkdir(parents=True, exist_ok=True)
    failed = sorted(str(p.parent.relative_to(root)) for p in root.glob("*/*/error.json")
                    if not (p.parent / RESULT).exists())
    md = [f"# Sweep report: {sweep.get('protocol', root.name)}", "",
          f"Regenerated from {len(runs)} finished run folders under `{root}` by "
          f"`spikemap report {root} --out {out}`."
          + (f" {len(sweep['runs']) - len(runs)} of the protocol's {len(sweep['runs'])} runs are "
             "not finished." if sweep.get("runs") and len(sweep["runs"]) > len(runs) else ""),
          "Means are over configurations (gamma, lr) and seeds; intervals are 95% (Student t "
          "over runs); n is the number of runs.", ""]
    if failed:
        md += [f"Failed runs ({len(failed)}, see their error.json): " + ", ".join(failed), ""]
    random = _random_baselines(evals)
    for experiment, rx in runs.groupby("experiment", sort=False):
        ex = evals[evals["experiment"] == experiment]
        md += _experiment_section(str(experiment), rx, ex, out, random)
        plt_close()
    md += _cross_experiment_claims(evals)
    # Written once every section is made: a damaged run file stops the
    # report before its tables or report.md claim a whole sweep.
    runs.to_csv(out / "runs.csv", index=False)
    evals.to_csv(out / "evaluations.csv", index=False)
    md_path = out / "report.md"
    write_atomic(md_path, "\n".join(md) + "\n")
    return md_path


def _closer() -> Any:
    def close() -> None:
        import matplotlib.pyplot as plt

        plt.close("all")

    return close


def _random_baselines(evals: Any) -> dict[tuple[Any, ...], float]:
    """The random policy's mean reward by (env, target, episodes, seed)."""
    if evals.empty:
        return {}
    rnd = evals[evals["kind"] == "random"]
    keys = ["env", "eval_target", "episodes", "eval_seed"]
    return {k: float(v) for k, v in rnd.groupby(keys, dropna=False)["mean_reward"].mean().items()}


def _experiment_section(name: str, runs: Any, evals: Any, out: Path,
                        random: dict[tuple[Any, ...], float]) -> list[str]:
    trained = runs[runs["kind"] == "train"]
    env = runs["env"].iloc[0]
    what = "level" if env == "mars" else "track"
    unit = "layouts" if env == "mars" else "starts"
    md = [f"## Experiment `{name}` ({'MarsExplorer' if env == 'mars' else 'race car'})", ""]
    if trained.empty:
        return md + ["No finished training run.", ""]
    steps = sorted(trained["steps"].unique())
    md += [f"{len(trained)} training runs of {', '.join(str(s) for s in steps)} steps"
           + (" per track" if env == "racecar" and trained["target"].str.contains(r"\+").any()
              else "") + ".", ""]

    # -- training table (Table II / III) --
    rows = []
    for (target, mapper), g in sorted(trained.groupby(["target", "mapper"]),
                                      key=lambda kv: (natural_key(kv[0][0]),
                                                      _ordered(trained["mapper"]).index(kv[0][1]))):
        mem = g["ogm_memory_bytes"].dropna()
        rows.append([str(target), mapper, str(len(g)), _ci_cell(g["train_reward"].dropna()),
                     _latency_cell(g), f"{mem.mean() / 1e6:.3f} MB" if len(mem) else "-",
                     f"{g['steps_per_second'].mean():.0f}"])
    md += [f"### Training (the paper's Table {'II' if env == 'mars' else 'III'})", ""]
    md += _table([what, "mapper", "n", "mean episode reward [95% CI]", "OGM latency",
                  "OGM memory", "steps/s"], rows) + [""]

    # -- learning curves --
    for target, g in sorted(trained.groupby("target"), key=lambda kv: natural_key(kv[0])):
        curves = {}
        for mapper, gm in g.groupby("mapper"):
            per_run = [c for c in (learning_curve(f) for f in gm["folder"]) if c is not None]
            if not per_run:
                continue
            vals = np.vstack([c[1] for c in per_run])
            curves[mapper] = {"steps": per_run[0][0], "mean": np.nanmean(vals, axis=0),
                              "sd": np.nanstd(vals, axis=0), "n": len(per_run)}
        if curves:
            curves = {m: curves[m] for m in _ordered(curves)}
            fig = learning_curves_figure(curves, f"{name}: {what} {target}")
            png = f"{name}-curves-{target}.png"
            fig.savefig(out / png, dpi=110)
            md += [f"![learning curves {target}]({png})", ""]
    md += ["Learning curves: mean episode reward per bin of training steps; line = mean over "
           "runs, band = +- 1 sd over runs.", ""]

    # -- evaluation table and bars --
    if evals.empty:
        return md
    targets = sorted(dict.fromkeys(evals["eval_target"]), key=natural_key)
    mappers = _ordered(evals.loc[evals["kind"] == "train", "mapper"])
    trained_evals = evals[evals["kind"] == "train"]
    policies = [p for p in POLICY_ORDER if p in set(trained_evals["policy"])]
    base = evals[evals["kind"] == "random"].groupby("eval_target")["mean_reward"].mean().to_dict()
    for t in targets:
        # Without random runs of its own: another experiment's, evaluated
        # the same way (the same episodes and seeds).
        if t not in base:
            ways = evals.loc[evals["eval_target"] == t, ["episodes", "eval_seed"]]
            found = {random.get((env, t, e, sd)) for e, sd in ways.itertuples(index=False)}
            found.discard(None)
            if len(found) == 1:
                base[t] = found.pop()
    rows, bars = [], []
    for policy in policies:
        means, cis = {}, {}
        for t in targets:
            for m in mappers:
                sel = _per_run(trained_evals[(trained_evals["eval_target"] == t)
                                             & (trained_evals["mapper"] == m)
                                             & (trained_evals["policy"] == policy)])
                if sel.empty:
                    continue
                mean, lo, hi = mean_ci(sel)
                means[(t, m)], cis[(t, m)] = mean, (lo, hi)
                rows.append([t, m, policy, str(len(sel)), _ci_cell(sel), _fmt(base.get(t))])
        fig = bars_figure(targets, mappers, means, cis, base,
                          f"{name}: unseen {unit}" + ("" if policy == "det" else f" ({policy})"))
        png = f"{name}-generalisation{'' if policy == 'det' else '-' + policy}.png"
        fig.savefig(out / png, dpi=110)
        bars.append(f"![generalisation {policy}]({png})")
    n_eps = int(evals["episodes"].iloc[0])
    md += [f"### Generalisation: {n_eps} unseen {unit} per {what}", "",
           "Policy: " + "; ".join(f"`{p}` {POLICY_WORDS[p]}" for p in policies) + ".", ""]
    md += _table([what, "mapper", "policy", "n runs", f"mean reward on unseen {unit} [95% CI]",
                  "random policy"], rows) + [""]
    md += bars + [""]

    # -- claims --
    rows = []
    for policy in policies:
        pe = trained_evals[trained_evals["policy"] == policy]
        for a, b in CLAIMS:
            if a in mappers and b in mappers:
                rows += _claim_rows(pe, a, b, targets, policy)
    if rows:
        md += ["### Claims (evaluation reward, runs as samples)", "",
               "Relative difference = (mean A - mean B) / |mean B|; CI: bootstrap (percentile, "
               "9999 resamples); p: two-sided permutation test of the difference in means "
               "(`A→B` against `A`: the same runs observing two mappers, paired by run). "
               f"`all`: the runs of every {what} that both mappers have runs on.", ""]
        md += _table(["A vs B", what, "policy", "n A/B", "mean A", "mean B",
                      "relative difference", "95% CI", "p"], rows) + [""]

    # -- trajectories: the best run of each mapper on the first target --
    shown = []
    for m in mappers:
        sel = trained_evals[(trained_evals["mapper"] == m) & trained_evals["trajectory"].notna()
                            & trained_evals["mean_reward"].notna()]
        if sel.empty:
            continue
        best = sel.loc[sel["mean_reward"].idxmax()]
        traj = load_trajectory(Path(best["folder"]) / best["trajectory"])
        png = save_trajectory_png(traj, out / f"{name}-trajectory-{m}.png",
                                  title=f"{best['path'].split('/')[-1]}, {best['eval_target']}")
        shown.append(f"![trajectory {m}]({png.name})")
    if shown:
        md += ["### Trajectories (best run of each mapper, first unseen episode)", ""] + shown + [""]
    return md


def _claim_rows(pe: Any, a: str, b: str, targets: list[Any], policy: str) -> list[list[str]]:
    """The claim "a vs b" per target of ``targets`` and over all of them,
    from the evaluations ``pe`` of one policy (one row per comparison that
    has runs on both sides)."""
    rows = []
    for t in targets + (["all"] if len(targets) > 1 else []):
        if t == "all":
            # Only the targets both mappers have runs on, so that
            # the pools compare like with like (a sweep in progress).
            both = set(pe.loc[pe["mapper"] == a, "eval_target"]) & set(
                pe.loc[pe["mapper"] == b, "eval_target"])
            if len(both) < 2:
                continue  # the per-target row says it all
            sel = pe[pe["eval_target"].isin(both)]
        else:
            sel = pe[pe["eval_target"] == t]
        # "all": each run's mean over its evaluation targets.
        per_run = sel.groupby(["mapper", "path"])["mean_reward"].mean()
        xa = per_run.get(a, []) if a in per_run.index.get_level_values(0) else []
        xb = per_run.get(b, []) if b in per_run.index.get_level_values(0) else []
        if len(xa) == 0 or len(xb) == 0:
            continue  # nothing to compare yet
        paired = a.startswith(f"{b}→")
        if paired:
            # The same policies observing two mappers: the runs
            # measured both ways (Series by run path), as pairs.
            common = sorted(set(xa.index) & set(xb.index))
            xa, xb = [xa[p] for p in common], [xb[p] for p in common]
            if not common:
                continue
        r = compare(list(xa), list(xb), paired=paired)
        rows.append([f"{a} vs {b}", t, policy, f"{r['n_a']}/{r['n_b']}",
                     _fmt(r["mean_a"]), _fmt(r["mean_b"]), _pct(r["relative_difference"]),
                     f"[{_pct(r['rel_ci_low'])}, {_pct(r['rel_ci_high'])}]",
                     _fmt(r["p_value"], 3)])
    return rows


def _cross_experiment_claims(evals: Any) -> list[str]:
    """The claims whose mappers were trained in different experiments of one
    env (and in no experiment together), over the evaluations both have with
    the same target, episodes and seeds."""
    if evals.empty:
        return []
    md: list[str] = []
    trained = evals[evals["kind"] == "train"]
    for env, ev in trained.groupby("env", sort=False):
        where = ev.groupby("mapper")["experiment"].agg(set).to_dict()
        rows = []
        for a, b in CLAIMS:
            if a not in where or b not in where or where[a] & where[b]:
                continue
            for policy in [p for p in POLICY_ORDER if p in set(ev["policy"])]:
                pe = ev[(ev["policy"] == policy) & ev["mapper"].isin([a, b])]
                ways = pe.groupby("mapper")[["eval_target", "episodes", "eval_seed"]].apply(
                    lambda g: set(g.itertuples(index=False, name=None)))
                common = ways.get(a, set()) & ways.get(b, set())
                keep = pe[[w in common for w in
                           pe[["eval_target", "episodes", "eval_seed"]].itertuples(
                               index=False, name=None)]]
                targets = sorted({w[0] for w in common}, key=natural_key)
                rows += _claim_rows(keep, a, b, targets, policy)
        if rows:
            what = "level" if env == "mars" else "track"
            md += [f"## Claims across experiments ({'MarsExplorer' if env == 'mars' else 'race car'})",
                   "", "Mappers trained in different experiments, compared on the evaluations "
                   "both have (the same targets, episodes and seeds); as the claims above.", ""]
            md += _table(["A vs B", what, "policy", "n A/B", "mean A", "mean B",
                          "relative difference", "95% CI", "p"], rows) + [""]
    return md


def natural_key(target: Any) -> tuple[Any, ...]:
    """Sort key that puts ``l5`` before ``l10`` (digits compared as numbers).

    Example:
        >>> sorted(["l10", "l5", "l1"], key=natural_key)
        ['l1', 'l5', 'l10']
    """
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(target)))


def _per_run(sel: Any) -> Any:
    """Mean evaluation reward per run (a run evaluated twice the same way
    counts once)."""
    return sel.groupby("path")["mean_reward"].mean()


def _pct(x: Any) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:+.0f}%"
