# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The ``kew-estimator`` command: one entry point, one sub-command per job.

Sub-commands import their module lazily so that ``reduce`` never pays for rclpy and
``--help`` is instant. Each is a thin layer over a library function (``reduce`` over
:func:`kew_estimator.apps.reduce.reduce_bag`, ``simulate`` over
:func:`kew_estimator.sim.api.simulate_flight`) that maps its exceptions to the exit
status and a one-line reason on stderr.
"""
from __future__ import annotations

import atexit
import importlib
import os
import sys
from typing import Optional, Sequence

from kew_estimator.ros.args import split_ros_args  # noqa: F401 - re-exported

#: sub-command -> (module, one-line help); each module has ``main(argv) -> int``
COMMANDS = {
    'reduce': ('kew_estimator.apps.reduce',
               'replay a bag through the filter and write the results'),
    'simulate': ('kew_estimator.sim.cli', 'simulate hover flights and write ICD bags + truth'),
    'node': ('kew_estimator.ros.node', 'run the live ROS 2 node (same as ros2 run ... node)'),
    'play': ('kew_estimator.ros.play', "publish a bag's input topics over DDS with their timing"),
    'report': ('kew_estimator.apps.report', 'write the post-flight HTML report of a reduction'),
    'monitor': ('kew_estimator.apps.monitor',
                'serve the live monitor page for the test conductor'),
    'campaign': ('kew_estimator.apps.campaign', 'reduce every flight of a manifest on dask'),
    'monte-carlo': ('kew_estimator.apps.campaign.montecarlo',
                    'draw, simulate and reduce N flights on dask'),
}
#: sub-commands whose process ends without the interpreter's teardown (:func:`_exit_now`)
QUICK_EXIT = ('reduce',)


def _usage() -> str:
    lines = ['usage: kew-estimator COMMAND [ARGS...]', '', 'commands:']
    lines += [f'  {name:<12}{text}' for name, (_, text) in COMMANDS.items()]
    lines += ['', "run 'kew-estimator COMMAND --help' for a command's options"]
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Dispatch to the sub-command's own entry point.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        Process exit status.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ('-h', '--help'):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f'kew-estimator: unknown command {name!r}\n\n{_usage()}', file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    status = int(module.main(rest) or 0)
    if argv is None and name in QUICK_EXIT:
        _exit_now(status)
    return status


def _exit_now(status: int) -> None:
    """
    End the process with ``status`` once the standard streams and exit handlers are done.

    The interpreter's own teardown, freeing every object of numba, llvmlite, numpy and
    the message libraries, takes ~0.2 s after a reduction: a fifth of a short flight's
    whole run, and the most variable part of it. By the time ``reduce`` returns, its
    outputs are committed (or removed) and every file it wrote is closed, so nothing
    is left for that teardown to do but free memory, which the end of the process does
    at once. Only for the program itself (``main()`` without arguments), never for a
    caller in the same process.
    """
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        atexit._run_exitfuncs()
        os._exit(status)


if __name__ == '__main__':
    sys.exit(main())
