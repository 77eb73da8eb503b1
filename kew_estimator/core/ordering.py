# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Release events in header-stamp order (ICD section 5: arrival order is not stamp order).

A :class:`ReorderBuffer` holds events until they are at least ``window`` seconds older
than the newest stamp seen, then releases them sorted by stamp. The live node uses
``filter.reorder_window``; the offline reader a generous 1 s.

Ordering at equal stamps: valve commands before IRU samples, then arrival order. A
command stamped ``t`` acts from ``t`` on, and the IRU sample stamped ``t`` covers an
interval ending at ``t - delay <= t``, so the order does not change the prediction; but
giving the command first means the estimator has it in its history and never counts it
as late against an IRU sample of the same stamp.

An event stamped before the last released stamp cannot be put in order any more: it is
returned separately as *late*, and the caller passes it on to the estimator (which
counts it: ``out_of_order`` for IRU samples, ``late`` for valve commands) or counts it
itself. Non-finite stamps are returned as late too; they never enter the heap.

Stamp discontinuities (``jump``): an event stamped more than ``jump`` seconds after the
newest stamp, or more than ``jump`` before the oldest that could still be put in order
(``newest - window``), is either a clock jump (a bridge
restarted, a looped bag, a sensor clock set from boot time to epoch time) or one
garbage stamp. It is held aside until the next event decides: when that one lies
within ``jump`` of it too, the clock did jump: everything held is released first, in
order, and ordering starts again on the new clock (so reordering keeps working after a
jump, and the estimator sees the jump and restarts itself). Otherwise the held event
was an outlier: it is dropped and counted in :attr:`ReorderBuffer.outliers`. Without
this, one sample stamped in the year 2100 would hold every later event as "not yet
newest" and, once released, make all real ones late. The shells use
:func:`clock_jump_threshold`, the estimator's own rule for a backward jump, so that a
jump the estimator would restart on is confirmed by a second event first.

:class:`CoreGuard` stands between the ordered events and the estimator (live and
offline alike): it restarts the estimator on a forward jump too long to coast through
(:data:`MAX_COAST`), and on an exception or a non-finite state, counting each, so that
one bad sample never ends the estimation.
"""
from __future__ import annotations

import heapq
import math
from collections import Counter
from typing import Any, Callable, NamedTuple, Optional

import numpy as np

from kew_estimator.core.events import Event, IruSample, ValveCommand, WHY_ERROR, WHY_EVENT
from kew_estimator.core.events import WHY_NON_FINITE

#: consecutive IRU samples that raised in the core after which it is restarted: one
#: exception is a bad sample, a run of them is a filter that cannot go on
MAX_ERRORS_IN_ROW = 10

#: s; a forward stamp jump longer than this restarts the estimator instead of coasting
#: (the core coasts in steps of one sample period: ~40 us each, so 60 s take ~0.25 s,
#: while a clock set from boot to epoch time would take days).
MAX_COAST = 60.0


def clock_jump_threshold(params: Any) -> float:
    """
    Return the stamp step (s) that is a clock jump rather than a gap or a late message.

    Parameters
    ----------
    params : kew_estimator.core.params.Params
        ``filter.max_gap`` and ``iru.sample_period`` are read.

    Returns
    -------
    float
        ``max(filter.max_gap, 10 * iru.sample_period)``: the estimator restarts on a
        backward step longer than this.
    """
    return max(float(params.filter.max_gap), 10.0 * float(params.iru.sample_period))


def _kind(event: Event) -> str:
    return 'valve' if type(event) is ValveCommand else 'iru'


class Release(NamedTuple):
    """Events a push or flush gives back."""

    #: in stamp order, ready for the estimator
    ready: list[Event]
    #: stamped before the last released stamp (or not finite), in arrival order
    late: list[Event]


class ReorderBuffer:
    """
    Stamp-ordering buffer with a fixed time window.

    Parameters
    ----------
    window : float
        s; an event is released once ``newest_stamp - event.t >= window``. Zero
        releases each event as soon as it arrives (no reordering).
    jump : float
        s; a stamp this far beyond the stream is a discontinuity (see the module
        docstring); infinite (the default) disables the check.

    Attributes
    ----------
    late_count : int
        Events returned as late so far.
    released_count : int
        Events released in order so far.
    max_size : int
        Largest number of events held at once.
    outliers : Counter
        Events dropped as stamp outliers, by kind (``iru``, ``valve``).
    jumps : int
        Clock jumps confirmed (ordering restarted on the new clock).
    reordered : int
        Events that arrived after a later-stamped one and were put back in order.
    """

    def __init__(self, window: float, jump: float = math.inf) -> None:
        if not window >= 0.0:
            raise ValueError(f'reorder window must be >= 0 s, got {window!r}')
        if not jump > 0.0:
            raise ValueError(f'clock jump threshold must be > 0 s, got {jump!r}')
        self.window = float(window)
        self.jump = float(jump)
        self._heap: list[tuple[float, int, int, Event]] = []
        self._seq = 0
        self._newest = -math.inf
        self.last_released = -math.inf
        self._pending: Optional[Event] = None
        self.late_count = 0
        self.released_count = 0
        self.max_size = 0
        self.outliers: Counter = Counter()
        self.jumps = 0
        self.reordered = 0

    def __len__(self) -> int:
        """Return the number of events held."""
        return len(self._heap)

    def push(self, event: Event) -> Release:
        """
        Add one event; return what can be released now.

        Parameters
        ----------
        event : IruSample or ValveCommand
            Anything with a float ``t``.

        Returns
        -------
        Release
            ``ready`` in stamp order and ``late`` (this event, when it is late).
        """
        t = event.t
        if not -math.inf < t < math.inf:   # non-finite: the estimator counts it
            self.late_count += 1
            return Release([], [event])
        before: list[Event] = []
        pending = self._pending
        if pending is not None:
            self._pending = None
            if abs(t - pending.t) <= self.jump:
                # a second event on the new clock: the jump is real
                before = self._release(math.inf)
                self._newest = self.last_released = -math.inf
                self.jumps += 1
                self._insert(pending)
            else:
                self.outliers[_kind(pending)] += 1
        newest = self._newest
        if newest > -math.inf and not (newest - self.window - self.jump <= t
                                       <= newest + self.jump):
            self._pending = event
            return Release(before, [])
        if t < self.last_released:   # late
            self.late_count += 1
            return Release(before, [event])
        if t < newest:
            self.reordered += 1
        self._insert(event)
        return Release(before + self._release(self._newest - self.window), [])

    def _insert(self, event: Event) -> None:
        t = event.t
        # valve commands sort before IRU samples of the same stamp
        heapq.heappush(self._heap, (t, 0 if type(event) is ValveCommand else 1,
                                    self._seq, event))
        self._seq += 1
        if len(self._heap) > self.max_size:
            self.max_size = len(self._heap)
        if t > self._newest:
            self._newest = t

    def _release(self, limit: float) -> list[Event]:
        heap = self._heap
        out: list[Event] = []
        while heap and heap[0][0] <= limit:
            item = heapq.heappop(heap)
            out.append(item[3])
        if out:
            self.last_released = out[-1].t
            self.released_count += len(out)
        return out

    @property
    def pending(self) -> Optional[Event]:
        """The event held as a possible clock jump, if any."""
        return self._pending

    def flush(self, final: bool = True) -> list[Event]:
        """
        Release everything held, in stamp order.

        Parameters
        ----------
        final : bool
            End of the stream: an unconfirmed discontinuity is dropped as an outlier.
            False (input merely idle) keeps it for the next event to decide.

        Returns
        -------
        list
            The events, in stamp order.
        """
        if final and self._pending is not None:
            self.outliers[_kind(self._pending)] += 1
            self._pending = None
        return self._release(math.inf)


def _finite_state(est: Any) -> bool:
    flag = getattr(est, 'state_finite', None)
    if flag is not None:
        return bool(flag)        # the core's own check of its last step
    return _finite_arrays(est)


def _finite_arrays(est: Any) -> bool:
    x = getattr(est, 'x', None)
    P = getattr(est, 'P', None)
    if x is None or P is None:
        return True
    # a sum is finite only if every term is (an overflow to inf also counts as bad)
    return math.isfinite(float(np.sum(x)) + float(np.sum(P)))


class CoreGuard:
    """
    Feed events to the estimator so that no event can end the estimation.

    The live node and the reducer both call :meth:`process` instead of
    ``Estimator.process``. An exception from the core is counted as a rejection of
    that event, ``estimator_error`` (in ``stats.rejected`` for IRU samples,
    ``stats.valve_rejected`` for valve commands), with the exception's type in
    :attr:`errors`. Two faults restart the estimator (a fresh one from ``factory``,
    keeping the statistics, the ``history`` hook and the last record, and appending
    ``(t, reason)`` to ``stats.resets``):

    - ``clock_jump_forward``: an IRU stamp more than ``max_coast`` after the last one;
    - ``non_finite_state``: the state or covariance stopped being finite (after an
      absurd sample the core could not reject, every later step would fail);
    - ``repeated_errors``: :data:`MAX_ERRORS_IN_ROW` IRU samples in a row raised (a
      state that is finite but that no step can continue from).

    Parameters
    ----------
    factory : callable
        Returns a new estimator (``Estimator(params, isp_scale=...)``).
    max_coast : float
        s, see :data:`MAX_COAST`.
    sample_period : float, optional
        IRU period (s); a processed sample more than 1.5 periods after the previous
        one counts as following a gap (:attr:`gaps`, :attr:`longest_gap`).

    Attributes
    ----------
    estimator : Estimator
        The current estimator (replaced on a restart).
    errors : Counter
        Exceptions from the core by type name.
    restarts : int
        Restarts made here.
    gaps : int
        Processed IRU samples that followed a gap (one or more samples missing).
    longest_gap : float
        s, longest step between processed IRU stamps.
    """

    def __init__(self, factory: Callable[[], Any], max_coast: float = MAX_COAST,
                 sample_period: Optional[float] = None) -> None:
        self.factory = factory
        self.max_coast = float(max_coast)
        self.estimator = factory()
        self.errors: Counter = Counter()
        self.restarts = 0
        self.last_error = ''
        self.gaps = 0
        self.longest_gap = 0.0
        self._gap = 1.5 * sample_period if sample_period else math.inf
        self._last_stamp: Optional[float] = None
        self._errors_in_row = 0

    def restart(self, t: float, reason: str) -> None:
        """Replace the estimator by a fresh one, keeping its statistics."""
        old = self.estimator
        new = self.factory()
        for name in ('stats', 'history', 'last_record'):
            if hasattr(old, name):
                setattr(new, name, getattr(old, name))
        resets = getattr(getattr(new, 'stats', None), 'resets', None)
        if resets is not None:
            resets.append((float(t), reason))
        self.estimator = new
        self.restarts += 1
        self._errors_in_row = 0

    def _failed(self, est: Any, event: Event, exc: BaseException) -> None:
        """Count an exception of the core at ``event``; restart it when it cannot go on."""
        is_iru = isinstance(event, IruSample)
        stats = getattr(est, 'stats', None)
        if stats is not None:
            (stats.rejected if is_iru else stats.valve_rejected)['estimator_error'] += 1
        self.errors[type(exc).__name__] += 1
        self.last_error = f'{type(exc).__name__}: {exc}'.splitlines()[0]
        if is_iru:
            self._errors_in_row += 1
        # a step that raised never set the core's flag: look at the arrays themselves
        if not (_finite_state(est) and _finite_arrays(est)):
            self.restart(float(event.t), 'non_finite_state')
        elif self._errors_in_row >= MAX_ERRORS_IN_ROW:
            self.restart(float(event.t), 'repeated_errors')

    def process_batch(self, arrays: Any, k: int, stop_t: float = math.inf
                      ) -> tuple[int, list]:
        """
        Feed events of a batch from ``k`` on, as :meth:`process` would one at a time.

        One call of the estimator's compiled loop (``run_events``) where it can, or one
        event through :meth:`process` (the event the loop left, or any event while the
        estimator has a ``history`` hook or no such loop).

        Parameters
        ----------
        arrays : EventArrays
            The batch (``arrays.events``), encoded for the estimator's configuration.
        k : int
            Next event.
        stop_t : float
            The loop returns after the first record at or past this estimate time, s.

        Returns
        -------
        k : int
            The next event to feed.
        out : list
            Record rows (ndarray, :class:`~kew_estimator.core.events.RecordLayout`, valid
            until the next call) and records, in order.
        """
        est = self.estimator
        run = getattr(est, 'run_events', None)
        if run is None or getattr(est, 'history', None) is not None:
            rec = self.process(arrays.events[k])
            return k + 1, ([] if rec is None else [rec])
        k1, rows, why = run(arrays, k, stop_t, self.max_coast)
        out: list = []
        if len(rows):
            self._errors_in_row = 0
            self._note_stamps(rows[:, est.layout.stamp])
            out.append(rows)
        if why == WHY_NON_FINITE:
            self.restart(float(arrays.events[k1 - 1].t), 'non_finite_state')
        elif why == WHY_ERROR:
            self._failed(est, arrays.events[k1], est.last_exception)
            k1 += 1
        elif why == WHY_EVENT and k1 == k:
            rec = self.process(arrays.events[k])
            if rec is not None:
                out.append(rec)
            k1 = k + 1
        return k1, out

    def _note_stamps(self, stamps: np.ndarray) -> None:
        """Count gaps between processed IRU stamps (as :meth:`process` does, at once)."""
        prev = np.concatenate(([np.nan if self._last_stamp is None else self._last_stamp],
                               stamps[:-1]))
        step = stamps - prev
        with np.errstate(invalid='ignore'):
            ok = (step > 0.0) & (step <= self.max_coast)
        if ok.any():
            s = step[ok]
            self.gaps += int(np.count_nonzero(s > self._gap))
            self.longest_gap = max(self.longest_gap, float(s.max()))
        self._last_stamp = float(stamps[-1])

    def process(self, event: Event) -> Optional[Any]:
        """
        Feed one event; return the record of a processed IRU sample, else None.

        Parameters
        ----------
        event : IruSample or ValveCommand
            The next event in stamp order.

        Returns
        -------
        Record or None
            As ``Estimator.process``.
        """
        est = self.estimator
        is_iru = isinstance(event, IruSample)
        if is_iru:
            last = getattr(est, 'last_stamp', None)
            if last is not None and event.t - last > self.max_coast:
                self.restart(event.t, 'clock_jump_forward')
                est = self.estimator
        try:
            record = est.process(event)
        except Exception as exc:  # noqa: BLE001 - a core failure must not end the run
            self._failed(est, event, exc)
            return None
        if is_iru and not _finite_state(est):
            # only IRU samples change the state; valve commands cannot make it non-finite
            self.restart(event.t, 'non_finite_state')
        if record is not None:
            self._errors_in_row = 0
            self._note_stamps(np.array([float(event.t)]))
        return record
