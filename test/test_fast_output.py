# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Template serialiser and MCAP writer: the same bytes as rosbags and the mcap library."""
from __future__ import annotations

import io
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from kew_estimator.io.cdrtemplate import cdr_bytes, record_arrays, RecordFramer
from kew_estimator.core.params import params_from_mapping
from kew_estimator.io.mcapwriter import frame_message, McapWriter
from kew_estimator.io.writers import Outputs
from msg_adapters.outputs import EstimateMessages

from test_adapters import REFERENCE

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


@pytest.fixture(autouse=True)
def _lz4_as_ours(monkeypatch):
    """The mcap library's writer compresses lz4 chunks with the settings ours uses."""
    lz4_frame = pytest.importorskip('lz4.frame')
    from kew_estimator.io.mcapwriter import LZ4_OPTIONS

    real = lz4_frame.compress
    monkeypatch.setattr(lz4_frame, 'compress', lambda data, **kw: real(data, **{
        **LZ4_OPTIONS, **kw}))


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


@pytest.mark.parametrize('chunk_size', [1 << 20, 900, 150])
def test_mcap_writer_framed_batches_write_the_mcap_librarys_bytes(chunk_size):
    """add_framed_many, with a channel that has two records per block, as one by one."""
    rng = np.random.default_rng(7)
    ref, new = io.BytesIO(), io.BytesIO()
    a = Writer(ref, chunk_size=chunk_size, compression=CompressionType.NONE)
    b = McapWriter(new, chunk_size=chunk_size, compression='none')
    for w in (a, b):
        w.start(profile='ros2', library='test')
        assert w.register_schema('a/msg/A', 'ros2msg', b'float64 x') == 1
        for i in range(3):
            assert w.register_channel(f'/t{i}', 'cdr', 1, {}) == i + 1
    sizes = [(1, 24), (3, 40), (1, 8), (2, 0)]      # channel 1 twice in every block
    seq, t = 0, 10**18
    for _ in range(8):
        blocks, log_times = [], []
        for _ in range(int(rng.integers(1, 12))):
            t += int(rng.integers(0, 10**7))
            block, layout = b'', []
            for cid, size in sizes:
                data = rng.bytes(size)
                a.add_message(cid, t, data, t, seq)
                rec = frame_message(cid, seq, t, t, data)
                layout.append((cid, len(block), len(block) + len(rec)))
                block += rec
                seq += 1
            blocks.append(np.frombuffer(block, np.uint8))
            log_times.append(t)
        b.add_framed_many(np.stack(blocks), layout, np.array(log_times, dtype=np.int64))
    a.finish()
    b.finish()
    assert new.getvalue() == ref.getvalue()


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
    w = Writer(ref, compression=CompressionType.LZ4, chunk_size=1 << 20)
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


def _csv_expected_row(rec) -> list:
    with np.errstate(invalid='ignore'):
        sig = np.sqrt(np.diagonal(rec.P)).tolist()
        ssig = np.sqrt(np.diagonal(rec.S)).tolist()
    nums = [*rec.x.tolist(), *sig, rec.nis]
    tail = [*rec.innovation.tolist(), *ssig, rec.mass, *rec.inertia.tolist(),
            *rec.attitude.tolist(), *rec.velocity.tolist(), *rec.position.tolist(),
            *rec.divert_predicted.tolist(), *rec.divert_implied.tolist(), rec.mismatch,
            rec.switch_bound, *rec.thrust.tolist()]
    return [rec.t, rec.stamp, rec.mode, *nums, rec.nis_dof, *tail]


def _same_number(text: str, value: float) -> bool:
    """The text reads back as exactly ``value`` (NaN as nan, signed zeros kept)."""
    if value != value:
        return text == 'nan'
    got = float(text)
    return got == value and np.signbit(got) == np.signbit(value)


def test_csv_row_format(tmp_path):
    """Every number reads back as the same double; t and stamp as their stamps' decimals."""
    from msg_adapters.stamps import ns_text, sec_to_ns
    from kew_estimator.io.writers import CsvWriter
    from test_writers import record

    rec = record(7)
    rec.x[2] = np.nan
    rec.x[3] = np.inf
    rec.x[4] = -np.inf
    rec.x[5] = -0.0
    rec.x[6] = 1.0 / 3.0
    rec.P[1, 1] = -1.0
    rec.thrust[:] = [1e-300, 5e-324, 1.7976931348623157e308, 1e16, 1e-7, 123456.789, 0.1, 2.0]
    buf = io.StringIO()
    p = params()
    w = CsvWriter(buf, p.state_names)
    w.write(rec)
    line = buf.getvalue().splitlines(keepends=True)[1]
    assert line.endswith('\n')
    toks = line[:-1].split(',')
    want = _csv_expected_row(rec)
    assert len(toks) == len(want) == len(w.columns)
    assert toks[0] == ns_text(sec_to_ns(rec.t)) and toks[1] == ns_text(sec_to_ns(rec.stamp))
    assert toks[2] == 'active'
    # on a flight epoch the times are seconds from it, the text the same stamps
    buf2 = io.StringIO()
    e = 1_700_000_000 * 10**9
    rec.t, rec.stamp = sec_to_ns(rec.t) / 1e9 - 1.7e9, sec_to_ns(rec.stamp) / 1e9 - 1.7e9
    CsvWriter(buf2, p.state_names, epoch_ns=e).write(rec)
    toks2 = buf2.getvalue().splitlines()[1].split(',')
    assert toks2[:2] == toks[:2] and toks2[2:] == toks[2:]
    dof = w.columns.index('nis_dof')
    assert toks[dof] == '3'
    for j, (tok, val) in enumerate(zip(toks, want)):
        if j not in (0, 1, 2, dof):
            assert _same_number(tok, float(val)), (w.columns[j], tok, val)
    names = p.state_names
    assert toks[w.columns.index(names[3])] == 'inf'
    assert toks[w.columns.index(names[4])] == '-inf'
    assert toks[w.columns.index(names[5])] == '-0.0'
    assert toks[w.columns.index(f'sigma_{names[1]}')] == 'nan'


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1,
                max_size=40), st.integers(1, 4), st.data())
def test_csv_lines_read_back_as_the_same_doubles(vals, rows, data):
    from kew_estimator.io.csvtext import csv_lines

    M = np.resize(np.array(vals, dtype=np.float64), (rows, len(vals)))
    M[rows - 1] = M[rows - 1][::-1]
    m = M.shape[1]
    at = data.draw(st.integers(-1, m))
    integer = data.draw(st.integers(-1, m - 1))
    if integer >= 0:
        M[:, integer] = data.draw(st.integers(0, 6))
    texts = [b'active', b'off', b'x']
    codes = data.draw(st.lists(st.integers(0, 2), min_size=rows, max_size=rows))
    out = csv_lines(M, integer=integer, text_at=at, texts=texts, codes=codes)
    view = csv_lines(M, integer=integer, text_at=at, texts=texts, codes=codes, as_array=True)
    assert view.dtype == np.uint8 and view.tobytes() == out
    lines = out.decode('ascii').split('\n')
    assert lines[-1] == '' and len(lines) == rows + 1
    for i, (line, row) in enumerate(zip(lines, M.tolist())):
        toks = line.split(',')
        if at >= 0:
            assert toks.pop(at) == texts[codes[i]].decode()
        assert len(toks) == len(row)
        for j, (tok, v) in enumerate(zip(toks, row)):
            assert _same_number(tok, v), (tok, v)
            if j == integer:
                assert tok == str(int(v))


def test_csv_lines_random_bit_patterns():
    from kew_estimator.io.csvtext import csv_lines

    rng = np.random.default_rng(11)
    M = rng.integers(0, 2**63, (200, 50), dtype=np.int64).view(np.float64)
    M[::7] = np.negative(M[::7])
    lines = csv_lines(M).decode().splitlines()
    for line, row in zip(lines, M.tolist()):
        assert all(_same_number(t, v) for t, v in zip(line.split(','), row))


def test_csv_lines_without_compilation_are_the_same_bytes(tmp_path):
    """The plain-Python pass (KEW_NO_JIT, or no numba) writes what the compiled one does."""
    from kew_estimator.io.csvtext import csv_lines

    rng = np.random.default_rng(2)
    M = rng.normal(0.0, 1e-3, (300, 30))
    M[::17, 3] = np.nan
    M[5, 0], M[6, 29], M[:, 9] = np.inf, -np.inf, rng.integers(0, 7, 300)
    codes = rng.integers(0, 3, 300)
    np.save(tmp_path / 'M.npy', M)
    np.save(tmp_path / 'codes.npy', codes)
    code = ('import sys, numpy as np; from kew_estimator.io.csvtext import csv_lines; '
            f'M = np.load({str(tmp_path / "M.npy")!r}); '
            f'c = np.load({str(tmp_path / "codes.npy")!r}); '
            "sys.stdout.buffer.write(csv_lines(M, integer=9, text_at=2, "
            "texts=[b'active', b'frozen', b'off'], codes=c))")
    env = dict(os.environ, KEW_NO_JIT='1')
    plain = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                           check=True, timeout=300).stdout
    assert plain == csv_lines(M, integer=9, text_at=2, texts=[b'active', b'frozen', b'off'],
                              codes=codes)


def test_csv_lines_refuses_what_it_cannot_write():
    from kew_estimator.io.csvtext import csv_lines

    M = np.zeros((2, 3))
    assert csv_lines(np.zeros((0, 3))) == b''
    for kw in ({'integer': 3}, {'text_at': 4, 'texts': [b'a'], 'codes': [0, 0]},
               {'text_at': 1, 'texts': [b'a,b'], 'codes': [0, 0]},
               {'text_at': 1, 'texts': [b'a'], 'codes': [0, 1]},
               {'text_at': 1, 'texts': [b'a'], 'codes': [0]}):
        with pytest.raises(ValueError):
            csv_lines(M, **kw)
    with pytest.raises(ValueError):
        csv_lines(np.zeros((2, 0)))


def _full_record(rng, n: int, t: float, mode: str = 'active'):
    from kew_estimator.core.events import Record

    base = random_record(rng, n, t)
    return Record(t=t, stamp=t + 0.002, x=base.x, P=base.P, mode=mode,
                  active=np.ones(n, bool), innovation=base.innovation, S=base.S,
                  nis=float(rng.chisquare(3)), nis_dof=int(rng.integers(0, 7)),
                  divert_predicted=rng.normal(0, 1, 3), divert_implied=rng.normal(0, 1, 3),
                  mismatch=float(rng.random()), switch_bound=20.0,
                  mass=100.0 - float(rng.random()), inertia=rng.uniform(1, 30, 3),
                  attitude=rng.normal(0, 1e-3, 3), velocity=rng.normal(0, 1e-2, 3),
                  position=rng.normal(0, 1e-2, 3), thrust=rng.uniform(0, 1557, 8))


@pytest.mark.parametrize('chunk_size', [1 << 20, 5000, 3000])
def test_batched_outputs_equal_record_by_record(tmp_path, monkeypatch, chunk_size):
    """Batches, diagnostics between them, odd records and chunk ends: the same bytes."""
    from kew_estimator.io import mcapwriter
    from kew_estimator.core.diagnostics import Status
    from kew_estimator.io.writers import _ns, CsvWriter

    real = mcapwriter.McapWriter.__init__

    def small_chunks(self, stream, **kw):
        kw['chunk_size'] = chunk_size
        real(self, stream, **kw)

    monkeypatch.setattr(mcapwriter.McapWriter, '__init__', small_chunks)
    p = params()
    n = len(p.state_names)
    rng = np.random.default_rng(9)
    recs = []
    for k in range(700):
        t = 1.7e9 + 0.01 * k + (0.9999999999 if k % 97 == 0 else 0.0)
        recs.append(_full_record(rng, n, t, ('active', 'off', 'frozen', 'warming')[k % 4]))
    recs[300].innovation = recs[300].innovation[:3]          # another layout: on its own
    fast = Outputs(tmp_path / 'fast', p, p.state_names)
    slow = Outputs(tmp_path / 'slow', p, p.state_names)
    for k, r in enumerate(recs):
        fast.write_record(r)
        arrays = record_arrays(r)
        slow.csv.write(r, arrays[1], arrays[4])
        ns = _ns(r.t)
        block = slow.framer.frame(r, ns, slow.mcap.seq, arrays)
        slow.mcap.write_framed(block, slow.framer.layout, slow._topics, ns)
        r.x[:] = 0.0                    # the writer keeps numbers, not the record
        if k % 100 == 99 or k in (0, 450, 451):
            for o in (fast, slow):
                o.write_diagnostics([Status(level=0, message='ok')], r.t)
                if k == 450:            # two in a row, with nothing between
                    o.write_diagnostics([Status(level=1, message='again')], r.t)
    for o in (fast, slow):
        o.commit({'rows': len(recs)})
    assert isinstance(slow.csv, CsvWriter)
    for name in ('estimates.csv', 'estimates.mcap'):
        assert (tmp_path / 'fast' / name).read_bytes() == \
            (tmp_path / 'slow' / name).read_bytes(), name


def test_frame_rows_equals_frame(tmp_path):
    p = params(divert_thrusters=[1, 3])
    em = EstimateMessages(p, TS.types)
    framer = RecordFramer(em, TS, list(range(2, 2 + len(em.topics()))))
    assert framer.ok
    rng = np.random.default_rng(12)
    n = len(p.state_names)
    ts = np.array([1.7e9 + 0.9999999999, 0.0, 1e-9, 2.1e9, 1234.5] + [3.0 + k for k in range(40)])
    recs = [random_record(rng, n, float(t)) for t in ts]
    arrays = [record_arrays(r) for r in recs]
    blocks, log_time = framer.frame_rows(ts, np.array([a[0] for a in arrays]),
                                         np.array([a[1] for a in arrays]),
                                         np.array([a[2].reshape(-1) for a in arrays]),
                                         np.array([a[3] for a in arrays]),
                                         np.array([a[4] for a in arrays]), 40)
    from kew_estimator.io.writers import _ns
    for i, r in enumerate(recs):
        assert int(log_time[i]) == _ns(r.t)
        assert blocks[i].tobytes() == framer.frame(r, _ns(r.t), 40 + i * framer.count)
    assert framer.frame_rows(np.array([np.nan]), *(np.zeros((1, m)) for m in
                                                   (n, n, n * n, 6, 6)), 0) is None
    assert framer.frame_rows(np.array([-1.0]), *(np.zeros((1, m)) for m in
                                                 (n, n, n * n, 6, 6)), 0) is None


_text = st.text(max_size=12)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), _text, _text, _text,
                          st.lists(st.tuples(_text, _text), max_size=5)), max_size=4),
       st.floats(0.0, 2.0e9, allow_nan=False))
def test_diagnostics_serialiser_equals_rosbags(statuses, t):
    from kew_estimator.io.cdrtemplate import DiagnosticsSerialiser

    d = DiagnosticsSerialiser(TS)
    assert d.ok
    sts = [SimpleNamespace(level=lvl, name=n, message=m, hardware_id=h, values=v)
           for lvl, n, m, h, v in statuses]
    assert d.serialise(sts, t) == d.reference(sts, t)
    msg = TS.deserialize_cdr(d.serialise(sts, t), 'diagnostic_msgs/msg/DiagnosticArray')
    assert [s.name for s in msg.status] == [s.name for s in sts]


def test_diagnostics_serialiser_falls_back_to_rosbags():
    from kew_estimator.io.cdrtemplate import DiagnosticsSerialiser

    d = DiagnosticsSerialiser(TS)
    bad = [SimpleNamespace(level=7, name='a', message='b', hardware_id='c', values=[])]
    with pytest.raises(IndexError):        # what the generic builder does with it
        d.serialise(bad, 1.0)
    d.ok = False
    good = [SimpleNamespace(level=1, name='a', message='b', hardware_id='c',
                            values=[('k', 'v')])]
    assert d.serialise(good, 2.0) == d.reference(good, 2.0)


def test_the_estimators_own_records_take_the_batch_path():
    """Records of the real (compiled) core fit the batch: nothing falls to the slow path."""
    from kew_estimator.core.estimator import Estimator
    from kew_estimator.sim.flight import SimOptions, simulate
    from kew_estimator.io.writers import RecordBatch
    from helpers import sim_events

    params = params_from_mapping(REFERENCE)
    est = Estimator(params)
    batch = RecordBatch(len(params.state_names))
    added = 0
    for ev in sim_events(simulate(params, SimOptions.for_case('1', duration=0.3, seed=1))):
        rec = est.process(ev)
        if rec is not None:
            assert batch.add(rec)
            added += 1
    assert added > 20 and batch.size == added


def test_record_rows_give_the_files_their_records_give(tmp_path):
    """Rows of the compiled loop, in runs longer than a batch, as the records written."""
    from kew_estimator.core.diagnostics import Status
    from kew_estimator.core.estimator import Estimator, EventEncoder
    from kew_estimator.sim.flight import SimOptions, simulate
    from kew_estimator.io.writers import BATCH_ROWS
    from helpers import sim_events

    p = params_from_mapping(REFERENCE)
    est = Estimator(p)
    events = list(sim_events(simulate(p, SimOptions.for_case('2', duration=8.0, seed=3))))
    arrays = EventEncoder(est).encode(events)
    runs, k = [], 0
    while k < len(events):
        k1, rows, _ = est.run_events(arrays, k)
        if len(rows):
            runs.append(rows.copy())
        if k1 == k:
            est.process(events[k])
            k1 += 1
        k = k1
    rows = np.concatenate(runs)
    assert len(rows) > 700
    fast = Outputs(tmp_path / 'fast', p, p.state_names)
    slow = Outputs(tmp_path / 'slow', p, p.state_names)
    rng = np.random.default_rng(1)
    i = 0
    while i < len(rows):               # pieces of every size, some beyond a batch's room
        j = i + int(rng.integers(1, 2 * BATCH_ROWS))
        fast.write_rows(rows[i:j])
        for row in rows[i:j]:
            slow.write_record(est.layout.record(row))
        i = min(j, len(rows))
        # /diagnostics between pieces: slow writes each record's messages at once, fast
        # holds the diagnostics until its batch is written
        slow.flush()
        for o in (fast, slow):
            o.write_diagnostics([Status(level=0, message=f'{i} rows')],
                                float(rows[i - 1, est.layout.t]))
    for o in (fast, slow):
        o.commit({})
    for name in ('estimates.csv', 'estimates.mcap'):
        assert (tmp_path / 'fast' / name).read_bytes() == \
            (tmp_path / 'slow' / name).read_bytes(), name
    assert fast.rows == slow.rows == len(rows)
