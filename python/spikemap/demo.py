"""The main job (``make demo``): a simulated LiDAR drive through the built-in
scene, mapped by every available mapper, with images and a latency/accuracy
table written to ``out/demo/``.

Run it with ``python -m spikemap.demo --out out/demo``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import spikemap

#: Mapper settings of the demo: 1 m cells over the 40 m scene; exact and
#: spiking VSA-OGM at the paper's MarsExplorer D and tiles with a 1 m length
#: scale (which decodes far sharper than the paper's 3 at 1 m cells), the
#: spiking one with its default knobs.
DEMO_MAPPERS: dict[str, dict[str, Any]] = {
    "vsa": dict(dim=4096, length_scale=1.0, tiles=4),
    "spiking": dict(dim=4096, length_scale=1.0, tiles=4),
    "bhm": dict(),
}


@dataclass
class DemoResult:
    """Accuracy and cost of one mapper over the drive."""

    name: str
    auc: float
    median_update_ms: float
    median_grid_ms: float
    memory_bytes: int


def observed_mask(shape: tuple[int, int], scans: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Cells holding at least one scan point (1 m cells from the origin)."""
    seen = np.zeros(shape, dtype=bool)
    for pts, _ in scans:
        ix, iy = pts[:, 0].astype(int), pts[:, 1].astype(int)
        ok = (ix >= 0) & (ix < shape[0]) & (iy >= 0) & (iy < shape[1])
        seen[ix[ok], iy[ok]] = True
    return seen


def run(out: Path, n_rays: int = 180, max_range: float = 12.0, interpolation: int = 10) -> list[DemoResult]:
    """Drives, maps, writes ``grids.png``, ``results.md`` and ``results.csv``."""
    out.mkdir(parents=True, exist_ok=True)
    scene = spikemap.Scene.standard()
    bounds = scene.world_bounds
    poses = spikemap.Scene.standard_drive()
    scans = [
        scene.simulate_scan(p, n_rays=n_rays, max_range=max_range, interpolation=interpolation, noise=0.02, seed=i)
        for i, p in enumerate(poses)
    ]
    truth = scene.ground_truth(1.0)
    seen = observed_mask(truth.shape, scans)
    results, grids = [], {}
    for name, kwargs in DEMO_MAPPERS.items():
        if name not in spikemap.MAPPERS:
            continue
        mapper = spikemap.make_mapper(name, bounds, 1.0, **kwargs)
        t_update, t_grid = [], []
        for pts, lab in scans:
            t0 = time.perf_counter()
            mapper.update(pts, lab)
            t1 = time.perf_counter()
            grid = mapper.grid()
            t2 = time.perf_counter()
            t_update.append(t1 - t0)
            t_grid.append(t2 - t1)
        grids[name] = grid
        auc = spikemap.roc_auc(grid[seen], truth[seen])
        results.append(
            DemoResult(name, auc, 1e3 * np.median(t_update), 1e3 * np.median(t_grid), mapper.memory_bytes())
        )
    write_table(out, results, len(scans), len(scans[0][0]))
    write_figure(out / "grids.png", truth, seen, grids, poses, scans)
    return results


def write_table(out: Path, results: list[DemoResult], n_scans: int, n_points: int) -> None:
    """Markdown and CSV tables of the results."""
    lines = [
        f"# spikemap demo: {n_scans} scans of {n_points} points, standard scene, 1 m cells",
        "",
        "| mapper | ROC AUC (observed cells) | update (ms, median) | grid (ms, median) | memory (bytes) |",
        "|---|---|---|---|---|",
    ]
    csv = ["mapper,auc,update_ms,grid_ms,memory_bytes"]
    for r in results:
        lines.append(
            f"| {r.name} | {r.auc:.4f} | {r.median_update_ms:.3f} | {r.median_grid_ms:.3f} | {r.memory_bytes} |"
        )
        csv.append(f"{r.name},{r.auc:.6f},{r.median_update_ms:.6f},{r.median_grid_ms:.6f},{r.memory_bytes}")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "results.csv").write_text("\n".join(csv) + "\n")
    print("\n".join(lines))


def write_figure(path: Path, truth, seen, grids, poses, scans) -> None:
    """Ground truth with the drive, then each mapper's grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 1 + len(grids)
    fig, axes = plt.subplots(1, panels, figsize=(4.2 * panels, 4.4), constrained_layout=True)
    ext = (0, truth.shape[0], 0, truth.shape[1])
    axes[0].imshow(truth.T, origin="lower", cmap="Greys", extent=ext)
    for pts, lab in scans:
        axes[0].scatter(pts[lab == 1, 0], pts[lab == 1, 1], s=0.5, c="tab:red")
    axes[0].plot(poses[:, 0], poses[:, 1], "-o", ms=3, c="tab:blue")
    axes[0].set_title("ground truth, drive and hits")
    for ax, (name, grid) in zip(axes[1:], grids.items()):
        shown = np.where(seen, grid, np.nan)
        im = ax.imshow(shown.T, origin="lower", cmap="magma", vmin=0, vmax=1, extent=ext)
        ax.set_title(f"{name}: P(occupied), observed cells")
    fig.colorbar(im, ax=axes[-1], shrink=0.8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    from spikemap.runfiles import output_dir
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=output_dir, default=Path("out/demo"))
    args = parser.parse_args(argv)
    run(args.out)
    print(f"wrote {args.out}/grids.png, results.md, results.csv")


if __name__ == "__main__":
    main()
