# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The live ROS 2 node ``kew_estimator`` (``ros2 run kew_estimator node``).

A thin shell around the same core the offline reducer runs: DDS messages become events
(:mod:`msg_adapters`), a :class:`kew_estimator.core.ordering.ReorderBuffer` releases them in
header-stamp order after ``filter.reorder_window`` seconds, the single
:class:`kew_estimator.core.estimator.Estimator` turns each IRU sample into a record, and the
record becomes the ICD section 5 messages. Fed the same messages in the same arrival
order, the node therefore publishes what ``kew-estimator reduce`` writes.

Release is driven by newer arrivals; when the input stops, a timer releases the tail
once no message has arrived for a full window (checked on two successive ticks, so a
node that was descheduled takes its queued messages before it decides the input has
stopped). A message older than one already released is *late*: counted and dropped.

Parameters come from the ICD parameter file (``--ros-args --params-file F``) and are
validated by :func:`kew_estimator.core.params.params_from_mapping`, exactly as offline; a
refused file stops start-up with one error line naming the key. Node-only settings live
under ``node`` (see :class:`NodeSettings`).

Diagnostics (1 Hz by default): the filter status of
:func:`kew_estimator.core.diagnostics.filter_status`, with the input-health values of this
node added, and a ``kew_estimator: inputs`` status that is WARN while the valve topic is
silent (rates are still estimated, c.g. and misalignments are not) and ERROR while no
IRU sample arrives.
"""
from __future__ import annotations

import collections
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Optional, Sequence

NODE_NAME = 'kew_estimator'
TOPIC_IRU = '/kew/iru'
TOPIC_VALVE = '/kew/valve_cmd'
T_IMU = 'sensor_msgs/msg/Imu'
T_JOINT_STATE = 'sensor_msgs/msg/JointState'
#: Messages kept in the DDS history of each input before the executor takes them.
INPUT_DEPTH = 1000
#: Latencies kept for the percentiles in the diagnostics.
LATENCY_SAMPLES = 2000


class NodeError(RuntimeError):
    """The node cannot start; the message names the key or file."""


@dataclass(frozen=True)
class NodeSettings:
    """
    The node's own settings (parameter section ``node``, ignored offline).

    Attributes
    ----------
    record_bag : str
        When not empty, a rosbag2 (mcap) directory to create, holding every input
        message as received (log time = receipt time) and every output.
    diagnostics_period : float
        s between ``/diagnostics`` messages (ICD: at most 1 s).
    input_timeout : float
        s without a message after which an input counts as silent.
    iru_reliable : bool
        Subscribe to ``/kew/iru`` reliably (only reliable publishers then connect);
        by default best effort, which both kinds of publisher reach.
    warn_period : float
        s between repeated warnings of one kind (throttling).
    executor : str
        ``events`` (rclpy's C++ events executor) or ``single``
        (``SingleThreadedExecutor``); see :func:`_executor`.
    """

    record_bag: str = ''
    diagnostics_period: float = 1.0
    input_timeout: float = 2.0
    iru_reliable: bool = False
    warn_period: float = 5.0
    executor: str = 'events'


def node_settings(section: Any) -> NodeSettings:
    """
    Validate the ``node`` parameter section.

    Parameters
    ----------
    section : Mapping or None
        ``node`` keys to values.

    Returns
    -------
    NodeSettings
        The settings.

    Raises
    ------
    kew_estimator.core.params.ParamError
        Naming the offending key.
    """
    from kew_estimator.core.params import ParamError

    if section is None:
        return NodeSettings()
    if not hasattr(section, 'items'):
        raise ParamError(f'node: expected a mapping of keys, got {section!r}')
    vals: dict[str, Any] = {}
    for key, value in section.items():
        full = f'node.{key}'
        if key == 'record_bag':
            if not isinstance(value, str):
                raise ParamError(f'{full}: expected a path string, got {value!r}')
        elif key in ('diagnostics_period', 'input_timeout', 'warn_period'):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not value > 0.0:
                raise ParamError(f'{full}: expected a number > 0, got {value!r}')
            if key == 'diagnostics_period' and value > 1.0:
                raise ParamError(f'{full}: the ICD needs diagnostics at least every 1 s, '
                                 f'got {value!r}')
            value = float(value)
        elif key == 'executor':
            if value not in ('events', 'single'):
                raise ParamError(f"{full}: expected 'events' or 'single', got {value!r}")
        elif key == 'iru_reliable':
            if not isinstance(value, bool):
                raise ParamError(f'{full}: expected true or false, got {value!r}')
        else:
            raise ParamError(f'{full}: unknown key')
        vals[key] = value
    return NodeSettings(**vals)


class _Throttle:
    """Log a kind of warning at most once per period, saying how many were suppressed."""

    def __init__(self, logger: Any, period: float) -> None:
        self._logger = logger
        self._period = period
        self._last: dict[str, float] = {}
        self._suppressed: collections.Counter = collections.Counter()

    def warn(self, kind: str, text: str) -> None:
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self._period:
            self._suppressed[kind] += 1
            return
        n = self._suppressed.pop(kind, 0)
        self._last[kind] = now
        more = f' ({n} more since the last warning of this kind)' if n else ''
        self._logger.warning(f'{text}{more}')


class _RateMeter:
    """Message rate over the last ``span`` seconds of receipt times (perf_counter s)."""

    def __init__(self, span: float = 5.0) -> None:
        self._span = span
        self._times: collections.deque = collections.deque()
        self.count = 0
        self.first: Optional[float] = None
        self.last: Optional[float] = None

    def tick(self, t: float) -> None:
        """Count one message received at ``t``."""
        self._times.append(t)
        self.count += 1
        if self.first is None:
            self.first = t
        self.last = t
        self._trim(t)

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] < now - self._span:
            self._times.popleft()

    def rate(self, now: float) -> float:
        """Return messages per second over the span (shorter right after the first)."""
        self._trim(now)
        if self.first is None:
            return 0.0
        elapsed = min(self._span, now - self.first)
        return len(self._times) / elapsed if elapsed > 0.0 else 0.0


def _percentiles(values: Sequence[float]) -> tuple[float, float]:
    """Return p50 and p99 of ``values`` (NaN when empty)."""
    if not values:
        return math.nan, math.nan
    import numpy as np

    p50, p99 = np.percentile(np.asarray(values, dtype=float), [50.0, 99.0])
    return float(p50), float(p99)


class Recorder:
    """
    Record raw CDR messages into a rosbag2 mcap bag (``node.record_bag``).

    Parameters
    ----------
    path : str
        Bag directory to create; it must not exist yet.
    """

    def __init__(self, path: str) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        if os.path.exists(path):
            raise NodeError(f'node.record_bag: {path} exists already; give a new path')
        self.path = path
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, Any] = {}
        self.written = 0
        self.errors = 0

    def add(self, topic: str, msgtype: str) -> None:
        """Declare a topic and its type (before its first message)."""
        if topic not in self._conns:
            self._conns[topic] = self._writer.add_connection(topic, msgtype,
                                                             typestore=self._typestore)

    @property
    def types(self) -> Any:
        """The rosbags type map (name to class) the recorded outputs are built from."""
        return self._typestore.types

    def write(self, topic: str, data: bytes, log_ns: int) -> None:
        """Write one serialised message with log time ``log_ns``."""
        self._writer.write(self._conns[topic], int(log_ns), data)
        self.written += 1

    def write_message(self, topic: str, msg: Any, log_ns: int) -> None:
        """
        Serialise a rosbags message and write it.

        ``rclpy.serialization.serialize_message`` reports 8 bytes more than the CDR of
        some types (``JointState`` in Jazzy), which strict readers refuse, so outputs are
        recorded as the reducer writes them: built from the rosbags types.
        """
        conn = self._conns[topic]
        self.write(topic, self._typestore.serialize_cdr(msg, conn.msgtype), log_ns)

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _type_name(msg_cls: type) -> str:
    """Return ``pkg/msg/Name`` of an rclpy message class."""
    return f'{msg_cls.__module__.split(".")[0]}/msg/{msg_cls.__name__}'


def _params_files(args: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` arguments of a ROS command line."""
    out = []
    for i, a in enumerate(args):
        if a == '--params-file' and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def _ros_param_value(value: Any) -> Any:
    """Turn an rclpy parameter value (arrays may be ``array.array``) into plain Python."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return value


def _flatten(nested: Any, prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in nested.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def _make_node_class() -> type:
    """Define the rclpy node class (rclpy is imported only when the node runs)."""
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message

    from msg_adapters.cdr import decode_imu_cdr, decode_joint_state_cdr
    from msg_adapters import (AdapterError, imu_to_event, iru_event, joint_state_to_event,
                              valve_event)

    class KewEstimatorNode(Node):
        """
        The live estimator node.

        Raises
        ------
        kew_estimator.core.params.ParamError
            From the constructor when the parameters are refused.
        NodeError
            When the record bag cannot be created.
        """

        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            self._recorder: Optional[Recorder] = None
            self.buffer = None

        def start(self, argv: Sequence[str] = ()) -> None:
            """
            Validate the parameters, then create the core, topics and timers.

            Parameters
            ----------
            argv : sequence of str
                The ROS command line (for the provenance of ``--params-file``).
            """
            self.params, self.settings = self._load_parameters(argv)
            self._setup()

        # --- parameters ----------------------------------------------------------------

        def _load_parameters(self, argv: Sequence[str]) -> tuple[Any, NodeSettings]:
            import hashlib

            from kew_estimator.core.params import nest, params_from_mapping

            overrides = getattr(self, '_parameter_overrides', {})
            flat = {name: _ros_param_value(p.value) for name, p in overrides.items()}
            nested = nest(flat)
            files = _params_files(argv)
            sha = ''
            if len(files) == 1:
                try:
                    with open(files[0], 'rb') as fh:
                        sha = hashlib.sha256(fh.read()).hexdigest()
                except OSError:
                    pass
            params = params_from_mapping(nested, source_sha256=sha,
                                         source_path=files[0] if len(files) == 1 else '')
            settings = node_settings(nested.get('node'))
            self._declare(params, settings, overrides)
            return params, settings

        def _declare(self, params: Any, settings: NodeSettings, overrides: dict) -> None:
            """Declare every parameter with its validated value, read-only."""
            from dataclasses import asdict

            from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

            try:
                from kew_estimator.core import params as _config
                kinds: dict[str, tuple] = {}
                for sec, schema in getattr(_config, '_MUST', {}).items():
                    kinds.update({f'{sec}.{k}': v for k, v in schema.items()})
                kinds.update({f'filter.{k}': v
                              for k, v in getattr(_config, '_FILTER_KINDS', {}).items()})
            except Exception:  # ranges are informational only
                kinds = {}
            values = _flatten(params.to_dict())
            values.update(_flatten({'node': asdict(settings)}))
            for name, value in values.items():
                if isinstance(value, tuple):
                    value = list(value)
                if isinstance(value, list) and not value:
                    continue   # rclpy cannot hold an empty array of unknown type
                desc = ParameterDescriptor(
                    name=name, read_only=True, dynamic_typing=True,
                    description='validated at start-up like the offline reducer does; '
                                'restart the node to change it')
                kind = kinds.get(name, (None, None))
                if isinstance(value, float) and kind[1] is None and kind[0] in ('pos', 'nonneg'):
                    desc.floating_point_range = [FloatingPointRange(
                        from_value=0.0, to_value=math.inf, step=0.0)]
                self.declare_parameter(name, value, desc, ignore_override=True)

        # --- set-up --------------------------------------------------------------------

        def _setup(self) -> None:
            from diagnostic_msgs.msg import DiagnosticArray
            from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                                   ReliabilityPolicy)
            from sensor_msgs.msg import Imu, JointState

            from kew_estimator.core.diagnostics import NisMonitor
            from kew_estimator.core.estimator import Estimator, warm_up
            from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard, ReorderBuffer
            from msg_adapters import EstimateMessages, import_types

            self._Imu = Imu
            self._JointState = JointState
            params = self.params
            # compile/load the filter's kernels before subscribing, so the first samples
            # of a flight are not held up (and counted late) by a first-run compilation
            spent = warm_up(params)
            if spent > 1.0:
                self.get_logger().info(f'filter kernels compiled in {spent:.1f} s')
            self.core = CoreGuard(lambda: Estimator(params),
                                  sample_period=params.iru.sample_period)
            self.window = float(self.params.filter.reorder_window)
            self.buffer = ReorderBuffer(self.window, clock_jump_threshold(self.params))
            self._types = import_types()
            self._builder = EstimateMessages(self.params, self._types)
            # core times are seconds from the flight epoch, chosen at the first message
            # (_epoch): output stamps are then the input stamps to the nanosecond
            self._epoch_ns: Optional[int] = None
            # the reducer's byte template of the estimate messages (verified against
            # rosbags' serialiser at start): publishing its CDR payloads skips building
            # and converting six rclpy messages per sample, most of the node's latency
            self._framer = None
            try:
                from rosbags.typesys import get_typestore, Stores

                from kew_estimator.io.cdrtemplate import RecordFramer
                store = get_typestore(Stores.ROS2_JAZZY)
                framer = RecordFramer(EstimateMessages(self.params, store.types), store,
                                      list(range(len(self._builder.topics()))))
                if framer.ok:
                    self._framer = framer
            except Exception as exc:  # the message path below still works
                self.get_logger().warn(f'publishing built messages ({exc!r})')
            self._throttle = _Throttle(self.get_logger(), self.settings.warn_period)

            reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)
            # sensor-data profile (best effort, volatile) with a deep history, so that a
            # busy executor does not lose samples a best-effort publisher already sent
            best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                                     reliability=ReliabilityPolicy.BEST_EFFORT,
                                     durability=DurabilityPolicy.VOLATILE)
            out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                 reliability=ReliabilityPolicy.RELIABLE)

            self._pubs: dict[str, Any] = {}
            for topic, tname in self._builder.topics():
                self._pubs[topic] = self.create_publisher(self._types[tname], topic, out_qos)
            self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

            path = self.settings.record_bag
            if path:
                self._recorder = Recorder(path)
                self._recorder.add(TOPIC_IRU, T_IMU)
                self._recorder.add(TOPIC_VALVE, T_JOINT_STATE)
                for topic, tname in self._builder.topics():
                    self._recorder.add(topic, tname)
                self._recorder.add('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
                self._rec_builder = EstimateMessages(self.params, self._recorder.types)

            # counters and meters for the input-health diagnostics
            self.adapter_rejected: collections.Counter = collections.Counter()
            self.notes: collections.Counter = collections.Counter()
            self.late: collections.Counter = collections.Counter()
            self.errors: collections.Counter = collections.Counter()
            self.iru_rate = _RateMeter()
            self.valve_rate = _RateMeter()
            self.latency: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
            self.processing: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
            self.published = 0
            self.nis_monitor = NisMonitor()
            self._arrivals = 0
            self._iru_outages = 0
            self._iru_silent = False
            self._arrivals_at_tick = -1
            self._last_arrival = time.monotonic()
            self._start = time.monotonic()

            self.create_subscription(Imu, TOPIC_IRU, self._on_iru,
                                     reliable if self.settings.iru_reliable else best_effort,
                                     raw=True)
            self.create_subscription(JointState, TOPIC_VALVE, self._on_valve, reliable,
                                     raw=True)
            tick = min(max(self.window / 2.0, 0.01), 0.1)
            # steady clock: with use_sim_time the ROS clock stops with /clock, but the tail
            # must still be released and the diagnostics still say that input stopped
            from rclpy.clock import Clock, ClockType

            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._release_timer = self.create_timer(tick, self._on_release_timer, clock=steady)
            self._diag_timer = self.create_timer(self.settings.diagnostics_period,
                                                 self._on_diagnostics, clock=steady)
            self.get_logger().info(
                f'estimating {", ".join(self.params.state_names)}; reorder window '
                f'{self.window:g} s' + (f'; recording to {path}' if path else ''))

        # --- input ---------------------------------------------------------------------

        def _record(self, topic: str, data: bytes) -> None:
            if self._recorder is None:
                return
            try:
                self._recorder.write(topic, data, self.get_clock().now().nanoseconds)
            except Exception as exc:  # a full disk must not stop the estimator
                self._recorder.errors += 1
                self._throttle.warn('record', f'node.record_bag: write failed ({exc})')

        def _epoch(self, data: bytes) -> int:
            """Return the flight epoch: the whole second of the first stamp received, ns."""
            if self._epoch_ns is None:
                import struct

                from msg_adapters.stamps import flight_epoch

                try:    # header.stamp leads every input message (CDR, either byte order)
                    sec, nsec = struct.unpack_from(
                        '<iI' if bytes(data[1:2]) == b'\x01' else '>iI', data, 4)
                    epoch = flight_epoch(sec * 1_000_000_000 + nsec)
                except struct.error:
                    return 0            # not this one: the next message chooses
                self._epoch_ns = epoch
                for builder in (self._builder, getattr(self._framer, 'messages', None),
                                getattr(self, '_rec_builder', None)):
                    if builder is not None:
                        builder.epoch_ns = epoch
            return self._epoch_ns

        def _on_iru(self, data: bytes) -> None:
            receipt = time.perf_counter()
            self._arrival(receipt)
            self.iru_rate.tick(receipt)
            self._record(TOPIC_IRU, data)
            try:
                try:
                    # the reducer's decoder: the same bytes become the same event
                    epoch = self._epoch(data)
                    f = decode_imu_cdr(data, epoch)
                    if f is not None:
                        event = iru_event(f[0], f[1], f[2], f[3], f[4], receipt, self.notes)
                    else:
                        event = imu_to_event(deserialize_message(data, self._Imu),
                                             receipt=receipt, notes=self.notes,
                                             epoch_ns=epoch)
                except AdapterError as exc:
                    self.adapter_rejected[f'iru_{exc.reason}'] += 1
                    self._throttle.warn('iru_adapter', f'{TOPIC_IRU}: sample rejected ({exc})')
                    return
                self._push(event, receipt)
            except Exception as exc:  # never die on one message
                self.errors['iru'] += 1
                self._throttle.warn('iru_error', f'{TOPIC_IRU}: message dropped ({exc!r})')

        def _on_valve(self, data: bytes) -> None:
            receipt = time.perf_counter()
            self._arrival(receipt)
            self.valve_rate.tick(receipt)
            self._record(TOPIC_VALVE, data)
            try:
                try:
                    epoch = self._epoch(data)
                    f = decode_joint_state_cdr(data, epoch)
                    if f is not None:
                        event = valve_event(f[0], f[1], f[2], receipt)
                    else:
                        event = joint_state_to_event(
                            deserialize_message(data, self._JointState), receipt=receipt,
                            epoch_ns=epoch)
                except AdapterError as exc:
                    self.adapter_rejected[f'valve_{exc.reason}'] += 1
                    self._throttle.warn('valve_adapter',
                                        f'{TOPIC_VALVE}: command rejected ({exc})')
                    return
                self._push(event, receipt)
            except Exception as exc:  # never die on one message
                self.errors['valve'] += 1
                self._throttle.warn('valve_error', f'{TOPIC_VALVE}: message dropped ({exc!r})')

        def _arrival(self, receipt: float) -> None:
            self._arrivals += 1
            self._last_arrival = time.monotonic()

        # --- ordering ------------------------------------------------------------------

        def _push(self, event: Any, trigger: float) -> None:
            released, late = self.buffer.push(event)
            for ev in late:
                kind = 'iru' if hasattr(ev, 'rate') else 'valve'
                self.late[kind] += 1
                topic = TOPIC_IRU if kind == 'iru' else TOPIC_VALVE
                self._throttle.warn(f'late_{kind}', f'{topic}: message stamped {ev.t:.6f} '
                                    'arrived after later ones were processed (reorder '
                                    f'window {self.window:g} s); dropped')
                # the estimator counts it as the reducer's does (and uses none of it)
                self._process(ev, trigger)
            for ev in released:
                self._process(ev, trigger)

        def _on_release_timer(self) -> None:
            # Flush only after a whole tick without arrivals seen by two ticks: a node that
            # was descheduled takes its queued messages before deciding the input stopped.
            idle = self._arrivals == self._arrivals_at_tick
            self._arrivals_at_tick = self._arrivals
            if idle and time.monotonic() - self._last_arrival >= self.window:
                self.flush(final=False)

        @property
        def estimator(self) -> Any:
            """Return the current core (a fresh one after a restart by the guard)."""
            return self.core.estimator

        def flush(self, final: bool = True) -> None:
            """
            Release and process everything still held in the reorder buffer.

            Parameters
            ----------
            final : bool
                End of input: a stamp discontinuity nothing confirmed is dropped.
            """
            try:
                released = self.buffer.flush(final)
            except Exception as exc:
                self.errors['flush'] += 1
                self._throttle.warn('flush', f'reorder buffer flush failed ({exc!r})')
                return
            now = time.perf_counter()
            for ev in released:
                self._process(ev, now)

        def _process(self, event: Any, trigger: float) -> None:
            core = self.core
            n_err, n_restart = sum(core.errors.values()), core.restarts
            try:
                record = core.process(event)
            except Exception as exc:  # a core bug must not take the node down
                self.errors['estimator'] += 1
                self._throttle.warn('estimator', f'estimator failed on the event stamped '
                                    f'{getattr(event, "t", math.nan):.6f} ({exc!r}); dropped')
                return
            if sum(core.errors.values()) != n_err:
                self._throttle.warn('estimator', f'estimator failed on the event stamped '
                                    f'{event.t:.6f} ({core.last_error}); dropped')
            if core.restarts != n_restart:
                t, reason = self.estimator.stats.resets[-1]
                self._throttle.warn('restart', f'estimator restarted at {t:.6f} ({reason})')
            if record is None:
                return
            self.nis_monitor.update(record)
            self._publish_record(record)
            done = time.perf_counter()
            receipt = getattr(event, 'receipt', None)
            if receipt is not None:
                self.latency.append(done - receipt)
                self.processing.append(done - max(trigger, receipt))

        def _publish_record(self, record: Any) -> None:
            if self._framer is not None and self._publish_raw(record):
                return
            try:
                msgs = self._builder.build(record)
            except Exception as exc:
                self.errors['output'] += 1
                self._throttle.warn('output', f'cannot build the outputs of the sample '
                                    f'stamped {record.stamp:.6f} ({exc!r})')
                return
            for topic, msg in msgs:
                pub = self._pubs[topic]
                try:
                    # the C-side conversion and DDS write are a third of the work per
                    # sample: skip topics nobody subscribes to (the record bag has them all)
                    if pub.get_subscription_count():
                        pub.publish(msg)
                except Exception as exc:  # e.g. the context was shut down meanwhile
                    self.errors['publish'] += 1
                    self._throttle.warn('publish', f'{topic}: publish failed ({exc!r})')
            self.published += 1
            self._record_outputs(record)

        def _record_outputs(self, record: Any) -> None:
            """Write the record's outputs to the record bag, when recording."""
            if self._recorder is None:
                return
            try:
                now = self.get_clock().now().nanoseconds
                for topic, msg in self._rec_builder.build(record):
                    self._recorder.write_message(topic, msg, now)
            except Exception as exc:
                self._recorder.errors += 1
                self._throttle.warn('record', f'node.record_bag: write failed ({exc!r})')

        def _publish_raw(self, record: Any) -> bool:
            """Publish the record's serialised messages from the byte template."""
            from kew_estimator.io.mcapwriter import MESSAGE_HEADER

            try:
                block = self._framer.frame(record, 0, 0)
            except Exception:
                return False
            head = MESSAGE_HEADER.size
            layout = self._framer.layout
            for (topic, _), (_, start, end) in zip(self._builder.topics(), layout):
                pub = self._pubs[topic]
                try:
                    if pub.get_subscription_count():
                        pub.publish(block[start + head:end])
                except Exception as exc:  # e.g. the context was shut down meanwhile
                    self.errors['publish'] += 1
                    self._throttle.warn('publish', f'{topic}: publish failed ({exc!r})')
            self.published += 1
            self._record_outputs(record)
            return True

        # --- diagnostics ---------------------------------------------------------------

        def input_values(self) -> list[tuple[str, str]]:
            """Input-health key/values added to the filter status."""
            now = time.perf_counter()
            p50, p99 = _percentiles(self.latency)
            q50, q99 = _percentiles(self.processing)
            core = getattr(getattr(self.estimator, 'stats', None), 'rejected', {}) or {}
            vals = [
                ('iru_rate_hz', f'{self.iru_rate.rate(now):.1f}'),
                ('valve_rate_hz', f'{self.valve_rate.rate(now):.1f}'),
                ('iru_received', str(self.iru_rate.count)),
                ('valve_received', str(self.valve_rate.count)),
                ('late_iru', str(self.late['iru'])),
                ('late_valve', str(self.late['valve'])),
                ('reorder_window_s', f'{self.window:g}'),
                ('reorder_held', str(len(self.buffer))),
                ('reorder_max_held', str(self.buffer.max_size)),
                ('latency_p50_ms', f'{p50 * 1e3:.3f}'),
                ('latency_p99_ms', f'{p99 * 1e3:.3f}'),
                ('processing_latency_p50_ms', f'{q50 * 1e3:.3f}'),
                ('processing_latency_p99_ms', f'{q99 * 1e3:.3f}'),
                ('published_records', str(self.published)),
            ]
            vals += [(f'rejected_adapter_{k}', str(n)) for k, n in sorted(
                self.adapter_rejected.items())]
            vals += [(f'rejected_core_{k}', str(n)) for k, n in sorted(dict(core).items())]
            vals += [(f'rejected_stamp_outlier_{k}', str(n))
                     for k, n in sorted(self.buffer.outliers.items())]
            vals += [('clock_jumps', str(self.buffer.jumps)),
                     ('reordered', str(self.buffer.reordered)),
                     ('iru_gaps', str(self.core.gaps)),
                     ('iru_longest_gap_s', f'{self.core.longest_gap:.3f}'),
                     ('iru_outages', str(self._iru_outages)),
                     ('resets', str(len(getattr(self.estimator.stats, 'resets', ())))),
                     ('restarts_by_guard', str(self.core.restarts))]
            vals += [(f'note_{k}', str(n)) for k, n in sorted(self.notes.items())]
            vals += [(f'error_{k}', str(n)) for k, n in sorted(self.errors.items())]
            vals += [(f'error_core_{k}', str(n)) for k, n in sorted(self.core.errors.items())]
            if self._recorder is not None:
                vals += [('record_bag', self._recorder.path),
                         ('record_errors', str(self._recorder.errors))]
            return vals

        def inputs_status(self) -> Any:
            """Return the ``kew_estimator: inputs`` status (0 OK, 1 WARN, 2 ERROR)."""
            from kew_estimator.core.diagnostics import Status

            now = time.perf_counter()
            timeout = self.settings.input_timeout
            up = time.monotonic() - self._start
            iru_age = math.inf if self.iru_rate.last is None else now - self.iru_rate.last
            valve_age = math.inf if self.valve_rate.last is None else now - self.valve_rate.last
            silent = iru_age > timeout
            if silent and not self._iru_silent and math.isfinite(iru_age):
                self._iru_outages += 1   # the IRU stream stopped after it had started
            self._iru_silent = silent
            if silent:
                level = 2
                text = (f'no IRU sample on {TOPIC_IRU} for {iru_age:.1f} s'
                        if math.isfinite(iru_age) else f'no IRU sample on {TOPIC_IRU} yet')
            elif valve_age > timeout:
                level = 1
                text = (f'no valve command on {TOPIC_VALVE} for {min(valve_age, up):.1f} s: '
                        'body rates are estimated, c.g. and misalignments are not')
            else:
                level, text = 0, 'IRU samples and valve commands arriving'
            late = self.late['iru'] + self.late['valve']
            bad = sum(self.adapter_rejected.values()) + sum(self.errors.values())
            if level == 0 and (late or bad):
                text += f' ({late} late, {bad} malformed or failed so far)'
            keep = ('iru_rate_hz', 'valve_rate_hz', 'iru_received', 'valve_received',
                    'late_iru', 'late_valve', 'reorder_window_s', 'iru_outages', 'iru_gaps',
                    'clock_jumps', 'reordered')
            vals = [('iru_age_s', f'{iru_age:.3f}'), ('valve_age_s', f'{valve_age:.3f}')]
            vals += [(k, v) for k, v in self.input_values()
                     if k in keep or k.startswith(('rejected_adapter_', 'error_'))]
            return Status(level=level, name='kew_estimator: inputs', message=text,
                          values=vals)

        def _on_diagnostics(self) -> None:
            from msg_adapters import diagnostics_to_msg

            try:
                statuses = self.statuses()
                t = self.get_clock().now().nanoseconds
                self._diag_pub.publish(diagnostics_to_msg(statuses, 0.0, self._types, t))
                if self._recorder is not None:
                    self._recorder.write_message(
                        '/diagnostics',
                        diagnostics_to_msg(statuses, 0.0, self._recorder.types, t), t)
            except Exception as exc:
                self.errors['diagnostics'] += 1
                self._throttle.warn('diagnostics', f'/diagnostics failed ({exc!r})')

        def statuses(self) -> list:
            """Return the filter status and the inputs status."""
            from kew_estimator.core.diagnostics import filter_status

            inputs = self.inputs_status()
            record = getattr(self.estimator, 'last_record', None)
            filt = filter_status(self.estimator, record, extra=dict(self.input_values()),
                                 nis_monitor=self.nis_monitor,
                                 valve_seen=self.valve_rate.count > 0,
                                 warnings=[inputs.message] if inputs.level else [])
            return [filt, inputs]

        # --- shutdown ------------------------------------------------------------------

        def close(self) -> None:
            """Flush the reorder buffer and close the record bag (idempotent)."""
            if getattr(self, 'buffer', None) is not None:
                self.flush()
            if self._recorder is not None:
                try:
                    self._recorder.close()
                except Exception as exc:
                    self.get_logger().error(f'node.record_bag: cannot close ({exc})')
                self._recorder = None

    return KewEstimatorNode


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the node until SIGINT or SIGTERM.

    The shape of the ROS 2 demos' ``main()`` (init, spin, destroy, try_shutdown), with
    one change: SIGINT and SIGTERM are handled here rather than by rclpy. rclpy's own
    handler shuts the context down *and* raises ``KeyboardInterrupt`` a moment later,
    which can land in the middle of the clean-up; here a signal only stops the spin
    loop, so the tail of the reorder buffer is still processed and published, the
    record bag is closed, and the exit status is 0. ``KeyboardInterrupt`` and
    ``ExternalShutdownException`` (context shut down elsewhere) end it cleanly too.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (``--ros-args ...``); ``sys.argv[1:]``
        by default.

    Returns
    -------
    int
        0 after a clean shutdown, 1 when start-up was refused (one error line).
    """
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from kew_estimator.core.params import ParamError

    args = list(sys.argv[1:] if argv is None else argv)
    # rcl refuses a list that mixes integers and floats ([1557, 1557.0]), which the
    # reducer accepts: hand rcl a copy with such lists written as floats
    ros_args, temps = _coerce_mixed_lists(args)
    try:
        rclpy.init(args=[NODE_NAME] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:
        print(f'{NODE_NAME}: {_init_error(exc, args)}', file=sys.stderr)
        return 1
    finally:
        for path in temps:
            os.unlink(path)

    stop: list[int] = []

    def on_signal(signum: int, frame: Any) -> None:
        stop.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    status = 0
    try:
        node = _make_node_class()()
        node.start(args)
        executor = _executor(node.settings.executor, SingleThreadedExecutor)
        executor.add_node(node)
        import gc

        # start-up objects never die: keep the collector from walking them on every pass,
        # which shows as millisecond latency spikes
        gc.collect()
        gc.freeze()
        # the node's timers wake the wait at least every 0.1 s, so a signal is seen soon
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (ParamError, NodeError) as exc:
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(NODE_NAME)
        logger.error(f'refusing to start: {exc}')
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            finally:
                if executor is not None:
                    executor.shutdown(timeout_sec=1.0)
                node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status


def _executor(kind: str, fallback: type) -> Any:
    """
    Return the executor ``node.executor`` names.

    ``events`` (default): rclpy's C++ events executor, which halves the node's CPU at
    100 Hz and keeps up with 1 kHz, where the Python executor's per-wait bookkeeping of
    every publisher's QoS event handlers costs more than the filter. ``single``: the
    classic ``SingleThreadedExecutor``, also used when the events executor is missing.
    """
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return fallback()


def _init_error(exc: Exception, args: Sequence[str]) -> str:
    """One line for an rclpy.init failure, naming the key when our loader can."""
    from kew_estimator.core.params import ParamError, load_params

    for path in _params_files(args):
        try:
            load_params(path, NODE_NAME)
        except ParamError as perr:
            return f'refusing to start: {perr}'
    import re

    text = ' '.join(str(exc).split())
    if 'Sequence should be of same type' in text:
        found = re.search(r'line_num (\d+)', text)
        files = _params_files(args)
        key = None
        if found and len(files) == 1:
            key = _key_at_line(files[0], int(found.group(1)))
        return (f'refusing to start: {key or files[0] if files else "parameter file"}: a list '
                'mixes integers and floats, which ROS 2 parameters cannot hold (write every '
                'element as a float, e.g. 1557.0)')
    return f'cannot start ROS 2: {text}'


def _coerce_mixed_lists(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """
    Replace parameter files holding lists of mixed ints and floats by float copies.

    Parameters
    ----------
    args : sequence of str
        The ROS command line.

    Returns
    -------
    args : list of str
        The command line, ``--params-file`` arguments pointing at copies where needed.
    temps : list of str
        Copies to delete once rcl has read them.
    """
    import tempfile

    import yaml

    from kew_estimator.core.params import yaml_load

    def fix(node: Any) -> tuple[Any, bool]:
        if isinstance(node, dict):
            changed = False
            out = {}
            for k, v in node.items():
                out[k], c = fix(v)
                changed |= c
            return out, changed
        if isinstance(node, list):
            kinds = {type(v) for v in node}
            if kinds == {int, float}:
                return [float(v) for v in node], True
        return node, False

    out, temps = list(args), []
    for i, a in enumerate(args[:-1]):
        if a != '--params-file':
            continue
        try:
            with open(args[i + 1], 'rb') as fh:
                doc, changed = fix(yaml_load(fh))
        except Exception:
            continue   # rcl reports unreadable files itself
        if changed:
            fd, path = tempfile.mkstemp(prefix='kew_estimator_params_', suffix='.yaml')
            with os.fdopen(fd, 'w') as fh:
                yaml.safe_dump(doc, fh)
            out[i + 1] = path
            temps.append(path)
    return out, temps


def _key_at_line(path: str, line: int) -> Optional[str]:
    """Return the dotted parameter name whose value spans 1-based ``line`` of a YAML file."""
    import yaml

    try:
        with open(path, 'rb') as fh:
            root = yaml.compose(fh)
    except Exception:
        return None
    best: Optional[str] = None

    def walk(node: Any, prefix: str) -> None:
        nonlocal best
        if not isinstance(node, yaml.MappingNode):
            return
        for k, v in node.value:
            name = f'{prefix}{k.value}'
            # rcl counts lines from 1 and may report the line after a flow sequence
            if k.start_mark.line + 1 <= line <= v.end_mark.line + 1:
                if isinstance(v, yaml.MappingNode):
                    walk(v, name + '.')
                else:
                    best = name
    walk(root, '')
    if best is not None:
        parts = best.split('.')
        if len(parts) > 2 and parts[1] == 'ros__parameters':
            best = '.'.join(parts[2:])
    return best


if __name__ == '__main__':
    sys.exit(main())
