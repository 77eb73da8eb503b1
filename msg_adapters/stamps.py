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


# --- flight epoch ----------------------------------------------------------------------
# Inside the core, times are float seconds from a flight epoch (a whole second near the
# first stamp), where a float64 resolves far below a nanosecond for any flight; at the
# boundaries they are integer nanoseconds, so a stamp survives the round trip exactly:
# ``sec_to_ns(ns_to_sec(ns, e), e) == ns``.

def flight_epoch(ns: int) -> int:
    """
    Return the whole second at or before a stamp, as the epoch of a flight.

    Parameters
    ----------
    ns : int
        A stamp of the flight (usually its first), ns.

    Returns
    -------
    int
        ns, a multiple of 1e9.
    """
    return (int(ns) // NS_PER_S) * NS_PER_S


def ns_to_sec(ns: int, epoch_ns: int = 0) -> float:
    """
    Return a stamp as float seconds from ``epoch_ns``, correctly rounded.

    Parameters
    ----------
    ns : int
        Stamp, ns.
    epoch_ns : int
        Flight epoch, ns (0: seconds on the stamp's own clock).

    Returns
    -------
    float
        ``(ns - epoch_ns) / 1e9``.
    """
    return (ns - epoch_ns) / NS_PER_S


def sec_to_ns(t: float, epoch_ns: int = 0) -> int:
    """
    Return the stamp nearest float seconds ``t`` from ``epoch_ns``, ns.

    Parameters
    ----------
    t : float
        Finite seconds from the epoch.
    epoch_ns : int
        Flight epoch, ns.

    Returns
    -------
    int
        ``epoch_ns`` plus ``t`` rounded to the nearest nanosecond.

    Raises
    ------
    ValueError
        When ``t`` is not finite.
    """
    sec, nanosec = sec_to_sec_nanosec(t)
    return epoch_ns + sec * NS_PER_S + nanosec


def ns_to_sec_nanosec(ns: int) -> tuple[int, int]:
    """Split integer nanoseconds into ``(sec, nanosec)`` with ``nanosec`` in [0, 1e9)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return sec, nanosec


def ns_text(ns: int) -> str:
    """
    Return integer nanoseconds as exact decimal seconds, e.g. ``1765000000.02``.

    Trailing zeros of the fraction are dropped (one digit stays: ``1765000000.0``), so a
    stamp reads back exactly as a decimal and, as a float, as the float nearest it.
    """
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if sec < 0 and nanosec:
        # -1.5 s is divmod (-2, 5e8): the text needs sign and magnitude
        sec, nanosec = sec + 1, NS_PER_S - nanosec
        return f'-{-sec}.{f"{nanosec:09d}".rstrip("0")}'
    frac = f'{nanosec:09d}'.rstrip('0') or '0'
    return f'{sec}.{frac}'
