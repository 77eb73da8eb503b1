# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The live node and the bag player over real DDS, in separate processes.

Every test runs the node (``kew-estimator node``) as a subprocess on a private random
``ROS_DOMAIN_ID`` with discovery kept on this host, and talks to it from the test
process through its own rclpy context. The equivalence test plays a flight with
``kew-estimator play`` into the node and checks that the estimates and covariances the
node recorded (``node.record_bag``) equal those of ``kew-estimator reduce`` on the same
bag, sample for sample.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'config' / 'reference.yaml'
#: s, patience for anything that waits on DDS discovery or a loaded 2-core machine
TIMEOUT = 60.0
T0 = 1_767_225_600.0   # 2026-01-01 UTC: epoch-based stamps as on the range


# --- helpers ------------------------------------------------------------------------------

def kew_cmd() -> list[str]:
    """Return the command that runs ``kew-estimator`` with this interpreter."""
    return [sys.executable, '-m', 'kew_estimator.apps.cli']


def ros_env(domain: int) -> dict[str, str]:
    """Return an environment for a private DDS domain on this host only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def write_params(path: Path, node: Optional[dict] = None, edit: Optional[Callable] = None
                 ) -> Path:
    """Write the reference parameter file with a ``node`` section and optional edits."""
    doc = yaml.safe_load(REFERENCE.read_text())
    ros = doc['/**']['ros__parameters']
    if node:
        ros['node'] = node
    if edit is not None:
        edit(ros)
    path.write_text(yaml.safe_dump(doc))
    return path


def flight_messages(duration: float = 3.0, seed: int = 0, t0: float = T0
                    ) -> list[tuple[int, str, Any]]:
    """
    Synthesise a hover flight: 100 Hz IRU, 100 Hz ACS and 20 Hz divert commands.

    Valve commands are logged up to 20 ms late, so arrival order differs from stamp
    order within the node's reorder window, as at the range.

    Returns
    -------
    list of (log time ns, topic, rclpy message)
        In log-time order.
    """
    from sensor_msgs.msg import Imu, JointState

    rng = np.random.default_rng(seed)
    out = []
    n_iru = int(round(duration / 0.01))

    def stamp(msg: Any, t: float) -> None:
        ns = int(round(t * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000

    def dvt1_on(t: float) -> bool:
        return (t - t0) % 1.0 >= 0.5

    for k in range(1, n_iru + 1):
        t = t0 + 0.01 * k
        m = Imu()
        stamp(m, t)
        m.header.frame_id = 'kew_iru'
        m.orientation_covariance[0] = -1.0
        w = 0.002 * np.sin(np.array([1.0, 2.0, 3.0]) * (t - t0)) + rng.normal(0, 5e-4, 3)
        f = rng.normal(0, 5e-3, 3)
        if dvt1_on(t - 0.01):
            f[2] -= 15.57
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = \
            map(float, f)
        out.append((int(round((t + 0.001) * 1e9)), '/kew/iru', m))
    for k in range(0, n_iru):
        t = t0 + 0.01 * k
        m = JointState()
        stamp(m, t)
        if k % 5 == 0:
            m.name = ['acs1', 'acs2', 'acs3', 'acs4', 'dvt1', 'dvt2', 'dvt3', 'dvt4']
            m.position = [float(k % 7 == 0), 0.0, float(k % 11 == 0), 0.0,
                          float(dvt1_on(t)), 0.0, 0.0, 0.0]
        else:
            m.name = ['acs1', 'acs2', 'acs3', 'acs4']
            m.position = [float(k % 7 == 0), 0.0, float(k % 11 == 0), 0.0]
        late = 0.003 + float(rng.uniform(0.0, 0.02))
        out.append((int(round((t + late) * 1e9)), '/kew/valve_cmd', m))
    out.sort(key=lambda item: item[0])
    return out


def to_rosbags(msg: Any, types: Any) -> Any:
    """
    Convert an rclpy ``Imu`` or ``JointState`` into the rosbags dataclass.

    Bags are written with the rosbags serialiser: ``rclpy.serialization`` reports 8
    bytes too many for ``JointState``, which strict readers refuse.
    """
    def stamp(h: Any) -> Any:
        return types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=h.stamp.sec, nanosec=h.stamp.nanosec),
            frame_id=h.frame_id)

    def arr(v: Any) -> np.ndarray:
        return np.asarray(list(v), dtype=np.float64)

    if hasattr(msg, 'name'):
        return types['sensor_msgs/msg/JointState'](
            header=stamp(msg.header), name=list(msg.name), position=arr(msg.position),
            velocity=arr(msg.velocity), effort=arr(msg.effort))
    V3 = types['geometry_msgs/msg/Vector3']
    Q = types['geometry_msgs/msg/Quaternion']
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    return types['sensor_msgs/msg/Imu'](
        header=stamp(msg.header), orientation=Q(x=o.x, y=o.y, z=o.z, w=o.w),
        orientation_covariance=arr(msg.orientation_covariance),
        angular_velocity=V3(x=w.x, y=w.y, z=w.z),
        angular_velocity_covariance=arr(msg.angular_velocity_covariance),
        linear_acceleration=V3(x=a.x, y=a.y, z=a.z),
        linear_acceleration_covariance=arr(msg.linear_acceleration_covariance))


def write_bag(path: Path, messages: list[tuple[int, str, Any]]) -> Path:
    """Write rclpy input messages into a rosbag2 mcap directory with the given log times."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {'/kew/iru': 'sensor_msgs/msg/Imu', '/kew/valve_cmd': 'sensor_msgs/msg/JointState'}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {t: writer.add_connection(t, n, typestore=store) for t, n in types.items()}
        for log_ns, topic, msg in messages:
            data = store.serialize_cdr(to_rosbags(msg, store.types), types[topic])
            writer.write(conns[topic], log_ns, data)
    return path


def read_topics(bag: Path, topics: list[str]) -> dict[str, list[tuple[int, Any]]]:
    """Read messages of ``topics`` as (header stamp ns or log ns, rosbags message)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {t: [] for t in topics}
    paths = [bag] if bag.is_dir() or bag.suffix != '.mcap' else [bag]
    with AnyReader(paths) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, log_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            hdr = getattr(msg, 'header', None)
            key = hdr.stamp.sec * 1_000_000_000 + hdr.stamp.nanosec if hdr else log_ns
            out[conn.topic].append((key, msg))
    return out


def segment(folder: Path) -> Path:
    """Return the one record bag the node wrote under ``node.record_bag``."""
    bags = [p for p in folder.iterdir() if (p / 'metadata.yaml').exists()]
    assert len(bags) == 1, bags
    return bags[0]


class NodeProcess:
    """``kew-estimator node`` as a subprocess; its output goes to a log file."""

    def __init__(self, params: Path, env: dict[str, str], log: Path,
                 extra: tuple[str, ...] = ()) -> None:
        self.log = log
        self._fh = open(log, 'wb')
        self.proc = subprocess.Popen(
            kew_cmd() + ['node', '--ros-args', '--params-file', str(params), *extra],
            env=env, stdout=self._fh, stderr=subprocess.STDOUT, cwd=str(REPO))

    def stop(self, sig: int = signal.SIGINT, timeout: float = TIMEOUT) -> int:
        """Send ``sig`` and wait for the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f'node did not exit on {sig!r}:\n{self.output()}')
        finally:
            self._fh.close()

    def output(self) -> str:
        """Everything the node printed so far."""
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors='replace')


class Probe:
    """A test-side DDS participant in its own rclpy context on ``domain``."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'probe_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}

    def subscribe(self, topic: str, msg_type: type, reliable: bool = True) -> list:
        """Collect messages of ``topic`` into the returned list."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        box: list = self.received.setdefault(topic, [])
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def publisher(self, topic: str, msg_type: type) -> Any:
        """Return a reliable publisher."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        return self.node.create_publisher(
            msg_type, topic, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def spin_until(self, cond: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
        """Spin until ``cond()`` holds; return whether it did."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return cond()

    def close(self) -> None:
        """Leave the domain."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(domain: int):
    """A test-side participant on the test's domain."""
    p = Probe(domain)
    yield p
    p.close()


def diag_values(arr: Any, name: str) -> Optional[tuple[Any, dict[str, str]]]:
    """Return (level, values) of status ``name`` in a DiagnosticArray, or None."""
    for s in arr.status:
        if s.name == name:
            return s.level, {kv.key: kv.value for kv in s.values}
    return None


def latest_status(box: list, name: str) -> Optional[tuple[Any, dict[str, str]]]:
    """The last status ``name`` received in ``box`` of DiagnosticArrays."""
    for arr in reversed(box):
        found = diag_values(arr, name)
        if found is not None:
            return found
    return None


# --- tests --------------------------------------------------------------------------------

@pytest.mark.slow
def test_diagnostics_levels_and_keys(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Diagnostics are DiagnosticStatus bytes levels, with the ICD keys and input health."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import Imu, JointState

    params = write_params(tmp_path / 'p.yaml', node={'input_timeout': 1.0})
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    try:
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        mis = probe.subscribe('/kew/estimate/misalignment/dvt1', Vector3Stamped)
        # before any input: the filter has no IRU data (ERROR), the inputs status says so
        assert probe.spin_until(lambda: latest_status(diags, 'kew_estimator: inputs')
                                is not None), node.output()
        lvl, vals = latest_status(diags, 'kew_estimator: filter')
        assert lvl == DiagnosticStatus.ERROR and isinstance(lvl, bytes)
        assert latest_status(diags, 'kew_estimator: inputs')[0] == DiagnosticStatus.ERROR

        # IRU only: rates are estimated, the inputs status warns that valves are silent
        iru = probe.publisher('/kew/iru', Imu)
        valve = probe.publisher('/kew/valve_cmd', JointState)
        assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                                and valve.get_subscription_count() > 0
                                and probe.node.count_publishers('/kew/estimate/cg') > 0)
        msgs = flight_messages(duration=4.0)
        start = time.monotonic()
        t_first = msgs[0][0]
        n_diag = len(diags)
        for log_ns, topic, msg in msgs:
            if topic != '/kew/iru':
                continue
            while time.monotonic() - start < (log_ns - t_first) * 1e-9:
                probe.executor.spin_once(timeout_sec=0.002)
            iru.publish(msg)
            if len(diags) > n_diag + 2 and len(cg) > 50:
                break
        status = latest_status(diags, 'kew_estimator: inputs')
        assert status[0] == DiagnosticStatus.WARN, status
        assert len(cg) > 0

        # then a few valve commands and more samples: everything OK
        for log_ns, topic, msg in flight_messages(duration=2.0, t0=T0 + 10.0):
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.005)
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2)
        arr = diags[-1]
        for s in arr.status:
            assert isinstance(s.level, bytes)
            assert s.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                               DiagnosticStatus.ERROR)
        lvl, vals = diag_values(arr, 'kew_estimator: filter')
        for key in ('sigma_p', 'sigma_q', 'sigma_r', 'sigma_x_cg', 'sigma_y_cg',
                    'sigma_dtheta1', 'sigma_dphi1', 'mode', 'samples_processed',
                    'samples_rejected', 'iru_rate_hz', 'valve_rate_hz', 'late_iru',
                    'late_valve', 'reorder_window_s', 'latency_p50_ms', 'latency_p99_ms'):
            assert key in vals, (key, sorted(vals))
        assert int(vals['samples_processed']) > 100
        assert float(vals['reorder_window_s']) == pytest.approx(0.05)
        assert len(mis) > 0
    finally:
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signals_exit_cleanly(tmp_path: Path, domain: int, probe: Probe, sig: int) -> None:
    """SIGINT and SIGTERM end the node with status 0 and a complete record bag."""
    from diagnostic_msgs.msg import DiagnosticArray

    rec = tmp_path / 'rec'
    params = write_params(tmp_path / 'p.yaml', node={'record_bag': str(rec)})
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    try:
        assert probe.spin_until(lambda: len(diags) > 0), node.output()
    finally:
        rc = node.stop(sig)
    assert rc == 0, node.output()
    assert 'Traceback' not in node.output()
    assert read_topics(segment(rec), ['/diagnostics'])['/diagnostics']


@pytest.mark.parametrize('key,value,named', [
    ('vehicle.mass_initial', -1.0, 'vehicle.mass_initial'),
    ('thrusters.divert_damping', 0.0, 'thrusters.divert_damping'),
    ('iru.position', [0.3, 0.0], 'iru.position'),
    ('vehicle.inertia_final', None, 'vehicle.inertia_final'),
    ('filter.no_such_key', 1.0, 'filter.no_such_key'),
    ('node.diagnostics_period', 5.0, 'node.diagnostics_period'),
    ('thrusters.divert_thrust', [1557, 1557.0, 1557.0], 'thrusters.divert_thrust'),
])
def test_bad_params_refused(tmp_path: Path, domain: int, key: str, value: Any,
                            named: str) -> None:
    """A refused parameter file stops start-up non-zero with one line naming the key."""
    def edit(ros: dict) -> None:
        sec, name = key.split('.')
        if value is None:
            del ros[sec][name]
        else:
            ros.setdefault(sec, {})[name] = value

    params = write_params(tmp_path / 'bad.yaml', edit=edit)
    proc = subprocess.run(kew_cmd() + ['node', '--ros-args', '--params-file', str(params)],
                          env=ros_env(domain), capture_output=True, text=True,
                          timeout=TIMEOUT, cwd=str(REPO))
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0, text
    assert named in text, text
    assert 'Traceback' not in text, text


def test_integer_for_double_accepted(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Integers for doubles, and lists mixing them, are accepted as the reducer does."""
    from diagnostic_msgs.msg import DiagnosticArray

    def edit(ros: dict) -> None:
        ros['vehicle']['mass_initial'] = 100
        ros['vehicle']['gravity'] = 10
        ros['thrusters']['divert_thrust'] = [1557, 1557.0, 1557.0, 1557.0]   # rcl refuses it

    params = write_params(tmp_path / 'p.yaml', edit=edit)
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    try:
        assert probe.spin_until(lambda: len(diags) > 0), node.output()
    finally:
        rc = node.stop()
    assert rc == 0, node.output()


def test_bad_messages_do_not_kill_it(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Malformed, non-finite and late messages are counted; the node keeps estimating."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import Imu, JointState

    params = write_params(tmp_path / 'p.yaml')
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    try:
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        iru = probe.publisher('/kew/iru', Imu)
        valve = probe.publisher('/kew/valve_cmd', JointState)
        assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                                and valve.get_subscription_count() > 0)
        msgs = flight_messages(duration=1.0)
        good = [(ns, t, m) for ns, t, m in msgs]
        half = len(good) // 2
        for _, topic, msg in good[:half]:
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.005)
        # malformed: names and positions of different lengths, a bad valve name, NaN rates,
        # a covariance of garbage, a sample far in the past (late)
        bad_valve = JointState()
        bad_valve.header.stamp = good[half][2].header.stamp
        bad_valve.name = ['dvt1', 'dvt2']
        bad_valve.position = [1.0]
        valve.publish(bad_valve)
        odd_valve = JointState()
        odd_valve.header.stamp = good[half][2].header.stamp
        odd_valve.name = ['warp_drive']
        odd_valve.position = [1.0]
        valve.publish(odd_valve)
        nan_iru = Imu()
        nan_iru.header.stamp = good[half][2].header.stamp
        nan_iru.angular_velocity.x = float('nan')
        iru.publish(nan_iru)
        garbage = Imu()
        garbage.header.stamp.sec = int(T0) + 30
        garbage.angular_velocity_covariance[1] = -5.0
        iru.publish(garbage)
        old = Imu()
        old.header.stamp.sec = int(T0) - 1000
        iru.publish(old)
        for _, topic, msg in good[half:]:
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.005)
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2)
        lvl, vals = latest_status(diags, 'kew_estimator: filter')
        assert node.proc.poll() is None, node.output()
        assert int(vals['samples_processed']) > 10
        bad = sum(int(v) for k, v in vals.items()
                  if k.startswith(('rejected_', 'valve_rejected_', 'late_')))
        assert bad >= 3, vals
        assert vals['rejected_adapter_valve_valve_length_mismatch'] == '1'
        assert len(cg) > 10
    finally:
        rc = node.stop()
    assert rc == 0, node.output()


def _reduce(bag: Path, params: Path, out: Path) -> None:
    proc = subprocess.run(kew_cmd() + ['reduce', str(bag), '--params', str(params),
                                       '--out', str(out)],
                          capture_output=True, text=True, timeout=600, cwd=str(REPO))
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _estimates(bag: Path) -> dict[int, np.ndarray]:
    """Stamp ns -> concatenated state and row-major covariance of an output bag."""
    got = read_topics(bag, ['/kew/estimate/state', '/kew/estimate/covariance'])
    states = got['/kew/estimate/state']
    covs = [m for _, m in got['/kew/estimate/covariance']]
    assert len(states) == len(covs)
    out = {}
    for (stamp, st), cov in zip(states, covs):
        assert stamp not in out, f'two estimates stamped {stamp}'
        out[stamp] = np.concatenate([np.asarray(st.position, dtype=float),
                                     np.asarray(cov.data, dtype=float)])
    return out


def _compare(live: dict[int, np.ndarray], offline: dict[int, np.ndarray]) -> float:
    missing = sorted(set(offline) - set(live))
    extra = sorted(set(live) - set(offline))
    assert not missing and not extra, (f'{len(missing)} samples missing live, '
                                       f'{len(extra)} extra')
    diff = max(float(np.max(np.abs(live[k] - offline[k]))) for k in offline)
    return diff


@pytest.mark.slow
@pytest.mark.parametrize('case', ['case2', 'case3', 'synthetic'])
def test_live_equals_offline_reduction(tmp_path: Path, domain: int, case: str) -> None:
    """
    A flight played over DDS into the node gives the reduction's estimates (1e-9).

    ``case2`` is the simulator's quantised flight in stamp order; ``case3`` arrives
    reordered (latency up to 3 ms); the synthetic flight's valve commands arrive up to
    23 ms late.
    """
    if case == 'synthetic':
        bag = write_bag(tmp_path / 'flight', flight_messages(3.0))
    else:
        bag = REPO / 'bags' / case
        if not bag.exists():
            pytest.skip(f'bags/{case} not shipped')
    rec = tmp_path / 'rec'
    # reliable IRU subscription and no shedding: on a loaded machine a best-effort sample
    # could be lost, or one held up behind a descheduled node shed, which is not what this
    # test is about (test_backlog_is_shed_and_counted is; the others use the defaults)
    params = write_params(tmp_path / 'p.yaml', node={'record_bag': str(rec),
                                                     'iru_reliable': True,
                                                     'max_queue_age': 60.0})
    _reduce(bag, params, tmp_path / 'offline')
    offline = _estimates(tmp_path / 'offline' / 'estimates.mcap')
    assert len(offline) > 100

    env = ros_env(domain)
    node = NodeProcess(params, env, tmp_path / 'node.log')
    try:
        play = subprocess.run(kew_cmd() + ['play', str(bag), '--wait-subscribers', '1',
                                           '--wait-timeout', str(TIMEOUT), '--settle', '1.0'],
                              env=env, capture_output=True, text=True,
                              timeout=600, cwd=str(REPO))
        assert play.returncode == 0, play.stdout + play.stderr
        time.sleep(1.0)   # the timer releases the tail after one quiet window
    finally:
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()
    rec = segment(rec)
    live = _estimates(rec)
    diff = _compare(live, offline)
    print(f'live vs offline: {len(live)} samples, max abs difference {diff:.3g}')
    assert diff <= 1e-9

    # and the recorded inputs reduce to the same estimates again
    _reduce(rec, params, tmp_path / 'again')
    again = _estimates(tmp_path / 'again' / 'estimates.mcap')
    assert _compare(again, live) <= 1e-9


def test_play_publishes_all_with_timing(tmp_path: Path, domain: int, probe: Probe) -> None:
    """``kew-estimator play --rate 2 --clock`` sends every input message and /clock."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    msgs = flight_messages(duration=1.0)
    bag = write_bag(tmp_path / 'b', msgs)
    iru = probe.subscribe('/kew/iru', Imu)
    valve = probe.subscribe('/kew/valve_cmd', JointState)
    clock = probe.subscribe('/clock', Clock, reliable=False)
    proc = subprocess.Popen(kew_cmd() + ['play', str(bag), '--rate', '2', '--clock',
                                         '--wait-subscribers', '1', '--quiet'],
                            env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, cwd=str(REPO))
    n_iru = sum(1 for _, t, _ in msgs if t == '/kew/iru')
    n_valve = len(msgs) - n_iru
    ok = probe.spin_until(lambda: len(iru) >= n_iru and len(valve) >= n_valve)
    out = proc.communicate(timeout=TIMEOUT)[0]
    assert ok, (len(iru), len(valve), out)
    assert proc.returncode == 0, out
    assert len(clock) > 10
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in iru]
    assert stamps == sorted(stamps)


@pytest.mark.slow
def test_use_sim_time_with_played_clock(tmp_path: Path, domain: int, probe: Probe) -> None:
    """With ``use_sim_time`` and ``play --clock``, outputs carry the bag's clock."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped

    msgs = flight_messages(duration=2.0)
    bag = write_bag(tmp_path / 'b', msgs)
    rec = tmp_path / 'rec'

    def edit(ros: dict) -> None:
        ros['use_sim_time'] = True

    params = write_params(tmp_path / 'p.yaml', node={'record_bag': str(rec)}, edit=edit)
    env = ros_env(domain)
    node = NodeProcess(params, env, tmp_path / 'node.log')
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    cg = probe.subscribe('/kew/estimate/cg', PointStamped)
    try:
        # the node publishes only to matched subscribers: let discovery finish first
        assert probe.spin_until(lambda: probe.node.count_publishers('/kew/estimate/cg') > 0
                                and len(diags) > 0), node.output()
        play = subprocess.run(kew_cmd() + ['play', str(bag), '--clock', '--wait-subscribers',
                                           '1', '--wait-timeout', str(TIMEOUT)],
                              env=env, capture_output=True, text=True, timeout=600,
                              cwd=str(REPO))
        assert play.returncode == 0, play.stdout + play.stderr
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2 and len(cg) >= 50), node.output()
    finally:
        rc = node.stop()
    assert rc == 0, node.output()
    first, last = msgs[0][0] * 1e-9, msgs[-1][0] * 1e-9
    stamp = diags[-1].header.stamp.sec + 1e-9 * diags[-1].header.stamp.nanosec
    assert first - 1.0 <= stamp <= last + 1.0, (stamp, first, last)
    # the record bag's log times are on the bag clock too
    from rosbags.highlevel import AnyReader

    with AnyReader([segment(rec)]) as reader:
        conns = [c for c in reader.connections if c.topic == '/kew/estimate/cg']
        logs = [ns * 1e-9 for _, ns, _ in reader.messages(connections=conns)]
    assert logs and first - 1.0 <= min(logs) and max(logs) <= last + 1.0


def test_backlog_is_shed_and_counted(tmp_path: Path, domain: int, probe: Probe) -> None:
    """A node behind its input sheds samples older than the bound, counts and reports them."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import Imu

    params = write_params(tmp_path / 'p.yaml', node={'iru_reliable': True,
                                                     'max_queue_age': 1e-6,
                                                     'input_timeout': 5.0})
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    try:
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        iru = probe.publisher('/kew/iru', Imu)
        assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                                and len(diags) > 0), node.output()
        # a burst: 300 samples sent at once with one stamp, so that each one handled
        # behind another has waited longer than the stamps advanced (not at all)
        msgs = [m for _, t, m in flight_messages(duration=3.0) if t == '/kew/iru']
        for msg in msgs:
            msg.header.stamp = msgs[0].header.stamp
            iru.publish(msg)
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2
                                and int(latest_status(diags, 'kew_estimator: filter')[1]
                                        .get('iru_received', 0)) == len(msgs)), node.output()
        lvl, vals = latest_status(diags, 'kew_estimator: filter')
        shed = int(vals['shed_iru'])
        assert shed > 0, vals
        # each sample received was shed or given to the filter: none lost uncounted
        assert shed + int(vals['samples_processed']) + int(vals['samples_rejected']) \
            == len(msgs), vals
        assert float(vals['queue_age_p99_ms']) >= 0.0
        level, inputs = latest_status(diags, 'kew_estimator: inputs')
        assert inputs['shed_iru'] == str(shed)
        assert level == DiagnosticStatus.WARN, inputs
        assert any('shed' in s.message for s in diags[-1].status
                   if s.name == 'kew_estimator: inputs'), diags[-1]
        assert 'shed after about' in node.output()
        assert node.proc.poll() is None, node.output()
    finally:
        rc = node.stop()
    assert rc == 0, node.output()


# --- the node's pieces without DDS --------------------------------------------------------

def test_node_settings_queue_bound() -> None:
    """``node.max_queue_age`` is a number > 0 s, 0.5 s by default."""
    from kew_estimator.core.params import ParamError
    from kew_estimator.ros.settings import node_settings

    assert node_settings(None).max_queue_age == 0.5
    assert node_settings({'max_queue_age': 1}).max_queue_age == 1.0
    for bad in (0.0, -1.0, float('nan'), True, 'soon'):
        with pytest.raises(ParamError, match='node.max_queue_age'):
            node_settings({'max_queue_age': bad})


def test_backlog_meter() -> None:
    """The queue-wait estimate: 0 after idle, grows with a backlog, bounded by the busy time."""
    from kew_estimator.ros.health import BacklogMeter

    meter = BacklogMeter(idle_gap=1e-3)
    meter._run_delay = lambda: 0.0   # never descheduled: every gap is idle time

    def handle(t: float, stamp: float, work: float) -> float:
        meter.begin(t)
        age = meter.iru_age(t, stamp)
        meter._end, meter._delay_end = t + work, 0.0   # as end() at t + work
        return age

    # keeping up: 1 ms of work per 10 ms sample, the executor waits between them
    assert [handle(0.01 * k, 0.01 * k, 0.001) for k in range(5)] == [0.0] * 5
    # falling behind: 20 ms of work per 10 ms sample, back to back from t = 1 s
    ages = [handle(1.0 + 0.02 * k, 1.0 + 0.01 * k, 0.02) for k in range(10)]
    assert ages[0] == 0.0
    assert ages == pytest.approx([0.01 * k for k in range(10)])
    # a stamp far ahead (a clock jump) gives no negative wait; the busy time bounds it
    assert handle(1.2, 500.0, 0.02) == 0.0
    assert handle(1.22, 0.0, 0.02) == pytest.approx(0.22)


def test_node_settings_lifecycle_keys() -> None:
    """``node.autostart`` is a bool, true by default; ``node.save_dir`` a path string."""
    from kew_estimator.core.params import ParamError
    from kew_estimator.ros.settings import node_settings

    assert node_settings(None).autostart is True
    assert node_settings({'autostart': False}).autostart is False
    assert node_settings({'save_dir': '/data/saves'}).save_dir == '/data/saves'
    for key, bad in (('autostart', 'no'), ('autostart', 1), ('save_dir', 3)):
        with pytest.raises(ParamError, match=f'node.{key}'):
            node_settings({key: bad})


def test_node_help_prints_usage() -> None:
    """``kew-estimator node --help`` prints the usage and exits 0, without ROS."""
    proc = subprocess.run(kew_cmd() + ['node', '--help'], capture_output=True, text=True,
                          timeout=TIMEOUT, cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('usage: kew-estimator node')
    assert 'refusing' not in proc.stdout + proc.stderr


def test_flight_log_is_bounded(tmp_path: Path) -> None:
    """The inputs kept for ``~/save`` stop at the limit, and ``~/save`` then says why."""
    from kew_estimator.ros.flightlog import FlightLog
    from kew_estimator.ros.settings import NodeError

    log = FlightLog(limit=3)
    with pytest.raises(NodeError, match='no IRU sample'):
        log.save(None, str(tmp_path))
    for k in range(4):
        log.add('/kew/iru', b'x', k)
    assert log.overflow and not log.messages
    with pytest.raises(NodeError, match='record bag'):
        log.save(None, str(tmp_path))
    off = FlightLog(keep=False)
    off.add('/kew/iru', b'x', 0)
    assert not off.messages


def test_play_waits_for_a_subscriber_by_default(tmp_path: Path, domain: int) -> None:
    """Without subscribers ``play`` publishes nothing and says so, rather than lose a start."""
    bag = write_bag(tmp_path / 'b', flight_messages(duration=0.2))
    proc = subprocess.run(kew_cmd() + ['play', str(bag), '--wait-timeout', '2'],
                          env=ros_env(domain), capture_output=True, text=True,
                          timeout=TIMEOUT, cwd=str(REPO))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'fewer than 1 subscribers' in proc.stderr
    assert 'published' not in proc.stdout


def test_monitor_shows_the_lifecycle_state() -> None:
    """The node's lifecycle state in the filter status is a row of the monitor's table."""
    from kew_estimator.apps.monitor.state import filter_rows

    rows = filter_rows({'lifecycle_state': 'inactive', 'mass': '100.0'})
    assert rows[0] == {'label': 'node state', 'value': 'inactive'}
