"""Random arrays, shapes and dtypes at every entry point: only the
documented exceptions (ValueError subclasses of spikemap, TypeError for a
wrong argument type) may come out, never a crash or a PanicException."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import spikemap
from spikemap.geometry import scan_to_points

DTYPES = st.sampled_from(
    [np.float64, np.float32, np.int64, np.int8, np.uint8, np.bool_, np.complex128, np.str_, object]
)


def arrays(max_dims: int = 3):
    return st.one_of(
        hnp.arrays(
            dtype=DTYPES,
            shape=hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=5),
            elements=None,
        ).filter(lambda a: a.dtype != object),
        st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6),
        st.lists(st.lists(st.floats(allow_nan=True), max_size=3), max_size=4),
        st.just(None),
        st.text(max_size=3),
    )


def allowed(exc: BaseException) -> bool:
    return isinstance(exc, spikemap.InvalidInputError) or type(exc) is TypeError


SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MAPPERS = [
    lambda: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2),
    lambda: spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0),
    lambda: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, steps_per_cycle=16),
]


@SETTINGS
@given(points=arrays(), labels=arrays(), which=st.integers(0, len(MAPPERS) - 1))
def test_update_only_raises_documented_errors(points, labels, which) -> None:
    m = MAPPERS[which]()
    before = m.grid()
    try:
        m.update(points, labels)
    except BaseException as exc:  # noqa: BLE001 - the point of the test
        assert allowed(exc), f"{type(exc).__name__}: {exc}"
        np.testing.assert_array_equal(m.grid(), before)


@SETTINGS
@given(
    ranges=arrays(max_dims=2),
    angles=arrays(max_dims=2),
    max_range=st.floats(allow_nan=True, allow_infinity=True),
    interpolation=st.integers(-3, 30),
    pose=arrays(max_dims=1),
)
def test_scan_to_points_only_raises_documented_errors(ranges, angles, max_range, interpolation, pose) -> None:
    try:
        pts, lab = scan_to_points(ranges, angles, max_range, interpolation, pose)
    except BaseException as exc:  # noqa: BLE001
        assert allowed(exc), f"{type(exc).__name__}: {exc}"
    else:
        assert pts.shape[1] == 2 and len(lab) == len(pts)


@SETTINGS
@given(
    bounds=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=0, max_size=5),
    resolution=st.floats(allow_nan=True, allow_infinity=True),
    dim=st.integers(-10, 300),
    length_scale=st.floats(allow_nan=True, allow_infinity=True),
    tiles=st.integers(-2, 6),
)
def test_constructors_only_raise_documented_errors(bounds, resolution, dim, length_scale, tiles) -> None:
    for build in (
        lambda: spikemap.VsaOgm(bounds, resolution, dim=dim, length_scale=length_scale, tiles=tiles),
        lambda: spikemap.Bhm(bounds, resolution, gamma=length_scale),
    ):
        try:
            m = build()
        except BaseException as exc:  # noqa: BLE001
            assert allowed(exc), f"{type(exc).__name__}: {exc}"
        else:
            assert m.grid().shape == m.shape


@SETTINGS
@given(data=st.binary(max_size=200))
def test_loading_random_bytes_raises_state_file_error(data) -> None:
    for cls in (spikemap.VsaOgm, spikemap.Bhm, spikemap.SpikingVsaOgm):
        try:
            cls.from_bytes(data)
        except spikemap.StateFileError:
            pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    steps_per_cycle=st.integers(-2, 40),
    readout_cycles=st.integers(-1, 4),
    jitter_ms=st.floats(allow_nan=True, allow_infinity=True),
    dropout=st.floats(allow_nan=True, allow_infinity=True),
    payload_bits=st.integers(-2, 60),
    weight_bits=st.integers(-2, 60),
    points_per_cycle=st.integers(-1, 3),
    dt_ms=st.floats(allow_nan=True, allow_infinity=True),
)
def test_spiking_knobs_only_raise_documented_errors(
    steps_per_cycle, readout_cycles, jitter_ms, dropout, payload_bits, weight_bits, points_per_cycle, dt_ms
) -> None:
    try:
        m = spikemap.SpikingVsaOgm(
            (0.0, 8.0, 0.0, 8.0), 1.0, dim=16, tiles=2, steps_per_cycle=steps_per_cycle,
            readout_cycles=readout_cycles, jitter_ms=jitter_ms, dropout=dropout, payload_bits=payload_bits,
            weight_bits=weight_bits, points_per_cycle=points_per_cycle, dt_ms=dt_ms,
        )
    except BaseException as exc:  # noqa: BLE001
        assert allowed(exc), f"{type(exc).__name__}: {exc}"
    else:
        assert m.jitter_ms == jitter_ms and m.payload_bits == payload_bits
        m.update(np.array([[1.5, 2.5], [6.0, 6.5]]), np.array([1, 0], dtype=np.uint8))
        assert np.all(np.isfinite(m.grid())) and m.grid().shape == (8, 8)
