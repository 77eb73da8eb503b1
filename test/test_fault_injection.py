# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Core faults, offline and over DDS (issue 22): the filter is restarted, nothing is lost.

Three faults: the stuck-filter scenario (an ACS valve held open while the IRU is silent
for 10 s, then samples again), a covariance forced non-finite after every step, and a
flood of samples whose every step raises. The last two are injected into the core of the
child process only (``helpers.FAULT_WRAPPER``). Offline, ``kew-estimator reduce`` runs on
a bag written here; live, the node runs in its own process and a probe feeds it. In each
case every IRU sample is processed or counted rejected, the guard's restarts are
reported, and the child's memory stays bounded.
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from helpers import fault_cmd, python_env, rss_mb
from test_node import (diag_values, flight_messages, kew_cmd, REFERENCE, T0,  # noqa: F401
                       write_bag)

FILTER = 'kew_estimator: filter'
SILENCE = 10.0      # s without an IRU sample, acs1 held open
#: faulted steps begin after this many good ones (the filter has started)
AFTER = 100


def stuck_messages(before: float = 2.0, after: float = 2.0) -> list[tuple[int, str, Any]]:
    """A flight, then acs1 commanded open and held through 10 s of IRU silence and beyond."""
    from sensor_msgs.msg import Imu, JointState

    msgs = flight_messages(before)
    t_end = T0 + before

    def stamp(msg: Any, t: float) -> None:
        ns = int(round(t * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)

    n = int(round(after / 0.01))
    for k in range(n + 1):
        t = t_end + (0.0 if k == 0 else SILENCE + 0.01 * k)
        cmd = JointState()
        stamp(cmd, t)
        cmd.name = ['acs1', 'acs2', 'acs3', 'acs4', 'dvt1', 'dvt2', 'dvt3', 'dvt4']
        cmd.position = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        msgs.append((int(round((t + 0.003) * 1e9)), '/kew/valve_cmd', cmd))
        if k == 0:
            continue
        m = Imu()
        stamp(m, t + 0.005)
        m.header.frame_id = 'kew_iru'
        m.orientation_covariance[0] = -1.0
        msgs.append((int(round((t + 0.006) * 1e9)), '/kew/iru', m))
    msgs.sort(key=lambda item: item[0])
    return msgs


def reduce(tmp_path: Path, messages: list, fault: str = '') -> tuple[dict, int, float, str]:
    """Reduce ``messages`` (with core ``fault``); return summary, exit code, peak RSS, output."""
    tmp_path.mkdir(exist_ok=True)
    bag = write_bag(tmp_path / 'bag', messages)
    out = tmp_path / 'out'
    cmd = (fault_cmd() if fault else kew_cmd()) + ['reduce', str(bag), '--params',
                                                   str(REFERENCE), '--out', str(out)]
    env = python_env(KEW_FAULT=fault, KEW_FAULT_AFTER=str(AFTER))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    rss = []
    deadline = time.monotonic() + 120.0
    while proc.poll() is None and time.monotonic() < deadline:
        rss.append(rss_mb(proc.pid))
        time.sleep(0.05)
    if proc.poll() is None:
        proc.kill()
    text = proc.communicate()[0]
    peak = max((r for r in rss if r == r), default=0.0)
    return json.loads((out / 'summary.json').read_text()), proc.returncode, peak, text


def sent_iru(messages: list) -> int:
    return sum(topic == '/kew/iru' for _, topic, _ in messages)


def test_stuck_filter_offline(tmp_path: Path) -> None:
    """acs1 open across 10 s of IRU silence: no core error, the estimates resume."""
    msgs = stuck_messages()
    summary, rc, _, text = reduce(tmp_path, msgs)
    assert rc == 0, text
    assert summary['complete'] and not summary['warnings'], summary['warnings']
    assert 'estimator_error' not in summary['rejected_by_reason']
    samples = summary['samples']
    assert samples['processed'] + samples['rejected'] == sent_iru(msgs)
    assert samples['processed'] >= 0.9 * sent_iru(msgs)
    assert 'gap' in summary['resets']['by_reason']
    assert summary['stamp_end'] >= T0 + 2.0 + SILENCE + 1.9       # estimates resumed
    assert summary['diagnostics']['level'] < 2


@pytest.mark.parametrize('fault, reason', [('nan', 'non_finite_state'),
                                           ('raise', 'repeated_errors')])
def test_core_fault_offline(tmp_path: Path, fault: str, reason: str) -> None:
    """Every faulted step restarts the core or is rejected; the reduction says so."""
    msgs = flight_messages(20.0)
    summary, rc, peak, text = reduce(tmp_path / 'fault', msgs, fault)
    *_, clean_peak, _ = reduce(tmp_path / 'clean', msgs)
    assert rc == 0, text
    samples = summary['samples']
    assert samples['processed'] + samples['rejected'] == sent_iru(msgs)
    resets = summary['resets']['by_reason']
    assert resets.get(reason, 0) >= 10, resets
    assert summary['diagnostics']['values']['restarts_by_guard'] == str(
        summary['resets']['count'])
    assert summary['rejected_by_reason'].get('estimator_error', 0) >= resets[reason]
    if fault == 'raise':
        # nothing after the fault was used: the summary and stderr must say so
        assert samples['processed'] == AFTER
        assert summary['warnings'] and 'rejected' in text
    # the faulted run holds no more than the clean one (each error, restart and reset
    # is a counter or a short record, not a growing store)
    assert peak - clean_peak < 60.0, (peak, clean_peak)
