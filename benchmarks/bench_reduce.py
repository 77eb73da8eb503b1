# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
End-to-end throughput of ``kew-estimator reduce``, as marginal speed over real time.

Simulates a short and a long case-2 flight, writes them as rosbag2 mcap bags, and times
``kew-estimator reduce`` on each as a separate process pinned to one core (bag in,
estimates.csv / summary.json / estimates.mcap out). The marginal throughput
``(T_long - T_short) / (wall_long - wall_short)`` cancels process start-up.

Usage: python benchmarks/bench_reduce.py [--short 2] [--long 30] [--repeat 3]
       [--target 100]
Exit status 1 when the marginal throughput is below the target.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kew_estimator.config import load_params
from kew_estimator.sim.bagwriter import write_bag
from kew_estimator.sim.flight import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]


def time_reduce(bag: Path, out: Path, repeat: int) -> float:
    """Best wall time (s) of ``kew-estimator reduce`` on one core."""
    exe = Path(sys.executable).with_name('kew-estimator')
    cmd = [str(exe), 'reduce', str(bag), '--params', str(ROOT / 'config' / 'reference.yaml'),
           '--out', str(out), '--quiet', '--no-progress']
    if shutil.which('taskset'):
        cmd = ['taskset', '-c', '0'] + cmd
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    """Print the figures; non-zero exit below the target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--short', type=float, default=2.0)
    ap.add_argument('--long', type=float, default=30.0)
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--target', type=float, default=100.0)
    a = ap.parse_args()
    params = load_params(ROOT / 'config' / 'reference.yaml')
    work = Path(tempfile.mkdtemp(prefix='kew_bench_'))
    try:
        walls = {}
        for dur in (a.short, a.long):
            res = simulate(params, SimOptions.for_case('2', duration=dur, seed=1))
            bag = write_bag(res, work / f'flight_{dur:g}s')
            walls[dur] = time_reduce(bag, work / f'out_{dur:g}', a.repeat)
            print(f'{dur:6.1f} s flight: reduce {walls[dur]:.3f} s wall '
                  f'({dur / walls[dur]:.1f}x real time incl. start-up)', flush=True)
        marginal = (a.long - a.short) / (walls[a.long] - walls[a.short])
        per_sample = (walls[a.long] - walls[a.short]) / ((a.long - a.short) * 100) * 1e6
        print(f'marginal throughput: {marginal:.1f}x real time '
              f'({per_sample:.0f} us per IRU sample at 100 Hz), target {a.target:g}x, '
              f'cpus {os.cpu_count()}')
        return 0 if marginal >= a.target else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
