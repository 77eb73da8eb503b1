# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Before the node exists: the parameter files handed to rcl, rcl's refusals, the executor.

rcl reads ``--params-file`` itself, and is stricter than the reducer's loader: it
refuses a list mixing integers and floats (``[1557, 1557.0]``), and its errors name a
line rather than a key. The functions here let the node accept what the reducer
accepts and refuse what it refuses with the same one line naming the key.
"""
from __future__ import annotations

import os
import re
import tempfile
from typing import Any, Optional, Sequence

import yaml

from kew_estimator.core.params import load_params, ParamError, yaml_load


def params_files(args: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` arguments of a ROS command line."""
    out = []
    for i, a in enumerate(args):
        if a == '--params-file' and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def _floats_for_mixed(node: Any) -> tuple[Any, bool]:
    """Return a YAML document with int/float lists as floats, and whether one changed."""
    if isinstance(node, dict):
        changed = False
        out = {}
        for k, v in node.items():
            out[k], c = _floats_for_mixed(v)
            changed |= c
        return out, changed
    if isinstance(node, list) and {type(v) for v in node} == {int, float}:
        return [float(v) for v in node], True
    return node, False


def coerce_mixed_lists(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """
    Replace parameter files holding lists of mixed ints and floats by float copies.

    Parameters
    ----------
    args : sequence of str
        The ROS command line.

    Returns
    -------
    args : list of str
        The command line, ``--params-file`` arguments pointing at copies where needed.
    temps : list of str
        Copies to delete once rcl has read them.
    """
    out, temps = list(args), []
    for i, a in enumerate(args[:-1]):
        if a != '--params-file':
            continue
        try:
            with open(args[i + 1], 'rb') as fh:
                doc, changed = _floats_for_mixed(yaml_load(fh))
        except Exception:
            continue   # rcl reports unreadable files itself
        if changed:
            fd, path = tempfile.mkstemp(prefix='kew_estimator_params_', suffix='.yaml')
            with os.fdopen(fd, 'w') as fh:
                yaml.safe_dump(doc, fh)
            out[i + 1] = path
            temps.append(path)
    return out, temps


def unreadable_params_file(args: Sequence[str]) -> Optional[str]:
    """
    Return one line naming a ``--params-file`` that cannot be read, else None.

    rcl logs its own error and raises on such a file; checked first, the command can say
    it once, in its own words.
    """
    for path in params_files(args):
        try:
            with open(path, 'rb'):
                pass
        except OSError as exc:
            return f'{path}: cannot read parameter file ({exc.strerror or exc})'
    return None


def init_error(exc: Exception, args: Sequence[str], node_name: str) -> str:
    """
    Return one line for an ``rclpy.init`` failure, naming the key when the loader can.

    Parameters
    ----------
    exc : Exception
        What ``rclpy.init`` raised.
    args : sequence of str
        The ROS command line.
    node_name : str
        The node's name (the top-level key of the parameter files).

    Returns
    -------
    str
        ``refusing to start: <key>: <why>`` or ``cannot start ROS 2: <rcl's text>``.
    """
    files = params_files(args)
    for path in files:
        try:
            load_params(path, node_name)
        except ParamError as perr:
            return f'refusing to start: {perr}'
    text = ' '.join(str(exc).split())
    if 'Sequence should be of same type' in text:
        found = re.search(r'line_num (\d+)', text)
        key = None
        if found and len(files) == 1:
            key = key_at_line(files[0], int(found.group(1)))
        return (f'refusing to start: {key or files[0] if files else "parameter file"}: a list '
                'mixes integers and floats, which ROS 2 parameters cannot hold (write every '
                'element as a float, e.g. 1557.0)')
    return f'cannot start ROS 2: {text}'


def key_at_line(path: str, line: int) -> Optional[str]:
    """Return the dotted parameter name whose value spans 1-based ``line`` of a YAML file."""
    try:
        with open(path, 'rb') as fh:
            root = yaml.compose(fh)
    except Exception:
        return None
    best: Optional[str] = None

    def walk(node: Any, prefix: str) -> None:
        nonlocal best
        if not isinstance(node, yaml.MappingNode):
            return
        for k, v in node.value:
            name = f'{prefix}{k.value}'
            # rcl counts lines from 1 and may report the line after a flow sequence
            if k.start_mark.line + 1 <= line <= v.end_mark.line + 1:
                if isinstance(v, yaml.MappingNode):
                    walk(v, name + '.')
                else:
                    best = name
    walk(root, '')
    if best is not None:
        parts = best.split('.')
        if len(parts) > 2 and parts[1] == 'ros__parameters':
            best = '.'.join(parts[2:])
    return best


def executor_kind(kind: str) -> str:
    """Return the executor ``node.executor: kind`` gets: ``single`` without the events one."""
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor  # noqa: F401
            return 'events'
        except ImportError:
            pass
    return 'single'


def make_executor(kind: str) -> Any:
    """
    Return the executor ``node.executor`` names.

    ``events`` (default): rclpy's C++ events executor, which halves the node's CPU at
    100 Hz and keeps up with 1 kHz, where the Python executor's per-wait bookkeeping of
    every publisher's QoS event handlers costs more than the filter. ``single``: the
    classic ``SingleThreadedExecutor``, also used when the events executor is missing.
    """
    if executor_kind(kind) == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()
