# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Duck-typed conversion between ROS messages and the estimator core events/records."""

from .cdr import decode_imu_cdr, decode_joint_state_cdr
from .inputs import (AdapterError, command_to_joint_state, diagonal_variances, imu_to_event,
                     iru_event, joint_state_to_event, MAX_ACCEL, MAX_RATE, MAX_VARIANCE,
                     sample_to_imu, valve_event)
from .outputs import (BODY_FRAME, diagnostics_to_msg, EstimateMessages, import_types,
                      INNOVATION_NAMES, OUTPUT_TYPES, record_to_messages, TOPIC_CG,
                      TOPIC_COVARIANCE, TOPIC_DIAGNOSTICS, TOPIC_INNOVATION,
                      TOPIC_MISALIGNMENT, TOPIC_RATES, TOPIC_STATE)
from .stamps import flight_epoch, ns_text, ns_to_sec, ns_to_sec_nanosec, sec_to_ns, \
    sec_to_sec_nanosec, sec_to_stamp, stamp_to_ns, stamp_to_sec

__all__ = [
    'AdapterError', 'BODY_FRAME', 'command_to_joint_state', 'decode_imu_cdr',
    'decode_joint_state_cdr', 'diagonal_variances',
    'diagnostics_to_msg', 'EstimateMessages', 'import_types', 'imu_to_event',
    'INNOVATION_NAMES', 'iru_event', 'joint_state_to_event', 'MAX_ACCEL', 'MAX_RATE',
    'MAX_VARIANCE', 'OUTPUT_TYPES',
    'flight_epoch', 'ns_text', 'ns_to_sec', 'ns_to_sec_nanosec', 'record_to_messages',
    'sample_to_imu', 'sec_to_ns', 'sec_to_sec_nanosec', 'sec_to_stamp',
    'stamp_to_ns', 'stamp_to_sec', 'TOPIC_CG', 'TOPIC_COVARIANCE', 'TOPIC_DIAGNOSTICS',
    'TOPIC_INNOVATION', 'TOPIC_MISALIGNMENT', 'TOPIC_RATES', 'TOPIC_STATE', 'valve_event',
]
