"""The phase raster example writes its PNG and shows the expected spikes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from spikemap import examples  # noqa: E402
from spikemap.snn import phase_to_position  # noqa: E402


def test_phase_raster_png_and_spike_counts(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert examples.main(["phase_raster", "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out.split(": ", 1)[1])
    png = Path(summary["png"])
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000

    p = examples.PHASE_RASTER
    P = int(round(p["period_ms"] / p["dt_ms"]))
    dim, cycles = p["dim"], p["cycles"]
    rng = np.random.default_rng(p["seed"])
    xa = phase_to_position(rng.random(dim), P)
    xb = phase_to_position(rng.random(dim), P)
    # Inputs arrive from cycle 1 on (whole-cycle delay); the first output of
    # a phase-sum neuron is at P + x_a + x_b, then one per cycle.
    first = P + xa + xb
    want_bind = int(np.sum((cycles * P - 1 - first) // P + 1))
    counts = summary["counts"]
    assert counts == {"A": dim * cycles, "B": dim * cycles, "A*B": want_bind, "items": 3, "bundle": cycles - 2}
    assert summary["bind_exact"]
    z = np.sum(np.exp(2j * np.pi * np.array(p["bundle_phases"])))
    psi = np.mod(np.angle(z) / (2 * np.pi), 1.0)
    np.testing.assert_allclose(summary["bundle_phase"], psi, atol=1.0 / P)
    np.testing.assert_allclose(summary["bundle_payload"], abs(z), rtol=1e-9)


def test_listing_and_unknown_names(capsys: pytest.CaptureFixture) -> None:
    assert examples.main(["--list"]) == 0
    assert "phase_raster" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        examples.main(["no_such_example"])
