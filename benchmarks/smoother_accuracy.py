# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Forward filter vs fixed-interval (RTS) smoother on simulated flights.

For each seed a case-2 flight (10 s by default) is simulated, filtered with the
smoother attached to the history hook, and smoothed. Printed per seed: the
time-averaged absolute error of x_cg, y_cg, dtheta1, dphi1 relative to truth, forward
and smoothed, their mean, the rms rate error (rad/s) and the largest ratio of smoothed
to forward sigma over every state and record. Exit status 1 when, on any seed, the
smoothed sigma exceeds the forward sigma at some record or the mean time-averaged
parameter error is not smaller (the issue's acceptance), else 0.

    .venv/bin/python benchmarks/smoother_accuracy.py [--seeds 20] [--duration 10]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from kew_estimator.core.params import load_params  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402
from kew_estimator.core.smoother import RtsSmoother  # noqa: E402
from helpers import sim_events  # noqa: E402

PARAMS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


def run_seed(params, seed: int, case: str, duration: float, folder: str) -> dict:
    """Simulate, filter and smooth one flight; return its figures."""
    opts = SimOptions.for_case(case, duration=duration, seed=seed)
    res = simulate(params, opts)
    est = Estimator(params)
    sm = RtsSmoother(est.state_names, folder, resets=est.stats.resets)
    est.history = sm.append
    t0 = time.perf_counter()
    for ev in sim_events(res):
        rec = est.process(ev)
        if rec is not None:
            sm.mark(rec.t)
    t1 = time.perf_counter()
    rows = list(reversed(list(sm.smooth())))
    t2 = time.perf_counter()
    sm.close()
    truth = res.truth.states()
    names = params.state_names
    idx = [names.index(s) for s in PARAMS]
    tv = np.array([truth[s] for s in PARAMS])
    w = np.array([r.dt for r in rows])
    e_s = np.array([np.abs(r.x[idx] - tv) / np.abs(tv) for r in rows])
    e_f = np.array([np.abs(r.x_forward[idx] - tv) / np.abs(tv) for r in rows])
    ratio = max(float(np.max(np.sqrt(np.diagonal(r.P) / np.diagonal(r.P_forward))))
                for r in rows)
    # true rates at the record (estimate) times
    t_sim = np.array([r.t for r in rows]) - opts.start_time_ns * 1e-9
    w_true = np.column_stack([np.interp(t_sim, res.t, res.rates[:, k]) for k in range(3)])
    r_s = np.sqrt(np.mean((np.array([r.x[:3] for r in rows]) - w_true) ** 2))
    r_f = np.sqrt(np.mean((np.array([r.x_forward[:3] for r in rows]) - w_true) ** 2))
    return {'seed': seed, 'fwd': w @ e_f / w.sum(), 'smo': w @ e_s / w.sum(),
            'rate_fwd': r_f, 'rate_smo': r_s, 'ratio': ratio, 'records': len(rows),
            'filter_s': t1 - t0, 'smooth_s': t2 - t1}


def main(argv=None) -> int:
    """Run the benchmark; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--first-seed', type=int, default=1)
    ap.add_argument('--case', default='2')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--params', default=str(ROOT / 'config' / 'reference.yaml'))
    args = ap.parse_args(argv)
    params = load_params(args.params)
    print(f'case {args.case}, {args.duration:g} s, seeds {args.first_seed}..'
          f'{args.first_seed + args.seeds - 1}: time-averaged |error| / truth in %, '
          'forward -> smoothed')
    head = ' '.join(f'{s:>15}' for s in PARAMS)
    print(f'seed {head} {"mean":>15} {"rate rms rad/s":>19} {"max sig ratio":>13}')
    failed = []
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = run_seed(params, seed, args.case, args.duration, folder)
            results.append(r)
            cells = ' '.join(f'{100 * f:6.3f} -> {100 * s:5.3f}'
                             for f, s in zip(r['fwd'], r['smo']))
            mf, ms = r['fwd'].mean(), r['smo'].mean()
            ok = r['ratio'] <= 1.0 + 1e-9 and ms < mf
            if not ok:
                failed.append(seed)
            print(f'{seed:4d} {cells} {100 * mf:6.3f} -> {100 * ms:5.3f} '
                  f'{r["rate_fwd"]:.2e} -> {r["rate_smo"]:.2e} {r["ratio"]:13.9f}'
                  f'{"" if ok else "  FAIL"}')
    fwd = np.array([r['fwd'] for r in results])
    smo = np.array([r['smo'] for r in results])
    better = (smo < fwd).sum(axis=0)
    print('mean over seeds: ' + ', '.join(
        f'{s} {100 * f:.3f} -> {100 * m:.3f} % (smoother better on {b}/{len(results)})'
        for s, f, m, b in zip(PARAMS, fwd.mean(0), smo.mean(0), better)))
    print(f'rates: rms {np.mean([r["rate_fwd"] for r in results]):.2e} -> '
          f'{np.mean([r["rate_smo"] for r in results]):.2e} rad/s; largest sigma ratio '
          f'{max(r["ratio"] for r in results):.12f}')
    per = np.mean([r['smooth_s'] / r['records'] * 1e6 for r in results])
    print(f'backward pass {per:.0f} us per record ({np.mean([r["records"] for r in results]):.0f}'
          ' records per flight)')
    if failed:
        print(f'ACCEPTANCE FAILED on seeds {failed}')
        return 1
    print(f'acceptance met on all {len(results)} seeds')
    return 0


if __name__ == '__main__':
    sys.exit(main())
