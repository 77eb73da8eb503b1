# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Fast read path: batch CDR decoders, batch reordering and the indexed mcap reader.

Each is checked against what it replaces, on the same input: the one-message decoders
and rosbags' deserialiser, ReorderBuffer fed one event at a time, and AnyReader.
"""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rosbags.typesys import get_types_from_msg, Stores, get_typestore

from kew_estimator.io import bagio
from kew_estimator.io.bagio import _BatchReorder, InputBag
from msg_adapters import cdr
from msg_adapters.cdr import decode_imu_cdr, decode_joint_state_cdr
from kew_estimator.io.cdrbatch import imu_columns, joint_state_columns
from kew_estimator.core.columns import EventColumns
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import ReorderBuffer
from kew_estimator.io.writers import write_input_bag
from msg_adapters import AdapterError, command_to_joint_state, imu_to_event, iru_event, \
    joint_state_to_event, sample_to_imu, valve_event

from test_bagio import bag_messages, T0

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
IMU = 'sensor_msgs/msg/Imu'
JS = 'sensor_msgs/msg/JointState'


def same(a, b) -> bool:
    """Equal events (or lists of them), NaN equal to NaN, -0.0 not equal to 0.0."""
    return repr(a) == repr(b)


# ------------------------------------------------------------------ batch decoders
def _cov(rng) -> np.ndarray:
    kind = rng.integers(0, 8)
    c = np.zeros(9)
    if kind == 1:
        c[[0, 4, 8]] = rng.uniform(1e-9, 1e-3, 3)
    elif kind == 2:
        c[[0, 4, 8]] = rng.uniform(1e-9, 1e-3, 3)
        c[1] = 1e-7                                  # off-diagonal: unknown, noted
    elif kind == 3:
        c[0] = np.nan
    elif kind == 4:
        c[[0, 4, 8]] = [1e-6, -1e-6, 1e-6]
    elif kind == 5:
        c[[0, 4, 8]] = [1e-6, 1e7, 1e-6]             # beyond MAX_VARIANCE
    elif kind == 6:
        c[[0, 4]] = 1e-6                             # partly zero diagonal
    elif kind == 7:
        c[:] = -0.0
    return c


def _imu(rng, k: int):
    m = sample_to_imu(IruSample(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), T)
    m.header.stamp.sec = int(rng.choice([1_700_000_000, 0, -5, 2**31 - 1]))
    m.header.stamp.nanosec = int(rng.integers(0, 10**9))
    m.header.frame_id = 'f' * int(rng.integers(0, 20))          # every alignment
    rate = rng.normal(0, 1e-2, 3)
    accel = rng.normal(0, 10, 3)
    if k % 11 == 0:
        rate[rng.integers(3)] = rng.choice([150.0, -1e3, np.nan, np.inf])
    if k % 13 == 0:
        accel[rng.integers(3)] = rng.choice([2e4, np.nan, -np.inf])
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = rate.tolist()
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = \
        accel.tolist()
    m.orientation_covariance = rng.normal(0, 1, 9)
    m.angular_velocity_covariance = _cov(rng)
    m.linear_acceleration_covariance = _cov(rng)
    return m


def _pack(raws: list[bytes], rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lay messages one after another with random gaps, as in an mcap chunk."""
    parts, start, length, pos = [], [], [], 0
    for raw in raws:
        gap = bytes(rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8))
        parts.append(gap)
        pos += len(gap)
        start.append(pos)
        length.append(len(raw))
        parts.append(raw)
        pos += len(raw)
    parts.append(bytes(300))
    buf = np.frombuffer(b''.join(parts), np.uint8)
    return buf, np.array(start, np.int64), np.array(length, np.int64)


def _scalar_iru(raw: bytes, notes: Counter, rejected: Counter):
    """The one-message path of InputBag (fast decoder, else rosbags)."""
    try:
        f = decode_imu_cdr(raw)
        if f is not None:
            return iru_event(f[0], f[1], f[2], f[3], f[4], None, notes)
        return imu_to_event(TS.deserialize_cdr(raw, IMU), None, notes)
    except AdapterError as exc:
        rejected[exc.reason] += 1
    except Exception:  # noqa: BLE001
        rejected['undecodable'] += 1
    return None


def per_message(decoded: tuple, m: int) -> tuple[list, np.ndarray]:
    """A batch decoder's result as one event (or None) per message, and the fallback."""
    pos, cols, fallback = decoded
    got: list = [None] * m
    for i, ev in zip(pos.tolist(), cols.to_list()):
        got[i] = ev
    return got, fallback


def push_many(buf: _BatchReorder, events: list) -> tuple[list, int]:
    """Push event objects as a batch; the released objects and how many were late."""
    out, late = buf.push_columns(EventColumns.of_events(events))
    return out.to_list(), late


def test_imu_batch_decoder_agrees_with_the_one_message_path_and_rosbags():
    rng = np.random.default_rng(3)
    msgs = [_imu(rng, k) for k in range(600)]
    raws = []
    for k, m in enumerate(msgs):
        raw = bytes(TS.serialize_cdr(m, IMU, little_endian=(k % 17 != 5)))
        if k % 19 == 7:
            raw = raw[:int(rng.integers(0, len(raw)))]                 # cut short
        raws.append(raw)
    buf, start, length = _pack(raws, rng)
    notes, rejected = Counter(), Counter()
    got, fallback = per_message(imu_columns(buf, start, length, notes, rejected), len(raws))
    ref_notes, ref_rejected = Counter(), Counter()
    for k, raw in enumerate(raws):
        le = k % 17 != 5
        cut = k % 19 == 7
        if fallback[k]:
            assert not le or cut or decode_imu_cdr(raw) is None, k
            assert got[k] is None
            continue
        assert le
        want = _scalar_iru(raw, ref_notes, ref_rejected)
        assert same(got[k], want), k
        if want is not None:             # and what rosbags makes of the same bytes
            assert same(got[k], imu_to_event(TS.deserialize_cdr(raw, IMU)))
    assert fallback.sum() >= 50
    assert notes == ref_notes and rejected == ref_rejected
    assert notes['bad_gyro_covariance'] > 0 and rejected['implausible'] > 0


def test_imu_batch_decoder_of_nothing():
    got, fallback = per_message(imu_columns(np.zeros(10, np.uint8), np.zeros(0, np.int64),
                                            np.zeros(0, np.int64)), 0)
    assert got == [] and fallback.shape == (0,)


def _joint_state(rng, k: int):
    lists = [['acs1', 'acs2', 'acs3', 'acs4'], ['dvt1', 'dvt2', 'dvt3', 'dvt4'], [],
             ['x'], ['acs22', 'dvt333', 'q', 'abcdefg']]
    names = lists[k % len(lists)]
    cmd = ValveCommand(1.7e9 + 0.01 * k + float(rng.uniform(0, 1e-3)),
                       tuple((n, float(rng.random())) for n in names))
    m = command_to_joint_state(cmd, T)
    m.header.frame_id = 'v' * int(rng.integers(0, 9))
    if k % 7 == 3:
        m.velocity = rng.normal(0, 1, len(names))
        m.effort = rng.normal(0, 1, int(rng.integers(0, 3)))
    if k % 23 == 11:
        m.position = np.append(m.position, 0.5)        # one position too many
    return m


def _scalar_valve(raw: bytes, rejected: Counter):
    try:
        f = decode_joint_state_cdr(raw)
        if f is not None:
            if len(f[1]) == len(f[2]):
                return ValveCommand(f[0], tuple(zip(f[1], f[2])))
            return valve_event(f[0], f[1], f[2])
        return joint_state_to_event(TS.deserialize_cdr(raw, JS))
    except AdapterError as exc:
        rejected[exc.reason] += 1
    except Exception:  # noqa: BLE001
        rejected['undecodable'] += 1
    return None


def test_joint_state_batch_decoder_agrees_with_the_one_message_path(monkeypatch):
    monkeypatch.setattr(cdr, '_NAME_SECTIONS', [])
    rng = np.random.default_rng(4)
    raws = []
    for k in range(400):
        raw = bytes(TS.serialize_cdr(_joint_state(rng, k), JS, little_endian=(k % 29 != 1)))
        if k % 31 == 9:
            raw = raw[:int(rng.integers(0, len(raw)))]
        raws.append(raw)
    buf, start, length = _pack(raws, rng)
    got, fallback = per_message(joint_state_columns(buf, start, length, cdr._NAME_SECTIONS),
                                len(raws))
    assert fallback.all()                       # no name list known yet
    ref_rejected = Counter()
    want = [_scalar_valve(raw, ref_rejected) for raw in raws]     # learns the lists
    assert len(cdr._NAME_SECTIONS) == 5
    got, fallback = per_message(joint_state_columns(buf, start, length, cdr._NAME_SECTIONS),
                                len(raws))
    for k, raw in enumerate(raws):
        if fallback[k]:
            assert got[k] is None
            assert k % 29 == 1 or k % 31 == 9 or k % 23 == 11, k
        else:
            assert same(got[k], want[k]), k
            if k % 31 != 9:     # cut after the positions: the fields read are all there
                assert same(got[k], joint_state_to_event(TS.deserialize_cdr(raw, JS)))
    assert (~fallback).sum() > 300
    assert ref_rejected['valve_length_mismatch'] > 0


# ------------------------------------------------------------------ batch reordering
def _stream(draw_kinds, stamps):
    evs = []
    for kind, t in zip(draw_kinds, stamps):
        evs.append(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) if kind
                   else ValveCommand(t, (('acs1', 1.0),)))
    return evs


def _stamps(rng, n: int, faults: bool) -> list[float]:
    t = 100.0
    out = []
    for _ in range(n):
        t += float(rng.choice([0.0, 0.005, 0.01]))
        s = t + float(rng.uniform(-0.03, 0.03))
        if faults:
            u = rng.random()
            if u < 0.02:
                s = float(rng.choice([np.nan, np.inf, -np.inf]))
            elif u < 0.04:
                s = t - float(rng.uniform(0.0, 3.0))           # late
            elif u < 0.05:
                s = t + float(rng.choice([50.0, -50.0]))        # outlier or jump
            elif u < 0.055:
                t += float(rng.choice([30.0, -30.0]))           # clock jump
                s = t
            elif u < 0.07 and out:
                s = out[-1]                                    # equal stamps
        out.append(s)
    return out


def spans(n: int, cuts: list[int]):
    """The pieces ``(i, j)`` of ``range(n)``, of the lengths in ``cuts`` in turn."""
    i = k = 0
    while i < n:
        j = min(n, i + cuts[k % len(cuts)])
        k += 1
        yield i, j
        i = j


def _state(buf: ReorderBuffer) -> tuple:
    return (buf.late_count, buf.released_count, dict(buf.outliers), buf.jumps,
            buf.reordered, buf.last_released, buf._newest, buf._seq,
            None if buf.pending is None else id(buf.pending), len(buf))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.05, 0.5, 5.0]),
       st.sampled_from([math.inf, 0.5, 10.0]), st.booleans(),
       st.lists(st.integers(1, 400), min_size=1, max_size=8))
def test_batch_reorder_equals_pushing_one_at_a_time(seed, window, jump, faults, cuts):
    rng = np.random.default_rng(seed)
    n = 1500
    stamps = _stamps(rng, n, faults)
    evs = _stream(rng.integers(0, 2, n), stamps)
    one, many = ReorderBuffer(window, jump), _BatchReorder(window, jump)
    want, want_late = [], 0
    got, got_late = [], 0
    for i, j in spans(n, cuts):
        for ev in evs[i:j]:
            ready, late = one.push(ev)
            want += ready + late
            want_late += len(late)
        out, late = push_many(many, evs[i:j])
        got += out
        got_late += late
        assert [id(e) for e in got] == [id(e) for e in want]
        assert got_late == want_late and _state(many) == _state(one)
    assert [id(e) for e in many.flush()] == [id(e) for e in one.flush()]
    assert _state(many) == _state(one)


def test_batch_reorder_takes_clean_runs_at_once(monkeypatch):
    calls = []
    real = ReorderBuffer.push
    monkeypatch.setattr(ReorderBuffer, 'push', lambda self, ev: calls.append(ev) or
                        real(self, ev))
    rng = np.random.default_rng(1)
    evs = _stream(rng.integers(0, 2, 3000), _stamps(rng, 3000, False))
    buf = _BatchReorder(5.0, 10.0)
    out, late = push_many(buf, evs)
    out += buf.flush()
    assert late == 0 and not calls
    assert [e.t for e in out] == sorted(e.t for e in evs)


# ------------------------------------------ batch decoding against one message at a time
def _read(path: Path, fast: bool, monkeypatch, topics=tuple(bagio.INPUT_TOPICS), **kw):
    with monkeypatch.context() as mp:
        calls = []
        real = bagio.InputBag._packed_batches
        mp.setattr(bagio.InputBag, '_packed_batches',
                   lambda self, *a: calls.append(1) or real(self, *a))
        mp.setattr(bagio, 'PACKED', fast)
        with InputBag(path, **kw) as bag:
            failure = None
            got = []
            try:
                for ev in bag.events(topics):
                    got.append(ev)
            except bagio.BagTruncated as exc:
                failure = str(exc)
            assert bool(calls) == fast
            return got, failure, bag.stats, bag.message_counts, bag.reordered, \
                bag.clock_jumps


@pytest.mark.parametrize('case', ['plain', 'jitter', 'faults', 'file', 'iru_only',
                                  'valve_only', 'jump'])
def test_batch_decoding_equals_one_message_at_a_time(tmp_path, monkeypatch, case):
    msgs = bag_messages(40.0, jitter=0.3 if case != 'plain' else 0.0, seed=5)
    kw: dict = {}
    if case == 'faults':
        rng = np.random.default_rng(2)
        for k in rng.choice(len(msgs), 60, replace=False).tolist():
            topic, ns, m = msgs[k]
            if topic == '/kew/iru':
                m.angular_velocity.x = float(rng.choice([np.nan, 1e3, 0.1]))
                m.angular_velocity_covariance = np.full(9, float(rng.choice([0.0, np.nan])))
                m.header.frame_id = 'x' * int(rng.integers(0, 9))
            else:
                m.position = m.position[:-1] if len(m.position) else np.ones(2)
        kw = {'reorder_window': 0.1, 'jump': 10.0}
    if case == 'jump':
        for k in range(len(msgs) // 2, len(msgs)):
            topic, ns, m = msgs[k]
            m.header.stamp.sec += 100                  # the clock jumps mid-flight
        kw = {'jump': 10.0}
    if case == 'iru_only':
        kw = {'topics': ('/kew/iru',)}
    if case == 'valve_only':
        kw = {'topics': ('/kew/valve_cmd',)}
    path = tmp_path / ('bag.mcap' if case == 'file' else 'bag')
    write_input_bag(path, msgs, storage='mcap_file' if case == 'file' else 'mcap')
    fast = _read(path, True, monkeypatch, **dict(kw))
    slow = _read(path, False, monkeypatch, **dict(kw))
    assert same(fast[0], slow[0]) and len(fast[0]) > 1000
    assert same(fast[1:], slow[1:])
    if case == 'faults':
        st_ = fast[2]
        assert st_.iru_rejected and st_.valve_rejected and st_.notes and st_.late


def test_corrupt_chunk_is_truncation_after_the_chunks_before(tmp_path, monkeypatch):
    path = write_input_bag(tmp_path / 'bag.mcap', bag_messages(60.0, seed=1),
                           storage='mcap_file')         # zstd chunks with checksums
    f = path
    with f.open('rb') as fh:
        from mcap.reader import make_reader
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    data = bytearray(f.read_bytes())
    at = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    data[at:at + 64] = bytes(64)
    f.write_bytes(bytes(data))
    fast = _read(path, True, monkeypatch)
    slow = _read(path, False, monkeypatch)
    assert fast[1] is not None and slow[1] is not None
    assert same(fast[0], slow[0]) and 0 < len(fast[0]) < 12000
    assert fast[2].iru_messages == slow[2].iru_messages


def _raw_bag(path: Path, records: list[tuple[str, int, bytes]]) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, ns, raw in records:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, IMU if topic == '/kew/iru' else JS,
                                                typestore=TS)
            w.write(conns[topic], ns, raw)
    return path


def test_big_endian_and_odd_messages_in_a_batch(tmp_path, monkeypatch):
    rng = np.random.default_rng(8)
    records = []
    for k in range(3000):
        t = T0 + 0.01 * k
        m = _imu(rng, k)
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
        records.append(('/kew/iru', int(t * 1e9) + 1000,
                        bytes(TS.serialize_cdr(m, IMU, little_endian=k % 9 != 4))))
        j = _joint_state(rng, k)
        j.header.stamp.sec, j.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
        records.append(('/kew/valve_cmd', int(t * 1e9) + 500,
                        bytes(TS.serialize_cdr(j, JS, little_endian=k % 7 != 2))))
    records.sort(key=lambda r: r[1])          # chunks in time order, as a recorder writes
    path = _raw_bag(tmp_path / 'bag', records)
    monkeypatch.setattr(cdr, '_NAME_SECTIONS', [])
    fast = _read(path, True, monkeypatch)
    monkeypatch.setattr(cdr, '_NAME_SECTIONS', [])
    slow = _read(path, False, monkeypatch)
    assert same(fast[0], slow[0]) and len(fast[0]) > 4000
    assert same(fast[1:], slow[1:])


def test_overlapping_chunks_and_foreign_schemas_go_through_anyreader(tmp_path):
    from kew_estimator.io.mcapwriter import McapWriter

    ts_ns = [int((T0 + 0.01 * k) * 1e9) for k in range(400)]
    path = tmp_path / 'x.mcap'
    with path.open('wb') as fh:
        w = McapWriter(fh, chunk_size=2000)
        w.start(profile='ros2', library='test')
        sid = w.register_schema(IMU, 'ros2msg', TS.generate_msgdef(IMU)[0].encode())
        cid = w.register_channel('/kew/iru', 'cdr', sid)
        sid2 = w.register_schema(JS, 'ros2msg', TS.generate_msgdef(JS)[0].encode())
        cid2 = w.register_channel('/kew/valve_cmd', 'cdr', sid2)
        rng = np.random.default_rng(0)
        for k, ns in enumerate(ts_ns[::-1]):                  # written backwards
            w.add_message(cid, ns, bytes(TS.serialize_cdr(_imu(rng, 1), IMU)), ns, k)
            w.add_message(cid2, ns, bytes(TS.serialize_cdr(_joint_state(rng, 0), JS)), ns, k)
        w.finish()
    with InputBag(path) as bag:
        assert len(list(bag.events())) == 800
    # definitions unlike ROS 2 Jazzy's are decoded by the type store, not by hand
    text = TS.generate_msgdef(IMU)[0]
    same_def, foreign = get_typestore(Stores.EMPTY), get_typestore(Stores.EMPTY)
    same_def.register(get_types_from_msg(text, IMU))
    foreign.register(get_types_from_msg(text.replace('float64[9] orientation_covariance',
                                                     'float32[9] orientation_covariance'), IMU))
    assert InputBag._standard_layout(None, same_def)
    assert not InputBag._standard_layout(None, foreign)
