# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The compiled event loop against the per-event path: the same records, bit for bit.

``kew-estimator reduce`` feeds runs of events to :meth:`Estimator.run_events` through
:meth:`CoreGuard.process_batch`; the live node feeds them one at a time to
:meth:`CoreGuard.process`. Both must give the same records and the same statistics
for any input, including every fault the fuzz tests inject (non-finite and absurd
values, duplicates, stamps in the past and the future, gaps, clock jumps both ways,
bad valve names and values, garbage covariances), valve commands that pile up more
delayed pulses than the bank has room for, and runs of gated samples.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from kew_estimator.core.params import VALVE_NAMES
from kew_estimator.core.estimator import Estimator, EventEncoder
from kew_estimator.core.events import IruSample, Record, ValveCommand
from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard, ReorderBuffer
from msg_adapters import AdapterError, imu_to_event, joint_state_to_event

from test_columns import as_columns
from test_fuzz import flight, mutate, PARAMS

FIELDS = ('t', 'stamp', 'x', 'P', 'mode', 'active', 'innovation', 'S', 'nis', 'nis_dof',
          'divert_predicted', 'divert_implied', 'mismatch', 'switch_bound', 'mass',
          'inertia', 'attitude', 'velocity', 'position', 'thrust')


def ordered_events(seed: int, start: int, rate: float, n: int = 520) -> list:
    """A stretch of the shipped flight with faults, through adapters and reordering."""
    msgs = mutate(flight()[start:start + n], np.random.default_rng(seed), rate, [])
    buf = ReorderBuffer(PARAMS.filter.reorder_window, clock_jump_threshold(PARAMS))
    out: list = []
    for topic, msg in msgs:
        try:
            ev = imu_to_event(msg) if topic == '/kew/iru' else joint_state_to_event(msg)
        except AdapterError:
            continue
        ready, late = buf.push(ev)
        out.extend(late + ready)
    return out + buf.flush()


def per_event(events: list, params: Any = PARAMS) -> tuple[list, CoreGuard]:
    guard = CoreGuard(lambda: Estimator(params), sample_period=params.iru.sample_period)
    recs = [r for r in map(guard.process, events) if r is not None]
    return recs, guard


def batched(events: list, rng: np.random.Generator, params: Any = PARAMS,
            columns: bool = False) -> tuple[list, CoreGuard]:
    """Random batch sizes and stop times, as the reducer's diagnostics cut them."""
    guard = CoreGuard(lambda: Estimator(params), sample_period=params.iru.sample_period)
    enc = EventEncoder(guard.estimator)
    recs: list = []
    guard.from_loop = 0
    i = 0
    while i < len(events):
        chunk = events[i:i + int(rng.integers(1, 400))]
        i += len(chunk)
        arrays = enc.encode(as_columns(chunk, rng) if columns else chunk)
        k = 0
        while k < len(chunk):
            t = events[0].t if not recs else recs[-1].t
            stop = t + float(rng.choice([0.005, 0.3, 1.0, math.inf]))
            k, out = guard.process_batch(arrays, k, stop)
            for item in out:
                if isinstance(item, Record):
                    recs.append(item)
                else:
                    lay = guard.estimator.layout
                    recs.extend(lay.record(row) for row in item)
                    guard.from_loop += len(item)
    return recs, guard


def assert_same(a: tuple[list, CoreGuard], b: tuple[list, CoreGuard]) -> None:
    ra, ga = a
    rb, gb = b
    assert len(ra) == len(rb)
    for x, y in zip(ra, rb):
        for f in FIELDS:
            u, v = getattr(x, f), getattr(y, f)
            if isinstance(u, np.ndarray):
                assert np.array_equal(u, v, equal_nan=True), f
            elif isinstance(u, float) and math.isnan(u):
                assert math.isnan(v), f
            else:
                assert u == v, f
    sa, sb = ga.estimator.stats, gb.estimator.stats
    for f in ('processed', 'rejected', 'valve_messages', 'valve_rejected', 'switches',
              'resets', 'message_covariance_ignored'):
        assert getattr(sa, f) == getattr(sb, f), f
    for m, secs in sa.mode_time.items():
        assert sb.mode_time[m] == pytest.approx(secs, rel=1e-12, abs=1e-12)
    for f in ('errors', 'restarts', 'gaps', 'longest_gap'):
        assert getattr(ga, f) == getattr(gb, f), f
    np.testing.assert_array_equal(ga.estimator.x, gb.estimator.x)
    np.testing.assert_array_equal(ga.estimator.P, gb.estimator.P)


@pytest.mark.parametrize('seed, start, rate', [(1, 0, 0.0), (2, 300, 0.01), (3, 900, 0.05),
                                               (4, 1500, 0.2), (5, 100, 0.5)])
def test_faulty_flights_give_the_same_records_both_ways(seed, start, rate):
    events = ordered_events(seed, start, rate)
    a = per_event(events)
    b = batched(events, np.random.default_rng(seed))
    assert_same(a, b)
    assert a[0], 'no record at all'
    # the compiled loop made nearly all of them, not the per-event path it falls back on
    assert b[1].from_loop >= (0.9 if rate <= 0.05 else 0.5) * len(b[0])


@pytest.mark.parametrize('seed, start, rate', [(6, 200, 0.0), (7, 700, 0.05), (8, 0, 0.3)])
def test_faulty_flights_as_columns_give_the_same_records(seed, start, rate):
    """The reader's columns, with some rows as objects, encode to the same records."""
    events = ordered_events(seed, start, rate)
    a = per_event(events)
    b = batched(events, np.random.default_rng(seed), columns=True)
    assert_same(a, b)
    assert a[0] and b[1].from_loop >= (0.9 if rate <= 0.05 else 0.5) * len(b[0])


def test_piled_up_pulses_grow_the_bank_the_same_way():
    """Commands toggling every millisecond leave more pulses pending than there is room."""
    events = list(flight()[:300])
    t0 = events[100].t
    extra = []
    for j in range(40):
        cmd = tuple((n, float((j + i) % 2)) for i, n in enumerate(VALVE_NAMES))
        extra.append(ValveCommand(t0 + 1e-3 * j, cmd))
    events = sorted(events + extra, key=lambda e: e.t)
    a = per_event(events)
    b = batched(events, np.random.default_rng(7))
    assert_same(a, b)
    assert a[1].estimator.valves._starts.shape[1] > 8


def test_gated_runs_absurd_samples_and_clock_jumps_the_same_way():
    """Spikes gated until the rates restart, a non-finite state, jumps back and forward."""
    base = list(flight()[:900])
    events = []
    for i, ev in enumerate(base):
        if isinstance(ev, IruSample):
            if 200 <= i < 260:
                ev = IruSample(ev.t, (5.0, -5.0, 5.0), ev.accel, ev.gyro_var, ev.accel_var)
            elif i == 400:
                ev = IruSample(ev.t, (1e300, 0.0, 0.0), (1e300, 0.0, 0.0))
            elif i == 500:
                ev = IruSample(ev.t, ev.rate, ev.accel, (1e9, 1e9, 1e9), (-1.0, 0.0, 0.0))
        if i >= 600:
            ev = type(ev)(**{**vars(ev), 't': ev.t + (-30.0 if i < 750 else 100.0)})
        events.append(ev)
    a = per_event(events)
    b = batched(events, np.random.default_rng(8))
    assert_same(a, b)
    st = a[1].estimator.stats
    assert any(k == 'gated_run' for _, k in st.resets)
    assert a[1].restarts >= 1 and st.message_covariance_ignored >= 1


def test_no_compiled_loop_with_a_history_hook():
    """The smoother's hook needs every transition: the guard goes event by event."""
    events = list(flight()[:200])
    seen: list = []
    guard = CoreGuard(lambda: Estimator(PARAMS), sample_period=PARAMS.iru.sample_period)
    guard.estimator.history = lambda *a: seen.append(a[1])
    arrays = EventEncoder(guard.estimator).encode(events)
    k, n = 0, 0
    while k < len(events):
        k1, out = guard.process_batch(arrays, k, math.inf)
        assert k1 == k + 1 and all(isinstance(o, Record) for o in out)
        k, n = k1, n + len(out)
    assert n == guard.estimator.stats.processed and len(seen) >= n


def test_compiled_record_rows_read_back_as_the_filter_state():
    """The row the compiled step writes and RecordLayout's reading of it agree field by field."""
    est = Estimator(PARAMS)
    recs = [r for r in map(est.process, flight()[:400]) if r is not None]
    rec = recs[-1]
    np.testing.assert_array_equal(rec.x, est.x)
    np.testing.assert_array_equal(rec.P, est.P)
    for f in ('attitude', 'velocity', 'position'):
        np.testing.assert_array_equal(getattr(rec, f), getattr(est, f))
    assert rec.mass == est.mass and rec.t == est.t and rec.stamp == est.last_stamp
    m = rec.nis_dof
    assert m in (3, 6) and np.isfinite(rec.S[:m, :m]).all() and np.isnan(rec.S[m:]).all()
    np.testing.assert_array_equal(rec.S[:m, :m], rec.S[:m, :m].T)
    assert (np.diag(rec.S)[:m] > 0).all()
    assert (rec.thrust >= 0).all() and (rec.thrust <= est.f_ss * 1.5).all()
    assert any(r.thrust[4] > 0 for r in recs)          # a divert thruster fired
    np.testing.assert_allclose(rec.inertia, est.inertia0 + est.k_inertia
                               * (rec.mass - PARAMS.vehicle.mass_initial))
    # implied by the accelerometers with the mass at mid-interval, the record's at its end
    np.testing.assert_allclose(rec.divert_implied - rec.divert_predicted,
                               rec.mass * rec.innovation[3:], rtol=1e-4, atol=1e-12)
    assert rec.mode in ('active', 'off', 'frozen') and rec.active.dtype == bool
    assert rec.switch_bound > 0 and rec.mismatch >= 0


def test_a_full_entry_table_is_trimmed_between_batches_not_inside_one(monkeypatch):
    """Bags decoded one message at a time give a fresh commands tuple per message."""
    monkeypatch.setattr(EventEncoder, 'MAX_PATTERNS', 8)
    events = []
    for ev in flight()[:1500]:
        if isinstance(ev, ValveCommand):     # fresh tuples, as a per-message decoder makes
            ev = ValveCommand(ev.t, tuple((n, float(v) + 0.0) for n, v in ev.commands))
        events.append(ev)
    assert len({id(e.commands) for e in events if isinstance(e, ValveCommand)}) > 8
    a = per_event(events)
    b = batched(events, np.random.default_rng(9))
    assert_same(a, b)
