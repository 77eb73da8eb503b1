# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Default tuning on a vehicle it was not chosen on.

A heavier vehicle than the ICD reference (300 kg, inertia [9, 75, 77] kg m^2, 4.5 kN
diverts, 120 N ACS, longer arms, a 200-Hz IRU with a 1.5-ms lag at another position)
and another truth (x_cg = -4 mm, y_cg = 6 mm, dtheta1 = -8 mrad, dphi1 = 12 mrad) is
simulated in the exact case and the seed's cases 1-3 and filtered with the filter
section left at its defaults. Printed: each parameter's relative error and |error| / sigma.

Usage: python benchmarks/other_vehicle.py [--seed 5] [--duration 10] [--estimate JSON]

``--estimate`` adds keys to the estimate section, e.g. ``'{"iru_flex": ["dvt1"]}'``.
Exit status 1 when a case-1 or case-2 estimate is off by more than 5 % or 3 sigma.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from helpers import sim_events  # noqa: E402

from kew_estimator.core.params import params_from_mapping  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate, Truth  # noqa: E402

VEHICLE = {
    'vehicle': dict(mass_initial=300.0, mass_final=0.0, inertia_initial=[9.0, 75.0, 77.0],
                    inertia_final=[9.0, 75.0, 77.0], isp_divert=285.0, isp_acs=225.0,
                    acs_roll_arm=0.30, acs_arm=1.20, acs_cant=0.7, divert_arm=0.30,
                    z_cg=0.01, gravity=9.80665),
    'thrusters': dict(divert_thrust=[4500.0] * 4, divert_on_delay=0.010,
                      divert_off_delay=0.014, divert_natural_frequency=350.0,
                      divert_damping=0.45, acs_thrust=[120.0] * 4, acs_on_delay=0.005,
                      acs_off_delay=0.007, acs_natural_frequency=700.0, acs_damping=0.55),
    'iru': dict(sample_period=0.005, delay=0.0015, position=[0.45, 0.02, 0.08],
                gyro_noise=0.0004, accel_noise=0.004),
    'initial': dict(rates=[0.0, 0.0, 0.0], attitude=[0.0, 0.0, 0.0]),
    'estimate': dict(divert_thrusters=[1]),
}
TRUTH = Truth(x_cg=-0.004, y_cg=0.006, z_cg=0.01, dtheta1=-0.008, dphi1=0.012)
NAMES = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


def main() -> int:
    """Print the figures; non-zero exit when a quiet case misses its bound."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seed', type=int, default=5)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--estimate', default='{}', help='JSON keys added to the estimate section')
    a = ap.parse_args()
    estimate = dict(VEHICLE['estimate'], **json.loads(a.estimate))
    ok = True
    for case, iru_lag in (('exact', 'delay'), ('1', 'first_order'), ('2', 'first_order'),
                          ('3', 'first_order')):
        flown = params_from_mapping(VEHICLE)
        # the exact case is exact for the filter's pure-delay model; cases 1-3 have the
        # simulator's first-order lag, the default model
        params = params_from_mapping(dict(VEHICLE, filter={'iru_lag': iru_lag},
                                          estimate=estimate))
        res = simulate(flown, SimOptions.for_case(case, duration=a.duration, seed=a.seed),
                       truth=TRUTH)
        truth = res.truth.states()
        est = Estimator(params)
        rec = None
        for ev in sim_events(res):
            rec = est.process(ev) or rec
        cells = []
        for n in NAMES:
            i = params.state_names.index(n)
            err = (rec.x[i] - truth[n]) / abs(truth[n])
            z = abs(rec.x[i] - truth[n]) / np.sqrt(rec.P[i, i])
            cells.append(f'{n} {100 * err:+6.2f} % ({z:.1f} sigma)')
            if case in ('1', '2') and (abs(err) > 0.05 or z > 3.0):
                ok = False
        print(f'case {case:5s} [{iru_lag}]: ' + ', '.join(cells), flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
