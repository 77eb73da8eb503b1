# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Command-line arguments of the ROS programs: their own, and those for rclpy."""
from __future__ import annotations

import sys
from typing import Optional, Sequence


def split_ros_args(argv: Optional[Sequence[str]]) -> tuple[list[str], list[str]]:
    """
    Split a sub-command's arguments at ``--ros-args``.

    Parameters
    ----------
    argv : sequence of str or None
        The sub-command's arguments; ``sys.argv[1:]`` when None.

    Returns
    -------
    own, ros : list of str
        The arguments before ``--ros-args`` (for the sub-command's parser), and
        ``--ros-args`` with everything after it (for ``rclpy.init``; empty if absent).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if '--ros-args' not in args:
        return args, []
    i = args.index('--ros-args')
    return args[:i], args[i:]
