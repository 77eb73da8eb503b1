# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator play``: publish a bag's input topics over DDS with their timing.

The input topics of ICD section 5 (``/kew/iru``, ``/kew/valve_cmd``) are read from a
rosbag2 (mcap or sqlite3) or ROS 1 bag with :class:`rosbags.highlevel.AnyReader` and
published at their original log times, scaled by ``--rate``. rosbag2 messages are
published as the raw CDR bytes recorded in the bag, so the live node sees exactly what
the reducer reads; ROS 1 messages are converted field by field. Optionally
``/clock`` (``rosgraph_msgs/msg/Clock``) carries the bag's log time for nodes that run
with ``use_sim_time``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from kew_estimator.ros.args import split_ros_args

from kew_estimator.icd import INPUT_TOPICS  # noqa: F401 - the topics played by default


class PlayError(RuntimeError):
    """The bag cannot be played; the message names the bag or topic."""


def msg_class(msgtype: str) -> type:
    """
    Import the rclpy message class of a ROS 2 type name.

    Parameters
    ----------
    msgtype : str
        E.g. ``sensor_msgs/msg/Imu``.

    Returns
    -------
    type
        The generated Python message class.
    """
    import importlib

    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def copy_fields(src: Any, dst: Any) -> Any:
    """
    Copy the fields of a rosbags message into an rclpy message of the same type.

    Fields missing in the source (e.g. ``std_msgs/Header.seq`` of ROS 1 the other way
    round) keep the destination's defaults.

    Parameters
    ----------
    src : object
        rosbags message (dataclass) with the same field names.
    dst : object
        rclpy message to fill.

    Returns
    -------
    object
        ``dst``.
    """
    for name in dst.get_fields_and_field_types():
        if not hasattr(src, name):
            continue
        value = getattr(src, name)
        current = getattr(dst, name)
        if hasattr(current, 'get_fields_and_field_types'):
            copy_fields(value, current)
        elif hasattr(value, 'tolist'):
            setattr(dst, name, value.tolist())
        else:
            setattr(dst, name, value)
    return dst


def _ros1_to_cdr(reader: Any, raw: bytes, msgtype: str) -> bytes:
    """Convert a ROS 1 message to ROS 2 CDR through the rclpy class."""
    from rclpy.serialization import serialize_message

    src = reader.deserialize(raw, msgtype)
    cls = msg_class(msgtype)
    dst = cls()
    # sensor_msgs/Imu and JointState hold only flat arrays and a header in ROS 1 too
    if msgtype == 'sensor_msgs/msg/JointState':
        dst.header.stamp.sec = int(src.header.stamp.sec)
        dst.header.stamp.nanosec = int(src.header.stamp.nanosec)
        dst.header.frame_id = src.header.frame_id
        dst.name = list(src.name)
        dst.position = [float(v) for v in src.position]
        dst.velocity = [float(v) for v in src.velocity]
        dst.effort = [float(v) for v in src.effort]
    else:
        copy_fields(src, dst)
    return serialize_message(dst)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='kew-estimator play',
        description="Publish a bag's /kew/iru and /kew/valve_cmd over DDS with their "
                    'original log timing.')
    p.add_argument('bag', help='rosbag2 directory or file (mcap, sqlite3) or ROS 1 .bag')
    p.add_argument('--rate', type=float, default=1.0,
                   help='playback speed factor (default 1.0; 2 = twice as fast)')
    p.add_argument('--clock', nargs='?', type=float, const=100.0, default=None,
                   metavar='HZ', help='publish /clock with the log time (default 100 Hz)')
    p.add_argument('--loop', action='store_true', help='play the bag again and again')
    p.add_argument('--iru-qos', choices=('reliable', 'sensor_data'), default='reliable',
                   help='QoS of /kew/iru (default reliable; the node accepts both)')
    p.add_argument('--wait-subscribers', type=int, default=1, metavar='N',
                   help='wait until every input topic has N subscribers before playing '
                        '(default 1, so that the start of a flight is not lost to '
                        'discovery; 0 plays at once)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='give up waiting for subscribers after S seconds (default 30)')
    p.add_argument('--settle', type=float, default=0.5, metavar='S',
                   help='pause after subscribers matched, for discovery to complete on '
                        'their side too (default 0.5 s)')
    p.add_argument('--topics', nargs='+', default=list(INPUT_TOPICS), metavar='TOPIC',
                   help='topics to play (default: /kew/iru /kew/valve_cmd)')
    p.add_argument('--quiet', action='store_true', help='print nothing but errors')
    return p


def _messages(bag: Path, topics: Sequence[str]) -> tuple[list, dict]:
    """Read the bag's input messages as (log time ns, topic, CDR bytes), log-time order."""
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise PlayError(f'{bag}: no such bag')
    try:
        reader_cm = AnyReader([bag])
        reader = reader_cm.__enter__()
    except Exception as exc:  # rosbags raises several reader-specific errors
        raise PlayError(f'{bag}: cannot read bag ({exc})') from None
    try:
        conns = [c for c in reader.connections if c.topic in topics]
        types: dict[str, str] = {}
        for c in conns:
            if c.topic in types and types[c.topic] != c.msgtype:
                raise PlayError(f'{c.topic}: two message types in {bag}')
            types[c.topic] = c.msgtype
        missing = [t for t in topics if t not in types]
        if len(missing) == len(topics):
            raise PlayError(f'{bag}: none of the topics {", ".join(topics)} is in the bag')
        for t in topics:
            if t in INPUT_TOPICS and t in types and types[t] != INPUT_TOPICS[t]:
                raise PlayError(f'{t}: expected {INPUT_TOPICS[t]}, bag has {types[t]}')
        out = []
        ros2 = getattr(reader, 'is2', True)
        for conn, stamp_ns, raw in reader.messages(connections=conns):
            data = bytes(raw) if ros2 else _ros1_to_cdr(reader, raw, conn.msgtype)
            out.append((int(stamp_ns), conn.topic, data))
    finally:
        reader_cm.__exit__(None, None, None)
    return out, types


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator play``.

    Parameters
    ----------
    argv : sequence of str, optional
        Command-line arguments without the program name; ROS arguments may follow
        ``--ros-args``.

    Returns
    -------
    int
        0 when the bag was played, 1 on an error (one line on stderr), 130 on SIGINT.
    """
    args_in, ros_args = split_ros_args(argv)
    args = _parser().parse_args(args_in)
    if not args.rate > 0.0:
        print('kew-estimator play: --rate must be > 0', file=sys.stderr)
        return 1
    try:
        messages, types = _messages(Path(args.bag), args.topics)
    except PlayError as exc:
        print(f'kew-estimator play: {exc}', file=sys.stderr)
        return 1
    if not messages:
        print(f'kew-estimator play: {args.bag}: no messages on the input topics',
              file=sys.stderr)
        return 1

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_sensor_data)

    from kew_estimator.ros.startup import unreadable_params_file

    bad = unreadable_params_file(ros_args)
    if bad:
        print(f'kew-estimator play: {bad}', file=sys.stderr)
        return 1
    try:
        rclpy.init(args=['kew_estimator_play'] + ros_args)
    except Exception as exc:  # rclpy raises RCLError and others for a bad command line
        print(f'kew-estimator play: cannot start ROS 2: {" ".join(str(exc).split())}',
              file=sys.stderr)
        return 1
    node = rclpy.create_node('kew_estimator_play')
    status = 0
    try:
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                              reliability=ReliabilityPolicy.RELIABLE)
        pubs = {}
        for topic, msgtype in types.items():
            qos = reliable
            if topic == '/kew/iru' and args.iru_qos == 'sensor_data':
                qos = qos_profile_sensor_data
            # relative: `--ros-args -r __ns:=/veh1` plays into /veh1/kew/iru
            pubs[topic] = node.create_publisher(msg_class(msgtype), topic.lstrip('/'), qos)
        clock_pub = None
        if args.clock:
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, '/clock', 10)
        if args.wait_subscribers > 0:
            status = _wait_subscribers(node, pubs, args.wait_subscribers, args.wait_timeout)
            if status:
                return status
            time.sleep(max(args.settle, 0.0))
        from kew_estimator.progress import ProgressLine

        n = 0
        with ProgressLine('kew-estimator play', enabled=None if not args.quiet else False,
                          ticker=True) as line:
            while True:
                n += _play_once(node, pubs, clock_pub, messages, args, line)
                if not args.loop or not rclpy.ok():
                    break
        for pub in pubs.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        if not args.quiet:
            print(f'kew-estimator play: {_report(pubs, messages, n, args.bag)}')
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def _report(pubs: dict, messages: list, n: int, bag: Any) -> str:
    """Return what was published, per topic, and to how many subscribers."""
    counts: dict[str, int] = {}
    for _, topic, _ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    per = ', '.join(f'{counts.get(t, 0)} on {p.topic_name} to {p.get_subscription_count()} '
                    f'subscriber{"s" if p.get_subscription_count() != 1 else ""}'
                    for t, p in pubs.items())
    return f'published {n} messages from {bag}: {per}'


def _wait_subscribers(node: Any, pubs: dict, n: int, timeout: float) -> int:
    """Wait until every publisher has ``n`` matched subscriptions; 1 on timeout."""
    import rclpy

    deadline = time.monotonic() + timeout
    while rclpy.ok():
        short = [t for t, p in pubs.items() if p.get_subscription_count() < n]
        if not short:
            return 0
        if time.monotonic() > deadline:
            print(f'kew-estimator play: {", ".join(short)}: fewer than {n} subscribers '
                  f'after {timeout:g} s', file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    return 130


def _play_once(node: Any, pubs: dict, clock_pub: Any, messages: list, args: Any,
               line: Any) -> int:
    """Publish ``messages`` once with their log timing; return how many were sent."""
    import rclpy

    t0_log = messages[0][0]
    t0_wall = time.monotonic()
    clock_period_ns = int(1e9 / args.clock) if clock_pub is not None else 0
    last_clock = None
    sent = 0
    for stamp_ns, topic, data in messages:
        target = t0_wall + (stamp_ns - t0_log) * 1e-9 / args.rate
        while True:
            wait = target - time.monotonic()
            if wait <= 0.0:
                break
            # sleep most of the way, then spin briefly for sub-millisecond timing
            time.sleep(wait - 0.0005 if wait > 0.002 else 0.0)
        if not rclpy.ok():
            break
        if clock_pub is not None and (last_clock is None
                                      or stamp_ns - last_clock >= clock_period_ns):
            clock_pub.publish(_clock_msg(stamp_ns))
            last_clock = stamp_ns
        pubs[topic].publish(data)
        sent += 1
        line.update('playing', sent / len(messages), f'{sent} of {len(messages)} messages')
    return sent


def _clock_msg(stamp_ns: int) -> Any:
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec = stamp_ns // 1_000_000_000
    msg.clock.nanosec = stamp_ns % 1_000_000_000
    return msg


if __name__ == '__main__':
    sys.exit(main())
