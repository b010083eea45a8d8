"""Shared pytest configuration for tests/python.

Hypothesis profiles, picked with ``HYPOTHESIS_PROFILE``: ``dev`` (default,
quick), ``ci`` (what ``make test`` runs: fixed seed, more examples) and
``deep`` (long runs; ``HYPOTHESIS_DEEP_EXAMPLES`` examples per test, see
TESTING.md).
"""

import os
import signal
import time
from typing import Callable

import pytest
from hypothesis import HealthCheck, settings

_COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("dev", max_examples=60, **_COMMON)
settings.register_profile("ci", max_examples=150, derandomize=True, print_blob=True, **_COMMON)
settings.register_profile(
    "deep",
    max_examples=int(os.environ.get("HYPOTHESIS_DEEP_EXAMPLES", "100000")),
    print_blob=True,
    **_COMMON,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: longer runs (PPO smoke training); still part of `make test`"
    )

    # Brian2 2.9 still calls pyparsing's camelCase API; not ours to fix.
    config.addinivalue_line("filterwarnings", "ignore:.*deprecated, use.*:Warning")
    config.addinivalue_line("filterwarnings", "ignore:.*deprecated - use.*:Warning")


@pytest.fixture
def interrupted() -> Callable[[Callable[[], object]], tuple[float, float]]:
    """``interrupted(fn)`` calls ``fn`` with a KeyboardInterrupt raised by a
    SIGALRM 0.3 s in (as Ctrl-C would) and asserts that ``fn`` ends with it;
    returns the seconds from the interrupt to the return and of the call."""

    def run(fn: Callable[[], object]) -> tuple[float, float]:
        fired: list[float] = []

        def interrupt(*_: object) -> None:
            fired.append(time.perf_counter())
            raise KeyboardInterrupt

        old = signal.signal(signal.SIGALRM, interrupt)
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        start = time.perf_counter()
        try:
            with pytest.raises(KeyboardInterrupt):
                fn()
            stopped = time.perf_counter()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        assert fired, "the interrupt never ran"
        return stopped - fired[0], stopped - start

    return run
