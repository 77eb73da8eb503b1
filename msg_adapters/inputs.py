# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Input messages (ICD section 5) to core events.

Works on anything with the ROS field names, so rclpy message objects and rosbags
dataclasses convert identically. Message-level faults (wrong array length, name and
position of different lengths, non-numeric fields) raise :class:`AdapterError` with a
short ``reason`` the caller counts; values themselves (non-finite rates, unknown valve
names, commands out of range) are left for the estimator to judge, so that every
rejection reason is counted in one place. The one exception is a finite IRU value
beyond any inertial sensor's range (:data:`MAX_RATE`, :data:`MAX_ACCEL`), refused as
``implausible``: the filter has no gate by default, and one such sample would overflow
its state and covariance.

Covariances: all zero means unknown (``None``). Diagonal, positive, finite variances
up to :data:`MAX_VARIANCE` are passed on. Anything else (non-finite, negative, absurd,
off-diagonal terms, a partly zero diagonal) is treated as unknown too, and noted in the
optional ``notes`` counter under ``bad_gyro_covariance`` / ``bad_accel_covariance``:
a sample with a garbage covariance is still a good sample.
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Optional, Sequence

from kew_estimator.core.events import IruSample, ValveCommand

from .stamps import NS_PER_S

#: Largest plausible variance per axis ((rad/s)^2 or (m/s^2)^2); above it is garbage.
MAX_VARIANCE = 1.0e6
#: rad/s per axis; gyros of tactical IRUs saturate at 20..70 rad/s
MAX_RATE = 100.0
#: m/s^2 per axis (about 1000 g); accelerometers saturate well below
MAX_ACCEL = 1.0e4
_NUMERIC_ERRORS = (AttributeError, TypeError, ValueError, OverflowError)
_DIAG = (0, 4, 8)
_OFF = (1, 2, 3, 5, 6, 7)


class AdapterError(ValueError):
    """
    A message that cannot become an event.

    Attributes
    ----------
    reason : str
        Counter key, e.g. ``malformed`` or ``valve_length_mismatch``.
    detail : str
        One line for a log.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


def _floats(seq: Any, n: Optional[int], what: str) -> list[float]:
    """Return ``seq`` as a list of floats, checking its length when ``n`` is given."""
    try:
        vals = seq.tolist() if hasattr(seq, 'tolist') else list(seq)
    except TypeError:
        raise AdapterError('malformed', f'{what} is not an array') from None
    if n is not None and len(vals) != n:
        raise AdapterError('malformed', f'{what} has {len(vals)} elements, expected {n}')
    try:
        return [float(v) for v in vals]
    except _NUMERIC_ERRORS:
        raise AdapterError('malformed', f'{what} is not numeric') from None


def _vector(v: Any, what: str) -> tuple[float, float, float]:
    try:
        return (float(v.x), float(v.y), float(v.z))
    except _NUMERIC_ERRORS:
        raise AdapterError('malformed', f'{what} is not a numeric vector') from None


Variances = Optional[tuple[float, float, float]]


def diagonal_variances(cov: Sequence[float]) -> tuple[Variances, bool]:
    """
    Interpret a row-major 3x3 covariance per the ICD.

    Parameters
    ----------
    cov : sequence of 9 float
        Row-major covariance.

    Returns
    -------
    variances : tuple of 3 float or None
        The diagonal when it is plausible, None when unknown.
    garbage : bool
        True when the covariance was neither all zero nor plausible.
    """
    if not any(cov):
        return None, False
    diag = (cov[0], cov[4], cov[8])
    for d in diag:
        if not (0.0 < d <= MAX_VARIANCE):   # False for NaN too
            return None, True
    for i in _OFF:
        if cov[i] != 0.0:
            return None, True
    return diag, False


def iru_event(t: float, rate: tuple[float, float, float], accel: tuple[float, float, float],
              gyro_cov: Sequence[float], accel_cov: Sequence[float],
              receipt: Optional[float] = None,
              notes: Optional[Counter] = None) -> IruSample:
    """
    Build an :class:`IruSample` from decoded fields (shared by all decoders).

    Parameters
    ----------
    t : float
        ``header.stamp`` in s.
    rate, accel : tuple of 3 float
        ``angular_velocity`` (rad/s) and ``linear_acceleration`` (m/s^2).
    gyro_cov, accel_cov : sequence of 9 float
        The message's covariance fields, row-major.
    receipt : float, optional
        Receipt time, s.
    notes : Counter, optional
        Incremented under ``bad_gyro_covariance`` / ``bad_accel_covariance``.

    Returns
    -------
    IruSample
        The event.

    Raises
    ------
    AdapterError
        ``implausible`` for a finite rate or specific force beyond :data:`MAX_RATE` or
        :data:`MAX_ACCEL` (non-finite values are the estimator's ``non_finite``).
    """
    for v in rate:
        if abs(v) > MAX_RATE and v - v == 0.0:   # finite and absurd
            raise AdapterError('implausible', f'rate {v!r} rad/s beyond any IRU range')
    for v in accel:
        if abs(v) > MAX_ACCEL and v - v == 0.0:
            raise AdapterError('implausible',
                               f'specific force {v!r} m/s^2 beyond any IRU range')
    gv, bad_g = diagonal_variances(gyro_cov)
    av, bad_a = diagonal_variances(accel_cov)
    if notes is not None and (bad_g or bad_a):
        if bad_g:
            notes['bad_gyro_covariance'] += 1
        if bad_a:
            notes['bad_accel_covariance'] += 1
    return IruSample(t, rate, accel, gv, av, receipt)


def imu_to_event(msg: Any, receipt: Optional[float] = None,
                 notes: Optional[Counter] = None, epoch_ns: int = 0) -> IruSample:
    """
    Convert a ``sensor_msgs/msg/Imu`` (rclpy or rosbags) into an :class:`IruSample`.

    Parameters
    ----------
    msg : object
        The message.
    receipt : float, optional
        Receipt time on the receiver's clock, s.
    notes : Counter, optional
        Counts garbage covariances (see the module docstring).
    epoch_ns : int
        Flight epoch, ns: the event's time is seconds from it
        (:func:`~msg_adapters.stamps.ns_to_sec`).

    Returns
    -------
    IruSample
        The event; values are not judged here.

    Raises
    ------
    AdapterError
        ``malformed`` for a missing field, a wrong array length or non-numeric data.
    """
    try:
        stamp = msg.header.stamp
        t = (int(stamp.sec) * NS_PER_S + int(stamp.nanosec) - epoch_ns) / NS_PER_S
    except _NUMERIC_ERRORS:
        raise AdapterError('malformed', 'header.stamp is not a time') from None
    try:
        gyro_cov_raw = msg.angular_velocity_covariance
        accel_cov_raw = msg.linear_acceleration_covariance
    except AttributeError:
        raise AdapterError('malformed', 'covariance fields missing') from None
    rate = _vector(getattr(msg, 'angular_velocity', None), 'angular_velocity')
    accel = _vector(getattr(msg, 'linear_acceleration', None), 'linear_acceleration')
    gcov = _floats(gyro_cov_raw, 9, 'angular_velocity_covariance')
    acov = _floats(accel_cov_raw, 9, 'linear_acceleration_covariance')
    return iru_event(t, rate, accel, gcov, acov, receipt, notes)


def valve_event(t: float, names: Sequence[Any], positions: Sequence[Any],
                receipt: Optional[float] = None) -> ValveCommand:
    """
    Build a :class:`ValveCommand` from decoded ``name`` and ``position`` arrays.

    Parameters
    ----------
    t : float
        ``header.stamp`` in s.
    names : sequence of str
        Valve names (not validated: the estimator counts unknown names).
    positions : sequence of float
        Commands, one per name.
    receipt : float, optional
        Receipt time, s.

    Returns
    -------
    ValveCommand
        The event.

    Raises
    ------
    AdapterError
        ``valve_length_mismatch`` when the arrays differ in length, ``malformed`` when a
        name is not a string or a command is not a number.
    """
    if len(names) != len(positions):
        raise AdapterError('valve_length_mismatch',
                           f'{len(names)} names but {len(positions)} positions')
    for n in names:
        if not isinstance(n, str):
            raise AdapterError('malformed', f'valve name {n!r} is not a string')
    vals = _floats(positions, None, 'position')
    return ValveCommand(t, tuple(zip(names, vals)), receipt)


def joint_state_to_event(msg: Any, receipt: Optional[float] = None,
                         epoch_ns: int = 0) -> ValveCommand:
    """
    Convert a ``sensor_msgs/msg/JointState`` valve command into a :class:`ValveCommand`.

    Parameters
    ----------
    msg : object
        The message (rclpy or rosbags).
    receipt : float, optional
        Receipt time on the receiver's clock, s.
    epoch_ns : int
        Flight epoch, ns (as :func:`imu_to_event`).

    Returns
    -------
    ValveCommand
        ``(name, value)`` pairs in message order.

    Raises
    ------
    AdapterError
        See :func:`valve_event`; ``malformed`` also for a missing field.
    """
    try:
        stamp = msg.header.stamp
        t = (int(stamp.sec) * NS_PER_S + int(stamp.nanosec) - epoch_ns) / NS_PER_S
        names = list(msg.name)
        positions = msg.position
        positions = positions.tolist() if hasattr(positions, 'tolist') else list(positions)
    except _NUMERIC_ERRORS:
        raise AdapterError('malformed', 'not a JointState with header, name and position') \
            from None
    return valve_event(t, names, positions, receipt)


def _header(types: Any, t: float, frame_id: str) -> Any:
    from .stamps import sec_to_sec_nanosec

    sec, nanosec = sec_to_sec_nanosec(t)
    Header = types['std_msgs/msg/Header']
    kw: dict[str, Any] = {'stamp': types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                          'frame_id': frame_id}
    if 'seq' in getattr(Header, '__dataclass_fields__', ()):   # ROS 1 type store
        kw['seq'] = 0
    return Header(**kw)


def sample_to_imu(sample: IruSample, types: Any, frame_id: str = 'kew_iru') -> Any:
    """
    Build the ``sensor_msgs/msg/Imu`` of an :class:`IruSample` (simulator, tests, replay).

    Parameters
    ----------
    sample : IruSample
        The sample; ``None`` variances become all-zero covariances.
    types : Mapping
        Type name to class (rosbags type store ``types`` or rclpy classes).
    frame_id : str
        ``header.frame_id`` (the ICD's is ``kew_iru``).

    Returns
    -------
    object
        The message; ``orientation_covariance[0] = -1`` (no orientation).
    """
    import numpy as np

    V3 = types['geometry_msgs/msg/Vector3']
    ocov = np.zeros(9)
    ocov[0] = -1.0
    gcov = np.zeros(9)
    acov = np.zeros(9)
    if sample.gyro_var is not None:
        gcov[[0, 4, 8]] = sample.gyro_var
    if sample.accel_var is not None:
        acov[[0, 4, 8]] = sample.accel_var
    return types['sensor_msgs/msg/Imu'](
        header=_header(types, sample.t, frame_id),
        orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ocov,
        angular_velocity=V3(x=float(sample.rate[0]), y=float(sample.rate[1]),
                            z=float(sample.rate[2])),
        angular_velocity_covariance=gcov,
        linear_acceleration=V3(x=float(sample.accel[0]), y=float(sample.accel[1]),
                               z=float(sample.accel[2])),
        linear_acceleration_covariance=acov)


def command_to_joint_state(cmd: ValveCommand, types: Any) -> Any:
    """
    Build the ``sensor_msgs/msg/JointState`` of a :class:`ValveCommand`.

    Parameters
    ----------
    cmd : ValveCommand
        The commands.
    types : Mapping
        Type name to class.

    Returns
    -------
    object
        The message (empty ``velocity`` and ``effort``).
    """
    import numpy as np

    return types['sensor_msgs/msg/JointState'](
        header=_header(types, cmd.t, ''), name=[n for n, _ in cmd.commands],
        position=np.array([v for _, v in cmd.commands], dtype=np.float64),
        velocity=np.empty(0), effort=np.empty(0))
