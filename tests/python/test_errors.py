"""The exception hierarchy seen from Python."""

import spikemap


def test_input_errors_are_value_errors_and_spikemap_errors() -> None:
    for name in [
        "InvalidParameterError",
        "ShapeError",
        "NonFiniteError",
        "InvalidLabelError",
        "IndexOutOfRangeError",
        "StateFileError",
    ]:
        cls = getattr(spikemap, name)
        assert issubclass(cls, spikemap.InvalidInputError)
        assert issubclass(cls, ValueError)
        assert issubclass(cls, spikemap.SpikemapError)
    assert not issubclass(spikemap.SpikemapError, ValueError)
