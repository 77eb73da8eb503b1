# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Fixtures shared by the test modules.

Markers (``pyproject.toml``) select subsets: ``pytest -m 'not (dds or colcon or browser
or slow)'`` is the quick run of the ROS-free code; plain ``pytest`` runs everything.
Helpers shared by several modules live in ``helpers.py``, importable because
``[tool.pytest.ini_options] pythonpath`` puts ``test/`` on the path.
"""
import random

import pytest


@pytest.fixture
def domain() -> int:
    """Return a random private DDS domain id (1..200), so parallel runs never meet."""
    return random.SystemRandom().randint(1, 200)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``dds`` every test that takes a DDS domain, should its own marker be missing."""
    for item in items:
        if 'domain' in getattr(item, 'fixturenames', ()) and not item.get_closest_marker('dds'):
            item.add_marker(pytest.mark.dds)
