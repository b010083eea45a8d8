"""Random arrays, shapes, dtypes, integers, crafted state files and crafted
map files at the entry points: only the documented exceptions (ValueError
subclasses of spikemap, TypeError for a wrong argument type, OSError for a
missing file) may come out, never a crash, a PanicException or an
OverflowError. Example counts come from the Hypothesis profile (conftest.py,
TESTING.md)."""

import pickle
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import spikemap
import spikemap.snn
from spikemap._core import RaceCarSim, fov_angles, full_circle_angles
from spikemap.geometry import scan_to_points
from crafted import png, reseal, split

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


# Example counts and health checks come from the active profile.
SETTINGS = settings()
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


# --- integers out of every Rust integer type's range --------------------------

OUT_OF_RANGE = st.one_of(st.integers(max_value=-1), st.integers(min_value=2**64))
_SIM: list[RaceCarSim] = []


def _sim() -> RaceCarSim:
    """One procedural race car for the method calls (building one is slow)."""
    if not _SIM:
        _SIM.append(RaceCarSim(None))
    return _SIM[0]


SCENE = spikemap.Scene.standard()
INT_ENTRY_POINTS = [
    lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=v),
    lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, tiles=v),
    lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, seed=v),
    lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, entropy_radius=(1, v)),
    lambda v: spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0, iterations=v),
    lambda v: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, readout_cycles=v),
    lambda v: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, points_per_cycle=v),
    lambda v: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, payload_bits=v),
    lambda v: spikemap.snn.Network(seed=v),
    lambda v: spikemap.snn.Network(threads=v),
    lambda v: spikemap.snn.Network().add_lif("a", v),
    lambda v: scan_to_points([1.0], [0.0], 5.0, v),
    lambda v: full_circle_angles(v),
    lambda v: fov_angles(v, 0.0, 1.0),
    lambda v: SCENE.simulate_scan((0.0, 0.0, 0.0), n_rays=v),
    lambda v: SCENE.simulate_scan((0.0, 0.0, 0.0), seed=v),
    lambda v: RaceCarSim(None, lidar_beams=v),
    lambda v: RaceCarSim(None, procedural_seed=v),
    lambda v: _sim().render(max_side_px=v),
    lambda v: _sim().reset(seed=v),
    lambda v: _sim().run(v, 0.0, 0.0),
]


@SETTINGS
@given(value=OUT_OF_RANGE, which=st.integers(0, len(INT_ENTRY_POINTS) - 1))
def test_out_of_range_integers_raise_invalid_input(value, which) -> None:
    try:
        INT_ENTRY_POINTS[which](value)
    except spikemap.InvalidInputError:
        pass
    else:
        raise AssertionError(f"{value} was accepted")


# --- crafted state files, checksum recomputed ---------------------------------


def _saved(which: int) -> bytes:
    m = [
        lambda: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2),
        lambda: spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0),
        lambda: spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0, hinge_spacing=2.0, full_covariance=True),
        lambda: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, steps_per_cycle=16),
    ][which]()
    m.update([[2.5, 2.5], [5.5, 6.5]], [1, 0])
    return m.to_bytes()


SAVED = [_saved(i) for i in range(4)]
CLASSES = [spikemap.VsaOgm, spikemap.Bhm, spikemap.Bhm, spikemap.SpikingVsaOgm]
HOSTILE_WORDS = st.one_of(
    st.sampled_from([0, 1, 2, 3, 2**32, 2**33, 2**63, 2**64 - 1]),
    st.integers(0, 100_000),
    st.integers(0, 2**64 - 1),
    st.sampled_from(
        [5e-324, 2.2e-308, 1e-300, -1.0, 0.0, -0.0, float("nan"), float("inf"), 1e300, 1e17, 1e-10, 0.5]
    ).map(lambda f: struct.unpack("<Q", struct.pack("<d", f))[0]),
)


@SETTINGS
@given(
    which=st.integers(0, 3),
    edits=st.lists(st.tuples(st.integers(0, 10**6), HOSTILE_WORDS), min_size=1, max_size=3),
    via_pickle=st.booleans(),
)
def test_crafted_state_files_are_rejected_or_safe(which, edits, via_pickle) -> None:
    state = SAVED[which]
    head, original = split(state)
    payload = bytearray(original)
    for at, word in edits:
        i = (at % (len(payload) // 8)) * 8
        payload[i : i + 8] = struct.pack("<Q", word)
    crafted = reseal(head, bytes(payload))
    cls = CLASSES[which]
    try:
        if via_pickle:
            m = pickle.loads(pickle.dumps(cls.from_bytes(state)).replace(state, crafted))
        else:
            m = cls.from_bytes(crafted)
    except spikemap.StateFileError:
        return
    m.update([[1.5, 1.5], [6.5, 2.5]], [1, 0])
    g = m.grid()
    assert np.all((g >= 0.0) & (g <= 1.0)), "a loaded mapper decodes outside [0, 1]"


# --- crafted map files ----------------------------------------------------------


DIMENSIONS = st.one_of(st.integers(0, 40), st.integers(0, 2**32 - 1), st.sampled_from([2**31, 200_000]))
IMAGES = st.one_of(
    st.builds(
        png,
        DIMENSIONS,
        DIMENSIONS,
        st.sampled_from([1, 2, 4, 8, 16]),
        st.sampled_from([0, 2, 3, 4, 6]),
        st.one_of(st.binary(max_size=64), st.just(zlib.compress(b"\0" * 4096))),
    ),
    st.builds(
        lambda magic, w, h, maxval, tail: f"{magic} {w} {h} {maxval}\n".encode() + tail,
        st.sampled_from(["P5", "P2", "P6"]),
        st.one_of(DIMENSIONS, st.integers(0, 2**70)),
        st.one_of(DIMENSIONS, st.integers(0, 2**70)),
        st.one_of(st.integers(0, 70_000), st.integers(0, 2**70)),
        st.binary(max_size=128),
    ),
    st.binary(max_size=64),
)
YAML_LINES = st.one_of(
    st.sampled_from(
        [
            "image: m.img",
            "image: ../m.img",
            "image: /etc/passwd",
            "image: ../../../../etc/passwd",
            "resolution: 0.1",
            "resolution: 0",
            "resolution: -1",
            "resolution: 1e-300",
            "resolution: nan",
            "origin: [0.0, 0.0, 0.0]",
            "origin: [1e17, 0.0, 0.0]",
            "origin: [0, 0]",
            "origin: [nan, 0, 0]",
            "negate: 1",
            "free_thresh: 0.9",
            "occupied_thresh: 0.1",
            "start_pose: [1.0, 1.0, 0.0]",
        ]
    ),
    st.text(max_size=30).map(lambda t: t.replace("\n", " ")),
)


@SETTINGS
@given(image=IMAGES, lines=st.lists(YAML_LINES, max_size=8), base=st.booleans())
def test_crafted_map_files_only_raise_documented_errors(image, lines, base) -> None:
    head = ["image: m.img", "resolution: 0.1", "origin: [0.0, 0.0, 0.0]"] if base else []
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d) / "maps"
        folder.mkdir()
        (folder / "m.img").write_bytes(image)
        (folder / "map.yaml").write_text("\n".join(head + lines) + "\n")
        try:
            sim = RaceCarSim(str(folder / "map.yaml"))
        except (spikemap.InvalidInputError, OSError):
            return
        assert sim.lidar().shape == (1080,)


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
    max_delay_steps=st.integers(-2, 40),
)
def test_spiking_knobs_only_raise_documented_errors(
    steps_per_cycle, readout_cycles, jitter_ms, dropout, payload_bits, weight_bits, points_per_cycle, dt_ms,
    max_delay_steps,
) -> None:
    try:
        m = spikemap.SpikingVsaOgm(
            (0.0, 8.0, 0.0, 8.0), 1.0, dim=16, tiles=2, steps_per_cycle=steps_per_cycle,
            readout_cycles=readout_cycles, jitter_ms=jitter_ms, dropout=dropout, payload_bits=payload_bits,
            weight_bits=weight_bits, points_per_cycle=points_per_cycle, dt_ms=dt_ms,
            max_delay_steps=max_delay_steps,
        )
    except BaseException as exc:  # noqa: BLE001
        assert allowed(exc), f"{type(exc).__name__}: {exc}"
    else:
        assert m.jitter_ms == jitter_ms and m.payload_bits == payload_bits
        assert m.max_delay_steps == max_delay_steps
        m.update(np.array([[1.5, 2.5], [6.0, 6.5]]), np.array([1, 0], dtype=np.uint8))
        assert np.all(np.isfinite(m.grid())) and m.grid().shape == (8, 8)
