# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The live monitor's subscriber: the node's outputs handed to the monitor's state.

A private rclpy context and node (``kew_estimator_monitor``) spun in a background
thread take ``/kew/estimate/state``, ``/kew/estimate/cg`` and ``/diagnostics`` and pass
them on as plain numbers and strings to a :class:`MonitorSink` (the monitor's
``MonitorState``), which knows nothing of ROS.
"""
from __future__ import annotations

import sys
import threading
from typing import Any, Optional, Protocol, Sequence

from kew_estimator.icd import TOPIC_CG, TOPIC_DIAGNOSTICS, TOPIC_STATE

MONITOR_NODE_NAME = 'kew_estimator_monitor'


class MonitorSink(Protocol):
    """What the bridge feeds: the monitor's state (all times s, lengths m, angles rad)."""

    def on_state(self, t: float, names: Sequence[str], position: Sequence[float],
                 velocity: Sequence[float]) -> None:
        """Take one ``/kew/estimate/state`` (stamp, names, estimates, 1σ)."""

    def on_cg(self, t: float, x: float, y: float, z: float) -> None:
        """Take one ``/kew/estimate/cg`` (stamp and point)."""

    def on_diagnostics(self, statuses: Sequence[tuple[str, int, str,
                                                      Sequence[tuple[str, str]]]]) -> None:
        """Take the statuses of one ``/diagnostics`` (name, level, message, values)."""


def _stamp(header: Any) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _level(level: Any) -> int:
    """Return a ``DiagnosticStatus`` level as an int (rclpy gives ``bytes``)."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


class RosBridge:
    """
    Subscribe to the node's outputs in a private rclpy context and background thread.

    Parameters
    ----------
    state : MonitorSink
        Receives every message.
    ros_args : sequence of str
        ``--ros-args ...`` for the monitor's own node (remapping, domain, log level).
    """

    def __init__(self, state: MonitorSink, ros_args: Sequence[str] = ()) -> None:
        self.state = state
        self.ros_args = list(ros_args)
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.context: Any = None
        self.node: Any = None
        self.executor: Any = None
        self.error: Optional[BaseException] = None

    def start(self) -> None:
        """Create the context, node, subscriptions and the spinning thread."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        self.context = Context()
        rclpy.init(args=[MONITOR_NODE_NAME] + self.ros_args, context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(MONITOR_NODE_NAME, context=self.context)
        # reliable so the last estimate of a flight is never lost; keep-last, so a slow
        # monitor drops old samples rather than holding the node's writer back
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.RELIABLE)
        st = self.state
        # relative, as the node's: `--ros-args -r __ns:=/veh1` follows /veh1/kew/...;
        # /diagnostics is global as ROS has it
        self.node.create_subscription(
            JointState, TOPIC_STATE.lstrip('/'),
            lambda m: st.on_state(_stamp(m.header), m.name, m.position, m.velocity), qos)
        self.node.create_subscription(
            PointStamped, TOPIC_CG.lstrip('/'),
            lambda m: st.on_cg(_stamp(m.header), m.point.x, m.point.y, m.point.z), qos)
        self.node.create_subscription(
            DiagnosticArray, TOPIC_DIAGNOSTICS,
            lambda m: st.on_diagnostics([(s.name, _level(s.level), s.message,
                                          [(kv.key, kv.value) for kv in s.values])
                                         for s in m.status]), qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='kew-monitor-ros',
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # e.g. the context shut down under us
            if not self._stop.is_set():
                self.error = exc
                print(f'kew-estimator monitor: ROS executor stopped ({exc!r})',
                      file=sys.stderr)

    def stop(self) -> None:
        """Stop the thread and leave the DDS domain (idempotent)."""
        import rclpy

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
            self.context = None
