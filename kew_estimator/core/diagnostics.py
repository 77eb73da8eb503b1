# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Content of the ``kew_estimator: filter`` diagnostic status (ICD section 5), ROS-free.

:func:`filter_status` turns the estimator's state into a :class:`Status`: a level
(0 OK, 1 WARN, 2 ERROR), a one-line message and ``(key, value)`` strings. The live node
and the reducer both call it and convert the result with
``msg_adapters.diagnostics_to_msg``.

Levels: WARN is kept for what the crew must act on, so that a good flight shows no
warning from start to end (a warning that is always on teaches the crew to ignore it).

- ERROR: no IRU sample processed yet, or a non-finite estimate or covariance.
- WARN: estimation frozen by the timing-mismatch switch for longer than
  :data:`FROZEN_WARN_S`; no valve command seen; the normalised innovation squared
  persistently *above* its band (the filter is optimistic: its σ understate the errors
  and a go/no-go on them cannot be trusted; a :class:`NisMonitor` is needed for this
  one); the filter lost and restarted (a run of gated samples, or a non-finite state)
  within the last :data:`RESET_WARN_S`; any warning the caller passes in (input health
  of the live node).
- OK otherwise; the message says what the filter is doing, and adds as information a
  NIS persistently *below* its band: σ conservative (the configured noise is larger
  than the errors seen), which makes the estimates' σ an upper bound, not a fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from kew_estimator.core._jit import jit

OK, WARN, ERROR, STALE = 0, 1, 2, 3
STATUS_NAME = 'kew_estimator: filter'
HARDWARE_ID = 'kew_estimator'
#: s of continuous freeze after which the status warns
FROZEN_WARN_S = 2.0
#: s of estimate time a lost-filter restart keeps the status at WARN
RESET_WARN_S = 10.0
#: reset reasons that mean the filter was lost (a data gap or clock jump is no fault of it)
LOST_RESETS = ('gated_run', 'non_finite_state')
_MODE_TEXT = {
    'active': 'estimating c.g. and misalignments',
    'off': 'rates only (no estimated divert thruster firing)',
    'frozen': 'frozen (divert timing mismatch)',
}


@dataclass
class Status:
    """
    One diagnostic status, independent of ROS.

    Attributes
    ----------
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE.
    message : str
        One line.
    values : list of (str, str)
        Key/value pairs.
    name, hardware_id : str
        As in ``diagnostic_msgs/DiagnosticStatus``.
    """

    level: int
    message: str
    values: list[tuple[str, str]] = field(default_factory=list)
    name: str = STATUS_NAME
    hardware_id: str = HARDWARE_ID

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-friendly mapping."""
        return {'name': self.name, 'level': self.level, 'message': self.message,
                'values': dict(self.values)}


class NisMonitor:
    """
    Exponentially weighted mean of NIS per degree of freedom.

    A consistent filter keeps it near 1; the status warns when it stays outside
    ``[low, high]`` (the average spans about ``span`` samples, so a few outliers do not
    move it out of the band).

    Parameters
    ----------
    span : int
        Samples of the average (1 s at 100 Hz by default).
    low, high : float
        Band of the mean NIS per degree of freedom.
    """

    def __init__(self, span: int = 100, low: float = 0.25, high: float = 4.0) -> None:
        self.alpha = 2.0 / (span + 1.0)
        self.span = span
        self.low, self.high = low, high
        self.mean = math.nan
        self.count = 0

    def update(self, record: Any) -> None:
        """Fold in one record's ``nis``/``nis_dof`` (records without rows are skipped)."""
        dof = record.nis_dof
        nis = record.nis
        if not dof or not math.isfinite(nis):
            return
        v = nis / dof
        self.mean = v if self.count == 0 else self.mean + self.alpha * (v - self.mean)
        self.count += 1

    def update_many(self, nis: Sequence[float], dof: Sequence[float]) -> None:
        """Fold in records' ``nis`` and ``nis_dof`` in order (as :meth:`update` each)."""
        # contiguous always: one compiled signature (a one-row column slice would be
        # contiguous, a longer one strided, and a second signature loads mid-run)
        self.mean, self.count = _ewma(np.ascontiguousarray(nis, dtype=np.float64),
                                      np.ascontiguousarray(dof, dtype=np.float64),
                                      float(self.alpha), float(self.mean), int(self.count))

    @property
    def out_of_band(self) -> bool:
        """True when warmed up and the mean lies outside the band."""
        return self.count >= self.span and not (self.low <= self.mean <= self.high)

    @property
    def above(self) -> bool:
        """True when warmed up and the mean lies above the band (the filter is optimistic)."""
        return self.count >= self.span and self.mean > self.high

    @property
    def below(self) -> bool:
        """True when warmed up and the mean lies below the band (σ conservative)."""
        return self.count >= self.span and self.mean < self.low


@jit
def _ewma(nis: np.ndarray, dof: np.ndarray, alpha: float, mean: float,
          count: int) -> tuple[float, int]:
    """:meth:`NisMonitor.update` of each ``nis[i] / dof[i]`` in turn; the new mean, count."""
    for i in range(nis.size):
        v, d = nis[i], dof[i]
        if d == 0.0 or not np.isfinite(v):
            continue
        v = v / int(d)
        mean = v if count == 0 else mean + alpha * (v - mean)
        count += 1
    return mean, count


def _fmt(v: float) -> str:
    return f'{v:.9g}'


_SIGMA_KEYS: dict[tuple[str, ...], tuple[str, ...]] = {}


def _sigma_keys(names: tuple[str, ...]) -> tuple[str, ...]:
    """Return the ``sigma_<state>`` keys of a state list (kept for the next status)."""
    keys = _SIGMA_KEYS.get(names)
    if keys is None:
        if len(_SIGMA_KEYS) > 64:
            _SIGMA_KEYS.clear()
        keys = _SIGMA_KEYS[names] = tuple(f'sigma_{n}' for n in names)
    return keys


def _recent_loss(resets: Sequence[tuple[float, str]], t: float) -> str:
    """Return the text of a lost-filter restart in the last :data:`RESET_WARN_S`, or ''."""
    for t_reset, reason in reversed(resets[-16:]):
        if reason in LOST_RESETS and 0.0 <= t - t_reset <= RESET_WARN_S:
            return f'filter restarted {t - t_reset:.1f} s ago ({reason})'
    return ''


def filter_status(est: Any, record: Any, extra: Optional[Mapping[str, Any]] = None, *,
                  nis_monitor: Optional[NisMonitor] = None,
                  valve_seen: Optional[bool] = None,
                  warnings: Sequence[str] = ()) -> Status:
    """
    Build the ``kew_estimator: filter`` status.

    Parameters
    ----------
    est : kew_estimator.core.estimator.Estimator
        Its ``stats`` and ``state_names`` are read.
    record : kew_estimator.core.events.Record or None
        The latest record (None before the first processed IRU sample).
    extra : Mapping, optional
        More key/values appended as strings (e.g. the live node's input health).
    nis_monitor : NisMonitor, optional
        Enables the persistent-NIS warning.
    valve_seen : bool, optional
        False warns 'no valve data'; None does not check.
    warnings : sequence of str
        Caller's conditions that raise the level to WARN.

    Returns
    -------
    Status
        Level, message and values.
    """
    stats = est.stats
    names = tuple(est.state_names)
    rejected = sum(stats.rejected.values())
    values: list[tuple[str, str]] = []
    problems: list[str] = list(warnings)
    level = OK
    if record is None:
        level, message = ERROR, 'no IRU data'
        values.append(('mode', 'none'))
    else:
        x = np.asarray(record.x, dtype=float)
        P = np.asarray(record.P, dtype=float)
        finite = bool(np.isfinite(x).all() and np.isfinite(P).all())
        with np.errstate(invalid='ignore'):
            sig = np.sqrt(np.diagonal(P))
        values.append(('mode', str(record.mode)))
        values.append(('t', repr(float(record.t))))
        # every state and sigma in one format operation (the text of _fmt)
        nums = x.tolist() + sig.tolist()
        texts = ('%.9g\0' * len(nums) % tuple(nums)).split('\0')
        values.extend(zip(names, texts))
        values.extend(zip(_sigma_keys(names), texts[len(names):]))
        values.append(('nis', _fmt(float(record.nis))))
        values.append(('nis_dof', str(int(record.nis_dof))))
        if nis_monitor is not None:
            values.append(('nis_mean_per_dof', _fmt(nis_monitor.mean)))
        values.append(('mass', _fmt(float(record.mass))))
        if not finite:
            level, message = ERROR, 'estimate or covariance not finite'
        else:
            message = _MODE_TEXT.get(record.mode, str(record.mode))
            if record.mode == 'frozen' and stats.switches:
                t_sw, kind = stats.switches[-1]
                if kind == 'freeze' and record.t - t_sw > FROZEN_WARN_S:
                    problems.append(f'frozen for {record.t - t_sw:.1f} s')
            lost = _recent_loss(getattr(stats, 'resets', ()), float(record.t))
            if lost:
                problems.append(lost)
            if nis_monitor is not None and nis_monitor.above:
                problems.append(f'NIS/dof persistently {nis_monitor.mean:.2g}, above '
                                f'{nis_monitor.high:g}: σ optimistic')
            elif nis_monitor is not None and nis_monitor.below:
                message += (f'; σ conservative (NIS/dof {nis_monitor.mean:.2g}, below '
                            f'{nis_monitor.low:g})')
    if valve_seen is False:
        problems.append('no valve data')
    if level == OK and problems:
        level = WARN
        message = f'{message}; ' + '; '.join(problems)
    values.append(('samples_processed', str(int(stats.processed))))
    values.append(('samples_rejected', str(int(rejected))))
    for reason, count in sorted(stats.rejected.items()):
        values.append((f'rejected_{reason}', str(int(count))))
    for reason, count in sorted(stats.valve_rejected.items()):
        values.append((f'valve_rejected_{reason}', str(int(count))))
    values.append(('switches', str(len(stats.switches))))
    for mode, secs in sorted(stats.mode_time.items()):
        values.append((f'time_{mode}', f'{secs:.3f}'))
    if extra:
        values.extend((str(k), str(v)) for k, v in extra.items())
    return Status(level=level, message=message, values=values)
