# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Fixtures shared by the test modules."""
import random

import pytest


@pytest.fixture
def domain() -> int:
    """Return a random private DDS domain id (1..200), so parallel runs never meet."""
    return random.SystemRandom().randint(1, 200)


def pytest_configure(config):
    """Register the marker the ament linter tests carry (as ament_* tests do)."""
    config.addinivalue_line('markers', 'linter: code style checks (flake8, pep257)')
