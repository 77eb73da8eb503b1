# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The monitor's settings: the ``monitor`` section of the parameter file and the k-sigma test.

A parameter is GO when ``|estimate - nominal| + k·σ <= tolerance``, NO-GO when
``|estimate - nominal| - k·σ > tolerance`` (or the estimate is not finite), and
MARGINAL (not yet decided) in between.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from kew_estimator.icd import CG_NAMES, MISALIGNMENT_NAMES, RATE_NAMES

from kew_estimator.icd import NODE_NAME
#: Every state name of ICD section 1 (tolerance and nominal keys must be one of these).
ICD_STATES = RATE_NAMES + CG_NAMES + MISALIGNMENT_NAMES
DEFAULT_SIGMA_FACTOR = 3.0


class MonitorConfigError(ValueError):
    """The ``monitor`` section or the parameter file is refused; the text names the key."""


@dataclass(frozen=True)
class MonitorConfig:
    """
    What the page judges the estimates against (parameter section ``monitor``).

    Attributes
    ----------
    tolerance : dict of str to float
        State name to the allowed deviation from ``nominal`` (m or rad, > 0).
    nominal : dict of str to float
        State name to the centre of its tolerance band (default 0).
    sigma_factor : float
        k of the k-sigma go/no-go test (>= 0).
    iru_rate_hz : float
        Expected IRU rate, ``1 / iru.sample_period`` when the file gives it, else NaN.
    source : str
        The parameter file, for the page's footer.
    """

    tolerance: dict[str, float] = field(default_factory=dict)
    nominal: dict[str, float] = field(default_factory=dict)
    sigma_factor: float = DEFAULT_SIGMA_FACTOR
    iru_rate_hz: float = math.nan
    source: str = ''


def _finite_number(key: str, value: Any, low: float = -math.inf,
                   strict_low: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise MonitorConfigError(f'{key}: expected a number, got {value!r}')
    if value < low or (strict_low and value == low):
        bound = '>' if strict_low else '>='
        raise MonitorConfigError(f'{key}: expected a number {bound} {low:g}, got {value!r}')
    return float(value)


def _state_map(key: str, value: Any, positive: bool) -> dict[str, float]:
    if not isinstance(value, Mapping):
        raise MonitorConfigError(f'{key}: expected a mapping of state names to numbers, '
                                 f'got {value!r}')
    out = {}
    for name, v in value.items():
        full = f'{key}.{name}'
        if name not in ICD_STATES:
            raise MonitorConfigError(f'{full}: unknown state (one of {", ".join(ICD_STATES)})')
        out[str(name)] = _finite_number(full, v, 0.0 if positive else -math.inf,
                                        strict_low=positive)
    return out


def monitor_config(section: Any, source: str = '', iru_rate_hz: float = math.nan
                   ) -> MonitorConfig:
    """
    Validate a ``monitor`` parameter section.

    Parameters
    ----------
    section : Mapping or None
        Keys ``tolerance``, ``nominal``, ``sigma_factor`` (all optional).
    source : str
        Where it came from (shown on the page).
    iru_rate_hz : float
        Expected IRU rate, NaN when unknown.

    Returns
    -------
    MonitorConfig
        The validated settings.

    Raises
    ------
    MonitorConfigError
        Naming the first offending key.
    """
    if section is None:
        return MonitorConfig(source=source, iru_rate_hz=iru_rate_hz)
    if not isinstance(section, Mapping):
        raise MonitorConfigError(f'monitor: expected a mapping of keys, got {section!r}')
    vals: dict[str, Any] = {}
    for key, value in section.items():
        full = f'monitor.{key}'
        if key == 'tolerance':
            vals[key] = _state_map(full, value, positive=True)
        elif key == 'nominal':
            vals[key] = _state_map(full, value, positive=False)
        elif key == 'sigma_factor':
            vals[key] = _finite_number(full, value, 0.0)
        else:
            raise MonitorConfigError(f'{full}: unknown key')
    return MonitorConfig(source=source, iru_rate_hz=iru_rate_hz, **vals)


def load_monitor_config(path: str, node_name: str = NODE_NAME) -> MonitorConfig:
    """
    Read the ``monitor`` section (and ``iru.sample_period``) of a ROS 2 parameter file.

    Only these keys are read; the estimator's own keys are validated by the node.

    Parameters
    ----------
    path : str
        YAML file with ``<node_name>: ros__parameters: ...`` (or ``/<node_name>``,
        ``/**``, as ROS 2 accepts).
    node_name : str
        Node whose parameters are read.

    Returns
    -------
    MonitorConfig
        The validated settings; no tolerances when the section is absent.

    Raises
    ------
    MonitorConfigError
        When the file cannot be read or parsed, or a key is refused.
    """
    section, rate = _read_file(path, node_name)
    return monitor_config(section, source=str(path), iru_rate_hz=rate)


def load_monitor_configs(paths: Sequence[str], node_name: str = NODE_NAME) -> MonitorConfig:
    """
    Read several parameter files as ROS 2 reads repeated ``--params-file``: later ones win.

    The ``monitor`` section comes from the last file that has one, the IRU rate from the
    last file that gives ``iru.sample_period``; so the vehicle's file and a separate
    tolerance file (``config/monitor_example.yaml``) can be given together.

    Parameters
    ----------
    paths : sequence of str
        Parameter files, in order.
    node_name : str
        Node whose parameters are read.

    Returns
    -------
    MonitorConfig
        The validated settings (``source``: the file of the ``monitor`` section).

    Raises
    ------
    MonitorConfigError
        When a file cannot be read or parsed, or a key is refused.
    """
    section: Any = None
    source = ''
    rate = math.nan
    for path in paths:
        sec, r = _read_file(path, node_name)
        if sec is not None:
            monitor_config(sec, source=str(path))   # refuse a bad section of any file
            section, source = sec, str(path)
        if math.isfinite(r):
            rate = r
    if not source and paths:
        source = str(paths[-1])
    return monitor_config(section, source=source, iru_rate_hz=rate)


def _read_file(path: str, node_name: str) -> tuple[Any, float]:
    """Return the ``monitor`` section (None when absent) and the IRU rate of one file."""
    import yaml

    from kew_estimator.core.params import yaml_load

    try:
        with open(path, 'rb') as fh:
            doc = yaml_load(fh)
    except OSError as exc:
        raise MonitorConfigError(f'{path}: cannot read parameter file ({exc.strerror})'
                                 ) from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else 'invalid YAML'
        raise MonitorConfigError(f'{path}: not valid YAML ({first})') from None
    if not isinstance(doc, Mapping):
        raise MonitorConfigError(f'{path}: expected a mapping with a {node_name} key')
    node = next((doc[k] for k in (node_name, f'/{node_name}', '/**') if k in doc), None)
    if not isinstance(node, Mapping) or not isinstance(node.get('ros__parameters'), Mapping):
        raise MonitorConfigError(f'{node_name}.ros__parameters: missing in {path}')
    ros = node['ros__parameters']
    rate = math.nan
    iru = ros.get('iru')
    if isinstance(iru, Mapping):
        period = iru.get('sample_period')
        if isinstance(period, (int, float)) and not isinstance(period, bool) \
                and math.isfinite(period) and period > 0.0:
            rate = 1.0 / float(period)
    return ros.get('monitor'), rate


def assess(value: float, sigma: float, tolerance: float, nominal: float = 0.0,
           k: float = DEFAULT_SIGMA_FACTOR) -> str:
    """
    Judge one estimate against its tolerance band.

    Parameters
    ----------
    value, sigma : float
        Estimate and its 1σ.
    tolerance : float
        Allowed ``|value - nominal|``.
    nominal : float
        Centre of the band.
    k : float
        Multiple of σ the decision must clear.

    Returns
    -------
    str
        ``go`` (inside the band by at least kσ), ``nogo`` (outside by more than kσ, or
        not finite) or ``marginal`` (not decided yet).
    """
    if not (math.isfinite(value) and math.isfinite(sigma)):
        return 'nogo'
    dev = abs(value - nominal)
    margin = k * abs(sigma)
    if dev + margin <= tolerance:
        return 'go'
    if dev - margin > tolerance:
        return 'nogo'
    return 'marginal'
