# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Input messages decoded many at a time, straight from CDR bytes (offline reader).

An mcap chunk holds thousands of ``sensor_msgs/msg/Imu`` and
``sensor_msgs/msg/JointState`` messages, all laid out alike: after the header's
``frame_id`` every field sits at a fixed distance, up to CDR's alignment. Given where
each message lies in the chunk, :func:`imu_columns` and :func:`joint_state_columns` read
the fields of all of them with numpy (one gather per field group), apply the
adapters' checks (:mod:`msg_adapters.inputs`) element-wise, and build the same events
as the one-message decoders of :mod:`msg_adapters.cdr` would, as
:class:`~kew_estimator.core.columns.EventColumns` (the offline reader keeps them so up to the
encoder of the compiled loop).

Messages that are not plain little-endian CDR of the expected layout (another
encapsulation, a short or garbled message, a name list not seen before) are left to
the caller, which decodes them one at a time (``fallback`` in the results): there the
generic rosbags path takes over. Both paths are checked against each other in the
tests, on the same bytes.
"""
from __future__ import annotations

import struct
from collections import Counter
from typing import Optional, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from msg_adapters.inputs import MAX_ACCEL, MAX_RATE, MAX_VARIANCE

from kew_estimator.core.columns import EventColumns, iru_columns, valve_columns

_NS = 1_000_000_000
#: payload offset of angular_velocity in an Imu after the aligned frame_id: orientation
#: (4 doubles) and its covariance (9) come first; then rate (3), its covariance (9),
#: specific force (3) and its covariance (9), 24 doubles in all
_IMU_SKIP = 8 * 13
_IMU_BYTES = 8 * 24
_DIAG = [0, 4, 8]
_OFF = [1, 2, 3, 5, 6, 7]


def _gather(buf: np.ndarray, offsets: np.ndarray, size: int) -> np.ndarray:
    """Return the ``size`` bytes at each offset of ``buf`` as a (k, size) uint8 array."""
    if not len(offsets):
        return np.empty((0, size), np.uint8)
    return sliding_window_view(buf, size)[offsets]


def _headers(buf: np.ndarray, start: np.ndarray, length: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return which messages are little-endian CDR with a header, and its fields.

    Returns
    -------
    ok : ndarray of bool
        Encapsulation ``00 01`` and at least 16 bytes.
    ns : ndarray of int64
        ``header.stamp`` in ns (0 where not ok).
    slen : ndarray of int64
        Length field of ``header.frame_id`` (0 where not ok).
    """
    ok = length >= 16
    idx = np.flatnonzero(ok)
    head = _gather(buf, start[idx], 16)
    enc = (head[:, 0] == 0) & (head[:, 1] == 1)
    fields = np.ascontiguousarray(head[:, 4:16]).view('<u4')
    ns = np.zeros(len(start), np.int64)
    slen = np.zeros(len(start), np.int64)
    ns[idx] = fields[:, 0].view('<i4').astype(np.int64) * _NS + fields[:, 1]
    slen[idx] = fields[:, 2]
    ok[idx] = enc
    return ok, ns, slen


def _variances(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    :func:`msg_adapters.inputs.diagonal_variances` of each row-major 3x3 row.

    Returns
    -------
    known : ndarray of bool
        The diagonal is used (neither all zero nor implausible).
    garbage : ndarray of bool
        Neither all zero nor plausible (noted ``bad_*_covariance``).
    """
    zero = (cov == 0.0).all(axis=1)
    d = cov[:, _DIAG]
    good = ((d > 0.0) & (d <= MAX_VARIANCE)).all(axis=1) & (cov[:, _OFF] == 0.0).all(axis=1)
    return ~zero & good, ~zero & ~good


def imu_columns(buf: np.ndarray, start: np.ndarray, length: np.ndarray,
                notes: Optional[Counter] = None, rejected: Optional[Counter] = None,
                epoch_ns: int = 0) -> tuple[np.ndarray, EventColumns, np.ndarray]:
    """
    Decode ``sensor_msgs/msg/Imu`` messages lying in ``buf`` into IRU sample columns.

    Parameters
    ----------
    buf : ndarray of uint8
        The bytes holding the messages (a decompressed chunk).
    start, length : ndarray of int64
        Where each serialised message (with its 4-byte encapsulation header) begins,
        and its length.
    notes : Counter, optional
        Incremented under ``bad_gyro_covariance`` / ``bad_accel_covariance`` as
        :func:`msg_adapters.iru_event` would.
    rejected : Counter, optional
        Incremented under ``implausible`` for each sample refused as such.

    Returns
    -------
    pos : ndarray of int64
        The messages that became samples (refused ones and those left to the caller
        did not).
    columns : EventColumns
        Their samples, in the order of ``pos``.
    fallback : ndarray of bool
        Messages not decoded here (not little-endian CDR of the expected size).
    """
    ok, ns, slen = _headers(buf, start, length)
    # the fields after frame_id: CDR aligns the doubles to 8 from the payload start
    at = (12 + slen + 7) & ~7
    ok &= length - 4 - at >= 296
    idx = np.flatnonzero(ok)
    v = np.ascontiguousarray(_gather(buf, start[idx] + 4 + at[idx] + _IMU_SKIP,
                                     _IMU_BYTES)).view('<f8')
    rate, gcov, accel, acov = v[:, 0:3], v[:, 3:12], v[:, 12:15], v[:, 15:24]
    with np.errstate(invalid='ignore'):
        absurd = ((np.abs(rate) > MAX_RATE) & np.isfinite(rate)).any(axis=1) | \
            ((np.abs(accel) > MAX_ACCEL) & np.isfinite(accel)).any(axis=1)
    g_known, g_bad = _variances(gcov)
    a_known, a_bad = _variances(acov)
    keep = ~absurd
    if rejected is not None and absurd.any():
        rejected['implausible'] += int(absurd.sum())
    if notes is not None:
        nb_g, nb_a = int((g_bad & keep).sum()), int((a_bad & keep).sum())
        if nb_g:
            notes['bad_gyro_covariance'] += nb_g
        if nb_a:
            notes['bad_accel_covariance'] += nb_a
    k = np.flatnonzero(keep)
    # stamps as the one-message decoders make them: integer ns / 1e9, rounded once
    t = np.array([(n - epoch_ns) / _NS for n in ns[idx[k]].tolist()], dtype=np.float64)
    z = np.concatenate((rate[k], accel[k]), axis=1)
    var = np.concatenate((gcov[k][:, _DIAG], acov[k][:, _DIAG]), axis=1)
    known = np.stack((g_known[k], a_known[k]), axis=1)
    return idx[k], iru_columns(t, z, var, known), ~ok


def joint_state_columns(buf: np.ndarray, start: np.ndarray, length: np.ndarray,
                        sections: Sequence[tuple[bytes, tuple[str, ...], int]], epoch_ns: int = 0
                        ) -> tuple[np.ndarray, EventColumns, np.ndarray]:
    """
    Decode ``sensor_msgs/msg/JointState`` valve commands lying in ``buf`` as columns.

    Only messages whose ``name`` list is one of ``sections`` (byte for byte, as kept by
    :func:`msg_adapters.cdr.decode_joint_state_cdr`) and that hold one position per
    name are decoded here; they become ``ValveCommand(t, tuple(zip(names, positions)))``
    rows.

    Parameters
    ----------
    buf : ndarray of uint8
        The bytes holding the messages.
    start, length : ndarray of int64
        Where each serialised message begins, and its length.
    sections : sequence of (bytes, names, size)
        Known serialised ``name`` sections and the names they hold.

    Returns
    -------
    pos : ndarray of int64
        The messages decoded here, in increasing order.
    columns : EventColumns
        Their commands, in the order of ``pos``.
    fallback : ndarray of bool
        Messages not decoded here.
    """
    ok, ns, slen = _headers(buf, start, length)
    todo = ok.copy()
    rel = (12 + slen + 3) & ~3              # payload offset of the name section
    end = start + length
    got_pos: list[np.ndarray] = []
    got_cmd: list[list] = []
    for raw, names, size in sections:
        idx = np.flatnonzero(todo & (start + 4 + rel + size <= end))
        if not len(idx):
            continue
        pat = np.frombuffer(raw, np.uint8)
        same = (_gather(buf, start[idx] + 4 + rel[idx], size) == pat).all(axis=1)
        idx = idx[same]
        if not len(idx):
            continue
        count = len(names)
        at4 = (rel[idx] + size + 3) & ~3    # position count, then the aligned doubles
        at8 = (at4 + 4 + 7) & ~7
        s = start[idx]
        fits = s + 4 + at4 + 4 <= end[idx]
        npos = np.zeros(len(idx), np.int64)
        npos[fits] = np.ascontiguousarray(
            _gather(buf, s[fits] + 4 + at4[fits], 4)).view('<u4')[:, 0]
        good = fits & (npos == count) & (s + 4 + at8 + 8 * count <= end[idx])
        idx, at8 = idx[good], at8[good]
        if not len(idx):
            continue
        if count:
            # each message's positions as bytes: valve commands repeat, and equal bytes
            # are equal commands (NaN and -0.0 included)
            raw_pos = np.ascontiguousarray(_gather(buf, start[idx] + 4 + at8, 8 * count)
                                           ).view(f'V{8 * count}')[:, 0].tolist()
        else:
            raw_pos = [b''] * len(idx)
        get = _COMMANDS.get
        got_pos.append(idx)
        got_cmd.append([get((names, p)) or _commands(names, p) for p in raw_pos])
        todo[idx] = False
    if not got_pos:
        return np.zeros(0, np.int64), EventColumns.empty(), todo | ~ok
    pos = np.concatenate(got_pos)
    commands = [c for part in got_cmd for c in part]
    order = np.argsort(pos, kind='stable')
    t = np.array([(n - epoch_ns) / _NS for n in ns[pos[order]].tolist()],
                 dtype=np.float64)
    cols = valve_columns(t, [commands[i] for i in order.tolist()])
    return pos[order], cols, todo | ~ok


#: (names, position bytes) -> the commands tuple (shared: tuples are immutable)
_COMMANDS: dict[tuple[tuple[str, ...], bytes], tuple] = {}


def _commands(names: tuple[str, ...], raw: bytes) -> tuple:
    """Return ``tuple(zip(names, positions))`` of little-endian float64 ``raw``."""
    if len(_COMMANDS) > 65536:
        _COMMANDS.clear()
    got = _COMMANDS[names, raw] = tuple(zip(names, struct.unpack(f'<{len(names)}d', raw)))
    return got
