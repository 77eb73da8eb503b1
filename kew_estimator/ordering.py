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
"""
from __future__ import annotations

import heapq
import math
from typing import NamedTuple

from .events import Event, ValveCommand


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

    Attributes
    ----------
    late_count : int
        Events returned as late so far.
    released_count : int
        Events released in order so far.
    max_size : int
        Largest number of events held at once.
    """

    def __init__(self, window: float) -> None:
        if not window >= 0.0:
            raise ValueError(f'reorder window must be >= 0 s, got {window!r}')
        self.window = float(window)
        self._heap: list[tuple[float, int, int, Event]] = []
        self._seq = 0
        self._newest = -math.inf
        self.last_released = -math.inf
        self.late_count = 0
        self.released_count = 0
        self.max_size = 0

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
        if not (t >= self.last_released and -math.inf < t < math.inf):  # late or non-finite
            self.late_count += 1
            return Release([], [event])
        # valve commands sort before IRU samples of the same stamp
        heapq.heappush(self._heap, (t, 0 if type(event) is ValveCommand else 1,
                                    self._seq, event))
        self._seq += 1
        if len(self._heap) > self.max_size:
            self.max_size = len(self._heap)
        if t > self._newest:
            self._newest = t
        return Release(self._release(self._newest - self.window), [])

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

    def flush(self) -> list[Event]:
        """Release everything held, in stamp order (end of stream)."""
        return self._release(math.inf)
