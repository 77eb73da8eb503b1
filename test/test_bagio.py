# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Reading input bags: storages, stamp order, missing topics, wrong types, truncation."""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from kew_estimator.io.bagio import BagError, BagTruncated, InputBag
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.io.writers import write_input_bag
from msg_adapters import command_to_joint_state, sample_to_imu

TS2 = get_typestore(Stores.ROS2_JAZZY)
TS1 = get_typestore(Stores.ROS1_NOETIC)
T0 = 1.7e9


def flight_events(seconds: float, t0: float = T0, seed: int = 0):
    """Yield (arrival ns, event) of a synthetic hover: 100 Hz IRU, 100 Hz ACS, 20 Hz divert."""
    rng = np.random.default_rng(seed)
    for k in range(1, int(round(seconds * 100)) + 1):
        t = t0 + 0.01 * k
        on = (k // 20) % 5 == 1
        f = -15.57 if on else 0.0
        yield t + 0.0012, IruSample(t, tuple(rng.normal(0.0, 5e-4, 3).tolist()),
                                    (0.0, 0.0, f + float(rng.normal(0.0, 5e-3))))
        cmds = [(f'acs{i}', 0.0) for i in range(1, 5)]
        if k % 5 == 0:
            cmds.append(('dvt1', 1.0 if on else 0.0))
        yield t + 0.0005, ValveCommand(t, tuple(cmds))


def bag_messages(seconds: float, ts=TS2, jitter: float = 0.0, seed: int = 0, skip=()):
    """Messages in arrival (log) order; ``jitter`` s of random arrival delay."""
    rng = np.random.default_rng(seed + 1)
    out = []
    for arrival, ev in flight_events(seconds, seed=seed):
        arrival += rng.uniform(0.0, jitter)
        if isinstance(ev, IruSample):
            if '/kew/iru' not in skip:
                out.append(('/kew/iru', int(arrival * 1e9), sample_to_imu(ev, ts.types)))
        elif '/kew/valve_cmd' not in skip:
            out.append(('/kew/valve_cmd', int(arrival * 1e9),
                        command_to_joint_state(ev, ts.types)))
    out.sort(key=lambda m: m[1])
    return out


def make_bag(tmp_path: Path, storage: str = 'mcap', seconds: float = 2.0, **kw) -> Path:
    name = {'mcap': 'bag', 'sqlite3': 'bag', 'mcap_file': 'bag.mcap', 'ros1': 'bag.bag'}
    ts = TS1 if storage == 'ros1' else TS2
    return write_input_bag(tmp_path / name[storage], bag_messages(seconds, ts, **kw),
                           storage=storage, typestore=ts)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3', 'mcap_file', 'ros1'])
def test_round_trip_every_storage(tmp_path, storage):
    path = make_bag(tmp_path, storage)
    expected = [ev for _, ev in sorted(flight_events(2.0), key=lambda x: (x[1].t,
                isinstance(x[1], IruSample)))]
    with InputBag(path) as bag:
        got = list(bag.events())
        assert bag.message_counts == {'/kew/iru': 200, '/kew/valve_cmd': 200}
        assert bag.progress == pytest.approx(1.0, abs=0.01)
    assert got == expected
    assert bag.stats.iru_messages == 200 and bag.stats.late == 0


def test_out_of_order_arrival_is_put_in_stamp_order(tmp_path):
    path = make_bag(tmp_path, jitter=0.3)
    with InputBag(path) as bag:
        got = list(bag.events())
    ts = [e.t for e in got]
    assert ts == sorted(ts) and len(got) == 400
    # and with a small window, what arrives too late is passed on (for the estimator)
    with InputBag(path, reorder_window=0.01) as bag:
        got = list(bag.events())
    assert len(got) == 400 and bag.stats.late > 0


@pytest.mark.parametrize('missing', ['/kew/iru', '/kew/valve_cmd'])
def test_missing_topic(tmp_path, missing):
    path = make_bag(tmp_path, skip=(missing,))
    with pytest.raises(BagError, match=f'missing input topic {missing}'):
        InputBag(path)


def test_wrong_type(tmp_path):
    T = TS2.types
    bad = T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    msgs = bag_messages(0.2, skip=('/kew/iru',)) + [('/kew/iru', int(T0 * 1e9), bad)]
    path = write_input_bag(tmp_path / 'bag', msgs)
    with pytest.raises(BagError, match='/kew/iru has type geometry_msgs/msg/Vector3'):
        InputBag(path)


def test_not_a_bag(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap at all' * 10)
    with pytest.raises(BagError, match='unreadable bag'):
        InputBag(junk)
    with pytest.raises(BagError, match='no such bag'):
        InputBag(tmp_path / 'nothing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a bag'):
        InputBag(tmp_path / 'empty')


@pytest.mark.parametrize('storage', ['mcap_file', 'mcap'])
def test_truncated_mcap_yields_what_is_readable(tmp_path, storage):
    path = make_bag(tmp_path, storage, seconds=60.0)
    f = path if path.is_file() else next(path.glob('*.mcap'))
    data = f.read_bytes()
    f.write_bytes(data[:len(data) * 2 // 3])
    got = []
    with pytest.raises(BagTruncated, match='truncated or corrupt'):
        with InputBag(path) as bag:
            for ev in bag.events():
                got.append(ev)
    assert 0 < len(got) < 12000
    assert [e.t for e in got] == sorted(e.t for e in got)


def test_malformed_messages_are_counted(tmp_path):
    T = TS2.types
    msgs = bag_messages(0.1)
    js = command_to_joint_state(ValveCommand(T0 + 0.05, (('dvt1', 1.0),)), T)
    js.position = np.array([1.0, 0.0])
    msgs.append(('/kew/valve_cmd', int((T0 + 0.2) * 1e9), js))
    path = write_input_bag(tmp_path / 'bag', msgs)
    with InputBag(path) as bag:
        got = list(bag.events())
    assert len(got) == 20
    assert bag.stats.valve_rejected == {'valve_length_mismatch': 1}


def test_streaming_memory_does_not_grow_with_length(tmp_path):
    def peak(seconds: float) -> int:
        path = make_bag(tmp_path / str(seconds), seconds=seconds)
        with InputBag(path) as bag:
            tracemalloc.start()
            for _ in bag.events():
                pass
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        return peak

    (tmp_path / '20.0').mkdir()
    (tmp_path / '120.0').mkdir()
    short, long_ = peak(20.0), peak(120.0)
    assert long_ < 1.5 * short + 2_000_000
