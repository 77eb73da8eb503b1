# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Benchmark of the live node over real DDS: latency, CPU, and keeping up with 1 kHz.

Runs ``kew-estimator node`` as a subprocess on a private ``ROS_DOMAIN_ID`` with
``filter.reorder_window = 0`` (so the deliberate reordering hold is excluded and each
sample is processed as it arrives), publishes a hover stream from this process (IRU at
the test rate, valve commands at 100 Hz with dvt1 pulses) and measures:

- receipt-to-publish latency p50/p99 inside the node (from its ``/diagnostics``:
  receipt of the IRU message to the last estimate topic published),
- end-to-end latency p50/p99 (this process's publish to its receipt of
  ``/kew/estimate/state``: two DDS hops plus the node),
- CPU of the node process (user + system time over the run, % of one core),
- at 1 kHz: whether every IRU sample yields an estimate (no drops, no backlog).

Usage::

    .venv/bin/python benchmarks/bench_node.py [--seconds 20] [--fast-seconds 10]

Exit status 1 when the node's p99 at 100 Hz exceeds 2 ms or it drops samples at 1 kHz.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from kew_estimator.core.params import load_params

REPO = Path(__file__).resolve().parents[1]
P99_LIMIT_MS = 2.0


def _params(path: Path, sample_period: float) -> Path:
    doc = yaml.safe_load((REPO / 'config' / 'reference.yaml').read_text())
    ros = doc['/**']['ros__parameters']
    ros['iru']['sample_period'] = sample_period
    ros.setdefault('filter', {})['reorder_window'] = 0.0
    ros['node'] = {'diagnostics_period': 1.0, 'input_timeout': 5.0}
    path.write_text(yaml.safe_dump(doc))
    return path


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Bench:
    """The test-side participant: publishes inputs, collects estimates and diagnostics."""

    def __init__(self, domain: int, all_topics: bool = True) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState

        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node('kew_bench', context=self.ctx)
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.iru = self.node.create_publisher(Imu, '/kew/iru', qos)
        self.valve = self.node.create_publisher(JointState, '/kew/valve_cmd', qos)
        self.sent: dict[int, float] = {}
        self.recv: dict[int, float] = {}
        self.diags: list = []
        self._lock = threading.Lock()
        self.node.create_subscription(JointState, '/kew/estimate/state', self._on_state, qos)
        if all_topics:
            # like a recorder or the monitor: every estimate topic has a subscriber
            from geometry_msgs.msg import PointStamped, Vector3Stamped
            from std_msgs.msg import Float64MultiArray

            for topic, cls in (('/kew/estimate/cg', PointStamped),
                               ('/kew/estimate/misalignment/dvt1', Vector3Stamped),
                               ('/kew/estimate/covariance', Float64MultiArray),
                               ('/kew/estimate/rates', Vector3Stamped),
                               ('/kew/estimate/innovation', JointState)):
                self.node.create_subscription(cls, topic, lambda m: None, qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self._spinner, daemon=True)
        self._stop = False
        self._spin.start()
        self.Imu, self.JointState = Imu, JointState

    def _spinner(self) -> None:
        while not self._stop and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_state(self, msg: Any) -> None:
        now = time.perf_counter()
        key = _key(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        with self._lock:
            self.recv[key] = now

    def wait_matched(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.iru.get_subscription_count() and self.valve.get_subscription_count() \
                    and self.node.count_publishers('/kew/estimate/state'):
                time.sleep(1.0)
                return
            time.sleep(0.05)
        raise RuntimeError('the node did not appear on DDS')

    def run(self, rate_hz: float, seconds: float, delay: float) -> int:
        """Publish ``seconds`` of input at ``rate_hz``; return the IRU samples sent."""
        rng = np.random.default_rng(1)
        period = 1.0 / rate_hz
        valve_every = max(1, int(round(0.01 / period)))
        n = int(seconds * rate_hz)
        t_wall0 = time.time()
        t0 = time.perf_counter()
        for k in range(n):
            target = t0 + k * period
            while True:
                wait = target - time.perf_counter()
                if wait <= 0:
                    break
                time.sleep(wait - 0.0003 if wait > 0.001 else 0.0)
            t = t_wall0 + k * period
            if k % valve_every == 0:
                js = self.JointState()
                _stamp(js, t)
                js.name = ['acs1', 'acs2', 'acs3', 'acs4', 'dvt1']
                on = (t - t_wall0) % 1.0 >= 0.5
                js.position = [0.0, 0.0, 0.0, 0.0, float(on)]
                self.valve.publish(js)
            m = self.Imu()
            stamp_ns = _stamp(m, t)
            m.orientation_covariance[0] = -1.0
            w = rng.normal(0.0, 5e-4, 3)
            f = rng.normal(0.0, 5e-3, 3)
            m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
            m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = \
                map(float, f)
            # the estimate of the sample stamped t is stamped t - delay
            key = _key(stamp_ns - int(round(delay * 1e9)))
            self.sent[key] = time.perf_counter()
            self.iru.publish(m)
        return n

    def close(self) -> None:
        self._stop = True
        self._spin.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _key(ns: int) -> int:
    """Match an estimate to its sample: stamps agree to well within 10 us."""
    return int(round(ns / 10_000))


def _stamp(msg: Any, t: float) -> int:
    ns = int(round(t * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return ns


def _filter_values(diags: list) -> dict[str, str]:
    for arr in reversed(diags):
        for s in arr.status:
            if s.name == 'kew_estimator: filter':
                return {kv.key: kv.value for kv in s.values}
    return {}


def run_case(rate_hz: float, seconds: float, all_topics: bool = True) -> dict[str, float]:
    """Run one node at ``rate_hz`` for ``seconds``; return the measured numbers."""
    domain = random.SystemRandom().randint(1, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        params = _params(Path(tmp) / 'p.yaml', 1.0 / rate_hz)
        # header stamp minus estimate time: iru.delay with the pure-delay model, 0 with
        # the first-order lag (the reference's), where the estimate keeps the stamp
        delay = load_params(params).estimate_time_offset
        log = open(Path(tmp) / 'node.log', 'wb')
        proc = subprocess.Popen([sys.executable, '-m', 'kew_estimator.apps.cli', 'node',
                                 '--ros-args', '--params-file', str(params)],
                                env=env, stdout=log, stderr=subprocess.STDOUT)
        bench = Bench(domain, all_topics)
        try:
            bench.wait_matched()
            cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
            n = bench.run(rate_hz, seconds, delay)
            # let the node finish; a node that keeps up has everything within a second
            deadline = time.monotonic() + 5.0
            while len(bench.recv) < n and time.monotonic() < deadline:
                time.sleep(0.05)
            backlog_s = time.monotonic() - wall0 - seconds
            cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
            n_diag = len(bench.diags)
            deadline = time.monotonic() + 3.0
            while len(bench.diags) <= n_diag + 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            vals = _filter_values(bench.diags)
        finally:
            bench.close()
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()
    e2e = [bench.recv[k] - bench.sent[k] for k in bench.sent if k in bench.recv]
    p50, p99 = (np.percentile(e2e, [50, 99]) * 1e3) if e2e else (np.nan, np.nan)
    return {
        'rate_hz': rate_hz, 'sent': n, 'estimates': len(bench.recv),
        'node_received': float(vals.get('iru_received', 'nan')),
        'node_processed': float(vals.get('samples_processed', 'nan')),
        'node_late': float(vals.get('late_iru', 'nan')),
        'node_p50_ms': float(vals.get('latency_p50_ms', 'nan')),
        'node_p99_ms': float(vals.get('latency_p99_ms', 'nan')),
        'e2e_p50_ms': float(p50), 'e2e_p99_ms': float(p99),
        'cpu_percent': 100.0 * cpu, 'tail_s': max(backlog_s, 0.0),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the 100 Hz and 1 kHz cases, print the numbers, judge them."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='100 Hz run length, s')
    ap.add_argument('--fast-seconds', type=float, default=10.0, help='1 kHz run length, s')
    ap.add_argument('--state-only', action='store_true',
                    help='subscribe to /kew/estimate/state only (the node then publishes '
                         'nothing else); default: every estimate topic has a subscriber')
    args = ap.parse_args(argv)
    failed = False
    slow = run_case(100.0, args.seconds, not args.state_only)
    print('100 Hz: ' + ', '.join(f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}'
                                 for k, v in slow.items()))
    if not slow['node_p99_ms'] <= P99_LIMIT_MS:
        print(f'FAIL: receipt-to-publish p99 {slow["node_p99_ms"]:.3f} ms > {P99_LIMIT_MS} ms')
        failed = True
    fast = run_case(1000.0, args.fast_seconds, not args.state_only)
    print('1 kHz:  ' + ', '.join(f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}'
                                 for k, v in fast.items()))
    if fast['estimates'] < fast['sent']:
        print(f'FAIL: {fast["sent"] - fast["estimates"]} of {fast["sent"]} IRU samples at '
              '1 kHz gave no estimate')
        failed = True
    print('FAILED' if failed else 'OK')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
