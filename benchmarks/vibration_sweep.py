# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
How structural vibration biases the estimates, and what the optional states do to it.

Case-3 flights (10 s, reference vehicle, seed's truth; first-order IRU lag,
quantisation, noise) whose first bending mode (pitch, driven mainly by divert 1) is
moved in frequency or damping, the second mode left at the simulator's default.
Each flight is flown with exact thrust levels and with uniform +-3 % thrust-level
errors on all eight thrusters, and filtered by each configuration. Printed per row:
the largest relative error of x_cg, y_cg, dtheta1, dphi1 over the seeds, and the
largest |error| / sigma.

The simulator's default mode (43 Hz, zeta 0.015) sits next to the second harmonic of
the 20-Hz divert frames; there the IRU sees a frame-locked 40-Hz forced response that
no quasi-static model describes (see the README, Structural deflection).

Usage: python benchmarks/vibration_sweep.py [--seeds 3] [--modes 30:0.015,43:0.015,...]
       [--configs reference.yaml,iru_flex.yaml,...]

A configuration name ending in ``+flex`` is that file with ``estimate.iru_flex: [dvt1]``
added (the tilt estimated); one ending in ``-rigid`` has ``filter.consider_iru_flex``
off (no tilt states at all).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from helpers import sim_events  # noqa: E402

from kew_estimator.core.params import load_params  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402
from kew_estimator.sim.iru import default_vibration  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NAMES = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')
MODES = '30:0.015,43:0.015,55:0.015,65:0.015,80:0.015,43:0.7'
CONFIGS = ('seed_faithful.yaml,reference.yaml-rigid,reference.yaml,iru_flex.yaml,'
           'thrust_factors.yaml,thrust_factors.yaml+flex')


def errors(params, res) -> tuple[float, float]:
    """Largest |relative error| (%) and |error| / sigma of the final estimates."""
    truth = res.truth.states()
    est = Estimator(params)
    rec = None
    for ev in sim_events(res):
        rec = est.process(ev) or rec
    e, z = 0.0, 0.0
    for n in NAMES:
        i = params.state_names.index(n)
        d = rec.x[i] - truth[n]
        e = max(e, abs(d / truth[n]) * 100.0)
        z = max(z, abs(d) / np.sqrt(rec.P[i, i]))
    return e, z


def main() -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--modes', default=MODES, help='frequency:damping of the first mode, ...')
    ap.add_argument('--configs', default=CONFIGS, help='files under config/, comma-separated')
    a = ap.parse_args()
    nominal = load_params(ROOT / 'config' / 'reference.yaml')
    configs = []
    for c in a.configs.split(','):
        params = load_params(ROOT / 'config' / c.removesuffix('+flex').removesuffix('-rigid'))
        if c.endswith('+flex'):
            params = dataclasses.replace(params, estimate=dataclasses.replace(
                params.estimate, iru_flex=('dvt1',)))
        if c.endswith('-rigid'):
            params = dataclasses.replace(params, filter=dataclasses.replace(
                params.filter, consider_iru_flex=False))
        configs.append((c.replace('.yaml', ''), params))
    default = default_vibration(nominal)
    print('first mode         thrust  ' + '  '.join(f'{c:>20s}' for c, _ in configs))
    print(f'{"":27s}' + '  '.join(f'{"max err   max z":>20s}' for _ in configs))
    for spec in a.modes.split(','):
        f, zeta = (float(v) for v in spec.split(':'))
        modes = (dataclasses.replace(default[0], frequency=f, damping=zeta), default[1])
        for thrust_error in (0.0, 0.03):
            worst = [[0.0, 0.0] for _ in configs]
            for seed in range(1, a.seeds + 1):
                res = simulate(nominal, SimOptions.for_case(
                    '3', duration=10.0, seed=seed, thrust_error=thrust_error,
                    vibration_modes=modes))
                for w, (_, params) in zip(worst, configs):
                    e, z = errors(params, res)
                    w[0], w[1] = max(w[0], e), max(w[1], z)
            cells = '  '.join(f'{e:9.1f} % {z:6.1f}' for e, z in worst)
            print(f'{f:5.0f} Hz zeta {zeta:5.3f}  {100 * thrust_error:3.0f} %  {cells}',
                  flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
