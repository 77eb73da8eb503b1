# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Helpers shared by the test modules (on ``sys.path`` through pytest's ``pythonpath``).

:func:`self_flight` makes small flights with the estimator's *own* model, for core
property tests: they check the filter machinery (exact self-consistency, covariance
algebra, resets) independently of the validation simulator, which checks the model
itself. :func:`sim_events` turns a validation-simulator flight into core events and
:func:`final` runs them through a new estimator. :func:`python_env` is the environment
for a Python subprocess that imports this module and the tree under test.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Optional

import numpy as np

from kew_estimator.core.params import G0, Params, VALVE_NAMES
from kew_estimator.core.estimator import Estimator
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.model import Geometry, interval_model, IntervalInputs, thrust_matrices
from kew_estimator.core.valve import Valve, ValveDynamics

REPO = Path(__file__).resolve().parents[1]
TEST = REPO / 'test'
TRUTH = {'x_cg': 0.005, 'y_cg': 0.003, 'dtheta1': 0.01, 'dphi1': 0.01}


def python_env(**extra: str) -> dict[str, str]:
    """
    Return this process's environment for a Python subprocess, with ``extra`` set.

    ``PYTHONPATH`` starts with the repository (the tree under test, not an installed
    copy) and ``test/`` (this module), as ``[tool.pytest.ini_options] pythonpath``
    gives the test process itself.
    """
    env = dict(os.environ, **extra)
    path = [str(REPO), str(TEST)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                                     if p]
    env['PYTHONPATH'] = os.pathsep.join(path)
    return env


def self_flight(params: Params, duration: float = 3.0, seed: int = 0, noise: bool = False,
                truth: Optional[dict] = None, t0: float = 1000.0,
                jitter: float = 0.0, divert_probability: float = 0.8) -> list:
    """
    Events of a hover-like flight through the estimator's model, in stamp order.

    Parameters
    ----------
    params : Params
        Vehicle parameters.
    duration : float
        s.
    seed : int
        Random seed (divert pulse widths, noise).
    noise : bool
        Add white IRU noise of the configured 1-sigma.
    truth : dict, optional
        True parameter values by state name (default :data:`TRUTH`).
    t0 : float
        Stamp of the first IRU sample, s.
    jitter : float
        Uniform random error (s) of the true divert valve timing, unknown to the filter.
    divert_probability : float
        Chance that divert 1 fires in a 50-ms frame.

    Returns
    -------
    list of IruSample and ValveCommand
    """
    truth = dict(TRUTH if truth is None else truth)
    rng = np.random.default_rng(seed)
    thr, veh, iru = params.thrusters, params.vehicle, params.iru
    tm = thrust_matrices(Geometry(veh.acs_roll_arm, veh.acs_arm, veh.acs_cant,
                                  veh.divert_arm))
    acs = ValveDynamics(thr.acs_on_delay, thr.acs_off_delay, thr.acs_natural_frequency,
                        thr.acs_damping)
    div = ValveDynamics(thr.divert_on_delay, thr.divert_off_delay,
                        thr.divert_natural_frequency, thr.divert_damping)
    valves = [Valve(acs if n.startswith('acs') else div) for n in VALVE_NAMES]
    fss = np.array(thr.acs_thrust + thr.divert_thrust)
    T, delay = iru.sample_period, iru.delay
    z = np.zeros(14)
    z[:3] = params.initial.rates
    z[3:6] = truth.get('x_cg', 0.0), truth.get('y_cg', 0.0), veh.z_cg
    names = ('dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3', 'dphi3', 'dpsi4', 'dphi4')
    z[6:] = [truth.get(n, 0.0) for n in names]
    mass = veh.mass_initial
    k_i = np.array(veh.inertia_slope)
    i0 = np.array(veh.inertia_initial)
    r_iru = np.array(iru.position)
    cmd = np.zeros(8, dtype=bool)
    events: list = []
    start = t0 - delay - T
    for v in valves:
        v.t = start
    width = 3
    for k in range(int(round(duration / T))):
        ta = start + k * T
        new = cmd.copy()
        w = z[:3]
        new[:4] = False
        # bang-bang rate damping through the bow-tie distribution
        if w[1] < -0.01:
            new[[1, 2]] = True
        elif w[1] > 0.01:
            new[[0, 3]] = True
        if w[2] < -0.01:
            new[[2, 3]] = True
        elif w[2] > 0.01:
            new[[0, 1]] = True
        if w[0] < -0.02:
            new[[1, 3]] = True
        elif w[0] > 0.02:
            new[[0, 2]] = True
        if k % 5 == 0:
            new[4] = rng.random() < divert_probability
            width = int(rng.integers(2, 5))
        if k % 5 == width:
            new[4] = False
        tc = ta + 0.0031
        changed = [(VALVE_NAMES[i], 1.0 if new[i] else 0.0) for i in range(8)
                   if new[i] != cmd[i] or k == 0]
        for name, val in changed:
            i = VALVE_NAMES.index(name)
            err = rng.uniform(-jitter, jitter) if (jitter and i >= 4) else 0.0
            valves[i].set_command(tc + err, val >= 0.5)
        if changed:
            events.append(ValveCommand(tc, tuple(changed)))
        cmd = new
        tb = ta + T
        j = np.array([valves[i].advance(tb)[:2] for i in range(8)]).T * fss
        dm = -(j[0, 4:].sum() / (G0 * veh.isp_divert) + j[0, :4].sum() / (G0 * veh.isp_acs))
        m_mid = mass + 0.5 * dm
        inp = IntervalInputs(T, j, m_mid, i0 + k_i * (m_mid - veh.mass_initial))
        w1, wm, fm, _ = interval_model(z[None], inp.u, inp.dt, inp.mass, inp.inertia, r_iru,
                                       tm.C0, tm.C1)
        meas_w, meas_f = wm[0].copy(), fm[0].copy()
        if noise:
            meas_w += rng.normal(0.0, iru.gyro_noise, 3)
            meas_f += rng.normal(0.0, iru.accel_noise, 3)
        events.append(IruSample(tb + delay, tuple(meas_w), tuple(meas_f)))
        z[:3] = w1[0]
        mass += dm
    return events


def sim_events(result: Any) -> list:
    """Core events of a simulated flight in stamp order (valve first at equal stamps)."""
    ev = [(r.stamp_ns, 1, IruSample(r.stamp_ns * 1e-9, tuple(r.rate), tuple(r.accel)))
          for r in result.iru]
    ev += [(c.stamp_ns, 0, ValveCommand(c.stamp_ns * 1e-9, tuple(zip(c.names, c.positions))))
           for c in result.commands]
    ev.sort(key=lambda e: (e[0], e[1]))
    return [e[2] for e in ev]


def final(params: Params, events: list) -> tuple:
    """Run ``events`` through a new estimator; return its last record and the estimator."""
    est = Estimator(params)
    rec = None
    for e in events:
        rec = est.process(e) or rec
    return rec, est


#: ``python -c`` program: inject a core fault (``KEW_FAULT``), then run ``kew-estimator``
#: with the given arguments. ``raise``: every IRU step from the ``KEW_FAULT_AFTER``-th on
#: raises ``LinAlgError``; ``nan``: after that step, the real step runs and ``P[0, 0]`` is
#: set to NaN, flagged as the core flags a step that left a non-finite covariance (its
#: compiled steps raise on a NaN covariance and do not free their arrays when they do:
#: a stale flag would measure that leak, not the guard). The compiled batch loop is
#: turned off so that every step goes through ``Estimator._step``, the method patched.
FAULT_WRAPPER = '''
import os, sys
import numpy as np
from kew_estimator.core.estimator import Estimator
from kew_estimator.core.step import ST_FINITE
mode, after = os.environ['KEW_FAULT'], int(os.environ.get('KEW_FAULT_AFTER', '0'))
real, calls = Estimator._step, [0]
def faulty(self, *args):
    calls[0] += 1
    if calls[0] <= after:
        return real(self, *args)
    if mode == 'raise':
        raise np.linalg.LinAlgError('injected fault')
    rec = real(self, *args)
    self.fs.P[0, 0] = np.nan
    self.fs.st[ST_FINITE] = 0.0
    return rec
Estimator._step = faulty
Estimator.run_events = None
from kew_estimator.apps.cli import main
sys.argv[0] = 'kew-estimator'
sys.exit(main(sys.argv[1:]))
'''


def fault_cmd() -> list[str]:
    """Return the command that runs ``kew-estimator`` under :data:`FAULT_WRAPPER`."""
    import sys
    return [sys.executable, '-c', FAULT_WRAPPER]


def rss_mb(pid: int) -> float:
    """Return the resident set size of process ``pid`` (``VmRSS``), MB; NaN once it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')
