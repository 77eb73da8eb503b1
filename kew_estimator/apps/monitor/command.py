# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""``kew-estimator monitor``: parse the command line, serve the page, subscribe, wait."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Any, Optional, Sequence

from kew_estimator.apps.monitor.config import (MonitorConfig, MonitorConfigError,
                                               load_monitor_configs)
from kew_estimator.apps.monitor.server import MonitorServer
from kew_estimator.apps.monitor.state import MonitorState
from kew_estimator.ros.args import split_ros_args
from kew_estimator.ros.monitor_bridge import RosBridge

DEFAULT_PORT = 8787


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='kew-estimator monitor',
        description='Serve the live monitor page: estimates with sigma bands, filter mode, '
                    "input health and go/no-go against the parameter file's tolerances.")
    p.add_argument('--params', metavar='FILE', action='append', default=[],
                   help='ICD parameter file; its optional monitor section (under '
                        'ros__parameters:) gives the go/no-go tolerances, '
                        "see config/monitor_example.yaml. May be repeated, as ROS 2's "
                        '--params-file: later files win')
    p.add_argument('--host', default='127.0.0.1',
                   help='address to bind (default 127.0.0.1; 0.0.0.0 to serve the range '
                        'network)')
    p.add_argument('--port', type=int, default=DEFAULT_PORT,
                   help=f'TCP port (default {DEFAULT_PORT}; 0 = any free port)')
    p.add_argument('--stale', type=float, default=1.0, metavar='S',
                   help='seconds without an estimate before the page calls it stale '
                        '(default 1)')
    p.add_argument('--history-rate', type=float, default=50.0, metavar='HZ',
                   help='history points kept per second of flight (default 50)')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator monitor`` until SIGINT or SIGTERM.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ROS arguments may follow ``--ros-args``.

    Returns
    -------
    int
        0 after a clean shutdown, 2 for bad usage or a refused parameter file,
        1 when the server or ROS cannot start (one line on stderr).
    """
    args_in, ros_args = split_ros_args(argv)
    args = _parser().parse_args(args_in)
    if not (0 <= args.port <= 65535):
        print('kew-estimator monitor: --port must be 0..65535', file=sys.stderr)
        return 2
    if not (args.stale > 0.0 and args.history_rate > 0.0):
        print('kew-estimator monitor: --stale and --history-rate must be > 0',
              file=sys.stderr)
        return 2
    try:
        config = load_monitor_configs(args.params) if args.params else MonitorConfig()
    except MonitorConfigError as exc:
        print(f'kew-estimator monitor: {exc}', file=sys.stderr)
        return 2
    state = MonitorState(config, stale_after=args.stale,
                         history_period=1.0 / args.history_rate)
    try:
        server = MonitorServer(args.host, args.port, state)
    except OSError as exc:
        print(f'kew-estimator monitor: cannot serve on {args.host}:{args.port} '
              f'({exc.strerror or exc})', file=sys.stderr)
        return 1
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    bridge = RosBridge(state, ros_args)
    thread = threading.Thread(target=server.serve_forever, kwargs={'poll_interval': 0.2},
                              name='kew-monitor-http', daemon=True)
    status = 0
    try:
        try:
            bridge.start()
        except Exception as exc:
            print(f'kew-estimator monitor: cannot start ROS 2 ({" ".join(str(exc).split())})',
                  file=sys.stderr)
            return 1
        thread.start()
        tol = ', '.join(f'{k} {v:g}' for k, v in config.tolerance.items()) or 'none'
        print(f'kew-estimator monitor: serving {server.url} (tolerances: {tol})', flush=True)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        if thread.is_alive():
            server.shutdown()
        server.server_close()
        bridge.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status
