# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
End-to-end throughput of ``kew-estimator reduce``, as marginal speed over real time.

Simulates a short and a long case-2 flight (``kew.simulate_flight``), writes them as
rosbag2 mcap bags, and times ``kew-estimator reduce`` on each as a separate process pinned
to one core (bag in, estimates.csv / summary.json / estimates.mcap out). The marginal throughput
``(T_long - T_short) / (wall_long - wall_short)`` cancels process start-up.

Usage: python benchmarks/bench_reduce.py [--short 2] [--long 30 [600]] [--repeat 5]
       [--target 300]

The short and long reductions alternate and each duration keeps its best run, so a
change of machine load between them does not bias the difference; wall and CPU time
of the reduce process are both given.
Exit status 1 when the marginal throughput is below the target (300x real time, the
performance issue's; ``--target 100`` checks the earlier 100x).
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import kew_estimator as kew

ROOT = Path(__file__).resolve().parents[1]


def run_reduce(bag: Path, out: Path) -> tuple[float, float]:
    """Wall and CPU time (s) of one ``kew-estimator reduce`` process on one core."""
    exe = Path(sys.executable).with_name('kew-estimator')
    cmd = [str(exe), 'reduce', str(bag), '--params', str(ROOT / 'config' / 'reference.yaml'),
           '--out', str(out), '--quiet', '--no-progress']
    if shutil.which('taskset'):
        cmd = ['taskset', '-c', '0'] + cmd
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    """Print the figures; non-zero exit below the target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--short', type=float, default=2.0)
    ap.add_argument('--long', type=float, nargs='+', default=[30.0],
                    help='long flight durations, s (e.g. 30 600)')
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--target', type=float, default=300.0,
                    help='marginal throughput to reach, x real time')
    a = ap.parse_args()
    params = kew.load_params(ROOT / 'config' / 'reference.yaml')
    work = Path(tempfile.mkdtemp(prefix='kew_bench_'))
    try:
        bags = {}
        for dur in [a.short] + a.long:
            res = kew.simulate_flight(params, '2', duration=dur, seed=1,
                                      out=work / f'flight_{dur:g}s', history=False)
            bags[dur] = res.bag
        best: dict[float, list[float]] = {d: [math.inf, math.inf] for d in bags}
        # interleaved, so that a change in machine load hits every duration alike;
        # the best of the repeats is the least disturbed run
        for _ in range(a.repeat):
            for dur, bag in bags.items():
                wall, cpu = run_reduce(bag, work / f'out_{dur:g}')
                best[dur] = [min(best[dur][0], wall), min(best[dur][1], cpu)]
        for dur in bags:
            print(f'{dur:6.1f} s flight: reduce {best[dur][0]:.3f} s wall, {best[dur][1]:.3f} s '
                  f'CPU ({dur / best[dur][0]:.1f}x real time incl. start-up)', flush=True)
        ok = True
        for dur in a.long:
            span = (dur - a.short) * 100          # IRU samples at 100 Hz
            dw = best[dur][0] - best[a.short][0]
            dc = best[dur][1] - best[a.short][1]
            marginal = (dur - a.short) / dw
            print(f'marginal throughput {dur:g} s vs {a.short:g} s: {marginal:.1f}x real time '
                  f'wall ({dw / span * 1e6:.0f} us per IRU sample at 100 Hz), '
                  f'{(dur - a.short) / dc:.1f}x CPU ({dc / span * 1e6:.0f} us); '
                  f'target {a.target:g}x, cpus {os.cpu_count()}', flush=True)
            ok = ok and marginal >= a.target
        return 0 if ok else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
