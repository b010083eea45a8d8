"""The mapper classes from Python: accuracy, errors, state files, pickling."""

import pickle
from pathlib import Path

import numpy as np
import pytest

import spikemap

BOUNDS = (0.0, 40.0, 0.0, 40.0)


def drive_scans(n_rays: int = 180, interpolation: int = 10):
    scene = spikemap.Scene.standard()
    return scene, [
        scene.simulate_scan(pose, n_rays=n_rays, max_range=12.0, interpolation=interpolation)
        for pose in spikemap.Scene.standard_drive()
    ]


def observed_auc(mapper, scene, scans) -> float:
    for pts, lab in scans:
        mapper.update(pts, lab)
    grid = mapper.grid()
    seen = np.zeros(grid.shape, dtype=bool)
    for pts, _ in scans:
        ix = pts[:, 0].astype(int)
        iy = pts[:, 1].astype(int)
        ok = (ix >= 0) & (ix < 40) & (iy >= 0) & (iy < 40)
        seen[ix[ok], iy[ok]] = True
    gt = scene.ground_truth(1.0)
    return spikemap.roc_auc(grid[seen], gt[seen])


MAPPER_FACTORIES = {
    "vsa": lambda: spikemap.VsaOgm(BOUNDS, 1.0, dim=4096, length_scale=1.0, tiles=4),
    "bhm": lambda: spikemap.Bhm(BOUNDS, 1.0),
}


@pytest.fixture(params=sorted(MAPPER_FACTORIES))
def mapper(request):
    return MAPPER_FACTORIES[request.param]()


def test_both_mappers_map_the_standard_scene(mapper) -> None:
    scene, scans = drive_scans()
    assert observed_auc(mapper, scene, scans) >= 0.95


def test_grid_is_a_probability_of_the_documented_shape(mapper) -> None:
    g0 = mapper.grid()
    assert g0.shape == (40, 40) and np.allclose(g0, 0.5)
    _, scans = drive_scans(n_rays=60, interpolation=3)
    mapper.update(*scans[0])
    g = mapper.grid()
    assert g.dtype == np.float64 and ((g >= 0) & (g <= 1)).all()
    occ, emp = mapper.heatmaps()
    assert occ.shape == emp.shape == (40, 40)
    mapper.reset()
    assert np.allclose(mapper.grid(), 0.5) and mapper.dropped_points == 0


def test_inputs_in_any_layout_give_the_same_map() -> None:
    _, scans = drive_scans(n_rays=60, interpolation=3)
    pts, lab = scans[0]
    ref = spikemap.VsaOgm(BOUNDS, dim=1024, length_scale=1.0)
    ref.update(pts, lab)
    for p, l in [
        (pts.astype(np.float32).astype(np.float64), lab.astype(np.int64)),
        (np.asfortranarray(pts), lab.astype(bool)),
        (pts.tolist(), lab.astype(np.float64).tolist()),
    ]:
        m = spikemap.VsaOgm(BOUNDS, dim=1024, length_scale=1.0)
        m.update(p, l)
        np.testing.assert_allclose(m.grid(), ref.grid(), rtol=0, atol=1e-12)


def test_float32_points_are_accepted() -> None:
    m = spikemap.VsaOgm(BOUNDS, dim=256)
    assert m.update(np.array([[1.5, 2.5]], dtype=np.float32), np.array([1], dtype=np.uint8)) == 1


def test_bad_input_raises_and_leaves_the_map_unchanged(mapper) -> None:
    _, scans = drive_scans(n_rays=60, interpolation=3)
    mapper.update(*scans[0])
    before = mapper.grid().copy()
    with pytest.raises(spikemap.NonFiniteError, match="1 non-finite"):
        mapper.update([[1.0, np.nan], [2.0, 2.0]], [1, 0])
    with pytest.raises(spikemap.ShapeError):
        mapper.update(np.zeros((3, 3)), [0, 0, 0])
    with pytest.raises(spikemap.ShapeError):
        mapper.update(np.zeros((3, 2)), [0, 0])
    with pytest.raises(spikemap.InvalidLabelError, match="index 1"):
        mapper.update(np.ones((3, 2)), [0, 2, 1])
    with pytest.raises(spikemap.InvalidLabelError):
        mapper.update(np.ones((1, 2)), [0.5])
    np.testing.assert_array_equal(mapper.grid(), before)


def test_points_outside_the_world_are_dropped_and_counted(mapper) -> None:
    accepted = mapper.update([[1.5, 1.5], [-3.0, 2.0], [41.0, 1.0]], [1, 0, 1])
    assert accepted == 1 and mapper.dropped_points == 2


def test_bad_parameters_raise_invalid_parameter_error() -> None:
    for kwargs in [dict(dim=0), dict(dim=-5), dict(length_scale=0.0), dict(tiles=0), dict(seed=-1)]:
        with pytest.raises(spikemap.InvalidParameterError):
            spikemap.VsaOgm(BOUNDS, **kwargs)
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.VsaOgm(BOUNDS, resolution=0.0)
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.VsaOgm((0.0, -1.0, 0.0, 1.0))
    with pytest.raises(spikemap.ShapeError):
        spikemap.VsaOgm((0.0, 1.0, 0.0))
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.Bhm(BOUNDS, gamma=-1.0)
    with pytest.raises(spikemap.InvalidParameterError):
        spikemap.Bhm(BOUNDS, gamma=1.0, length_scale=1.0)


def test_save_load_round_trip_and_corrupt_files(mapper, tmp_path: Path) -> None:
    _, scans = drive_scans(n_rays=60, interpolation=3)
    mapper.update(*scans[0])
    path = tmp_path / "map.spk"
    mapper.save(path)
    loaded = type(mapper).load(path)
    np.testing.assert_array_equal(loaded.grid(), mapper.grid())
    assert loaded.memory_bytes() == mapper.memory_bytes()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "bad.spk").write_bytes(bytes(data))
    with pytest.raises(spikemap.StateFileError, match="checksum"):
        type(mapper).load(tmp_path / "bad.spk")
    (tmp_path / "short.spk").write_bytes(path.read_bytes()[:20])
    with pytest.raises(spikemap.StateFileError):
        type(mapper).load(tmp_path / "short.spk")
    other = spikemap.Bhm if isinstance(mapper, spikemap.VsaOgm) else spikemap.VsaOgm
    with pytest.raises(spikemap.StateFileError, match="expected"):
        other.load(path)
    with pytest.raises(OSError):
        type(mapper).load(tmp_path / "missing.spk")


def test_failed_save_keeps_the_existing_file(tmp_path: Path) -> None:
    m = spikemap.VsaOgm(BOUNDS, dim=256)
    path = tmp_path / "map.spk"
    m.save(path)
    before = path.read_bytes()
    with pytest.raises(OSError):
        m.save(tmp_path / "no_such_dir" / "map.spk")
    assert path.read_bytes() == before


def test_pickle_round_trip(mapper) -> None:
    _, scans = drive_scans(n_rays=60, interpolation=3)
    mapper.update(*scans[1])
    clone = pickle.loads(pickle.dumps(mapper))
    np.testing.assert_array_equal(clone.grid(), mapper.grid())


def test_make_mapper_by_name_and_instance() -> None:
    m = spikemap.make_mapper("VSA", BOUNDS, 1.0, dim=256)
    assert isinstance(m, spikemap.VsaOgm) and m.dim == 256
    assert spikemap.make_mapper(m, BOUNDS, 1.0) is m
    with pytest.raises(spikemap.InvalidParameterError, match="unknown mapper"):
        spikemap.make_mapper("hilbert", BOUNDS)
    with pytest.raises(spikemap.InvalidParameterError, match="covers"):
        spikemap.make_mapper(m, (0.0, 20.0, 0.0, 20.0), 1.0)


def test_same_seed_same_map_and_other_seed_other_map() -> None:
    _, scans = drive_scans(n_rays=60, interpolation=3)
    grids = []
    for seed in (3, 3, 4):
        m = spikemap.VsaOgm(BOUNDS, dim=512, length_scale=1.0, seed=seed)
        m.update(*scans[0])
        grids.append(m.heatmaps()[0])
    np.testing.assert_array_equal(grids[0], grids[1])
    assert not np.array_equal(grids[0], grids[2])
