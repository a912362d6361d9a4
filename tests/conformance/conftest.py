"""The conformance suite's fixtures; the generator lives in ``conformance.generate``.

The long sweep is marked ``slow`` and runs only when asked for (``-m slow``), like the
project's other long sweeps."""

import pytest


def pytest_collection_modifyitems(config, items):
    if "slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="the 500-schema sweep takes long: run it with -m slow")
    for item in items:
        if "slow" in item.keywords and "conformance" in str(item.fspath):
            item.add_marker(skip)
