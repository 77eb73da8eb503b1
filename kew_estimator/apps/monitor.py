# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator monitor``: the live web page for the test conductor.

A small HTTP server (standard library ``ThreadingHTTPServer``) and an rclpy
subscriber in a background executor thread. The subscriber keeps the node's outputs
(ICD section 5 and the README's further topics) in a :class:`MonitorState`:

- ``/kew/estimate/state`` (``sensor_msgs/JointState``: position = estimate,
  velocity = 1σ): the latest estimate and its history over the flight, decimated to
  ``--history-rate``;
- ``/kew/estimate/cg`` (``geometry_msgs/PointStamped``): the ICD c.g. as published;
- ``/diagnostics``: the ``kew_estimator: filter`` status (filter mode, σ, counters and
  the node's input health) and the ``kew_estimator: inputs`` status.

The page polls ``/api/state`` every 100 ms (JSON, incremental history via
``?since=SEQ&flight=ID``) and draws each estimated parameter with its σ band, the
filter mode as a banner, input health, and a go/no-go verdict against the tolerances
of the parameter file's optional ``monitor`` section::

    kew_estimator:
      ros__parameters:
        monitor:
          tolerance: {x_cg: 0.01, y_cg: 0.01, dtheta1: 0.02, dphi1: 0.02}  # m, rad
          nominal: {x_cg: 0.0}       # optional centre of each band (default 0)
          sigma_factor: 3.0          # optional, the k of the k-sigma test (default 3)

A parameter is GO when ``|estimate - nominal| + k·σ <= tolerance``, NO-GO when
``|estimate - nominal| - k·σ > tolerance`` (or the estimate is not finite), and
MARGINAL (not yet decided) in between; the overall verdict is NO-GO if any parameter
is, GO when all are.

Ages are taken on the server's monotonic clock at receipt, so the page reports
staleness ("no estimate for 3.2 s") however its own clock runs; a restarted node or a
silent topic only changes what is shown. A new flight (estimate time going backwards,
or a gap of more than :data:`NEW_FLIGHT_GAP_S`) restarts the history.

Security: bound to 127.0.0.1 by default (``--host`` exposes it on the range network);
only GET/HEAD of the fixed in-memory :data:`ASSETS` and ``/api/state`` are served, every
other path is 404 and no path from a request is ever opened or executed. While bound to
a loopback address the ``Host`` header must name a loopback host (DNS rebinding).
"""
from __future__ import annotations

import argparse
import bisect
import ipaddress
import json
import math
import secrets
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable, Mapping, Optional, Sequence
from urllib.parse import parse_qs, urlsplit

from kew_estimator.ros.args import split_ros_args

NODE_NAME = 'kew_estimator'
MONITOR_NODE_NAME = 'kew_estimator_monitor'
TOPIC_STATE = '/kew/estimate/state'
TOPIC_CG = '/kew/estimate/cg'
TOPIC_DIAGNOSTICS = '/diagnostics'
FILTER_STATUS = 'kew_estimator: filter'
INPUTS_STATUS = 'kew_estimator: inputs'
#: Every state name of ICD section 1 (tolerance and nominal keys must be one of these).
ICD_STATES = ('p', 'q', 'r', 'x_cg', 'y_cg', 'z_cg', 'dtheta1', 'dphi1', 'dpsi2', 'dphi2',
              'dtheta3', 'dphi3', 'dpsi4', 'dphi4')
RATE_STATES = ('p', 'q', 'r')
#: s of estimate time; a longer jump forward starts a new flight on the page.
NEW_FLIGHT_GAP_S = 30.0
DEFAULT_PORT = 8787
DEFAULT_SIGMA_FACTOR = 3.0
LEVELS = ('ok', 'warn', 'error', 'stale')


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
    return monitor_config(ros.get('monitor'), source=str(path), iru_rate_hz=rate)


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


def _num(v: Any) -> Optional[float]:
    """Return a float for JSON, None when missing or not finite (JSON has no NaN)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _nums(values: Sequence[Any]) -> list[Optional[float]]:
    return [_num(v) for v in values]


def _age_text(what: str, age: Optional[float]) -> str:
    return f'no {what} yet' if age is None else f'no {what} for {age:.1f} s'


def _level_name(level: int) -> str:
    return LEVELS[level] if 0 <= level < len(LEVELS) else 'error'


@dataclass
class _Status:
    level: int
    message: str
    values: dict[str, str]
    received: float


class MonitorState:
    """
    The node's latest outputs and the estimate history, shared by the two threads.

    Parameters
    ----------
    config : MonitorConfig
        Tolerances for the verdicts.
    stale_after : float
        s without an estimate after which the page calls it stale.
    diag_stale_after : float
        s without the filter status after which the page calls the node silent
        (diagnostics come at 1 Hz).
    history_period : float
        s of estimate time between stored history points (the latest estimate is always
        kept).
    max_points : int
        History length; when reached, every other point is dropped, so the whole
        flight stays on the plot at half the resolution.
    clock : callable
        Monotonic seconds (``time.monotonic``; tests pass their own).
    """

    def __init__(self, config: Optional[MonitorConfig] = None, *, stale_after: float = 1.0,
                 diag_stale_after: float = 3.0, history_period: float = 0.02,
                 max_points: int = 20000, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.config = config or MonitorConfig()
        self.stale_after = float(stale_after)
        self.diag_stale_after = float(diag_stale_after)
        self.history_period = float(history_period)
        self.max_points = max(int(max_points), 16)
        self._clock = clock
        self._lock = threading.Lock()
        self.instance = secrets.token_hex(6)
        self._started = clock()
        self.flight = 0
        self.names: tuple[str, ...] = ()
        self._seq = 0
        self._seqs: list[int] = []
        self._points: list[tuple[int, float, tuple, tuple]] = []
        self._t0: Optional[float] = None
        self._last_hist_t = -math.inf
        self._est: Optional[tuple[float, tuple, tuple, float]] = None
        self._cg: Optional[tuple[float, float, float, float, float]] = None
        self._status: dict[str, _Status] = {}
        self._receipts: deque = deque(maxlen=2000)
        self.counts = {'state': 0, 'cg': 0, 'diagnostics': 0}
        self.node_restarts = 0
        self._processed = -1

    # --- input (ROS thread) -----------------------------------------------------------

    def on_state(self, t: float, names: Sequence[str], position: Sequence[float],
                 velocity: Sequence[float]) -> None:
        """
        Take one ``/kew/estimate/state`` message.

        Parameters
        ----------
        t : float
            Header stamp (estimate time), s.
        names : sequence of str
            State names.
        position, velocity : sequence of float
            Estimates and their 1σ, in the order of ``names``.
        """
        now = self._clock()
        names = tuple(str(n) for n in names)
        x = tuple(float(v) for v in position)
        s = tuple(float(v) for v in velocity)
        if len(x) != len(names):
            return
        if len(s) != len(names):
            s = (math.nan,) * len(names)
        with self._lock:
            self.counts['state'] += 1
            self._receipts.append(now)
            last_t = self._est[0] if self._est is not None else None
            if (names != self.names or last_t is None or t < last_t
                    or t - last_t > NEW_FLIGHT_GAP_S):
                self._new_flight(names, t)
            self._est = (t, x, s, now)
            if t - self._last_hist_t >= self.history_period:
                self._seq += 1
                self._points.append((self._seq, t, x, s))
                self._seqs.append(self._seq)
                self._last_hist_t = t
                if len(self._points) > self.max_points:
                    self._points = self._points[::2]
                    self._seqs = [p[0] for p in self._points]

    def _new_flight(self, names: tuple[str, ...], t: float) -> None:
        self.flight += 1
        self.names = names
        self._points = []
        self._seqs = []
        self._t0 = t
        self._last_hist_t = -math.inf

    def on_cg(self, t: float, x: float, y: float, z: float) -> None:
        """Take one ``/kew/estimate/cg`` message (stamp and point, s and m)."""
        now = self._clock()
        with self._lock:
            self.counts['cg'] += 1
            self._cg = (float(t), float(x), float(y), float(z), now)

    def on_diagnostics(self, statuses: Sequence[tuple[str, int, str, Sequence[tuple[str, str]]]]
                       ) -> None:
        """
        Take the statuses of one ``/diagnostics`` message.

        Parameters
        ----------
        statuses : sequence of (name, level, message, values)
            Level 0 OK .. 3 STALE; values as (key, value) strings. Statuses other than
            the node's two are ignored (other nodes share the topic).
        """
        now = self._clock()
        with self._lock:
            for name, level, message, values in statuses:
                if name not in (FILTER_STATUS, INPUTS_STATUS):
                    continue
                vals = {str(k): str(v) for k, v in values}
                self._status[name] = _Status(int(level), str(message), vals, now)
                if name == FILTER_STATUS:
                    self.counts['diagnostics'] += 1
                    try:
                        processed = int(vals.get('samples_processed', ''))
                    except ValueError:
                        processed = -1
                    # a restarted node counts from zero again
                    if 0 <= processed < self._processed:
                        self.node_restarts += 1
                    if processed >= 0:
                        self._processed = processed

    # --- output (HTTP threads) -------------------------------------------------------

    def snapshot(self, since: int = 0, flight: int = 0) -> dict[str, Any]:
        """
        Return everything the page shows, JSON-ready (no NaN: missing is ``None``).

        Parameters
        ----------
        since : int
            Last history sequence number the page holds; only newer points are sent.
        flight : int
            The flight the page holds; a different one (or ``since`` ahead of the
            server, i.e. a restarted monitor) sends the whole history with
            ``history.reset`` true.

        Returns
        -------
        dict
            See the README; keys ``server``, ``config``, ``flight``, ``names``,
            ``history``, ``estimate``, ``cg``, ``filter``, ``inputs``, ``banner``,
            ``staleness``, ``verdict``, ``health``, ``filter_rows``, ``counts``,
            ``node_restarts``.
        """
        with self._lock:
            now = self._clock()
            reset = flight != self.flight or since > self._seq or since < 0
            start = 0 if reset else bisect.bisect_right(self._seqs, since)
            points = self._points[start:]
            est = self._est
            cg = self._cg
            filt = self._status.get(FILTER_STATUS)
            inputs = self._status.get(INPUTS_STATUS)
            names = self.names
            t0 = self._t0
            out_flight = self.flight
            seq = self._seq
            rate = self._rate(now)
            counts = dict(self.counts)
            restarts = self.node_restarts
        cfg = self.config
        est_age = None if est is None else now - est[3]
        diag_age = None if filt is None else now - filt.received
        est_stale = est_age is None or est_age > self.stale_after
        diag_stale = diag_age is None or diag_age > self.diag_stale_after
        estimate = None
        if est is not None:
            estimate = {'t': _num(est[0]), 'x': dict(zip(names, _nums(est[1]))),
                        'sigma': dict(zip(names, _nums(est[2]))), 'age_s': est_age,
                        'stale': est_stale, 'rate_hz': rate}
        return {
            'server': {'instance': self.instance, 'uptime_s': now - self._started,
                       'wall_time': time.time()},
            'config': {'tolerance': cfg.tolerance, 'nominal': cfg.nominal,
                       'sigma_factor': cfg.sigma_factor, 'source': cfg.source,
                       'stale_after_s': self.stale_after,
                       'diag_stale_after_s': self.diag_stale_after},
            'flight': out_flight,
            'names': list(names),
            'params': [n for n in names if n not in RATE_STATES],
            'history': {'reset': reset, 'seq': seq, 't0': _num(t0),
                        'points': [[p[0], _num(p[1]), _nums(p[2]), _nums(p[3])]
                                   for p in points]},
            'estimate': estimate,
            'cg': None if cg is None else {
                't': _num(cg[0]), 'x': _num(cg[1]), 'y': _num(cg[2]), 'z': _num(cg[3]),
                'age_s': now - cg[4]},
            'filter': None if filt is None else {
                'level': filt.level, 'level_name': _level_name(filt.level),
                'message': filt.message, 'mode': filt.values.get('mode'),
                'values': filt.values, 'age_s': diag_age, 'stale': diag_stale},
            'inputs': None if inputs is None else {
                'level': inputs.level, 'level_name': _level_name(inputs.level),
                'message': inputs.message, 'values': inputs.values,
                'age_s': now - inputs.received},
            'staleness': {
                'estimate': {'age_s': est_age, 'stale': est_stale,
                             'text': _age_text('estimate', est_age) if est_stale else ''},
                'diagnostics': {'age_s': diag_age, 'stale': diag_stale,
                                'text': _age_text('diagnostics from the node', diag_age)
                                if diag_stale else ''}},
            'banner': banner(filt.values.get('mode') if filt else None,
                             filt.message if filt else '', est_age, diag_age,
                             self.stale_after, self.diag_stale_after),
            'verdict': verdicts(names, est[1] if est else (), est[2] if est else (), cfg),
            'health': health_rows(filt.values if filt else {}, inputs, cfg),
            'filter_rows': filter_rows(filt.values if filt else {}),
            'counts': counts,
            'node_restarts': restarts,
        }

    def _rate(self, now: float, span: float = 5.0) -> float:
        if not self._receipts:
            return 0.0
        recent = [r for r in self._receipts if r >= now - span]
        first = self._receipts[0]
        elapsed = min(span, now - first)
        return len(recent) / elapsed if elapsed > 0.0 else 0.0


_MODES = {
    'active': ('ok', 'ACTIVE', 'estimating c.g. and misalignments'),
    'frozen': ('warn', 'FROZEN', 'divert timing mismatch: c.g. and misalignments held, '
                                 'rates only'),
    'off': ('info', 'THRUSTER OFF', 'no estimated divert thruster firing: c.g. and '
                                    'misalignments held, rates only'),
    'none': ('error', 'NO IRU DATA', 'the node has processed no IRU sample'),
}


def banner(mode: Optional[str], message: str, est_age: Optional[float],
           diag_age: Optional[float], stale_after: float, diag_stale_after: float
           ) -> dict[str, Any]:
    """
    Return the banner: ``mode``, ``level`` (css class), ``title`` and ``detail``.

    Parameters
    ----------
    mode : str or None
        ``mode`` of the latest filter status (``active``, ``frozen``, ``off``, ``none``).
    message : str
        Its message.
    est_age, diag_age : float or None
        s since the latest estimate / filter status (None: never).
    stale_after, diag_stale_after : float
        The staleness bounds, s.

    Returns
    -------
    dict
        ``mode`` is the filter mode, or ``waiting`` (nothing from the node yet),
        ``silent`` (diagnostics stopped) or ``quiet`` (the node is up, estimates
        stopped).
    """
    if diag_age is None and est_age is None:
        return {'mode': 'waiting', 'level': 'stale', 'title': 'WAITING',
                'detail': 'nothing from the kew_estimator node yet'}
    if diag_age is None or diag_age > diag_stale_after:
        detail = _age_text('diagnostics from the node', diag_age)
        if est_age is not None and est_age <= stale_after:
            detail += ' (estimates still arriving)'
        return {'mode': 'silent', 'level': 'stale', 'title': 'NODE SILENT', 'detail': detail}
    level, title, detail = _MODES.get(mode or '', ('warn', str(mode or 'unknown').upper(),
                                                   message))
    if mode != 'none' and (est_age is None or est_age > stale_after):
        return {'mode': 'quiet', 'level': 'stale', 'title': 'NO ESTIMATES',
                'detail': f'{_age_text("estimate", est_age)}; last filter mode: {title}'}
    return {'mode': mode, 'level': level, 'title': title, 'detail': detail}


def verdicts(names: Sequence[str], x: Sequence[float], sigma: Sequence[float],
             config: MonitorConfig) -> dict[str, Any]:
    """
    Judge every toleranced state; see :func:`assess`.

    Returns
    -------
    dict
        ``overall`` (``go``, ``nogo``, ``marginal``, ``none`` without tolerances or
        estimate), ``states`` (name to verdict, deviation, bound and tolerance) and
        ``missing`` (toleranced states the node does not estimate).
    """
    values = dict(zip(names, x))
    sigmas = dict(zip(names, sigma))
    states: dict[str, Any] = {}
    missing = []
    k = config.sigma_factor
    for name, tol in config.tolerance.items():
        if name not in values:
            if names:   # before the first estimate nothing is known to be missing
                missing.append(name)
            continue
        v, s = values[name], sigmas.get(name, math.nan)
        nominal = config.nominal.get(name, 0.0)
        states[name] = {'verdict': assess(v, s, tol, nominal, k), 'tolerance': tol,
                        'nominal': nominal, 'deviation': _num(abs(v - nominal)),
                        'bound': _num(k * abs(s))}
    found = [s['verdict'] for s in states.values()]
    if not found:
        overall = 'none'
    elif 'nogo' in found:
        overall = 'nogo'
    elif all(v == 'go' for v in found):
        overall = 'go'
    else:
        overall = 'marginal'
    return {'overall': overall, 'states': states, 'missing': missing}


def _int(values: Mapping[str, str], key: str) -> Optional[int]:
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return None


def health_rows(values: Mapping[str, str], inputs: Optional[_Status],
                config: MonitorConfig) -> list[dict[str, Any]]:
    """
    Return the input-health table: rows of ``label``, ``value`` (text) and ``level``.

    Parameters
    ----------
    values : Mapping
        The filter status values (the live node adds its input health there).
    inputs : _Status or None
        The ``kew_estimator: inputs`` status.
    config : MonitorConfig
        For the expected IRU rate.

    Returns
    -------
    list of dict
        ``level`` is ``ok``, ``warn`` or ``error``.
    """
    rows: list[dict[str, Any]] = []

    def add(key: str, label: str, value: str, level: str = 'ok') -> None:
        rows.append({'key': key, 'label': label, 'value': value, 'level': level})

    if inputs is not None:
        add('inputs', 'inputs', inputs.message, _level_name(inputs.level))
    iru = _num(values.get('iru_rate_hz'))
    if iru is not None:
        level = 'ok'
        expected = config.iru_rate_hz
        if math.isfinite(expected):
            level = 'ok' if iru >= 0.9 * expected else ('warn' if iru > 0.0 else 'error')
        text = f'{iru:.1f} Hz' + (f' (expected {expected:.0f})' if math.isfinite(expected)
                                  else '')
        add('iru_rate_hz', 'IRU rate', text, level)
    valve = _num(values.get('valve_rate_hz'))
    if valve is not None:
        add('valve_rate_hz', 'valve command rate', f'{valve:.1f} Hz',
            'ok' if valve > 0.0 else 'warn')
    for key, label in (('iru_received', 'IRU samples received'),
                       ('valve_received', 'valve messages received')):
        n = _int(values, key)
        if n is not None:
            add(key, label, str(n))
    for key, label in (('late_iru', 'late IRU samples'), ('late_valve', 'late valve commands'),
                       ('shed_iru', 'IRU samples shed (node behind its input)')):
        n = _int(values, key)
        if n is not None:
            add(key, label, str(n), 'warn' if n else 'ok')
    processed = _int(values, 'samples_processed')
    rejected = _int(values, 'samples_rejected')
    if processed is not None:
        add('samples_processed', 'samples processed', str(processed))
    if rejected is not None:
        reasons = ', '.join(f'{k[len("rejected_"):]} {v}' for k, v in sorted(values.items())
                            if k.startswith('rejected_') and v not in ('0', ''))
        add('samples_rejected', 'samples rejected',
            str(rejected) + (f' ({reasons})' if reasons else ''), 'warn' if rejected else 'ok')
    bad_valves = sum(int(v) for k, v in values.items()
                     if k.startswith('valve_rejected_') and v.isdigit())
    if any(k.startswith('valve_rejected_') for k in values):
        add('valve_rejected', 'valve entries dropped', str(bad_valves),
            'warn' if bad_valves else 'ok')
    for key, label in (('latency', 'latency receipt to publish'),
                       ('processing_latency', 'processing latency'),
                       ('queue_age', 'wait in the input queue')):
        p50 = _num(values.get(f'{key}_p50_ms'))
        p99 = _num(values.get(f'{key}_p99_ms'))
        if p50 is not None or p99 is not None:
            text = (f'p50 {p50:.2f} ms, ' if p50 is not None else '') + \
                (f'p99 {p99:.2f} ms' if p99 is not None else '')
            add(f'{key}_ms', label, text.rstrip(', '))
    held = _int(values, 'reorder_held')
    if held is not None:
        add('reorder_held', 'held for stamp ordering',
            f'{held} (max {values.get("reorder_max_held", "?")}, window '
            f'{values.get("reorder_window_s", "?")} s)')
    errors = sum(int(v) for k, v in values.items() if k.startswith('error_') and v.isdigit())
    if errors:
        add('errors', 'node errors', str(errors), 'error')
    return rows


def filter_rows(values: Mapping[str, str]) -> list[dict[str, str]]:
    """Return the filter table (``label``, ``value``): switches, NIS, time per mode, mass."""
    rows = []
    if 'switches' in values:
        rows.append({'label': 'freeze/resume switches', 'value': values['switches']})
    nis = _num(values.get('nis_mean_per_dof'))
    if nis is not None:
        rows.append({'label': 'mean NIS per dof (about 1)', 'value': f'{nis:.2f}'})
    for mode in ('active', 'frozen', 'off'):
        secs = _num(values.get(f'time_{mode}'))
        if secs is not None:
            rows.append({'label': f'time {mode}', 'value': f'{secs:.2f} s'})
    mass = _num(values.get('mass'))
    if mass is not None:
        rows.append({'label': 'mass', 'value': f'{mass:.3f} kg'})
    t = _num(values.get('t'))
    if t is not None:
        rows.append({'label': 'estimate time', 'value': f'{t:.3f} s'})
    return rows


# --- HTTP ----------------------------------------------------------------------------

_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
_LOOPBACK_NAMES = ('localhost', 'localhost.localdomain', 'ip6-localhost')


def _is_loopback(host: str) -> bool:
    host = host.strip('[]')
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_of(header: str) -> str:
    """Host name of a ``Host`` header (``[::1]:8787`` -> ``::1``, ``a:80`` -> ``a``)."""
    header = header.strip()
    if header.startswith('['):
        return header[1:header.find(']')] if ']' in header else header
    return header.rsplit(':', 1)[0] if header.count(':') == 1 else header


class MonitorServer(ThreadingHTTPServer):
    """
    The page's HTTP server.

    Parameters
    ----------
    host : str
        Address to bind (``127.0.0.1`` by default; ``0.0.0.0`` or ``::`` for all).
    port : int
        TCP port (0 picks a free one; see :attr:`url`).
    state : MonitorState
        What ``/api/state`` reports.
    """

    daemon_threads = True
    allow_reuse_address = True
    #: connections waiting to be accepted (the page keeps one alive, a few tabs more)
    request_queue_size = 32

    def __init__(self, host: str, port: int, state: MonitorState) -> None:
        import socket

        self.address_family = socket.AF_INET6 if ':' in host else socket.AF_INET
        self.state = state
        self.loopback_only = _is_loopback(host)
        super().__init__((host, port), MonitorHandler)

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        shown = f'[{host}]' if ':' in str(host) else str(host)
        return f'http://{shown}:{port}/'


class MonitorHandler(BaseHTTPRequestHandler):
    """GET/HEAD of :data:`ASSETS` and ``/api/state``; everything else is refused."""

    server: MonitorServer
    server_version = 'kew-estimator-monitor'
    sys_version = ''
    protocol_version = 'HTTP/1.1'
    #: s a silent keep-alive connection is held
    timeout = 30

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        """Serve an allow-listed asset or the state."""
        self._serve(head=False)

    def do_HEAD(self) -> None:  # noqa: N802
        """As GET, without the body."""
        self._serve(head=True)

    def _refuse_method(self) -> None:
        self._send(HTTPStatus.METHOD_NOT_ALLOWED, b'method not allowed\n',
                   'text/plain; charset=utf-8', extra={'Allow': 'GET, HEAD'})

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse_method  # noqa: N815

    def _serve(self, head: bool) -> None:
        if self.server.loopback_only and not _is_loopback(_host_of(self.headers.get('Host',
                                                                                    ''))):
            self._send(HTTPStatus.FORBIDDEN, b'unexpected Host header\n',
                       'text/plain; charset=utf-8', head=head)
            return
        parts = urlsplit(self.path)
        asset = ASSETS.get(parts.path)
        if asset is not None:
            ctype, body = asset
            self._send(HTTPStatus.OK, body, ctype, head=head,
                       extra={'Cache-Control': 'no-cache'})
            return
        if parts.path == '/api/state':
            try:
                since, flight = _query_ints(parts.query, ('since', 'flight'))
            except ValueError:
                self._send(HTTPStatus.BAD_REQUEST, b'since and flight must be integers\n',
                           'text/plain; charset=utf-8', head=head)
                return
            snap = self.server.state.snapshot(since=since, flight=flight)
            body = json.dumps(snap, separators=(',', ':'), allow_nan=False).encode()
            self._send(HTTPStatus.OK, body, 'application/json', head=head,
                       extra={'Cache-Control': 'no-store'})
            return
        self._send(HTTPStatus.NOT_FOUND, b'not found\n', 'text/plain; charset=utf-8', head=head)

    def _send(self, status: HTTPStatus, body: bytes, ctype: str, head: bool = False,
              extra: Optional[Mapping[str, str]] = None) -> None:
        self.send_response(status)
        self.send_header('Content-Type', ctype)
        self.send_header('Content-Length', str(len(body)))
        self.send_header('Content-Security-Policy', _CSP)
        self.send_header('X-Content-Type-Options', 'nosniff')
        self.send_header('X-Frame-Options', 'DENY')
        self.send_header('Referrer-Policy', 'no-referrer')
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        """Log refused requests only (the page polls ten times a second)."""
        if len(args) >= 2 and str(args[1]).startswith(('2', '3')):
            return
        sys.stderr.write(f'kew-estimator monitor: {self.address_string()} '
                         f'{format % args}\n')


def _query_ints(query: str, keys: Sequence[str]) -> list[int]:
    """Return the integer query parameters ``keys`` (0 when absent); ValueError if bad."""
    q = parse_qs(query, keep_blank_values=True, max_num_fields=8) if query else {}
    out = []
    for key in keys:
        vals = q.get(key)
        if not vals:
            out.append(0)
            continue
        text = vals[-1]
        if not text.isdigit() or len(text) > 15:
            raise ValueError(key)
        out.append(int(text))
    return out


# --- ROS -----------------------------------------------------------------------------

def _stamp(header: Any) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _level(level: Any) -> int:
    """Return a ``DiagnosticStatus`` level as an int (rclpy gives ``bytes``)."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


class RosBridge:
    """
    Subscribe to the node's outputs in a private rclpy context and background thread.

    Parameters
    ----------
    state : MonitorState
        Receives every message.
    ros_args : sequence of str
        ``--ros-args ...`` for the monitor's own node (remapping, domain, log level).
    """

    def __init__(self, state: MonitorState, ros_args: Sequence[str] = ()) -> None:
        self.state = state
        self.ros_args = list(ros_args)
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.context: Any = None
        self.node: Any = None
        self.executor: Any = None
        self.error: Optional[BaseException] = None

    def start(self) -> None:
        """Create the context, node, subscriptions and the spinning thread."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        self.context = Context()
        rclpy.init(args=[MONITOR_NODE_NAME] + self.ros_args, context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(MONITOR_NODE_NAME, context=self.context)
        # reliable so the last estimate of a flight is never lost; keep-last, so a slow
        # monitor drops old samples rather than holding the node's writer back
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.RELIABLE)
        st = self.state
        self.node.create_subscription(
            JointState, TOPIC_STATE,
            lambda m: st.on_state(_stamp(m.header), m.name, m.position, m.velocity), qos)
        self.node.create_subscription(
            PointStamped, TOPIC_CG,
            lambda m: st.on_cg(_stamp(m.header), m.point.x, m.point.y, m.point.z), qos)
        self.node.create_subscription(
            DiagnosticArray, TOPIC_DIAGNOSTICS,
            lambda m: st.on_diagnostics([(s.name, _level(s.level), s.message,
                                          [(kv.key, kv.value) for kv in s.values])
                                         for s in m.status]), qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='kew-monitor-ros',
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # e.g. the context shut down under us
            if not self._stop.is_set():
                self.error = exc
                print(f'kew-estimator monitor: ROS executor stopped ({exc!r})',
                      file=sys.stderr)

    def stop(self) -> None:
        """Stop the thread and leave the DDS domain (idempotent)."""
        import rclpy

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
            self.context = None


# --- command line --------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='kew-estimator monitor',
        description='Serve the live monitor page: estimates with sigma bands, filter mode, '
                    'input health and go/no-go against the parameter file\'s tolerances.')
    p.add_argument('--params', metavar='FILE',
                   help='ICD parameter file; its optional monitor section gives the '
                        'tolerances (monitor: {tolerance: {x_cg: 0.01, ...}})')
    p.add_argument('--host', default='127.0.0.1',
                   help='address to bind (default 127.0.0.1; 0.0.0.0 to serve the range '
                        'network)')
    p.add_argument('--port', type=int, default=DEFAULT_PORT,
                   help=f'TCP port (default {DEFAULT_PORT}; 0 = any free port)')
    p.add_argument('--stale', type=float, default=1.0, metavar='S',
                   help='seconds without an estimate before the page calls it stale '
                        '(default 1)')
    p.add_argument('--history-rate', type=float, default=50.0, metavar='HZ',
                   help='history points kept per second of flight (default 50)')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator monitor`` until SIGINT or SIGTERM.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ROS arguments may follow ``--ros-args``.

    Returns
    -------
    int
        0 after a clean shutdown, 2 for bad usage or a refused parameter file,
        1 when the server or ROS cannot start (one line on stderr).
    """
    args_in, ros_args = split_ros_args(argv)
    args = _parser().parse_args(args_in)
    if not (0 <= args.port <= 65535):
        print('kew-estimator monitor: --port must be 0..65535', file=sys.stderr)
        return 2
    if not (args.stale > 0.0 and args.history_rate > 0.0):
        print('kew-estimator monitor: --stale and --history-rate must be > 0',
              file=sys.stderr)
        return 2
    try:
        config = load_monitor_config(args.params) if args.params else MonitorConfig()
    except MonitorConfigError as exc:
        print(f'kew-estimator monitor: {exc}', file=sys.stderr)
        return 2
    state = MonitorState(config, stale_after=args.stale,
                         history_period=1.0 / args.history_rate)
    try:
        server = MonitorServer(args.host, args.port, state)
    except OSError as exc:
        print(f'kew-estimator monitor: cannot serve on {args.host}:{args.port} '
              f'({exc.strerror or exc})', file=sys.stderr)
        return 1
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    bridge = RosBridge(state, ros_args)
    thread = threading.Thread(target=server.serve_forever, kwargs={'poll_interval': 0.2},
                              name='kew-monitor-http', daemon=True)
    status = 0
    try:
        try:
            bridge.start()
        except Exception as exc:
            print(f'kew-estimator monitor: cannot start ROS 2 ({" ".join(str(exc).split())})',
                  file=sys.stderr)
            return 1
        thread.start()
        tol = ', '.join(f'{k} {v:g}' for k, v in config.tolerance.items()) or 'none'
        print(f'kew-estimator monitor: serving {server.url} (tolerances: {tol})', flush=True)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        if thread.is_alive():
            server.shutdown()
        server.server_close()
        bridge.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status


# --- page assets (served from memory; nothing is read from disk) ---------------------

_INDEX = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>kew_estimator monitor</title>
<link rel="icon" href="data:,">
<link rel="stylesheet" href="/monitor.css">
</head>
<body data-updates="0">
<header id="banner" class="banner stale" data-mode="waiting">
  <div class="banner-text">
    <div id="banner-title" class="banner-title">WAITING</div>
    <div id="banner-detail" class="banner-detail">connecting to the monitor server</div>
  </div>
  <div id="verdict" class="verdict none" data-verdict="none">NO TOLERANCES</div>
</header>
<div id="staleness" class="staleness" hidden></div>
<main>
  <section id="params" class="params"></section>
  <aside class="side">
    <h2>c.g. <span class="topic">/kew/estimate/cg</span></h2>
    <table class="kv">
      <tr><th>x</th><td><span id="cg-x" data-value="">-</span> mm</td></tr>
      <tr><th>y</th><td><span id="cg-y" data-value="">-</span> mm</td></tr>
      <tr><th>z</th><td><span id="cg-z" data-value="">-</span> mm</td></tr>
      <tr><th>stamp</th><td id="cg-t" data-value="">-</td></tr>
    </table>
    <h2>body rates</h2>
    <table class="kv" id="rates"></table>
    <h2>input health</h2>
    <table class="kv" id="health"></table>
    <h2>filter</h2>
    <table class="kv" id="filter"></table>
  </aside>
</main>
<footer id="footer">kew_estimator monitor</footer>
<script src="/monitor.js"></script>
</body>
</html>
"""

_CSS = """
:root { --bg: #0f172a; --panel: #1e293b; --line: #334155; --text: #e2e8f0;
  --muted: #94a3b8; --ok: #15803d; --warn: #b45309; --error: #b91c1c; --info: #1d4ed8;
  --stale: #475569; }
* { box-sizing: border-box; }
body { margin: 0; background: var(--bg); color: var(--text);
  font: 14px/1.35 system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif; }
.banner { display: flex; align-items: center; justify-content: space-between;
  padding: 10px 18px; gap: 16px; }
.banner.ok { background: var(--ok); } .banner.warn { background: var(--warn); }
.banner.error { background: var(--error); } .banner.info { background: var(--info); }
.banner.stale { background: repeating-linear-gradient(135deg, #475569 0 14px,
  #3b4656 14px 28px); }
.banner-title { font-size: 30px; font-weight: 800; letter-spacing: 0.04em; }
.banner-detail { font-size: 15px; opacity: 0.95; }
.verdict { font-size: 26px; font-weight: 800; padding: 6px 16px; border-radius: 6px;
  border: 2px solid rgba(255,255,255,0.6); white-space: nowrap; }
.go { background: var(--ok); } .nogo { background: var(--error); }
.marginal { background: var(--warn); } .none { background: var(--stale); }
.staleness { background: #7f1d1d; padding: 6px 18px; font-weight: 700; font-size: 16px; }
main { display: grid; grid-template-columns: minmax(0, 1fr) 340px; gap: 12px;
  padding: 12px; }
.params { display: grid; grid-template-columns: repeat(auto-fill, minmax(380px, 1fr));
  gap: 12px; align-content: start; }
.card { background: var(--panel); border-radius: 8px; padding: 8px 10px;
  border-left: 6px solid var(--stale); }
.card.go { border-left-color: #22c55e; background: var(--panel); }
.card.nogo { border-left-color: #ef4444; background: #3b1d24; }
.card.marginal { border-left-color: #f59e0b; background: var(--panel); }
.card.none { background: var(--panel); }
.card-head { display: flex; justify-content: space-between; align-items: baseline; }
.card-name { font-weight: 700; font-size: 16px; }
.badge { font-weight: 800; padding: 1px 8px; border-radius: 4px; font-size: 13px; }
.value { font-size: 24px; font-variant-numeric: tabular-nums; margin: 2px 0; }
.value .pm, .value .unit { color: var(--muted); font-size: 16px; }
.tol { color: var(--muted); font-size: 12px; }
canvas { width: 100%; height: 150px; display: block; margin-top: 4px; }
.side h2 { font-size: 13px; text-transform: uppercase; letter-spacing: 0.06em;
  color: var(--muted); margin: 12px 0 4px; }
.side h2:first-child { margin-top: 0; }
.topic { text-transform: none; letter-spacing: 0; font-weight: 400; }
table.kv { width: 100%; border-collapse: collapse; background: var(--panel);
  border-radius: 6px; font-variant-numeric: tabular-nums; }
table.kv th { text-align: left; font-weight: 400; color: var(--muted); width: 46%;
  padding: 3px 8px; vertical-align: top; }
table.kv td { padding: 3px 8px; }
table.kv tr + tr { border-top: 1px solid var(--line); }
tr.warn td { color: #fbbf24; font-weight: 700; }
tr.error td { color: #f87171; font-weight: 700; }
footer { color: var(--muted); padding: 4px 14px 12px; font-size: 12px; }
@media (max-width: 900px) { main { grid-template-columns: 1fr; } }
"""

_JS = r"""'use strict';
(function () {
  const POLL_MS = 100;
  const MAX_POINTS = 40000;
  const RATES = ['p', 'q', 'r'];
  const VERDICT_TEXT = {go: 'GO', nogo: 'NO-GO', marginal: 'MARGINAL', none: 'NO TOLERANCES'};
  const st = {
    instance: null, flight: 0, seq: 0, t0: null, t: [], x: {}, s: {}, names: [],
    params: [], data: null, updates: 0, lastOk: null, failing: false, drawPending: false,
  };
  const $ = (id) => document.getElementById(id);

  function scaleOf(name) {
    if (name.endsWith('_cg')) return {k: 1e3, unit: 'mm'};
    if (RATES.includes(name)) return {k: 1e3, unit: 'mrad/s'};
    return {k: 1e3, unit: 'mrad'};
  }

  function fmt(v, k, digits) {
    if (v === null || v === undefined || !Number.isFinite(v)) return '-';
    return (v * k).toFixed(digits);
  }

  function setValue(el, v, k, digits) {
    el.textContent = fmt(v, k, digits);
    el.dataset.value = (v === null || v === undefined) ? '' : String(v);
  }

  function clearHistory() {
    st.seq = 0; st.t = []; st.x = {}; st.s = {}; st.t0 = null;
  }

  function buildCards(params) {
    const box = $('params');
    box.textContent = '';
    for (const name of params) {
      const sc = scaleOf(name);
      const card = document.createElement('div');
      card.className = 'card none';
      card.id = 'card-' + name;
      card.innerHTML =
        '<div class="card-head"><span class="card-name"></span>' +
        '<span class="badge none"></span></div>' +
        '<div class="value"><span class="v" data-value="">-</span> <span class="pm">&plusmn;' +
        '</span> <span class="sig" data-value="">-</span> <span class="unit"></span>' +
        ' <span class="pm">(1&sigma;)</span></div><div class="tol"></div><canvas></canvas>';
      card.querySelector('.card-name').textContent = name;
      card.querySelector('.badge').id = 'badge-' + name;
      card.querySelector('.v').id = 'val-' + name;
      card.querySelector('.sig').id = 'sig-' + name;
      card.querySelector('.unit').textContent = sc.unit;
      card.querySelector('.tol').id = 'tol-' + name;
      card.querySelector('canvas').id = 'plot-' + name;
      box.appendChild(card);
    }
  }

  function table(el, rows) {
    el.textContent = '';
    for (const row of rows) {
      const tr = document.createElement('tr');
      if (row.level && row.level !== 'ok') tr.className = row.level;
      if (row.key) tr.dataset.key = row.key;
      const th = document.createElement('th');
      th.textContent = row.label;
      const td = document.createElement('td');
      td.textContent = row.value;
      tr.appendChild(th); tr.appendChild(td);
      el.appendChild(tr);
    }
  }

  function apply(d, sentSince) {
    // the response holds the whole history when asked from 0 or when the server says so
    const full = d.history.reset || sentSince === 0;
    let take = true;
    if (d.server.instance !== st.instance || d.flight !== st.flight) {
      st.instance = d.server.instance;   // a restarted monitor or a new flight
      st.flight = d.flight;
      clearHistory();
      take = full;                       // otherwise the next poll asks from 0
    } else if (d.history.reset) {
      clearHistory();
    }
    const namesKey = d.names.join(',');
    if (namesKey !== st.names.join(',')) {
      st.names = d.names.slice();
      st.params = d.params.slice();
      buildCards(st.params);
    }
    if (!take) { st.data = d; render(d); return; }
    st.t0 = d.history.t0;
    for (const p of d.history.points) {
      st.t.push(p[1]);
      d.names.forEach((n, i) => {
        (st.x[n] = st.x[n] || []).push(p[2][i]);
        (st.s[n] = st.s[n] || []).push(p[3][i]);
      });
    }
    if (d.history.points.length) st.seq = d.history.points[d.history.points.length - 1][0];
    if (st.t.length > MAX_POINTS) {
      const keep = (a) => a.filter((_, i) => i % 2 === 0);
      st.t = keep(st.t);
      for (const n of st.names) { st.x[n] = keep(st.x[n]); st.s[n] = keep(st.s[n]); }
    }
    st.data = d;
    render(d);
    st.updates += 1;
    document.body.dataset.updates = String(st.updates);
    document.body.dataset.seq = String(st.seq);
    document.body.dataset.flight = String(st.flight);
    if (!st.drawPending) { st.drawPending = true; requestAnimationFrame(drawAll); }
  }

  function render(d) {
    const b = d.banner;
    const banner = $('banner');
    banner.className = 'banner ' + b.level;
    banner.dataset.mode = b.mode;
    $('banner-title').textContent = b.title;
    $('banner-detail').textContent = b.detail;
    const v = d.verdict.overall;
    const verdict = $('verdict');
    verdict.className = 'verdict ' + v;
    verdict.dataset.verdict = v;
    verdict.textContent = VERDICT_TEXT[v] || v;
    const stale = [d.staleness.estimate.text, d.staleness.diagnostics.text].filter((x) => x);
    showStale(stale.join(' \u2014 '));
    const est = d.estimate;
    const tol = d.config.tolerance;
    for (const name of st.params) {
      const sc = scaleOf(name);
      setValue($('val-' + name), est ? est.x[name] : null, sc.k, 3);
      setValue($('sig-' + name), est ? est.sigma[name] : null, sc.k, 3);
      const ver = d.verdict.states[name];
      const verdictName = ver ? ver.verdict : 'none';
      $('card-' + name).className = 'card ' + verdictName;
      $('card-' + name).dataset.verdict = verdictName;
      const badge = $('badge-' + name);
      badge.className = 'badge ' + verdictName;
      badge.textContent = ver ? VERDICT_TEXT[verdictName] : '';
      $('tol-' + name).textContent = ver
        ? `tolerance ${fmt(ver.nominal, sc.k, 1)} \u00b1 ${fmt(ver.tolerance, sc.k, 1)} ` +
          `${sc.unit}; deviation ${fmt(ver.deviation, sc.k, 2)} + ` +
          `${d.config.sigma_factor}\u03c3 ${fmt(ver.bound, sc.k, 2)}`
        : (name in tol ? '' : 'no tolerance configured');
    }
    const cg = d.cg;
    setValue($('cg-x'), cg ? cg.x : null, 1e3, 3);
    setValue($('cg-y'), cg ? cg.y : null, 1e3, 3);
    setValue($('cg-z'), cg ? cg.z : null, 1e3, 3);
    const cgt = cg && cg.t !== null ? cg.t : null;
    $('cg-t').textContent = cgt === null ? '-' : cgt.toFixed(3) + ' s';
    $('cg-t').dataset.value = cgt === null ? '' : String(cgt);
    table($('rates'), RATES.filter((n) => est && n in est.x).map((n) => ({
      label: n, value: `${fmt(est.x[n], 1e3, 2)} \u00b1 ${fmt(est.sigma[n], 1e3, 2)} mrad/s`,
    })));
    const filt = d.filter;
    const rows = filt ? [{label: 'status', value: filt.message,
                          level: filt.level_name === 'stale' ? 'warn' : filt.level_name},
                         {label: 'mode', value: filt.mode || '-'}] : [];
    table($('filter'), rows.concat(d.filter_rows));
    table($('health'), d.health);
    const restarts = d.node_restarts ? `; node restarted ${d.node_restarts}\u00d7` : '';
    const rate = est ? `${est.rate_hz.toFixed(0)} estimates/s` : 'no estimates';
    $('footer').textContent = `flight ${d.flight}, ${st.t.length} points, ${rate}${restarts}` +
      `; tolerances from ${d.config.source || '(no parameter file)'}; updated ` +
      new Date(d.server.wall_time * 1000).toISOString().replace('T', ' ').slice(0, 23) +
      ' UTC';
  }

  function showStale(text) {
    const el = $('staleness');
    el.hidden = !text;
    el.textContent = text;
  }

  function niceStep(range, n) {
    const raw = range / n;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const m = raw / p;
    return (m < 1.5 ? 1 : m < 3 ? 2 : m < 7 ? 5 : 10) * p;
  }

  function drawAll() {
    st.drawPending = false;
    const d = st.data;
    if (!d) return;
    for (const name of st.params) {
      const canvas = $('plot-' + name);
      if (canvas) draw(canvas, name, d);
    }
  }

  function draw(canvas, name, d) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    const T = st.t, X = st.x[name] || [], S = st.s[name] || [];
    const sc = scaleOf(name);
    const L = 52, R = 8, TOP = 6, B = 18;
    const pw = w - L - R, ph = h - TOP - B;
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillStyle = '#94a3b8';
    if (!T.length || st.t0 === null) {
      ctx.fillText('no estimate yet', L + 8, TOP + ph / 2);
      return;
    }
    const t0 = st.t0;
    const tmax = Math.max(T[T.length - 1] - t0, 1e-3);
    let lo = Infinity, hi = -Infinity;
    for (const v of X) { if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
    const ver = d.verdict.states[name];
    if (ver) {
      lo = Math.min(lo, ver.nominal - ver.tolerance);
      hi = Math.max(hi, ver.nominal + ver.tolerance);
    }
    const lastS = S[S.length - 1];
    if (lastS !== null && Number.isFinite(lastS)) {
      const lastX = X[X.length - 1];
      lo = Math.min(lo, lastX - 3 * lastS); hi = Math.max(hi, lastX + 3 * lastS);
    }
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) { lo = -1e-3; hi = 1e-3; }
    if (hi - lo < 1e-6) { lo -= 5e-4; hi += 5e-4; }
    const pad = 0.06 * (hi - lo); lo -= pad; hi += pad;
    const px = (t) => L + (t - t0) / tmax * pw;
    const py = (v) => TOP + (hi - v) / (hi - lo) * ph;
    // grid and y ticks in display units
    ctx.strokeStyle = '#334155'; ctx.lineWidth = 1;
    const step = niceStep((hi - lo) * sc.k, 4);
    ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
    for (let v = Math.ceil(lo * sc.k / step) * step; v <= hi * sc.k; v += step) {
      const y = Math.round(py(v / sc.k)) + 0.5;
      ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(L + pw, y); ctx.stroke();
      ctx.fillText(Math.abs(v) < step / 1e6 ? '0' : v.toPrecision(3).replace(/\.?0+$/, ''),
                   L - 4, y);
    }
    const tstep = niceStep(tmax, 6);
    ctx.textAlign = 'center'; ctx.textBaseline = 'top';
    for (let t = 0; t <= tmax + 1e-9; t += tstep) {
      const x = Math.round(px(t0 + t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x, TOP); ctx.lineTo(x, TOP + ph); ctx.stroke();
      ctx.fillText(t.toFixed(tstep < 1 ? 1 : 0) + ' s', x, TOP + ph + 3);
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(L, TOP, pw, ph); ctx.clip();
    const stride = Math.max(1, Math.floor(T.length / (pw * 2)));
    const idx = [];
    for (let i = 0; i < T.length; i += stride) idx.push(i);
    if (idx[idx.length - 1] !== T.length - 1) idx.push(T.length - 1);
    // k-sigma (light) and 1-sigma (dark) bands
    const band = (m, colour) => {
      ctx.beginPath();
      let first = true;
      for (const i of idx) {
        if (X[i] === null || S[i] === null) continue;
        const y = py(X[i] + m * S[i]);
        if (first) { ctx.moveTo(px(T[i]), y); first = false; } else ctx.lineTo(px(T[i]), y);
      }
      for (let j = idx.length - 1; j >= 0; j--) {
        const i = idx[j];
        if (X[i] === null || S[i] === null) continue;
        ctx.lineTo(px(T[i]), py(X[i] - m * S[i]));
      }
      ctx.closePath();
      ctx.fillStyle = colour;
      ctx.fill();
    };
    const k = d.config.sigma_factor;
    if (k > 1) band(k, 'rgba(56, 189, 248, 0.16)');
    band(1, 'rgba(56, 189, 248, 0.38)');
    // tolerance band edges
    if (ver) {
      ctx.setLineDash([6, 4]); ctx.strokeStyle = '#f87171'; ctx.lineWidth = 1.2;
      for (const v of [ver.nominal - ver.tolerance, ver.nominal + ver.tolerance]) {
        ctx.beginPath(); ctx.moveTo(L, py(v)); ctx.lineTo(L + pw, py(v)); ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    // estimate
    ctx.beginPath();
    let started = false;
    for (const i of idx) {
      if (X[i] === null) { started = false; continue; }
      if (!started) { ctx.moveTo(px(T[i]), py(X[i])); started = true; }
      else ctx.lineTo(px(T[i]), py(X[i]));
    }
    ctx.strokeStyle = '#f8fafc'; ctx.lineWidth = 1.6;
    ctx.stroke();
    ctx.restore();
    ctx.strokeStyle = '#475569';
    ctx.strokeRect(L + 0.5, TOP + 0.5, pw, ph);
    ctx.fillStyle = '#94a3b8'; ctx.textAlign = 'left'; ctx.textBaseline = 'top';
    ctx.fillText(sc.unit, 4, TOP);
    ctx.textAlign = 'right';
    ctx.fillText(k > 1 ? `band 1\u03c3 and ${k}\u03c3` : 'band 1\u03c3', L + pw - 4, TOP + 3);
  }

  async function poll() {
    const started = performance.now();
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), 3000);
    try {
      const since = st.seq;
      const r = await fetch(`/api/state?since=${since}&flight=${st.flight}`,
                            {cache: 'no-store', signal: ctl.signal});
      if (!r.ok) throw new Error('HTTP ' + r.status);
      apply(await r.json(), since);
      st.lastOk = performance.now();
      st.failing = false;
    } catch (e) {
      st.failing = true;
      const since = st.lastOk === null ? null : (performance.now() - st.lastOk) / 1000;
      const banner = $('banner');
      banner.className = 'banner stale';
      banner.dataset.mode = 'unreachable';
      $('banner-title').textContent = 'MONITOR OFFLINE';
      $('banner-detail').textContent = 'the monitor server does not answer';
      showStale(since === null ? 'no answer from the monitor server yet'
                               : `no answer from the monitor server for ${since.toFixed(1)} s`);
    } finally {
      clearTimeout(timer);
      setTimeout(poll, Math.max(0, POLL_MS - (performance.now() - started)));
    }
  }

  window.addEventListener('resize', () => {
    if (!st.drawPending) { st.drawPending = true; requestAnimationFrame(drawAll); }
  });
  poll();
})();
"""

#: The only paths served besides ``/api/state``: path -> (content type, body).
ASSETS: dict[str, tuple[str, bytes]] = {
    '/': ('text/html; charset=utf-8', _INDEX.encode()),
    '/index.html': ('text/html; charset=utf-8', _INDEX.encode()),
    '/monitor.css': ('text/css; charset=utf-8', _CSS.encode()),
    '/monitor.js': ('text/javascript; charset=utf-8', _JS.encode()),
}


if __name__ == '__main__':
    sys.exit(main())
