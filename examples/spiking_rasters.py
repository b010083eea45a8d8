"""Spike rasters of the spiking VSA-OGM mapper.

(a) ``spiking_encoding.png``: one LiDAR point being encoded: axis phases,
    fractional binding by x and y, binding, with the cycle boundaries.
(b) ``spiking_memory.png``: a memory tile bundling a scan over cycles: the
    phase of each memory resonator's spike after each presented point,
    converging to the phase of the full sum.
(c) ``spiking_readout.png``: readout neurons' spike counts forming the grid,
    side by side with the exact heatmap, and a raster of one tile's readout.

    .venv/bin/python examples/spiking_rasters.py --out out/examples
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import spikemap


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def encoding_raster(out: Path, dim: int = 32, steps_per_cycle: int = 64) -> Path:
    """(a) One point at (3.3 m, 1.7 m) in a 10 m tile, l = 3 m."""
    plt = _plt()
    m = spikemap.SpikingVsaOgm(
        (0.0, 10.0, 0.0, 10.0), 1.0, dim=dim, length_scale=3.0, tiles=1,
        steps_per_cycle=steps_per_cycle, readout_cycles=1, record_spikes=True,
    )
    m.update(np.array([[3.3, 1.7]]), np.array([1], dtype=np.uint8))
    sp = m.spikes()
    p = steps_per_cycle
    fig, ax = plt.subplots(figsize=(10, 5.5))
    offset = 0
    ticks = []
    for name, color in (("axis_x", "C0"), ("axis_y", "C1"), ("frac_x", "C2"), ("frac_y", "C3"), ("bind", "C4")):
        ids, steps, _ = sp[name]
        keep = steps < 5 * p
        ax.scatter(steps[keep], ids[keep] + offset, s=9, marker="|", color=color)
        n = dim // 2 + 1
        ticks.append((offset + n / 2, name))
        offset += n + 3
    for c in range(6):
        ax.axvline(c * p, color="grey", lw=0.6, ls=":")
    ax.set_yticks([t for t, _ in ticks], [n for _, n in ticks])
    ax.set_xlabel(f"step (dt = {m.dt_ms} ms, {p} steps per cycle; dotted: cycle boundaries)")
    ax.set_title("Encoding one LiDAR point (x_l/l = 1.1, y_l/l = 0.57): axis phases -> x^alpha, y^beta -> binding")
    fig.tight_layout()
    path = out / "spiking_encoding.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def memory_raster(out: Path, dim: int = 64, max_points: int = 40) -> Path:
    """(b) Points of the MarsExplorer scan in its fullest tile, one per cycle."""
    plt = _plt()
    w = spikemap.workload("mars_explorer")
    pts, lab = w["points"], w["labels"]
    m = spikemap.SpikingVsaOgm(w["world_bounds"], 1.0, dim=dim, length_scale=3.0, tiles=4, record_spikes=True)
    _, qx, qy = m.tile_shape
    tiles = (pts[:, 0] // qx).astype(int) + 4 * (pts[:, 1] // qy).astype(int)
    keys = tiles * 2 + lab
    best = np.bincount(keys).argmax()
    tile, cls = best // 2, best % 2
    sel = pts[keys == best][:max_points]
    name = f"memory/{'occupied' if cls == 1 else 'empty'}/{tile}"
    p = m.steps_per_cycle
    k = dim // 2 + 1
    phases = np.full((len(sel), k), np.nan)
    for j, q in enumerate(sel):
        m.update(q[None, :], np.array([cls], dtype=np.uint8))
        m.heatmaps()
        ids, steps, _ = m.spikes()[name]
        phases[j, ids] = (steps % p) / p
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for j in range(len(sel)):
        a1.scatter(j + phases[j], np.arange(k), s=5, marker="|", color="C0")
    for c in range(len(sel) + 1):
        a1.axvline(c, color="grey", lw=0.4, ls=":")
    a1.set_xlabel("cycle (one point presented per cycle); mark at spike phase")
    a1.set_ylabel("memory resonator (bin k)")
    a1.set_title(f"{name}: memory spikes after each point")
    final = phases[-1]
    for kk in range(0, k, max(1, k // 8)):
        d = (phases[:, kk] - final[kk] + 0.5) % 1.0 - 0.5
        a2.plot(np.arange(len(sel)), d, lw=1)
    a2.set_xlabel("points bundled")
    a2.set_ylabel("spike phase - final phase (cycles)")
    a2.set_title("phases converge to the phase of the full sum")
    fig.tight_layout()
    path = out / "spiking_memory.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def readout_grid(out: Path, dim: int = 4096) -> Path:
    """(c) MarsExplorer scan: readout spike counts vs the exact heatmap."""
    plt = _plt()
    w = spikemap.workload("mars_explorer")
    kw = dict(dim=dim, length_scale=3.0, tiles=4)
    exact = spikemap.VsaOgm(w["world_bounds"], 1.0, **kw)
    spk = spikemap.SpikingVsaOgm(w["world_bounds"], 1.0, record_spikes=True, **kw)
    exact.update(w["points"], w["labels"])
    spk.update(w["points"], w["labels"])
    he = exact.heatmaps()[0]
    rate = spk.rate_grid()[0]
    window = spk.readout_cycles * spk.steps_per_cycle
    r = np.corrcoef(he.ravel(), rate.ravel())[0, 1]
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.4))
    im0 = axs[0].imshow(he.T, origin="lower", cmap="viridis")
    axs[0].set_title("exact heatmap <M/|M|, S(cell)> (occupied)")
    fig.colorbar(im0, ax=axs[0], fraction=0.046)
    im1 = axs[1].imshow((rate * window).T, origin="lower", cmap="viridis")
    axs[1].set_title(f"readout spike counts over {spk.readout_cycles} cycles (r = {r:.4f})")
    fig.colorbar(im1, ax=axs[1], fraction=0.046)
    sp = spk.spikes()
    names = sorted(n for n in sp if n.startswith("readout/occupied/"))
    best = max(names, key=lambda n: len(sp[n][0]))
    ids, steps, pay = sp[best]
    axs[2].scatter(steps, ids, s=1, marker="|", c=np.where(pay > 0, "C3", "C0"))
    axs[2].set_xlabel("step (window after the memory spikes arrive)")
    axs[2].set_ylabel("readout neuron (local cell)")
    axs[2].set_title(f"{best}: ON (red) / OFF (blue) spikes")
    fig.tight_layout()
    path = out / "spiking_readout.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(out_dir: str | Path = "out/examples", quick: bool = False) -> list[Path]:
    """Writes the three figures; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        encoding_raster(out),
        memory_raster(out, max_points=12 if quick else 40),
        readout_grid(out, dim=1024 if quick else 4096),
    ]


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/examples")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    for p in main(a.out, a.quick):
        print(p)
