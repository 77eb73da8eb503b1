# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Optional states beyond the seed: thrust-level factors and structural deflection."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kew_estimator.config import load_params, VALVE_NAMES
from kew_estimator.sim.flight import SimOptions, simulate
from kew_estimator.sim.iru import VibrationMode

from test_accuracy import final, sim_events

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


def _errors(params, rec, truth) -> dict:
    """Relative error of each parameter of the final record."""
    return {n: (rec.x[params.state_names.index(n)] - truth[n]) / truth[n] for n in PARAMS}


def _config(name: str):
    return load_params(ROOT / 'config' / name)


@pytest.fixture(scope='module')
def thrust_error_flight():
    """Case 1 (first-order IRU lag, no noise) with +-3 % thrust levels on all valves."""
    res = simulate(_config('reference.yaml'),
                   SimOptions.for_case('1', duration=10.0, seed=1, thrust_error=0.03))
    return res, sim_events(res)


def test_estimated_thrust_factors_recover_the_thrust_levels(thrust_error_flight):
    res, events = thrust_error_flight
    truth = res.truth.states()
    params = _config('thrust_factors.yaml')
    rec, _ = final(params, events)
    for i, name in enumerate(params.state_names):
        if name.startswith('k_'):
            k_true = res.truth.thrust_factors[VALVE_NAMES.index(name[2:])]
            err = rec.x[i] - k_true
            assert abs(err) < 0.01 and abs(err) < 3.0 * np.sqrt(rec.P[i, i]), name
    with_factors = max(abs(e) for e in _errors(params, rec, truth).values())
    nominal = _config('reference.yaml')
    rec0, _ = final(nominal, events)
    without = max(abs(e) for e in _errors(nominal, rec0, truth).values())
    # the unknown thrust levels cost the nominal model several per cent
    assert with_factors < 0.02 and without > 2.0 * with_factors


def _quasi_static_mode(params, theta: float) -> VibrationMode:
    """A stiff, heavily damped mode: the IRU tilts by ``theta`` (rad) about y under divert 1."""
    w = 2.0 * np.pi * 200.0
    f = params.thrusters.divert_thrust[0]
    return VibrationMode(frequency=200.0, damping=0.9,
                         excitation=(0.0, 0.0, 0.0, 0.0, 1.0 / f, 0.0, 0.0, 0.0),
                         accel_dir=(0.0, 0.0, 0.0), rate_gain=(0.0, theta * w * w, 0.0))


def test_iru_flex_states_absorb_a_quasi_static_deflection():
    nominal = _config('reference.yaml')
    theta = 2.0e-5
    res = simulate(nominal, SimOptions.for_case(
        '1', duration=10.0, seed=1, vibration=True,
        vibration_modes=(_quasi_static_mode(nominal, theta),)))
    truth = res.truth.states()
    events = sim_events(res)
    params = _config('iru_flex.yaml')
    rec, _ = final(params, events)
    i = params.state_names.index('flex_dvt1_y')
    assert abs(rec.x[i] - theta) < 0.2 * theta
    assert abs(rec.x[i] - theta) < 3.0 * np.sqrt(rec.P[i, i])
    errs = _errors(params, rec, truth)
    assert max(abs(e) for e in errs.values()) < 0.02
    # without the states the deflection's rate blips at every divert edge bias x_cg
    rec0, _ = final(nominal, events)
    assert abs(_errors(nominal, rec0, truth)['x_cg']) > 2.5 * abs(errs['x_cg'])


def test_iru_flex_states_are_harmless_without_deflection():
    res = simulate(_config('reference.yaml'), SimOptions.for_case('1', duration=10.0, seed=1))
    truth = res.truth.states()
    events = sim_events(res)
    params = _config('iru_flex.yaml')
    rec, _ = final(params, events)
    for name in params.flex_names:
        i = params.state_names.index(name)
        assert abs(rec.x[i]) < 3.0 * np.sqrt(rec.P[i, i]), name
    assert max(abs(e) for e in _errors(params, rec, truth).values()) < 0.005
