# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
What the node counts about its inputs and its timing, and the diagnostics made of it.

Two latencies are kept per published sample (perf_counter s):

- ``latency``: from the arrival of the IRU message (the start of its callback less its
  estimated wait in the input queue, so queueing counts) to the last estimate topic
  published; with a reorder window it includes the deliberate hold;
- ``processing``: from the start of the callback that released the sample to the
  publish, i.e. the node's own work.

``queue_age`` is receipt to the start of the sample's callback: the time an input waited
for the executor, as :class:`BacklogMeter` estimates it. An IRU sample that waited longer
than ``node.max_queue_age`` is shed.
"""
from __future__ import annotations

import collections
import gc
import math
import os
import time
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.core.diagnostics import Status
from kew_estimator.icd import TOPIC_IRU, TOPIC_VALVE

#: Latencies kept for the percentiles in the diagnostics.
LATENCY_SAMPLES = 2000
#: Keys of the inputs status besides the ages, the rejections and the errors.
_INPUT_KEYS = ('iru_rate_hz', 'valve_rate_hz', 'iru_received', 'valve_received',
               'late_iru', 'late_valve', 'shed_iru', 'max_queue_age_s', 'reorder_window_s',
               'iru_outages', 'iru_gaps', 'clock_jumps', 'reordered')


class Throttle:
    """Log a kind of warning at most once per period, saying how many were suppressed."""

    def __init__(self, logger: Any, period: float) -> None:
        self._logger = logger
        self._period = period
        self._last: dict[str, float] = {}
        self._suppressed: collections.Counter = collections.Counter()

    def warn(self, kind: str, text: str) -> None:
        """Log ``text`` unless a warning of ``kind`` was logged within the period."""
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self._period:
            self._suppressed[kind] += 1
            return
        n = self._suppressed.pop(kind, 0)
        self._last[kind] = now
        more = f' ({n} more since the last warning of this kind)' if n else ''
        self._logger.warning(f'{text}{more}')


class RateMeter:
    """Message rate over the last ``span`` seconds of receipt times (perf_counter s)."""

    def __init__(self, span: float = 5.0) -> None:
        self._span = span
        self._times: collections.deque = collections.deque()
        self.count = 0
        self.first: Optional[float] = None
        self.last: Optional[float] = None

    def tick(self, t: float) -> None:
        """Count one message received at ``t``."""
        self._times.append(t)
        self.count += 1
        if self.first is None:
            self.first = t
        self.last = t
        self._trim(t)

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] < now - self._span:
            self._times.popleft()

    def rate(self, now: float) -> float:
        """Return messages per second over the span (shorter right after the first)."""
        self._trim(now)
        if self.first is None:
            return 0.0
        elapsed = min(self._span, now - self.first)
        return len(self._times) / elapsed if elapsed > 0.0 else 0.0

    def age(self, now: float) -> float:
        """Return s since the last message; infinite before any."""
        return math.inf if self.last is None else now - self.last


class BacklogMeter:
    """
    Estimate how long the input now handled waited in the queue, from callback times.

    rclpy 7.1 cannot hand a raw-message callback the middleware's receive time (the
    message info fails with ``SystemError`` under both executors), so the wait is
    inferred. The executor thread is either running callbacks, waiting for work, or
    runnable but descheduled. A gap between two callbacks in which the thread was not
    descheduled (its ``run_delay`` in ``/proc/thread-self/schedstat`` did not grow by the
    gap) means it waited for work: the queue was empty, and a *busy period* starts with
    the next callback at ``B``. An input handled at ``t`` within it arrived after ``B``;
    and an IRU sample stamped ``s`` arrived ``s - s0`` after the first of the period
    (stamped ``s0``) when the sensor keeps time. So its wait is at most
    ``min(t - B, t - B - (s - s0))``, which is what :meth:`iru_age` returns: an upper
    bound that is small while the node keeps up and grows with a backlog.

    Parameters
    ----------
    idle_gap : float
        s of waiting between callbacks that count as an empty queue.
    """

    def __init__(self, idle_gap: float = 2e-4) -> None:
        self.idle_gap = idle_gap
        self._fd: Optional[int] = None
        self._end = -math.inf
        self._delay_end = 0.0
        self._busy_since = 0.0
        self._stamp0: Optional[float] = None

    def _run_delay(self) -> float:
        """Return s the executor thread has waited runnable so far (0 where unknown)."""
        try:
            if self._fd is None:
                # opened from the executor thread: /proc/thread-self is the opener's
                self._fd = os.open('/proc/thread-self/schedstat', os.O_RDONLY)
            return int(os.pread(self._fd, 128, 0).split()[1]) * 1e-9
        except (OSError, IndexError, ValueError):
            self._fd = -1
            return 0.0

    def begin(self, now: float) -> None:
        """Mark the start of a callback at ``now`` (perf_counter s)."""
        gap = now - self._end
        if gap > self.idle_gap and gap - (self._run_delay() - self._delay_end) > self.idle_gap:
            self._busy_since = now
            self._stamp0 = None

    def end(self) -> None:
        """Mark the end of a callback."""
        self._end = time.perf_counter()
        self._delay_end = self._run_delay()

    def iru_age(self, now: float, stamp: float) -> float:
        """Return the estimated s the IRU sample stamped ``stamp`` waited before ``now``."""
        span = now - self._busy_since
        if self._stamp0 is None or not math.isfinite(stamp - self._stamp0):
            self._stamp0 = stamp
            return span
        return max(0.0, min(span, span - (stamp - self._stamp0)))


class PauseMeter:
    """
    Time the garbage collector's passes and the node's diagnostics callback.

    Either runs on the executor thread and holds up the sample that arrives meanwhile;
    the diagnostics show the longest of each, in wall time and in the thread's CPU time
    (wall much longer than CPU: the node was descheduled meanwhile, not busy), so that a
    latency spike can be told from them.
    """

    def __init__(self) -> None:
        self.gc_passes = 0
        self.gc_max = 0.0
        self.gc_cpu_max = 0.0
        self.diag_max = 0.0
        self.diag_cpu_max = 0.0
        self._gc_start = (0.0, 0.0)
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == 'start':
            self._gc_start = (time.perf_counter(), time.thread_time())
            return
        self.gc_passes += 1
        self.gc_max = max(self.gc_max, time.perf_counter() - self._gc_start[0])
        self.gc_cpu_max = max(self.gc_cpu_max, time.thread_time() - self._gc_start[1])

    def diagnostics_took(self, wall: float, cpu: float) -> None:
        """Note the duration of one diagnostics callback, s."""
        self.diag_max = max(self.diag_max, wall)
        self.diag_cpu_max = max(self.diag_cpu_max, cpu)

    def reset(self) -> None:
        """Forget the maxima so far: those of start-up, e.g. the collection before freezing."""
        self.gc_passes = 0
        self.gc_max = self.gc_cpu_max = self.diag_max = self.diag_cpu_max = 0.0

    def close(self) -> None:
        """Stop timing the collector."""
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def values(self) -> list[tuple[str, str]]:
        """Return the pause key/values, ms."""
        return [('gc_passes', str(self.gc_passes)),
                ('gc_pause_max_ms', f'{self.gc_max * 1e3:.3f}'),
                ('gc_pause_cpu_max_ms', f'{self.gc_cpu_max * 1e3:.3f}'),
                ('diagnostics_time_max_ms', f'{self.diag_max * 1e3:.3f}'),
                ('diagnostics_cpu_max_ms', f'{self.diag_cpu_max * 1e3:.3f}')]


def percentiles(values: Sequence[float]) -> tuple[float, float]:
    """Return p50 and p99 of ``values`` (NaN when empty)."""
    if not values:
        return math.nan, math.nan
    p50, p99 = np.percentile(np.asarray(values, dtype=float), [50.0, 99.0])
    return float(p50), float(p99)


class InputHealth:
    """
    Counters and meters of the node's inputs and timing.

    Attributes
    ----------
    adapter_rejected, notes, late, errors, shed : Counter
        Messages refused by the adapters (``<kind>_<reason>``), adapter notes, events
        stamped before one already released, failures by place, samples shed.
    iru_rate, valve_rate : RateMeter
        Receipts per input.
    latency, processing, queue_age : deque
        The last :data:`LATENCY_SAMPLES` latencies, s (see the module docstring).
    published : int
        Records published.
    """

    def __init__(self) -> None:
        self.adapter_rejected: collections.Counter = collections.Counter()
        self.notes: collections.Counter = collections.Counter()
        self.late: collections.Counter = collections.Counter()
        self.errors: collections.Counter = collections.Counter()
        self.shed: collections.Counter = collections.Counter()
        self.iru_rate = RateMeter()
        self.valve_rate = RateMeter()
        self.latency: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
        self.processing: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
        self.queue_age: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
        self.published = 0
        #: the input topics as the node resolved them (namespace, remapping), for texts
        self.topics = {'iru': TOPIC_IRU, 'valve': TOPIC_VALVE}
        self.pauses = PauseMeter()
        self.last_shed = -math.inf
        self.iru_outages = 0
        self._iru_silent = False
        self.start = time.monotonic()

    def note_shed(self, kind: str, now: float) -> None:
        """Count one ``kind`` input shed at ``now`` (perf_counter s)."""
        self.shed[kind] += 1
        self.last_shed = now

    def timing_values(self) -> list[tuple[str, str]]:
        """Latency percentiles and the publish count, ms."""
        vals = []
        for key, box in (('latency', self.latency), ('processing_latency', self.processing),
                         ('queue_age', self.queue_age)):
            p50, p99 = percentiles(box)
            vals += [(f'{key}_p50_ms', f'{p50 * 1e3:.3f}'), (f'{key}_p99_ms', f'{p99 * 1e3:.3f}')]
        vals += [('queue_age_max_ms', f'{max(self.queue_age, default=math.nan) * 1e3:.3f}'),
                 ('published_records', str(self.published))]
        return vals + self.pauses.values()

    def counter_values(self) -> list[tuple[str, str]]:
        """Receipts, late, shed, refused and failed messages."""
        now = time.perf_counter()
        vals = [('iru_rate_hz', f'{self.iru_rate.rate(now):.1f}'),
                ('valve_rate_hz', f'{self.valve_rate.rate(now):.1f}'),
                ('iru_received', str(self.iru_rate.count)),
                ('valve_received', str(self.valve_rate.count)),
                ('late_iru', str(self.late['iru'])),
                ('late_valve', str(self.late['valve'])),
                ('shed_iru', str(self.shed['iru']))]
        vals += [(f'rejected_adapter_{k}', str(n))
                 for k, n in sorted(self.adapter_rejected.items())]
        return vals

    def inputs_status(self, timeout: float, values: Sequence[tuple[str, str]]) -> Status:
        """
        Return the ``kew_estimator: inputs`` status (0 OK, 1 WARN, 2 ERROR).

        Parameters
        ----------
        timeout : float
            s without a message after which an input counts as silent.
        values : sequence of (str, str)
            The node's input values, of which the status repeats the input keys.
        """
        now = time.perf_counter()
        iru_age, valve_age = self.iru_rate.age(now), self.valve_rate.age(now)
        silent = iru_age > timeout
        if silent and not self._iru_silent and math.isfinite(iru_age):
            self.iru_outages += 1   # the IRU stream stopped after it had started
        self._iru_silent = silent
        level, text = self._silence(timeout, iru_age, valve_age)
        level, text = self._degraded(level, text, now - self.last_shed <= timeout)
        vals = [('iru_age_s', f'{iru_age:.3f}'), ('valve_age_s', f'{valve_age:.3f}')]
        vals += [(k, v) for k, v in values
                 if k in _INPUT_KEYS or k.startswith(('rejected_adapter_', 'error_'))]
        return Status(level=level, name='kew_estimator: inputs', message=text, values=vals)

    def _silence(self, timeout: float, iru_age: float, valve_age: float) -> tuple[int, str]:
        """
        Return the level and text of the inputs' ages.

        Both topics falling quiet within one timeout of each other, after both had
        flowed, is the end of a flight (or of a player): nothing the crew must act on,
        so it is OK. One topic quiet while the other flows, or the valve commands gone
        well before the IRU, is a fault.
        """
        iru, valve = self.topics['iru'], self.topics['valve']
        if iru_age > timeout:
            if math.isfinite(iru_age) and timeout < valve_age <= iru_age + timeout:
                return 0, (f'inputs ended: no IRU sample on {iru} nor valve command on '
                           f'{valve} for {iru_age:.1f} s')
            return 2, (f'no IRU sample on {iru} for {iru_age:.1f} s'
                       if math.isfinite(iru_age) else f'no IRU sample on {iru} yet')
        if valve_age > timeout:
            up = time.monotonic() - self.start
            return 1, (f'no valve command on {valve} for {min(valve_age, up):.1f} s: '
                       'body rates are estimated, c.g. and misalignments are not')
        return 0, 'IRU samples and valve commands arriving'

    def _degraded(self, level: int, text: str, shedding: bool) -> tuple[int, str]:
        """Add late, shed and malformed counts to an OK text; shedding now is a WARN."""
        late = self.late['iru'] + self.late['valve']
        bad = sum(self.adapter_rejected.values()) + sum(self.errors.values())
        shed = self.shed['iru']
        if shedding:
            behind = (f'falling behind the input: IRU samples that waited longer than '
                      f'node.max_queue_age are shed ({shed} so far); estimates coast over them')
            text = behind if level == 0 else f'{text}; {behind}'
            return max(level, 1), text
        if level == 0 and (late or bad or shed):
            also = f'{shed} shed, ' if shed else ''
            text += f' ({late} late, {also}{bad} malformed or failed so far)'
        return level, text
