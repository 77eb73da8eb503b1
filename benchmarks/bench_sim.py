# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
CPU time of the validation simulator per flight, and a fingerprint of what it produced.

Flies case 2 and case 3 for a few seeds (``simulate``, no bag written) and prints the
process CPU seconds of each flight and their median per case. Every output array of
each flight (node times, rates, quaternions, position, velocity, mass, inertia,
thrusts, the noise-free IRU means and every IRU and command message) is hashed, so a
run before a change (``--save FILE``) and one after (``--check FILE``) show whether the
outputs moved by as much as one bit; ``--check`` also prints the largest relative
difference of each array when they did.

Usage: python benchmarks/bench_sim.py [--duration 10] [--seeds 1 2 3] [--cases 2 3]
       [--save FILE | --check FILE] [--target 0.7]

Before and after a change: run it with ``PYTHONPATH`` at the old tree and ``--save``,
then at the new one with ``--check``; on a shared machine alternate the two a few times,
since the CPU time of one flight moves by a factor of two with the load.

Exit status 1 when a ``--check`` found a difference or the median CPU per 10-s flight
of a case exceeds ``--target`` seconds (scaled to ``--duration``).
"""
from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from kew_estimator.core.params import load_params
from kew_estimator.sim.flight import SimOptions, SimResult, simulate

ROOT = Path(__file__).resolve().parents[1]


def outputs(result: SimResult) -> dict[str, np.ndarray]:
    """Every output of a flight as named float arrays."""
    out = {name: np.asarray(getattr(result, name), dtype=float)
           for name in ('t', 'rates', 'quat', 'position', 'velocity', 'mass', 'inertia',
                        'thrust')}
    out['iru_rate'] = result.iru_true['rate']
    out['iru_accel'] = result.iru_true['accel']
    out['iru_msgs'] = np.array([[r.stamp_ns, r.log_ns, *r.rate, *r.accel, *r.gyro_var,
                                 *r.accel_var] for r in result.iru], dtype=float)
    out['cmd_msgs'] = np.array([[c.stamp_ns, c.log_ns, *c.positions]
                                for c in result.commands], dtype=float)
    return out


def digest(a: np.ndarray) -> str:
    """SHA-256 of an array's shape and bytes."""
    h = hashlib.sha256(str(a.shape).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--seeds', type=int, nargs='+', default=[1, 2, 3])
    ap.add_argument('--cases', nargs='+', default=['2', '3'])
    ap.add_argument('--save', type=Path)
    ap.add_argument('--check', type=Path)
    ap.add_argument('--target', type=float, default=0.7)
    args = ap.parse_args(argv)
    params = load_params(ROOT / 'config' / 'reference.yaml')
    # the first flight pays imports and compilation; it is not counted
    simulate(params, SimOptions.for_case('2', duration=0.1, seed=0))
    saved: dict[str, np.ndarray] = {}
    if args.check:
        saved = dict(np.load(args.check))
    stored: dict[str, np.ndarray] = {}
    status = 0
    for case in args.cases:
        cpu = []
        for seed in args.seeds:
            t0 = time.process_time()
            res = simulate(params, SimOptions.for_case(case, duration=args.duration,
                                                       seed=seed))
            cpu.append(time.process_time() - t0)
            for name, a in outputs(res).items():
                key = f'c{case}_s{seed}_{name}'
                stored[key] = a
                if args.check and key in saved:
                    ref = saved[key]
                    if digest(ref) != digest(a):
                        status = 1
                        if ref.shape != a.shape:
                            print(f'  {key}: shape {ref.shape} -> {a.shape}')
                        else:
                            scale = np.maximum(np.abs(ref), 1e-300)
                            print(f'  {key}: max rel diff {np.max(np.abs(a - ref) / scale):.3g}')
        med = statistics.median(cpu)
        per10 = med * 10.0 / args.duration
        print(f'case {case}: CPU per flight {" ".join(f"{c:.3f}" for c in cpu)} s; '
              f'median {med:.3f} s = {per10:.3f} s per 10-s flight')
        if per10 > args.target:
            status = 1
    if args.save:
        np.savez_compressed(args.save, **stored)  # type: ignore[arg-type]
        print(f'saved {len(stored)} arrays to {args.save}')
    if args.check:
        print('outputs identical' if status == 0 or not any(
            k for k in stored if k in saved and digest(saved[k]) != digest(stored[k]))
            else 'outputs differ')
    return status


if __name__ == '__main__':
    sys.exit(main())
