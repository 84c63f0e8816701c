"""Every test in this directory starts real processes (the SITL, the autopilot, or another program): they all
carry the `processes` marker, so `pytest -m "not processes"` is the process-free suite."""

from __future__ import annotations

from pathlib import Path

import pytest

_HERE = Path(__file__).parent


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if _HERE in item.path.parents:
            item.add_marker(pytest.mark.processes)
