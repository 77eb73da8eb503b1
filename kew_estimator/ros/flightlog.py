# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The inputs of the flight since the last start or ``~/reset``, and ``~/save``.

``~/save`` writes what ``kew-estimator reduce`` would write for the flight so far: the
node keeps the input messages it received (as serialised CDR with their receipt time,
as the record bag holds them), writes them into a bag and reduces that bag with
:func:`kew_estimator.reduce_bag`. The outputs are therefore the reduction's, byte for
byte, whatever the node's live path did (a sample shed live is used here).
"""
from __future__ import annotations

import os
import tempfile
import time
from typing import Any

from kew_estimator.icd import T_IMU, T_JOINT_STATE, TOPIC_IRU, TOPIC_VALVE
from kew_estimator.ros.settings import NodeError

#: the bag of the flight's inputs inside a saved folder
INPUTS = 'inputs'
#: messages kept at most (some 75 min of a 100 Hz IRU with 120 Hz of valve commands,
#: about 250 MB): a node left active all day without a reset must not grow without end
LIMIT = 1_000_000


def stamp_name(now: float | None = None) -> str:
    """Return a UTC folder name for a bag or a save, e.g. ``20260101T120000.123Z``."""
    t = time.time() if now is None else now
    return time.strftime('%Y%m%dT%H%M%S', time.gmtime(t)) + f'.{int(t * 1e3) % 1000:03d}Z'


class FlightLog:
    """
    The input messages of one flight, in arrival order.

    Parameters
    ----------
    keep : bool
        Keep messages at all (false when ``node.save_dir`` is not set).
    limit : int
        Messages kept at most; past it the log stops and :meth:`save` refuses.
    """

    def __init__(self, keep: bool = True, limit: int = LIMIT) -> None:
        self.messages: list[tuple[str, bytes, int]] = []
        self.iru = 0
        self.keep = keep
        self.limit = limit
        self.overflow = False

    def add(self, topic: str, data: bytes | memoryview, log_ns: int) -> None:
        """Keep one input message (ICD topic name, CDR bytes, receipt time in ns)."""
        if not self.keep or self.overflow:
            return
        if len(self.messages) >= self.limit:
            self.overflow = True
            self.messages = []
            return
        self.messages.append((topic, bytes(data), int(log_ns)))
        if topic == TOPIC_IRU:
            self.iru += 1

    def write_bag(self, path: str) -> None:
        """Write the messages into a new rosbag2 (mcap) directory."""
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores

        store = get_typestore(Stores.ROS2_JAZZY)
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {topic: writer.add_connection(topic, tname, typestore=store)
                     for topic, tname in ((TOPIC_IRU, T_IMU), (TOPIC_VALVE, T_JOINT_STATE))}
            for topic, data, log_ns in self.messages:
                writer.write(conns[topic], log_ns, data)

    def save(self, params: Any, save_dir: str) -> str:
        """
        Reduce the flight so far into a new folder under ``save_dir``, atomically.

        The folder is written under a hidden temporary name beside its final one and
        renamed when complete, so that a reader never sees half a save.

        Parameters
        ----------
        params : kew_estimator.core.params.Params
            The parameters the node runs with.
        save_dir : str
            Parent folder (created when missing).

        Returns
        -------
        str
            The saved folder: ``estimates.csv``, ``summary.json``, ``estimates.mcap``
            and the flight's input bag ``inputs/``.

        Raises
        ------
        NodeError
            When there is nothing to save or the folder cannot be written.
        """
        from kew_estimator.apps.reduce import reduce_bag

        if self.overflow:
            raise NodeError(f'the flight is longer than the {self.limit} messages kept for '
                            '~/save: reduce its record bag instead (node.record_bag)')
        if not self.iru:
            raise NodeError('nothing to save: no IRU sample since the start or the last reset')
        try:
            os.makedirs(save_dir, exist_ok=True)
            name = stamp_name()
            final = os.path.join(save_dir, name)
            tmp = tempfile.mkdtemp(prefix=f'.{name}.', dir=save_dir)
            self.write_bag(os.path.join(tmp, INPUTS))
            reduce_bag(os.path.join(tmp, INPUTS), params, tmp)
            os.rename(tmp, final)
        except NodeError:
            raise
        except Exception as exc:
            raise NodeError(f'node.save_dir: cannot save into {save_dir} ({exc})') from None
        return final
