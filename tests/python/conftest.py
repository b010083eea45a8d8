"""Shared pytest configuration for tests/python."""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: longer runs (PPO smoke training); still part of `make test`"
    )

    # Brian2 2.9 still calls pyparsing's camelCase API; not ours to fix.
    config.addinivalue_line("filterwarnings", "ignore:.*deprecated, use.*:Warning")
    config.addinivalue_line("filterwarnings", "ignore:.*deprecated - use.*:Warning")
