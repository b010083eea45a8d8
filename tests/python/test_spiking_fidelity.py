"""The fidelity sweep: rows, CSV, plots, summary; coarse phases cost fidelity."""

import csv

import pytest

from spikemap import fidelity


def test_sweep_writes_outputs_and_orders_fidelity(tmp_path):
    pytest.importorskip("matplotlib")
    rows = fidelity.sweep(
        axes={"steps_per_cycle": [8, 64], "dropout": [0.0, 0.3]},
        dim=512,
        n_rays=30,
        poses=3,
        out_dir=tmp_path,
        progress=False,
    )
    assert [(r["knob"], r[r["knob"]]) for r in rows] == [
        ("steps_per_cycle", 8),
        ("steps_per_cycle", 64),
        ("dropout", 0.0),
        ("dropout", 0.3),
    ]
    coarse, fine = rows[0], rows[1]
    assert fine["pearson_occ"] > coarse["pearson_occ"]
    assert fine["gain_occ"] > coarse["gain_occ"]
    # Phase quantisation costs similarity on the scale of the estimate
    # 1 - (alpha pi / P)^2 / 6 (an upper estimate of the loss for a bundle).
    est_loss = 1.0 - coarse["theory_similarity"]
    loss = 1.0 - coarse["gain_occ"]
    assert 0.3 * est_loss < loss < est_loss + 0.1
    assert rows[3]["max_err_occ"] > rows[2]["max_err_occ"]
    with open(tmp_path / "fidelity.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 4 and set(fidelity.FIELDS) == set(table[0])
    for name in ("fidelity_steps_per_cycle.png", "fidelity_dropout.png", "summary.md"):
        assert (tmp_path / name).stat().st_size > 500


def test_main_parses_arguments(tmp_path):
    with pytest.raises(SystemExit):
        fidelity.main(["--bogus"])
