# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
ROS time stamps to float seconds and back.

Stamps are epoch-based (about 1.7e9 s), where a float64 resolves about 0.24 us, so
the conversions go through integer nanoseconds and round once: ``stamp_to_sec`` returns
the float nearest the stamp, and ``sec_to_stamp`` the stamp nearest the float, so
``stamp_to_sec(sec_to_stamp(t, Time)) == t`` for every finite ``t``.
"""
from __future__ import annotations

import math
from typing import Any

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Any) -> int:
    """
    Return a ``builtin_interfaces/Time``-like stamp as integer nanoseconds.

    Parameters
    ----------
    stamp : object
        Anything with integer ``sec`` and ``nanosec`` attributes.

    Returns
    -------
    int
        ``sec * 1e9 + nanosec``.
    """
    return stamp.sec * NS_PER_S + stamp.nanosec


def stamp_to_sec(stamp: Any) -> float:
    """
    Return a stamp as float seconds, correctly rounded.

    Parameters
    ----------
    stamp : object
        Anything with integer ``sec`` and ``nanosec`` attributes.

    Returns
    -------
    float
        Seconds on the stamp's clock.
    """
    return stamp_to_ns(stamp) / NS_PER_S


def sec_to_sec_nanosec(t: float) -> tuple[int, int]:
    """
    Split float seconds into the nearest (sec, nanosec) pair.

    Parameters
    ----------
    t : float
        Finite seconds.

    Returns
    -------
    tuple of int
        ``sec`` (floor) and ``nanosec`` in [0, 1e9).

    Raises
    ------
    ValueError
        When ``t`` is not finite.
    """
    if not math.isfinite(t):
        raise ValueError(f'cannot stamp a non-finite time {t!r}')
    sec = math.floor(t)
    # t - floor(t) is exact in binary floating point, so only the scaling rounds
    nanosec = round((t - sec) * NS_PER_S)
    if nanosec >= NS_PER_S:
        sec, nanosec = sec + 1, nanosec - NS_PER_S
    return int(sec), int(nanosec)


def sec_to_stamp(t: float, time_type: Any) -> Any:
    """
    Build a ``builtin_interfaces/msg/Time`` of class ``time_type`` from float seconds.

    Parameters
    ----------
    t : float
        Finite seconds.
    time_type : type
        The rclpy or rosbags ``Time`` class (keyword construction).

    Returns
    -------
    object
        ``time_type(sec=..., nanosec=...)``.
    """
    sec, nanosec = sec_to_sec_nanosec(t)
    return time_type(sec=sec, nanosec=nanosec)
