# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Stamp-order release of the reorder buffer."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import ReorderBuffer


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


def test_guard_restarts_a_core_whose_state_went_non_finite():
    """CoreGuard trusts the core's own finiteness flag, else checks x and P itself."""
    from types import SimpleNamespace

    from kew_estimator.core.events import IruSample
    from kew_estimator.core.ordering import CoreGuard

    class Core:
        def __init__(self, flag):
            self.stats = SimpleNamespace(resets=[], rejected={}, valve_rejected={})
            self.last_stamp = None
            self.x = np.zeros(3)
            self.P = np.eye(3)
            self.state_finite = flag

        def process(self, ev):
            self.last_stamp = ev.t
            if self.state_finite is None:
                self.P[0, 0] = np.nan
            else:
                self.state_finite = False
            return None

    for flag in (True, None):
        made = []
        guard = CoreGuard(lambda: made.append(Core(flag)) or made[-1])
        guard.process(IruSample(1.0, (0.0,) * 3, (0.0,) * 3))
        assert guard.restarts == 1 and len(made) == 2
        assert guard.estimator.stats.resets == [(1.0, 'non_finite_state')]
