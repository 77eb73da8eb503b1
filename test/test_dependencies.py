# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``requirements.txt`` and ``package.xml`` declare what the package imports, and no more.

The imports are read from the sources (``import`` statements, anywhere in a module) and
from the ROS message type names the code looks up at run time (``pkg/msg/Type``).
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET

from helpers import REPO

PACKAGES = ('kew_estimator', 'msg_adapters')
#: import name -> distribution name, where the two differ
DISTRIBUTION = {'yaml': 'pyyaml'}
#: requirements a module of the package does not import by name
INDIRECT = {'ros-jazzy-rclpy',   # rclpy[fastrtps]: the import is `rclpy`, the extra the RMW
            'ros-jazzy-lifecycle-msgs'}   # imported by rclpy.lifecycle for the managed node
#: ROS packages used through another one's import (rclpy.lifecycle: lifecycle_msgs)
INDIRECT_ROS = {'lifecycle_msgs'}


def _imports() -> set[str]:
    """Top-level names of the third-party modules the package imports."""
    names: set[str] = set()
    for pkg in PACKAGES:
        for path in (REPO / pkg).rglob('*.py'):
            text = path.read_text()
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.Import):
                    names.update(a.name.split('.')[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names.add(node.module.split('.')[0])
            names.update(re.findall(r"'([a-z_]+)/msg/[A-Z]\w*'", text))
    return {n for n in names if n not in sys.stdlib_module_names and n not in PACKAGES}


def _requirements() -> set[str]:
    """Normalised distribution names in ``requirements.txt``."""
    out = set()
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#')[0].strip()
        if line and not line.startswith('-'):
            out.add(re.split(r'[\[=<>~! ]', line)[0].lower().replace('_', '-'))
    return out


def _distribution(module: str) -> str:
    """Distribution name for an import name (ROS packages as their Jazzy wheels)."""
    if module in DISTRIBUTION:
        return DISTRIBUTION[module]
    name = module.lower().replace('_', '-')
    if module.endswith(('_msgs', '_srvs', '_interfaces')) or module == 'rclpy':
        return f'ros-jazzy-{name}'
    return name


def test_requirements_declare_every_import_and_nothing_else() -> None:
    declared = _requirements()
    wanted = {_distribution(m) for m in _imports()}
    assert sorted(wanted - declared) == [], 'imported but not in requirements.txt'
    assert sorted(declared - wanted - INDIRECT) == [], 'in requirements.txt but not imported'


def test_package_xml_declares_every_import() -> None:
    """Each import is an exec_depend (ROS or rosdep key) or named in the pip comment."""
    text = (REPO / 'package.xml').read_text()
    root = ET.fromstring(text)
    depends = {e.text for e in root.iter('exec_depend')}
    pip = set()
    for comment in re.findall(r'<!--(.*?)-->', text, flags=re.S):
        if 'requirements.txt' in comment:
            pip.update(re.findall(r'[A-Za-z0-9_-]+', comment.split(':', 1)[-1]))
    missing = [m for m in sorted(_imports())
               if not {m, f'python3-{m}', _distribution(m)} & (depends | pip)]
    assert missing == []
    ros = {m for m in _imports() if _distribution(m).startswith('ros-jazzy-')}
    assert sorted(d for d in depends if not d.startswith('python3-')) \
        == sorted(ros | INDIRECT_ROS), \
        'ROS exec_depends that nothing imports'
