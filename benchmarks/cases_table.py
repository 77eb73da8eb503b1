# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Reduce the shipped case bags and print the README's results table.

For each case: truth, final estimate +- 1 sigma, error, and the time (s from the first
sample) after which the estimate stays within 10 % of truth.

Usage: python benchmarks/cases_table.py [--out DIR]
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

from kew_estimator.apps.reduce import main as reduce_main

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


def settle_time(rows: list[dict], name: str, truth: float, tol: float = 0.10) -> float:
    """Time after which the estimate stays within ``tol`` of truth (inf if never)."""
    t0 = float(rows[0]['t'])
    settled = float('inf')
    for row in reversed(rows):
        if abs(float(row[name]) - truth) > tol * abs(truth):
            break
        settled = float(row['t']) - t0
    return settled


def main() -> int:
    """Print the markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--out', help='keep the reductions here (default: a temporary folder)')
    a = ap.parse_args()
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp())
    print('| case | state | truth | final ± 1σ | error | settles within 10 % at |')
    print('|---|---|---|---|---|---|')
    for case in ('1', '2', '3'):
        out = base / f'case{case}'
        code = reduce_main([str(ROOT / 'bags' / f'case{case}'), '--params',
                            str(ROOT / 'config' / 'reference.yaml'), '--out', str(out),
                            '--quiet', '--no-progress'])
        if code:
            return code
        summary = json.loads((out / 'summary.json').read_text())
        truth = json.loads((ROOT / 'bags' / f'case{case}.truth.json').read_text())['states']
        with (out / 'estimates.csv').open(newline='') as f:
            rows = list(csv.DictReader(f))
        for name in PARAMS:
            est, sig, tr = summary['final'][name], summary['sigma'][name], truth[name]
            print(f'| {case} | {name} | {tr:g} | {est:.5f} ± {sig:.5f} | '
                  f'{100 * (est - tr) / tr:+.1f} % ({(est - tr) / sig:+.1f}σ) | '
                  f'{settle_time(rows, name, tr):.2f} s |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
