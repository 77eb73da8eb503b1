# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Core step cost against a textbook baseline of the same model on filterpy.

The baseline is what one would write first: filterpy's ``ExtendedKalmanFilter`` for
the update (Joseph form) and prediction, Jacobians by a Python loop of central
differences calling the model one state at a time (the plain-Python model functions,
``KEW_NO_JIT`` style), no compiled code. It shares with the core only what is not the
filter: the valve and mass models that turn commands into thrust integrals. With the
seed's modifications, the gate and the considered thrust factors off (behaviour the
baseline does not have), both must give the same estimates and covariance to 1e-9.

Usage: python benchmarks/bench_core.py [--duration 10] [--target 10]
Exit status 1 when the estimates differ or the core is less than ``target`` x faster.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from helpers import sim_events  # noqa: E402

from kew_estimator.core._jit import py  # noqa: E402
from kew_estimator.core.params import load_params  # noqa: E402
from kew_estimator.core.estimator import Estimator  # noqa: E402
from kew_estimator.core.events import IruSample  # noqa: E402
from kew_estimator.core.model import state_model  # noqa: E402
from kew_estimator.core.step import integrate_valves, lag_allowance, ST_MASS, ST_T  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class TextbookEkf:
    """
    The same model filtered the textbook way (see the module docstring).

    Parameters
    ----------
    params : Params
        With the seed's modifications, gating and considered factors off.
    """

    def __init__(self, params) -> None:
        self.plumbing = Estimator(params)        # valves and mass only
        self.params = params
        n = self.plumbing.n
        self.kf = ExtendedKalmanFilter(dim_x=n, dim_z=6)
        self.kf.x = self.plumbing.x.copy()
        self.kf.P = self.plumbing.P.copy()
        self.model = py(state_model)
        self.noise = py(lag_allowance)
        self.inputs = py(integrate_valves)
        self.lag_prev = np.zeros(6)
        self.records: list[tuple[np.ndarray, np.ndarray]] = []

    def process(self, ev) -> None:
        """Feed one event (samples must be contiguous: no gaps, no rejections)."""
        est, flt, T = self.plumbing, self.params.filter, self.params.iru.sample_period
        if not isinstance(ev, IruSample):
            est._valve_command(ev)
            return
        t1 = ev.t - est.time_offset
        if est.t is None:
            est._start(t1 - T)
        st = est.fs.st
        inp = self.inputs(est.filter.model, est.valves.arrays, est._work, st[ST_MASS],
                          st[ST_T], t1)
        st[ST_MASS] += inp.dm
        st[ST_T] = t1
        x0 = self.kf.x.copy()
        n = x0.size
        steps = flt.jacobian_step * np.maximum(np.abs(x0), 0.01)
        args = (est._embed, est._embed0, inp.u, inp.dt, inp.mass, inp.inertia, est.r_iru,
                est.tm.C0, est.tm.C1, est.tau_lag)
        f0 = self.model(x0[None, :], *args)[0]
        J = np.empty((f0.size, n))
        for i in range(n):                      # one model call per column and sign
            xp, xm = x0.copy(), x0.copy()
            xp[i] += steps[i]
            xm[i] -= steps[i]
            J[:, i] = (self.model(xp[None, :], *args)[0]
                       - self.model(xm[None, :], *args)[0]) / (2.0 * steps[i])
        x1, F, hx, H = f0[:n], J[:n], f0[n:], J[n:]
        lag = self.noise(est.filter.model, est.filter.tunings[0], inp)
        rate_var = np.array([flt.rate_process_noise ** 2 * inp.dt / 3] * 3 + [0.0] * 3)
        R = np.diag(est._base_var + lag + self.lag_prev + rate_var + est.extra_var)
        self.lag_prev = lag
        z = np.array(ev.rate + ev.accel)
        self.kf.update(z, HJacobian=lambda _: H, Hx=lambda x: hx + H @ (x - x0), R=R)
        q = np.empty(n)
        q[:3] = flt.rate_process_noise ** 2
        q[3:] = np.where(np.arange(3, n) < 5, flt.cg_process_noise,
                         flt.misalignment_process_noise) ** 2
        self.kf.F, self.kf.Q, self.kf.B = F, np.diag(q * inp.dt), np.eye(n)
        self.kf.x = self.kf.x - x0
        self.kf.predict(u=x1)
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        self.records.append((self.kf.x.copy(), self.kf.P.copy()))


def main() -> int:
    """Print the figures; non-zero exit on a difference or a missed target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--target', type=float, default=10.0)
    a = ap.parse_args()
    params = load_params(ROOT / 'config' / 'reference.yaml')
    params = replace(params, filter=replace(
        params.filter, freeze_cg=False, freeze_misalignment=False, adaptive_switching=False,
        gate_threshold=0.0, consider_thrust_factors=False, consider_iru_flex=False))
    options = SimOptions.for_case('2', duration=a.duration, seed=1)
    events = sim_events(simulate(params, options))
    Estimator(params).process(events[0])       # load the compiled kernels first
    best_core = np.inf
    for _ in range(3):
        core = Estimator(params)
        t0 = time.perf_counter()
        recs = [r for r in (core.process(e) for e in events) if r is not None]
        best_core = min(best_core, time.perf_counter() - t0)
    base = TextbookEkf(params)
    t0 = time.perf_counter()
    for e in events:
        base.process(e)
    t_base = time.perf_counter() - t0
    n = len(recs)
    dx = max(float(np.abs(r.x - b[0]).max()) for r, b in zip(recs, base.records))
    dP = max(float(np.abs(r.P - b[1]).max() / max(np.abs(b[1]).max(), 1e-300))
             for r, b in zip(recs, base.records))
    speed = t_base / best_core
    print(f'{n} IRU samples, {params.state_names}')
    print(f'core      {best_core / n * 1e6:8.1f} us per sample (valves, filter, record)')
    print(f'baseline  {t_base / n * 1e6:8.1f} us per sample (filterpy EKF, loop Jacobian)')
    print(f'core is {speed:.1f}x faster (target {a.target:g}x); max |dx| {dx:.2e}, '
          f'max relative |dP| {dP:.2e} (limit 1e-9)')
    ok = len(base.records) == n and dx <= 1e-9 and dP <= 1e-9 and speed >= a.target
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
