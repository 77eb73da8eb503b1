# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The managed node over real DDS, in separate processes (ICD section 5.1).

A day at the range: the node is configured and activated by a lifecycle client, flies,
is reset between flights, saves what it has, and is deactivated and cleaned up. The
estimates of each flight equal those of ``kew-estimator reduce`` on that flight's bag.
Also: a bad file without autostart leaves the node unconfigured and alive; filter keys
change only while inactive; a namespaced, renamed and remapped node works end to end.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from test_node import (_compare, _estimates, _reduce, flight_messages, kew_cmd,
                       latest_status, NodeProcess, Probe, REFERENCE, REPO, ros_env, TIMEOUT,
                       write_bag, write_params)

pytestmark = pytest.mark.dds

CHECK_OUTPUTS = Path('/work/shared/tools/check_outputs.py')
NODE = '/kew_estimator'


@pytest.fixture(name='probe')
def _probe(domain: int):
    """A test-side participant on the test's domain."""
    p = Probe(domain)
    yield p
    p.close()


def call(probe: Probe, srv_type: Any, name: str, request: Any) -> Any:
    """Call a service from the probe and return the response."""
    client = probe.node.create_client(srv_type, name)
    assert probe.spin_until(client.service_is_ready), f'{name} never appeared'
    future = client.call_async(request)
    assert probe.spin_until(future.done), f'{name}: no response'
    probe.node.destroy_client(client)
    return future.result()


def transition(probe: Probe, label: str, node: str = NODE) -> bool:
    """Ask the node for a lifecycle transition by label; return its success."""
    from lifecycle_msgs.srv import ChangeState

    req = ChangeState.Request()
    req.transition.label = label
    return call(probe, ChangeState, f'{node}/change_state', req).success


def state(probe: Probe, node: str = NODE) -> str:
    """Return the node's lifecycle state label."""
    from lifecycle_msgs.srv import GetState

    return call(probe, GetState, f'{node}/get_state', GetState.Request()).current_state.label


def trigger(probe: Probe, name: str, node: str = NODE) -> Any:
    """Call a ``std_srvs/Trigger`` service of the node."""
    from std_srvs.srv import Trigger

    return call(probe, Trigger, f'{node}/{name}', Trigger.Request())


def simulate(out: Path, seed: int) -> Path:
    """Fly the simulator for 2 s into a bag."""
    proc = subprocess.run(kew_cmd() + ['simulate', '--params', str(REFERENCE), '--case', '3',
                                       '--duration', '2', '--seed', str(seed), '--out',
                                       str(out), '-q'],
                          capture_output=True, text=True, timeout=600, cwd=str(REPO))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def play(bag: Path, env: dict[str, str]) -> str:
    """Play a bag into the node, waiting for it to subscribe; return play's output."""
    proc = subprocess.run(kew_cmd() + ['play', str(bag), '--wait-subscribers', '1',
                                       '--wait-timeout', str(TIMEOUT), '--settle', '1.0'],
                          env=env, capture_output=True, text=True, timeout=600,
                          cwd=str(REPO))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def segments(folder: Path) -> list[Path]:
    """Return the record bag segments under ``node.record_bag``, oldest first."""
    return sorted(p for p in folder.iterdir() if (p / 'metadata.yaml').exists())


@pytest.mark.slow
def test_a_day_of_flights(tmp_path: Path, domain: int, probe: Probe) -> None:
    """configure, activate, fly, reset, fly, save, deactivate, cleanup: each as reduce."""
    bags = [simulate(tmp_path / f'flight{i}', seed=i + 1) for i in range(2)]
    rec, saves = tmp_path / 'rec', tmp_path / 'saves'
    params = write_params(tmp_path / 'p.yaml', node={
        'autostart': False, 'record_bag': str(rec), 'save_dir': str(saves),
        'iru_reliable': True, 'max_queue_age': 60.0})
    offline = []
    for i, bag in enumerate(bags):
        _reduce(bag, params, tmp_path / f'offline{i}')
        offline.append(_estimates(tmp_path / f'offline{i}' / 'estimates.mcap'))
    env = ros_env(domain)
    node = NodeProcess(params, env, tmp_path / 'node.log')
    try:
        assert state(probe) == 'unconfigured', node.output()
        assert not trigger(probe, 'reset').success   # nothing to reset yet
        assert transition(probe, 'configure'), node.output()
        assert state(probe) == 'inactive'
        refused = trigger(probe, 'reset')
        assert not refused.success and 'inactive' in refused.message
        assert transition(probe, 'activate'), node.output()
        play(bags[0], env)
        time.sleep(1.0)   # the timer releases the tail after one quiet window
        reset = trigger(probe, 'reset')
        assert reset.success, node.output()
        assert 'prior' in reset.message and '\n' not in reset.message
        out = play(bags[1], env)
        assert 'subscriber' in out, out
        time.sleep(1.0)
        saved = trigger(probe, 'save')
        assert saved.success, (saved.message, node.output())
        assert transition(probe, 'deactivate'), node.output()
        assert state(probe) == 'inactive'
        assert trigger(probe, 'save').success   # the estimates stay available
        assert transition(probe, 'cleanup'), node.output()
        assert state(probe) == 'unconfigured'
        refused = trigger(probe, 'save')
        assert not refused.success and 'unconfigured' in refused.message
    finally:
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()
    assert 'Traceback' not in node.output()
    # one record bag per activation and reset: the two flights, each equal to reduce
    segs = segments(rec)
    assert len(segs) == 2, (segs, node.output())
    for seg, off in zip(segs, offline):
        live = _estimates(seg)
        assert _compare(live, off) <= 1e-9
    # the save is the reduction of the flight since the reset, complete and checked
    folder = Path(saved.message)
    assert folder.parent == saves and folder.is_dir()
    assert not [p for p in saves.iterdir() if p.name.startswith('.')]   # no half save
    check = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(folder)],
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert check.returncode == 0, check.stdout + check.stderr
    assert _compare(_estimates(folder / 'estimates.mcap'), offline[1]) <= 1e-9
    log = node.output()
    assert 'shutting down:' in log and 'samples processed' in log


def test_bad_file_without_autostart_stays_unconfigured(tmp_path: Path, domain: int,
                                                        probe: Probe) -> None:
    """Without autostart, a refused file fails configure with its reason; the node lives."""
    from diagnostic_msgs.msg import DiagnosticArray

    def edit(ros: dict) -> None:
        ros['vehicle']['mass_initial'] = -1.0

    params = write_params(tmp_path / 'bad.yaml', node={'autostart': False}, edit=edit)
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    try:
        assert state(probe) == 'unconfigured', node.output()
        assert not transition(probe, 'configure')
        assert state(probe) == 'unconfigured'
        assert node.proc.poll() is None, node.output()
        assert probe.spin_until(lambda: (latest_status(diags, 'kew_estimator: node')
                                         or (0, {}))[1].get('last_error')), node.output()
        level, vals = latest_status(diags, 'kew_estimator: node')
        assert vals['lifecycle_state'] == 'unconfigured'
        assert 'vehicle.mass_initial' in vals['last_error'], vals
        assert 'vehicle.mass_initial' in node.output()
        assert not transition(probe, 'configure')   # a retry says the same, still alive
        assert node.proc.poll() is None
        refused = trigger(probe, 'save')
        assert not refused.success and 'configure it first' in refused.message
        assert probe.spin_until(lambda: latest_status(diags, 'kew_estimator: node')[1]
                                .get('service_save_refused') == '1'), node.output()
    finally:
        rc = node.stop()
    assert rc == 0, node.output()
    assert 'Traceback' not in node.output()


def _set(probe: Probe, name: str, value: Any) -> Any:
    """Set one parameter of the node; return the SetParametersResult."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter as P

    req = SetParameters.Request()
    req.parameters = [Parameter(name=name, value=P(name, value=value).get_parameter_value())]
    return call(probe, SetParameters, f'{NODE}/set_parameters', req).results[0]


def _get(probe: Probe, name: str) -> Any:
    from rcl_interfaces.srv import GetParameters

    req = GetParameters.Request()
    req.names = [name]
    return call(probe, GetParameters, f'{NODE}/get_parameters', req).values[0].double_value


def test_runtime_parameters(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Filter keys: refused while active, validated and applied while inactive."""
    params = write_params(tmp_path / 'p.yaml')
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    try:
        assert state(probe) == 'active', node.output()
        res = _set(probe, 'filter.gyro_model_error', 0.003)
        assert not res.successful and 'active' in res.reason, res
        res = _set(probe, 'vehicle.mass_initial', 90.0)
        assert not res.successful and 'read-only' in res.reason.lower(), res
        assert transition(probe, 'deactivate'), node.output()
        res = _set(probe, 'filter.gyro_model_error', -1.0)
        assert not res.successful and 'filter.gyro_model_error' in res.reason, res
        res = _set(probe, 'filter.gyro_model_error', 0.003)
        assert res.successful, res
        assert _get(probe, 'filter.gyro_model_error') == 0.003
        assert transition(probe, 'activate'), node.output()
        assert state(probe) == 'active'
        # a lifecycle manager's shutdown ends the process, cleanly
        assert transition(probe, 'shutdown'), node.output()
        assert node.proc.wait(timeout=TIMEOUT) == 0, node.output()
    finally:
        rc = node.stop()
    assert rc == 0, node.output()
    assert 'accepted for the next activate' in node.output()
    assert 'shutting down:' in node.output()


def test_namespaced_renamed_remapped(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Under /veh1, renamed kew2, the IRU remapped: topics, services and texts follow."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import Imu, JointState

    params = write_params(tmp_path / 'p.yaml', node={'iru_reliable': True})
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log',
                       extra=('-r', '__ns:=/veh1', '-r', '__node:=kew2',
                              '-r', 'kew/iru:=imu'))
    try:
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        cg = probe.subscribe('/veh1/kew/estimate/cg', PointStamped)
        iru = probe.publisher('/veh1/imu', Imu)
        valve = probe.publisher('/veh1/kew/valve_cmd', JointState)
        assert state(probe, '/veh1/kew2') == 'active', node.output()
        # before any input, the inputs status names the topic as resolved
        assert probe.spin_until(lambda: any(
            s.name == 'kew_estimator: inputs' for a in diags for s in a.status)), node.output()
        texts = [s.message for a in diags for s in a.status if s.name == 'kew_estimator: inputs']
        assert 'no IRU sample on /veh1/imu yet' in texts[0], texts
        assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                                and valve.get_subscription_count() > 0
                                and probe.node.count_publishers('/veh1/kew/estimate/cg') > 0
                                ), node.output()
        for _, topic, msg in flight_messages(duration=1.0):
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.005)
        assert probe.spin_until(lambda: len(cg) > 50), node.output()
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2)
        _, vals = latest_status(diags, 'kew_estimator: node')
        assert vals['iru_topic'] == '/veh1/imu' and vals['valve_topic'] == '/veh1/kew/valve_cmd'
        assert int(latest_status(diags, 'kew_estimator: filter')[1]['samples_processed']) > 50
        assert trigger(probe, 'reset', '/veh1/kew2').success
        # held: the second flight leaves the c.g. at its prior (the rates go on)
        from std_srvs.srv import SetBool

        held = call(probe, SetBool, '/veh1/kew2/enable_parameter_estimation',
                    SetBool.Request(data=False))
        assert held.success and 'held' in held.message, held
        n_cg = len(cg)
        # play follows a namespace and a remapping the same way
        bag = write_bag(tmp_path / 'b', flight_messages(duration=1.0, seed=3))
        proc = subprocess.Popen(kew_cmd() + ['play', str(bag), '--wait-timeout', str(TIMEOUT),
                                             '--ros-args', '-r', '__ns:=/veh1', '-r',
                                             'kew/iru:=imu'],
                                env=ros_env(domain), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, cwd=str(REPO))
        probe.spin_until(lambda: proc.poll() is not None, timeout=600)   # take the estimates
        out = proc.communicate(timeout=TIMEOUT)[0]
        assert proc.returncode == 0, out
        assert 'on /veh1/imu to 1 subscriber' in out, out
        assert 'on /veh1/kew/valve_cmd to 1 subscriber' in out, out
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2
                                and int(latest_status(diags, 'kew_estimator: filter')[1]
                                        ['samples_processed']) > 50), node.output()
        _, vals = latest_status(diags, 'kew_estimator: node')
        assert (vals['service_reset_calls'], vals['service_reset_refused']) == ('1', '0'), vals
        assert vals['parameter_estimation'] == 'false'
        second = [(m.point.x, m.point.y) for m in cg[n_cg:]]
        assert len(second) > 50 and len(set(second)) == 1, second[:3]
        assert len({(m.point.x, m.point.y) for m in cg[:n_cg]}) > 1   # unheld, it moved
    finally:
        rc = node.stop()
    assert rc == 0, node.output()


def test_file_keyed_for_another_name_says_so(tmp_path: Path, domain: int) -> None:
    """A file keyed ``kew_estimator:`` under ``__ns:=/veh1`` is refused naming the mismatch."""
    import yaml

    doc = yaml.safe_load(REFERENCE.read_text())
    path = tmp_path / 'old.yaml'
    path.write_text(yaml.safe_dump({'kew_estimator': doc['/**']}))
    proc = subprocess.run(kew_cmd() + ['node', '--ros-args', '--params-file', str(path),
                                       '-r', '__ns:=/veh1'],
                          env=ros_env(domain), capture_output=True, text=True,
                          timeout=TIMEOUT, cwd=str(REPO))
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert 'do not match node /veh1/kew_estimator' in text and '/**:' in text, text
    assert 'Traceback' not in text
