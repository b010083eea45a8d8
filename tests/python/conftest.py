"""Shared pytest configuration for tests/python.

Hypothesis profiles, picked with ``HYPOTHESIS_PROFILE``: ``dev`` (default,
quick), ``ci`` (what ``make test`` runs: fixed seed, more examples) and
``deep`` (long runs; ``HYPOTHESIS_DEEP_EXAMPLES`` examples per test, see
TESTING.md).
"""

import os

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
