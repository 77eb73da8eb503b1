# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Stamp-order release of the reorder buffer."""
from __future__ import annotations

import math
import random

import pytest

from kew_estimator.events import IruSample, ValveCommand
from kew_estimator.ordering import ReorderBuffer


def iru(t: float) -> IruSample:
    return IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def valve(t: float, v: float = 1.0) -> ValveCommand:
    return ValveCommand(t, (('dvt1', v),))


def drain(buf: ReorderBuffer, events):
    out, late = [], []
    for ev in events:
        r = buf.push(ev)
        out += r.ready
        late += r.late
    out += buf.flush()
    return out, late


def test_shuffled_within_window_comes_out_sorted():
    rng = random.Random(1)
    evs = [iru(1.7e9 + 0.01 * k) for k in range(500)]
    arrival = sorted(evs, key=lambda e: e.t + rng.uniform(0, 0.04))
    out, late = drain(ReorderBuffer(0.05), arrival)
    assert late == []
    assert [e.t for e in out] == sorted(e.t for e in evs)


def test_release_waits_for_window():
    buf = ReorderBuffer(0.05)
    assert buf.push(iru(10.00)).ready == []
    assert buf.push(iru(10.04)).ready == []
    assert [e.t for e in buf.push(iru(10.05)).ready] == [10.00]
    assert len(buf) == 2
    assert [e.t for e in buf.flush()] == [10.04, 10.05]


def test_valve_before_iru_at_equal_stamp_and_ties_keep_arrival_order():
    a, b = valve(5.0, 1.0), valve(5.0, 0.0)
    s = iru(5.0)
    out, _ = drain(ReorderBuffer(0.1), [s, a, b])
    assert out == [a, b, s]


def test_late_events_are_returned_separately_and_counted():
    buf = ReorderBuffer(0.0)
    assert buf.push(iru(1.0)).ready == [iru(1.0)]
    r = buf.push(iru(0.5))
    assert r.ready == [] and r.late == [iru(0.5)]
    assert buf.late_count == 1
    # equal to the last released stamp is not late (the estimator judges duplicates)
    assert buf.push(valve(1.0)).ready == [valve(1.0)]


@pytest.mark.parametrize('t', [math.nan, math.inf, -math.inf])
def test_non_finite_stamps_never_enter_the_heap(t):
    buf = ReorderBuffer(0.05)
    buf.push(iru(1.0))
    r = buf.push(iru(t))
    assert r.late and not r.ready and len(buf) == 1


def test_zero_window_releases_at_once_and_negative_window_refused():
    buf = ReorderBuffer(0.0)
    assert buf.push(valve(1.0)).ready == [valve(1.0)]
    with pytest.raises(ValueError):
        ReorderBuffer(-1.0)


def test_buffer_size_bounded_by_window():
    buf = ReorderBuffer(0.05)
    for k in range(10000):
        buf.push(iru(0.001 * k))
    assert buf.max_size <= 52
