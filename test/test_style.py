# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Code style, as the ament linters of an ament_python package check it.

``ament_flake8`` and ``ament_pep257`` are not installable outside a ROS workspace; the
same checks run here through flake8 (``setup.cfg``: 99 columns) and pydocstyle with
ament_pep257's default ignore list, plus the numpydoc convention the project writes.
"""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ['kew_estimator', 'msg_adapters']
#: ament_pep257's default ignores
AMENT_IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404'


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.linter
def test_flake8():
    res = _run('flake8', *PACKAGES, 'test', 'benchmarks', 'setup.py')
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.linter
@pytest.mark.parametrize('convention, extra', [
    ('pep257', ['--add-ignore=' + AMENT_IGNORE]),
    ('numpy', []),
])
def test_docstrings(convention, extra):
    res = _run('pydocstyle', f'--convention={convention}', *extra, *PACKAGES)
    assert res.returncode == 0, res.stdout + res.stderr
