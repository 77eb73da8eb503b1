# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Accuracy against the independent validation simulator (issue acceptance numbers).

- the shipped case bags, reduced end to end through ``kew-estimator reduce``: final
  x_cg, y_cg, dtheta1, dphi1 within 10 % of truth (case 3: 15 %), truth inside 3 sigma;
- the exact-model, zero-noise case within 1 % (each IRU lag model on its own flight);
- with +-8 ms divert timing jitter unknown to the filter, adaptive switching on gives
  at most half the final error of switching off, on the same data.
"""
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helpers import final, sim_events
from kew_estimator.core.params import load_params
from kew_estimator.apps.reduce import main as reduce_main
from kew_estimator.sim.flight import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'
PARAMS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


@pytest.mark.parametrize('case, tol', [('1', 0.10), ('2', 0.10), ('3', 0.15)])
def test_shipped_case_bags(case, tol, tmp_path):
    bag = ROOT / 'bags' / f'case{case}'
    truth = json.loads((ROOT / 'bags' / f'case{case}.truth.json').read_text())['states']
    assert reduce_main([str(bag), '--params', str(CONFIG), '--out', str(tmp_path),
                        '--quiet', '--no-progress']) == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    for name in PARAMS:
        est, sig = summary['final'][name], summary['sigma'][name]
        assert abs(est - truth[name]) <= tol * abs(truth[name]), (name, est, truth[name])
        assert abs(est - truth[name]) <= 3 * sig, (name, est, sig, truth[name])


@pytest.mark.parametrize('iru_lag, case', [('first_order', '1'), ('delay', 'exact')])
def test_exact_model_zero_noise_within_one_percent(iru_lag, case):
    """
    Noise-free flights whose IRU is the filter's own lag model are tracked within 1 %.

    The default model is a first-order lag (case 1 of the simulator: lag only); the
    ICD's pure delay (``filter.iru_lag: delay``) matches the simulator's exact case.
    """
    params = load_params(CONFIG)
    params = replace(params, filter=replace(params.filter, iru_lag=iru_lag))
    res = simulate(params, SimOptions.for_case(case, duration=10.0, seed=1))
    rec, _ = final(params, sim_events(res))
    truth = res.truth.states()
    for name in PARAMS:
        i = params.state_names.index(name)
        assert rec.x[i] == pytest.approx(truth[name], rel=0.01), name


def test_adaptive_switching_halves_error_under_timing_jitter():
    """The seed's adaptive switching, judged in the seed-faithful configuration."""
    params = load_params(ROOT / 'config' / 'seed_faithful.yaml')
    off = replace(params, filter=replace(params.filter, adaptive_switching=False))
    res = simulate(params, SimOptions.for_case('2', duration=10.0, seed=1, divert_jitter=0.008))
    events = sim_events(res)
    truth = res.truth.states()
    errors = []
    for p in (params, off):
        rec, est = final(p, events)
        rel = [(rec.x[p.state_names.index(n)] - truth[n]) / truth[n] for n in PARAMS]
        errors.append(float(np.sqrt(np.mean(np.square(rel)))))
        if p is params:
            assert est.stats.switches and est.stats.mode_time['frozen'] > 0.5
    assert errors[0] <= 0.5 * errors[1], errors


def test_rate_only_mode_recovers_divert_torques(tmp_path):
    """The seed's gyro-only alternative: divert-induced torques within 5 % of truth."""
    import yaml

    from kew_estimator.core.params import params_from_mapping
    from kew_estimator.core.model import forces_moments, Geometry

    doc = yaml.safe_load(CONFIG.read_text())['/**']['ros__parameters']
    doc['estimate'] = dict(doc['estimate'], mode='rate_only')
    params = params_from_mapping(doc)
    assert params.state_names == ('p', 'q', 'r', 'torque_x_dvt1', 'torque_y_dvt1')
    res = simulate(load_params(CONFIG), SimOptions.for_case('3', duration=10.0, seed=3))
    tr = res.truth.states()
    v = params.vehicle
    mis = np.array([tr[n] for n in ('dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3', 'dphi3',
                                    'dpsi4', 'dphi4')])
    d = np.array([params.thrusters.divert_thrust[0], 0.0, 0.0, 0.0])
    _, torque = forces_moments(np.zeros(4), d, tr['x_cg'], tr['y_cg'], tr['z_cg'], mis,
                               Geometry(v.acs_roll_arm, v.acs_arm, v.acs_cant, v.divert_arm))
    rec, est = final(params, sim_events(res))
    assert rec.nis_dof == 3 and not est.stats.switches
    np.testing.assert_allclose(rec.x[3:5], torque[:2], rtol=0.05)
    assert np.all(np.abs(rec.x[3:5] - torque[:2]) <= 3 * np.sqrt(np.diag(rec.P)[3:5]))


def test_bag_delivered_seconds_out_of_order_loses_nothing(tmp_path):
    """Offline, messages logged up to 2.5 s away from their stamp order are all used."""
    from kew_estimator.sim.bagwriter import write_bag

    params = load_params(CONFIG)
    res = simulate(params, SimOptions.for_case('2', duration=4.0, seed=4, latency=2.5))
    logs = [r.log_ns for r in res.iru]
    assert any(b < a - 500_000_000 for a, b in zip(logs, logs[1:])), 'not scrambled enough'
    bag = write_bag(res, tmp_path / 'late')
    out = tmp_path / 'out'
    assert reduce_main([str(bag), '--params', str(CONFIG), '--out', str(out), '--quiet',
                        '--no-progress']) == 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['samples'] == {'processed': len(res.iru), 'rejected': 0}
    assert not summary['valve_rejected_by_reason']
