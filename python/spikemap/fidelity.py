"""Fidelity study: the spiking VSA-OGM mapper against the exact one (and BHM).

Runs the exact, spiking and BHM mappers on the same scans of the standard
scene and sweeps one spiking knob at a time around a base setting: D, steps
per cycle P, readout cycles W (with drop-out on, so that averaging has
something to remove), spike-time jitter (ms), drop-out, payload bits, weight
bits, length scale and tiles. For each setting it records the Pearson r and
max abs error of the spiking heatmaps against the exact heatmaps, how far
the decoded grids differ (largest difference, share of cells beyond
:data:`GRID_TOLERANCE`), the ROC
AUC of each mapper against ground truth (on observed cells), the spikes and
synaptic events the engine counted and the latency per update, and the
predicted ``1 - r`` (:func:`predict_one_minus_r`). Output: ``fidelity.csv``,
PNG plots (``1 - r`` on a log axis, measured and predicted) and
``summary.md`` in ``out_dir``.

Theory (:func:`noise_variance`, :func:`predict_one_minus_r`): the spiking
heatmap of a cell is ``h(c) = sum_k w_k |M_k| cos(theta_k - psi_k(c)) /
(D ||M||)``. A zero-mean phase error of variance ``s2`` on the terms (or a
relative amplitude error of variance ``s2``) adds to ``h`` a noise of
variance ``s2 / D`` (half-spectrum weights ``w_k = 2``; ``sin^2`` and
``cos^2`` average 1/2 over cells), so with the exact heatmap's variance
``V`` over the map and the fraction ``f`` of cells in tiles that hold
points, ``r = (1 + f N / V)^(-1/2)`` for the total noise variance ``N``.
The sources:

=====================  ===========================================================
rounding to steps      three roundings of ``2 pi / P`` each (x and y fractional
                       binders, the memory's spike step; the readout takes the
                       cell phase as weights, not delays): ``3 (2 pi / P)^2 / 12``
rounded axis phases    encoder and readout share the rounded axis phases, so a
                       term's error is the rounding times the point-cell distance
                       over ``l`` per axis: ``(t^2 / 3) (2 pi / P)^2 / 12`` for a
                       tile of ``t`` length scales (points and cells uniform)
rate coding            the signed count over ``L = W P`` steps rounds:
                       ``1 / (12 L^2)`` (added to ``N``, not divided by ``D``)
jitter                 ``(2 pi / P)^2 Var(round(U(-j, j) / dt))`` on the binding
                       spikes plus ``1 / W`` of it on the memory relays
drop-out ``d``         ``d / (1 - d)`` on the binding spikes plus
                       ``d / ((1 - d) W)`` on the memory relays
payload bits ``B``     graded payloads rounded to ``B`` significant bits, relative
                       error variance ``e_B = (3 / (2 ln 2)) 4^-B / 12`` (mantissa
                       log-uniform): on the memory payloads and on the
                       demodulators' sums an error ``e_B`` each; on the points' values ``x / l`` a phase error
                       ``(t^2 / 3) e_B (pi^2 / 3)`` per axis (times the bin's
                       signed axis phase, uniform in ``[-pi, pi)``)
weight bits ``B``      the readout weights ``w cos psi``, ``w sin psi`` rounded to
                       ``B`` bits: an error ``e_B`` per term (the kick weights
                       are a common gain and phase: no change in r)
=====================  ===========================================================

Phase errors of total variance ``s2`` enter as ``exp(s2) - 1`` (the noise
over the squared mean gain ``E[cos e]^2`` of a Gaussian error; ``~ s2`` when
small). The per-point terms (binders, binding jitter and drop-out, the
points' payloads) assume the points of a tile add incoherently (``|M_k|^2 ~
n``). On the quick sweep (standard scene, D 1024, two poses) measured over
predicted ``1 - r`` lies in 0.6-1.3 for the occupied class under jitter,
drop-out, readout cycles and weight bits, but 2-4 at P <= 64 and at 2-4
payload bits (a phase error the model misses); the empty class lies in
0.2-1.3 (the per-point terms overestimate its noise), 2.5-4 at P = 8 and
2-4 payload bits.

Example:
    >>> from spikemap.fidelity import sweep
    >>> rows = sweep(axes={"steps_per_cycle": [16, 64]}, dim=256, n_rays=24, poses=2, out_dir=None, progress=False)
    >>> [r["steps_per_cycle"] for r in rows]
    [16, 64]
    >>> rows[1]["pearson_occ"] > rows[0]["pearson_occ"]
    True

AUCs are over the observed cells (cells holding at least one scan point,
hit or free), where every mapper has data; BHM fits those points closely, so
its AUC there is near 1 and says little about generalisation between rays.

Run ``spikemap fidelity --quick`` for a small sweep.
"""

from __future__ import annotations

import argparse
import csv
import inspect
import math
import time
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import numpy as np

import spikemap
from spikemap.runfiles import output_dir

BASE: dict[str, Any] = {
    "dim": 4096,
    "steps_per_cycle": 256,
    "readout_cycles": 4,
    "jitter_ms": 0.0,
    "dropout": 0.0,
    "payload_bits": 0,
    "weight_bits": 0,
    "max_delay_steps": 0,
    "length_scale": 3.0,
    "tiles": 4,
}
"""The base setting (MarsExplorer: D 4096, l 3, 4 tiles; default spiking knobs)."""

KNOB_BASE: dict[str, dict[str, Any]] = {"readout_cycles": {"dropout": 0.2}}
"""Base overrides while one knob is swept: W with drop-out on, so that the
readout's averaging over cycles has noise to remove."""

DEFAULT_AXES: dict[str, list[Any]] = {
    "dim": [512, 1024, 2048, 4096, 8192],
    "steps_per_cycle": [8, 16, 32, 64, 128, 256, 512],
    "readout_cycles": [1, 2, 4, 8, 16],
    "jitter_ms": [0.0, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0],
    "dropout": [0.0, 0.05, 0.1, 0.2, 0.4],
    "payload_bits": [2, 3, 4, 6, 8, 16, 0],
    "weight_bits": [2, 3, 4, 8, 16, 0],
    "max_delay_steps": [32, 64, 128, 0],
    "length_scale": [1.0, 2.0, 3.0, 5.0],
    "tiles": [1, 2, 4, 8],
}
"""Values swept per knob (one knob at a time, the others at ``BASE``;
bits 0 means full f64 precision, ``max_delay_steps`` 0 no delay limit:
smaller limits build the one-cycle delays from relay chains, which pass
spikes on exactly, so r stays, as predicted, and the event count grows)."""

QUICK_AXES: dict[str, list[Any]] = {
    "steps_per_cycle": [8, 16, 64, 256],
    "readout_cycles": [1, 2, 4, 8],
    "jitter_ms": [0.0, 0.1, 0.5, 2.0],
    "dropout": [0.0, 0.1, 0.2, 0.4],
    "payload_bits": [2, 4, 8, 0],
    "weight_bits": [2, 4, 8, 0],
    "max_delay_steps": [32, 64, 128, 0],
    "dim": [512, 1024, 2048, 4096],
    "length_scale": [1.0, 2.0, 3.0, 5.0],
    "tiles": [1, 2, 4, 8],
}
"""The quick sweep: four values per knob."""

FIELDS = [
    "knob",
    *BASE,
    "pearson_occ",
    "pearson_emp",
    "theory_one_minus_r_occ",
    "theory_one_minus_r_emp",
    "max_err_occ",
    "max_err_emp",
    "grid_max_err",
    "grid_cells_differing",
    "gain_occ",
    "gain_emp",
    "auc_exact",
    "auc_spiking",
    "auc_bhm",
    "spikes_per_update",
    "events_per_update",
    "ms_per_update_spiking",
    "ms_per_update_exact",
]

GRID_TOLERANCE = 1e-3
"""A grid cell whose spiking value is further than this from the exact
one counts as differing (``grid_cells_differing``): the decoded grid, what
an agent observes, amplifies heatmap error where the decoder's entropy
classes switch."""

BIT_KNOBS = ("payload_bits", "weight_bits")
FULL_PRECISION_BITS = 53
"""Where bits = 0 (full f64 precision) is drawn on a bits axis."""


def standard_scans(n_rays: int = 90, interpolation: int = 8, poses: Optional[int] = None):
    """Scans of the standard drive (world 40 m x 40 m at 1 m) as ``(scene, [(points, labels)])``;
    ``poses``: only the drive's first poses (``>= 1``; ``None``: all).

    Raises:
        spikemap.InvalidParameterError: for ``poses < 1``.
    """
    if poses is not None and poses < 1:
        raise spikemap.InvalidParameterError(f"poses must be >= 1 (or None for the whole drive), got {poses}")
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


def jitter_step_variance(jitter_ms: float, dt_ms: float) -> float:
    """``Var(round(u / dt))`` for ``u`` uniform in ``[-jitter_ms, jitter_ms]``
    (the engine's per-spike jitter in steps).

    >>> jitter_step_variance(0.0, 0.1)
    0.0
    >>> round(jitter_step_variance(0.1, 0.1), 4)  # steps -1, 0, 1 with 1/4, 1/2, 1/4
    0.5
    """
    a = jitter_ms / dt_ms
    if a <= 0.0:
        return 0.0
    n = int(math.floor(a + 0.5))
    k = np.arange(-n, n + 1, dtype=np.float64)
    prob = (np.minimum(k + 0.5, a) - np.maximum(k - 0.5, -a)) / (2.0 * a)
    return float(np.sum(prob * k * k))


def noise_variance(
    dim: int,
    steps_per_cycle: int,
    readout_cycles: int,
    jitter_ms: float = 0.0,
    dropout: float = 0.0,
    payload_bits: int = 0,
    dt_ms: float = 0.1,
    tile_over_l: float = 0.0,
    weight_bits: int = 0,
) -> float:
    """Variance the spiking pipeline adds to a heatmap value of a filled
    tile of ``tile_over_l`` length scales (see the module docs for the
    sources).

    >>> v256 = noise_variance(4096, 256, 4)
    >>> v16 = noise_variance(4096, 16, 4)
    >>> v16 > 100 * v256
    True
    """
    p, w = float(steps_per_cycle), float(readout_cycles)
    step = 2.0 * math.pi / p
    a2 = tile_over_l**2 / 3.0  # E[(x / l)^2] over a tile, per axis
    phase = (3.0 + a2) * step * step / 12.0
    phase += step * step * jitter_step_variance(jitter_ms, dt_ms) * (1.0 + 1.0 / w)
    amplitude = 0.0
    if dropout > 0.0:
        amplitude += dropout / (1.0 - dropout) * (1.0 + 1.0 / w) if dropout < 1.0 else math.inf
    if payload_bits > 0:
        rel = _rounding_variance(payload_bits)
        amplitude += 2.0 * rel
        phase += 2.0 * a2 * rel * math.pi**2 / 3.0
    if weight_bits > 0:
        amplitude += _rounding_variance(weight_bits)
    rate = 1.0 / (12.0 * (w * p) ** 2)
    return (math.expm1(phase) + amplitude) / dim + rate


def _rounding_variance(bits: int) -> float:
    """Relative error variance of rounding to ``bits`` significant bits
    (mantissa log-uniform).

    >>> f"{_rounding_variance(8):.3e}"
    '2.752e-06'
    """
    return 1.5 / math.log(2.0) * 4.0 ** (-bits) / 12.0


def predict_one_minus_r(exact_heatmap: np.ndarray, noise_var: float) -> float:
    """``1 - r`` predicted for a spiking heatmap that is ``exact_heatmap``
    plus a noise of variance ``noise_var`` on the cells of filled tiles
    (the nonzero cells of the exact map): ``r = (1 + f N / V)^(-1/2)``.

    >>> h = np.zeros((10, 10)); h[:5] = np.linspace(-1, 1, 50).reshape(5, 10)
    >>> f"{predict_one_minus_r(h, 1e-4):.2e}"
    '1.44e-04'
    """
    h = np.asarray(exact_heatmap, dtype=np.float64)
    var = float(np.var(h))
    if var == 0.0:
        return float("nan")
    filled = float(np.mean(h != 0.0))
    return 1.0 - (1.0 + filled * noise_var / var) ** -0.5


def _settings(axes: dict[str, Sequence[Any]], base: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    out = []
    for knob, values in axes.items():
        for v in values:
            s = dict(base)
            s.update(KNOB_BASE.get(knob, {}))
            s[knob] = v
            out.append((knob, s))
    return out


def _knobs(mapper: type) -> set[str]:
    """Keyword settings of a mapper's constructor (its signature, read
    from the bindings), less the world it maps."""
    return set(inspect.signature(mapper).parameters) - {"world_bounds", "resolution"}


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
        progress: show a tqdm progress bar on stderr.
    """
    axes = dict(DEFAULT_AXES if axes is None else axes)
    b = dict(BASE if base is None else base)
    b.update(base_overrides)
    unknown = sorted(set(axes) - set(BASE))
    if unknown:
        raise spikemap.InvalidParameterError(f"unknown fidelity knob(s) {unknown}; known: {list(BASE)}")
    # A swept knob takes the axis' values at every setting, so a base value
    # given for it would be ignored without a word.
    both = sorted(set(axes) & set(base_overrides))
    if both:
        raise spikemap.InvalidParameterError(
            f"knob(s) {both} are swept and also given a base value; drop one of the two"
        )
    # Checked before the drive: a misspelt setting would otherwise fail
    # only after the BHM pass.
    spiking_knobs, exact_knobs = _knobs(spikemap.SpikingVsaOgm), _knobs(spikemap.VsaOgm)
    foreign = sorted(set(b) - spiking_knobs)
    if foreign:
        raise spikemap.InvalidParameterError(
            f"unknown setting(s) {foreign}; SpikingVsaOgm takes {sorted(spiking_knobs)}")
    scene, scans = standard_scans(n_rays, interpolation, poses)
    bounds = tuple(scene.world_bounds)
    truth = scene.ground_truth(1.0)
    seen = _observed(scans, truth.shape)

    def auc(grid) -> float:
        # NaN where the drive observes one class only (no ROC curve).
        value = spikemap.roc_auc(grid[seen], truth[seen])
        return math.nan if value is None else float(value)

    _, bhm = _run(spikemap.Bhm(bounds, 1.0), scans)
    auc_bhm = auc(bhm.grid())
    exact_cache: dict[tuple, tuple] = {}
    settings = _settings(axes, b)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(settings), desc="fidelity", unit="setting")
    rows = []
    for knob, s in settings:
        if bar is not None:
            bar.set_postfix_str(f"{knob}={s[knob]}")
        # The reference shares every setting the exact mapper has (a seed or
        # a decoder given to the spiking one only would compare unlike maps).
        shared = {k: v for k, v in s.items() if k in exact_knobs}
        key = repr(sorted(shared.items()))
        if key not in exact_cache:
            ms, ex = _run(spikemap.VsaOgm(bounds, 1.0, **shared), scans)
            g = np.asarray(ex.grid())
            exact_cache[key] = (ms, ex.heatmaps(), auc(g), g)
        ms_exact, h_exact, auc_exact, g_exact = exact_cache[key]
        spk = spikemap.SpikingVsaOgm(bounds, 1.0, **s)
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
        nv = noise_variance(
            s["dim"], s["steps_per_cycle"], s["readout_cycles"], s["jitter_ms"], s["dropout"], s["payload_bits"],
            spk.dt_ms, spk.tile_shape[1] * spk.resolution / s["length_scale"], s["weight_bits"],
        )
        row: dict[str, Any] = {k: s[k] for k in BASE}
        row["knob"] = knob
        for name, e, sp in (("occ", h_exact[0], h_spk[0]), ("emp", h_exact[1], h_spk[1])):
            r = spikemap.pearson(e.ravel(), sp.ravel())
            row[f"pearson_{name}"] = float("nan") if r is None else float(r)
            row[f"theory_one_minus_r_{name}"] = predict_one_minus_r(e, nv)
            row[f"max_err_{name}"] = float(np.max(np.abs(e - sp)))
            # Least-squares gain of spiking on exact: the similarity kept.
            row[f"gain_{name}"] = float(np.sum(e * sp) / max(np.sum(e * e), 1e-300))
        g_spk = np.asarray(spk.grid())
        grid_err = np.abs(g_exact - g_spk)
        row.update(
            grid_max_err=float(grid_err.max()),
            grid_cells_differing=float(np.mean(grid_err > GRID_TOLERANCE)),
            auc_exact=auc_exact,
            auc_spiking=auc(g_spk),
            auc_bhm=auc_bhm,
            spikes_per_update=spikes / len(scans),
            events_per_update=events / len(scans),
            ms_per_update_spiking=ms_spk,
            ms_per_update_exact=ms_exact,
        )
        rows.append(row)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if out_dir is not None:
        write_outputs(rows, Path(out_dir), b)
    return rows


def _value(row: dict[str, Any]) -> str:
    v = row[row["knob"]]
    if v == 0 and row["knob"] in BIT_KNOBS:
        return "f64"
    return "none" if v == 0 and row["knob"] == "max_delay_steps" else str(v)


def _x(knob: str, row: dict[str, Any]) -> float:
    """Where a row is drawn on its knob's axis (no limit: at one cycle,
    the longest delay the mapper uses)."""
    v = row[knob]
    if v == 0 and knob in BIT_KNOBS:
        return FULL_PRECISION_BITS
    if v == 0 and knob == "max_delay_steps":
        return row["steps_per_cycle"]
    return v


def write_outputs(rows: list[dict[str, Any]], out: Path, base: dict[str, Any]) -> None:
    """Writes ``fidelity.csv``, the PNG plots and ``summary.md`` to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "fidelity.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in FIELDS})
    plots = plot(rows, out)
    overrides = "; ".join(f"while {k} is swept: {v}" for k, v in KNOB_BASE.items())
    lines = [
        "# Spiking VSA-OGM fidelity",
        "",
        f"Base: {', '.join(f'{k}={v}' for k, v in base.items())} ({overrides}). One knob varied at a time.",
        "1 - r: one minus the Pearson r of the spiking rate heatmaps against the exact heatmaps "
        "(measured, and predicted by the noise model of `spikemap.fidelity`); gain: least-squares slope "
        "(the similarity kept); grid: the decoded grid an agent observes, largest difference and share "
        f"of cells differing by more than {GRID_TOLERANCE:g}; AUCs on the observed cells.",
        "",
        "| knob | value | 1 - r occ | predicted | 1 - r emp | predicted | gain occ | max err occ "
        "| grid max err | grid cells differing | AUC exact | AUC spiking | AUC BHM | spikes/update "
        "| events/update | ms/update |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['knob']} | {_value(r)} | {1 - r['pearson_occ']:.3e} | {r['theory_one_minus_r_occ']:.3e} | "
            f"{1 - r['pearson_emp']:.3e} | {r['theory_one_minus_r_emp']:.3e} | {r['gain_occ']:.4f} | "
            f"{r['max_err_occ']:.4f} | {r['grid_max_err']:.4f} | {r['grid_cells_differing']:.2%} | "
            f"{r['auc_exact']:.4f} | {r['auc_spiking']:.4f} | {r['auc_bhm']:.4f} | "
            f"{r['spikes_per_update']:.4g} | {r['events_per_update']:.4g} | {r['ms_per_update_spiking']:.1f} |"
        )
    lines += ["", "Plots: " + ", ".join(p.name for p in plots), ""]
    (out / "summary.md").write_text("\n".join(lines))


LOG_X = ("steps_per_cycle", "readout_cycles", "dim", "max_delay_steps")


def plot(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """One figure per swept knob: ``1 - r`` (log axis) measured and
    predicted for both classes, and the AUC of the three mappers; returns
    the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for knob in BASE:
        sel = [r for r in rows if r["knob"] == knob]
        if not sel:
            continue
        x = [_x(knob, r) for r in sel]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.0))
        for cls, marker, color in (("occ", "o", "C0"), ("emp", "s", "C1")):
            word = "occupied" if cls == "occ" else "empty"
            a1.plot(x, [max(1 - r[f"pearson_{cls}"], 1e-12) for r in sel], marker + "-", color=color,
                    label=f"measured ({word})")
            a1.plot(x, [r[f"theory_one_minus_r_{cls}"] for r in sel], "--", color=color,
                    label=f"predicted ({word})")
        a1.set_yscale("log")
        a1.set_xlabel(knob)
        a1.set_ylabel("1 - Pearson r (spiking vs exact)")
        a1.grid(True, which="both", alpha=0.3)
        a1.legend(fontsize=8)
        a2.plot(x, [r["auc_exact"] for r in sel], "o-", label="exact VSA-OGM")
        a2.plot(x, [r["auc_spiking"] for r in sel], "s-", label="spiking VSA-OGM")
        a2.plot(x, [r["auc_bhm"] for r in sel], "^-", label="BHM")
        a2.set_xlabel(knob)
        a2.set_ylabel("ROC AUC vs ground truth (observed cells)")
        a2.legend(fontsize=8)
        for a in (a1, a2):
            if knob in LOG_X:
                a.set_xscale("log", base=2)
            if knob in BIT_KNOBS or knob == "max_delay_steps":
                a.set_xticks(x, [_value(r) for r in sel])
        extra = ", ".join(f"{k}={v}" for k, v in KNOB_BASE.get(knob, {}).items())
        fig.suptitle(f"Spiking VSA-OGM fidelity vs {knob}" + (f" ({extra})" if extra else ""))
        fig.tight_layout()
        p = out / f"fidelity_{knob}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def main(argv: Optional[Iterable[str]] = None) -> int:
    """CLI: ``spikemap fidelity [--quick] [--out DIR] [--dim D] ...``.
    Bad options end in an argparse error (status 2), not a traceback."""
    from spikemap import InvalidInputError
    from spikemap._extras import MissingExtraError, require

    ap = argparse.ArgumentParser(prog="spikemap fidelity", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", type=output_dir, default="out/fidelity", help="output directory")
    ap.add_argument("--quick", action="store_true", help="small sweep (four values per knob, four poses)")
    ap.add_argument("--knobs", nargs="+", default=None, choices=list(BASE), help="sweep only these knobs")
    ap.add_argument("--dim", type=int, default=None, help="override the base D")
    ap.add_argument("--rays", type=int, default=90, help="rays per scan")
    ap.add_argument("--poses", type=int, default=None, help="use only the first N poses of the drive")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(list(argv) if argv is not None else None)
    try:
        require("plots", "spikemap fidelity")
    except MissingExtraError as exc:
        ap.error(str(exc))
    overrides = {} if args.dim is None else {"dim": args.dim}
    axes = dict(QUICK_AXES if args.quick else DEFAULT_AXES)
    if args.knobs:
        axes = {k: axes[k] for k in args.knobs}
    try:
        rows = sweep(
            axes=axes,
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
