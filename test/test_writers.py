# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Output writers: CSV layout, MCAP readable by rosbags, atomic replacement."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from kew_estimator.core.params import params_from_mapping
from kew_estimator.core.diagnostics import Status
from kew_estimator.core.events import Record
from kew_estimator.io.writers import csv_columns, Outputs

from helpers import python_env
from test_adapters import REFERENCE

PARAMS = params_from_mapping(REFERENCE)
NAMES = PARAMS.state_names


def record(k: int, n: int = len(NAMES)) -> Record:
    t = 1.7e9 + 0.01 * k
    S = np.full((6, 6), np.nan)
    S[:3, :3] = np.eye(3) * 1e-6
    return Record(t=t, stamp=t + 0.002, x=np.full(n, 1e-3 * k), P=np.eye(n) * 1e-6,
                  mode='active', active=np.ones(n, bool), innovation=np.zeros(6), S=S,
                  nis=1.0, nis_dof=3, divert_predicted=np.zeros(3),
                  divert_implied=np.zeros(3), mismatch=0.0, switch_bound=20.0, mass=100.0,
                  inertia=np.array([2.5, 20.0, 20.5]), attitude=np.zeros(3),
                  velocity=np.zeros(3), position=np.zeros(3), thrust=np.zeros(8))


def write(out, rows: int, commit: bool = True) -> Outputs:
    o = Outputs(out, PARAMS, NAMES)
    for k in range(rows):
        o.write_record(record(k))
        if k % 100 == 0:
            o.write_diagnostics([Status(level=0, message='ok')], record(k).t)
    if commit:
        o.commit({'final': {}, 'rows': rows})
    return o


def test_csv_columns_and_rows(tmp_path):
    write(tmp_path, 250)
    with (tmp_path / 'estimates.csv').open(newline='') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 250
    assert list(rows[0]) == csv_columns(NAMES)
    for s in NAMES:
        assert f'sigma_{s}' in rows[0]
    assert float(rows[7]['t']) == record(7).t      # the input clock keeps every digit
    assert float(rows[7]['x_cg']) == pytest.approx(7e-3)
    assert float(rows[7]['sigma_dphi2']) == pytest.approx(1e-3)
    assert rows[0]['mode'] == 'active' and rows[0]['innov_sigma_fx'] == 'nan'


def test_mcap_is_one_ros2_file_readable_by_rosbags(tmp_path):
    write(tmp_path, 250)
    path = tmp_path / 'estimates.mcap'
    assert path.is_file() and path.read_bytes()[:8] == b'\x89MCAP0\r\n'
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        conns = [c for c in r.connections if c.topic == '/kew/estimate/cg']
        first = next(r.messages(connections=conns))
        msg = r.deserialize(first[2], 'geometry_msgs/msg/PointStamped')
    assert counts['/kew/estimate/cg'] == 250 and counts['/diagnostics'] == 3
    assert types['/kew/estimate/misalignment/dvt2'] == 'geometry_msgs/msg/Vector3Stamped'
    assert first[1] == int(round(record(0).t * 1e9))
    assert msg.header.frame_id == 'kew_body'


def test_uncommitted_outputs_leave_previous_ones_intact(tmp_path):
    write(tmp_path, 10)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    o = write(tmp_path, 500, commit=False)
    o.abort()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_kill_mid_reduction_leaves_previous_outputs(tmp_path):
    out = tmp_path / 'out'
    write(out, 10)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    script = textwrap.dedent(f'''
        import os
        from test_writers import write
        o = write({str(out)!r}, 3000, commit=False)
        o._csv_file.fh.flush()
        os.kill(os.getpid(), 9)
    ''')
    for _ in range(3):
        proc = subprocess.run([sys.executable, '-c', script], capture_output=True,
                              env=python_env())
        assert proc.returncode == -9, proc.stderr.decode()
        # the folder holds the previous set, untouched, and nothing else
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # beside it, the staging folder of the last killed run (each run removes those of
    # runs that are gone)
    staged = [p for p in tmp_path.iterdir() if p.name.startswith('.out.')]
    assert len(staged) == 1 and staged[0].name.endswith('.partial')
    # a run that completes removes what the killed ones left, and replaces the set
    write(out, 20)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.out.')]
    assert sorted(p.name for p in out.iterdir()) == sorted(before)
    assert not [p for p in out.iterdir() if p.name.startswith('.')]
    assert (out / 'estimates.csv').read_bytes() != before['estimates.csv']


def test_outputs_are_replaced_as_one_set(tmp_path):
    """A previous run's smoothed.csv and report go with its set; a user's file stays."""
    out = tmp_path / 'out'
    write(out, 10)
    (out / 'smoothed.csv').write_text('t\n1\n')          # of another flight
    (out / 'report').mkdir()
    (out / 'report' / 'cg.png').write_bytes(b'png')
    (out / 'notes.txt').write_text('pilot report')
    write(out, 20)
    assert sorted(p.name for p in out.iterdir()) == ['estimates.csv', 'estimates.mcap',
                                                     'notes.txt', 'summary.json']
    assert (out / 'notes.txt').read_text() == 'pilot report'
    assert len((out / 'estimates.csv').read_text().splitlines()) == 21


def test_summary_json_is_strict(tmp_path):
    o = write(tmp_path, 3, commit=False)
    o.commit({'a': float('nan'), 'b': np.float64(2.0), 'c': np.arange(2)})
    assert json.loads((tmp_path / 'summary.json').read_text()) == {'a': None, 'b': 2.0,
                                                                   'c': [0, 1]}


def test_atomic_file_starts_writing_out_in_consecutive_ranges(tmp_path, monkeypatch):
    """write_back hands each stretch of the file to the system once, in order."""
    from kew_estimator.io import writers

    calls = []
    monkeypatch.setattr(writers, '_SYNC_FILE_RANGE',
                        lambda fd, off, n, flags: calls.append((off, n, flags)) or 0)
    monkeypatch.setattr(writers, 'WRITEBACK_STEP', 1000)
    f = writers.AtomicFile(tmp_path / 'x.bin', binary=True)
    data = bytes(range(256)) * 40
    for k in range(0, len(data), 700):
        f.fh.write(data[k:k + 700])
        f.fh.flush()
        f.write_back()
    f.commit()
    assert (tmp_path / 'x.bin').read_bytes() == data
    assert calls and all(flags == writers._SYNC_WRITE for _, _, flags in calls)
    assert [off for off, _, _ in calls] == [0] + [o + n for o, n, _ in calls[:-1]]
    assert all(n >= 1000 for _, n, _ in calls) and sum(n for _, n, _ in calls) <= len(data)


def test_sync_file_range_is_found_on_linux():
    from kew_estimator.io import writers

    if sys.platform.startswith('linux'):
        assert writers._SYNC_FILE_RANGE is not None


def test_nis_monitor_in_bulk_is_record_by_record():
    """update_many over rows gives update's mean and count, skipped rows included."""
    from types import SimpleNamespace

    from kew_estimator.core.diagnostics import NisMonitor

    rng = np.random.default_rng(3)
    nis = rng.chisquare(3, 500)
    dof = rng.choice([0.0, 3.0, 6.0], 500)
    nis[::37] = np.nan
    nis[5] = np.inf
    one, many = NisMonitor(span=20), NisMonitor(span=20)
    for v, d in zip(nis.tolist(), dof.tolist()):
        one.update(SimpleNamespace(nis=v, nis_dof=int(d)))
    for a, b in ((0, 1), (1, 250), (250, 500)):
        many.update_many(nis[a:b], dof[a:b])
    assert many.count == one.count and many.mean == one.mean and one.count > 300
    assert not many.out_of_band


def test_output_stamps_are_the_input_iru_stamps(tmp_path):
    """A reduction's stamps join exactly on the input IRU stamps (bags/case3)."""
    from decimal import Decimal
    from pathlib import Path

    from kew_estimator.apps import reduce

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / 'out'
    assert reduce.main([str(root / 'bags' / 'case3'), '--params',
                        str(root / 'config' / 'reference.yaml'), '--out', str(out),
                        '--quiet', '--no-progress']) == 0
    offset_ns = round(params_from_mapping(REFERENCE).estimate_time_offset * 1e9)
    assert offset_ns == 0       # the default first-order lag model
    with AnyReader([root / 'bags' / 'case3']) as r:
        conns = [c for c in r.connections if c.topic == '/kew/iru']
        stamps = sorted(r.deserialize(raw, c.msgtype).header.stamp.sec * 10**9
                        + r.deserialize(raw, c.msgtype).header.stamp.nanosec
                        for c, _, raw in r.messages(connections=conns))
    want = [s - offset_ns for s in stamps]
    assert len(want) == 1000
    with AnyReader([out / 'estimates.mcap']) as r:
        for topic in ('/kew/estimate/cg', '/kew/estimate/misalignment/dvt1',
                      '/kew/estimate/state', '/kew/estimate/rates'):
            conns = [c for c in r.connections if c.topic == topic]
            got, logged = [], []
            for c, log_time, raw in r.messages(connections=conns):
                st = r.deserialize(raw, c.msgtype).header.stamp
                got.append(st.sec * 10**9 + st.nanosec)
                logged.append(log_time)
            assert got == want, topic
            assert logged == want, topic
    with (out / 'estimates.csv').open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(Decimal(row['t']) * 10**9) for row in rows] == want
    assert [float(row['t']) for row in rows] == [s / 10**9 for s in want]


def test_fast_serialisers_stay_on_with_a_flight_epoch(tmp_path):
    """The byte templates verify against rosbags when times are seconds from an epoch."""
    out = Outputs(tmp_path, PARAMS, NAMES, epoch_ns=1_765_000_000 * 10**9)
    try:
        assert out.framer.ok and out._diagnostics.ok
    finally:
        out.abort()
