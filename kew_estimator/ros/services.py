# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The node's services between flights (ICD section 5.1) and its runtime parameter rule.

``~/reset`` and ``~/save`` are ``std_srvs/srv/Trigger``, ``~/enable_parameter_estimation``
is ``std_srvs/srv/SetBool``. Each call is counted (``service_<name>_calls`` and
``service_<name>_refused`` in ``/diagnostics``); one that makes no sense in the node's
lifecycle state fails with the reason in ``message``.
"""
from __future__ import annotations

import collections
from typing import Any, Callable

#: lifecycle states in which each service acts
ALLOWED = {
    'reset': ('active',),
    'save': ('active', 'inactive'),
    'enable_parameter_estimation': ('active', 'inactive'),
}

_WHY = {
    'unconfigured': 'the node is unconfigured: configure it first',
    'inactive': 'the node is inactive: activating it starts the filter at its prior',
    'finalized': 'the node is shutting down',
}


class ServiceCounts:
    """Calls and refusals of each service, for ``/diagnostics``."""

    def __init__(self) -> None:
        self.calls: collections.Counter = collections.Counter()
        self.refused: collections.Counter = collections.Counter()

    def values(self) -> list[tuple[str, str]]:
        """Return the diagnostics key/values, every service listed."""
        out = []
        for name in ALLOWED:
            out += [(f'service_{name}_calls', str(self.calls[name])),
                    (f'service_{name}_refused', str(self.refused[name]))]
        return out


def refusal(name: str, state: str) -> str:
    """Return why service ``name`` makes no sense in lifecycle ``state``, '' if it does."""
    if state in ALLOWED[name]:
        return ''
    return _WHY.get(state, f'the node is {state}')


def serve(name: str, state: Callable[[], str], counts: ServiceCounts,
          action: Callable[[Any], tuple[bool, str]], log: Any) -> Callable:
    """
    Return a service callback: count, refuse out of state, else run ``action``.

    Parameters
    ----------
    name : str
        Service name without ``~/``.
    state : callable
        Returns the node's lifecycle state label.
    counts : ServiceCounts
        Counted into.
    action : callable
        Takes the request; returns (success, message). Its exceptions become a failure.
    log : rclpy logger
        Each call is logged with its outcome.
    """
    def callback(request: Any, response: Any) -> Any:
        counts.calls[name] += 1
        why = refusal(name, state())
        if why:
            ok, text = False, f'~/{name} refused: {why}'
        else:
            try:
                ok, text = action(request)
            except Exception as exc:  # a service must answer, never take the node down
                ok, text = False, f'~/{name} failed: {exc}'
        # rclpy refuses two severities from one call site: two calls
        if ok:
            log.info(text)
        else:
            counts.refused[name] += 1
            log.warning(text)
        response.success, response.message = ok, text
        return response
    return callback


def runtime_change_refusal(name: str, state: str, read_only: bool) -> str:
    """
    Return why a parameter change is refused now, '' when it may be validated.

    Filter tuning keys change only while the node is not active (they take effect at
    the next activation); the rest of the file describes the vehicle and stays.
    """
    if read_only:
        return f'{name}: read-only (vehicle, thruster, IRU and node keys are fixed at start)'
    if state == 'active':
        return (f'{name}: the node is active; deactivate it to change filter keys '
                '(applied at the next activate)')
    return ''
