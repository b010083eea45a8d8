"""Every binding reads array arguments one way (`convert::floats`: rust-numpy's
PyArrayLike with conversion to float64): the same inputs are accepted and
the same ones refused, by argument name, at every entry point."""

import numpy as np
import pytest

import spikemap
from spikemap.geometry import scan_to_points
from spikemap.snn import Network, phase_to_position


def weights_of(values):
    net = Network()
    src = net.add_spike_input("src", 6)
    lif = net.add_lif("lif", 6)
    proj = net.connect_one_to_one(src, lif, "exc", values, 1)
    return net.projection(proj)["weights"]


ENTRY_POINTS = {
    "weights": weights_of,
    "phase": lambda v: phase_to_position(v, 8).astype(np.float64),
    "ranges": lambda v: scan_to_points(v, np.zeros(6), 100.0, 0)[0][:, 0],
}

BASE = np.arange(1, 7, dtype=np.float64)
SAME = [
    BASE.tolist(),
    tuple(BASE.tolist()),
    BASE.astype(np.int64),
    BASE.astype(np.uint8),
    BASE.astype(np.float32),
    np.arange(2, 14, dtype=np.float64)[::2] / 2,  # a strided view
    np.asfortranarray(np.stack([BASE, BASE], axis=1))[:, 0],
]


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_lists_ints_float32_fortran_and_views_read_as_float64(name):
    f = ENTRY_POINTS[name]
    want = f(BASE)
    for values in SAME:
        np.testing.assert_array_equal(f(values), want)


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
@pytest.mark.parametrize(
    "bad, error",
    [
        (BASE * 1j, "must hold real numbers, got dtype complex128"),
        (np.array(["1", "2", "3", "4", "5", "6"]), "must hold real numbers, got dtype <U1"),
        (np.array([1, 2, 3, 4, 5, None], dtype=object), "must hold real numbers, got dtype object"),
        (None, "must be an array of real numbers, got NoneType"),
        ("123", "must be an array of real numbers, got str"),
        ([[1.0, 2.0], [3.0]], "is not a numeric array"),
        # Lists are checked like arrays: the float64 cast reads these as numbers.
        (["1", "2", "3", "4", "5", "6"], "must hold real numbers, got dtype <U1"),
        ([b"1", b"2", b"3", b"4", b"5", b"6"], "must hold real numbers, got dtype |S1"),
        ([1.0, 2.0, 3.0, 4.0, 5.0, "6"], "must hold real numbers, got dtype <U32"),
        ([1, 2, 3, 4, 5, None], "must hold real numbers, got dtype object"),
        ([np.timedelta64(1, "s")] * 6, r"must hold real numbers, got dtype timedelta64\[s\]"),
    ],
)
def test_non_real_input_is_refused_by_argument_name(name, bad, error):
    with pytest.raises(spikemap.InvalidInputError, match=f"`{name}` {error}"):
        ENTRY_POINTS[name](bad)
