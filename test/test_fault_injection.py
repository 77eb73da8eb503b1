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
from test_node import flight_messages, kew_cmd, REFERENCE, T0, write_bag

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
    # a core that raised for most of the flight: written, but incomplete, with the reason
    assert rc == (4 if fault == 'raise' else 0), text
    samples = summary['samples']
    assert samples['processed'] + samples['rejected'] == sent_iru(msgs)
    resets = summary['resets']['by_reason']
    assert resets.get(reason, 0) >= 10, resets
    assert summary['diagnostics']['values']['restarts_by_guard'] == str(
        summary['resets']['count'])
    if fault == 'nan':
        assert summary['complete'], summary['failure']
        # restarted after the step that left it: the sample itself was used
        assert 'estimator_error' not in summary['rejected_by_reason']
        assert samples['processed'] == sent_iru(msgs)
    if fault == 'raise':
        assert summary['rejected_by_reason']['estimator_error'] >= resets[reason]
        # nothing after the fault was used: the summary and stderr must say so
        assert samples['processed'] == AFTER
        assert summary['warnings'] and 'rejected' in text
        assert not summary['complete']
        assert summary['failure'].startswith('the filter stopped working')
        assert 'outputs written and marked incomplete' in text
    # the faulted run holds no more than the clean one (each error, restart and reset
    # is a counter or a short record, not a growing store)
    assert peak - clean_peak < 60.0, (peak, clean_peak)


# --- over DDS -----------------------------------------------------------------------------

RATE = 2000.0       # Hz, the flood's publish rate (stamps still 10 ms apart)
FLOOD = 10.0        # s of it


class FaultyNode:
    """The node in its own process, run directly or under ``helpers.FAULT_WRAPPER``."""

    def __init__(self, tmp_path: Path, domain: int, fault: str = '') -> None:
        from test_node import ros_env, write_params

        self.saves = tmp_path / 'saves'
        params = write_params(tmp_path / 'p.yaml', node={
            'iru_reliable': True, 'input_timeout': 30.0, 'save_dir': str(self.saves)})
        env = python_env(**ros_env(domain), KEW_FAULT=fault, KEW_FAULT_AFTER=str(AFTER))
        self.log = tmp_path / 'node.log'
        self._fh = open(self.log, 'wb')
        cmd = (fault_cmd() if fault else kew_cmd()) + ['node', '--ros-args', '--params-file',
                                                       str(params)]
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._fh, stderr=subprocess.STDOUT)

    def output(self) -> str:
        self._fh.flush()
        return self.log.read_text(errors='replace')

    def stop(self) -> int:
        import signal

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=60.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return -9
        finally:
            self._fh.close()


def _filter(diags: list) -> dict[str, str]:
    from test_node import latest_status

    found = latest_status(diags, FILTER)
    if found is None:
        return {}
    level = found[0]       # a byte in rclpy's DiagnosticStatus
    return dict(found[1], level=str(level[0] if isinstance(level, bytes) else int(level)))


def _save(probe: Any, node: FaultyNode) -> dict:
    """Call ``~/save``; return the summary it wrote."""
    from std_srvs.srv import Trigger

    cli = probe.node.create_client(Trigger, '/kew_estimator/save')
    assert probe.spin_until(cli.service_is_ready), node.output()
    fut = cli.call_async(Trigger.Request())
    assert probe.spin_until(fut.done), node.output()
    res = fut.result()
    assert res.success, res.message
    return json.loads((Path(res.message) / 'summary.json').read_text())


def _setup(probe: Any, node: FaultyNode) -> tuple[list, Any, Any]:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu, JointState

    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    iru = probe.publisher('/kew/iru', Imu)
    valve = probe.publisher('/kew/valve_cmd', JointState)
    assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                            and valve.get_subscription_count() > 0 and len(diags) > 0,
                            timeout=60.0), node.output()
    return diags, iru, valve


def _settled(probe: Any, diags: list, timeout: float = 60.0) -> int:
    """Wait until the node's IRU receipt count has stopped growing; return it."""
    seen: list[int] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        c = len(diags)
        probe.spin_until(lambda: len(diags) > c, timeout=5.0)
        seen.append(int(_filter(diags).get('iru_received', -1)))
        if len(seen) >= 3 and seen[-1] == seen[-2] == seen[-3]:
            break
    c = len(diags)
    probe.spin_until(lambda: len(diags) >= c + 1, timeout=5.0)
    return seen[-1]


def _counted(diags: list, sent: int) -> dict[str, str]:
    """The filter's values once it has received ``sent`` IRU samples."""
    vals = _filter(diags)
    if int(vals.get('iru_received', -1)) != sent:
        return {}
    return vals


@pytest.mark.dds
@pytest.mark.slow
def test_stuck_filter_over_dds(tmp_path: Path, domain: int) -> None:
    """The live node across the same 10-s silence with acs1 open: no error, estimates resume."""
    from geometry_msgs.msg import PointStamped
    from test_node import Probe

    node = FaultyNode(tmp_path, domain)
    probe = Probe(domain)
    try:
        diags, iru, valve = _setup(probe, node)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        msgs = stuck_messages()
        resume = T0 + 2.0 + SILENCE
        waited = False
        for _, topic, msg in msgs:
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if t > resume and not waited:
                end = time.monotonic() + SILENCE          # the silence in wall time too
                while time.monotonic() < end:
                    probe.executor.spin_once(timeout_sec=0.05)
                waited = True
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.002)
        sent = sent_iru(msgs)
        assert probe.spin_until(lambda: bool(_counted(diags, sent)), timeout=60.0), \
            (_filter(diags), node.output())
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2, timeout=30.0)
        vals = _filter(diags)
        assert 'rejected_estimator_error' not in vals, vals
        shed = int(vals.get('shed_iru', 0))
        assert int(vals['samples_processed']) + int(vals['samples_rejected']) + shed == sent
        assert int(vals['samples_processed']) >= 0.9 * sent, vals
        after = [m for m in cg if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > resume]
        assert len(after) >= 150, len(after)                # estimates resumed
        assert int(vals['level']) < 2, vals
        summary = _save(probe, node)
        assert 'gap' in summary['resets']['by_reason']
        assert node.proc.poll() is None, node.output()
    finally:
        probe.close()
        rc = node.stop()
    assert rc == 0, node.output()


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.parametrize('fault, reason', [('nan', 'non_finite_state'),
                                           ('raise', 'repeated_errors')])
def test_core_fault_flood_over_dds(tmp_path: Path, domain: int, fault: str, reason: str
                                   ) -> None:
    """A 2-kHz, 10-s stream into a node whose core fails: restarts, all counted, RSS flat."""
    from sensor_msgs.msg import Imu
    from test_node import Probe

    node = FaultyNode(tmp_path, domain, fault)
    probe = Probe(domain)
    try:
        diags, iru, valve = _setup(probe, node)
        base = [m for _, t, m in flight_messages(1.0) if t == '/kew/iru'][:10]
        n = int(RATE * FLOOD)
        rss: list[tuple[float, float]] = []
        start = time.perf_counter()
        next_rss = start
        for k in range(n):
            m = Imu()
            m.header.frame_id = 'kew_iru'
            m.orientation_covariance[0] = -1.0
            m.angular_velocity = base[k % 10].angular_velocity
            m.linear_acceleration = base[k % 10].linear_acceleration
            ns = int(round((T0 + 0.01 * (k + 1)) * 1e9))
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            iru.publish(m)
            now = time.perf_counter()
            if now >= next_rss:
                rss.append((now - start, rss_mb(node.proc.pid)))
                next_rss = now + 0.25
                probe.executor.spin_once(timeout_sec=0.0)
            lag = start + (k + 1) / RATE - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
        received = _settled(probe, diags)
        rss.append((time.perf_counter() - start, rss_mb(node.proc.pid)))
        print(f'{n} samples sent in {rss[-1][0]:.1f} s, {received} received; '
              f'node RSS (s, MB): {rss}')
        vals = _filter(diags)
        shed = int(vals.get('shed_iru', 0))
        # nothing lost in the node: every sample it took was processed, rejected or shed,
        # and counted (a node slower than the flood leaves the rest to DDS, which drops
        # them before the node sees them: the flood is faster than a loaded core)
        assert int(vals['samples_processed']) + int(vals['samples_rejected']) + shed \
            == received, vals
        assert 0.1 * n <= received <= n, vals
        assert int(vals['restarts_by_guard']) >= 10, vals
        if fault == 'raise':
            assert int(vals['rejected_estimator_error']) >= int(vals['restarts_by_guard'])
        else:
            assert 'rejected_estimator_error' not in vals, vals
        assert f'({reason})' in node.output()
        assert node.proc.poll() is None, node.output()
        # memory stays flat: growth from the first second of the flood to its end
        settled = [r for t, r in rss if t >= 1.0 and r == r]
        assert settled and max(settled) - settled[0] < 60.0, rss
    finally:
        probe.close()
        rc = node.stop()
    assert rc == 0, node.output()


def test_a_step_that_raises_with_a_nan_covariance_restarts_at_once(monkeypatch) -> None:
    """A step that broke off after spoiling P never set the core's flag: one error, a restart."""
    import numpy as np

    from kew_estimator.core.estimator import Estimator
    from kew_estimator.core.events import IruSample
    from kew_estimator.core.ordering import CoreGuard
    from kew_estimator.core.params import load_params

    params = load_params(REFERENCE)
    guard = CoreGuard(lambda: Estimator(params), sample_period=params.iru.sample_period)
    t = 100.0
    for _ in range(20):
        guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        t += 0.01

    def spoiled(self: Estimator, *args: Any) -> None:
        self.fs.P[0, 0] = np.nan
        raise np.linalg.LinAlgError('Array must not contain infs or NaNs')

    monkeypatch.setattr(Estimator, '_step', spoiled)
    guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert guard.restarts == 1
    assert guard.estimator.stats.resets[-1][1] == 'non_finite_state'
    assert guard.estimator.stats.rejected['estimator_error'] == 1
