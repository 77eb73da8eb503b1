# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Message adapters: rosbags dataclasses and (one test) real rclpy messages."""
from __future__ import annotations

import math
from collections import Counter
from types import SimpleNamespace as NS

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from msg_adapters.cdr import decode_imu_cdr, decode_joint_state_cdr
from kew_estimator.core.params import params_from_mapping
from kew_estimator.core.diagnostics import Status
from kew_estimator.core.events import IruSample, ValveCommand
from msg_adapters import (AdapterError, command_to_joint_state, diagnostics_to_msg,
                          EstimateMessages, imu_to_event, joint_state_to_event,
                          record_to_messages, sample_to_imu, sec_to_stamp, stamp_to_sec)

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
REFERENCE = {
    'vehicle': {'mass_initial': 100.0, 'mass_final': 0.0, 'inertia_initial': [2.5, 20.0, 20.5],
                'inertia_final': [2.5, 20.0, 20.5], 'isp_divert': 280.0, 'isp_acs': 220.0,
                'acs_roll_arm': 0.2, 'acs_arm': 0.8, 'acs_cant': 0.7853981633974483,
                'divert_arm': 0.2, 'z_cg': 0.01, 'gravity': 9.80665},
    'thrusters': {'divert_thrust': [1557.0] * 4, 'divert_on_delay': 0.008,
                  'divert_off_delay': 0.012, 'divert_natural_frequency': 400.0,
                  'divert_damping': 0.5, 'acs_thrust': [35.6] * 4, 'acs_on_delay': 0.004,
                  'acs_off_delay': 0.006, 'acs_natural_frequency': 800.0, 'acs_damping': 0.6},
    'iru': {'sample_period': 0.01, 'delay': 0.002, 'position': [0.3, 0.0, 0.05],
            'gyro_noise': 0.0005, 'accel_noise': 0.005},
    'initial': {'rates': [0.0, 0.0, 0.0], 'attitude': [0.0, 0.0, 0.0]},
    'estimate': {'divert_thrusters': [1, 2]},
}
PARAMS = params_from_mapping(REFERENCE)


def fake_record(n: int, t: float = 1.7e9 + 0.25) -> NS:
    P = np.diag(np.arange(1.0, n + 1) * 1e-6)
    P[0, 1] = P[1, 0] = 1e-7
    S = np.full((6, 6), np.nan)
    S[:3, :3] = np.eye(3) * 4e-6
    return NS(t=t, stamp=t + 0.002, x=np.arange(n) * 1e-3, P=P, mode='active',
              innovation=np.array([1e-4, 2e-4, 3e-4, np.nan, np.nan, np.nan]), S=S,
              nis=2.5, nis_dof=3)


@pytest.mark.parametrize('t', [1.7e9 + 0.123456789, 1712345678.000000001, 0.5, -1.25,
                               1.7e9 + 0.9999999999])
def test_stamp_round_trip_is_exact(t):
    st = sec_to_stamp(t, T['builtin_interfaces/msg/Time'])
    assert 0 <= st.nanosec < 1_000_000_000
    assert stamp_to_sec(st) == t


def test_stamp_to_sec_rounds_once():
    st = T['builtin_interfaces/msg/Time'](sec=1_700_000_000, nanosec=123_456_789)
    assert stamp_to_sec(st) == 1_700_000_000_123_456_789 / 1e9


def imu(**kw) -> object:
    s = IruSample(1.7e9 + 0.01, (0.1, -0.2, 0.3), (1.0, 2.0, -9.8))
    msg = sample_to_imu(s, T)
    for k, v in kw.items():
        setattr(msg, k, v)
    return msg


def test_imu_round_trip_and_zero_covariance_is_unknown():
    ev = imu_to_event(imu(), receipt=3.0)
    assert ev == IruSample(1.7e9 + 0.01, (0.1, -0.2, 0.3), (1.0, 2.0, -9.8), None, None, 3.0)


def test_diagonal_variances_pass_through():
    g = np.diag([1e-6, 2e-6, 3e-6]).ravel()
    ev = imu_to_event(imu(angular_velocity_covariance=g))
    assert ev.gyro_var == (1e-6, 2e-6, 3e-6) and ev.accel_var is None


@pytest.mark.parametrize('cov', [
    np.diag([1e-6, np.nan, 1e-6]).ravel(), np.diag([1e-6, -1e-6, 1e-6]).ravel(),
    np.diag([1e308, 1.0, 1.0]).ravel(), np.full(9, 1e-6), np.diag([1e-6, 0.0, 1e-6]).ravel(),
    np.array([np.inf] + [0.0] * 8)])
def test_garbage_covariance_is_unknown_and_noted(cov):
    notes = Counter()
    ev = imu_to_event(imu(linear_acceleration_covariance=cov), notes=notes)
    assert ev.accel_var is None
    assert notes == Counter(bad_accel_covariance=1)


def test_non_finite_values_are_left_to_the_estimator():
    msg = imu()
    msg.angular_velocity.x = math.nan
    assert math.isnan(imu_to_event(msg).rate[0])


@pytest.mark.parametrize('field,value', [('angular_velocity_covariance', np.zeros(8)),
                                         ('linear_acceleration_covariance', 'abc'),
                                         ('angular_velocity', None)])
def test_malformed_imu(field, value):
    with pytest.raises(AdapterError) as info:
        imu_to_event(imu(**{field: value}))
    assert info.value.reason == 'malformed'


def test_joint_state_pairs_and_mismatch():
    cmd = ValveCommand(1.7e9, (('acs1', 1.0), ('dvt1', 0.0), ('bogus', 7.0)))
    msg = command_to_joint_state(cmd, T)
    assert joint_state_to_event(msg) == cmd
    msg.position = np.array([1.0])
    with pytest.raises(AdapterError) as info:
        joint_state_to_event(msg)
    assert info.value.reason == 'valve_length_mismatch'
    msg.name, msg.position = [3], np.array([1.0])
    with pytest.raises(AdapterError, match='malformed'):
        joint_state_to_event(msg)


def test_fast_cdr_decoders_agree_with_rosbags():
    for fid in ('', 'kew_iru', 'x' * 13):
        msg = imu(angular_velocity_covariance=np.diag([1e-6, 2e-6, 3e-6]).ravel())
        msg.header.frame_id = fid
        raw = bytes(TS.serialize_cdr(msg, 'sensor_msgs/msg/Imu', little_endian=True))
        t, rate, accel, gcov, acov = decode_imu_cdr(raw)
        ref = imu_to_event(TS.deserialize_cdr(raw, 'sensor_msgs/msg/Imu'))
        assert (t, rate, accel) == (ref.t, ref.rate, ref.accel)
        assert list(gcov) == msg.angular_velocity_covariance.tolist()
        big = bytes(TS.serialize_cdr(msg, 'sensor_msgs/msg/Imu', little_endian=False))
        assert decode_imu_cdr(big) is None
    for names in ([], ['dvt1'], ['acs1', 'acs22', 'dvt333', 'x']):
        cmd = ValveCommand(1.7e9 + 0.5, tuple((n, float(i)) for i, n in enumerate(names)))
        raw = bytes(TS.serialize_cdr(command_to_joint_state(cmd, T),
                                     'sensor_msgs/msg/JointState'))
        t, n, pos = decode_joint_state_cdr(raw)
        assert (t, tuple(zip(n, pos))) == (cmd.t, cmd.commands)


def test_record_messages_with_rosbags_serialise():
    rec = fake_record(len(PARAMS.state_names))
    msgs = dict(record_to_messages(rec, PARAMS, T))
    names = PARAMS.state_names
    assert set(msgs) == {'/kew/estimate/cg', '/kew/estimate/misalignment/dvt1',
                         '/kew/estimate/misalignment/dvt2', '/kew/estimate/state',
                         '/kew/estimate/covariance', '/kew/estimate/rates',
                         '/kew/estimate/innovation'}
    cg = msgs['/kew/estimate/cg']
    assert cg.header.frame_id == 'kew_body' and stamp_to_sec(cg.header.stamp) == rec.t
    assert (cg.point.x, cg.point.y, cg.point.z) == (rec.x[3], rec.x[4], 0.01)
    d2 = msgs['/kew/estimate/misalignment/dvt2'].vector
    assert (d2.x, d2.y, d2.z) == (rec.x[names.index('dpsi2')], rec.x[names.index('dphi2')], 0)
    cov = msgs['/kew/estimate/covariance']
    assert cov.layout.dim[0].label == 'rows:' + ','.join(names)
    assert np.array_equal(np.asarray(cov.data).reshape(len(names), -1), rec.P)
    inn = msgs['/kew/estimate/innovation']
    assert list(inn.name) == ['p', 'q', 'r', 'fx', 'fy', 'fz']
    assert np.isnan(inn.velocity[3]) and inn.velocity[0] == pytest.approx(2e-3)
    for topic, m in msgs.items():
        raw = TS.serialize_cdr(m, m.__msgtype__)
        TS.deserialize_cdr(raw, m.__msgtype__)


def test_diagnostics_level_with_rosbags():
    st = Status(level=1, message='w', values=[('a', '1')])
    msg = diagnostics_to_msg([st], 1.7e9, T)
    raw = TS.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray')
    back = TS.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
    assert back.status[0].level == 1 and back.status[0].values[0].key == 'a'


def test_with_real_rclpy_messages():
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message, serialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu, JointState

    from msg_adapters import import_types

    types = import_types()
    em = EstimateMessages(PARAMS, types)
    rec = fake_record(len(PARAMS.state_names))
    for topic, m in em.build(rec):
        back = deserialize_message(serialize_message(m), type(m))
        assert back == m or topic in ('/kew/estimate/innovation',)   # NaN != NaN
    cg = dict(em.build(rec))['/kew/estimate/cg']
    assert stamp_to_sec(cg.header.stamp) == rec.t
    st = [Status(level=lvl, message='m') for lvl in (0, 1, 2)]
    msg = deserialize_message(serialize_message(diagnostics_to_msg(st, 1.7e9, types)),
                              DiagnosticArray)
    assert [s.level for s in msg.status] == [b'\x00', b'\x01', b'\x02']
    # inputs: the same adapters accept rclpy messages
    rtypes = import_types(['sensor_msgs/msg/Imu', 'sensor_msgs/msg/JointState',
                           'std_msgs/msg/Header', 'builtin_interfaces/msg/Time',
                           'geometry_msgs/msg/Quaternion', 'geometry_msgs/msg/Vector3'])
    s = IruSample(1.7e9 + 0.01, (0.1, -0.2, 0.3), (1.0, 2.0, -9.8), (1e-6, 1e-6, 1e-6))
    m = sample_to_imu(s, rtypes)
    assert isinstance(m, Imu) and imu_to_event(m) == s
    cmd = ValveCommand(1.7e9, (('acs1', 1.0), ('dvt1', 0.0)))
    j = command_to_joint_state(cmd, rtypes)
    assert isinstance(j, JointState) and joint_state_to_event(j) == cmd
