"""Pictures of experiments (matplotlib, written as PNG without a display).

* :func:`trajectory_figure`: a trained agent's path over the ground-truth map
  next to the grid its mapper built (from a ``traj-*.npz`` of
  :mod:`spikemap.evaluation`).
* :func:`learning_curves_figure`: episode reward against training steps, the
  mean and a band (one standard deviation) over the runs of each mapper.
* :func:`bars_figure`: mean evaluation reward per target and mapper with 95%
  confidence intervals, and the random policy's level as a line.

Example:
    >>> import numpy as np
    >>> from spikemap.experiments.figures import trajectory_figure
    >>> fig = trajectory_figure({"truth": np.eye(4, dtype=np.uint8),
    ...                          "truth_extent": np.array([0, 4, 0, 4.0]),
    ...                          "path": np.array([[0.5, 0.5], [1.5, 0.5]]),
    ...                          "grid": np.full((4, 4), 0.5), "grid_extent": np.array([0, 4, 0, 4.0])})
    >>> [ax.get_title() for ax in fig.axes[:2]]
    ['ground truth', 'mapper grid (occupancy probability)']
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

#: One colour per mapper, the same in every figure.
MAPPER_COLOURS = {"none": "#7f7f7f", "vsa": "#1f77b4", "spiking": "#9467bd", "bhm": "#d62728",
                  "random": "#000000", "vsa→spiking": "#c5b0d5"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_trajectory(traj: Mapping[str, Any], path: Union[str, Path], title: str = "") -> Path:
    """Writes ``traj`` as ``path`` (npz) and its picture next to it (png);
    returns the png's path."""
    path = Path(path)
    np.savez_compressed(path, **{k: np.asarray(v) for k, v in traj.items()})
    return save_trajectory_png(traj, path.with_suffix(".png"), title)


def save_trajectory_png(traj: Mapping[str, Any], png: Union[str, Path], title: str = "") -> Path:
    """Writes :func:`trajectory_figure` as ``png``."""
    fig = trajectory_figure(traj, title)
    fig.savefig(png, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return Path(png)


def load_trajectory(path: Union[str, Path]) -> dict[str, Any]:
    """A trajectory written by :func:`save_trajectory`."""
    with np.load(path) as z:
        return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}


def trajectory_figure(traj: Mapping[str, Any], title: str = "") -> Any:
    """Left: ground truth (walls/obstacles dark) with the path (start green,
    end red); right: the mapper's occupancy grid (probability, 0.5 unknown)
    with the same path, when the run had a mapper."""
    plt = _pyplot()
    has_grid = "grid" in traj
    fig, axes = plt.subplots(1, 2 if has_grid else 1, figsize=(10 if has_grid else 5.2, 5),
                             squeeze=False)
    path = np.asarray(traj["path"], float)
    truth = np.asarray(traj["truth"])
    panels = [(axes[0, 0], 1.0 - truth.astype(float), traj["truth_extent"], "ground truth",
               dict(cmap="gray", vmin=0, vmax=1))]
    if has_grid:
        panels.append((axes[0, 1], np.asarray(traj["grid"], float), traj["grid_extent"],
                       f"{traj.get('mapper', 'mapper')} grid (occupancy probability)",
                       dict(cmap="viridis", vmin=0, vmax=1)))
    for ax, img, extent, label, style in panels:
        # Grids are [ix, iy]: transpose so x runs right and y up.
        im = ax.imshow(img.T, origin="lower", extent=tuple(float(e) for e in extent),
                       interpolation="nearest", **style)
        ax.plot(path[:, 0], path[:, 1], "-", color="#ff7f0e", lw=1.5)
        ax.plot(*path[0], "o", color="#2ca02c", ms=7, label="start")
        ax.plot(*path[-1], "s", color="#d62728", ms=6, label="end")
        ax.set_title(label)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        if ax is not axes[0, 0]:
            fig.colorbar(im, ax=ax, fraction=0.046)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    reward = traj.get("reward")
    head = title or str(traj.get("env", ""))
    if reward is not None:
        head += f" - episode reward {float(reward):.1f}"
    fig.suptitle(head)
    return fig


def learning_curves_figure(curves: Mapping[str, Mapping[str, Any]], title: str = "") -> Any:
    """``curves[mapper] = {"steps": (k,), "mean": (k,), "sd": (k,), "n": runs}``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for mapper, c in curves.items():
        colour = MAPPER_COLOURS.get(mapper)
        steps, mean, sd = (np.asarray(c[k], float) for k in ("steps", "mean", "sd"))
        ax.plot(steps, mean, color=colour, label=f"{mapper} (n={c['n']})")
        ax.fill_between(steps, mean - sd, mean + sd, color=colour, alpha=0.2, lw=0)
    ax.set_xlabel("training steps")
    ax.set_ylabel("episode reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def bars_figure(
    targets: Sequence[str],
    mappers: Sequence[str],
    mean: Mapping[tuple[str, str], float],
    ci: Mapping[tuple[str, str], tuple[float, float]],
    baseline: Optional[Mapping[str, float]] = None,
    title: str = "",
) -> Any:
    """Grouped bars: one group per target, one bar per mapper, 95% CI whiskers."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(targets) * max(len(mappers), 1) / 2), 4.2))
    width = 0.8 / max(len(mappers), 1)
    x = np.arange(len(targets))
    for j, m in enumerate(mappers):
        ys = np.array([mean.get((t, m), np.nan) for t in targets])
        lo = np.array([ci.get((t, m), (np.nan, np.nan))[0] for t in targets])
        hi = np.array([ci.get((t, m), (np.nan, np.nan))[1] for t in targets])
        err = np.vstack([ys - lo, hi - ys])
        # As lists: matplotlib reads a (2, 1) array's rows as scalars (deprecated).
        err = np.where(np.isfinite(err), err, 0.0).tolist()
        ax.bar(x + (j - (len(mappers) - 1) / 2) * width, ys, width, yerr=err, capsize=3,
               color=MAPPER_COLOURS.get(m), label=m)
    if baseline:
        for i, t in enumerate(targets):
            if t in baseline:
                ax.hlines(baseline[t], i - 0.45, i + 0.45, colors="k", linestyles="--",
                          label="random policy" if i == 0 else None)
    ax.set_xticks(x, targets, rotation=30 if len(targets) > 4 else 0)
    ax.set_ylabel("mean evaluation reward")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
