"""The spike raster examples run and write their figures."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def load_examples():
    spec = importlib.util.spec_from_file_location("spiking_rasters", ROOT / "examples" / "spiking_rasters.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_spiking_rasters_write_three_pngs(tmp_path):
    pytest.importorskip("matplotlib")
    paths = load_examples().main(tmp_path, quick=True)
    assert [p.name for p in paths] == ["spiking_encoding.png", "spiking_memory.png", "spiking_readout.png"]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
