# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Events held as columns (the offline reader's batches) against event objects.

The reader keeps decoded messages as :class:`EventColumns` through reordering and
encoding; the node and every other caller see event objects. Both must mean the same:
rows made into events equal the events, reordering columns releases what pushing the
events one at a time releases, and encoding columns gives the arrays that encoding
their events gives.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kew_estimator.io.bagio import _BatchReorder
from kew_estimator.core.columns import EventColumns, interleave, iru_columns, ROW_IRU, \
    ROW_OBJECT, ROW_VALVE, valve_columns
from kew_estimator.core.estimator import Estimator, EventEncoder
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import ReorderBuffer

from test_bagio_fast import _stamps, spans
from test_fuzz import PARAMS

COMMANDS = ((('acs1', 1.0),), (('dvt1', 0.0), ('dvt2', 1.0)), (('acs3', float('nan')),),
            tuple((f'acs{i % 4 + 1}', 1.0) for i in range(20)))        # > MAX_ENTRIES


def random_events(rng: np.random.Generator, stamps: list[float]) -> list:
    """IRU samples with and without variances (some implausible) and valve commands."""
    evs: list = []
    for t in stamps:
        if rng.random() < 0.45:
            evs.append(ValveCommand(t, COMMANDS[int(rng.integers(len(COMMANDS)))]))
            continue
        rate = tuple(rng.normal(0.0, 0.1, 3).tolist())
        accel = tuple(rng.normal(0.0, 1.0, 3).tolist())
        u = rng.random()
        gv = None if u < 0.4 else (1e-7, 2e-7, 3e-7) if u < 0.8 else (1.0, 1e3, 1e-30)
        av = None if rng.random() < 0.5 else tuple(rng.uniform(1e-6, 1e-4, 3).tolist())
        evs.append(IruSample(t, rate, accel, gv, av))
    return evs


def as_columns(evs: list, rng: np.random.Generator, objects: float = 0.1) -> EventColumns:
    """Columns of the events as the reader decodes them; some rows kept as objects."""
    m = len(evs)
    kinds = rng.random(m)
    kinds[[i for i, e in enumerate(evs) if type(e) is IruSample
           and len(e.rate + e.accel) != 6]] = -1.0          # not decodable: an object
    iru = [i for i, e in enumerate(evs) if type(e) is IruSample and kinds[i] >= objects]
    valve = [i for i, e in enumerate(evs) if type(e) is ValveCommand and kinds[i] >= objects]
    obj = {i: e for i, e in enumerate(evs) if kinds[i] < objects}
    irus = [evs[i] for i in iru]
    cols_i = iru_columns(
        np.array([e.t for e in irus]).reshape(-1),
        np.array([e.rate + e.accel for e in irus]).reshape(-1, 6),
        np.array([(e.gyro_var or (0.0,) * 3) + (e.accel_var or (0.0,) * 3)
                  for e in irus]).reshape(-1, 6),
        np.array([(e.gyro_var is not None, e.accel_var is not None)
                  for e in irus], dtype=bool).reshape(-1, 2))
    cols_v = valve_columns(np.array([evs[i].t for i in valve]).reshape(-1),
                           [evs[i].commands for i in valve])
    return interleave([(np.array(iru, np.int64), cols_i), (np.array(valve, np.int64), cols_v)],
                      m, obj)


def test_rows_made_from_columns_equal_the_events():
    rng = np.random.default_rng(3)
    evs = random_events(rng, [100.0 + 0.01 * k for k in range(400)])
    cols = as_columns(evs, rng, objects=0.2)
    assert set(cols.row.tolist()) == {ROW_IRU, ROW_VALVE, ROW_OBJECT}
    made = cols.to_list()
    assert made == evs
    assert all(cols[i] == evs[i] and type(cols[i]) is type(evs[i]) for i in range(len(evs)))
    assert all(made[i] is evs[i] for i in np.flatnonzero(cols.row == ROW_OBJECT).tolist())
    assert [hash(e) for e in made] == [hash(e) for e in evs]
    idx = rng.permutation(len(evs))[:150]
    assert cols.take(idx).to_list() == [evs[i] for i in idx.tolist()]
    assert cols.slice(50, 90).to_list() == evs[50:90]
    both = EventColumns.concatenate([cols.slice(0, 10), EventColumns.empty(), cols.slice(10, 400)])
    assert both.to_list() == evs
    assert EventColumns.of_events(evs).to_list() == evs
    assert len(EventColumns.concatenate([])) == 0
    # valve commands sort before IRU samples of the same stamp, objects by their type
    assert cols.sort_kind().tolist() == [0 if type(e) is ValveCommand else 1 for e in evs]


def test_interleave_drops_positions_nothing_fills():
    evs = random_events(np.random.default_rng(1), [1.0, 2.0, 3.0, 4.0])
    cols = interleave([(np.array([3]), EventColumns.of_events([evs[3]]))], 5,
                      {0: evs[0], 1: None})
    assert cols.to_list() == [evs[0], evs[3]]


def _state(buf: ReorderBuffer) -> tuple:
    """The buffer's counters, and what it holds as a possible clock jump (by value)."""
    return (buf.late_count, buf.released_count, dict(buf.outliers), buf.jumps,
            buf.reordered, buf.last_released, buf._newest, buf._seq, repr(buf.pending),
            len(buf))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.05, 0.5, 5.0]),
       st.sampled_from([math.inf, 0.5, 10.0]), st.booleans(),
       st.lists(st.integers(1, 400), min_size=1, max_size=8), st.booleans())
def test_column_reorder_equals_pushing_events_one_at_a_time(seed, window, jump, faults, cuts,
                                                            as_cols):
    rng = np.random.default_rng(seed)
    n = 1500
    evs = random_events(rng, _stamps(rng, n, faults))
    cols = as_columns(evs, rng)
    one, many = ReorderBuffer(window, jump), _BatchReorder(window, jump)
    want, want_late, got, got_late = [], 0, [], 0
    for i, j in spans(n, cuts):
        for ev in evs[i:j]:
            ready, late = one.push(ev)
            want += ready + late
            want_late += len(late)
        out, late = many.push_columns(cols.slice(i, j))
        got += out.to_list()
        got_late += late
        assert len(got) == len(want) and got_late == want_late
        assert _state(many) == _state(one)
    # the end: as objects, or as the columns still held (what a bag's reader takes)
    got += many.flush_columns().to_list() if as_cols else many.flush()
    want += one.flush()
    assert many.max_size >= one.max_size          # a run counts as held at once
    # equal events in the same order (NaN stamps compare by position)
    assert [repr(e) for e in got] == [repr(e) for e in want]
    assert _state(many) == _state(one)


@pytest.mark.parametrize('use_cov', [True, False])
def test_encoding_columns_equals_encoding_their_events(use_cov):
    rng = np.random.default_rng(7)
    params = replace(PARAMS, filter=replace(PARAMS.filter, use_message_covariance=use_cov))
    evs = random_events(rng, [50.0 + 0.01 * k for k in range(600)])
    evs[5] = IruSample(50.05, (1.0, 2.0), (3.0,))            # not six numbers: per event
    est = Estimator(params)
    a = EventEncoder(est).encode(evs)
    b = EventEncoder(est).encode(as_columns(evs, rng, objects=0.15))
    for f in ('kind', 't', 'z', 'base', 'ignored', 'pattern'):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for u, v in zip((a.pidx, a.pval, a.pcnt), (b.pidx, b.pval, b.pcnt)):
        used = a.pattern[a.kind == 1]
        np.testing.assert_array_equal(u[used], v[b.pattern[b.kind == 1]])
    assert b.ignored.any() == use_cov and len(b) == len(evs)
    assert (a.kind == 2).sum() >= 1 + sum(len(e.commands) > 16 for e in evs
                                          if type(e) is ValveCommand)


def test_estimator_variances_of_columns_equal_those_of_each_sample():
    rng = np.random.default_rng(11)
    est = Estimator(PARAMS)
    evs = [e for e in random_events(rng, [0.01 * k for k in range(500)])
           if type(e) is IruSample]
    var = np.array([(e.gyro_var or (0.0,) * 3) + (e.accel_var or (0.0,) * 3) for e in evs])
    known = np.array([(e.gyro_var is not None, e.accel_var is not None) for e in evs])
    var[::17, 4] = np.nan
    evs = [replace(e, accel_var=tuple(v[3:])) if k % 17 == 0 and e.accel_var else e
           for k, (e, v) in enumerate(zip(evs, var))]
    base, ign = est._variances_many(var, known)
    for k, e in enumerate(evs):
        b, g = est._variances(e)
        np.testing.assert_array_equal(base[k], b)
        assert ign[k] == g
    assert ign.any() and not ign.all()
