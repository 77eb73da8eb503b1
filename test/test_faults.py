# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Fault injection: the shipped case-2 flight with telemetry faults, live over DDS and offline.

The faulted flight has a 200-ms IRU gap, a burst of duplicated samples, samples swapped
within the reorder window and samples delayed beyond it. Live, it is played into the
node by ``kew-estimator play``, which is killed with SIGKILL mid-flight and restarted
on the rest of the flight (overlapping what was already sent). The node must survive,
count each fault in ``/diagnostics`` and end within 15 % of the truth. Offline, the same
bag is reduced with the same counts; a truncated bag gives incomplete but valid outputs;
a reduction killed with SIGKILL leaves the previous outputs intact.
"""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Optional

import pytest

from test_node import (kew_cmd, latest_status, NodeProcess, Probe,  # noqa: F401
                       ros_env, TIMEOUT, write_params)

REPO = Path(__file__).resolve().parents[1]
CASE = REPO / 'bags' / 'case2'
TRUTH = REPO / 'bags' / 'case2.truth.json'
PARAMETERS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')
NS = 1_000_000_000
#: fault windows, s after the first IRU stamp
GAP = (1.5, 1.7)          # IRU samples dropped: a 0.21-s gap
DUPLICATES = (2.0, 2.1)   # every sample sent three times
SWAPPED = (2.5, 3.0)      # neighbours swapped in arrival (within the 50-ms window)
DELAYED = (3.2, 3.25)     # arrive 150 ms late (beyond the window)
KILL_AFTER = 4.5          # the player is killed once the node has this much


def case_messages() -> list[tuple[int, str, bytes, int]]:
    """``(log ns, topic, CDR bytes, stamp ns)`` of bags/case2 in log order."""
    from rosbags.highlevel import AnyReader

    from kew_estimator.io.bagio import decode_imu_cdr, decode_joint_state_cdr

    if not CASE.exists():
        pytest.skip('bags/case2 not shipped')
    out = []
    with AnyReader([CASE]) as reader:
        for conn, log_ns, raw in reader.messages():
            raw = bytes(raw)
            dec = decode_imu_cdr(raw) if conn.topic == '/kew/iru' else \
                decode_joint_state_cdr(raw)
            out.append((log_ns, conn.topic, raw, int(round(dec[0] * NS))))
    return out


def faulted(msgs: list[tuple[int, str, bytes, int]]) -> tuple[list, dict[str, int]]:
    """Inject the faults; return the messages in the new arrival order and their counts."""
    t0 = min(s for _, topic, _, s in msgs if topic == '/kew/iru')

    def within(stamp: int, span: tuple[float, float]) -> bool:
        return t0 + span[0] * NS < stamp <= t0 + span[1] * NS

    out: list = []
    counts = {'dropped': 0, 'duplicates': 0, 'swapped': 0, 'delayed': 0}
    swap_next = False
    for log, topic, raw, stamp in msgs:
        if topic == '/kew/iru':
            if within(stamp, GAP):
                counts['dropped'] += 1
                continue
            if within(stamp, DUPLICATES):
                for k in (1, 2):
                    out.append((log + 1000 * k, topic, raw, stamp))
                    counts['duplicates'] += 1
            if within(stamp, SWAPPED):
                # the odd sample of each pair arrives 15 ms late: after its successor
                if swap_next:
                    log += 15_000_000
                    counts['swapped'] += 1
                swap_next = not swap_next
            if within(stamp, DELAYED):
                log += 150_000_000
                counts['delayed'] += 1
        out.append((log, topic, raw, stamp))
    out.sort(key=lambda m: m[0])
    return out, counts


def write_raw_bag(path: Path, msgs: list) -> Path:
    """Write ``(log ns, topic, CDR bytes, stamp)`` messages to a rosbag2 mcap directory."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {'/kew/iru': 'sensor_msgs/msg/Imu', '/kew/valve_cmd': 'sensor_msgs/msg/JointState'}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {t: writer.add_connection(t, n, typestore=store) for t, n in types.items()}
        for log, topic, raw, _ in msgs:
            writer.write(conns[topic], log, raw)
    return path


def truth() -> dict[str, float]:
    """True parameters of case 2."""
    return {k: float(v) for k, v in json.loads(TRUTH.read_text())['states'].items()
            if k in PARAMETERS}


def within_15_percent(values: dict[str, float]) -> dict[str, float]:
    """Relative errors, asserted within 15 %."""
    rel = {k: (values[k] - v) / v for k, v in truth().items()}
    assert all(abs(e) <= 0.15 for e in rel.values()), rel
    return rel


@pytest.mark.slow
@pytest.mark.dds
def test_faulted_flight_live_with_publisher_killed(tmp_path: Path, domain: int  # noqa: F811
                                                   ) -> None:
    """The node survives a faulted flight and a killed player, counts every fault."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu

    msgs, counts = faulted(case_messages())
    t0 = min(m[3] for m in msgs if m[1] == '/kew/iru')
    params = write_params(tmp_path / 'p.yaml', node={'input_timeout': 1.0,
                                                     'iru_reliable': True})
    env = ros_env(domain)
    node = NodeProcess(params, env, tmp_path / 'node.log')
    probe: Optional[Probe] = None
    players: list[subprocess.Popen] = []

    def play(bag: Path) -> subprocess.Popen:
        proc = subprocess.Popen(kew_cmd() + ['play', str(bag), '--wait-subscribers', '1',
                                             '--wait-timeout', str(TIMEOUT), '--quiet'],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                cwd=str(REPO))
        players.append(proc)
        return proc

    try:
        probe = Probe(domain)
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        seen = probe.subscribe('/kew/iru', Imu)
        assert probe.spin_until(lambda: probe.node.count_publishers('/kew/estimate/cg') > 0
                                and len(diags) > 0), node.output()
        first = play(write_raw_bag(tmp_path / 'all', msgs))

        def stamp_ns(m: Any) -> int:
            return m.header.stamp.sec * NS + m.header.stamp.nanosec

        assert probe.spin_until(lambda: seen and max(map(stamp_ns, seen))
                                > t0 + KILL_AFTER * NS, timeout=TIMEOUT + 30), node.output()
        first.kill()   # SIGKILL: no goodbye to DDS, messages in flight may be lost
        first.wait(timeout=TIMEOUT)
        last = max(map(stamp_ns, seen))
        # the player is gone longer than the node's input timeout: an outage, which with
        # both topics quiet together reads as the end of the inputs (OK, issue 21)
        n = len(diags)

        def ended() -> bool:
            lvl, vals = latest_status(diags, 'kew_estimator: inputs')
            return lvl == b'\x00' and float(vals['iru_age_s']) > 1.0

        assert probe.spin_until(lambda: len(diags) >= n + 2 and ended()), node.output()
        # restarted on the rest of the flight, 100 ms before what the node last had
        rest = [m for m in msgs if m[3] > last - NS // 10]
        second = play(write_raw_bag(tmp_path / 'rest', rest))
        # keep the probe's reader spinning while the player runs (a reliable reader that
        # is not read can hold the writer up)
        assert probe.spin_until(lambda: second.poll() is not None, timeout=TIMEOUT + 30)
        out = second.communicate(timeout=TIMEOUT)[0]
        assert second.returncode == 0, out
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2), node.output()
        _, vals = latest_status(diags, 'kew_estimator: filter')
        assert node.proc.poll() is None, node.output()
    finally:
        for proc in players:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if probe is not None:
            probe.close()
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()
    assert 'Traceback' not in node.output()

    print('live:', {k: vals.get(k) for k in (
        'samples_processed', 'rejected_duplicate', 'rejected_out_of_order', 'late_iru',
        'reordered', 'iru_gaps', 'iru_longest_gap_s', 'iru_outages', 'resets',
        'iru_received', 'clock_jumps', 'reorder_held', 'restarts_by_guard')})
    # 999 samples sent, minus the gap; a kill loses at most what was in flight
    assert 900 <= int(vals['samples_processed']) <= 1000 - counts['dropped']
    assert int(vals['rejected_duplicate']) >= counts['duplicates']
    # the delayed samples arrive after the window: late, and the core's out_of_order
    assert int(vals['late_iru']) >= counts['delayed']
    assert int(vals['rejected_out_of_order']) >= counts['delayed']
    assert int(vals['reordered']) >= counts['swapped']
    assert int(vals['iru_gaps']) >= 1
    assert float(vals['iru_longest_gap_s']) >= 0.2
    assert int(vals['iru_outages']) >= 1
    assert vals['resets'] == '0'   # a 0.2-s gap is coasted through, not a reset
    rel = within_15_percent({k: float(vals[k]) for k in PARAMETERS})
    print('live relative errors:', {k: f'{100 * e:+.1f} %' for k, e in rel.items()})


def _reduce(bag: Path, out: Path, params: Path = REPO / 'config' / 'reference.yaml'
            ) -> subprocess.CompletedProcess:
    return subprocess.run(kew_cmd() + ['reduce', str(bag), '--params', str(params), '--out',
                                       str(out), '--quiet', '--no-progress'],
                          capture_output=True, text=True, timeout=600, cwd=str(REPO))


def test_faulted_flight_offline_counts_the_same_faults(tmp_path: Path) -> None:
    """The reducer on the faulted bag: same faults counted, same accuracy."""
    msgs, counts = faulted(case_messages())
    bag = write_raw_bag(tmp_path / 'faulted', msgs)
    proc = _reduce(bag, tmp_path / 'out')
    assert proc.returncode == 0, proc.stderr
    summ = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summ['samples']['processed'] == 1000 - counts['dropped']
    # the offline window is 1 s, so the delayed samples are put back in order
    assert summ['rejected_by_reason'] == {'duplicate': counts['duplicates']}
    assert summ['input']['reordered'] >= counts['swapped'] + counts['delayed']
    assert summ['input']['gaps'] == 1 and summ['input']['longest_gap_s'] >= 0.2
    assert summ['resets']['count'] == 0
    within_15_percent(summ['final'])
    diag = summ['diagnostics']['values']
    assert diag['rejected_duplicate'] == str(counts['duplicates'])
    assert diag['iru_gaps'] == '1'


def test_truncated_bag_reduces_what_is_readable(tmp_path: Path) -> None:
    """A 60-s bag cut at 60 %, real core: exit 4, one line, outputs marked incomplete."""
    from test_bagio import make_bag

    bag = make_bag(tmp_path, seconds=60.0)
    f = next(bag.glob('*.mcap'))
    data = f.read_bytes()
    f.write_bytes(data[:len(data) * 6 // 10])
    proc = _reduce(bag, tmp_path / 'out')
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 4 and len(err) == 1, proc.stderr
    assert err[0].startswith('kew-estimator reduce: ') and 'incomplete' in err[0]
    summ = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summ['complete'] is False and 'truncated' in summ['failure']
    assert 1000 < summ['samples']['processed'] < 6000
    assert all(v == v for v in summ['final'].values())   # finite estimates
    rows = (tmp_path / 'out' / 'estimates.csv').read_text().splitlines()
    assert len(rows) == summ['samples']['processed'] + 1


def test_bag_cut_inside_its_only_chunk_is_truncated_not_missing_a_topic(tmp_path: Path
                                                                        ) -> None:
    """bags/case2 is one mcap chunk: cut, nothing is readable; say truncated, exit 4."""
    import shutil

    if not CASE.exists():
        pytest.skip('bags/case2 not shipped')
    bag = tmp_path / 'cut'
    shutil.copytree(CASE, bag)
    f = bag / 'case2.mcap'
    data = f.read_bytes()
    f.write_bytes(data[:len(data) * 6 // 10])
    proc = _reduce(bag, tmp_path / 'out')
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 4 and len(err) == 1, proc.stderr
    assert 'truncated or corrupt' in err[0] and 'missing input topic' not in err[0]
    assert not (tmp_path / 'out' / 'summary.json').exists()


@pytest.mark.slow
def test_kill_9_during_reduce_keeps_previous_outputs(tmp_path: Path) -> None:
    """SIGKILL in the middle of a reduction: the previous outputs are byte for byte intact."""
    from test_bagio import make_bag

    (tmp_path / 'small').mkdir()
    small = make_bag(tmp_path / 'small', seconds=1.0)
    out = tmp_path / 'out'
    assert _reduce(small, out).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    (tmp_path / 'long').mkdir()
    long_bag = make_bag(tmp_path / 'long', seconds=120.0)
    proc = subprocess.Popen(kew_cmd() + ['reduce', str(long_bag), '--params',
                                         str(REPO / 'config' / 'reference.yaml'), '--out',
                                         str(out), '--quiet', '--no-progress'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(REPO))
    try:
        # kill once it is streaming into its temporary files
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline and proc.poll() is None:
            tmps = list(tmp_path.glob('.out.*.partial/.estimates.csv.*.tmp'))
            if tmps and tmps[0].stat().st_size > 200_000:
                break
            time.sleep(0.05)
        assert proc.poll() is None, 'the reduction ended before it could be killed'
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before          # and no temporary file in the folder
