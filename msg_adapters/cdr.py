# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Little-endian CDR ``Imu`` and ``JointState`` messages unpacked straight from their bytes.

What every ROS 2 recorder and publisher writes, in ROS 2 Jazzy's layouts; the live node
(serialized subscriptions) and the bag reader use these, and fall back to the generic
deserialiser (rclpy's or rosbags') when a decoder returns None. The tests hold both to
rosbags' deserialiser. :mod:`kew_estimator.io.cdrbatch` decodes the same layouts a few
thousand messages at a time, sharing the ``name`` lists learnt here.
"""
from __future__ import annotations

import struct
from typing import Optional

from .stamps import NS_PER_S

_U32 = struct.Struct('<I')
_HDR = struct.Struct('<iII')        # sec, nanosec, frame_id length
_IMU_TAIL = struct.Struct('<37d')   # orientation(4), cov(9), av(3), cov(9), la(3), cov(9)
_CDR_LE = (b'\x00\x01\x00\x00', b'\x00\x01')


def decode_imu_cdr(raw: bytes | memoryview, epoch_ns: int = 0) -> Optional[tuple]:
    """
    Unpack a little-endian CDR ``sensor_msgs/msg/Imu``.

    Parameters
    ----------
    raw : bytes
        Serialised message with its 4-byte encapsulation header.
    epoch_ns : int
        Flight epoch, ns: ``t`` is seconds from it.

    Returns
    -------
    tuple or None
        ``(t, rate, accel, gyro_cov, accel_cov)``, or None when the data is not plain
        little-endian CDR of the expected size (use the generic decoder then).
    """
    if bytes(raw[:2]) != b'\x00\x01' or len(raw) < 16:
        return None
    sec, nsec, slen = _HDR.unpack_from(raw, 4)
    pos = 12 + slen
    pos = (pos + 7) & ~7
    if len(raw) - 4 - pos < 296:
        return None
    v = _IMU_TAIL.unpack_from(raw, 4 + pos)
    return ((sec * NS_PER_S + nsec - epoch_ns) / NS_PER_S, v[13:16], v[25:28], v[16:25], v[28:37])


#: recently seen ``name`` sections of JointState messages: (bytes, names, length)
_NAME_SECTIONS: list[tuple[bytes, tuple[str, ...], int]] = []
NAME_SECTIONS_MAX = 8


def _names_cdr(body: memoryview, pos: int) -> tuple[tuple[str, ...], int]:
    """
    Return the ``string[]`` at ``pos`` of a CDR body and the position after it.

    Valve commands repeat the same few name lists, so the bytes of recent ones are kept:
    when the message holds the same bytes at ``pos``, it holds the same names.
    """
    for raw, names, size in _NAME_SECTIONS:
        if body[pos:pos + size] == raw:
            return names, pos + size
    start = pos
    (count,) = _U32.unpack_from(body, pos)
    pos += 4
    out = []
    for _ in range(count):
        pos = (pos + 3) & ~3
        (n,) = _U32.unpack_from(body, pos)
        out.append(bytes(body[pos + 4:pos + 3 + n]).decode())
        pos += 4 + n
    names = tuple(out)
    if len(_NAME_SECTIONS) >= NAME_SECTIONS_MAX:
        del _NAME_SECTIONS[0]
    _NAME_SECTIONS.append((bytes(body[start:pos]), names, pos - start))
    return names, pos


def decode_joint_state_cdr(raw: bytes | memoryview, epoch_ns: int = 0) -> Optional[tuple]:
    """
    Unpack ``header.stamp``, ``name`` and ``position`` of a little-endian CDR JointState.

    Parameters
    ----------
    raw : bytes
        Serialised message with its 4-byte encapsulation header.
    epoch_ns : int
        Flight epoch, ns: ``t`` is seconds from it.

    Returns
    -------
    tuple or None
        ``(t, names, positions)`` (names a tuple of str, positions a tuple of float),
        or None when not plain little-endian CDR.
    """
    if bytes(raw[:2]) != b'\x00\x01' or len(raw) < 16:
        return None
    try:
        body = memoryview(raw)[4:]
        sec, nsec, slen = _HDR.unpack_from(body, 0)
        names, pos = _names_cdr(body, (12 + slen + 3) & ~3)
        pos = (pos + 3) & ~3
        (npos,) = _U32.unpack_from(body, pos)
        pos = (pos + 4 + 7) & ~7
        positions = struct.unpack_from(f'<{npos}d', body, pos) if npos else ()
    except (struct.error, UnicodeDecodeError):
        return None
    return ((sec * NS_PER_S + nsec - epoch_ns) / NS_PER_S, names, positions)
