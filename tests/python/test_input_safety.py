"""One test per rule of the input contract (see README, "Errors and limits"):
each crafted input from the issue raises a documented `ValueError` subclass
(or `InternalError` for a caught panic) instead of aborting, panicking,
hanging or answering wrongly."""

import os
import pickle
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import spikemap
from spikemap._core import RaceCarSim, _panic_for_tests
from spikemap.geometry import scan_to_points
from crafted import png, reseal, split

def small_vsa() -> spikemap.VsaOgm:
    m = spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2)
    m.update([[2.5, 2.5]], [1])
    return m


# --- panics ---------------------------------------------------------------


def test_a_rust_panic_is_an_internal_error_not_a_base_exception() -> None:
    assert issubclass(spikemap.InternalError, RuntimeError)
    assert issubclass(spikemap.InternalError, spikemap.SpikemapError)
    with pytest.raises(spikemap.InternalError, match="boom"):
        _panic_for_tests("boom")
    try:
        _panic_for_tests("boom")
    except Exception:  # noqa: BLE001 - what matters is that this catches it
        pass


def test_a_huge_resolution_gives_a_one_cell_grid() -> None:
    m = spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1e300)
    assert m.shape == (1, 1)
    assert m.grid().shape == (1, 1)


# Binding files whose functions are not yet wrapped by #[guarded]: their
# panics still surface as PanicException and their integer arguments as
# OverflowError. Remove a file from this set when it is converted.
UNGUARDED_FILES: set[str] = set()


def test_every_binding_function_is_guarded() -> None:
    src = Path(__file__).resolve().parents[2] / "python" / "src"
    missing = []
    for path in sorted(src.glob("*.rs")):
        if path.name in UNGUARDED_FILES:
            continue
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.strip() in ("#[pymethods]", "#[pyfunction]"):
                if i == 0 or lines[i - 1].strip() != "#[guarded]":
                    missing.append(f"{path.name}:{i + 1}")
    assert not missing, f"#[pymethods]/#[pyfunction] without #[guarded] above it: {missing}"


# --- sizes from input -----------------------------------------------------


def test_an_axis_below_one_cell_counts_as_one_so_the_cell_cap_holds() -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="cells"):
        spikemap.Bhm((0.0, 1e12, 0.0, 1e-10), 1.0, hinge_spacing=1e11)


def test_scan_to_points_caps_the_total_point_count() -> None:
    n = 10**6
    with pytest.raises(spikemap.InvalidParameterError, match="points per scan"):
        scan_to_points(np.ones(n), np.zeros(n), 5.0, 10_000)


@pytest.mark.parametrize("beams", [10**11, 0, -1, 2**64])
def test_lidar_beam_counts_are_capped(beams: int) -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="beams"):
        RaceCarSim(None, lidar_beams=beams)


@pytest.mark.parametrize("n", [0, 10**12])
def test_angle_helpers_cap_the_ray_count(n: int) -> None:
    from spikemap._core import fov_angles, full_circle_angles

    with pytest.raises(spikemap.InvalidParameterError, match="n_rays"):
        full_circle_angles(n)
    with pytest.raises(spikemap.InvalidParameterError, match="n_rays"):
        fov_angles(n, 0.0, 1.0)


@pytest.mark.parametrize(
    "build",
    [
        lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=v),
        lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, tiles=v),
        lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, seed=v),
        lambda v: spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, entropy_radius=(v, 1)),
        lambda v: spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0, iterations=v),
        lambda v: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, steps_per_cycle=v),
        lambda v: scan_to_points([1.0], [0.0], 5.0, v),
        lambda v: small_vsa().update_scan([1.0], [0.0], 5.0, v),
        lambda v: RaceCarSim(None, seed=v),
        lambda v: spikemap.Scene.standard().simulate_scan((0.0, 0.0, 0.0), n_rays=v),
    ],
)
@pytest.mark.parametrize("value", [-1, 2**64, -(2**70), 10**30])
def test_out_of_range_integers_are_invalid_parameters_not_overflow_errors(build, value: int) -> None:
    try:
        build(value)
    except spikemap.InvalidInputError as exc:
        assert isinstance(exc, ValueError)
        assert not isinstance(exc, OverflowError)
    except OverflowError as exc:  # pragma: no cover - the defect
        pytest.fail(f"OverflowError leaked: {exc}")


def test_out_of_range_integer_messages_name_the_argument() -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="`dim` is out of range"):
        spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=2**64)


def test_seeds_cover_the_whole_u64_range() -> None:
    m = spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, seed=2**64 - 1)
    assert m.seed == 2**64 - 1


@pytest.mark.parametrize(
    "build, message",
    [
        # Below the 4 GiB state cap (about 0.5 GiB), so only the dim cap refuses it.
        (lambda: spikemap.VsaOgm((0.0, 1.0, 0.0, 1.0), 1.0, dim=2**24 + 2, tiles=1), "must lie in"),
        (lambda: spikemap.VsaOgm((0.0, 64.0, 0.0, 64.0), 1.0, dim=2**24, tiles=64), "4 GiB"),
        # 2^19 dimensions and 64 points per cycle: 2 x 10^8 neurons in a
        # plan of a few MiB.
        (
            lambda: spikemap.SpikingVsaOgm(
                (0.0, 1.0, 0.0, 1.0), 1.0, dim=2**19, tiles=1, points_per_cycle=64
            ),
            "would exceed",
        ),
        (lambda: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, steps_per_cycle=2**14 + 1),
         "steps_per_cycle"),
        (lambda: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, readout_cycles=4097),
         "readout_cycles"),
        (lambda: spikemap.SpikingVsaOgm((0.0, 8.0, 0.0, 8.0), 1.0, dim=64, tiles=2, points_per_cycle=65),
         "points_per_cycle"),
    ],
)
def test_mapper_sizes_are_capped_before_allocation(build, message: str) -> None:
    with pytest.raises(spikemap.InvalidParameterError, match=message):
        build()


# --- wrong results ----------------------------------------------------------


def test_a_resolution_below_the_float_spacing_is_rejected() -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="too fine"):
        spikemap.VsaOgm((1e17, 1e17 + 64.0, 0.0, 64.0), 1.0, dim=64, tiles=2)


def test_a_denormal_bhm_variance_is_rejected_at_load() -> None:
    m = spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0)
    m.update([[2.5, 2.5]], [1])
    head, payload = split(m.to_bytes())
    crafted = reseal(head, payload[:-8] + struct.pack("<d", 5e-324))
    with pytest.raises(spikemap.StateFileError, match="variances"):
        spikemap.Bhm.from_bytes(crafted)


def test_prior_variances_that_updates_cannot_survive_are_rejected() -> None:
    for v in (5e-324, 1e-200, 1e200):
        with pytest.raises(spikemap.InvalidParameterError, match="prior_variance"):
            spikemap.Bhm((0.0, 8.0, 0.0, 8.0), 1.0, prior_variance=v)


# --- state files ------------------------------------------------------------


def test_a_huge_dimension_in_a_resealed_state_is_a_state_file_error() -> None:
    head, payload = split(small_vsa().to_bytes())
    # bounds list (8 + 32 bytes), resolution (8), then dim.
    crafted = reseal(head, payload[:48] + struct.pack("<Q", 2**64 - 1) + payload[56:])
    with pytest.raises(spikemap.StateFileError, match="dim"):
        spikemap.VsaOgm.from_bytes(crafted)
    with pytest.raises(spikemap.StateFileError, match="dim"):
        pickle.loads(pickle.dumps(small_vsa()).replace(small_vsa().to_bytes(), crafted))


def test_a_declared_payload_beyond_the_file_is_an_error(tmp_path: Path) -> None:
    head, _ = split(small_vsa().to_bytes())
    path = tmp_path / "big.state"
    path.write_bytes(head + struct.pack("<Q", 2**33) + b"\0" * 64)
    with pytest.raises(spikemap.StateFileError, match="ends inside the payload"):
        spikemap.VsaOgm.load(path)


def test_bytes_after_the_checksum_are_rejected() -> None:
    with pytest.raises(spikemap.StateFileError, match="after the checksum"):
        spikemap.VsaOgm.from_bytes(small_vsa().to_bytes() + b"\0")


def run_isolated(code: str, timeout: float = 60.0) -> str:
    """Runs `code` in a fresh interpreter (for checks that must not take
    this one down: memory peaks, blocking opens) and returns its stdout."""
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_a_large_file_is_refused_by_its_magic_without_being_read(tmp_path: Path) -> None:
    path = tmp_path / "sparse.state"
    with open(path, "wb") as f:
        f.truncate(2 * 1024**3)  # sparse: 2 GiB of zeros, no disk used
    out = run_isolated(
        f"""
        import resource, spikemap

        def peak_kib():
            # VmHWM belongs to this process image; ru_maxrss can carry the
            # forking parent's peak across exec on Linux.
            try:
                with open("/proc/self/status") as f:
                    for line in f:
                        if line.startswith("VmHWM:"):
                            return int(line.split()[1])
            except OSError:
                pass
            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

        try:
            spikemap.VsaOgm.load({str(path)!r})
        except spikemap.StateFileError as e:
            print("magic" in str(e), peak_kib())
        """
    )
    ok, peak_kib = out.split()
    assert ok == "True"
    assert int(peak_kib) < 1024 * 1024, f"peak RSS {peak_kib} KiB: the file was read whole"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifos_are_refused_not_read(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "map.yaml").write_text("image: pipe\nresolution: 0.1\norigin: [0, 0, 0]\n")
    out = run_isolated(
        f"""
        import spikemap
        from spikemap._core import RaceCarSim
        for load in (lambda: RaceCarSim({str(tmp_path / "map.yaml")!r}),
                     lambda: RaceCarSim({str(fifo)!r}),
                     lambda: spikemap.VsaOgm.load({str(fifo)!r})):
            try:
                load()
            except spikemap.InvalidParameterError as e:
                print("regular file" in str(e))
        """,
        timeout=30,
    )
    assert out.split() == ["True", "True", "True"]


# The race-car scan makes the exact mapper's update parallel on a 2-thread
# pool; `maps(m)` maps it on a fresh map and returns the grid.
PARALLEL_MAPPER = """
import os
os.environ["RAYON_NUM_THREADS"] = "2"
import numpy as np
from spikemap.envs.racecar import RACECAR_MAPPER_SETTINGS, RaceCarEnv
from spikemap.wrappers import OccupancyGridObservation

env = RaceCarEnv()
env.reset(seed=0)
scan = env.unwrapped.lidar_scan()
m_of = int(env.unwrapped.lidar_interpolation)

def mapper():
    return OccupancyGridObservation(RaceCarEnv(), "vsa", **RACECAR_MAPPER_SETTINGS["vsa"]).mapper

def maps(m):
    m.reset()
    m.update_scan(scan.ranges, scan.angles, scan.max_range, m_of, scan.pose)
    return np.asarray(m.grid())

parent = mapper()
first = maps(parent)
"""


# `wait_for(pid)`: the forked child's exit code, or "hung" (then killed)
# when it has not exited within 30 s.
WAIT_FOR_CHILD = """
import os, time

def wait_for(pid):
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.02)
    os.kill(pid, 9)
    return "hung"
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
@pytest.mark.parametrize("forker", ["main", "thread"])
def test_a_forked_child_maps_after_its_parent_ran_parallel_updates(forker: str) -> None:
    # The child has none of the parent's pool threads: a parallel update
    # queued for them would wait for ever. Forked by the main thread (in
    # the pool), the child's thread runs its jobs itself; forked by
    # another thread (outside it), the child maps in that thread.
    out = run_isolated(
        PARALLEL_MAPPER
        + WAIT_FOR_CHILD
        + f"""
import threading, warnings
warnings.simplefilter("ignore", DeprecationWarning)  # fork with threads alive
codes = []
def fork_and_wait():
    pid = os.fork()
    if pid == 0:
        os._exit(0 if np.array_equal(maps(parent), first) else 3)
    codes.append(wait_for(pid))
if {forker!r} == "main":
    fork_and_wait()
else:
    worker = threading.Thread(target=fork_and_wait)
    worker.start()
    worker.join()
print("exit", codes[0])
""",
        timeout=90,
    )
    assert out.split() == ["exit", "0"], out


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_a_forked_child_runs_a_network_with_a_thread_team() -> None:
    # 20,000 neurons take the two-thread team's parallel step; the child
    # runs on, bit for bit as the parent does.
    out = run_isolated(
        WAIT_FOR_CHILD
        + """
from spikemap import snn
net = snn.Network(dt_ms=0.1, threads=2, seed=3)
src = net.add_poisson("in", 20000, rate_hz=200.0)
lif = net.add_lif("lif", 20000)
net.connect_one_to_one(src, lif, "exc", weights=20.0, delays=1)
rec = net.record_spikes(lif)
net.build()
net.run(100)
read, write = os.pipe()
pid = os.fork()
net.run(200)
ids, steps, _ = net.spikes(rec)
digest = f"{len(ids)}:{hash((tuple(ids.tolist()), tuple(steps.tolist())))}"
if pid == 0:
    os.write(write, digest.encode())
    os._exit(0)
code = wait_for(pid)
print(code, code == 0 and os.read(read, 200).decode() == digest, int(digest.split(":")[0]) > 0)
""",
        timeout=90,
    )
    assert out.split() == ["0", "True", "True"], out


def test_parallel_updates_from_another_thread_finish_and_agree() -> None:
    # The main thread is part of the mapper's pool after its first parallel
    # update; another thread's updates must still run (on the other worker)
    # while the main thread only waits for them.
    out = run_isolated(
        PARALLEL_MAPPER
        + """
import threading
got = []
worker = threading.Thread(target=lambda: got.extend(maps(mapper()) for _ in range(3)))
worker.start()
worker.join(timeout=30)
print(worker.is_alive(), len(got), all(np.array_equal(g, first) for g in got))
""",
        timeout=90,
    )
    assert out.split() == ["False", "3", "True"], out


# --- map files --------------------------------------------------------------


def write_map(folder: Path, image_name: str, image: bytes) -> Path:
    (folder / image_name).write_bytes(image)
    yaml = folder / "map.yaml"
    yaml.write_text(f"image: {image_name}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n")
    return yaml


def test_a_tiny_png_declaring_a_huge_image_is_refused(tmp_path: Path) -> None:
    image = png(200_000, 200_000)
    assert len(image) < 80
    with pytest.raises(spikemap.InvalidParameterError, match="declares 200000 x 200000"):
        RaceCarSim(str(write_map(tmp_path, "m.png", image)))


def test_a_pgm_whose_size_wraps_is_refused(tmp_path: Path) -> None:
    pgm = b"P5 4294967296 4294967296 255\n"
    with pytest.raises(spikemap.InvalidParameterError, match="declares"):
        RaceCarSim(str(write_map(tmp_path, "m.pgm", pgm)))


def test_map_images_must_stay_in_the_map_folder(tmp_path: Path) -> None:
    inner = tmp_path / "maps"
    inner.mkdir()
    (tmp_path / "outside.pgm").write_bytes(b"P5 2 2 255\n\0\0\0\0")
    yaml = inner / "map.yaml"
    for target in ("../outside.pgm", "../../../../../../etc/passwd", str(tmp_path / "outside.pgm")):
        yaml.write_text(f"image: {target}\nresolution: 0.1\norigin: [0, 0, 0]\n")
        with pytest.raises(spikemap.InvalidParameterError, match="outside the map's folder"):
            RaceCarSim(str(yaml))
    # With the opt-in the image is read (and then refused as a track: a
    # 2 x 2 black image has no loop), so the path check let it through.
    yaml.write_text("image: ../outside.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(spikemap.InvalidParameterError) as exc:
        RaceCarSim(str(yaml), allow_image_outside_map_folder=True)
    assert "outside the map's folder" not in str(exc.value)


# --- command line -------------------------------------------------------------


def test_fidelity_out_on_an_existing_file_is_an_argument_error(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    import spikemap.fidelity
    from spikemap.cli import main

    def study_started(**_: object) -> None:
        raise AssertionError("the study started with --out a file")

    # Refused while parsing: the study (minutes of work) never starts.
    monkeypatch.setattr(spikemap.fidelity, "sweep", study_started)
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["fidelity", "--out", str(f)])
    assert exc.value.code == 2
    assert "not a folder" in capsys.readouterr().err
    assert f.read_text() == "x"
