# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Peak memory of ``kew-estimator reduce``: a 10-min flight against a 30-s flight.

Streaming means the peak resident set size must not grow with the flight's length:
target ``peak(long) <= 1.5 x peak(short)``. Each reduction runs as its own process;
its peak RSS is read from ``resource.getrusage(RUSAGE_CHILDREN)`` of a fresh helper.

Usage: python benchmarks/bench_memory.py [--short 30] [--long 600] [--ratio 1.5]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from kew_estimator.core.params import load_params
from kew_estimator.sim.bagwriter import write_bag
from kew_estimator.sim.flight import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
PROBE = ('import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); '
         'print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)')


def peak_rss_mb(bag: Path, out: Path) -> float:
    """Peak RSS (MB) of one ``reduce`` process."""
    exe = Path(sys.executable).with_name('kew-estimator')
    cmd = [sys.executable, '-c', PROBE, str(exe), 'reduce', str(bag), '--params',
           str(ROOT / 'config' / 'reference.yaml'), '--out', str(out), '--quiet',
           '--no-progress']
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return int(res.stdout.strip().splitlines()[-1]) / 1024.0


def main() -> int:
    """Print the peaks; non-zero exit when the long flight needs too much more."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--short', type=float, default=30.0)
    ap.add_argument('--long', type=float, default=600.0)
    ap.add_argument('--ratio', type=float, default=1.5)
    a = ap.parse_args()
    params = load_params(ROOT / 'config' / 'reference.yaml')
    work = Path(tempfile.mkdtemp(prefix='kew_mem_'))
    try:
        peaks = {}
        for dur in (a.short, a.long):
            options = SimOptions.for_case('2', duration=dur, seed=1, history_rate=10.0)
            res = simulate(params, options)
            bag = write_bag(res, work / f'flight_{dur:g}s')
            del res
            peaks[dur] = peak_rss_mb(bag, work / f'out_{dur:g}')
            print(f'{dur:6.0f} s flight: reduce peak RSS {peaks[dur]:.1f} MB', flush=True)
        ratio = peaks[a.long] / peaks[a.short]
        print(f'ratio {ratio:.2f} (target <= {a.ratio:g})')
        return 0 if ratio <= a.ratio else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
