# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The live ROS 2 node ``kew_estimator`` (``ros2 run kew_estimator node``).

A thin shell around the same core the offline reducer runs: DDS messages become events
(:mod:`msg_adapters`), a :class:`kew_estimator.core.ordering.ReorderBuffer` releases them in
header-stamp order after ``filter.reorder_window`` seconds, the
:class:`kew_estimator.core.ordering.CoreGuard` passes each to the single
:class:`kew_estimator.core.estimator.Estimator`, which turns each IRU sample into a record,
and the record becomes the ICD section 5 messages. Fed the same messages in the same
arrival order, the node therefore publishes what ``kew-estimator reduce`` writes.

Release is driven by newer arrivals; when the input stops, a timer releases the tail
once no message has arrived for a full window (checked on two successive ticks, so a
node that was descheduled takes its queued messages before it decides the input has
stopped). A message older than one already released is *late*: counted and dropped.

When the node falls behind its input (a loaded machine), the queue is bounded by age: an
IRU sample that waited longer than ``node.max_queue_age`` in the input queue (as
:class:`kew_estimator.ros.health.BacklogMeter` estimates it) is *shed*: counted as
``shed_iru``, recorded, not filtered (the filter coasts over it as over a lost sample).
What the node publishes is then never much older than that bound, where a backlog would
otherwise grow to seconds. Valve commands are cheap and carry state: never shed.

Parameters come from the ICD parameter file (``--ros-args --params-file F``) and are
validated by :func:`kew_estimator.core.params.params_from_mapping`, exactly as offline; a
refused file stops start-up with one error line naming the key. Node-only settings live
under ``node`` (see :class:`kew_estimator.ros.settings.NodeSettings`).

Diagnostics (1 Hz by default): the filter status of
:func:`kew_estimator.core.diagnostics.filter_status`, with the input-health values of this
node added (:mod:`kew_estimator.ros.health`), and a ``kew_estimator: inputs`` status that
is WARN while the valve topic is silent (rates are still estimated, c.g. and
misalignments are not) or samples are being shed, and ERROR while no IRU sample arrives.
"""
from __future__ import annotations

import dataclasses
import functools
import gc
import hashlib
import math
import os
import signal
import sys
import struct
import time
from typing import Any, Callable, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool, Trigger

from kew_estimator.core.params import nest, node_key_mismatch, ParamError, params_from_mapping
from kew_estimator.core.params import read_param_file, ros_declarations
from kew_estimator.icd import T_DIAG_ARRAY, T_IMU, T_JOINT_STATE, TOPIC_DIAGNOSTICS, \
    TOPIC_IRU, TOPIC_VALVE
from kew_estimator.ros.args import split_ros_args
from kew_estimator.ros.flightlog import FlightLog, stamp_name
from kew_estimator.ros.health import BacklogMeter, InputHealth, Throttle
from kew_estimator.ros.recorder import Recorder
from kew_estimator.ros.services import runtime_change_refusal, serve, ServiceCounts
from kew_estimator.ros.settings import NodeError, node_settings, NodeSettings
from kew_estimator.ros.startup import coerce_mixed_lists, init_error, make_executor, \
    params_files
from msg_adapters.cdr import decode_imu_cdr, decode_joint_state_cdr
from msg_adapters.stamps import flight_epoch
from msg_adapters import (AdapterError, diagnostics_to_msg, EstimateMessages, import_types,
                          imu_to_event, iru_event, joint_state_to_event, valve_event)

from kew_estimator.icd import NODE_NAME
#: Messages kept in the DDS history of each input before the executor takes them; the
#: age bound (``node.max_queue_age``) sheds IRU samples long before this fills at 1 kHz.
INPUT_DEPTH = 1000
#: s; the diagnostics wait at most this long for the next IRU sample to be published
DIAG_DEFER = 0.05

USAGE = '''usage: kew-estimator node [--ros-args ...]
       ros2 run kew_estimator node [--ros-args ...]

Run the live estimator node (a managed ROS 2 node named kew_estimator).

  --ros-args --params-file FILE   the parameter file (config/reference.yaml's form)
  --ros-args -r __ns:=/veh1       run under a namespace: topics become /veh1/kew/...
  --ros-args -r /kew/iru:=/imu    remap one topic
  --ros-args -p node.autostart:=false
                                  wait unconfigured for a lifecycle manager

Services: ~/reset, ~/save (std_srvs/Trigger), ~/enable_parameter_estimation
(std_srvs/SetBool); lifecycle: ~/get_state, ~/change_state. Exit status 0 after a
clean shutdown, 2 when the parameter file is refused, 1 when start-up failed otherwise.'''

__all__ = ['KewEstimatorNode', 'main', 'NODE_NAME', 'NodeError', 'NodeSettings',
           'node_settings']


def _ros_param_value(value: Any) -> Any:
    """Turn an rclpy parameter value (arrays may be ``array.array``) into plain Python."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return value


def _flatten(nested: Any, prefix: str = '') -> dict[str, Any]:
    """Return ``{'a.b': v}`` of ``{'a': {'b': v}}``."""
    out: dict[str, Any] = {}
    for k, v in nested.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def _callback(method: Callable) -> Callable:
    """Mark a node method as an executor callback, for the backlog estimate."""
    @functools.wraps(method)
    def wrapper(self: KewEstimatorNode, *args: Any) -> None:
        self.backlog.begin(time.perf_counter())
        try:
            method(self, *args)
        finally:
            self.backlog.end()
    return wrapper


def _sha256(path: str) -> str:
    """Return the hex digest of a file, '' when it cannot be read."""
    try:
        with open(path, 'rb') as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return ''


class KewEstimatorNode(LifecycleNode):
    """
    The live estimator node: inputs to ordered events to the core to published records.

    A managed (lifecycle) node. *configure* validates the parameters and loads the
    filter kernels; *activate* starts the filter at its prior, opens a record bag
    segment and subscribes; *deactivate* stops taking inputs (the last estimates and
    the diagnostics stay); *cleanup* and *shutdown* close the record bag.
    :meth:`start` takes the first two steps at once (``node.autostart``).

    Parameters
    ----------
    argv : sequence of str
        The ROS command line (for the provenance of ``--params-file``).
    """

    def __init__(self, argv: Sequence[str] = ()) -> None:
        super().__init__(NODE_NAME)
        self._argv = list(argv)
        self._recorder: Optional[Recorder] = None
        self.buffer: Any = None
        self.core: Any = None
        self.nis_monitor: Any = None
        self.params: Any = None
        self.settings = NodeSettings()
        self.health = InputHealth()
        self.backlog = BacklogMeter()
        self.flight = FlightLog()
        self.service_counts = ServiceCounts()
        self.last_error = ''
        self.state = 'unconfigured'
        self._closed = False
        self._throttle = Throttle(self.get_logger(), self.settings.warn_period)
        self._nested: dict[str, Any] = {}
        self._declared: dict[str, bool] = {}   # name -> read-only
        self._dirty = False
        self._estimate_parameters = True
        self._subs: list[Any] = []
        self._release_timer: Any = None
        self._diag_due: Optional[float] = None
        self._pubs: dict[str, Any] = {}
        self._types = import_types()
        self._diag_pub = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(1.0, self._on_diagnostics, clock=self._steady)
        self._make_services()
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _make_services(self) -> None:
        """Create ``~/reset``, ``~/save`` and ``~/enable_parameter_estimation``."""
        log = self.get_logger()
        for name, srv, action in (('reset', Trigger, self._reset),
                                  ('save', Trigger, self._save),
                                  ('enable_parameter_estimation', SetBool,
                                   self._enable_parameter_estimation)):
            self.create_service(srv, f'~/{name}',
                                serve(name, lambda: self.state, self.service_counts, action, log))

    def autostart_wanted(self) -> bool:
        """Return ``node.autostart`` as the parameter file gives it (true by default)."""
        override = getattr(self, '_parameter_overrides', {}).get('node.autostart')
        return override is None or override.value is not False

    def start(self) -> None:
        """
        Configure, then activate: what ``node.autostart`` does.

        Raises
        ------
        kew_estimator.core.params.ParamError
            When the parameters are refused.
        NodeError
            When the node cannot start otherwise (e.g. the record bag).
        """
        self._autostarting = True   # main() reports a refusal: one line, not two
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise self._start_error or NodeError(self.last_error or 'configure failed')
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise self._start_error or NodeError(self.last_error or 'activate failed')

    # --- lifecycle transitions -----------------------------------------------------

    def _transition(self, step: Callable[[], None], goal: str) -> TransitionCallbackReturn:
        """Run one transition; a refusal is logged on one line and leaves the state."""
        self._start_error: Optional[Exception] = None
        try:
            step()
        except (ParamError, NodeError) as exc:
            self.last_error, self._start_error = str(exc), exc
            if not getattr(self, '_autostarting', False):
                self.get_logger().error(f'configure refused: {exc}' if goal == 'inactive'
                                        and self.state == 'unconfigured'
                                        else f'transition refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # rclpy would turn it into ERROR silently
            self.last_error = f'{exc!r}'
            self._start_error = NodeError(f'{goal} failed ({exc!r})')
            self.get_logger().error(f'{goal} failed ({exc!r})')
            return TransitionCallbackReturn.FAILURE
        self.state, self.last_error = goal, ''
        self._autostarting = False
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters; load the kernels; create the outputs."""
        return self._transition(self.configure, 'inactive')

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the filter at its prior, open a record segment, subscribe."""
        return self._transition(self.activate, 'active')

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop taking inputs; keep the estimates and diagnostics."""
        return self._transition(self.deactivate, 'inactive')

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the record bag and drop the filter."""
        return self._transition(self.cleanup, 'unconfigured')

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Flush what is held and close the record bag."""
        return self._transition(self.close, 'finalized')

    def configure(self) -> None:
        """Validate the parameters; load the kernels; create the core and the outputs."""
        self.params, self.settings = self._load_parameters(self._argv)
        self._throttle = Throttle(self.get_logger(), self.settings.warn_period)
        log = self.get_logger()
        # the first start after an install compiles the kernels for a minute or more:
        # say so before, so that a silent start is not taken for a hang
        log.info('loading the filter kernels (compiled on the first start after an '
                 'install, which takes a minute or more)')
        t0 = time.perf_counter()
        self._load_kernels()
        self._make_core()
        self._make_outputs()
        self._warm_outputs()
        log.info(f'filter kernels ready in {time.perf_counter() - t0:.1f} s')
        self.destroy_timer(self._diag_timer)
        self._diag_timer = self.create_timer(self.settings.diagnostics_period,
                                             self._on_diagnostics, clock=self._steady)

    def activate(self) -> None:
        """Start the filter at its prior, open a record segment, subscribe, start timers."""
        if self._dirty:
            self.params = self._rebuild_params()
            self._dirty = False
        self._new_flight()
        self._subscribe()
        self._make_timers()
        path = self._recorder.path if self._recorder is not None else ''
        self.get_logger().info(
            f'estimating {", ".join(self.params.state_names)} from {self.health.topics["iru"]}'
            f' and {self.health.topics["valve"]}; reorder window {self.window:g} s'
            + (f'; recording to {path}' if path else ''))

    def deactivate(self) -> None:
        """Unsubscribe and release what the reorder buffer holds; close the segment."""
        for sub in self._subs:
            self.destroy_subscription(sub)
        self._subs = []
        if self._release_timer is not None:
            self.destroy_timer(self._release_timer)
            self._release_timer = None
        self.flush()
        self._close_recorder()
        self.get_logger().info(f'inactive: {self.summary()}')

    def cleanup(self) -> None:
        """Close the record bag; back to unconfigured (parameters can be reloaded)."""
        self._close_recorder()
        self.core = self.buffer = None

    def _new_flight(self) -> None:
        """Start a new flight: the filter at its prior, counters at zero, a new segment."""
        from kew_estimator.core.diagnostics import NisMonitor

        self._close_recorder()
        self._make_core()
        # a new flight takes its time epoch from its own first message, as its reduction
        # does (the input decoders on main read it from here)
        self._epoch_ns = None
        self.health.pauses.close()   # its gc callback goes with it
        self.health = InputHealth()
        self.health.topics = {'iru': self.resolve_topic_name(TOPIC_IRU.lstrip('/')),
                              'valve': self.resolve_topic_name(TOPIC_VALVE.lstrip('/'))}
        self.nis_monitor = NisMonitor()
        self.flight = FlightLog(keep=bool(self.settings.save_dir))
        self._open_recorder()

    # --- services ------------------------------------------------------------------

    def _reset(self, request: Any) -> tuple[bool, str]:
        """``~/reset``: the tail of this flight is processed, then a new flight starts."""
        self.flush()
        done = self.summary()
        self._new_flight()
        seg = f'; recording to {self._recorder.path}' if self._recorder is not None else ''
        return True, f'filter restarted at its prior (previous flight: {done}){seg}'

    def _save(self, request: Any) -> tuple[bool, str]:
        """``~/save``: the reduction of the flight so far, into a new folder."""
        if not self.settings.save_dir:
            return False, '~/save refused: node.save_dir is not set in the parameter file'
        return True, self.flight.save(self.params, self.settings.save_dir)

    def _enable_parameter_estimation(self, request: Any) -> tuple[bool, str]:
        """``~/enable_parameter_estimation``: hold or resume c.g. and misalignments."""
        self._estimate_parameters = bool(request.data)
        if self.core is not None:
            self.estimator.set_parameter_estimation(self._estimate_parameters)
        if self._estimate_parameters:
            return True, 'estimating c.g. and misalignments'
        return True, 'c.g. and misalignments held; the rates go on being estimated'

    def summary(self) -> str:
        """One line: samples processed and rejected, the record bag."""
        stats = getattr(self.estimator, 'stats', None) if self.core is not None else None
        processed = getattr(stats, 'processed', 0) if stats is not None else 0
        rejected = sum(dict(getattr(stats, 'rejected', {}) or {}).values()) if stats else 0
        return (f'{processed} samples processed, {rejected} rejected, '
                f'{self.health.shed["iru"]} shed')

    # --- parameters ----------------------------------------------------------------

    def _load_parameters(self, argv: Sequence[str]) -> tuple[Any, NodeSettings]:
        """Validate the parameters rcl read as the reducer does; declare them."""
        overrides = getattr(self, '_parameter_overrides', {})
        flat = {name: _ros_param_value(p.value) for name, p in overrides.items()}
        flat.update(self._current_values())   # a retry keeps accepted runtime changes
        nested = nest(flat)
        files = params_files(argv)
        one = files[0] if len(files) == 1 else ''
        try:
            params = params_from_mapping(nested, source_sha256=_sha256(one) if one else '',
                                         source_path=one)
        except ParamError as exc:
            # a file keyed for another node name or namespace gives this node nothing
            hint = node_key_mismatch(files, self.get_fully_qualified_name())
            raise ParamError(f'{exc}; {hint}' if hint else str(exc)) from None
        settings = node_settings(nested.get('node'))
        self._nested, self._source = nested, (one, _sha256(one) if one else '')
        self._declare_parameters(params, settings)
        return params, settings

    def _current_values(self) -> dict[str, Any]:
        """Return the declared estimator parameters' current values, flat."""
        return {name: _ros_param_value(self.get_parameter(name).value)
                for name in self._declared if not name.startswith('node.')}

    def _rebuild_params(self) -> Any:
        """Validate the file's values with the accepted runtime changes."""
        flat = _flatten(self._nested)
        flat.update(self._current_values())
        one, sha = self._source
        return params_from_mapping(nest(flat), source_sha256=sha, source_path=one)

    def _declare_parameters(self, params: Any, settings: NodeSettings) -> None:
        """Declare every parameter with its validated value (vehicle keys read-only)."""
        for decl in ros_declarations(params):
            if (isinstance(decl.value, list) and not decl.value) or decl.name in self._declared:
                continue   # rclpy cannot hold an empty array of unknown type
            desc = ParameterDescriptor(
                name=decl.name, read_only=decl.read_only, dynamic_typing=True,
                description=decl.description, additional_constraints=decl.constraints)
            if decl.low is not None:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=decl.low, to_value=decl.high, step=0.0)]
            self.declare_parameter(decl.name, decl.value, desc, ignore_override=True)
            # added after: the set callback leaves a parameter being declared alone
            self._declared[decl.name] = decl.read_only
        for name, value in _flatten({'node': dataclasses.asdict(settings)}).items():
            if name in self._declared:
                continue
            desc = ParameterDescriptor(
                name=name, read_only=True, dynamic_typing=True,
                description='validated at start-up; restart the node to change it')
            self.declare_parameter(name, value, desc, ignore_override=True)
            self._declared[name] = True

    def _on_set_parameters(self, changes: list) -> SetParametersResult:
        """Refuse filter changes while active; validate the rest as the file is."""
        flat: dict[str, Any] = {}
        for p in changes:
            if p.name not in self._declared:
                continue   # being declared, or rclpy's own (use_sim_time)
            why = runtime_change_refusal(p.name, self.state, self._declared[p.name])
            if why:
                return SetParametersResult(successful=False, reason=why)
            flat[p.name] = _ros_param_value(p.value)
        if not flat:
            return SetParametersResult(successful=True)
        merged = _flatten(self._nested)
        merged.update(self._current_values())
        merged.update(flat)
        try:
            params_from_mapping(nest(merged))
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._dirty = True
        self.get_logger().info('accepted for the next activate: '
                               + ', '.join(f'{k}={v!r}' for k, v in flat.items()))
        return SetParametersResult(successful=True)

    # --- set-up --------------------------------------------------------------------

    def _load_kernels(self) -> None:
        """Load (or compile) the filter kernels before anything flows."""
        from kew_estimator.core.estimator import warm_up

        # compile/load before subscribing, so the first samples of a flight are not
        # held up (and counted late or shed) by a first-run compilation
        warm_up(self.params)

    def _make_core(self) -> None:
        """Create the guarded estimator at its prior, and the reorder buffer."""
        from kew_estimator.core.estimator import Estimator
        from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard, \
            ReorderBuffer

        params = self.params

        def fresh() -> Any:
            est = Estimator(params)
            if not self._estimate_parameters:   # a held estimation survives a restart
                est.set_parameter_estimation(False)
            return est

        self.core = CoreGuard(fresh, sample_period=params.iru.sample_period)
        self.window = float(params.filter.reorder_window)
        self.buffer = ReorderBuffer(self.window, clock_jump_threshold(params))

    def _warm_outputs(self) -> None:
        """Run a few records of a throwaway estimator through the output path's kernels."""
        from kew_estimator.core.diagnostics import filter_status, NisMonitor
        from kew_estimator.core.estimator import Estimator
        from kew_estimator.core.events import IruSample, ValveCommand

        try:
            est = Estimator(self.params)
            nis = NisMonitor()
            T = self.params.iru.sample_period
            for k in range(4):
                est.process(ValveCommand(100.0 + k * T, (('dvt1', float(k % 2)),)))
                record = est.process(IruSample(100.0 + (k + 0.5) * T, (0.01, -0.01, 0.0),
                                               (0.1, 0.0, -9.0)))
                if record is not None:
                    nis.update(record)
                    if self._framer is not None:
                        self._framer.frame(record, 0, 0)
            filter_status(est, getattr(est, 'last_record', None), nis_monitor=nis)
        except Exception as exc:  # only an optimisation: the first samples pay instead
            self.get_logger().warn(f'output path not warmed up ({exc!r})')

    def _make_outputs(self) -> None:
        """Create the estimate and diagnostics publishers and the byte template."""
        from kew_estimator.core.diagnostics import NisMonitor

        self.nis_monitor = NisMonitor()
        self._types = import_types()
        self._builder = EstimateMessages(self.params, self._types)
        self._framer = self._make_framer()
        # core times are seconds from the flight epoch, chosen at the first message
        # (_epoch): output stamps are then the input stamps to the nanosecond
        self._epoch_ns: Optional[int] = None
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE)
        # relative names: under a namespace they resolve to /<ns>/kew/...; a publisher
        # made by an earlier configure is kept (the estimate section is read-only)
        for topic, tname in self._builder.topics():
            if topic not in self._pubs:
                self._pubs[topic] = self.create_publisher(self._types[tname],
                                                          topic.lstrip('/'), out_qos)

    def _make_framer(self) -> Any:
        """
        Return the reducer's byte template of the estimate messages, or None.

        Verified against rosbags' serialiser at start: publishing its CDR payloads skips
        building and converting six rclpy messages per sample, most of the node's work.
        """
        try:
            from rosbags.typesys import get_typestore, Stores

            from kew_estimator.io.cdrtemplate import RecordFramer
            store = get_typestore(Stores.ROS2_JAZZY)
            framer = RecordFramer(EstimateMessages(self.params, store.types), store,
                                  list(range(len(self._builder.topics()))))
            return framer if framer.ok else None
        except Exception as exc:  # the message path still works
            self.get_logger().warn(f'publishing built messages ({exc!r})')
            return None

    def _open_recorder(self) -> None:
        """Start a record bag segment when ``node.record_bag`` names a folder."""
        folder = self.settings.record_bag
        if not folder:
            return
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            raise NodeError(f'node.record_bag: cannot create {folder} ({exc})') from None
        self._recorder = rec = Recorder(os.path.join(folder, stamp_name()))
        rec.add(TOPIC_IRU, T_IMU)
        rec.add(TOPIC_VALVE, T_JOINT_STATE)
        for topic, tname in self._builder.topics():
            rec.add(topic, tname)
        rec.add(TOPIC_DIAGNOSTICS, T_DIAG_ARRAY)
        self._rec_builder = EstimateMessages(self.params, rec.types)

    def _close_recorder(self) -> None:
        """Finish the current record bag segment, if any."""
        if self._recorder is None:
            return
        try:
            self._recorder.close()
            self.get_logger().info(f'record bag closed: {self._recorder.path}')
        except Exception as exc:
            self.get_logger().error(f'node.record_bag: cannot close ({exc})')
        self._recorder = None

    def _subscribe(self) -> None:
        """Subscribe to the inputs as raw CDR (the bytes the reducer reads)."""
        def qos(reliability: ReliabilityPolicy) -> QoSProfile:
            # a deep history, so that a busy executor does not lose samples a
            # best-effort publisher already sent (the age bound sheds them instead)
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                              reliability=reliability, durability=DurabilityPolicy.VOLATILE)

        reliable = qos(ReliabilityPolicy.RELIABLE)
        iru_qos = reliable if self.settings.iru_reliable else qos(ReliabilityPolicy.BEST_EFFORT)
        # relative names resolve under the node's namespace, then remapping applies
        self._subs = [
            self.create_subscription(Imu, TOPIC_IRU.lstrip('/'), self._on_iru, iru_qos,
                                     raw=True),
            self.create_subscription(JointState, TOPIC_VALVE.lstrip('/'), self._on_valve,
                                     reliable, raw=True)]
        self.health.topics = {'iru': self._subs[0].topic_name,
                              'valve': self._subs[1].topic_name}

    def _make_timers(self) -> None:
        """Create the tail-release timer on the steady clock (diagnostics run always)."""
        self._arrivals = 0
        self._arrivals_at_tick = -1
        self._diag_due = None
        self._last_arrival = time.monotonic()
        # steady clock: with use_sim_time the ROS clock stops with /clock, but the tail
        # must still be released and the diagnostics still say that input stopped
        tick = min(max(self.window / 2.0, 0.01), 0.1)
        self._release_timer = self.create_timer(tick, self._on_release_timer,
                                                clock=self._steady)

    # --- input ---------------------------------------------------------------------

    @_callback
    def _on_iru(self, data: bytes) -> None:
        self._on_input('iru', TOPIC_IRU, data, self._iru_event)

    @_callback
    def _on_valve(self, data: bytes) -> None:
        self._on_input('valve', TOPIC_VALVE, data, self._valve_event)

    def _epoch(self, data: bytes) -> int:
        """Return the flight epoch: the whole second of the first stamp received, ns."""
        if self._epoch_ns is None:
            try:    # header.stamp leads every input message (CDR, either byte order)
                sec, nsec = struct.unpack_from(
                    '<iI' if bytes(data[1:2]) == b'\x01' else '>iI', data, 4)
            except struct.error:
                return 0            # not this one: the next message chooses
            epoch = flight_epoch(sec * 1_000_000_000 + nsec)
            self._epoch_ns = epoch
            for builder in (self._builder, getattr(self._framer, 'messages', None),
                            getattr(self, '_rec_builder', None)):
                if builder is not None:
                    builder.epoch_ns = epoch
        return self._epoch_ns

    def _iru_event(self, data: bytes, receipt: float) -> Any:
        """Convert a serialised ``Imu`` into an IRU event (the reducer's decoder first)."""
        epoch = self._epoch(data)
        f = decode_imu_cdr(data, epoch)
        if f is not None:
            return iru_event(f[0], f[1], f[2], f[3], f[4], receipt, self.health.notes)
        return imu_to_event(deserialize_message(data, Imu), receipt=receipt,
                            notes=self.health.notes, epoch_ns=epoch)

    def _valve_event(self, data: bytes, receipt: float) -> Any:
        """Convert a serialised ``JointState`` into a valve event."""
        epoch = self._epoch(data)
        f = decode_joint_state_cdr(data, epoch)
        if f is not None:
            return valve_event(f[0], f[1], f[2], receipt)
        return joint_state_to_event(deserialize_message(data, JointState), receipt=receipt,
                                    epoch_ns=epoch)

    def _on_input(self, kind: str, topic: str, data: bytes,
                  convert: Callable[[bytes, float], Any]) -> None:
        """Count, record, convert, maybe shed, and order one input message."""
        start = time.perf_counter()
        health = self.health
        self._arrivals += 1
        self._last_arrival = time.monotonic()
        (health.iru_rate if kind == 'iru' else health.valve_rate).tick(start)
        self._record(topic, data)
        try:
            try:
                # the same bytes become the same event as in the reducer
                event = convert(data, start)
            except AdapterError as exc:
                health.adapter_rejected[f'{kind}_{exc.reason}'] += 1
                what = 'sample' if kind == 'iru' else 'command'
                self._throttle.warn(f'{kind}_adapter',
                                    f'{health.topics[kind]}: {what} rejected ({exc})')
                return
            if kind == 'iru':
                event = self._unless_shed(event, start)
                if event is None:
                    return
            self._push(event, start)
            if kind == 'iru' and self._diag_due is not None:
                self._publish_diagnostics()
        except Exception as exc:  # never die on one message
            health.errors[kind] += 1
            self._throttle.warn(f'{kind}_error',
                                f'{health.topics[kind]}: message dropped ({exc!r})')

    def _unless_shed(self, event: Any, start: float) -> Any:
        """Return the IRU event with its receipt moved back by its queue wait, or None."""
        age = self.backlog.iru_age(start, event.t)
        self.health.queue_age.append(age)
        if age > self.settings.max_queue_age:
            self.health.note_shed('iru', start)
            self._throttle.warn('shed', f'{self.health.topics["iru"]}: sample shed after '
                                f'about {age * 1e3:.0f} ms in the input queue (the node is '
                                'behind its input)')
            return None
        # so that the latency counts from the arrival, not from the callback
        return dataclasses.replace(event, receipt=start - age)

    def _record(self, topic: str, data: bytes) -> None:
        """Keep an input message for ``~/save``; write it to the record bag, if any."""
        if self._recorder is None and not self.flight.keep:
            return
        now = self.get_clock().now().nanoseconds
        self.flight.add(topic, data, now)
        if self._recorder is None:
            return
        try:
            self._recorder.write(topic, data, now)
        except Exception as exc:  # a full disk must not stop the estimator
            self._recorder.errors += 1
            self._throttle.warn('record', f'node.record_bag: write failed ({exc})')

    # --- ordering ------------------------------------------------------------------

    def _push(self, event: Any, trigger: float) -> None:
        """Order one event; process what the buffer releases."""
        released, late = self.buffer.push(event)
        for ev in late:
            kind = 'iru' if hasattr(ev, 'rate') else 'valve'
            self.health.late[kind] += 1
            topic = self.health.topics[kind]
            self._throttle.warn(f'late_{kind}', f'{topic}: message stamped {ev.t:.6f} '
                                'arrived after later ones were processed (reorder '
                                f'window {self.window:g} s); dropped')
            # the estimator counts it as the reducer's does (and uses none of it)
            self._process(ev, trigger)
        for ev in released:
            self._process(ev, trigger)

    @_callback
    def _on_release_timer(self) -> None:
        # Flush only after a whole tick without arrivals seen by two ticks: a node that
        # was descheduled takes its queued messages before deciding the input stopped.
        idle = self._arrivals == self._arrivals_at_tick
        self._arrivals_at_tick = self._arrivals
        if idle and time.monotonic() - self._last_arrival >= self.window:
            self.flush(final=False)
        if self._diag_due is not None and time.monotonic() - self._diag_due > DIAG_DEFER:
            self._publish_diagnostics()   # no IRU sample came to publish them after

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
            self.health.errors['flush'] += 1
            self._throttle.warn('flush', f'reorder buffer flush failed ({exc!r})')
            return
        now = time.perf_counter()
        for ev in released:
            self._process(ev, now)

    # --- estimation ----------------------------------------------------------------

    @property
    def estimator(self) -> Any:
        """Return the current core (a fresh one after a restart by the guard)."""
        return self.core.estimator

    def _process(self, event: Any, trigger: float) -> None:
        """Give one ordered event to the core; publish the record of an IRU sample."""
        core = self.core
        n_err, n_restart = sum(core.errors.values()), core.restarts
        try:
            record = core.process(event)
        except Exception as exc:  # a core bug must not take the node down
            self.health.errors['estimator'] += 1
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
            self.health.latency.append(done - receipt)
            self.health.processing.append(done - max(trigger, receipt))

    # --- publishing ----------------------------------------------------------------

    def _publish_record(self, record: Any) -> None:
        """Publish a record's estimate messages (to subscribed topics) and record them."""
        if self._framer is None or not self._publish_raw(record):
            self._publish_built(record)
        self._record_outputs(record)

    def _publish_built(self, record: Any) -> None:
        """Publish rclpy messages built from the record."""
        try:
            msgs = self._builder.build(record)
        except Exception as exc:
            self.health.errors['output'] += 1
            self._throttle.warn('output', f'cannot build the outputs of the sample '
                                f'stamped {record.stamp:.6f} ({exc!r})')
            return
        for topic, msg in msgs:
            self._publish(topic, msg)
        self.health.published += 1

    def _publish_raw(self, record: Any) -> bool:
        """Publish the record's serialised messages from the byte template."""
        from kew_estimator.io.mcapwriter import MESSAGE_HEADER

        try:
            block = self._framer.frame(record, 0, 0)
        except Exception:
            return False
        head = MESSAGE_HEADER.size
        for (topic, _), (_, start, end) in zip(self._builder.topics(), self._framer.layout):
            self._publish(topic, block[start + head:end])
        self.health.published += 1
        return True

    def _publish(self, topic: str, msg: Any) -> None:
        """Publish one message or payload, when anybody subscribes."""
        pub = self._pubs[topic]
        try:
            # the C-side conversion and DDS write are a third of the work per sample:
            # skip topics nobody subscribes to (the record bag has them all)
            if pub.get_subscription_count():
                pub.publish(msg)
        except Exception as exc:  # e.g. the context was shut down meanwhile
            self.health.errors['publish'] += 1
            self._throttle.warn('publish', f'{topic}: publish failed ({exc!r})')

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

    # --- diagnostics ---------------------------------------------------------------

    def input_values(self) -> list[tuple[str, str]]:
        """Input-health key/values added to the filter status."""
        health, buffer, core = self.health, self.buffer, self.core
        stats = getattr(self.estimator, 'stats', None)
        rejected = dict(getattr(stats, 'rejected', {}) or {})
        vals = health.counter_values()
        vals += [('max_queue_age_s', f'{self.settings.max_queue_age:g}'),
                 ('reorder_window_s', f'{self.window:g}'),
                 ('reorder_held', str(len(buffer))),
                 ('reorder_max_held', str(buffer.max_size))]
        vals += health.timing_values()
        vals += [(f'rejected_core_{k}', str(n)) for k, n in sorted(rejected.items())]
        vals += [(f'rejected_stamp_outlier_{k}', str(n))
                 for k, n in sorted(buffer.outliers.items())]
        vals += [('clock_jumps', str(buffer.jumps)),
                 ('reordered', str(buffer.reordered)),
                 ('iru_gaps', str(core.gaps)),
                 ('iru_longest_gap_s', f'{core.longest_gap:.3f}'),
                 ('iru_outages', str(health.iru_outages)),
                 ('resets', str(len(getattr(stats, 'resets', ())))),
                 ('restarts_by_guard', str(core.restarts))]
        vals += [(f'note_{k}', str(n)) for k, n in sorted(health.notes.items())]
        vals += [(f'error_{k}', str(n)) for k, n in sorted(health.errors.items())]
        vals += [(f'error_core_{k}', str(n)) for k, n in sorted(core.errors.items())]
        if self._recorder is not None:
            vals += [('record_bag', self._recorder.path),
                     ('record_errors', str(self._recorder.errors))]
        return vals

    def node_status(self) -> Any:
        """Return the ``kew_estimator: node`` status: lifecycle state, services, topics."""
        from kew_estimator.core.diagnostics import Status

        level = {'active': 0, 'inactive': 1}.get(self.state, 2)
        text = f'{self.state}' + (f': {self.last_error}' if self.last_error else '')
        vals = [('lifecycle_state', self.state), ('last_error', self.last_error),
                ('parameter_estimation', str(self._estimate_parameters).lower()),
                ('iru_topic', self.health.topics['iru']),
                ('valve_topic', self.health.topics['valve'])]
        vals += self.service_counts.values()
        return Status(level=level, name='kew_estimator: node', message=text, values=vals)

    def statuses(self) -> list:
        """Return the filter, inputs and node statuses (only the last unconfigured)."""
        from kew_estimator.core.diagnostics import filter_status

        node = self.node_status()
        if self.core is None:
            return [node]
        values = self.input_values() + [('lifecycle_state', self.state)]
        inputs = self.health.inputs_status(self.settings.input_timeout, values)
        record = getattr(self.estimator, 'last_record', None)
        filt = filter_status(self.estimator, record, extra=dict(values),
                             nis_monitor=self.nis_monitor,
                             valve_seen=self.health.valve_rate.count > 0,
                             warnings=[inputs.message] if inputs.level else [])
        return [filt, inputs, node]

    @_callback
    def _on_diagnostics(self) -> None:
        """
        Publish the diagnostics now, or right after the next IRU sample's estimates.

        Building them takes 1.5-2 ms of CPU (some 100 key/values), and a sample that
        arrives meanwhile waits: once a second at 100 Hz, a p99 on its own, and ten
        times that wall time on a busy machine. While samples arrive, the work is done
        just after one is published, in the gap before the next.
        """
        last = self.health.iru_rate.last
        if last is not None and time.perf_counter() - last < DIAG_DEFER:
            if self._diag_due is None:
                self._diag_due = time.monotonic()
            return
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """Build and publish ``/diagnostics`` (and record them)."""
        self._diag_due = None
        start, cpu = time.perf_counter(), time.thread_time()
        try:
            statuses = self.statuses()
            t = self.get_clock().now().nanoseconds
            self._diag_pub.publish(diagnostics_to_msg(statuses, 0.0, self._types, t))
            if self._recorder is not None:
                self._recorder.write_message(
                    TOPIC_DIAGNOSTICS,
                    diagnostics_to_msg(statuses, 0.0, self._recorder.types, t), t)
        except Exception as exc:
            self.health.errors['diagnostics'] += 1
            self._throttle.warn('diagnostics', f'/diagnostics failed ({exc!r})')
        self.health.pauses.diagnostics_took(time.perf_counter() - start,
                                            time.thread_time() - cpu)

    # --- shutdown ------------------------------------------------------------------

    def close(self) -> None:
        """Flush the reorder buffer, close the record bag, log a summary (idempotent)."""
        if self._closed:
            return
        self.health.pauses.close()
        if self.buffer is not None:
            self.flush()
        bag = self._recorder.path if self._recorder is not None else ''
        self._close_recorder()
        self.get_logger().info(f'shutting down: {self.summary()}'
                               + (f'; record bag closed ({bag})' if bag else ''))
        self._closed = True


def _init(args: list[str]) -> bool:
    """``rclpy.init`` with the node's argument fixes; False after one error line."""
    # rcl refuses a list that mixes integers and floats ([1557, 1557.0]), which the
    # reducer accepts: hand rcl a copy with such lists written as floats
    ros_args, temps = coerce_mixed_lists(args)
    try:
        rclpy.init(args=[NODE_NAME] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:
        print(f'{NODE_NAME}: {init_error(exc, args, NODE_NAME)}', file=sys.stderr)
        return False
    finally:
        for path in temps:
            os.unlink(path)
    return True


def _spin(node: KewEstimatorNode, executor: Any, stop: list[int]) -> None:
    """Spin until a signal arrived or the context was shut down."""
    executor.add_node(node)
    # start-up objects never die: keep the collector from walking them on every pass,
    # which shows as millisecond latency spikes
    gc.collect()
    gc.freeze()
    node.health.pauses.reset()   # that full collection took 70-90 ms of CPU: not a pause
    # the node's timers wake the wait at least every 0.1 s, so a signal is seen soon
    # a shutdown transition (lifecycle manager) ends the process too
    while not stop and rclpy.ok() and node.state != 'finalized':
        executor.spin_once(timeout_sec=0.1)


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
        0 after a clean shutdown, 2 when the parameter file was refused, 1 when start-up
        failed otherwise (one error line).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if {'-h', '--help'} & set(split_ros_args(args)[0]):
        print(USAGE)
        return 0
    try:
        # before rcl reads them: a file that is too large, too deep or an alias bomb
        # must be one line, not a hang
        for path in params_files(args):
            read_param_file(path)
    except ParamError as exc:
        print(f'{NODE_NAME}: refusing to start: {exc}', file=sys.stderr)
        return 2
    if not _init(args):
        return 1
    stop: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    node: Optional[KewEstimatorNode] = None
    executor = None
    status = 0
    try:
        node = KewEstimatorNode(args)
        if node.autostart_wanted():
            node.start()
        else:
            node.get_logger().info('unconfigured, waiting for a lifecycle manager '
                                   '(node.autostart: false)')
        executor = make_executor(node.settings.executor)
        _spin(node, executor, stop)
    except (ParamError, NodeError) as exc:
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(NODE_NAME)
        logger.error(f'refusing to start: {exc}')
        status = 2 if isinstance(exc, ParamError) else 1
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


if __name__ == '__main__':
    sys.exit(main())
