"""Fidelity study: the spiking VSA-OGM mapper against the exact one (and BHM).

Runs the exact, spiking and BHM mappers on the same scans of the standard
scene and sweeps one spiking knob at a time around a base setting: D, steps
per cycle P, readout cycles W, spike-time jitter, drop-out, and tile size /
length scale (large coordinates over l amplify phase error). For each
setting it records the Pearson r and max abs error of the spiking heatmaps
against the exact heatmaps, the ROC AUC of each mapper against ground truth
(on observed cells), the spikes emitted and the latency per update. Output:
``fidelity.csv``, PNG plots and ``summary.md`` in ``out_dir``.

Theory (phase quantisation): a phase rounded to a step of ``2 pi / P`` and
amplified by ``alpha`` has an error uniform in ``+-alpha pi / P``, so a
similarity keeps ``E[cos e] ~ 1 - (alpha pi / P)^2 / 6``; the plots show it
for the mean amplification of the binding (``alpha^2 = 1 + E[a_x^2 + a_y^2]``
over tile-local coordinates / l, plus the memory and readout roundings).

Example:
    >>> from spikemap.fidelity import sweep
    >>> rows = sweep(axes={"steps_per_cycle": [16, 64]}, dim=256, n_rays=24, poses=2, out_dir=None, progress=False)
    >>> [r["steps_per_cycle"] for r in rows]
    [16, 64]
    >>> rows[1]["pearson_occ"] > rows[0]["pearson_occ"] - 0.05
    True

AUCs are over the observed cells (cells holding at least one scan point,
hit or free), where every mapper has data; BHM fits those points closely, so
its AUC there is near 1 and says little about generalisation between rays.

Run ``python -m spikemap.fidelity --quick`` for a small sweep.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import numpy as np

import spikemap

BASE: dict[str, Any] = {
    "dim": 4096,
    "steps_per_cycle": 256,
    "readout_cycles": 4,
    "jitter": 0,
    "dropout": 0.0,
    "length_scale": 3.0,
    "tiles": 4,
}
"""The base setting (MarsExplorer: D 4096, l 3, 4 tiles; default spiking knobs)."""

DEFAULT_AXES: dict[str, list[Any]] = {
    "dim": [512, 1024, 2048, 4096],
    "steps_per_cycle": [8, 16, 32, 64, 128, 256, 512],
    "readout_cycles": [1, 2, 4, 8],
    "jitter": [0, 1, 2, 4, 8, 16],
    "dropout": [0.0, 0.05, 0.1, 0.2, 0.4],
    "length_scale": [1.0, 2.0, 3.0, 5.0],
    "tiles": [1, 2, 4, 8],
}
"""Values swept per knob (one knob at a time, the others at ``BASE``)."""

QUICK_AXES: dict[str, list[Any]] = {
    "steps_per_cycle": [8, 32, 256],
    "readout_cycles": [1, 4],
    "jitter": [0, 4],
    "dropout": [0.0, 0.2],
    "length_scale": [1.0, 3.0],
}

FIELDS = [
    "knob",
    "dim",
    "steps_per_cycle",
    "readout_cycles",
    "jitter",
    "dropout",
    "length_scale",
    "tiles",
    "pearson_occ",
    "pearson_emp",
    "max_err_occ",
    "max_err_emp",
    "gain_occ",
    "gain_emp",
    "auc_exact",
    "auc_spiking",
    "auc_bhm",
    "spikes_per_update",
    "events_per_update",
    "ms_per_update_spiking",
    "ms_per_update_exact",
    "theory_similarity",
]


def standard_scans(n_rays: int = 90, interpolation: int = 8, poses: Optional[int] = None):
    """Scans of the standard drive (world 40 m x 40 m at 1 m) as ``(scene, [(points, labels)])``."""
    scene = spikemap.Scene.standard()
    drive = spikemap.Scene.standard_drive()
    if poses is not None:
        drive = drive[:poses]
    scans = [scene.simulate_scan(p, n_rays=n_rays, max_range=12.0, interpolation=interpolation) for p in drive]
    return scene, scans


def _observed(scans, shape) -> np.ndarray:
    seen = np.zeros(shape, dtype=bool)
    for pts, _ in scans:
        ix, iy = pts[:, 0].astype(int), pts[:, 1].astype(int)
        ok = (ix >= 0) & (ix < shape[0]) & (iy >= 0) & (iy < shape[1])
        seen[ix[ok], iy[ok]] = True
    return seen


def _run(mapper, scans) -> tuple[float, Any]:
    t0 = time.perf_counter()
    for pts, lab in scans:
        mapper.update(pts, lab)
        mapper.grid()
    return (time.perf_counter() - t0) * 1e3 / len(scans), mapper


def theory_similarity(steps_per_cycle: int, tile_m: float, length_scale: float) -> float:
    """``1 - (alpha pi / P)^2 / 6``: the expected ``cos`` of a phase error
    uniform in ``+-alpha pi / P``. A bound phase carries the axis rounding
    amplified by ``a = x_l / l`` per axis (``a ~ U[0, tile / l]``) plus the
    roundings of the two binders, the memory's spike label and the readout
    delay (one step each): ``alpha^2 = 2 E[a^2] + 4`` (an upper estimate:
    bundling averages the per-point errors)."""
    a2 = (tile_m / length_scale) ** 2 / 3.0
    alpha2 = 4.0 + 2.0 * a2
    return 1.0 - alpha2 * (math.pi / steps_per_cycle) ** 2 / 6.0


class _Progress:
    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled, self.t0 = total, 0, enabled, time.perf_counter()

    def step(self, label: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {label:<28} eta {eta:5.0f} s"
        )
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def sweep(
    axes: Optional[dict[str, Sequence[Any]]] = None,
    base: Optional[dict[str, Any]] = None,
    n_rays: int = 90,
    interpolation: int = 8,
    poses: Optional[int] = None,
    out_dir: Optional[str | Path] = "out/fidelity",
    progress: bool = True,
    **base_overrides: Any,
) -> list[dict[str, Any]]:
    """Runs the sweep and returns one row (dict with ``FIELDS``) per setting.

    Args:
        axes: knob -> values, swept one knob at a time (default ``DEFAULT_AXES``).
        base: the base setting (default ``BASE``); ``base_overrides`` update it.
        n_rays, interpolation, poses: the scans of the standard drive.
        out_dir: where the CSV, plots and summary go (``None``: write nothing).
        progress: show a progress bar on stderr.
    """
    axes = dict(DEFAULT_AXES if axes is None else axes)
    b = dict(BASE if base is None else base)
    b.update(base_overrides)
    scene, scans = standard_scans(n_rays, interpolation, poses)
    bounds = tuple(scene.bounds) if hasattr(scene, "bounds") else (0.0, 40.0, 0.0, 40.0)
    truth = scene.ground_truth(1.0)
    seen = _observed(scans, truth.shape)

    def auc(grid) -> float:
        return float(spikemap.roc_auc(grid[seen], truth[seen]))

    _, bhm = _run(spikemap.Bhm(bounds, 1.0), scans)
    auc_bhm = auc(bhm.grid())
    exact_cache: dict[tuple, tuple] = {}
    settings = [(knob, v) for knob, values in axes.items() for v in values]
    bar = _Progress(len(settings), progress)
    rows = []
    for knob, value in settings:
        s = dict(b)
        s[knob] = value
        key = (s["dim"], s["length_scale"], s["tiles"])
        if key not in exact_cache:
            ms, ex = _run(
                spikemap.VsaOgm(bounds, 1.0, dim=s["dim"], length_scale=s["length_scale"], tiles=s["tiles"]),
                scans,
            )
            exact_cache[key] = (ms, ex.heatmaps(), auc(ex.grid()))
        ms_exact, h_exact, auc_exact = exact_cache[key]
        spk = spikemap.SpikingVsaOgm(
            bounds,
            1.0,
            dim=s["dim"],
            length_scale=s["length_scale"],
            tiles=s["tiles"],
            steps_per_cycle=s["steps_per_cycle"],
            readout_cycles=s["readout_cycles"],
            jitter=s["jitter"],
            dropout=s["dropout"],
        )
        spikes = events = 0
        t0 = time.perf_counter()
        for pts, lab in scans:
            spk.update(pts, lab)
            spk.grid()
            st = spk.stats()
            spikes += st["update_spikes"] + st["readout_spikes"]
            events += st["update_events"] + st["readout_events"]
        ms_spk = (time.perf_counter() - t0) * 1e3 / len(scans)
        h_spk = spk.heatmaps()
        row = {k: s[k] for k in BASE}
        row["knob"] = knob
        for name, e, sp in (("occ", h_exact[0], h_spk[0]), ("emp", h_exact[1], h_spk[1])):
            row[f"pearson_{name}"] = float(np.corrcoef(e.ravel(), sp.ravel())[0, 1])
            row[f"max_err_{name}"] = float(np.max(np.abs(e - sp)))
            # Least-squares gain of spiking on exact: the similarity kept.
            row[f"gain_{name}"] = float(np.sum(e * sp) / max(np.sum(e * e), 1e-300))
        row.update(
            auc_exact=auc_exact,
            auc_spiking=auc(spk.grid()),
            auc_bhm=auc_bhm,
            spikes_per_update=spikes / len(scans),
            events_per_update=events / len(scans),
            ms_per_update_spiking=ms_spk,
            ms_per_update_exact=ms_exact,
            theory_similarity=theory_similarity(s["steps_per_cycle"], 40.0 / s["tiles"], s["length_scale"]),
        )
        rows.append(row)
        bar.step(f"{knob}={value}")
    if out_dir is not None:
        write_outputs(rows, Path(out_dir), b)
    return rows


def write_outputs(rows: list[dict[str, Any]], out: Path, base: dict[str, Any]) -> None:
    """Writes ``fidelity.csv``, the PNG plots and ``summary.md`` to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "fidelity.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in FIELDS})
    plots = plot(rows, out)
    lines = [
        "# Spiking VSA-OGM fidelity",
        "",
        f"Base: {', '.join(f'{k}={v}' for k, v in base.items())}. One knob varied at a time.",
        "Pearson r / max error / gain (least-squares slope, the similarity kept): spiking rate heatmaps against the exact heatmaps (occupied class).",
        "",
        "| knob | value | r occ | max err occ | gain occ | theory | AUC exact | AUC spiking | AUC BHM | spikes/update | ms/update |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['knob']} | {r[r['knob']]} | {r['pearson_occ']:.4f} | {r['max_err_occ']:.4f} | "
            f"{r['gain_occ']:.4f} | {r['theory_similarity']:.4f} | "
            f"{r['auc_exact']:.4f} | {r['auc_spiking']:.4f} | {r['auc_bhm']:.4f} | "
            f"{r['spikes_per_update']:.3g} | {r['ms_per_update_spiking']:.1f} |"
        )
    lines += ["", "Plots: " + ", ".join(p.name for p in plots), ""]
    (out / "summary.md").write_text("\n".join(lines))


def plot(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Fidelity vs steps per cycle / readout cycles / jitter / drop-out / D /
    length scale, and the AUC of the three mappers; returns the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for knob, log in (
        ("steps_per_cycle", True),
        ("readout_cycles", True),
        ("jitter", False),
        ("dropout", False),
        ("dim", True),
        ("length_scale", False),
        ("tiles", False),
    ):
        sel = [r for r in rows if r["knob"] == knob]
        if not sel:
            continue
        x = [r[knob] for r in sel]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
        a1.plot(x, [r["pearson_occ"] for r in sel], "o-", label="Pearson r (occupied)")
        a1.plot(x, [r["pearson_emp"] for r in sel], "s-", label="Pearson r (empty)")
        a1.plot(x, [r["gain_occ"] for r in sel], "d-", label="gain (similarity kept, occupied)")
        if knob in ("steps_per_cycle", "length_scale", "tiles"):
            a1.plot(x, [r["theory_similarity"] for r in sel], "k--", label="theory gain 1-(alpha pi/P)^2/6")
        a1.set_xlabel(knob)
        a1.set_ylabel("spiking vs exact")
        a1.legend(fontsize=8)
        a2.plot(x, [r["auc_exact"] for r in sel], "o-", label="exact")
        a2.plot(x, [r["auc_spiking"] for r in sel], "s-", label="spiking")
        a2.plot(x, [r["auc_bhm"] for r in sel], "^-", label="BHM")
        a2.set_xlabel(knob)
        a2.set_ylabel("ROC AUC vs ground truth")
        a2.legend(fontsize=8)
        if log:
            a1.set_xscale("log", base=2)
            a2.set_xscale("log", base=2)
        fig.suptitle(f"Spiking VSA-OGM fidelity vs {knob}")
        fig.tight_layout()
        p = out / f"fidelity_{knob}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def output_dir(value: str) -> Path:
    """An ``argparse`` type: a folder that exists or can be created (no part
    of the path may be an existing non-folder).

    Example:
        >>> import tempfile, pathlib
        >>> with tempfile.NamedTemporaryFile() as f:
        ...     try:
        ...         output_dir(f.name)
        ...     except argparse.ArgumentTypeError as e:
        ...         print("refused")
        refused
        >>> output_dir("out/fidelity") == pathlib.Path("out/fidelity")
        True
    """
    path = Path(value)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                raise argparse.ArgumentTypeError(f"{part} exists and is not a folder")
            break
    return path


def main(argv: Optional[Iterable[str]] = None) -> int:
    """CLI: ``python -m spikemap.fidelity [--quick] [--out DIR] [--dim D] ...``.
    Bad options end in an argparse error (status 2), not a traceback."""
    from spikemap import InvalidInputError

    ap = argparse.ArgumentParser(prog="spikemap fidelity", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=output_dir, default="out/fidelity", help="output directory")
    ap.add_argument("--quick", action="store_true", help="small sweep (a few settings, fewer scans)")
    ap.add_argument("--dim", type=int, default=None, help="override the base D")
    ap.add_argument("--rays", type=int, default=90, help="rays per scan")
    ap.add_argument("--poses", type=int, default=None, help="use only the first N poses of the drive")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(list(argv) if argv is not None else None)
    overrides = {} if args.dim is None else {"dim": args.dim}
    try:
        rows = sweep(
            axes=QUICK_AXES if args.quick else None,
            n_rays=args.rays,
            poses=args.poses if args.poses is not None else (4 if args.quick else None),
            out_dir=args.out,
            progress=not args.no_progress,
            **overrides,
        )
    except InvalidInputError as exc:
        ap.error(str(exc))
    print(f"{len(rows)} settings -> {args.out}/fidelity.csv, summary.md, fidelity_*.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
