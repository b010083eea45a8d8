"""Input safety of the simulator: caps checked before anything is
allocated, wrong shapes refused, long runs interruptible."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import spikemap
from spikemap.snn import Network


def test_time_step_and_pool_size_are_capped() -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="dt_ms"):
        Network(dt_ms=1e-300)
    with pytest.raises(spikemap.InvalidParameterError, match="threads"):
        Network(threads=100_000)
    with pytest.raises(spikemap.InvalidParameterError, match="mode"):
        Network(mode="euler")


def test_population_size_is_capped_before_allocation() -> None:
    net = Network()
    with pytest.raises(spikemap.InvalidParameterError, match="neurons per population"):
        net.add_lif("a", 10**9)


def test_delay_rings_beyond_the_cap_are_refused_not_an_abort() -> None:
    # 65,535 slots x 2 channels x 100,000 neurons (97 GB): the allocation
    # failed inside Rust and aborted Python.
    def network(delivery: str) -> Network:
        net = Network(dt_ms=0.1, delivery=delivery)
        src, dst = net.add_lif("src", 100_000), net.add_lif("dst", 100_000)
        net.connect_random(src, dst, "exc", 1e-4, 1, 1.0, 65_535)
        return net

    with pytest.raises(spikemap.InvalidParameterError, match="delay rings need more than"):
        network("ring").build()
    # Delay-sorted delivery keeps one slot, and the input-less source none.
    net = network("auto")
    net.build()
    assert net.memory_bytes < 1 << 30


def test_a_run_that_fills_the_spike_recorders_stops_and_says_so() -> None:
    # Recording 10^9 spikes grew the recorder until an allocation failed
    # (an abort) or the OOM killer came; the cap stops it with an error.
    net = Network(dt_ms=0.1, seed=1, max_recorded_spikes=1_000)
    src = net.add_poisson("src", 100, 1000.0)  # ~10 spikes a step
    rec = net.record_spikes(src)
    with pytest.raises(spikemap.InvalidParameterError, match="spike recorders are full") as err:
        net.run(100_000)
    ids, steps, _ = net.spikes(rec)
    assert 900 < len(ids) <= 1_000  # what was recorded is kept
    assert net.current_step < 100_000 and f"stopped at step {net.current_step}" in str(err.value)
    net.clear_records()
    net.run(10)
    assert len(net.spikes(rec)[0]) > 0


def test_a_run_whose_state_samples_would_not_fit_is_refused_before_it_starts() -> None:
    net = Network(dt_ms=0.1)
    lif = net.add_lif("lif", 1_000)
    net.record_state(lif, "v", np.arange(1_000), 1)
    # 10^9 samples (8 GB) grew the recorder until memory ran out.
    with pytest.raises(spikemap.InvalidParameterError, match="MAX_RECORDED_STATE_VALUES"):
        net.run(1_000_000)
    assert net.current_step == 0  # refused before a step ran
    net.run(100)
    steps, values = net.state_trace(0)
    assert values.shape == (100, 1_000)


def test_run_length_is_capped() -> None:
    net = Network(dt_ms=1e-6)
    net.add_lif("a", 1)
    with pytest.raises(spikemap.InvalidParameterError, match="duration_ms"):
        net.run_ms(1e12)


def test_dense_weights_must_have_the_projection_shape() -> None:
    net = Network()
    a = net.add_lif("a", 2)
    b = net.add_lif("b", 3)
    for bad in (np.ones((3, 2)), np.ones((6, 1)), np.ones(6)):
        with pytest.raises(spikemap.ShapeError):
            net.connect_dense(a, b, "exc", weights=bad, delays=1)
    net.connect_dense(a, b, "exc", weights=np.ones((2, 3)), delays=1)


def test_spike_counts_cover_the_whole_population() -> None:
    net = Network()
    src = net.add_spike_times("in", [[0.2], [], [], []])
    rec = net.record_spikes(src)
    net.run(10)
    counts = net.spike_counts(rec, 0, 10)
    assert counts.tolist() == [1, 0, 0, 0]


def test_a_long_run_stops_on_ctrl_c_within_a_second(interrupted) -> None:
    net = Network(mode="clock")
    net.add_poisson("p", 20_000, rate_hz=10.0)
    after_interrupt_s, _ = interrupted(lambda: net.run(2**40))
    assert after_interrupt_s < 1.0
    assert 0 < net.current_step < 2**40


_COPY_UNDER_A_MEMORY_LIMIT = """
import resource, sys
from spikemap.snn import Network
net = Network()
lif = net.add_lif("l", 1000)
rec = net.record_state(lif, "v", list(range(1000)))
net.run(1 << 16)  # 65.5 M samples: 524 MB held
with open("/proc/self/status") as f:
    size = next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmSize"))
# Room for 200 MB more, not for a second copy of the samples.
resource.setrlimit(resource.RLIMIT_AS, (size + (200 << 20), resource.RLIM_INFINITY))
try:
    net.state_trace(rec)
except MemoryError as e:
    print("MemoryError:", e)
    sys.exit(0)
sys.exit(3)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc and RLIMIT_AS")
def test_reading_a_record_without_the_memory_for_its_copy_is_a_memory_error_not_an_abort() -> None:
    # An infallible copy for Python would abort the process.
    done = subprocess.run([sys.executable, "-c", _COPY_UNDER_A_MEMORY_LIMIT], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stdout, done.stderr[-2000:])
    assert "no memory for a copy of 65536000 recorded values" in done.stdout
