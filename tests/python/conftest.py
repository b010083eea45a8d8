"""Shared pytest configuration for tests/python."""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: longer runs (PPO smoke training); still part of `make test`"
    )


def _install_geometry_stand_in():
    # TODO(mars): drop once `spikemap.geometry` (the lead's bindings) is merged.
    import sys
    import types

    try:
        import spikemap.geometry  # noqa: F401
    except ImportError:
        from mapper_fakes import reference_scan_to_points

        module = types.ModuleType("spikemap.geometry")
        module.scan_to_points = reference_scan_to_points
        sys.modules["spikemap.geometry"] = module


_install_geometry_stand_in()
