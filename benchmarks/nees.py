# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Filter consistency over Monte Carlo seeds: time-averaged NEES of the parameters.

For each seed a case-2 flight (IRU lag + quantisation) is simulated and filtered; the
normalised estimation error squared of the estimated parameters (x_cg, y_cg, dtheta1,
dphi1), ``e^T P^-1 e`` with the parameter block of P, is averaged over the samples
after the first divert pulse and over the seeds. A consistent filter gives a mean NEES
of ``n`` (4); with N seeds the two-sided 95 % band of the seed-averaged value is
``chi2.ppf([0.025, 0.975], N n) / N``. A mean below the band means the reported sigmas
are pessimistic (safe); above it, overconfident.

Usage: python benchmarks/nees.py [--seeds 20] [--case 2] [--duration 10] [--params FILE]
Exit status 1 when the mean NEES lies above the band's upper end.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from helpers import sim_events  # noqa: E402

from kew_estimator.core.params import load_params  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def run(seeds: int, case: str, duration: float, params_file: Path = ROOT / 'config'
        / 'reference.yaml') -> tuple[float, tuple[float, float], list]:
    """Return the seed-averaged time-mean NEES, its 95 % band and per-seed values."""
    params = load_params(params_file)
    names = params.parameter_names
    idx = [params.state_names.index(n) for n in names]
    per_seed = []
    for seed in range(1, seeds + 1):
        res = simulate(params, SimOptions.for_case(case, duration=duration, seed=seed))
        truth = np.array([res.truth.states()[n] for n in names])
        est = Estimator(params)
        values = []
        for ev in sim_events(res):
            rec = est.process(ev)
            if rec is None or rec.t - (res.start_time_ns * 1e-9) < 0.1:
                continue
            e = rec.x[idx] - truth
            values.append(float(e @ np.linalg.solve(rec.P[np.ix_(idx, idx)], e)))
        per_seed.append(float(np.mean(values)))
        print(f'seed {seed:2d}: time-averaged NEES {per_seed[-1]:6.2f}', flush=True)
    n = len(names)
    band = tuple(chi2.ppf([0.025, 0.975], seeds * n) / seeds)
    return float(np.mean(per_seed)), band, per_seed


def main() -> int:
    """Print the NEES figures; non-zero exit when the filter is overconfident."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--case', default='2')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--params', type=Path, default=ROOT / 'config' / 'reference.yaml')
    a = ap.parse_args()
    mean, band, _ = run(a.seeds, a.case, a.duration, a.params)
    print(f'{a.params.name}, case {a.case}, {a.seeds} seeds: mean NEES {mean:.2f} (dof 4); '
          f'95 % band [{band[0]:.2f}, {band[1]:.2f}] -> '
          + ('inside' if band[0] <= mean <= band[1] else
             'below (pessimistic)' if mean < band[0] else 'ABOVE (overconfident)'))
    return 1 if mean > band[1] else 0


if __name__ == '__main__':
    sys.exit(main())
