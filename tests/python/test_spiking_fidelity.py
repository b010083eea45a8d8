"""The fidelity sweep: rows, CSV, plots, summary; the noise model predicts
the measured 1 - r; coarse phases cost fidelity."""

import csv
import math

import numpy as np
import pytest

from spikemap import fidelity


def test_sweep_writes_outputs_and_the_theory_predicts_r(tmp_path):
    pytest.importorskip("matplotlib")
    rows = fidelity.sweep(
        axes={"steps_per_cycle": [8, 16, 64], "dropout": [0.0, 0.3], "payload_bits": [2]},
        dim=256,
        n_rays=20,
        poses=2,
        out_dir=tmp_path,
        progress=False,
    )
    assert [(r["knob"], r[r["knob"]]) for r in rows] == [
        ("steps_per_cycle", 8),
        ("steps_per_cycle", 16),
        ("steps_per_cycle", 64),
        ("dropout", 0.0),
        ("dropout", 0.3),
        ("payload_bits", 2),
    ]
    p8, p16, p64 = rows[0], rows[1], rows[2]
    # r falls as the phase resolution falls, as predicted.
    assert p64["pearson_occ"] > p16["pearson_occ"] > p8["pearson_occ"]
    assert p64["theory_one_minus_r_occ"] < p16["theory_one_minus_r_occ"] < p8["theory_one_minus_r_occ"]
    # Where the predicted noise dominates, the prediction holds within a factor 3.
    for r in (p8, p16, rows[4], rows[5]):
        for cls in ("occ", "emp"):
            ratio = (1.0 - r[f"pearson_{cls}"]) / r[f"theory_one_minus_r_{cls}"]
            assert 1 / 3 < ratio < 3, (r["knob"], r[r["knob"]], cls, ratio)
    assert rows[4]["max_err_occ"] > rows[3]["max_err_occ"]
    # The decoded grid follows: drop-out moves more cells, coarse phases
    # more than fine ones; the share is a share.
    assert rows[4]["grid_cells_differing"] > rows[3]["grid_cells_differing"]
    assert p8["grid_max_err"] > p64["grid_max_err"]
    assert all(0.0 <= r["grid_cells_differing"] <= 1.0 for r in rows)
    with open(tmp_path / "fidelity.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows) and set(fidelity.FIELDS) == set(table[0])
    summary = (tmp_path / "summary.md").read_text()
    assert f"{1 - p8['pearson_occ']:.3e}" in summary and "| payload_bits | 2 |" in summary
    for name in ("fidelity_steps_per_cycle.png", "fidelity_dropout.png", "fidelity_payload_bits.png"):
        assert (tmp_path / name).stat().st_size > 5000


def test_noise_model_terms():
    base = fidelity.noise_variance(4096, 256, 4)
    # Rounding: three roundings of 2 pi / P over D, plus the rate coding's count rounding.
    want = 3 * (2 * math.pi / 256) ** 2 / 12 / 4096 + 1 / (12 * 1024**2)
    assert base == pytest.approx(want, rel=1e-4)
    # More readout cycles remove the relay part of the drop-out only.
    d1 = fidelity.noise_variance(4096, 256, 1, dropout=0.2) - fidelity.noise_variance(4096, 256, 1)
    d8 = fidelity.noise_variance(4096, 256, 8, dropout=0.2) - fidelity.noise_variance(4096, 256, 8)
    assert d1 == pytest.approx(2 * 0.25 / 4096) and d8 == pytest.approx(1.125 * 0.25 / 4096)
    # Jitter of one step's width: steps -1, 0, 1 with probabilities 1/4, 1/2, 1/4.
    assert fidelity.jitter_step_variance(0.1, 0.1) == pytest.approx(0.5)
    assert fidelity.jitter_step_variance(1.0, 0.1) == pytest.approx(100 / 3 + 1 / 12, rel=0.02)
    # Weight bits now carry the cell phase: they add a per-term error.
    w8 = fidelity.noise_variance(4096, 256, 4, weight_bits=8) - base
    assert w8 == pytest.approx(1.5 / math.log(2) * 4.0**-8 / 12 / 4096)
    h = np.zeros((4, 4))
    assert math.isnan(fidelity.predict_one_minus_r(h, 1e-3))


def test_main_parses_arguments():
    with pytest.raises(SystemExit):
        fidelity.main(["--bogus"])
    with pytest.raises(SystemExit):
        fidelity.main(["--knobs", "no_such_knob"])
    with pytest.raises(fidelity.spikemap.InvalidParameterError):
        fidelity.sweep(axes={"jitter": [0]}, out_dir=None, progress=False)
    # No poses (a division by zero) or a negative count (a slice from the
    # end): refused before any setting runs, as an argparse error.
    for poses in ("0", "-3"):
        with pytest.raises(SystemExit) as exit_:
            fidelity.main(["--poses", poses, "--knobs", "dim", "--no-progress"])
        assert exit_.value.code == 2
    with pytest.raises(fidelity.spikemap.InvalidParameterError, match="poses"):
        fidelity.standard_scans(poses=0)
    # A base value for a swept knob was ignored without a word (`--dim 0
    # --knobs dim` ran the dim sweep as if no --dim were given).
    with pytest.raises(fidelity.spikemap.InvalidParameterError, match=r"\['dim'\] are swept and also given"):
        fidelity.sweep(axes={"dim": [256]}, dim=0, out_dir=None, progress=False)
    with pytest.raises(SystemExit) as exit_:
        fidelity.main(["--dim", "0", "--knobs", "dim", "--no-progress"])
    assert exit_.value.code == 2


def test_delay_limits_cost_events_not_fidelity(tmp_path):
    pytest.importorskip("matplotlib")
    capped, free = fidelity.sweep(
        axes={"max_delay_steps": [32, 0]}, dim=256, n_rays=20, poses=2, out_dir=tmp_path, progress=False
    )
    # Relay chains pass every spike on exactly: the same maps, more events.
    for key in ("pearson_occ", "pearson_emp", "max_err_occ", "theory_one_minus_r_occ"):
        assert capped[key] == free[key], key
    assert capped["events_per_update"] > free["events_per_update"]
    assert capped["spikes_per_update"] > free["spikes_per_update"]
    summary = (tmp_path / "summary.md").read_text()
    assert "| max_delay_steps | 32 |" in summary and "| max_delay_steps | none |" in summary
    assert (tmp_path / "fidelity_max_delay_steps.png").stat().st_size > 5000


def test_settings_both_mappers_have_reach_the_exact_reference_too(monkeypatch):
    # A seed or decoder radius given to the sweep reaches the exact
    # reference too: else the rows compare the spiking map with another.
    built = []
    real_run = fidelity._run

    def run(mapper, scans):
        built.append(mapper)
        return real_run(mapper, scans)

    monkeypatch.setattr(fidelity, "_run", run)
    (row,) = fidelity.sweep(axes={"steps_per_cycle": [64]}, dim=128, n_rays=16, poses=1, out_dir=None,
                            progress=False, seed=5, entropy_radius=(2, 2))
    (exact,) = [m for m in built if isinstance(m, fidelity.spikemap.VsaOgm)]
    assert (exact.seed, exact.entropy_radius) == (5, (2, 2))
    assert row["pearson_occ"] > 0.99  # like with like
    # A misspelt setting is refused before the drive runs.
    built.clear()
    with pytest.raises(fidelity.spikemap.InvalidParameterError, match=r"unknown setting\(s\) \['dimm'\]"):
        fidelity.sweep(axes={"steps_per_cycle": [64]}, dimm=3, out_dir=None, progress=False)
    assert built == []


def test_a_drive_that_observes_one_class_only_gives_nan_auc_not_a_crash():
    (row,) = fidelity.sweep(axes={"steps_per_cycle": [16]}, dim=64, n_rays=1, poses=1, out_dir=None,
                            progress=False)
    assert all(math.isnan(row[k]) for k in ("auc_exact", "auc_spiking", "auc_bhm"))
    assert row["spikes_per_update"] > 0
