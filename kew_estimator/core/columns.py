# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Input events held as columns: the offline reader's batches, without an object per event.

A chunk of a bag holds thousands of IRU samples and valve commands. Decoded with numpy
(:mod:`kew_estimator.io.cdrbatch`), their numbers are already arrays; making an
:class:`~kew_estimator.core.events.IruSample` of each, only for the encoder to turn them back
into arrays (:class:`~kew_estimator.core.estimator.EventEncoder`), was most of the reader's
cost. :class:`EventColumns` keeps them as arrays through the reordering
(:class:`~kew_estimator.io.bagio.InputBag`) to the encoder, and makes an event object only
where one is asked for (``cols[i]``: the per-event path of the guard, or
:meth:`EventColumns.to_list`). A row may also hold an event object as it is (a message
the one-message decoders took, or an event pushed one at a time).

Rows made from columns are equal, field for field, to the events the decoders would
have made: the same floats (``t`` is the stamp in ns divided by 1e9 in Python, as the
one-message decoders do), the same tuples.
"""
from __future__ import annotations

from typing import Any, Iterable, Optional, Sequence

import numpy as np

from kew_estimator.core.events import Event, IruSample, ValveCommand

#: row kinds: an IRU sample as numbers, a valve command (its ``commands`` tuple in
#: ``ref``), an event object in ``ref``
ROW_IRU, ROW_VALVE, ROW_OBJECT = 0, 1, 2


class EventColumns:
    """
    Input events as columns, in one order (arrival, or stamp order once reordered).

    Parameters
    ----------
    row : ndarray of int8, shape (m,)
        ``ROW_*`` of each event.
    t : ndarray of float64, shape (m,)
        Stamp, s (of every row, object rows included).
    z : ndarray, shape (m, 6)
        IRU rows: ``rate + accel`` (rad/s, m/s^2); undefined elsewhere.
    var : ndarray, shape (m, 6)
        IRU rows: gyro then accelerometer variances from the message.
    known : ndarray of bool, shape (m, 2)
        IRU rows: whether the gyro / accelerometer variances are given (else None).
    ref : list, length m
        Valve rows: the ``commands`` tuple; object rows: the event; IRU rows: None.
    """

    __slots__ = ('row', 't', 'z', 'var', 'known', 'ref')

    def __init__(self, row: np.ndarray, t: np.ndarray, z: np.ndarray, var: np.ndarray,
                 known: np.ndarray, ref: list) -> None:
        self.row, self.t, self.z, self.var, self.known, self.ref = row, t, z, var, known, ref

    @classmethod
    def empty(cls) -> EventColumns:
        """Return columns of no event."""
        return cls(np.zeros(0, np.int8), np.zeros(0), np.zeros((0, 6)), np.zeros((0, 6)),
                   np.zeros((0, 2), np.bool_), [])

    @classmethod
    def of_events(cls, events: Sequence[Any]) -> EventColumns:
        """
        Return columns whose rows are the given event objects as they are.

        Parameters
        ----------
        events : sequence
            Objects with a float ``t`` (IruSample, ValveCommand, or anything else).
        """
        m = len(events)
        return cls(np.full(m, ROW_OBJECT, np.int8),
                   np.array([e.t for e in events], dtype=np.float64).reshape(m),
                   np.zeros((m, 6)), np.zeros((m, 6)), np.zeros((m, 2), np.bool_),
                   list(events))

    @classmethod
    def concatenate(cls, parts: Sequence[EventColumns]) -> EventColumns:
        """Return the rows of ``parts`` one after the other."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        ref: list = []
        for p in parts:
            ref += p.ref
        return cls(np.concatenate([p.row for p in parts]), np.concatenate([p.t for p in parts]),
                   np.concatenate([p.z for p in parts]), np.concatenate([p.var for p in parts]),
                   np.concatenate([p.known for p in parts]), ref)

    def __len__(self) -> int:
        """Return the number of events."""
        return len(self.ref)

    def take(self, idx: np.ndarray) -> EventColumns:
        """Return the rows ``idx`` (integer array), in that order."""
        ref = self.ref
        return EventColumns(self.row[idx], self.t[idx], self.z[idx], self.var[idx],
                            self.known[idx], [ref[i] for i in idx.tolist()])

    def slice(self, i: int, j: int) -> EventColumns:
        """Return the rows ``i:j``."""
        return EventColumns(self.row[i:j], self.t[i:j], self.z[i:j], self.var[i:j],
                            self.known[i:j], self.ref[i:j])

    def sort_kind(self) -> np.ndarray:
        """Per row: 0 for a valve command, 1 otherwise (they go first at equal stamps)."""
        k = (self.row != ROW_VALVE).astype(np.int64)
        obj = np.flatnonzero(self.row == ROW_OBJECT)
        if len(obj):
            ref = self.ref
            k[obj] = [0 if type(ref[i]) is ValveCommand else 1 for i in obj.tolist()]
        return k

    def __getitem__(self, i: int) -> Event:
        """Return the event of row ``i`` (made now, unless the row holds an object)."""
        kind = self.row[i]
        if kind == ROW_OBJECT:
            return self.ref[i]
        return self._make(kind, [float(self.t[i])], self.z[i:i + 1].tolist(),
                          self.var[i:i + 1].tolist(), self.known[i:i + 1].tolist(),
                          [self.ref[i]])[0]

    def to_list(self) -> list:
        """Return every row as an event object, in order."""
        out: list = list(self.ref)
        for kind in (ROW_IRU, ROW_VALVE):
            idx = np.flatnonzero(self.row == kind)
            if not len(idx):
                continue
            ref = self.ref
            made = self._make(kind, self.t[idx].tolist(), self.z[idx].tolist(),
                              self.var[idx].tolist(), self.known[idx].tolist(),
                              [ref[i] for i in idx.tolist()])
            for i, ev in zip(idx.tolist(), made):
                out[i] = ev
        return out

    @staticmethod
    def _make(kind: int, t: list, z: list, var: list, known: list, ref: list) -> list:
        """Event objects of rows of one kind, from their values as Python lists."""
        if kind == ROW_VALVE:
            return [ValveCommand(ti, c) for ti, c in zip(t, ref)]
        out = []
        for ti, zi, vi, (gk, ak) in zip(t, z, var, known):
            rate, accel = (zi[0], zi[1], zi[2]), (zi[3], zi[4], zi[5])
            gv = (vi[0], vi[1], vi[2]) if gk else None
            av = (vi[3], vi[4], vi[5]) if ak else None
            out.append(IruSample(ti, rate, accel, gv, av, None))
        return out


def iru_columns(t: np.ndarray, z: np.ndarray, var: np.ndarray, known: np.ndarray
                ) -> EventColumns:
    """
    Return columns of IRU samples.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Stamps, s.
    z, var : ndarray, shape (m, 6)
        ``rate + accel`` and the gyro and accelerometer variances.
    known : ndarray of bool, shape (m, 2)
        Whether each sample's gyro / accelerometer variances are given.
    """
    m = len(t)
    return EventColumns(np.full(m, ROW_IRU, np.int8), t, z, var, known, [None] * m)


def valve_columns(t: np.ndarray, commands: list) -> EventColumns:
    """
    Return columns of valve commands.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Stamps, s.
    commands : list of tuple
        The ``commands`` tuple of each.
    """
    m = len(t)
    return EventColumns(np.full(m, ROW_VALVE, np.int8), t, np.zeros((m, 6)), np.zeros((m, 6)),
                        np.zeros((m, 2), np.bool_), list(commands))


def interleave(parts: Iterable[tuple[np.ndarray, EventColumns]], m: int,
               objects: Optional[dict[int, Any]] = None) -> EventColumns:
    """
    Return columns of ``m`` events from parts that each fill given positions.

    Parameters
    ----------
    parts : iterable of (positions, EventColumns)
        Integer positions in ``0..m-1`` and the rows for them.
    m : int
        Number of positions; those neither a part nor ``objects`` fills are dropped.
    objects : dict, optional
        Position -> event object (or None: nothing there).
    """
    row = np.full(m, -1, np.int8)
    t = np.zeros(m)
    z = np.zeros((m, 6))
    var = np.zeros((m, 6))
    known = np.zeros((m, 2), np.bool_)
    ref: list = [None] * m
    for pos, cols in parts:
        if not len(pos):
            continue
        row[pos], t[pos], z[pos], var[pos], known[pos] = \
            cols.row, cols.t, cols.z, cols.var, cols.known
        if (cols.row != ROW_IRU).any():             # IRU rows refer to nothing
            for i, r in zip(pos.tolist(), cols.ref):
                ref[i] = r
    for i, ev in (objects or {}).items():
        if ev is not None:
            row[i], t[i], ref[i] = ROW_OBJECT, ev.t, ev
    keep = np.flatnonzero(row >= 0)
    out = EventColumns(row, t, z, var, known, ref)
    return out if len(keep) == m else out.take(keep)
