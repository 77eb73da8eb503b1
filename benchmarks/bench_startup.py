# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Start-up: ``kew-estimator reduce`` launch to first sample, and the node to subscribed.

- reduce: wall time of a reduction of a 0.1-s flight (10 IRU samples), i.e. process
  start, imports, parameter file, compiled-kernel cache load, bag open, first samples
  and outputs;
- node: time from launching ``kew-estimator node`` until its ``/kew/iru`` subscription
  is visible on DDS (after the kernels are loaded: it loads them before subscribing),
  and the kernel loading the node itself logs (``filter kernels ready in X s``).

``--cold`` gives the node an empty numba cache (``NUMBA_CACHE_DIR``, a temporary folder;
the installed caches stay as they are), i.e. the first start after an install, which
compiles every kernel: a minute or more of one core.

Usage: python benchmarks/bench_startup.py [--repeat 3] [--cold]
"""
from __future__ import annotations

import argparse
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kew_estimator.core.params import load_params
from kew_estimator.sim.bagwriter import write_bag
from kew_estimator.sim.flight import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'


def reduce_startup(work: Path, repeat: int) -> float:
    """Best wall time (s) of reducing a 0.1-s flight."""
    bag = write_bag(simulate(load_params(CONFIG), SimOptions.for_case('2', duration=0.1)),
                    work / 'tiny')
    exe = Path(sys.executable).with_name('kew-estimator')
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([str(exe), 'reduce', str(bag), '--params', str(CONFIG), '--out',
                        str(work / 'out'), '--quiet', '--no-progress'], check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def _start_once(probe: object, env: dict[str, str]) -> tuple[float, float]:
    """Launch the node once; return s to /kew/iru subscribed and its logged kernel time."""
    exe = Path(sys.executable).with_name('kew-estimator')
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen([str(exe), 'node', '--ros-args', '--params-file',
                                 str(CONFIG)], env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            while probe.count_subscribers('/kew/iru') == 0:
                if time.perf_counter() - t0 > 600.0:
                    raise RuntimeError('node did not subscribe within 600 s')
                time.sleep(0.01)
            took = time.perf_counter() - t0
        finally:
            proc.terminate()
            proc.wait(timeout=30)
        log.seek(0)
        found = re.search(rb'filter kernels ready in ([0-9.]+) s', log.read())
    while probe.count_subscribers('/kew/iru') != 0:
        time.sleep(0.05)
    return took, float(found.group(1)) if found else float('nan')


def node_startup(repeat: int, cold: bool = False) -> tuple[float, float]:
    """Best time (s) from launching the node to its /kew/iru subscription, and its kernels."""
    import rclpy

    domain = random.SystemRandom().randint(150, 220)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    rclpy.init()
    probe = rclpy.create_node('kew_startup_probe')
    best = (float('inf'), float('nan'))
    try:
        for _ in range(repeat):
            with tempfile.TemporaryDirectory(prefix='kew_numba_') as cache:
                run_env = dict(env, NUMBA_CACHE_DIR=cache) if cold else env
                best = min(best, _start_once(probe, run_env))
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
    return best


def main() -> int:
    """Print the start-up times."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--cold', action='store_true',
                    help='start the node with an empty kernel cache (first start after an '
                         'install)')
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix='kew_start_'))
    try:
        t = reduce_startup(work, a.repeat)
        print(f'reduce, launch to outputs of a 0.1-s flight: {t:.2f} s')
        took, kernels = node_startup(a.repeat, a.cold)
        print(f'node{" (cold kernel cache)" if a.cold else ""}, launch to /kew/iru '
              f'subscribed: {took:.2f} s, of which the kernels (as it logs): {kernels:.1f} s')
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
