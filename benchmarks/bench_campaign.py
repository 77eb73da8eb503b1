# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Campaign throughput on dask.distributed: flights per minute with 1 and 2 workers.

    python benchmarks/bench_campaign.py reduce  [--flights 60]   # reduction alone
    python benchmarks/bench_campaign.py mc      [--flights 8]    # simulation + reduction
    python benchmarks/bench_campaign.py overhead [--tasks 400]   # scheduler cost per task
    python benchmarks/bench_campaign.py report  [--flights 200]  # a Monte Carlo campaign
                                                                 # and its report

``reduce`` reduces the shipped 10-s case-3 bag under N flight ids; ``mc`` simulates and
reduces N drawn 10-s flights. Each opens a local cluster, warms every worker (imports,
compiled kernels, one reduction), then times the campaign alone. Scaling efficiency
is (rate with 2 workers) / (2 x rate with 1 worker). ``overhead`` times no-op tasks
through the same submit/as_completed loop. ``report`` runs ``kew-estimator
monte-carlo`` on 2 workers and prints the report's figures.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kew_estimator.apps.campaign.manifest import Flight  # noqa: E402
from kew_estimator.apps.campaign.montecarlo import (draw_flights, load_spec,  # noqa: E402
                                                    simulate_and_reduce)
from kew_estimator.apps.campaign.runner import open_client, run_campaign  # noqa: E402

CONFIG = ROOT / 'config' / 'reference.yaml'
BAG = ROOT / 'bags' / 'case3'
SPEC = ROOT / 'benchmarks' / 'campaign_mc.yaml'


def _warm(out: str) -> float:
    """Import everything and reduce once on this worker (what the first task pays)."""
    import kew_estimator as kew

    t0 = time.perf_counter()
    kew.reduce_bag(str(BAG), str(CONFIG), Path(out) / f'warm{os.getpid()}')
    return time.perf_counter() - t0


def _timed(flights, task, workers: int, batch: int, base: Path) -> dict:
    client, cluster = open_client(None, workers)
    try:
        client.run(_warm, str(base / 'warm'))
        out = base / f'w{workers}'
        t0 = time.perf_counter()
        res = run_campaign(flights, out, task=task, batch=batch, client=client)
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    run = res.data['run']
    assert res.ok == len(flights), res.failed
    return {'workers': workers, 'flights': len(flights), 'wall_s': round(wall, 2),
            'flights_per_minute': round(60 * len(flights) / wall, 1),
            'task_s_per_flight': round(run['task_s_per_flight'], 4),
            'cpu_s_per_flight': round(run['cpu_s_per_flight'], 4),
            'load_average': round(os.getloadavg()[0], 2),
            'overhead_s_per_flight': round((wall * workers - run['task_s_per_flight']
                                            * len(flights)) / len(flights), 4)}


def _report_scaling(rows: list[dict]) -> None:
    for r in rows:
        print(json.dumps(r))
    if len(rows) == 2:
        eff = rows[1]['flights_per_minute'] / (2 * rows[0]['flights_per_minute'])
        print(f'scaling efficiency 1 -> 2 workers: {100 * eff:.0f} %')


def bench_reduce(n: int, batch: int) -> None:
    from kew_estimator.apps.campaign.flights import reduce_flights

    with tempfile.TemporaryDirectory() as tmp:
        flights = [Flight(id=f'r{i:04d}', bag=str(BAG), params=str(CONFIG)) for i in range(n)]
        _report_scaling([_timed(flights, reduce_flights, w, batch, Path(tmp)) for w in (1, 2)])


def bench_mc(n: int) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        spec = load_spec(SPEC)
        for w in (1, 2):
            spec['flights'] = n * w
            out = Path(tmp) / f'w{w}'
            flights = draw_flights(spec, out.resolve())
            rows.append(_timed(flights, simulate_and_reduce, w, 1, Path(tmp)))
    _report_scaling(rows)


def _noop(batch, out):
    return [{'id': f.id, 'status': 'ok', 'reduced': True, 'elapsed_s': 0.0} for f in batch]


def bench_overhead(n: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        flights = [Flight(id=f'n{i:05d}', bag='-', params='-') for i in range(n)]
        for w in (1, 2):
            client, cluster = open_client(None, w)
            try:
                t0 = time.perf_counter()
                run_campaign(flights, Path(tmp) / f'w{w}', task=_noop, batch=1, client=client)
                wall = time.perf_counter() - t0
            finally:
                client.close()
                cluster.close()
            print(json.dumps({'workers': w, 'tasks': n, 'wall_s': round(wall, 2),
                              'ms_per_task': round(1000 * wall / n, 2)}))


def bench_report(n: int, out: Path) -> None:
    from kew_estimator.apps.campaign import montecarlo

    spec = out.with_suffix('.spec.yaml')
    spec.parent.mkdir(parents=True, exist_ok=True)
    spec.write_text(SPEC.read_text().replace('flights: 200', f'flights: {n}')
                    .replace('params: ../config/reference.yaml', f'params: {CONFIG}'))
    t0 = time.perf_counter()
    code = montecarlo.main([str(spec), '--out', str(out), '--workers', '2'])
    wall = time.perf_counter() - t0
    data = json.loads((out / 'campaign.json').read_text())
    st = data['statistics']
    print(json.dumps({'exit': code, 'flights': data['flights'], 'ok': data['ok'],
                      'wall_s': round(wall, 1), 'run': data['run']}))
    print(json.dumps({'nees': st['nees']}))
    for name, s in st['states'].items():
        print(f'{name:8s} rms_error/rms_sigma {s["rms_error_over_sigma"]:.3f}  coverage '
              + ' '.join(f'{100 * c:.1f}%' for c in s['coverage']))
    print(f'client peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB')
    print(f'report: {out / "report.html"}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('part', choices=('reduce', 'mc', 'overhead', 'report'))
    ap.add_argument('--flights', type=int)
    ap.add_argument('--tasks', type=int, default=400)
    ap.add_argument('--batch', type=int, default=1)
    ap.add_argument('--out', type=Path, default=Path('/tmp/kew_campaign_mc'))
    args = ap.parse_args()
    if args.part == 'reduce':
        bench_reduce(args.flights or 60, args.batch)
    elif args.part == 'mc':
        bench_mc(args.flights or 6)
    elif args.part == 'overhead':
        bench_overhead(args.tasks)
    else:
        bench_report(args.flights or 200, args.out)


if __name__ == '__main__':
    main()
