# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Benchmark of the live node over real DDS: latency, CPU, and keeping up with 1 kHz.

Runs ``kew-estimator node`` as a subprocess on a private ``ROS_DOMAIN_ID`` with
``filter.reorder_window = 0`` (so the deliberate reordering hold is excluded and each
sample is processed as it arrives), publishes a hover stream from this process (IRU at
the test rate, valve commands at 100 Hz with dvt1 pulses) and measures:

- receipt-to-publish latency p50/p99 inside the node (from its ``/diagnostics``: DDS
  receipt of the IRU message, so time waiting in the node's input queue counts, to the
  last estimate topic published), and of it the queue wait and the processing,
- end-to-end latency p50/p99 (this process's publish to its receipt of
  ``/kew/estimate/state``: two DDS hops plus the node),
- CPU of the node process (user + system time over the run, % of one core), and how
  often the kernel took the CPU from it (involuntary context switches per second),
- at 1 kHz: how many IRU samples gave an estimate, and how many the node shed because
  they waited longer than ``node.max_queue_age`` (the bound on a backlog),
- what else the machine was doing: load average and steal time (``/proc/stat``),
  sampled every second of each run.

The machine's speed moves (a shared 2-core host gave 100 Hz p99 from 1.4 to 11.5 ms in
six runs within an hour), so every case runs ``--repeat`` times, each with a new node;
the spread is printed and the median judged.

Usage::

    .venv/bin/python benchmarks/bench_node.py [--repeat 3] [--seconds 20] [--fast-seconds 10]

Exit status 1 when the median of the node's p99 at 100 Hz exceeds 2 ms, or when at
1 kHz the median run gave no estimate for some samples (shed or lost).
"""
from __future__ import annotations

import argparse
import math
import os
import random
import signal
import struct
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
#: s; the first start after an install compiles the filter kernels for a minute or more
START_TIMEOUT = 300.0


def _params(path: Path, sample_period: float, iru_reliable: bool = False) -> Path:
    doc = yaml.safe_load((REPO / 'config' / 'reference.yaml').read_text())
    ros = doc['/**']['ros__parameters']
    ros['iru']['sample_period'] = sample_period
    ros.setdefault('filter', {})['reorder_window'] = 0.0
    ros['node'] = {'diagnostics_period': 1.0, 'input_timeout': 5.0,
                   'iru_reliable': iru_reliable}
    path.write_text(yaml.safe_dump(doc))
    return path


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _preemptions(pid: int) -> int:
    """Involuntary context switches of all threads of a process so far (Linux /proc)."""
    total = 0
    for status in Path(f'/proc/{pid}/task').glob('*/status'):
        try:
            for line in status.read_text().splitlines():
                if line.startswith('nonvoluntary_ctxt_switches:'):
                    total += int(line.split()[1])
        except OSError:
            pass   # a thread ended meanwhile
    return total


def _cpu_times() -> list[int]:
    """The machine's aggregate CPU jiffies: user nice system idle iowait irq softirq steal."""
    return [int(v) for v in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:9]]


class MachineSampler:
    """Sample the load average and the CPU steal every second in a background thread."""

    def __init__(self) -> None:
        self.loads: list[float] = []
        self._t0 = _cpu_times()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0):
            self.loads.append(os.getloadavg()[0])

    def stop(self) -> dict[str, float]:
        """End sampling; return load (mean and max of 1-min average), steal and busy %."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        d = [b - a for a, b in zip(self._t0, _cpu_times())]
        total = sum(d) or 1
        loads = self.loads or [os.getloadavg()[0]]
        return {'load_mean': float(np.mean(loads)), 'load_max': float(max(loads)),
                'steal_percent': 100.0 * d[7] / total,
                'busy_percent': 100.0 * (total - d[3] - d[4]) / total}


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
        # raw: this process must not spend on deserialising what it only times, or it
        # measures its own backlog (in Python, beside the publishing loop) as latency
        self.node.create_subscription(JointState, '/kew/estimate/state', self._on_state, qos,
                                      raw=True)
        if all_topics:
            # like a recorder or the monitor: every estimate topic has a subscriber
            from geometry_msgs.msg import PointStamped, Vector3Stamped
            from std_msgs.msg import Float64MultiArray

            for topic, cls in (('/kew/estimate/cg', PointStamped),
                               ('/kew/estimate/misalignment/dvt1', Vector3Stamped),
                               ('/kew/estimate/covariance', Float64MultiArray),
                               ('/kew/estimate/rates', Vector3Stamped),
                               ('/kew/estimate/innovation', JointState)):
                self.node.create_subscription(cls, topic, lambda m: None, qos, raw=True)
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

    def _on_state(self, data: bytes) -> None:
        now = time.perf_counter()
        # CDR: 4 bytes of encapsulation, then header.stamp (int32 sec, uint32 nanosec)
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        key = _key(sec * 1_000_000_000 + nanosec)
        with self._lock:
            self.recv[key] = now

    def wait_matched(self, timeout: float = START_TIMEOUT) -> float:
        """Wait for the node on DDS; return s waited (its start-up, kernels included)."""
        t0 = time.monotonic()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.iru.get_subscription_count() and self.valve.get_subscription_count() \
                    and self.node.count_publishers('/kew/estimate/state'):
                time.sleep(1.0)
                return time.monotonic() - t0 - 1.0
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
            # sleep, never spin: a spinning publisher takes one of the machine's cores
            # from the node, and the GIL from this process's receiving thread (which
            # then waits for the 5 ms switch interval)
            wait = target - time.perf_counter()
            if wait > 0.0:
                time.sleep(wait)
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


def _start_node(params: Path, env: dict[str, str], log: Any) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', 'kew_estimator.apps.cli', 'node',
                             '--ros-args', '--params-file', str(params)],
                            env=env, stdout=log, stderr=subprocess.STDOUT)


def _stop_node(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _measure(bench: Bench, proc: subprocess.Popen, rate_hz: float, seconds: float,
             delay: float) -> dict[str, float]:
    """Publish, wait for the tail and the next diagnostics; return the raw numbers."""
    sampler = MachineSampler()
    cpu0, pre0, wall0 = _cpu_seconds(proc.pid), _preemptions(proc.pid), time.monotonic()
    n = bench.run(rate_hz, seconds, delay)
    # let the node finish; a node that keeps up has everything within a second, and
    # one that sheds has nothing older than node.max_queue_age
    deadline = time.monotonic() + 5.0
    last = -1
    while len(bench.recv) < n and time.monotonic() < deadline:
        if len(bench.recv) == last:
            break   # nothing more came in 0.5 s: the rest was shed or lost
        last = len(bench.recv)
        time.sleep(0.5)
    elapsed = time.monotonic() - wall0
    out = {'sent': n, 'tail_s': max(elapsed - seconds, 0.0),
           'cpu_percent': 100.0 * (_cpu_seconds(proc.pid) - cpu0) / elapsed,
           'preempt_per_s': (_preemptions(proc.pid) - pre0) / elapsed}
    out.update(sampler.stop())
    n_diag = len(bench.diags)
    deadline = time.monotonic() + 3.0
    while len(bench.diags) <= n_diag + 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    return out


def run_case(rate_hz: float, seconds: float, all_topics: bool = True,
             iru_reliable: bool = False) -> dict[str, float]:
    """Run one node at ``rate_hz`` for ``seconds``; return the measured numbers."""
    domain = random.SystemRandom().randint(1, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        params = _params(Path(tmp) / 'p.yaml', 1.0 / rate_hz, iru_reliable)
        # header stamp minus estimate time: iru.delay with the pure-delay model, 0 with
        # the first-order lag (the reference's), where the estimate keeps the stamp
        delay = load_params(params).estimate_time_offset
        with open(Path(tmp) / 'node.log', 'wb') as log:
            proc = _start_node(params, env, log)
            bench = Bench(domain, all_topics)
            try:
                startup = bench.wait_matched()
                out = _measure(bench, proc, rate_hz, seconds, delay)
                vals = _filter_values(bench.diags)
            finally:
                bench.close()
                _stop_node(proc)
    e2e = [bench.recv[k] - bench.sent[k] for k in bench.sent if k in bench.recv]
    p50, p99 = (np.percentile(e2e, [50, 99]) * 1e3) if e2e else (np.nan, np.nan)

    def val(key: str) -> float:
        return float(vals.get(key, 'nan'))

    return {'rate_hz': rate_hz, 'startup_s': startup, 'sent': out['sent'],
            'estimates': len(bench.recv), 'node_received': val('iru_received'),
            'node_processed': val('samples_processed'), 'node_late': val('late_iru'),
            'node_shed': val('shed_iru'), 'node_gaps': val('iru_gaps'),
            'node_p50_ms': val('latency_p50_ms'), 'node_p99_ms': val('latency_p99_ms'),
            'queue_p99_ms': val('queue_age_p99_ms'), 'queue_max_ms': val('queue_age_max_ms'),
            'work_p99_ms': val('processing_latency_p99_ms'),
            'gc_max_ms': val('gc_pause_max_ms'), 'gc_cpu_max_ms': val('gc_pause_cpu_max_ms'),
            'diag_max_ms': val('diagnostics_time_max_ms'),
            'diag_cpu_max_ms': val('diagnostics_cpu_max_ms'),
            'e2e_p50_ms': float(p50), 'e2e_p99_ms': float(p99),
            **{k: v for k, v in out.items() if k != 'sent'}}


def _line(label: str, case: dict[str, float]) -> str:
    return label + ', '.join(f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}'
                             for k, v in case.items())


def _spread(runs: list[dict[str, float]], key: str) -> str:
    """``median [min..max]`` of one number over the runs."""
    v = np.array([r[key] for r in runs], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return 'nan'
    return f'{np.median(v):.3f} [{v.min():.3f}..{v.max():.3f}]'


def _summary(label: str, runs: list[dict[str, float]], keys: tuple[str, ...]) -> None:
    print(f'{label} over {len(runs)} runs, median [min..max]:')
    for key in keys:
        print(f'  {key:15s} {_spread(runs, key)}')


def main(argv: list[str] | None = None) -> int:
    """Run the 100 Hz and 1 kHz cases ``--repeat`` times, print the spread, judge it."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--repeat', type=int, default=3, help='runs of each case (default 3)')
    ap.add_argument('--seconds', type=float, default=20.0, help='100 Hz run length, s')
    ap.add_argument('--fast-seconds', type=float, default=10.0, help='1 kHz run length, s')
    ap.add_argument('--iru-reliable', action='store_true',
                    help='the node subscribes to /kew/iru reliably (node.iru_reliable): a '
                         'starved node then slows the publisher instead of losing samples '
                         'in the transport; default best effort, as the node ships')
    ap.add_argument('--state-only', action='store_true',
                    help='subscribe to /kew/estimate/state only (the node then publishes '
                         'nothing else); default: every estimate topic has a subscriber')
    args = ap.parse_args(argv)
    # the receiving thread must not wait a whole switch interval for the GIL
    sys.setswitchinterval(0.0005)
    print(f'{os.cpu_count()} CPUs; load average before: '
          + ' '.join(f'{v:.2f}' for v in os.getloadavg()))
    slow: list[dict[str, float]] = []
    fast: list[dict[str, float]] = []
    for i in range(args.repeat):
        slow.append(run_case(100.0, args.seconds, not args.state_only, args.iru_reliable))
        print(_line(f'run {i + 1} 100 Hz: ', slow[-1]), flush=True)
        fast.append(run_case(1000.0, args.fast_seconds, not args.state_only,
                             args.iru_reliable))
        print(_line(f'run {i + 1} 1 kHz:  ', fast[-1]), flush=True)
    machine = ('load_mean', 'load_max', 'steal_percent', 'busy_percent', 'preempt_per_s')
    _summary('100 Hz', slow, ('node_p50_ms', 'node_p99_ms', 'queue_p99_ms', 'work_p99_ms',
                              'gc_max_ms', 'gc_cpu_max_ms', 'diag_max_ms', 'diag_cpu_max_ms',
                              'e2e_p50_ms', 'e2e_p99_ms',
                              'cpu_percent') + machine)
    _summary('1 kHz', fast, ('estimates', 'node_received', 'node_shed', 'node_gaps',
                             'queue_max_ms', 'node_p99_ms',
                             'e2e_p50_ms', 'e2e_p99_ms', 'tail_s', 'cpu_percent') + machine)
    return _judge(slow, fast)


def _judge(slow: list[dict[str, float]], fast: list[dict[str, float]]) -> int:
    """Print the verdict on the medians; return the exit status."""
    failed = False
    p99 = float(np.nanmedian([r['node_p99_ms'] for r in slow]))
    held = sum(1 for r in slow if r['node_p99_ms'] <= P99_LIMIT_MS)
    print(f'100 Hz receipt-to-publish p99 <= {P99_LIMIT_MS} ms in {held} of {len(slow)} runs')
    if not p99 <= P99_LIMIT_MS:
        print(f'FAIL: median receipt-to-publish p99 {p99:.3f} ms > {P99_LIMIT_MS} ms')
        failed = True
    # every sample either gives an estimate or is counted as shed: nothing is lost silently
    lost = [r['sent'] - r['estimates']
            - (r['node_shed'] if math.isfinite(r['node_shed']) else 0.0) for r in fast]
    shed = [r['node_shed'] for r in fast]
    print(f'1 kHz: shed {shed}, lost without count {lost} (of {fast[0]["sent"]} each)')
    if float(np.median(lost)) > 0:
        print('FAIL: at 1 kHz samples were lost without being counted as shed')
        failed = True
    missing = float(np.median([r['sent'] - r['estimates'] for r in fast]))
    if missing > 0:
        print(f'FAIL: at 1 kHz the median run gave no estimate for {missing:.0f} samples')
        failed = True
    print('FAILED' if failed else 'OK')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
