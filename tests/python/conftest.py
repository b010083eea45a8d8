"""Shared pytest configuration for tests/python."""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: longer runs (PPO smoke training); still part of `make test`"
    )

