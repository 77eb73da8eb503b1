# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The reducer's compiled event loop by itself: µs per IRU sample on a bag's events.

The events are read and encoded first (not timed), then fed through the guard's batch
path as ``reduce`` feeds them (``CoreGuard.process_batch``), after a warm-up that loads
the compiled kernels.

Usage: python benchmarks/bench_loop.py BAG [--params config/reference.yaml]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from kew_estimator.core.estimator import Estimator, EventEncoder
from kew_estimator.core.ordering import CoreGuard
from kew_estimator.core.params import load_params
from kew_estimator.io.bagio import InputBag

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Print the loop's time per record."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('bag')
    ap.add_argument('--params', default=str(ROOT / 'config' / 'reference.yaml'))
    a = ap.parse_args()
    params = load_params(a.params)
    with InputBag(a.bag, epoch_ns=None) as bag:
        events = list(bag.events())
    warm = CoreGuard(lambda: Estimator(params))
    first = EventEncoder(warm.estimator).encode(events[:2000])
    k = 0
    while k < len(first):
        k, _ = warm.process_batch(first, k)
    guard = CoreGuard(lambda: Estimator(params))
    encode = EventEncoder(guard.estimator).encode
    batches = [encode(events[i:i + 4096]) for i in range(0, len(events), 4096)]
    t0 = time.perf_counter()
    records = 0
    for arrays in batches:
        k = 0
        while k < len(arrays):
            k, out = guard.process_batch(arrays, k)
            records += sum(len(o) if hasattr(o, 'shape') else 1 for o in out)
    dt = time.perf_counter() - t0
    print(f'{records} records in {dt:.3f} s: {dt / max(records, 1) * 1e6:.1f} us per record')


if __name__ == '__main__':
    main()
