# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Edges that once ended a reduction with a traceback: stamps before 1970, a full disk."""
from __future__ import annotations

import errno
import json
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

import kew_estimator as kew
from helpers import python_env
from kew_estimator.io import writers

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'
TS = get_typestore(Stores.ROS2_JAZZY)


def _shifted_bag(src: Path, dst: Path, shift_ns: int) -> None:
    """``src`` with every header stamp moved by ``-shift_ns`` (log times kept)."""
    with AnyReader([src], default_typestore=TS) as r, \
            Writer(dst, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=TS)
                 for c in r.connections}
        for c, t, raw in r.messages():
            msg = r.deserialize(raw, c.msgtype)
            ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec - shift_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
            w.write(conns[c.topic], t, TS.serialize_cdr(msg, c.msgtype))


def test_stamps_before_1970_reduce_to_the_same_estimates(tmp_path):
    """Legal in builtin_interfaces/Time; the MCAP log times (unsigned) are clamped at 0."""
    bag = tmp_path / 'neg'
    _shifted_bag(ROOT / 'bags' / 'case1', bag, 1_800_000_000 * 10**9)
    params = kew.load_params(CONFIG)
    neg = kew.reduce_bag(bag, params, tmp_path / 'neg_out')
    ref = kew.reduce_bag(ROOT / 'bags' / 'case1', params, tmp_path / 'ref_out')
    assert neg.final == ref.final and neg.sigma == ref.sigma
    assert neg.data['t_end'] < 0.0
    with AnyReader([tmp_path / 'neg_out' / 'estimates.mcap'], default_typestore=TS) as r:
        conns = [c for c in r.connections if c.topic == '/kew/estimate/cg']
        conn, log_time, raw = next(r.messages(connections=conns))
        msg = r.deserialize(raw, conn.msgtype)
    assert log_time == 0 and msg.header.stamp.sec < 0


def test_a_full_disk_is_one_line_and_leaves_the_previous_outputs(tmp_path, monkeypatch):
    params = kew.load_params(CONFIG)
    out = tmp_path / 'out'
    kew.reduce_bag(ROOT / 'bags' / 'case1', params, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_finish = writers.AtomicFile.finish

    def full(self: writers.AtomicFile) -> None:
        raise OSError(errno.ENOSPC, 'No space left on device')

    monkeypatch.setattr(writers.AtomicFile, 'finish', full)
    with pytest.raises(writers.OutputError) as info:
        kew.reduce_bag(ROOT / 'bags' / 'case1', params, out)
    monkeypatch.setattr(writers.AtomicFile, 'finish', real_finish)
    assert 'No space left' in str(info.value) and '\n' not in str(info.value)
    assert info.value.__context__ is None or not isinstance(info.value.__context__,
                                                             writers.OutputError)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.out.')]


def test_a_full_disk_from_the_command_line_is_one_line(tmp_path):
    """Through the program: exit 1 and one line on stderr, no traceback."""
    script = (
        'import errno, sys\n'
        'from kew_estimator.io import writers\n'
        'def full(self):\n'
        '    raise OSError(errno.ENOSPC, "No space left on device")\n'
        'writers.AtomicFile.finish = full\n'
        'from kew_estimator.apps.cli import main\n'
        'sys.exit(main(sys.argv[1:]))\n')
    proc = subprocess.run([sys.executable, '-c', script, 'reduce', str(ROOT / 'bags' / 'case1'),
                           '--params', str(CONFIG), '--out', str(tmp_path / 'o'), '--quiet',
                           '--no-progress'], capture_output=True, text=True,
                          env=python_env(), timeout=300)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'No space left' in lines[0], proc.stderr
    assert not json.dumps(lines).count('Traceback')


def _copy_bag(src: Path, dst: Path, repeat_iru: int = 1, squeeze: bool = False) -> None:
    """``src`` with each IRU message written ``repeat_iru`` times, or every other one
    stamped a quarter period after the one before it (``squeeze``)."""
    with AnyReader([src], default_typestore=TS) as r, \
            Writer(dst, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=TS)
                 for c in r.connections}
        k = 0
        for c, t, raw in r.messages():
            if c.topic != '/kew/iru':
                w.write(conns[c.topic], t, raw)
                continue
            k += 1
            if squeeze and k % 2 == 0:
                msg = r.deserialize(raw, c.msgtype)
                ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec - 7_500_000
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
                raw = TS.serialize_cdr(msg, c.msgtype)
            for _ in range(repeat_iru):
                w.write(conns[c.topic], t, raw)


def test_a_flight_mostly_rejected_warns_in_the_summary_and_on_stderr(tmp_path):
    bag = tmp_path / 'dups'
    _copy_bag(ROOT / 'bags' / 'case1', bag, repeat_iru=10)
    proc = subprocess.run([sys.executable, '-m', 'kew_estimator.apps.reduce', str(bag),
                           '--params', str(CONFIG), '--out', str(tmp_path / 'o'), '--quiet',
                           '--no-progress'], capture_output=True, text=True,
                          env=python_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    processed = summary['samples']['processed']
    assert summary['rejected_by_reason']['duplicate'] == 9 * processed
    (warning,) = summary['warnings']
    assert f'{9 * processed} of {10 * processed} IRU samples were rejected' in warning
    assert 'duplicate' in warning
    assert proc.stderr.strip() == f'kew-estimator reduce: warning: {warning}'
    ok = kew.reduce_bag(ROOT / 'bags' / 'case1', kew.load_params(CONFIG), tmp_path / 'ok')
    assert ok.data['warnings'] == []


def test_in_order_samples_closer_than_half_a_period_are_overlaps(tmp_path):
    """Counted as what they are, not as out of order."""
    bag = tmp_path / 'squeezed'
    _copy_bag(ROOT / 'bags' / 'case1', bag, squeeze=True)
    summary = kew.reduce_bag(bag, kew.load_params(CONFIG), tmp_path / 'o')
    reasons = summary.data['rejected_by_reason']
    assert reasons.get('overlap', 0) > 0 and 'out_of_order' not in reasons
