# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Template serialisation of the per-record estimate messages (offline ``estimates.mcap``).

Within one reduction the estimate messages of every record have the same layout: the
state names, the frame id and the array lengths never change, so every CDR field sits
at the same byte offset in every record, and so does every field of the MCAP Message
records that carry them. :class:`RecordFramer` therefore serialises the messages of one
placeholder record once with rosbags (through :class:`~msg_adapters.EstimateMessages`,
the builder the live node uses), finds where each value landed, and per record copies
the new values' bytes into that template with one numpy gather.

Values are located by serialising a *sentinel* record whose every number is distinct
(a collision between two 8-byte patterns makes the template refuse itself), then the
template is checked byte for byte against rosbags on a second, unrelated record with
NaNs, negative variances and another stamp. If anything differs, or a record does not
have the layout of the template (other array sizes), the generic path is used:
:meth:`RecordFramer.reference` builds the messages and serialises them with rosbags.
"""
from __future__ import annotations

import struct
from types import SimpleNamespace
from typing import Any, Optional, Sequence

import numpy as np

from msg_adapters.stamps import ns_to_sec_nanosec, sec_to_ns

from kew_estimator.io.mcapwriter import frame_message

_STAMP = struct.Struct('<iI')
#: byte offset of the sequence in an MCAP Message record (log and publish time follow)
_SEQ_AT = 11
#: the sequence, log time and publish time of a Message record, packed as in the record
_MSG_FIELDS = np.dtype([('seq', '<u4'), ('log', '<u8'), ('pub', '<u8')])


def cdr_bytes(typestore: Any, msgdef: Any, msg: Any) -> bytes:
    """
    Serialise ``msg`` as little-endian CDR with its 4-byte encapsulation header.

    Parameters
    ----------
    typestore : rosbags Typestore
        Store that defines the message's type.
    msgdef : rosbags Msgdef
        ``typestore.get_msgdef(typename)``.
    msg : object
        The message.

    Returns
    -------
    bytes
        What ROS 2 publishes and records.
    """
    size = 4 + msgdef.getsize_cdr(0, msg, typestore)
    buf = bytearray(size)
    buf[1] = 1          # CDR little endian encapsulation
    msgdef.serialize_cdr_le(memoryview(buf)[4:], 0, msg, typestore)
    return bytes(buf)


class RecordFramer:
    """
    The MCAP Message records of one record's estimate messages, from a byte template.

    Parameters
    ----------
    messages : msg_adapters.EstimateMessages
        Builds the messages (rosbags types); its :meth:`topics` give the order.
    typestore : rosbags Typestore
        Serialises them.
    channel_ids : sequence of int
        MCAP channel of each topic, in the order of ``messages.topics()``.

    Attributes
    ----------
    ok : bool
        Whether the template reproduced rosbags' bytes; when False, :meth:`frame`
        always takes the generic path.
    layout : list of (int, int, int)
        Channel id, start and end of every Message record in a block.
    count : int
        Messages per record.
    """

    def __init__(self, messages: Any, typestore: Any, channel_ids: Sequence[int]) -> None:
        self.messages = messages
        self.typestore = typestore
        topics = messages.topics()
        if len(topics) != len(channel_ids):
            raise ValueError('one channel id per estimate topic is needed')
        self._defs = [typestore.get_msgdef(typename) for _, typename in topics]
        self.channel_ids = list(channel_ids)
        self.count = len(topics)
        self.n = len(messages.state_names)
        self.ok = False
        self.layout: list[tuple[int, int, int]] = []
        n = self.n
        # float sources, in this order: x, sigma, P (row-major), innovation, sigma of S
        self._nf = 2 * n + n * n + 12
        # then the stamp (int32 sec, uint32 nanosec) and, per message, the three fields of
        # its Message record that follow one another: sequence (uint32), log and publish
        # time (uint64), so that each message's 20 bytes are copied in one run
        self._hdr = 8 * self._nf + 8
        self._width = self._hdr + 20 * self.count
        self._width += -self._width % 8
        self._src = np.zeros(self._width, np.uint8)
        self._f = self._src[:8 * self._nf].view('<f8')
        self._ints = struct.Struct('<iI' + 'IQQ' * self.count)
        try:
            self._build()
            self.ok = self._verify()
        except (ValueError, TypeError, struct.error):
            self.ok = False

    # --- generic path -------------------------------------------------------------------
    def reference(self, record: Any, log_time: int, sequence: int) -> bytes:
        """
        Return the block of Message records built and serialised by rosbags.

        Parameters
        ----------
        record : Record
            The estimator's record.
        log_time : int
            ns; log and publish time of every message.
        sequence : int
            Sequence number of the first message (the others follow).

        Returns
        -------
        bytes
            The records back to back, in the order of ``messages.topics()``.
        """
        ts = self.typestore
        parts = []
        for i, ((_, msg), msgdef) in enumerate(zip(self.messages.build(record), self._defs)):
            parts.append(frame_message(self.channel_ids[i], sequence + i, log_time, log_time,
                                       cdr_bytes(ts, msgdef, msg)))
        return b''.join(parts)

    # --- template -----------------------------------------------------------------------
    def _fill(self, t: float, x: np.ndarray, sigma: np.ndarray, P: np.ndarray,
              innovation: np.ndarray, s_sigma: np.ndarray, log_time: int,
              sequence: int) -> None:
        np.concatenate((x, sigma, P.reshape(-1), innovation, s_sigma), out=self._f)
        sec, nanosec = ns_to_sec_nanosec(sec_to_ns(t, self.messages.epoch_ns))
        fields = []
        for i in range(self.count):
            fields += ((sequence + i) & 0xFFFFFFFF, log_time, log_time)
        self._ints.pack_into(self._src, 8 * self._nf, sec, nanosec, *fields)

    def _build(self) -> None:
        n = self.n
        rng = np.random.default_rng(20260101)
        # distinct, positive, irregular numbers: no two share their 8 bytes
        m = n + n * n + 12          # x, P, innovation, diagonal of S
        vals = 1.0 + rng.permutation(m).astype(float) / m + rng.uniform(0.0, 1e-6, m)
        x, P = vals[:n], vals[n:n + n * n].reshape(n, n)
        innov = vals[n + n * n:n + n * n + 6]
        S = np.full((6, 6), np.nan)
        S[np.diag_indices(6)] = vals[n + n * n + 6:]
        # a time that fits a stamp whatever the epoch (times are seconds from it)
        rec = SimpleNamespace(t=123456.1234567, x=x, P=P, innovation=innov, S=S)
        log_time, sequence = 0x1357_9BDF_2468_ACE0, 0x2468_ACE1
        block = self.reference(rec, log_time, sequence)
        self._fill(rec.t, x, np.sqrt(np.diagonal(P)), P, innov, np.sqrt(np.diagonal(S)),
                   log_time, sequence)
        src = self._src.tobytes()
        dst_idx: list[int] = []
        src_idx: list[int] = []
        taken = bytearray(len(block))

        def place(dst: int, srcpos: int, size: int) -> None:
            if any(taken[dst:dst + size]):
                raise ValueError('template: two values at one place')
            taken[dst:dst + size] = b'\x01' * size
            dst_idx.extend(range(dst, dst + size))
            src_idx.extend(range(srcpos, srcpos + size))

        for j in range(self._nf):
            pattern = src[8 * j:8 * j + 8]
            at = block.find(pattern)
            while at >= 0:
                place(at, 8 * j, 8)
                at = block.find(pattern, at + 1)
        stamp = src[8 * self._nf:8 * self._nf + 8]
        # frames: walk the Message records of the block
        pos = 0
        for i in range(self.count):
            (length,) = struct.unpack_from('<Q', block, pos + 1)
            end = pos + 9 + length
            self.layout.append((self.channel_ids[i], pos, end))
            place(pos + _SEQ_AT, self._hdr + 20 * i, 20)      # sequence, log, publish
            at = block.find(stamp, pos, end)      # none in Float64MultiArray
            if at >= 0:
                if block.find(stamp, at + 1, end) >= 0:
                    raise ValueError('template: two stamps in a message')
                place(at, 8 * self._nf, 8)
            pos = end
        if pos != len(block):
            raise ValueError('template: block does not end with its last message')
        self._template = np.frombuffer(block, np.uint8).copy()
        self._dst = np.array(dst_idx, np.intp)
        self._sel = np.array(src_idx, np.intp)
        self.size = len(block)
        # for frame_rows: the runs cut where their source changes array, as (start in
        # the block, source, start in it, length), and the bytes no run covers. The
        # sources: x, sigma, P, innovation, sigma of S (floats), stamp, records' fields
        n = self.n
        bounds = np.cumsum([0, 8 * n, 8 * n, 8 * n * n, 48, 48, 8, 20 * self.count])
        self._pieces: list[tuple[int, int, int, int]] = []
        for dst, at, size in _runs(self._dst, self._sel):
            while size > 0:
                src = int(np.searchsorted(bounds, at, side='right')) - 1
                take = min(size, int(bounds[src + 1]) - at)
                self._pieces.append((dst, src, at - int(bounds[src]), take))
                dst, at, size = dst + take, at + take, size - take
        covered = np.zeros(len(block), np.bool_)
        covered[self._dst] = True
        edges = np.flatnonzero(np.diff(np.concatenate(([True], covered, [True])).astype(
            np.int8)))
        self._gaps = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]

    def _verify(self) -> bool:
        """Compare the template with rosbags on a record unlike the sentinel one."""
        n = self.n
        rng = np.random.default_rng(7)
        P = rng.normal(0.0, 1e-4, (n, n))
        P[0, 0] = -1e-9              # a negative variance: NaN sigma
        S = np.full((6, 6), np.nan)
        S[:3, :3] = np.diag(rng.uniform(1e-8, 1e-6, 3))
        x = rng.normal(0.0, 1e-2, n)
        x[-1] = np.inf
        innov = np.array([1e-4, -2e-4, 0.0, np.nan, np.nan, -0.0])
        for t in (1.2e5 + 0.0123456789, 0.5, 1e-9):
            rec = SimpleNamespace(t=t, x=x, P=P, innovation=innov, S=S)
            if self.frame(rec, 987654321012345, 17) != self.reference(rec, 987654321012345, 17):
                return False
        return True

    def frame(self, record: Any, log_time: int, sequence: int,
              arrays: Optional[tuple[np.ndarray, ...]] = None) -> bytes:
        """
        Return the block of Message records of one record.

        Parameters
        ----------
        record : Record
            The estimator's record.
        log_time : int
            ns; log and publish time of every message.
        sequence : int
            Sequence number of the first message.
        arrays : tuple of ndarray, optional
            ``(x, sigma, P, innovation, s_sigma)`` as float64 if the caller has them
            (see :func:`record_arrays`); computed otherwise.

        Returns
        -------
        bytes
            Equal to :meth:`reference` for the same arguments.
        """
        if not self.ok:
            return self.reference(record, log_time, sequence)
        x, sigma, P, innov, s_sig = arrays if arrays is not None else record_arrays(record)
        n = self.n
        if x.shape != (n,) or P.shape != (n, n) or innov.shape != (6,) or s_sig.shape != (6,):
            return self.reference(record, log_time, sequence)
        try:
            self._fill(record.t, x, sigma, P, innov, s_sig, log_time, sequence)
        except struct.error:        # out of range for the fields: rosbags says why
            return self.reference(record, log_time, sequence)
        block = self._template
        block[self._dst] = self._src[self._sel]
        return block.tobytes()

    def frame_rows(self, t: np.ndarray, x: np.ndarray, sigma: np.ndarray, P: np.ndarray,
                   innovation: np.ndarray, s_sigma: np.ndarray,
                   sequence: int | np.ndarray) -> Optional[tuple[np.ndarray, np.ndarray]]:
        """
        Return the blocks of ``k`` records at once, one row of bytes per record.

        Parameters
        ----------
        t : ndarray, shape (k,)
            Estimate times (s); stamp, log and publish time of each record's messages.
        x, sigma : ndarray, shape (k, n)
            States and the square roots of the diagonals of their covariances.
        P : ndarray, shape (k, n * n)
            Covariances, row-major.
        innovation, s_sigma : ndarray, shape (k, 6)
            Innovations and the square roots of the diagonals of ``S``.
        sequence : int or ndarray of int, shape (k,)
            Sequence number of the first message of the first record (the records'
            messages numbered on from it), or of each record.

        Returns
        -------
        blocks : ndarray of uint8, shape (k, size)
            Row ``i`` equals :meth:`frame` of record ``i`` at log time ``log_time[i]`` and
            sequence ``sequence + i * count`` (or ``sequence[i]``).
        log_time : ndarray of int64, shape (k,)
            ns of each ``t`` (see :func:`stamp_fields`).

        None when the template is not usable or a time does not fit the fields
        (:meth:`frame`, one record at a time, then says why).
        """
        if not self.ok:
            return None
        k = len(t)
        sec, nanosec, log_time = stamp_fields(t, getattr(self.messages, 'epoch_ns', 0))
        if sec is None:
            return None
        count = self.count
        stamp = ((sec & 0xFFFFFFFF).astype(np.uint64)
                 | (nanosec.astype(np.uint64) << np.uint64(32))).astype('<u8')
        hdr = np.empty((k, count), _MSG_FIELDS)
        first = np.asarray(sequence, dtype=np.int64)
        if first.ndim == 0:
            first = first + count * np.arange(k, dtype=np.int64)
        hdr['seq'] = (first[:, None] + np.arange(count, dtype=np.int64)) & 0xFFFFFFFF
        hdr['log'] = log_time[:, None]
        hdr['pub'] = log_time[:, None]
        # the sources as bytes, in the order of _pieces' source numbers: the float arrays
        # as given (each row's numbers contiguous, whatever the row stride), no staging
        srcs = [np.asarray(a, dtype='<f8').view(np.uint8) for a in
                (x, sigma, P, innovation, s_sigma)]
        srcs += [stamp.reshape(k, 1).view(np.uint8), hdr.view(np.uint8).reshape(k, 20 * count)]
        out = np.empty((k, self.size), np.uint8)
        for a, b in self._gaps:
            out[:, a:b] = self._template[a:b]
        for dst, src, at, size in self._pieces:
            out[:, dst:dst + size] = srcs[src][:, at:at + size]
        return out, log_time


class DiagnosticsSerialiser:
    """
    ``diagnostic_msgs/msg/DiagnosticArray`` of diagnostic statuses, as CDR bytes.

    The array is a header and a list of statuses of strings; it is written straight
    from the statuses with ``struct``, after checking, on a status with strings of
    every length modulo 4 and a non-ASCII one, that this gives rosbags' bytes for the
    message :func:`msg_adapters.diagnostics_to_msg` builds. If not, :meth:`serialise`
    is that rosbags path.

    Parameters
    ----------
    typestore : rosbags Typestore
        Defines and serialises ``DiagnosticArray`` for the check and the generic path.
    epoch_ns : int
        Flight epoch, ns: stamps are given as seconds from it.
    """

    def __init__(self, typestore: Any, epoch_ns: int = 0) -> None:
        from msg_adapters.outputs import T_DIAG_ARRAY

        self.typestore = typestore
        self.epoch_ns = int(epoch_ns)
        self._msgdef = typestore.get_msgdef(T_DIAG_ARRAY)
        self.ok = False
        sample = [SimpleNamespace(level=lvl, name='kew_estimator: filter' + 'x' * lvl,
                                  message='m' * (3 * lvl), hardware_id='h' * lvl,
                                  values=[('k' * j, 'v\u00e9' * (j % 3)) for j in range(6)])
                  for lvl in range(4)]
        try:
            self.ok = all(self._direct(st, t) == self.reference(st, t)
                          for st, t in ((sample, 1.2e5 + 0.25), (sample[:1], 0.0), ([], 3.5)))
        except (ValueError, TypeError, struct.error, UnicodeError):
            self.ok = False

    def reference(self, statuses: Any, t: float) -> bytes:
        """Return the message built by ``diagnostics_to_msg``, serialised by rosbags."""
        from msg_adapters.outputs import diagnostics_to_msg

        return cdr_bytes(self.typestore, self._msgdef,
                         diagnostics_to_msg(statuses, t, self.typestore.types, self.epoch_ns))

    def serialise(self, statuses: Any, t: float) -> bytes:
        """
        Return the CDR bytes of the ``DiagnosticArray`` of ``statuses`` stamped ``t``.

        Parameters
        ----------
        statuses : sequence
            Objects with ``level`` (0..3), ``name``, ``message``, ``hardware_id`` and
            ``values`` (``(key, value)`` pairs), as
            :class:`kew_estimator.core.diagnostics.Status`.
        t : float
            Stamp, s.

        Returns
        -------
        bytes
            Equal to :meth:`reference` of the same arguments.
        """
        if self.ok:
            try:
                return self._direct(statuses, t)
            except (ValueError, TypeError, struct.error, UnicodeError):
                pass
        return self.reference(statuses, t)

    def _direct(self, statuses: Any, t: float) -> bytes:
        # a string starts 4-aligned; its piece carries the padding that aligns a string
        # or count after it, which a level byte (alignment 1) or the end do not want
        sec, nanosec = ns_to_sec_nanosec(sec_to_ns(t, self.epoch_ns))
        statuses = list(statuses)
        parts = [_ARRAY_HEAD.pack(0x100, sec, nanosec, 1, 0, len(statuses))]
        pos = _ARRAY_HEAD.size - 4          # payload bytes so far
        pad = 0                             # padding at the end of parts[-1]
        for st in statuses:
            level = int(st.level)
            if not 0 <= level <= 3:
                raise ValueError(f'diagnostic level {level} out of range')
            if pad:
                parts[-1] = parts[-1][:-pad]
                pos -= pad
            lead = -(pos + 1) & 3           # after the level byte, align the name
            parts.append(_LEVEL[level][:1 + lead])
            pos += 1 + lead
            for text in (str(st.name), str(st.message), str(st.hardware_id)):
                piece, pad = _piece(text)
                parts.append(piece)
                pos += len(piece)
            values = list(st.values)
            parts.append(_U32.pack(len(values)))
            pos += 4
            pad = 0
            for k, v in values:
                piece, _ = _piece(str(k))
                parts.append(piece)
                piece, pad = _piece(str(v))
                parts.append(piece)
                pos += len(parts[-2]) + len(piece)
        if pad:
            parts[-1] = parts[-1][:-pad]
        return b''.join(parts)


_U32 = struct.Struct('<I')
#: encapsulation, stamp, empty frame_id (length 1, NUL, padding), status count
_ARRAY_HEAD = struct.Struct('<IiIIII')
#: a level byte and up to three bytes of padding
_LEVEL = [bytes((lvl, 0, 0, 0)) for lvl in range(4)]
_PIECES: dict[str, tuple[bytes, int]] = {}


def _piece(text: str) -> tuple[bytes, int]:
    """Return a CDR string with the padding that 4-aligns what follows, and its size."""
    got = _PIECES.get(text)
    if got is None:
        data = text.encode()
        n = len(data) + 1
        pad = -n & 3
        got = (_U32.pack(n) + data + bytes(1 + pad), pad)
        if len(text) < 64:             # names and keys repeat: keep the short ones
            if len(_PIECES) > 4096:
                _PIECES.clear()
            _PIECES[text] = got
    return got


def _runs(dst: np.ndarray, src: np.ndarray) -> list[tuple[int, int, int]]:
    """Group byte moves ``dst[i] <- src[i]`` into runs ``(dst start, src start, length)``."""
    if not len(dst):
        return []
    order = np.argsort(dst, kind='stable')
    d, s = dst[order], src[order]
    breaks = np.flatnonzero((np.diff(d) != 1) | (np.diff(s) != 1)) + 1
    starts = np.concatenate(([0], breaks))
    ends = np.concatenate((breaks, [len(d)]))
    return [(int(d[a]), int(s[a]), int(b - a)) for a, b in zip(starts, ends)]


_INT32 = 2.0 ** 31


def stamp_fields(t: np.ndarray, epoch_ns: int = 0) -> tuple[Any, Any, Any]:
    """
    Return ``(sec, nanosec, ns)`` of float seconds from ``epoch_ns``, as int64 arrays.

    ``ns`` is :func:`~msg_adapters.stamps.sec_to_ns` of each time, computed with the
    same floating-point operations, and ``(sec, nanosec)`` its split.
    ``(None, None, None)`` when a time is not finite, or its stamp is outside the
    ``int32`` seconds of a ROS stamp or before the clock's zero.
    """
    t = np.asarray(t, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        if not (np.all(np.abs(t) < _INT32 - 1.0) and epoch_ns + np.min(t, initial=0.0) * 1e9
                >= 0.0):     # False for NaN too
            return None, None, None
    sec_f = np.floor(t)
    frac = np.round((t - sec_f) * 1e9)      # half to even, as Python's round
    ns = np.int64(epoch_ns) + sec_f.astype(np.int64) * 1_000_000_000 + frac.astype(np.int64)
    sec, nanosec = np.divmod(ns, 1_000_000_000)
    if len(ns) and (ns.min() < 0 or sec.max() >= _INT32):
        return None, None, None
    return sec, nanosec, ns


def record_arrays(record: Any) -> tuple[np.ndarray, ...]:
    """
    Return ``(x, sigma, P, innovation, s_sigma)`` of a record as float64 arrays.

    ``sigma`` is the square root of the diagonal of ``P`` and ``s_sigma`` that of
    ``S`` (NaN where negative), exactly as the message builders compute them.
    """
    x = np.asarray(record.x, dtype=np.float64)
    P = np.asarray(record.P, dtype=np.float64)
    S = np.asarray(record.S, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        sigma = np.sqrt(P.diagonal())
        s_sig = np.sqrt(S.diagonal())
    return x, sigma, P, np.asarray(record.innovation, dtype=np.float64), s_sig
