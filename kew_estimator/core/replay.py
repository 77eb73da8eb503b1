# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Events in, records out: the reducer's filter, without a bag or any output file.

:class:`GuardedFilter` is one :class:`~kew_estimator.core.estimator.Estimator` behind
the live node's guard (:class:`~kew_estimator.core.ordering.CoreGuard`), fed a batch of
events at a time: through the estimator's compiled loop where it can, event by event
where the guard must (an event the loop leaves, or an estimator with a ``history``
hook). The reducer (:mod:`kew_estimator.apps.reduce`) and :func:`run_estimator` both
use it, so a notebook gets the numbers the reduction writes.
"""
from __future__ import annotations

import math
from types import ModuleType, SimpleNamespace
from typing import Any, Callable, Iterable, Iterator, Optional

import numpy as np

from kew_estimator.core.events import Event, IruSample, Record, ValveCommand
from kew_estimator.core.ordering import CoreGuard
from kew_estimator.core.params import Params

#: events encoded and fed to the compiled loop at a time by :func:`run_estimator`
BATCH = 4096


def _never() -> float:
    return math.inf


def _estimator_module() -> ModuleType:
    from kew_estimator.core import estimator

    return estimator


class GuardedFilter:
    """
    The reducer's filter: an estimator behind the guard, fed batches of events.

    Parameters
    ----------
    params : Params
        Parameters of the run.
    isp_scale : float
        Factor on both Isp values (:func:`calibrated_isp_scale`).
    core : module, optional
        Provides ``Estimator`` and, for the compiled loop, ``EventEncoder``;
        :mod:`kew_estimator.core.estimator` by default (tests pass a stand-in).

    Attributes
    ----------
    guard : CoreGuard
        Restarts the estimator on a forward clock jump or a non-finite state.
    """

    def __init__(self, params: Params, isp_scale: float = 1.0,
                 core: Optional[ModuleType | Any] = None) -> None:
        mod: Any = core if core is not None else _estimator_module()
        self.guard = CoreGuard(lambda: mod.Estimator(params, isp_scale=isp_scale),
                               sample_period=params.iru.sample_period)
        encoder = getattr(mod, 'EventEncoder', None)
        # a core without the compiled loop (a test seam): the guard goes event by event
        self._encode = encoder(self.guard.estimator).encode if encoder is not None else \
            (lambda events: SimpleNamespace(events=events))

    @property
    def estimator(self) -> Any:
        """Return the estimator in use: the guard replaces it on a restart."""
        return self.guard.estimator

    def feed(self, events: Any, stop: Callable[[], float] = _never
             ) -> Iterator[np.ndarray | Record]:
        """
        Feed a batch of events in stamp order; yield what the filter produced.

        Parameters
        ----------
        events : list of Event or EventColumns
            The batch.
        stop : callable
            Returns an estimate time, s: the compiled loop hands back its rows after
            the first record at or past it (asked again before each call of the loop).

        Yields
        ------
        ndarray or Record
            Record rows (:class:`~kew_estimator.core.events.RecordLayout` of
            :attr:`estimator`, valid until the next item is asked for) or records, in
            order.
        """
        arrays = self._encode(events)
        process_batch = self.guard.process_batch
        k, m = 0, len(events)
        while k < m:
            k, out = process_batch(arrays, k, stop())
            yield from out


def calibrated_isp_scale(params: Params, iru_times: Iterable[float],
                         commands: Iterable[ValveCommand],
                         core: Optional[ModuleType | Any] = None) -> float:
    """
    Return the offline Isp calibration of a flight (ICD section 2), 1.0 when off.

    Parameters
    ----------
    params : Params
        With ``filter.calibrate_isp`` and a measured ``vehicle.mass_final`` (> 0) the
        factor is computed; otherwise 1.0.
    iru_times : iterable of float
        The IRU sample stamps, s (read first, entirely).
    commands : iterable of ValveCommand
        The valve commands in stamp order (read after ``iru_times``, up to the end of
        the record).
    core : module, optional
        Provides ``isp_scale_from_commands``; :mod:`kew_estimator.core.estimator` by
        default. Without it, 1.0.

    Returns
    -------
    float
        The factor on both Isp values.
    """
    func = getattr(core if core is not None else _estimator_module(),
                   'isp_scale_from_commands', None)
    if func is None or not params.filter.calibrate_isp or params.vehicle.mass_final <= 0.0:
        return 1.0
    finite = [t for t in iru_times if math.isfinite(t)]
    if not finite:
        return 1.0
    first, last = min(finite), max(finite)
    T, offset = params.iru.sample_period, params.estimate_time_offset
    return float(func(params, commands, first - T - offset, last - offset))


def run_estimator(events: Iterable[Event], params: Params, *,
                  isp_scale: Optional[float] = None) -> list[Record]:
    """
    Run the reducer's filter over events; return one record per IRU sample used.

    The same filter as ``kew-estimator reduce`` (the guard, the compiled loop, the
    offline Isp calibration when the parameters ask for it), without reading a bag or
    writing anything: fed the events a bag gives in stamp order, its last record is
    the ``final`` and ``sigma`` of that reduction's ``summary.json``.

    Parameters
    ----------
    events : iterable of IruSample or ValveCommand
        In stamp order (estimate-time stamps, s), e.g. from
        ``kew_estimator.io.bagio.InputBag.events()`` or the simulator's ``to_events``.
    params : Params
        Parameters of the run (``kew_estimator.load_params``).
    isp_scale : float, optional
        Factor on both Isp values; by default calibrated from the events as the
        reducer does (1.0 unless ``filter.calibrate_isp``).

    Returns
    -------
    list of Record
        In processing order.
    """
    events = list(events)
    if isp_scale is None:
        isp_scale = calibrated_isp_scale(
            params, (ev.t for ev in events if isinstance(ev, IruSample)),
            [ev for ev in events if isinstance(ev, ValveCommand)])
    filt = GuardedFilter(params, isp_scale)
    records: list[Record] = []
    for i in range(0, len(events), BATCH):
        for item in filt.feed(events[i:i + BATCH]):
            if isinstance(item, np.ndarray):
                as_record = filt.estimator.layout.record
                records.extend(as_record(row) for row in item)
            else:
                records.append(item)
    return records


__all__ = ['BATCH', 'GuardedFilter', 'calibrated_isp_scale', 'run_estimator']
