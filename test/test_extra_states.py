# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Optional states beyond the seed: thrust-level factors and structural deflection."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kew_estimator.core.params import load_params, VALVE_NAMES
from kew_estimator.core.estimator import Estimator
from kew_estimator.sim.flight import SimOptions, simulate
from kew_estimator.sim.iru import VibrationMode

from helpers import final, sim_events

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


@pytest.fixture(scope='module')
def tilt_flight():
    """Case 1 with a stiff, well-damped 2e-5 rad tilt of the IRU under divert 1."""
    nominal = _config('reference.yaml')
    theta = 2.0e-5
    res = simulate(nominal, SimOptions.for_case(
        '1', duration=10.0, seed=1, vibration=True,
        vibration_modes=(_quasi_static_mode(nominal, theta),)))
    events = sim_events(res)
    rigid = replace(nominal, filter=replace(nominal.filter, consider_iru_flex=False))
    rec, _ = final(rigid, events)
    return theta, res.truth.states(), events, _errors(rigid, rec, res.truth.states())


def test_iru_flex_states_absorb_a_quasi_static_deflection(tilt_flight):
    theta, truth, events, rigid_errors = tilt_flight
    params = _config('iru_flex.yaml')
    rec, _ = final(params, events)
    i = params.state_names.index('flex_dvt1_y')
    assert abs(rec.x[i] - theta) < 0.2 * theta
    assert abs(rec.x[i] - theta) < 3.0 * np.sqrt(rec.P[i, i])
    errs = _errors(params, rec, truth)
    assert max(abs(e) for e in errs.values()) < 0.02
    # without any deflection states the rate blips at every divert edge bias x_cg
    assert abs(rigid_errors['x_cg']) > 0.04
    assert abs(rigid_errors['x_cg']) > 2.5 * abs(errs['x_cg'])


def test_considered_iru_flex_is_never_updated_but_discounts_the_tilt(tilt_flight):
    theta, truth, events, rigid_errors = tilt_flight
    params = _config('reference.yaml')
    assert params.filter.consider_iru_flex and not params.estimate.iru_flex
    i = params.state_names.index('flex_dvt1_y')
    j = params.state_names.index('x_cg')
    est = Estimator(params)
    rec, coupled = None, 0.0
    for ev in events:
        rec = est.process(ev) or rec
        if rec is not None:
            for name in params.flex_names:
                assert rec.x[params.state_names.index(name)] == 0.0
            # correlated with the c.g. while it is estimated (decoupled when it is held)
            coupled = max(coupled, abs(rec.P[i, j]) / np.sqrt(rec.P[i, i] * rec.P[j, j]))
    assert np.sqrt(rec.P[i, i]) >= params.filter.iru_flex_sigma
    assert coupled > 0.1
    errs = _errors(params, rec, truth)
    assert abs(errs['x_cg']) < 0.7 * abs(rigid_errors['x_cg'])
    assert abs(rec.x[j] - truth['x_cg']) < 3.0 * np.sqrt(rec.P[j, j])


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
