# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Template serialiser and MCAP writer: the same bytes as rosbags and the mcap library."""
from __future__ import annotations

import io
import os
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from kew_estimator.cdrtemplate import cdr_bytes, record_arrays, RecordFramer
from kew_estimator.config import params_from_mapping
from kew_estimator.mcapwriter import frame_message, McapWriter
from kew_estimator.writers import Outputs
from msg_adapters.outputs import EstimateMessages

sys.path.insert(0, os.path.dirname(__file__))
from test_adapters import REFERENCE  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)


def params(**estimate):
    doc = {k: dict(v) for k, v in REFERENCE.items()}
    doc['estimate'].update(estimate)
    return params_from_mapping(doc)


def random_record(rng, n: int, t: float) -> SimpleNamespace:
    P = rng.normal(0.0, 1e-3, (n, n))
    P = P @ P.T
    if rng.random() < 0.2:
        P[rng.integers(n), rng.integers(n)] = -1e-9 if rng.random() < 0.5 else np.nan
    S = np.full((6, 6), np.nan)
    rows = rng.integers(0, 7)
    S[:rows, :rows] = np.diag(rng.uniform(1e-9, 1e-3, rows))
    x = rng.normal(0.0, rng.choice([1e-6, 1e-2, 10.0]), n)
    if rng.random() < 0.1:
        x[rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf, -0.0])
    innov = rng.normal(0.0, 1e-4, 6)
    innov[rows:] = np.nan
    return SimpleNamespace(t=t, x=x, P=P, innovation=innov, S=S)


@pytest.mark.parametrize('estimate', [{}, {'divert_thrusters': [1]},
                                      {'divert_thrusters': [1, 2, 3, 4], 'z_cg': True}])
def test_template_equals_rosbags_byte_for_byte(estimate):
    p = params(**estimate)
    em = EstimateMessages(p, TS.types)
    framer = RecordFramer(em, TS, list(range(3, 3 + len(em.topics()))))
    assert framer.ok
    rng = np.random.default_rng(5)
    n = len(p.state_names)
    seq = 0
    for k in range(500):
        t = float(rng.choice([1.7e9, 2.1e9, 3.0, 0.0])) + float(rng.uniform(0.0, 1e3))
        if k % 50 == 0:
            t = 1.7e9 + 0.9999999999          # nanosec rounds up to the next second
        rec = random_record(rng, n, t)
        ns = int(rng.integers(0, 2**63))
        got = framer.frame(rec, ns, seq, record_arrays(rec) if k % 2 else None)
        assert got == framer.reference(rec, ns, seq), k
        seq += framer.count


def test_template_falls_back_for_another_layout():
    p = params()
    em = EstimateMessages(p, TS.types)
    framer = RecordFramer(em, TS, list(range(1, 1 + len(em.topics()))))
    rng = np.random.default_rng(1)
    n = len(p.state_names)
    rec = random_record(rng, n, 5.0)
    rec.innovation = rec.innovation[:3]            # not the template's size
    assert framer.frame(rec, 1, 2) == framer.reference(rec, 1, 2)
    framer.ok = False
    rec = random_record(rng, n, 5.0)
    assert framer.frame(rec, 1, 2) == framer.reference(rec, 1, 2)


def test_reference_path_is_the_old_serialiser():
    p = params()
    em = EstimateMessages(p, TS.types)
    framer = RecordFramer(em, TS, [1, 2, 3, 4, 5, 6, 7])
    rec = random_record(np.random.default_rng(2), len(p.state_names), 1.7e9 + 0.25)
    block = framer.reference(rec, 10, 20)
    parts = []
    for i, (topic, msg) in enumerate(em.build(rec)):
        data = bytes(TS.serialize_cdr(msg, msg.__msgtype__))
        assert data == cdr_bytes(TS, TS.get_msgdef(msg.__msgtype__), msg)
        parts.append(frame_message(i + 1, 20 + i, 10, 10, data))
    assert block == b''.join(parts)


def _write_both(ops, chunk_size: int, compression: str) -> tuple[bytes, bytes]:
    ref, new = io.BytesIO(), io.BytesIO()
    comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
            'none': CompressionType.NONE}[compression]
    a = Writer(ref, chunk_size=chunk_size, compression=comp)
    b = McapWriter(new, chunk_size=chunk_size, compression=compression)
    for w in (a, b):
        w.start(profile='ros2', library='test')
    for op in ops:
        if op[0] == 'schema':
            assert a.register_schema(*op[1:]) == b.register_schema(*op[1:])
        elif op[0] == 'channel':
            assert a.register_channel(*op[1:]) == b.register_channel(*op[1:])
        elif op[0] == 'message':
            a.add_message(*op[1:])
            b.add_message(*op[1:])
        else:                                   # a framed block
            _, msgs, log_time = op
            block, layout, pos = b'', [], 0
            for cid, seq, data in msgs:
                a.add_message(cid, log_time, data, log_time, seq)
                rec = frame_message(cid, seq, log_time, log_time, data)
                layout.append((cid, pos, pos + len(rec)))
                block += rec
                pos += len(rec)
            b.add_framed(block, layout, log_time)
    a.finish()
    b.finish()
    return ref.getvalue(), new.getvalue()


@pytest.mark.parametrize('chunk_size,compression', [(1 << 20, 'zstd'), (700, 'zstd'),
                                                    (300, 'none'), (2000, 'lz4')])
def test_mcap_writer_writes_the_mcap_librarys_bytes(chunk_size, compression):
    if compression == 'lz4':
        pytest.importorskip('lz4')
    rng = np.random.default_rng(3)
    ops: list = [('schema', 'a/msg/A', 'ros2msg', b'float64 x'),
                 ('schema', 'b/msg/B', 'ros2msg', b'string s')]
    ops += [('channel', f'/t{i}', 'cdr', 1 + i % 2, {'k': str(i)}) for i in range(4)]
    seq = 0
    t = 10**18
    for k in range(400):
        t += int(rng.integers(-10**6, 10**7))        # not always increasing
        if rng.random() < 0.3:
            ops.append(('message', int(rng.integers(1, 5)), t,
                        rng.bytes(int(rng.integers(0, 200))), t + 5, seq))
            seq += 1
        else:
            msgs = [(cid, seq + i, rng.bytes(int(rng.integers(0, 120))))
                    for i, cid in enumerate(rng.permutation([1, 2, 3])[:rng.integers(1, 4)])]
            seq += len(msgs)
            ops.append(('framed', msgs, t))
        if k == 200:
            ops.append(('channel', '/late', 'cdr', 2, {}))
    ref, new = _write_both(ops, chunk_size, compression)
    assert new == ref


def test_mcap_writer_without_messages():
    ref, new = _write_both([('schema', 'a/msg/A', 'ros2msg', b'x'),
                            ('channel', '/a', 'cdr', 1, {})], 1 << 20, 'zstd')
    assert new == ref


def test_outputs_mcap_equals_the_generic_path(tmp_path):
    """The whole estimates.mcap as written before the template and the fast writer."""
    p = params()
    rng = np.random.default_rng(4)
    recs = [random_record(rng, len(p.state_names), 1.7e9 + 0.01 * k) for k in range(1500)]
    o = Outputs(tmp_path / 'a', p, p.state_names)
    assert o.framer.ok
    for r in recs:
        ns = int(round(r.t * 1e9))
        o.mcap.write_framed(o.framer.frame(r, ns, o.mcap.seq), o.framer.layout, o._topics, ns)
    o.mcap.finish()
    o._mcap_file.finish()
    fast = o._mcap_file.tmp.read_bytes()
    o.abort()
    ref = io.BytesIO()
    w = Writer(ref, compression=CompressionType.ZSTD, chunk_size=1 << 20)
    from kew_estimator import __version__
    w.start(profile='ros2', library=f'kew_estimator {__version__}')
    cids = {}
    for topic, typename in [*o.messages.topics(), ('/diagnostics',
                                                   'diagnostic_msgs/msg/DiagnosticArray')]:
        if typename not in cids:
            text = TS.generate_msgdef(typename, ros_version=2)[0]
            cids[typename] = w.register_schema(name=typename, encoding='ros2msg',
                                               data=text.encode())
        w.register_channel(topic=topic, message_encoding='cdr', schema_id=cids[typename],
                           metadata={'offered_qos_profiles': ''})
    seq = 0
    for r in recs:
        ns = int(round(r.t * 1e9))
        for i, (topic, msg) in enumerate(o.messages.build(r)):
            w.add_message(i + 1, log_time=ns, publish_time=ns, sequence=seq,
                          data=bytes(TS.serialize_cdr(msg, msg.__msgtype__)))
            seq += 1
    w.finish()
    assert fast == ref.getvalue()
    path = tmp_path / 'x.mcap'
    path.write_bytes(fast)
    with AnyReader([path], default_typestore=TS) as r:
        assert sum(c.msgcount for c in r.connections) == 1500 * len(o._topics)


def test_csv_row_format_is_unchanged(tmp_path):
    """t and stamp with every digit (repr), the rest with 12 significant digits."""
    from kew_estimator.writers import CsvWriter
    from test_writers import record

    rec = record(7)
    rec.x[2] = np.nan
    rec.P[1, 1] = -1.0
    buf = io.StringIO()
    p = params()
    w = CsvWriter(buf, p.state_names)
    w.write(rec)
    with np.errstate(invalid='ignore'):
        sig = np.sqrt(np.diagonal(rec.P)).tolist()
        ssig = np.sqrt(np.diagonal(rec.S)).tolist()
    nums = [*rec.x.tolist(), *sig, rec.nis]
    tail = [*rec.innovation.tolist(), *ssig, rec.mass, *rec.inertia.tolist(),
            *rec.attitude.tolist(), *rec.velocity.tolist(), *rec.position.tolist(),
            *rec.divert_predicted.tolist(), *rec.divert_implied.tolist(), rec.mismatch,
            rec.switch_bound, *rec.thrust.tolist()]
    want = ','.join([repr(rec.t), repr(rec.stamp), rec.mode, *('%.12g' % v for v in nums),
                     str(rec.nis_dof), *('%.12g' % v for v in tail)]) + '\n'
    assert buf.getvalue().splitlines(keepends=True)[1] == want
