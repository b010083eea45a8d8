"""The spiking VSA-OGM mapper from Python: fidelity against the exact mapper,
spikes per population, rate grid, errors, state files, factory."""

import pickle

import numpy as np
import pytest

import spikemap

BOUNDS = (0.0, 16.0, 0.0, 16.0)


def points(n: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 16.0, size=(n, 2))
    labels = (np.arange(n) % 3 != 0).astype(np.uint8)
    return pts, labels


def test_rate_grid_tracks_the_exact_heatmaps():
    pts, lab = points()
    exact = spikemap.VsaOgm(BOUNDS, 1.0, dim=512, length_scale=2.0, tiles=2, seed=3)
    spk = spikemap.SpikingVsaOgm(BOUNDS, 1.0, dim=512, length_scale=2.0, tiles=2, seed=3)
    exact.update(pts, lab)
    spk.update(pts, lab)
    he = exact.heatmaps()
    rates = spk.rate_grid()
    for e, s in zip(he, rates):
        assert np.corrcoef(e.ravel(), s.ravel())[0, 1] > 0.99
    # The rate grid is what the decoder sees.
    np.testing.assert_array_equal(rates[0], spk.heatmaps()[0])
    assert spk.grid().shape == (16, 16)


def test_spikes_per_population_and_engine_path_agree():
    pts, lab = points(5, 1)
    kwargs = dict(dim=32, length_scale=2.0, tiles=2, steps_per_cycle=16, readout_cycles=2, record_spikes=True)
    fast = spikemap.SpikingVsaOgm(BOUNDS, 1.0, **kwargs)
    plain = spikemap.SpikingVsaOgm(BOUNDS, 1.0, path="engine", **kwargs)
    for m in (fast, plain):
        m.update(pts, lab)
        m.grid()
    sf, sp = fast.spikes(), plain.spikes()
    assert {"axis_x", "frac_x", "frac_y", "bind"} <= set(sf)
    assert any(k.startswith("memory/") for k in sf) and any(k.startswith("readout/") for k in sf)
    ids, steps, payloads = sf["bind"]
    assert ids.dtype == np.uint32 and steps.dtype == np.uint64 and len(ids) == 5 * 17
    for name in ("frac_x", "frac_y", "bind"):
        a = sorted(zip(sf[name][1].tolist(), sf[name][0].tolist()))
        b = sorted(zip(sp[name][1].tolist(), sp[name][0].tolist()))
        assert a == b, name
    np.testing.assert_array_equal(fast.rate_grid()[0], plain.rate_grid()[0])
    st = fast.stats()
    assert st["update_spikes"] > 0 and st["readout_events"] > 0


def test_bad_parameters_raise_typed_errors():
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.SpikingVsaOgm(BOUNDS, 1.0, steps_per_cycle=2)
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.SpikingVsaOgm(BOUNDS, 1.0, dropout=2.0)
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.SpikingVsaOgm(BOUNDS, 1.0, path="euler")
    m = spikemap.SpikingVsaOgm(BOUNDS, 1.0, dim=64, tiles=2)
    with pytest.raises(ValueError):
        m.update(np.zeros((3, 3)), np.zeros(3, dtype=np.uint8))


def test_state_round_trip_pickle_and_factory(tmp_path):
    pts, lab = points(20, 2)
    m = spikemap.make_mapper("spiking", BOUNDS, 1.0, dim=128, length_scale=2.0, tiles=2)
    assert isinstance(m, spikemap.SpikingVsaOgm) and m.name == "spiking"
    m.update(pts, lab)
    g = m.grid()
    back = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(back.grid(), g)
    m.save(tmp_path / "s.bin")
    np.testing.assert_array_equal(spikemap.SpikingVsaOgm.load(tmp_path / "s.bin").grid(), g)
    assert "spiking" in spikemap.MAPPERS
