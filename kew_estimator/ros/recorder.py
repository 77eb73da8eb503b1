# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The node's record bag (``node.record_bag``): inputs as received, outputs as published."""
from __future__ import annotations

import os
from typing import Any

from kew_estimator.ros.settings import NodeError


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
        from rosbags.typesys import get_typestore, Stores

        if os.path.exists(path):
            raise NodeError(f'node.record_bag: {path} exists already; give a new path')
        self.path = path
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer: Any = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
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

    def write(self, topic: str, data: bytes | memoryview, log_ns: int) -> None:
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
