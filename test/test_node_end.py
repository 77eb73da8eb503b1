# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The end of a flight over DDS: a nominal flight leaves no WARN behind, a fault does.

A shipped bag is played into the node with ``kew-estimator play``; once both input
topics have been quiet longer than ``node.input_timeout``, the node says the inputs
ended, at OK. A flight whose valve commands stop mid-flight still warns, during the
flight and after it.
"""
from __future__ import annotations

import math
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest

from test_node import (kew_cmd, NodeProcess, Probe, REPO, ros_env, TIMEOUT,  # noqa: F401
                       write_params)

CASE3 = REPO / 'bags' / 'case3'
#: s, the node's input timeout in these tests (the default 2 s would only lengthen them)
INPUT_TIMEOUT = 1.0


@pytest.fixture
def probe(domain: int):
    """A test-side participant on the test's domain."""
    p = Probe(domain)
    yield p
    p.close()


def _cut_valve_bag(path: Path, after: float) -> Path:
    """Write case 3 with its valve commands dropped ``after`` s into the flight."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([CASE3]) as reader, \
            Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in reader.connections}
        t0 = None
        for conn, log, raw in reader.messages():
            t0 = log if t0 is None else t0
            if conn.topic == '/kew/valve_cmd' and log - t0 > after * 1e9:
                continue
            writer.write(conns[conn.topic], log, bytes(raw))
    return path


def _levels(arr: Any) -> dict[str, bytes]:
    return {s.name: s.level for s in arr.status}


def _play_flight(tmp_path: Path, domain: int, probe: Probe, bag: Path) -> tuple[list, list]:
    """
    Play ``bag`` into a node; return the diagnostics received while playing and after.

    The second list holds the arrays published once the inputs have been quiet longer
    than the input timeout.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped

    params = write_params(tmp_path / 'p.yaml', node={'input_timeout': INPUT_TIMEOUT})
    env = ros_env(domain)
    node = NodeProcess(params, env, tmp_path / 'node.log')
    try:
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        assert probe.spin_until(lambda: probe.node.count_publishers('/kew/estimate/cg') > 0
                                and len(diags) > 0), node.output()
        player = subprocess.Popen(kew_cmd() + ['play', str(bag), '--rate', '2', '--quiet',
                                               '--wait-timeout', str(TIMEOUT)],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  cwd=str(REPO))
        assert probe.spin_until(lambda: player.poll() is not None, timeout=TIMEOUT + 30)
        out = player.communicate(timeout=TIMEOUT)[0]
        assert player.returncode == 0, out
        assert len(cg) > 100, node.output()
        during = list(diags)
        # past the timeout, then two more diagnostics (1 Hz)
        probe.spin_until(lambda: False, timeout=INPUT_TIMEOUT + 0.5)
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n + 2), node.output()
        after = diags[n:]
    finally:
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()
    return during, after


@pytest.mark.dds
@pytest.mark.slow
def test_nominal_flight_ends_without_warn(tmp_path: Path, domain: int, probe: Probe) -> None:
    """Case 3 played into the node: once the inputs end, every status is OK."""
    from diagnostic_msgs.msg import DiagnosticStatus

    _, after = _play_flight(tmp_path, domain, probe, CASE3)
    for arr in after:
        texts = {s.name: (s.level, s.message) for s in arr.status}
        assert all(s.level == DiagnosticStatus.OK for s in arr.status), texts
    inputs = {s.name: s.message for s in after[-1].status}['kew_estimator: inputs']
    assert inputs.startswith('inputs ended'), inputs


@pytest.mark.dds
@pytest.mark.slow
def test_valve_stopping_mid_flight_still_warns(tmp_path: Path, domain: int,
                                               probe: Probe) -> None:
    """Valve commands gone after 4 s of 10: WARN while the IRU flows, and after the end."""
    from diagnostic_msgs.msg import DiagnosticStatus

    bag = _cut_valve_bag(tmp_path / 'cut', after=4.0)
    during, after = _play_flight(tmp_path, domain, probe, bag)
    warned = [_levels(a).get('kew_estimator: inputs') for a in during]
    assert DiagnosticStatus.WARN in warned, warned
    last = _levels(after[-1])
    assert last['kew_estimator: inputs'] >= DiagnosticStatus.WARN, last
    assert last['kew_estimator: filter'] >= DiagnosticStatus.WARN, last


@pytest.mark.parametrize('iru_age, valve_age, level, start', [
    (0.1, 0.1, 0, 'IRU samples and valve commands arriving'),
    (0.1, 3.0, 1, 'no valve command'),
    (3.0, 3.01, 0, 'inputs ended'),        # both quiet together: the end of a flight
    (3.0, 2.99, 0, 'inputs ended'),        # the last valve message just after the IRU's
    (3.0, 0.1, 2, 'no IRU sample'),        # valve commands still flowing
    (3.0, 9.0, 2, 'no IRU sample'),        # valve commands gone long before the IRU
    (3.0, math.inf, 2, 'no IRU sample'),   # no valve command ever
    (math.inf, math.inf, 2, 'no IRU sample'),
])
def test_inputs_silence_levels(iru_age: float, valve_age: float, level: int,
                               start: str) -> None:
    """The levels of the input ages, the end of a flight told from a fault."""
    from kew_estimator.ros.health import InputHealth

    health = InputHealth()
    try:
        got, text = health._silence(INPUT_TIMEOUT, iru_age, valve_age)
    finally:
        health.pauses.close()
    assert (got, text[:len(start)]) == (level, start), text
