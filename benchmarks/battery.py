# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Accuracy and sigma coverage of a configuration over a battery of simulated flights.

Flights (10 s, reference vehicle, seed's truth): the seed's cases 1-3, case 3 with
uniform +-3 % thrust-level errors on all eight thrusters, and case 2 with +-8 ms divert
timing jitter, several seeds each. Printed per group: the largest and rms relative
error of x_cg, y_cg, dtheta1, dphi1, the largest |error| / sigma, and the share of
estimates outside 3 sigma.

Usage: python benchmarks/battery.py [--params FILE] [--filter JSON] [--estimate JSON]
       [--seeds 3]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from helpers import sim_events  # noqa: E402

from kew_estimator.core.params import load_params, params_from_mapping  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NAMES = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')
GROUPS = {
    'case1': dict(case='1'),
    'case2': dict(case='2'),
    'case3': dict(case='3'),
    'thrust3%': dict(case='3', thrust_error=0.03),
    'jitter8ms': dict(case='2', divert_jitter=0.008),
}


def evaluate(params, seeds: int) -> dict:
    """Return per group (max |err| %, rms err %, max z, share z > 3)."""
    nominal = load_params(ROOT / 'config' / 'reference.yaml')
    out = {}
    for group, kw in GROUPS.items():
        errs, zs = [], []
        for seed in range(1, seeds + 1):
            opts = dict(kw)
            case = opts.pop('case')
            res = simulate(nominal, SimOptions.for_case(case, duration=10.0, seed=seed, **opts))
            truth = res.truth.states()
            est = Estimator(params)
            rec = None
            for ev in sim_events(res):
                rec = est.process(ev) or rec
            for n in NAMES:
                i = params.state_names.index(n)
                errs.append((rec.x[i] - truth[n]) / truth[n])
                zs.append(abs(rec.x[i] - truth[n]) / np.sqrt(rec.P[i, i]))
        errs, zs = np.abs(errs) * 100, np.array(zs)
        out[group] = (errs.max(), np.sqrt(np.mean(errs ** 2)), zs.max(), np.mean(zs > 3))
    return out


def main() -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--params', default=str(ROOT / 'config' / 'reference.yaml'))
    ap.add_argument('--filter', default='{}', help='JSON overrides of the filter section')
    ap.add_argument('--estimate', default='{}', help='JSON overrides of the estimate section')
    ap.add_argument('--seeds', type=int, default=3)
    a = ap.parse_args()
    doc = yaml.safe_load(Path(a.params).read_text())['/**']['ros__parameters']
    doc['filter'] = dict(doc.get('filter') or {}, **json.loads(a.filter))
    doc['estimate'] = dict(doc.get('estimate') or {}, **json.loads(a.estimate))
    params = params_from_mapping(doc)
    print(f'{Path(a.params).name} filter={a.filter} estimate={a.estimate}')
    for group, (emax, erms, zmax, out3) in evaluate(params, a.seeds).items():
        print(f'  {group:10s} max |err| {emax:5.1f} %  rms {erms:5.1f} %  max z {zmax:4.1f}  '
              f'outside 3 sigma {100 * out3:3.0f} %', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
