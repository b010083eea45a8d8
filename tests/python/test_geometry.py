"""spikemap.geometry from Python: Algorithm 1, interpolation, pose, errors."""

import math

import numpy as np
import pytest

import spikemap
from spikemap.geometry import cell_of, fov_angles, full_circle_angles, scan_to_points


def test_points_labels_and_pose_transform_match_hand_computation() -> None:
    ranges = np.array([2.0, 5.0], dtype=np.float32)
    angles = [0.0, math.pi / 2]
    pts, lab = scan_to_points(ranges, angles, max_range=5.0, interpolation=2, pose=(1.0, 2.0, math.pi / 2))
    assert pts.shape == (6, 2) and pts.dtype == np.float64
    assert lab.tolist() == [1, 0, 0, 0, 0, 0]
    expected = np.array(
        [
            [1.0, 4.0],  # ray 0 forward -> world +y after 90 deg yaw
            [-4.0, 2.0],  # ray 1 left -> world -x, max range (free)
            [1.0, 2.0 + 2.0 / 3.0],
            [1.0, 2.0 + 4.0 / 3.0],
            [1.0 - 5.0 / 3.0, 2.0],
            [1.0 - 10.0 / 3.0, 2.0],
        ]
    )
    np.testing.assert_allclose(pts, expected, atol=1e-12)


def test_paper_convention_swaps_sin_and_cos() -> None:
    pts, _ = scan_to_points([1.0], [0.0], 10.0, 0, convention="paper")
    np.testing.assert_allclose(pts, [[0.0, 1.0]], atol=1e-15)
    with pytest.raises(spikemap.InvalidParameterError):
        scan_to_points([1.0], [0.0], 10.0, 0, convention="polar")


def test_angle_vectors() -> None:
    a = full_circle_angles(32)
    assert a.shape == (32,) and a[1] == pytest.approx(2 * math.pi / 32)
    f = fov_angles(1080, 2.36, 4.71, clockwise=True)
    assert f[0] == pytest.approx(2.36) and f[-1] == pytest.approx(2.36 - 1079 * 4.71 / 1080)


def test_bad_scans_raise_value_error_subclasses() -> None:
    with pytest.raises(spikemap.ShapeError):
        scan_to_points([1.0, 2.0], [0.0], 5.0)
    with pytest.raises(spikemap.NonFiniteError, match="2 non-finite"):
        scan_to_points([np.nan, np.inf], [0.0, 1.0], 5.0)
    with pytest.raises(spikemap.InvalidParameterError):
        scan_to_points([-1.0], [0.0], 5.0)
    with pytest.raises(spikemap.InvalidParameterError):
        scan_to_points([1.0], [0.0], 5.0, interpolation=-1)
    with pytest.raises(spikemap.ShapeError):
        scan_to_points([1.0], [0.0], 5.0, pose=(0.0, 0.0))
    with pytest.raises(spikemap.InvalidInputError):
        scan_to_points(["a"], [0.0], 5.0)
    with pytest.raises(ValueError):
        scan_to_points(np.array([1 + 1j]), [0.0], 5.0)


def test_cell_of_follows_the_grid_convention() -> None:
    assert cell_of(0.0, 0.0, (0.0, 4.0, 0.0, 4.0), 1.0) == (0, 0)
    assert cell_of(3.99, 1.5, (0.0, 4.0, 0.0, 4.0), 1.0) == (3, 1)
    assert cell_of(4.0, 1.5, (0.0, 4.0, 0.0, 4.0), 1.0) is None


def test_scene_ground_truth_and_scan_agree() -> None:
    scene = spikemap.Scene.standard()
    gt = scene.ground_truth(1.0)
    assert gt.shape == (40, 40) and gt[0, 5] == 1 and gt[3, 3] == 0
    pts, lab = scene.simulate_scan((4.0, 4.0, 0.0), n_rays=90, max_range=30.0, interpolation=0)
    hits = pts[lab == 1]
    # Every hit lies on an obstacle face: its cell, or a neighbour, is occupied.
    for x, y in hits:
        ix, iy = int(x), int(y)
        assert gt[max(ix - 1, 0) : ix + 2, max(iy - 1, 0) : iy + 2].any()


def test_scene_cast_refuses_what_has_no_range() -> None:
    scene = spikemap.Scene.standard()
    r = scene.cast(4.0, 4.0, 0.0, 30.0)
    assert 0.0 < r < 30.0
    # A NaN ray meets no obstacle (its range read 0.0); a range cap <= 0
    # came back as the "range".
    for args in [(float("nan"), 4.0, 0.0), (4.0, 4.0, float("inf"))]:
        with pytest.raises(spikemap.NonFiniteError):
            scene.cast(*args, 30.0)
    for cap in (0.0, -1.0, float("nan")):
        with pytest.raises(spikemap.InvalidParameterError, match="max_range"):
            scene.cast(4.0, 4.0, 0.0, cap)


def test_cell_of_is_the_mappers_cell():
    # Python's float // would put 1.0 in cell 9 of 0.1 m cells, and a point
    # in the world's last partial cell outside the grid.
    assert cell_of(1.0, 1.0, (0.0, 2.0, 0.0, 2.0), 0.1) == (10, 10)
    m = spikemap.VsaOgm((0.0, 2.0, 0.0, 2.0), 0.1, dim=256, length_scale=0.3, tiles=1)
    m.update(np.array([[1.0, 1.0]]), np.array([1]))
    peak = np.unravel_index(np.argmax(m.heatmaps()[0]), m.shape)
    assert tuple(int(i) for i in peak) == (10, 10)
    world = (0.0, 1.0000000001, 0.0, 1.0)
    nx, ny = spikemap.VsaOgm(world, 0.1, dim=64, tiles=1).shape
    ix, iy = cell_of(1.00000000005, 0.5, world, 0.1)
    assert ix < nx and iy < ny
    for resolution in (0.0, -1.0, float("nan")):
        with pytest.raises(spikemap.InvalidParameterError):
            cell_of(0.5, 0.5, (0.0, 1.0, 0.0, 1.0), resolution)


def test_non_finite_fields_of_view_and_overflowing_rays_are_refused():
    for start, span in ((float("nan"), 1.0), (0.0, float("inf"))):
        with pytest.raises(spikemap.NonFiniteError):
            fov_angles(3, start, span)
    # Finite inputs whose ray end overflows f64.
    with pytest.raises(spikemap.NonFiniteError, match="overflows"):
        scan_to_points([1e308], [0.0], 1.7e308, pose=(1e308, 0.0, 0.0))
