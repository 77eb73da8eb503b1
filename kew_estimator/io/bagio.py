# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Read the input topics of a recorded bag as stamp-ordered core events (ICD sections 5, 7).

Accepted: a rosbag2 directory (mcap or sqlite3 storage), a bare ``.mcap`` file, a
rosbag2 mcap directory whose recorder was killed (no ``metadata.yaml``, or an mcap
without its summary), and a ROS 1 ``.bag``.

- Complete bags are read with ``rosbags.highlevel.AnyReader`` (default type store ROS 2
  Jazzy; bags that embed their definitions, ROS 1 ones included, use those).
- Bare or unfinished mcap files without a readable summary are read record by record
  with the ``mcap`` library's stream reader, which yields everything up to the first
  damaged record.

Only ``/kew/iru`` and ``/kew/valve_cmd`` are read, a few thousand messages at a time:
memory does not grow with the length of the flight. Bags log in arrival order, which is
not stamp order, so events go through a
:class:`~kew_estimator.core.ordering.ReorderBuffer` with an offline window of
:data:`OFFLINE_REORDER_WINDOW` (5 s of stamps), fed in runs (:class:`_BatchReorder`,
the same result as one event at a time). Events that arrive later still are yielded as
they come, and the estimator counts them (``out_of_order`` / ``late``).

:meth:`InputBag.column_batches` (what ``reduce`` reads) keeps the decoded messages as
:class:`~kew_estimator.core.columns.EventColumns` through the reordering, for the encoder of
the compiled event loop; :meth:`InputBag.events` gives the same events as objects.

Decoding: little-endian CDR ``Imu`` and ``JointState`` messages of ROS 2's layouts, which
is what every ROS 2 recorder writes, are unpacked straight from their bytes, a few
thousand at once (:mod:`kew_estimator.io.cdrbatch`, numpy) or one at a time
(:mod:`msg_adapters.cdr`, ``struct``; the live node's decoder), both checked against
rosbags' deserialiser in the tests; anything else goes through the bag's type store.
Decoding every message with rosbags would take about a
third of a reduction (docs/performance.md).

Errors are :class:`BagError` with one line naming the bag: unreadable or corrupt, a
missing input topic, a wrong message type. A bag that breaks off part-way yields all it
could read, then raises :class:`BagTruncated`.
"""
from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Optional

import numpy as np

from msg_adapters.inputs import AdapterError, imu_to_event, iru_event, joint_state_to_event, \
    valve_event
from msg_adapters import cdr
from msg_adapters.cdr import decode_imu_cdr, decode_joint_state_cdr
from msg_adapters.stamps import flight_epoch, stamp_to_ns

from kew_estimator.io.cdrbatch import imu_columns, joint_state_columns
from kew_estimator.core.columns import EventColumns, interleave
from kew_estimator.core.events import Event, ValveCommand
from kew_estimator.core.ordering import Release, ReorderBuffer
from kew_estimator.io.rostypes import jazzy_typestore

from kew_estimator.icd import INPUT_TOPICS, TOPIC_IRU, TOPIC_VALVE  # noqa: F401 - re-exported
#: s, reorder window of the offline reader
OFFLINE_REORDER_WINDOW = 5.0
_NS = 1_000_000_000
#: messages decoded one at a time before their events go to the reorder buffer together
_BATCH = 2048
#: messages decoded together (bounds the events in memory at once)
_SLICE = 4096
#: decode little-endian CDR messages of the standard layouts many at a time
#: (:mod:`kew_estimator.io.cdrbatch`); False: one at a time, as for other bags
PACKED = True


class BagError(RuntimeError):
    """A bag cannot be used; the message is one line naming the bag."""


class BagTruncated(BagError):
    """The bag broke off part-way; everything before the damage was yielded."""


@dataclass
class ReadStats:
    """
    What the reader saw.

    Attributes
    ----------
    iru_messages, valve_messages : int
        Messages read per input topic.
    iru_rejected, valve_rejected : Counter
        Messages that could not become events, by reason (``malformed``,
        ``undecodable``, ``valve_length_mismatch``).
    notes : Counter
        Accepted samples with something to say (``bad_gyro_covariance``, ...).
    late : int
        Events that arrived after the reorder window (passed on to the estimator).
    """

    iru_messages: int = 0
    valve_messages: int = 0
    iru_rejected: Counter = field(default_factory=Counter)
    valve_rejected: Counter = field(default_factory=Counter)
    notes: Counter = field(default_factory=Counter)
    late: int = 0


# --- raw message sources ---------------------------------------------------------------
RawSource = Iterator[tuple[str, int, Any]]   # topic, log time ns, raw bytes


class _AnySource:
    """Complete bags through rosbags' AnyReader."""

    def __init__(self, path: Path, typestore: Any) -> None:
        from rosbags.highlevel import AnyReader

        self.reader = AnyReader([path], default_typestore=typestore)
        self.reader.open()
        self.is_cdr = self.reader.is2
        self.typestore = self.reader.typestore
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._conns = []
        for c in self.reader.connections:
            if c.topic in INPUT_TOPICS:
                self._conns.append(c)
                self.types.setdefault(c.topic, c.msgtype)
                if c.msgtype != self.types[c.topic]:
                    self.types[c.topic] = f'{self.types[c.topic]} and {c.msgtype}'
                self.counts[c.topic] = self.counts.get(c.topic, 0) + c.msgcount
        self.start_ns = self.reader.start_time if self.reader.message_count else 0
        self.end_ns = self.reader.end_time if self.reader.message_count else 0

    def messages(self, topics: frozenset[str]) -> RawSource:
        conns = [c for c in self._conns if c.topic in topics]
        if not conns:
            return
        for conn, ts, raw in self.reader.messages(connections=conns):
            yield conn.topic, ts, raw

    def packed(self, topics: frozenset[str]) -> Iterator[tuple[np.ndarray, ...]]:
        """
        Yield the messages of :meth:`messages`, :data:`_SLICE` at a time, in one buffer.

        Yields
        ------
        tuple of ndarray
            ``(buf, is_iru, start, length, log_time)``: the messages back to back as
            uint8, and per message whether it is on the IRU topic, where it begins in
            ``buf``, how long it is and its log time (ns). What was read before a
            failure is yielded before the failure is raised.
        """
        raws: list = []
        iru: list[bool] = []
        logs: list[int] = []
        try:
            for topic, ts, raw in self.messages(topics):
                raws.append(raw)
                iru.append(topic == TOPIC_IRU)
                logs.append(ts)
                if len(raws) >= _SLICE:
                    yield _pack(raws, iru, logs)
                    raws, iru, logs = [], [], []
        except Exception:
            if raws:
                yield _pack(raws, iru, logs)
            raise
        if raws:
            yield _pack(raws, iru, logs)

    def close(self) -> None:
        self.reader.close()


class _McapStreamSource:
    """Bare or unfinished mcap files, record by record."""

    def __init__(self, files: list[Path], typestore: Any) -> None:
        from mcap.stream_reader import StreamReader
        from mcap.records import Channel, Message, Schema, Statistics

        self._StreamReader = StreamReader
        self._Channel, self._Message, self._Schema = Channel, Message, Schema
        self.files = files
        self.is_cdr = True
        self.typestore = typestore
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.start_ns = self.end_ns = 0
        self._fh: Any = None
        # a readable summary gives topics, types and counts up front; an unfinished file
        # has none, and topics are then learnt while reading
        self.summary_ok = True
        for f in files:
            summ = self._summary(f, Statistics)
            if summ is None:
                self.summary_ok = False
                continue
            stats, channels, schemas = summ
            for ch in channels.values():
                if ch.topic in INPUT_TOPICS:
                    name = schemas[ch.schema_id].name if ch.schema_id in schemas else ''
                    self.types.setdefault(ch.topic, name)
                    self.counts[ch.topic] = self.counts.get(ch.topic, 0) + \
                        stats.channel_message_counts.get(ch.id, 0)
            if stats.message_count:
                self.start_ns = min(self.start_ns or stats.message_start_time,
                                    stats.message_start_time)
                self.end_ns = max(self.end_ns, stats.message_end_time)

    @staticmethod
    def _summary(f: Path, statistics_type: type) -> Optional[tuple]:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        try:
            with f.open('rb') as fh:
                summ = make_reader(fh).get_summary()
        except (McapError, OSError, ValueError, EOFError, struct.error):
            return None
        if summ is None or summ.statistics is None:
            return None
        return summ.statistics, summ.channels, summ.schemas

    def messages(self, topics: frozenset[str]) -> RawSource:
        Channel, Message, Schema = self._Channel, self._Message, self._Schema
        for f in self.files:
            channels: dict[int, str] = {}
            with f.open('rb') as fh:
                self._fh = fh
                schemas: dict[int, str] = {}
                for rec in self._StreamReader(fh, record_size_limit=1 << 30).records:
                    if type(rec) is Message:
                        topic = channels.get(rec.channel_id)
                        if topic is not None:
                            yield topic, rec.log_time, rec.data
                    elif type(rec) is Channel:
                        if rec.topic in INPUT_TOPICS:
                            if rec.topic in topics:
                                channels[rec.id] = rec.topic
                            self.types.setdefault(rec.topic, schemas.get(rec.schema_id, ''))
                    elif type(rec) is Schema:
                        schemas[rec.id] = rec.name

    def close(self) -> None:
        pass


_LAYOUT_TYPES = ('sensor_msgs/msg/Imu', 'sensor_msgs/msg/JointState', 'std_msgs/msg/Header',
                 'builtin_interfaces/msg/Time', 'geometry_msgs/msg/Quaternion',
                 'geometry_msgs/msg/Vector3')


def _pack(raws: list, is_iru: list[bool], logs: list[int]) -> tuple[np.ndarray, ...]:
    """Return messages as one buffer: ``(buf, is_iru, start, length, log_time)``."""
    length = np.fromiter(map(len, raws), np.int64, len(raws))
    start = np.zeros(len(raws), np.int64)
    np.cumsum(length[:-1], out=start[1:])
    return (np.frombuffer(b''.join(raws), np.uint8), np.array(is_iru, np.bool_), start, length,
            np.array(logs, np.int64))


def _open_source(path: Path, typestore: Any) -> Any:
    from rosbags.highlevel import AnyReaderError

    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        files = sorted(path.glob('*.mcap'))
        if files:   # the recorder was killed before writing metadata.yaml
            return _McapStreamSource(files, typestore)
        raise BagError(f'{path}: not a bag (no metadata.yaml and no .mcap file)')
    if path.is_file() and path.suffix not in ('.bag', '.mcap'):
        raise BagError(f'{path}: not a bag (expected a rosbag2 directory, .mcap or .bag)')
    try:
        return _AnySource(path, typestore)
    except Exception as exc:  # noqa: BLE001 - storage back ends raise their own types
        if isinstance(exc, (AnyReaderError, OSError, ValueError, KeyError, struct.error)):
            files = [path] if path.is_file() else sorted(path.glob('*.mcap'))
            files = [f for f in files if f.suffix == '.mcap' and _mcap_magic(f)]
            if files:   # mcap files without a valid summary (unfinished): stream them
                return _McapStreamSource(files, typestore)
        raise BagError(f'{path}: unreadable bag ({_one_line(exc)})') from None


def _mcap_magic(path: Path) -> bool:
    try:
        with path.open('rb') as fh:
            return fh.read(8) == b'\x89MCAP0\r\n'
    except OSError:
        return False


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0]}' if text else type(exc).__name__


class InputBag:
    """
    Stamp-ordered input events of one bag.

    Parameters
    ----------
    path : str or Path
        The bag (see the module docstring).
    reorder_window : float
        s, see :data:`OFFLINE_REORDER_WINDOW`.
    jump : float
        s, stamp discontinuity threshold of the reorder buffer
        (:func:`~kew_estimator.core.ordering.clock_jump_threshold`); off by default. Outliers
        it drops are counted ``stamp_outlier`` in the reader's rejections.
    typestore : rosbags Typestore, optional
        Used for bags without embedded definitions; ROS 2 Jazzy by default.
    epoch_ns : int or None
        Flight epoch, ns: events' times are float seconds from it, so that a stamp
        survives the way back (:func:`msg_adapters.stamps.sec_to_ns`). ``None``: the
        whole second at or before the stamp of the bag's first input message, as the
        live node chooses it (:attr:`epoch_ns` tells which); 0 (default): seconds on
        the stamps' own clock.

    Raises
    ------
    BagError
        On opening: unreadable bag, missing input topic, wrong message type.

    Examples
    --------
    >>> with InputBag('flight1') as bag:          # doctest: +SKIP
    ...     for event in bag.events():
    ...         estimator.process(event)
    """

    def __init__(self, path: str | Path, reorder_window: float = OFFLINE_REORDER_WINDOW,
                 typestore: Any = None, jump: float = math.inf,
                 epoch_ns: Optional[int] = 0) -> None:
        self.path = Path(path)
        self.reorder_window = reorder_window
        self.jump = jump
        self.clock_jumps = 0
        self.reordered = 0
        self.default_typestore = typestore or jazzy_typestore()
        self.stats = ReadStats()
        self.position_ns = 0
        self._src = _open_source(self.path, self.default_typestore)
        self.epoch_ns = 0
        try:
            self._check_topics()
            self.epoch_ns = self._first_stamp_epoch() if epoch_ns is None else int(epoch_ns)
        except BaseException:
            self.close()
            raise

    def _first_stamp_epoch(self) -> int:
        """Return the whole second at or before the first input stamp read (0 if none)."""
        src = self._src
        topics = frozenset(INPUT_TOPICS)
        try:
            it = src.messages(topics)
            try:
                topic, _, raw = next(it)
            finally:
                it.close()
            ts = src.typestore
            generic = ts.deserialize_cdr if src.is_cdr else ts.deserialize_ros1
            return flight_epoch(stamp_to_ns(generic(raw, INPUT_TOPICS[topic]).header.stamp))
        except Exception:  # noqa: BLE001 - no readable first message: the stamps' own clock
            return 0

    def _check_topics(self) -> None:
        src = self._src
        if isinstance(src, _McapStreamSource) and not src.summary_ok:
            return   # topics are only known while streaming; checked in events()
        self._check_types(final=True)

    def _check_types(self, final: bool) -> None:
        for topic, want in INPUT_TOPICS.items():
            have = self._src.types.get(topic)
            if have is None:
                if final:
                    raise BagError(f'{self.path}: missing input topic {topic}')
                continue
            if have and have != want:
                raise BagError(f'{self.path}: {topic} has type {have}, expected {want}')

    @property
    def start_ns(self) -> int:
        """Earliest log time, ns (0 when unknown)."""
        return self._src.start_ns

    @property
    def end_ns(self) -> int:
        """Latest log time, ns (0 when unknown)."""
        return self._src.end_ns

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages per input topic from the bag's index (empty when unknown)."""
        return dict(self._src.counts)

    @property
    def progress(self) -> float:
        """Fraction of the bag's log-time span read so far (NaN when unknown)."""
        span = self.end_ns - self.start_ns
        if span <= 0:
            return float('nan')
        return min(max((self.position_ns - self.start_ns) / span, 0.0), 1.0)

    def close(self) -> None:
        """Release the bag's files."""
        src, self._src = getattr(self, '_src', None), None
        if src is not None:
            src.close()

    def __enter__(self) -> InputBag:
        """Return self."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close."""
        self.close()

    def _decoders(self) -> tuple[Callable[[Any], Optional[Event]],
                                 Callable[[Any], Optional[Event]]]:
        src = self._src
        stats = self.stats
        notes = stats.notes
        ts = src.typestore
        generic = (ts.deserialize_cdr if src.is_cdr else ts.deserialize_ros1)
        fast = src.is_cdr and self._standard_layout(ts)
        epoch = self.epoch_ns

        def iru(raw: Any) -> Optional[Event]:
            stats.iru_messages += 1
            try:
                if fast:
                    f = decode_imu_cdr(raw, epoch)
                    if f is not None:
                        return iru_event(f[0], f[1], f[2], f[3], f[4], None, notes)
                msg = generic(raw, INPUT_TOPICS[TOPIC_IRU])
                return imu_to_event(msg, None, notes, epoch)
            except AdapterError as exc:
                stats.iru_rejected[exc.reason] += 1
            except Exception:  # noqa: BLE001 - any serde failure means the same thing
                stats.iru_rejected['undecodable'] += 1
            return None

        def valve(raw: Any) -> Optional[Event]:
            stats.valve_messages += 1
            try:
                if fast:
                    f = decode_joint_state_cdr(raw, epoch)
                    if f is not None:
                        if len(f[1]) == len(f[2]):   # str names, float commands: no checks
                            return ValveCommand(f[0], tuple(zip(f[1], f[2])))
                        return valve_event(f[0], f[1], f[2])
                msg = generic(raw, INPUT_TOPICS[TOPIC_VALVE])
                return joint_state_to_event(msg, None, epoch)
            except AdapterError as exc:
                stats.valve_rejected[exc.reason] += 1
            except Exception:  # noqa: BLE001
                stats.valve_rejected['undecodable'] += 1
            return None

        return iru, valve

    def _standard_layout(self, ts: Any) -> bool:
        """Whether the bag's Imu/JointState definitions are the ones the fast path knows."""
        ref = jazzy_typestore()
        if ts is ref:
            return True
        try:
            return all(ts.fielddefs[n] == ref.fielddefs[n] for n in _LAYOUT_TYPES
                       if n in ts.fielddefs)
        except KeyError:
            return False

    def events(self, topics: Iterable[str] = tuple(INPUT_TOPICS)) -> Iterator[Event]:
        """
        Yield the input events in stamp order (late ones as they come).

        Parameters
        ----------
        topics : iterable of str
            Input topics to read (both by default).

        Yields
        ------
        IruSample or ValveCommand
            Events for the estimator.

        Raises
        ------
        BagTruncated
            After yielding everything readable, when the bag breaks off.
        BagError
            When a topic turns out to have the wrong type (unfinished mcap files).
        """
        for cols in self.column_batches(topics):
            yield from cols.to_list()

    def column_batches(self, topics: Iterable[str] = tuple(INPUT_TOPICS)
                       ) -> Iterator[EventColumns]:
        """
        Yield the events of :meth:`events` as columns, a batch at a time.

        Parameters
        ----------
        topics : iterable of str
            As :meth:`events`.

        Yields
        ------
        EventColumns
            Consecutive events (a few thousand at most); ``cols[i]`` or
            ``cols.to_list()`` gives them as the events :meth:`events` yields.

        Raises
        ------
        BagTruncated, BagError
            As :meth:`events`.
        """
        topics = frozenset(topics)
        iru, valve = self._decoders()
        buf = _BatchReorder(self.reorder_window, self.jump)
        stats = self.stats
        src = self._src
        streaming_check = isinstance(src, _McapStreamSource) and not src.summary_ok
        if isinstance(src, _AnySource) and PACKED and src.is_cdr and \
                self._standard_layout(src.typestore):
            batches = self._packed_batches(topics, iru, valve)
        else:
            batches = (EventColumns.of_events(evs) for evs in
                       self._message_batches(topics, iru, valve, streaming_check))
        failure: Optional[BaseException] = None
        while True:
            try:
                cols = next(batches)
            except StopIteration:
                break
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - any storage failure ends the bag
                failure = exc
                break
            out, late = buf.push_columns(cols)
            if late:
                stats.late += late
            if len(out):
                yield out
        out = buf.flush_columns()
        if len(out):
            yield out
        stats.iru_rejected['stamp_outlier'] += buf.outliers['iru']
        stats.valve_rejected['stamp_outlier'] += buf.outliers['valve']
        for c in (stats.iru_rejected, stats.valve_rejected):
            if not c['stamp_outlier']:
                del c['stamp_outlier']
        self.clock_jumps += buf.jumps
        self.reordered += buf.reordered
        # a damaged file that broke off before a topic's first record is truncated, not
        # a bag without that topic (an mcap written as one chunk yields nothing when cut)
        if streaming_check and failure is None:
            self._check_types(final=True)
        if failure is not None:
            raise BagTruncated(f'{self.path}: truncated or corrupt after '
                               f'{stats.iru_messages + stats.valve_messages} input messages '
                               f'({_one_line(failure)})')

    def _message_batches(self, topics: frozenset[str], iru: Callable[[Any], Optional[Event]],
                         valve: Callable[[Any], Optional[Event]],
                         streaming_check: bool) -> Iterator[list[Event]]:
        """Decode message by message; yield the events in arrival order, in batches."""
        it = self._src.messages(topics)
        checked: set[str] = set()
        evs: list[Event] = []
        while True:
            try:
                topic, ts, raw = next(it)
            except StopIteration:
                break
            except Exception:
                if evs:             # what was read before the damage goes on
                    yield evs
                raise
            self.position_ns = ts
            if streaming_check and topic not in checked:
                self._check_types(final=False)
                checked.add(topic)
            ev = iru(raw) if topic == TOPIC_IRU else valve(raw)
            if ev is not None:
                evs.append(ev)
                if len(evs) >= _BATCH:
                    yield evs
                    evs = []
        if evs:
            yield evs

    def _packed_batches(self, topics: frozenset[str], iru: Callable[[Any], Optional[Event]],
                        valve: Callable[[Any], Optional[Event]]) -> Iterator[EventColumns]:
        """Decode messages many at a time; yield their events in arrival order."""
        stats = self.stats
        for data, is_iru_all, start_all, length_all, log in self._src.packed(topics):
            # a slice at a time: only so many events exist at once
            for a in range(0, len(start_all), _SLICE):
                is_iru = is_iru_all[a:a + _SLICE]
                start, length = start_all[a:a + _SLICE], length_all[a:a + _SLICE]
                parts: list[tuple[np.ndarray, EventColumns]] = []
                objects: dict[int, Optional[Event]] = {}
                ii = np.flatnonzero(is_iru)
                if len(ii):
                    pos, cols, fallback = imu_columns(data, start[ii], length[ii], stats.notes,
                                                      stats.iru_rejected, self.epoch_ns)
                    stats.iru_messages += len(ii) - int(fallback.sum())
                    parts.append((ii[pos], cols))
                    for j in ii[fallback].tolist():
                        objects[j] = iru(data[start[j]:start[j] + length[j]].tobytes())
                vi = np.flatnonzero(~is_iru)
                if len(vi):
                    self._valve_batch(data, start, length, vi, parts, objects, valve)
                self.position_ns = int(log[min(a + _SLICE, len(log)) - 1])
                yield interleave(parts, len(start), objects)

    def _valve_batch(self, data: np.ndarray, start: np.ndarray, length: np.ndarray,
                     vi: np.ndarray, parts: list, objects: dict,
                     valve: Callable[[Any], Optional[Event]]) -> None:
        """Decode the valve commands ``vi`` of a batch into ``parts`` and ``objects``."""
        stats = self.stats
        left = vi
        for _ in range(cdr.NAME_SECTIONS_MAX + 1):
            pos, cols, fallback = joint_state_columns(data, start[left], length[left],
                                                      cdr._NAME_SECTIONS, self.epoch_ns)
            stats.valve_messages += len(left) - int(fallback.sum())
            parts.append((left[pos], cols))
            left = left[fallback]
            if not len(left):
                return
            # a name list not seen yet: the one-message decoder learns it
            j = int(left[0])
            objects[j] = valve(data[start[j]:start[j] + length[j]].tobytes())
            left = left[1:]
            if not len(left):
                return
        for j in left.tolist():
            objects[j] = valve(data[start[j]:start[j] + length[j]].tobytes())


class _BatchReorder(ReorderBuffer):
    """
    A :class:`~kew_estimator.core.ordering.ReorderBuffer` that also takes events in batches.

    :meth:`push_columns` gives back exactly what pushing the events one at a time would
    (the same events in the same order, the same counters), and does so for a run of
    events at once whenever none of them can be late, a stamp outlier or a clock jump:
    every stamp finite, above the release limit at its arrival (the newest stamp so far
    less the window) and at most ``jump`` beyond the newest. Such a run only adds to
    what is held, so what it releases is the stamp-order prefix of the held events and
    the run, which is sorted with numpy; the rest stays held as columns. Any other
    event goes through :meth:`push`, which first turns what is held into the heap of
    event objects that the one-at-a-time path keeps. ``max_size`` counts the run as
    held at once (an upper bound).
    """

    #: events looked at per vectorised check
    RUN = 4096

    def __init__(self, window: float, jump: float = math.inf) -> None:
        super().__init__(window, jump)
        #: events held after a run, in stamp order: columns, sort kinds, sequence numbers
        #: (while set, the heap is empty)
        self._held: Optional[tuple[EventColumns, np.ndarray, np.ndarray]] = None

    def __len__(self) -> int:
        """Return the number of events held."""
        return len(self._heap) + (0 if self._held is None else len(self._held[0]))

    def _objectify(self) -> None:
        """Move the events held as columns into the heap (a sorted list is a heap)."""
        if self._held is not None:
            cols, kinds, seqs = self._held
            self._held = None
            self._heap = list(zip(cols.t.tolist(), kinds.tolist(), seqs.tolist(),
                                  cols.to_list()))

    def push(self, event: Event) -> Release:
        """Add one event, as :meth:`ReorderBuffer.push`."""
        self._objectify()
        return super().push(event)

    def flush(self, final: bool = True) -> list[Event]:
        """Release everything held, as :meth:`ReorderBuffer.flush`."""
        self._objectify()
        return super().flush(final)

    def flush_columns(self, final: bool = True) -> EventColumns:
        """
        :meth:`flush`, as columns: what is held as columns is released as it is.

        The end of a bag (the last reorder window of it) then reaches the encoder as
        arrays, as the rest does, rather than as event objects.
        """
        if self._held is None or self._heap or self._pending is not None:
            return EventColumns.of_events(self.flush(final))
        held = self._held[0]
        self._held = None
        if len(held):
            self.last_released = float(held.t[-1])
            self.released_count += len(held)
        return held

    def push_columns(self, cols: EventColumns) -> tuple[EventColumns, int]:
        """
        Add events in arrival order; return what is released and how many were late.

        Parameters
        ----------
        cols : EventColumns
            The events.

        Returns
        -------
        out : EventColumns
            The events :meth:`push` would have released (``ready`` then ``late`` of
            each push, in turn); rows given as objects come back as those objects.
        late : int
            How many of ``out`` were late.
        """
        m = len(cols)
        pieces: list[EventColumns] = []
        late = 0
        t = cols.t
        i = 0
        while i < m:
            if self._pending is None and self.window > 0.0:
                j, below = self._clean_run(t, i)
                if j > i:
                    pieces.append(self._take(cols, t, i, j, below))
                    i = j
                    continue
            ready, lt = self.push(cols[i])
            if ready or lt:
                pieces.append(EventColumns.of_events(ready + lt))
                late += len(lt)
            i += 1
        return EventColumns.concatenate(pieces), late

    def _clean_run(self, t: np.ndarray, i: int) -> tuple[int, int]:
        """End of the run of events from ``i`` that may go at once; how many reordered."""
        s = t[i:i + self.RUN]
        prev = np.maximum.accumulate(np.concatenate(((self._newest,), s[:-1])))
        with np.errstate(invalid='ignore'):
            near = (s > prev - self.window) & (s <= prev + self.jump)
            ok = np.isfinite(s) & ((prev == -math.inf) | near)
        bad = np.flatnonzero(~ok)
        n = int(bad[0]) if len(bad) else len(s)
        return i + n, int(np.count_nonzero(s[:n] < prev[:n]))

    def _take(self, cols: EventColumns, t: np.ndarray, i: int, j: int,
              below: int) -> EventColumns:
        """Insert the clean run ``cols[i:j]`` and release what it frees."""
        new = cols.slice(i, j)
        s = t[i:j]
        seq0 = self._seq
        self._seq += j - i
        self.reordered += below
        kinds = new.sort_kind()
        seqs = np.arange(seq0, seq0 + j - i, dtype=np.int64)
        if self._heap:                          # held by a one-at-a-time push
            ht, hk, hq, ho = zip(*self._heap)
            self._heap = []
            self._held = (EventColumns.of_events(ho), np.array(hk, np.int64),
                          np.array(hq, np.int64))
        if self._held is not None:
            held, hk, hq = self._held
            every = EventColumns.concatenate((held, new))
            all_k = np.concatenate((hk, kinds))
            all_q = np.concatenate((hq, seqs))
        else:
            every, all_k, all_q = new, kinds, seqs
        all_t = every.t
        order = np.lexsort((all_q, all_k, all_t))
        newest = max(self._newest, float(s.max()))
        self._newest = newest
        sorted_t = all_t[order]
        n = int(np.searchsorted(sorted_t, newest - self.window, side='right'))
        if len(every) > self.max_size:
            self.max_size = len(every)
        rest = order[n:]
        self._held = (every.take(rest), all_k[rest], all_q[rest]) if len(rest) else None
        if n:
            self.last_released = float(sorted_t[n - 1])
            self.released_count += n
        return every.take(order[:n])
