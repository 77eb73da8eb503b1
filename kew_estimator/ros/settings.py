# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The live node's own settings: parameter section ``node``, ignored offline."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from kew_estimator.core.params import ParamError


class NodeError(RuntimeError):
    """The node cannot start; the message names the key or file."""


@dataclass(frozen=True)
class NodeSettings:
    """
    The node's own settings (parameter section ``node``, ignored offline).

    Attributes
    ----------
    record_bag : str
        When not empty, a folder (created when missing) that gets one rosbag2 (mcap)
        bag per activation and per ``~/reset``, named by its UTC start time, holding
        every input message as received (log time = receipt time) and every output.
    autostart : bool
        Configure and activate at start (the node estimates as soon as it runs); with
        false it waits, unconfigured, for a lifecycle manager.
    save_dir : str
        Folder under which ``~/save`` creates one folder per call.
    diagnostics_period : float
        s between ``/diagnostics`` messages (ICD: at most 1 s).
    input_timeout : float
        s without a message after which an input counts as silent.
    iru_reliable : bool
        Subscribe to ``/kew/iru`` reliably (only reliable publishers then connect);
        by default best effort, which both kinds of publisher reach.
    warn_period : float
        s between repeated warnings of one kind (throttling).
    executor : str
        ``events`` (rclpy's C++ events executor) or ``single``
        (``SingleThreadedExecutor``); see :func:`kew_estimator.ros.startup.make_executor`.
    max_queue_age : float
        s an IRU sample may wait in the node's input queue (arrival to the start of its
        processing, as estimated by :class:`kew_estimator.ros.health.BacklogMeter`).
        One that waited longer is *shed*: counted (``shed_iru``) and not
        given to the filter, which coasts over it as over a lost sample. This bounds
        the age of what the node publishes when the machine cannot keep up, instead
        of a backlog that grows to seconds. Valve commands are never shed.
    """

    record_bag: str = ''
    autostart: bool = True
    save_dir: str = ''
    diagnostics_period: float = 1.0
    input_timeout: float = 2.0
    iru_reliable: bool = False
    warn_period: float = 5.0
    executor: str = 'events'
    max_queue_age: float = 0.5


#: keys whose value is a number > 0 (s)
_POSITIVE = ('diagnostics_period', 'input_timeout', 'warn_period', 'max_queue_age')


def _checked(key: str, value: Any) -> Any:
    """Return the validated value of ``node.<key>``; raise ParamError naming it."""
    full = f'node.{key}'
    if key in ('record_bag', 'save_dir'):
        if not isinstance(value, str):
            raise ParamError(f'{full}: expected a path string, got {value!r}')
    elif key in _POSITIVE:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not value > 0.0:
            raise ParamError(f'{full}: expected a number > 0, got {value!r}')
        if key == 'diagnostics_period' and value > 1.0:
            raise ParamError(f'{full}: the ICD needs diagnostics at least every 1 s, '
                             f'got {value!r}')
        value = float(value)
    elif key == 'executor':
        if value not in ('events', 'single'):
            raise ParamError(f"{full}: expected 'events' or 'single', got {value!r}")
    elif key in ('iru_reliable', 'autostart'):
        if not isinstance(value, bool):
            raise ParamError(f'{full}: expected true or false, got {value!r}')
    else:
        raise ParamError(f'{full}: unknown key')
    return value


def node_settings(section: Any) -> NodeSettings:
    """
    Validate the ``node`` parameter section.

    Parameters
    ----------
    section : Mapping or None
        ``node`` keys to values.

    Returns
    -------
    NodeSettings
        The settings.

    Raises
    ------
    kew_estimator.core.params.ParamError
        Naming the offending key.
    """
    if section is None:
        return NodeSettings()
    if not hasattr(section, 'items'):
        raise ParamError(f'node: expected a mapping of keys, got {section!r}')
    return NodeSettings(**{key: _checked(key, value) for key, value in section.items()})
