"""Peer comparison: spikemap's mappers against plain numpy implementations of
the same algorithms, in one process, on the same inputs.

Workloads (the paper's): MarsExplorer (64 points, 40 x 40 cells, D = 4096,
l = 3, 4 tiles) and race car (22680 points, 100 m x 100 m at 1 m, D = 10000,
l = 1, 8 tiles). Each measurement is one update of a fresh map followed by
``grid()``, through ``update`` (the flat point cloud) and through
``update_scan`` (the same scan as ranges and angles, where a mapper may use
the rays' structure). Prints a Markdown table of median latency, the ratio
numpy / best spikemap, and memory.

    .venv/bin/python benches/compare.py [--repeats N] [--quick]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time
from typing import Callable

import numpy as np

import spikemap

# ----------------------------------------------------------------------------
# Plain numpy VSA-OGM (version B of the reference notes).
# ----------------------------------------------------------------------------


class NumpyVsaOgm:
    """Version B of VSA-OGM in vectorised numpy, written for comparison."""

    def __init__(self, bounds, res, dim, length_scale, tiles, radius=(1, 1), seed=0):
        rng = np.random.default_rng(seed)
        self.x_min, self.x_max, self.y_min, self.y_max = bounds
        self.res, self.dim, self.l, self.t = res, dim, length_scale, tiles
        self.nx = math.ceil((self.x_max - self.x_min) / res - 1e-9)
        self.ny = math.ceil((self.y_max - self.y_min) / res - 1e-9)
        self.qx, self.qy = math.ceil(self.nx / tiles), math.ceil(self.ny / tiles)
        self.radius = radius
        half = dim // 2 + 1
        eps = 1e-3

        def phases():
            a = rng.random(half)
            sign = rng.choice([-1.0, 1.0], half)
            phi = sign * np.pi * (eps + a * (1 - 2 * eps))
            phi[0] = 0.0
            if dim % 2 == 0:
                phi[-1] = 0.0  # Nyquist bin = 1 (phase 0) keeps the vector real
            return phi

        self.phx, self.phy = phases(), phases()
        cx = (np.arange(self.qx) + 0.5) * res
        cy = (np.arange(self.qy) + 0.5) * res
        spec = np.exp(1j * (cx[:, None, None] * self.phx + cy[None, :, None] * self.phy) / self.l)
        # Unit phasors with real DC and Nyquist bins: every cell vector has unit norm.
        self.query = np.fft.irfft(spec, n=dim, axis=-1).astype(np.float32)
        self.reset()

    def reset(self):
        self.mem = np.zeros((2, self.t * self.t, self.dim), dtype=np.float32)
        self.heat = np.zeros((2, self.t * self.t, self.qx, self.qy), dtype=np.float32)

    def memory_bytes(self):
        return self.mem.nbytes

    def update(self, points, labels):
        ok = (
            (points[:, 0] >= self.x_min)
            & (points[:, 0] < self.x_max)
            & (points[:, 1] >= self.y_min)
            & (points[:, 1] < self.y_max)
        )
        p = points[ok] - [self.x_min, self.y_min]
        lab = labels[ok]
        ix = np.minimum((p[:, 0] // self.res).astype(int), self.nx - 1)
        iy = np.minimum((p[:, 1] // self.res).astype(int), self.ny - 1)
        tx, ty = ix // self.qx, iy // self.qy
        tile = ty * self.t + tx
        lx = p[:, 0] - tx * self.qx * self.res
        ly = p[:, 1] - ty * self.qy * self.res
        for cls in (0, 1):
            sel = lab == cls
            for start in range(0, int(sel.sum()), 2048):
                idx = np.flatnonzero(sel)[start : start + 2048]
                ph = (lx[idx, None] * self.phx + ly[idx, None] * self.phy) / self.l
                enc = np.fft.irfft(np.exp(1j * ph).astype(np.complex64), n=self.dim, axis=-1)
                np.add.at(self.mem[cls], tile[idx], enc.astype(np.float32))
            for k in np.unique(tile[sel]):
                m = self.mem[cls, k]
                n = np.linalg.norm(m)
                self.heat[cls, k] = self.query @ (m / n) if n > 0 else 0.0

    def _assemble(self, cls):
        h = self.heat[cls].reshape(self.t, self.t, self.qx, self.qy)  # [ty, tx, i, j]
        full = h.transpose(1, 2, 0, 3).reshape(self.t * self.qx, self.t * self.qy)
        return full[: self.nx, : self.ny].astype(np.float64)

    def grid(self):
        ent = []
        for cls, r in ((1, self.radius[0]), (0, self.radius[1])):
            h = self._assemble(cls)
            mx = h.max()
            h = np.clip((h / mx) ** 2 if mx > 0 else np.zeros_like(h), 0, 1)
            ent.append(local_entropy(np.floor(h * 255).astype(np.int64), r))
        return 1.0 / (1.0 + np.exp(-(ent[0] - ent[1])))


def local_entropy(levels: np.ndarray, r: int) -> np.ndarray:
    """Shannon entropy (bits) of grey levels over a disk, zero padded."""
    offsets = [(dx, dy) for dx in range(-r, r + 1) for dy in range(-r, r + 1) if dx * dx + dy * dy <= r * r]
    nx, ny = levels.shape
    padded = np.full((nx + 2 * r, ny + 2 * r), -1, dtype=np.int64)
    padded[r : r + nx, r : r + ny] = levels
    window = np.stack([padded[r + dx : r + dx + nx, r + dy : r + dy + ny] for dx, dy in offsets], axis=-1)
    window = np.where(window < 0, 0, window)  # zero padding counts as level 0
    n = len(offsets)
    ent = np.zeros((nx, ny))
    for k in range(n):
        same = (window == window[..., k : k + 1]).sum(-1)
        ent -= np.log2(same / n) / n
    return ent


# ----------------------------------------------------------------------------
# Plain numpy BHM (diagonal covariance, Jaakkola-Jordan).
# ----------------------------------------------------------------------------


class NumpyBhm:
    """Diagonal BHM with dense RBF features, written for comparison."""

    def __init__(self, bounds, res, gamma, spacing, prior_var=1e4, iterations=1):
        self.bounds, self.res, self.gamma = bounds, res, gamma
        self.iterations, self.prior_var = iterations, prior_var
        x_min, x_max, y_min, y_max = bounds
        hx = np.arange(x_min, x_max, spacing) + spacing / 2
        hy = np.arange(y_min, y_max, spacing) + spacing / 2
        self.hinges = np.stack(np.meshgrid(hx, hy, indexing="ij"), -1).reshape(-1, 2)
        nx = math.ceil((x_max - x_min) / res - 1e-9)
        ny = math.ceil((y_max - y_min) / res - 1e-9)
        cx = x_min + (np.arange(nx) + 0.5) * res
        cy = y_min + (np.arange(ny) + 0.5) * res
        self.cells = np.stack(np.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)
        self.shape = (nx, ny)
        self.reset()

    def reset(self):
        m = len(self.hinges) + 1
        self.mu = np.zeros(m)
        self.sig = np.full(m, self.prior_var)

    def memory_bytes(self):
        return self.mu.nbytes + self.sig.nbytes

    def features(self, x):
        out = np.empty((len(x), len(self.hinges) + 1))
        out[:, 0] = 1.0
        for s in range(0, len(x), 1024):
            d2 = ((x[s : s + 1024, None, :] - self.hinges[None]) ** 2).sum(-1)
            out[s : s + 1024, 1:] = np.exp(-self.gamma * d2)
        return out

    def update(self, points, labels):
        phi = self.features(points)
        mu0, sig0 = self.mu, self.sig
        xi = np.ones(len(points))
        for _ in range(self.iterations):
            lam = np.tanh(xi / 2) / (4 * xi)
            sig = 1.0 / (1.0 / sig0 + 2 * (lam[:, None] * phi**2).sum(0))
            mu = sig * (mu0 / sig0 + phi.T @ (labels - 0.5))
            xi = np.sqrt((phi**2) @ sig + (phi @ mu) ** 2)
        self.mu, self.sig = mu, sig

    def grid(self):
        phi = self.features(self.cells)
        mu_a = phi @ self.mu
        var_a = (phi**2) @ self.sig
        return (1 / (1 + np.exp(-mu_a / np.sqrt(1 + np.pi * var_a / 8)))).reshape(self.shape)


# ----------------------------------------------------------------------------


WARMUP_S = 0.3


def median_ms(run: Callable[[], object], repeats: int) -> float:
    # Warm-up (plans, caches, page faults, and the core's clock: the first
    # ~100 calls of a sub-millisecond AVX-512 kernel run up to 1.5x slower
    # than the steady state an RL loop sees): at least one call, then calls
    # until WARMUP_S have passed.
    start = time.perf_counter()
    run()
    while time.perf_counter() - start < WARMUP_S:
        run()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="few repeats of the numpy peers")
    args = parser.parse_args()
    settings = {
        "mars_explorer": dict(dim=4096, length_scale=3.0, tiles=4),
        "race_car": dict(dim=10000, length_scale=1.0, tiles=8),
    }
    rows = []
    for name, vsa_kw in settings.items():
        w = spikemap.workload(name)
        pts, lab = w["points"], w["labels"].astype(np.float64)
        bounds, res = w["world_bounds"], w["resolution"]
        ours_v = spikemap.VsaOgm(bounds, res, **vsa_kw)
        ours_b = spikemap.Bhm(bounds, res)
        peer_v = NumpyVsaOgm(bounds, res, **vsa_kw)
        peer_b = NumpyBhm(bounds, res, ours_b.gamma, ours_b.hinge_spacing, ours_b.prior_variance, ours_b.iterations)
        peer_repeats = 3 if (args.quick or name == "race_car") else args.repeats
        for algo, ours, peer in (("VSA-OGM", ours_v, peer_v), ("BHM (diag)", ours_b, peer_b)):

            def run_ours(m=ours):
                m.reset()
                m.update(pts, lab)
                return m.grid()

            def run_ours_scan(m=ours):
                m.reset()
                m.update_scan(w["ranges"], w["angles"], w["max_range"], w["interpolation"], w["pose"])
                return m.grid()

            def run_peer(m=peer):
                m.reset()
                m.update(pts, lab)
                return m.grid()

            t_points = median_ms(run_ours, args.repeats)
            t_scan = median_ms(run_ours_scan, args.repeats)
            t_peer = median_ms(run_peer, peer_repeats)
            best = min(t_points, t_scan)
            rows.append(
                (name, len(pts), algo, t_points, t_scan, t_peer, t_peer / best, ours.memory_bytes(), peer.memory_bytes())
            )
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {platform.python_version()}, numpy {np.__version__}")
    print(
        "| workload | points | mapper | spikemap update (ms) | spikemap update_scan (ms) | numpy (ms) "
        "| numpy / best spikemap | spikemap memory (B) | numpy memory (B) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.3f} | {r[4]:.3f} | {r[5]:.2f} | {r[6]:.1f}x | {r[7]} | {r[8]} |")
    spiking_table(settings, args.repeats)


def spiking_table(settings: dict, repeats: int) -> None:
    """The spiking VSA-OGM mapper (default knobs) on the engine, on the same
    workloads: latency of update + grid and its ratio to the exact mapper
    timed in the same run, and the spikes and synaptic events per update
    (encoding + readout of the touched tiles) as counted by the engine, per
    update and per second of wall time."""
    print()
    print(
        "| workload | points | spiking (ms) | exact (ms) | spiking / exact | spikes / update | events / update "
        "| spikes / s | events / s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, kw in settings.items():
        w = spikemap.workload(name)
        pts, lab = w["points"], w["labels"]
        bounds, res = w["world_bounds"], w["resolution"]
        spk = spikemap.SpikingVsaOgm(bounds, res, **kw)
        exact = spikemap.VsaOgm(bounds, res, **kw)
        reps = max(3, repeats // 4) if name == "race_car" else repeats

        def run(m):
            m.reset()
            m.update(pts, lab)
            return m.grid()

        t_spk = median_ms(lambda: run(spk), reps)
        t_exact = median_ms(lambda: run(exact), reps)
        st = spk.stats()
        spikes = st["update_spikes"] + st["readout_spikes"]
        events = st["update_events"] + st["readout_events"]
        print(
            f"| {name} | {len(pts)} | {t_spk:.2f} | {t_exact:.2f} | {t_spk / t_exact:.2f}x | {spikes:.4g} "
            f"| {events:.4g} | {spikes / t_spk * 1e3:.3g} | {events / t_spk * 1e3:.3g} |"
        )


if __name__ == "__main__":
    main()
