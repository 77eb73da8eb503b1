# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The package as colcon installs it, and what ``ros2 run kew_estimator node`` looks up.

The launch file and the Foxglove layout are checked as far as this machine allows (the
launch packages are not installable here): the launch file parses and names the
installed executable and an existing parameter file, the layout's topics are the ICD's,
and the colcon install has both under ``share/``.

A copy of the source tree is built with ``colcon build`` in a temporary workspace.
``ros2 run`` finds the package prefix through the ament index
(``AMENT_PREFIX_PATH``) and runs ``<prefix>/lib/kew_estimator/node``; the test does the
same and checks that the node answers on DDS, and that the install holds the package
manifest and parameter files, with no ``node`` on any ``bin/`` directory.

The installed copy loads or compiles its own numba kernels (their cache sits beside its
sources; the fixture gives it the source tree's, which numba takes where the source file
is the same): the fixture does that once, timed, before anything waits on the node, so
that the node's first start is not what a DDS timeout has to cover.
"""
from __future__ import annotations

import ast
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_node import Probe, REPO, ros_env, TIMEOUT

LAUNCH = REPO / 'launch' / 'kew_estimator.launch.py'
LAYOUT = REPO / 'config' / 'foxglove_layout.json'

COLCON = Path(sys.executable).parent / 'colcon'
IGNORE = shutil.ignore_patterns('.venv', '.git', '*.egg-info', 'build', 'install', 'log',
                                '__pycache__', '.pytest_cache', '.hypothesis', 'out',
                                '.mypy_cache', '.ruff_cache')
#: s, for compiling the installed copy's kernels: 61 s on an idle 2-core machine, 94 s
#: under load; the margin covers a machine shared by several test runs
COMPILE_TIMEOUT = 600.0
#: s, for the node's first /diagnostics once its kernels are compiled
START_TIMEOUT = 3 * TIMEOUT
WARM_UP = ('import time; from kew_estimator.core.params import load_params;'
           'from kew_estimator.core.estimator import warm_up;'
           't = time.perf_counter(); warm_up(load_params({params!r}));'
           'print(f"{{time.perf_counter() - t:.1f}}")')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build a copy of the repository with colcon; return the workspace."""
    if not COLCON.exists():
        pytest.skip(f'colcon not installed beside {sys.executable}')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'kew_estimator'
    shutil.copytree(REPO, src, ignore=IGNORE)
    if not (src / 'README.md').exists():
        # setup.py installs README.md; until the tree has one, the copy gets a stub
        (src / 'README.md').write_text('# kew_estimator\n')
    env = dict(os.environ)
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    proc = subprocess.run([str(COLCON), 'build', '--base-paths', 'src', '--event-handlers',
                           'console_direct-'], cwd=ws, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    params = ws / 'install' / 'kew_estimator' / 'share' / 'kew_estimator' / 'config' \
        / 'reference.yaml'
    _copy_kernel_cache(ws)
    t0 = time.monotonic()
    warm = subprocess.run([sys.executable, '-c', WARM_UP.format(params=str(params))],
                          env=_install_env(ws, 0), capture_output=True, text=True,
                          timeout=COMPILE_TIMEOUT, cwd=ws)
    assert warm.returncode == 0, warm.stderr[-4000:]
    print(f'installed copy: kernels compiled in {warm.stdout.strip()} s '
          f'({time.monotonic() - t0:.1f} s with the interpreter start)')
    return ws


def _copy_kernel_cache(ws: Path) -> None:
    """
    Give the installed copy the source tree's compiled kernels, where it has them.

    numba keys a cached kernel by its source file's name, size and modification time,
    which the install keeps; a kernel it cannot use is compiled again, as without this.
    """
    site = next((ws / 'install' / 'kew_estimator' / 'lib').glob('python*/site-packages'))
    for cache in (REPO / 'kew_estimator').rglob('__pycache__'):
        target = site / cache.relative_to(REPO)
        if not target.parent.is_dir():
            continue
        target.mkdir(exist_ok=True)
        for f in [*cache.glob('*.nbi'), *cache.glob('*.nbc'), *cache.glob('kernels.sha256')]:
            shutil.copy2(f, target / f.name)


def _install_env(ws: Path, domain: int) -> dict[str, str]:
    """Environment as ``source install/setup.bash`` would give it (for this package)."""
    prefix = ws / 'install' / 'kew_estimator'
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' \
        / 'site-packages'
    env = ros_env(domain)
    env['AMENT_PREFIX_PATH'] = str(prefix)
    env['PYTHONPATH'] = str(site)
    # the executable's '#!/usr/bin/env python3' must find the interpreter with rclpy
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    return env


@pytest.mark.colcon
@pytest.mark.slow
def test_install_layout(workspace: Path) -> None:
    """Manifest, parameter files and the ros2-run executable where ament expects them."""
    prefix = workspace / 'install' / 'kew_estimator'
    env = _install_env(workspace, 0)
    code = ('import ament_index_python as a, kew_estimator;'
            'print(a.get_package_prefix("kew_estimator"));'
            'print(a.get_package_share_directory("kew_estimator"));'
            'print(kew_estimator.__file__)')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=TIMEOUT, cwd=workspace)
    assert out.returncode == 0, out.stderr
    got_prefix, share, module = out.stdout.split()
    assert Path(got_prefix) == prefix
    assert (Path(share) / 'package.xml').is_file()
    assert sorted(p.name for p in (Path(share) / 'config').glob('*.yaml'))
    assert (Path(share) / 'config' / 'reference.yaml').is_file()
    # the launch file and the layout, where `ros2 launch` and a test conductor find them
    assert (Path(share) / 'launch' / LAUNCH.name).read_bytes() == LAUNCH.read_bytes()
    assert json.loads((Path(share) / 'config' / LAYOUT.name).read_text())['configById']
    # the installed package is the one imported, not the source tree
    assert Path(module).is_relative_to(prefix)
    node = prefix / 'lib' / 'kew_estimator' / 'node'
    assert node.is_file() and os.access(node, os.X_OK)
    # a 'node' on PATH would shadow Node.js: neither colcon nor pip may put one in a bin/
    assert not [str(p) for p in workspace.glob('install/**/bin/node')]
    venv_node = Path(sys.executable).parent / 'node'
    assert not (venv_node.exists() and 'kew_estimator' in venv_node.read_text(errors='ignore'))


@pytest.mark.colcon
@pytest.mark.slow
@pytest.mark.dds
def test_ros2_run_executable_answers(workspace: Path) -> None:
    """``<prefix>/lib/kew_estimator/node`` starts, publishes /diagnostics, exits 0 on SIGINT."""
    from diagnostic_msgs.msg import DiagnosticArray

    domain = random.SystemRandom().randint(1, 200)
    prefix = workspace / 'install' / 'kew_estimator'
    params = prefix / 'share' / 'kew_estimator' / 'config' / 'reference.yaml'
    log = workspace / 'node.log'
    with open(log, 'wb') as fh:
        proc = subprocess.Popen([str(prefix / 'lib' / 'kew_estimator' / 'node'), '--ros-args',
                                 '--params-file', str(params)],
                                env=_install_env(workspace, domain), stdout=fh,
                                stderr=subprocess.STDOUT, cwd=str(workspace))
        probe = Probe(domain)
        try:
            diags = probe.subscribe('/diagnostics', DiagnosticArray)
            ok = probe.spin_until(lambda: len(diags) > 0, timeout=START_TIMEOUT)
        finally:
            probe.close()
            proc.send_signal(signal.SIGINT)
            try:
                rc = proc.wait(timeout=TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
    text = log.read_text(errors='replace')
    assert ok, text
    assert any(s.name == 'kew_estimator: filter' for s in diags[0].status)
    assert rc == 0, text


def _constants(tree: ast.Module) -> dict[str, object]:
    """Return the module-level constant assignments of a parsed file."""
    out = {}
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 \
                and isinstance(stmt.targets[0], ast.Name):
            try:
                out[stmt.targets[0].id] = ast.literal_eval(stmt.value)
            except ValueError:
                pass
    return out


def test_launch_file_names_what_is_installed() -> None:
    """The launch file parses, runs the installed executable with a shipped parameter file."""
    tree = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    compile(tree, str(LAUNCH), 'exec')
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names
    const = _constants(tree)
    assert const['PACKAGE'] == 'kew_estimator'
    setup = (REPO / 'setup.py').read_text()
    # setup.py installs scripts/<EXECUTABLE> into lib/kew_estimator, and the launch file
    assert (REPO / 'scripts' / str(const['EXECUTABLE'])).is_file()
    assert f"['scripts/{const['EXECUTABLE']}']" in setup
    assert "glob('launch/*.launch.py')" in setup
    assert (REPO / Path(*const['DEFAULT_PARAMS'])).is_file()   # type: ignore[misc]
    args = {c.args[0].value for c in ast.walk(tree) if isinstance(c, ast.Call)
            and getattr(c.func, 'id', '') == 'DeclareLaunchArgument'}
    assert args == {'params_file', 'namespace', 'autostart', 'use_sim_time'}


def test_foxglove_layout_topics() -> None:
    """The layout is JSON whose panels read the ICD topics and the diagnostics statuses."""
    from kew_estimator.icd import TOPIC_DIAGNOSTICS, TOPIC_RATES, TOPIC_STATE

    layout = json.loads(LAYOUT.read_text())
    text = json.dumps(layout)
    panels = layout['configById']
    assert {k.split('!')[0] for k in panels} >= {'Plot', 'StateTransitions',
                                                  'DiagnosticSummary', 'DiagnosticStatusPanel'}
    for topic in (TOPIC_DIAGNOSTICS, TOPIC_RATES, TOPIC_STATE):
        assert topic in text, topic
    for name in ('kew_estimator: filter', 'kew_estimator: node', 'lifecycle_state', 'mode'):
        assert name in text, name
    # every panel the layout tree places is configured
    def leaves(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict)
        return leaves(node['first']) + leaves(node['second'])
    assert set(leaves(layout['layout'])) == set(panels)
