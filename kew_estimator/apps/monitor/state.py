# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
What the page shows: the node's latest outputs, the estimate history and their verdicts.

The ROS thread feeds a :class:`MonitorState`; the HTTP threads read
:meth:`MonitorState.snapshot`. Ages are taken on the server's monotonic clock at
receipt, so the page reports staleness ("no estimate for 3.2 s") however its own clock
runs. A new flight (estimate time going backwards, or a gap of more than
:data:`NEW_FLIGHT_GAP_S`) restarts the history. When the estimates stop because the
node's IRU input stopped too (the node is up, its flight is over) the page shows the
flight as complete with its final values and verdict, not as a fault. Times are shown
from the first estimate of the flight, whose UTC the page gives once.
"""
from __future__ import annotations

import bisect
import datetime as _dt
import math
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any, Callable, Mapping, Optional, Sequence

from kew_estimator.apps.monitor.config import MonitorConfig, assess
from kew_estimator.icd import CG_NAMES, DIAGNOSTIC_NAME, RATE_NAMES, state_kind

FILTER_STATUS = DIAGNOSTIC_NAME
INPUTS_STATUS = 'kew_estimator: inputs'
RATE_STATES = RATE_NAMES
#: s of estimate time; a longer jump forward starts a new flight on the page.
NEW_FLIGHT_GAP_S = 30.0
LEVELS = ('ok', 'warn', 'error', 'stale')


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


def utc_text(t: Optional[float]) -> str:
    """Return a Unix time as ``YYYY-MM-DD HH:MM:SS.mmm UTC`` ('' when unknown)."""
    if t is None or not math.isfinite(t):
        return ''
    try:
        when = _dt.datetime.fromtimestamp(t, _dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return ''
    return when.strftime('%Y-%m-%d %H:%M:%S.%f')[:-3] + ' UTC'


def flight_time_text(t: Optional[float], t0: Optional[float]) -> str:
    """Return an estimate time as time from the start of the flight, ``T+12.345 s``."""
    if t is None or t0 is None or not (math.isfinite(t) and math.isfinite(t0)):
        return '-'
    return f'T+{t - t0:.3f} s'


def input_ended(inputs: Optional['_Status'], values: Mapping[str, str],
                stale_after: float) -> bool:
    """
    Whether the node says its IRU input stopped (the flight is over, or the sensor is).

    Parameters
    ----------
    inputs : _Status or None
        The ``kew_estimator: inputs`` status; its ``iru_age_s`` is read.
    values : Mapping
        The filter status values; ``iru_rate_hz`` (0: no IRU sample lately) is the
        fallback.
    stale_after : float
        s without an IRU sample that count as stopped.

    Returns
    -------
    bool
        False when the node does not say (then the page cannot tell an ended flight
        from a fault, and says that estimates stopped).
    """
    age = _num(inputs.values.get('iru_age_s')) if inputs is not None else None
    if age is not None:
        return age > stale_after
    if inputs is not None and 'iru_age_s' in inputs.values:
        return True   # 'inf': no IRU sample yet, or none since the node started
    rate = _num(values.get('iru_rate_hz'))
    return rate is not None and rate == 0.0


def display_kinds(names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """
    Return how the page shows each state, from :func:`kew_estimator.icd.state_kind`.

    Parameters
    ----------
    names : sequence of str
        State names.

    Returns
    -------
    dict
        Name to ``kind``, ``unit`` (SI), ``display_unit``, ``display_scale`` (factor
        from ``unit`` to ``display_unit``) and ``parameter``. A name the ICD does not
        know (a newer node) is shown as it comes: kind ``unknown``, scale 1, no unit.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(names):
        try:
            k = state_kind(name)
        except KeyError:
            out[name] = {'kind': 'unknown', 'unit': '', 'display_unit': '',
                         'display_scale': 1.0, 'parameter': False}
            continue
        out[name] = {'kind': k.name, 'unit': k.unit, 'display_unit': k.display_unit,
                     'display_scale': k.display_scale, 'parameter': k.parameter}
    return out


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
            ``params``, ``kinds`` (see :func:`display_kinds`), ``history``, ``clock``
            (``t0``, the first estimate time of the flight, its ``start_utc``, and the
            latest estimate's ``elapsed_s`` from it), ``estimate``, ``cg``, ``filter``,
            ``inputs``, ``banner``, ``staleness``, ``verdict``, ``health``,
            ``filter_rows``, ``counts``, ``node_restarts``.
            ``config.source`` is the parameter file's name only: where it lies on
            the server is none of a client's business.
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
        fvals = filt.values if filt else {}
        head = banner(fvals.get('mode'), filt.message if filt else '', est_age, diag_age,
                      self.stale_after, self.diag_stale_after,
                      ended=input_ended(inputs, fvals, self.stale_after),
                      last=None if est is None else flight_time_text(est[0], t0))
        complete = head['mode'] == 'complete'
        estimate = None
        if est is not None:
            estimate = {'t': _num(est[0]), 'x': dict(zip(names, _nums(est[1]))),
                        'sigma': dict(zip(names, _nums(est[2]))), 'age_s': est_age,
                        'stale': est_stale, 'rate_hz': rate}
        return {
            'server': {'instance': self.instance, 'uptime_s': now - self._started,
                       'wall_time': time.time()},
            'config': {'tolerance': cfg.tolerance, 'nominal': cfg.nominal,
                       'sigma_factor': cfg.sigma_factor, 'source': PurePath(cfg.source).name,
                       'stale_after_s': self.stale_after,
                       'diag_stale_after_s': self.diag_stale_after},
            'flight': out_flight,
            'names': list(names),
            'params': [n for n in names if n not in RATE_STATES],
            'kinds': display_kinds((*names, *CG_NAMES)),
            'history': {'reset': reset, 'seq': seq, 't0': _num(t0),
                        'points': [[p[0], _num(p[1]), _nums(p[2]), _nums(p[3])]
                                   for p in points]},
            'clock': _clock(est[0] if est else None, t0),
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
                             'text': _age_text('estimate', est_age)
                             if est_stale and not complete else ''},
                'diagnostics': {'age_s': diag_age, 'stale': diag_stale,
                                'text': _age_text('diagnostics from the node', diag_age)
                                if diag_stale else ''}},
            'banner': head,
            'verdict': verdicts(names, est[1] if est else (), est[2] if est else (), cfg),
            'health': health_rows(fvals, inputs, cfg, ended=complete),
            'filter_rows': filter_rows(fvals, t0),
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


def _clock(t: Optional[float], t0: Optional[float]) -> dict[str, Any]:
    """Return the page's clock: the flight's first estimate time, its UTC, the time since."""
    return {'t0': _num(t0), 'start_utc': utc_text(t0),
            'elapsed_s': None if t is None or t0 is None else _num(t - t0),
            'elapsed': flight_time_text(t, t0)}


_MODES = {
    'active': ('ok', 'ACTIVE', 'estimating c.g. and misalignments'),
    'frozen': ('warn', 'FROZEN', 'divert timing mismatch: c.g. and misalignments held, '
                                 'rates only'),
    'off': ('info', 'THRUSTER OFF', 'no estimated divert thruster firing: c.g. and '
                                    'misalignments held, rates only'),
    'none': ('error', 'NO IRU DATA', 'the node has processed no IRU sample'),
}


#: health rows whose warning means nothing once the flight is complete
_ENDED_ROWS = ('inputs', 'iru_rate_hz', 'valve_rate_hz')


def banner(mode: Optional[str], message: str, est_age: Optional[float],
           diag_age: Optional[float], stale_after: float, diag_stale_after: float, *,
           ended: bool = False, last: Optional[str] = None) -> dict[str, Any]:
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
    ended : bool
        The node says its IRU input stopped (:func:`input_ended`).
    last : str, optional
        The latest estimate's time from the start of the flight, for the text.

    Returns
    -------
    dict
        ``mode`` is the filter mode, or ``waiting`` (nothing from the node yet),
        ``silent`` (diagnostics stopped), ``complete`` (the node is up, its IRU input
        and the estimates stopped: the flight is over and the values shown are final)
        or ``quiet`` (the node is up and still gets IRU samples, yet estimates stopped).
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
    if mode != 'none' and est_age is not None and est_age > stale_after and ended:
        when = f' at {last}' if last else ''
        return {'mode': 'complete', 'level': 'complete',
                'title': 'FLIGHT COMPLETE \u2014 FINAL VALUES',
                'detail': f'last estimate{when} ({est_age:.1f} s ago), IRU input ended; '
                          f'verdict on the final estimate; last filter mode: {title}'}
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
                config: MonitorConfig, ended: bool = False) -> list[dict[str, Any]]:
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
    ended : bool
        The flight is complete: the inputs that stopped with it are ``info``, no fault.

    Returns
    -------
    list of dict
        ``level`` is ``ok``, ``warn``, ``error`` or ``info``.
    """
    rows: list[dict[str, Any]] = []

    def add(key: str, label: str, value: str, level: str = 'ok') -> None:
        if ended and key in _ENDED_ROWS:
            level = 'info'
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


def filter_rows(values: Mapping[str, str], t0: Optional[float] = None
                ) -> list[dict[str, str]]:
    """
    Return the filter table (``label``, ``value``): switches, NIS, time per mode, mass.

    Parameters
    ----------
    values : Mapping
        The filter status values.
    t0 : float, optional
        First estimate time of the flight: the status time is shown from it.

    Returns
    -------
    list of dict
    """
    rows = []
    if 'lifecycle_state' in values:   # the managed node's state (active, inactive)
        rows.append({'label': 'node state', 'value': values['lifecycle_state']})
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
        rows.append({'label': 'status time', 'value': flight_time_text(t, t0)
                     if t0 is not None else f'{t:.3f} s'})
    return rows
