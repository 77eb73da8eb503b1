# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Code style and types, as configured in ``pyproject.toml``.

ruff stands in for the ament linters of an ament_python package (``ament_flake8``,
``ament_pep257``, not installable outside a ROS workspace): pycodestyle and pyflakes at
99 columns, single quotes, and numpydoc docstrings with the summary on the line after the
opening quotes, as ament_pep257 checks them. mypy checks the ROS-free core and the ICD
names. ``scripts/test.sh`` runs both before pytest too, so their output comes first.
"""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _tool(name: str) -> str:
    """Return the tool installed beside this interpreter, or on PATH."""
    exe = BIN / name
    if exe.exists():
        return str(exe)
    found = shutil.which(name)
    if found is None:
        pytest.fail(f'{name} is not installed: run scripts/setup.sh --test')
    return found


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.linter
def test_ruff() -> None:
    """pycodestyle, pyflakes, quotes and docstrings over the whole tree."""
    res = _run(_tool('ruff'), 'check', '--no-cache', '.')
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.linter
def test_ruff_checks_the_docstring_layout_ament_expects(tmp_path: Path) -> None:
    """A summary on the opening line is refused (D213), as ament_pep257 refuses it."""
    pkg = tmp_path / 'kew_estimator'
    pkg.mkdir()
    (pkg / 'x.py').write_text('"""Module."""\n\n\ndef f() -> None:\n'
                              '    """Summary on the first line.\n\n    More.\n    """\n')
    res = _run(_tool('ruff'), 'check', '--no-cache', '--config', str(ROOT / 'pyproject.toml'),
               str(pkg / 'x.py'))
    assert res.returncode == 1 and 'D213' in res.stdout, res.stdout + res.stderr


@pytest.mark.linter
def test_mypy() -> None:
    """The files listed in ``[tool.mypy]``: ``kew_estimator/core`` and ``icd.py``."""
    res = _run(_tool('mypy'))
    assert res.returncode == 0, res.stdout + res.stderr
