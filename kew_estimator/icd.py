# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The interface control document's names, in one place.

Topic names, frames, message types, thruster and state names (ICD sections 1 and 5),
and what each kind of state is: its unit and the scale a person reads it in. Every
other module (core, adapters, writers, node, report, monitor) takes these from here.
Nothing here imports anything of the project.
"""
from __future__ import annotations

from typing import NamedTuple

# --- thrusters (ICD section 1) -------------------------------------------------------
ACS_NAMES = ('acs1', 'acs2', 'acs3', 'acs4')
DIVERT_NAMES = ('dvt1', 'dvt2', 'dvt3', 'dvt4')
#: every valve, in the order of the model's thrust vectors (acs1..acs4, dvt1..dvt4)
VALVE_NAMES = ACS_NAMES + DIVERT_NAMES
#: each divert thruster's in-plane misalignment (pitch plane for 1/3, yaw plane for 2/4)
IN_PLANE = {1: 'dtheta1', 2: 'dpsi2', 3: 'dtheta3', 4: 'dpsi4'}
#: and its roll-plane misalignment
ROLL_PLANE = {1: 'dphi1', 2: 'dphi2', 3: 'dphi3', 4: 'dphi4'}
#: all eight misalignments, in the model's order
MISALIGNMENT_NAMES = ('dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3', 'dphi3', 'dpsi4',
                      'dphi4')
RATE_NAMES = ('p', 'q', 'r')
CG_NAMES = ('x_cg', 'y_cg', 'z_cg')
#: IRU measurement rows: mean body rate then mean specific force
MEASUREMENT_NAMES = ('p', 'q', 'r', 'fx', 'fy', 'fz')

#: the live node's name (ICD section 5.1)
NODE_NAME = 'kew_estimator'

# --- frames ----------------------------------------------------------------------------
BODY_FRAME = 'kew_body'
IRU_FRAME = 'kew_iru'

# --- topics (ICD section 5; names of a node without a namespace) -----------------------
TOPIC_IRU = '/kew/iru'
TOPIC_VALVE = '/kew/valve_cmd'
TOPIC_CG = '/kew/estimate/cg'
TOPIC_MISALIGNMENT = '/kew/estimate/misalignment/dvt{}'
TOPIC_TORQUE = '/kew/estimate/disturbance_torque/dvt{}'
TOPIC_STATE = '/kew/estimate/state'
TOPIC_COVARIANCE = '/kew/estimate/covariance'
TOPIC_RATES = '/kew/estimate/rates'
TOPIC_INNOVATION = '/kew/estimate/innovation'
TOPIC_DIAGNOSTICS = '/diagnostics'
#: name of the filter's diagnostic status
DIAGNOSTIC_NAME = 'kew_estimator: filter'

# --- message types ---------------------------------------------------------------------
T_IMU = 'sensor_msgs/msg/Imu'
T_JOINT_STATE = 'sensor_msgs/msg/JointState'
T_POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
T_VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
T_F64_ARRAY = 'std_msgs/msg/Float64MultiArray'
T_DIAG_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
#: the input topics and their types
INPUT_TOPICS = {TOPIC_IRU: T_IMU, TOPIC_VALVE: T_JOINT_STATE}


# --- states ----------------------------------------------------------------------------
class StateKind(NamedTuple):
    """
    What one kind of filter state is, for everything that shows or stores it.

    Attributes
    ----------
    name : str
        ``rate``, ``cg``, ``misalignment``, ``torque``, ``thrust_factor``, ``flex``,
        ``flex_velocity``.
    unit : str
        SI unit of the state's value.
    display_unit : str
        Unit a person reads it in.
    display_scale : float
        Factor from ``unit`` to ``display_unit``.
    parameter : bool
        Whether it is one of the parameters the reduction is for (c.g. offsets,
        misalignments or, rate-only, torques), as against rates and nuisance states.
    """

    name: str
    unit: str
    display_unit: str
    display_scale: float
    parameter: bool


STATE_KINDS = {
    'rate': StateKind('rate', 'rad/s', 'mrad/s', 1e3, False),
    'cg': StateKind('cg', 'm', 'mm', 1e3, True),
    'misalignment': StateKind('misalignment', 'rad', 'mrad', 1e3, True),
    'torque': StateKind('torque', 'N m', 'N m', 1.0, True),
    'thrust_factor': StateKind('thrust_factor', '1', '%', 1e2, False),
    'flex': StateKind('flex', 'rad', 'urad', 1e6, False),
    'flex_velocity': StateKind('flex_velocity', 'm/s', 'mm/s', 1e3, False),
}


def state_kind(name: str) -> StateKind:
    """
    Return the kind of the state called ``name``.

    Parameters
    ----------
    name : str
        A state name of ``Params.state_names`` (``p``, ``x_cg``, ``dtheta1``,
        ``k_dvt1``, ``flex_dvt1_x``, ``flexv_dvt1_x``, ``torque_x_dvt1``).

    Returns
    -------
    StateKind

    Raises
    ------
    KeyError
        For a name that is no state.
    """
    if name in RATE_NAMES:
        return STATE_KINDS['rate']
    if name in CG_NAMES:
        return STATE_KINDS['cg']
    if name in MISALIGNMENT_NAMES:
        return STATE_KINDS['misalignment']
    for prefix, kind in (('torque_', 'torque'), ('k_', 'thrust_factor'),
                         ('flexv_', 'flex_velocity'), ('flex_', 'flex')):
        if name.startswith(prefix):
            return STATE_KINDS[kind]
    raise KeyError(f'no state named {name!r}')
