# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Property tests of the validation simulator (kew_estimator.sim); no rclpy needed."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kew_estimator.core.params import G0, VALVE_NAMES, load_params
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.sim import (SimOptions, Truth, simulate, to_events, write_bag,
                               write_truth)
from kew_estimator.sim import flight, iru
from kew_estimator.sim.cli import main as cli_main
from kew_estimator.sim.control import distribute
from kew_estimator.sim.thrusters import StepResponse, ValveBank, ValveTrack, delayed_command
from kew_estimator.sim.vehicle import (euler_to_quat, force_moment_matrices,
                                       integrate_rotation, quat_to_euler, quat_to_matrix)

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'config' / 'reference.yaml'


@pytest.fixture(scope='module')
def params():
    return load_params(PARAMS)


@pytest.fixture(scope='module')
def hover(params):
    t0 = time.perf_counter()
    res = simulate(params, SimOptions.for_case('1', seed=4))
    return res, time.perf_counter() - t0


# --- valve model (ICD section 3) -------------------------------------------------------

def _ode_reference(wn, zeta, intervals, t_eval):
    """Integrate the valve ODE numerically, step by step between switching instants."""
    inner = {x for iv in intervals for x in iv if 0.0 < x < t_eval[-1]}
    edges = sorted({0.0, t_eval[-1]} | inner)
    y = np.zeros(2)
    out = np.zeros_like(t_eval)
    for a, b in zip(edges[:-1], edges[1:]):
        u = delayed_command(intervals, np.array([0.5 * (a + b)]))[0]
        sel = (t_eval >= a) & (t_eval <= b)
        sol = solve_ivp(lambda t, s: [s[1], wn ** 2 * (u - s[0]) - 2 * zeta * wn * s[1]],
                        (a, b), y, t_eval=t_eval[sel], rtol=1e-11, atol=1e-13,
                        method='DOP853')
        out[sel] = sol.y[0]
        y = solve_ivp(lambda t, s: [s[1], wn ** 2 * (u - s[0]) - 2 * zeta * wn * s[1]],
                      (a, b), y, rtol=1e-11, atol=1e-13, method='DOP853').y[:, -1]
    return out


@pytest.mark.parametrize('zeta', [0.3, 0.5, 1.0, 1.7])
def test_valve_superposition_matches_ode(zeta):
    wn = 400.0
    resp = StepResponse(wn, zeta)
    track = ValveTrack(0.008, 0.012, resp)
    for t, v in [(0.0, 1), (0.030, 0), (0.034, 1), (0.060, 0), (0.100, 1), (0.104, 0)]:
        track.command(t, v)
    t = np.linspace(0.0, 0.2, 801)
    ref = _ode_reference(wn, zeta, track.union(), t)
    assert np.max(np.abs(track.level(t) - ref)) < 1e-7


def test_step_overshoot_and_delays():
    wn, zeta = 400.0, 0.5
    resp = StepResponse(wn, zeta)
    tp, peak = resp.peak
    assert tp == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta ** 2)))
    assert peak == pytest.approx(1 + math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)))
    track = ValveTrack(0.008, 0.012, resp)
    track.command(0.0, 1.0)
    track.command(0.1, 0.0)
    t = np.linspace(0.0, 0.2, 20001)
    y = track.level(t)
    assert np.all(y[t <= 0.008] == 0.0) and y[t > 0.0081][0] > 0.0
    i = np.argmax(y)
    assert t[i] == pytest.approx(0.008 + tp, abs=2e-5)
    assert y[i] == pytest.approx(peak, rel=1e-6)
    # the off edge is delayed by off_delay: still at steady state until 0.112
    assert y[(t > 0.09) & (t <= 0.112)] == pytest.approx(1.0, abs=1e-6)
    assert y[t > 0.1125][0] < 1.0


def test_overlapping_pulses_merge_and_short_pulse_vanishes():
    resp = StepResponse(400.0, 0.5)
    track = ValveTrack(0.008, 0.012, resp)
    # off at 30 ms, on again at 33 ms: delayed [8, 42) and [41, ...) overlap -> union
    for t, v in [(0.0, 1), (0.030, 0), (0.033, 1), (0.080, 0)]:
        track.command(t, v)
    assert track.union() == [(0.008, pytest.approx(0.092))]
    # a pulse whose delayed end precedes its delayed start gives nothing
    short = ValveTrack(0.010, 0.002, resp)
    short.command(0.0, 1)
    short.command(0.005, 0)
    assert short.intervals == []
    assert np.all(short.level(np.linspace(0, 0.1, 101)) == 0.0)
    # jitter can push the delay negative: it is clamped, never before the command
    j = ValveTrack(0.004, 0.006, resp)
    j.command(0.05, 1, jitter=-0.01)
    assert j.union()[0][0] == pytest.approx(0.05)


def test_thrust_clamped_at_zero(params):
    res = simulate(params, SimOptions.for_case('exact', duration=0.5, seed=1))
    assert res.thrust.min() >= 0.0
    resp = StepResponse(params.thrusters.divert_natural_frequency,
                        params.thrusters.divert_damping)
    track = ValveTrack(0.0, 0.0, resp)
    track.command(0.0, 1)
    track.command(0.5, 0)      # long enough for the start transient to have settled
    bank = ValveBank([track])
    t = np.linspace(0.45, 0.6, 3001)
    y = bank.levels(t)
    assert y.min() < -0.1     # the linear response undershoots after the pulse ...
    roots = bank.crossings(t, y)
    # ... and the first kink of max(y, 0) is found to machine precision
    wd = resp.wn * math.sqrt(1 - resp.zeta ** 2)
    expected = 0.5 + (math.pi - math.acos(resp.zeta)) / wd
    assert roots[0] == pytest.approx(expected, abs=1e-12)


# --- rigid body ------------------------------------------------------------------------

def test_force_moment_matrices_match_icd_equations(params):
    rng = np.random.default_rng(0)
    cg = rng.normal(0, 0.01, 3)
    mis = rng.normal(0, 0.01, 8)
    dt1, df1, dp2, df2, dt3, df3, dp4, df4 = mis
    A_F, A_M = force_moment_matrices(params, cg, (dt1, dp2, dt3, dp4), (df1, df2, df3, df4))
    v = params.vehicle
    sp, cp = math.sin(v.acs_cant), math.cos(v.acs_cant)
    for _ in range(5):
        a1, a2, a3, a4, d1, d2, d3, d4 = rng.uniform(0, 1500, 8)
        Fx = -d1 * dt1 - d2 * dp2 + d3 * dt3 + d4 * dp4
        Fy = d2 - d4 + (a1 + a2 - a3 - a4) * sp + d1 * df1 - d3 * df3
        Fz = -d1 + d3 + (-a1 + a2 + a3 - a4) * cp + d2 * df2 - d4 * df4
        x, y, z = cg
        Mx = (v.acs_roll_arm * (-a1 + a2 - a3 + a4) - y * Fz + z * Fy
              - v.divert_arm * (d1 * df1 + d2 * df2 + d3 * df3 + d4 * df4))
        My = (v.acs_arm * (-a1 + a2 + a3 - a4) * cp - z * Fx + x * Fz
              - v.divert_arm * (d1 * dt1 + d3 * dt3))
        Mz = (v.acs_arm * (-a1 - a2 + a3 + a4) * sp - x * Fy + y * Fx
              - v.divert_arm * (d2 * dp2 + d4 * dp4))
        thr = np.array([a1, a2, a3, a4, d1, d2, d3, d4])
        assert A_F @ thr == pytest.approx([Fx, Fy, Fz], abs=1e-9)
        assert A_M @ thr == pytest.approx([Mx, My, Mz], abs=1e-9)


def test_quaternion_matches_icd_euler_matrix():
    phi, theta, psi = 0.3, -0.2, 1.1
    cf, sf, ct, st, cs, ss = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    T = np.array([[cs * ct, ss * ct, -st],
                  [-ss * cf + cs * st * sf, cs * cf + ss * st * sf, ct * sf],
                  [ss * sf + cs * st * cf, -cs * sf + ss * st * cf, ct * cf]])
    q = euler_to_quat(phi, theta, psi)
    assert quat_to_matrix(q) == pytest.approx(T.T, abs=1e-14)
    assert quat_to_euler(q) == pytest.approx([phi, theta, psi], abs=1e-14)


def test_torque_free_spin_conserves_angular_momentum():
    inertia = np.array([2.5, 20.0, 20.5])
    t = np.linspace(0.0, 10.0, 50001)
    n = t.size
    zeros_n, zeros_m = np.zeros((n, 3)), np.zeros((n - 1, 3))
    In, Im = np.tile(inertia, (n, 1)), np.tile(inertia, (n - 1, 1))
    w0 = [1.0, 0.3, -0.2]
    w, _, q = integrate_rotation(t, zeros_n, zeros_m, In, Im, w0, euler_to_quat(0.1, 0.2, 0.3))
    H = np.einsum('nij,nj->ni', quat_to_matrix(q), w * inertia)
    assert np.max(np.abs(H - H[0])) < 1e-9 * np.linalg.norm(H[0])
    energy = 0.5 * np.sum(inertia * w * w, axis=1)
    assert np.max(np.abs(energy - energy[0])) < 1e-10 * energy[0]
    # and the gyroscopic terms act: the body rates do change
    assert np.max(np.abs(w[:, 1] - w0[1])) > 0.05


# --- IRU model (ICD section 4) ---------------------------------------------------------

def test_iru_interval_mean_constant_angular_acceleration(params):
    """Pure roll ramp with no thrust: means are analytic in both lag models."""
    T, d = params.iru.sample_period, params.iru.delay
    alpha, p0 = 0.7, 0.05
    t = np.linspace(0.0, 0.2, 1001)
    n = t.size
    W = np.zeros((n, 3))
    W[:, 0] = p0 + alpha * t
    WD = np.zeros((n, 3))
    WD[:, 0] = alpha
    zero8n, zero8m = np.zeros((n, 8)), np.zeros((n - 1, 8))
    truth = Truth(x_cg=0.004, y_cg=-0.002, z_cg=0.01)
    r = np.asarray(params.iru.position) - np.array([0.004, -0.002, 0.01])
    A_F = np.zeros((3, 8))
    k = np.arange(1, 11)

    def p_sq_mean(a, b):
        pa, pb = p0 + alpha * a, p0 + alpha * b
        return (pb ** 3 - pa ** 3) / (3 * alpha * (b - a))

    for lag in ('delay', 'first_order'):
        opt = SimOptions(iru_lag=lag)
        off = 0.0 if lag == 'delay' else d
        bounds = np.arange(11) * T + off
        rate, acc = flight._iru_means(params, opt, truth, t, W, WD, zero8n, zero8m,
                                      np.full(n, 100.0), np.full(n - 1, 100.0), A_F, bounds)
        a, b = (k - 1) * T + off, k * T + off
        p_mean = p0 + alpha * 0.5 * (a + b)
        psq = p_sq_mean(a, b)
        # w' x r + w x (w x r) for w = p x_hat: alpha (x_hat x r) - p^2 (r_y, r_z)
        exp_acc = np.stack([np.zeros(10), -alpha * r[2] - psq * r[1],
                            alpha * r[1] - psq * r[2]], axis=1)
        if lag == 'first_order':
            # y = x - tau x' (1 - exp(-t / tau)) for a ramp with y(0) = x(0)
            lagterm = d * alpha * (1 - d / T * (np.exp(-a / d) - np.exp(-b / d)))
            p_mean = p_mean - lagterm
            # the lagged p^2 and the lagged constant alpha: only p^2 has a lag here
            exp_acc = exp_acc + psq_lag_correction(p0, alpha, d, a, b, r)
        assert rate[:, 0] == pytest.approx(p_mean, abs=1e-12)
        assert np.abs(rate[:, 1:]).max() < 1e-15
        assert acc == pytest.approx(exp_acc, abs=1e-10)


def psq_lag_correction(p0, alpha, tau, a, b, r):
    """Mean of (first-order lag of p^2) minus mean of p^2, times the p^2 coefficients."""
    t = np.linspace(0.0, 0.2, 200001)
    x = (p0 + alpha * t) ** 2
    y = iru.first_order_response(t, x / tau, -1.0 / tau, x[0])
    mean_x = np.array([np.trapezoid(x[(t >= u - 1e-12) & (t <= v + 1e-12)],
                                    t[(t >= u - 1e-12) & (t <= v + 1e-12)])
                       for u, v in zip(a, b)]) / (b - a)
    mean_y = np.array([np.trapezoid(y[(t >= u - 1e-12) & (t <= v + 1e-12)],
                                    t[(t >= u - 1e-12) & (t <= v + 1e-12)])
                       for u, v in zip(a, b)]) / (b - a)
    dm = mean_y - mean_x
    return np.stack([np.zeros_like(dm), -dm * r[1], -dm * r[2]], axis=1)


def test_first_order_response_exact_for_quadratic_input():
    tau = 0.002
    t = np.concatenate([[0.0], np.sort(np.random.default_rng(1).uniform(0, 0.05, 40)), [0.05]])
    x = 3.0 + 2.0 * t - 400.0 * t ** 2
    tm = 0.5 * (t[1:] + t[:-1])
    xm = 3.0 + 2.0 * tm - 400.0 * tm ** 2
    y = iru.first_order_response(t, x / tau, -1.0 / tau, 3.0, u_mid=xm / tau)
    # analytic: particular solution x - tau x' + tau^2 x'' plus the decaying homogeneous
    part = x - tau * (2.0 - 800.0 * t) + tau ** 2 * (-800.0)
    c = 3.0 - (3.0 - tau * 2.0 - 800.0 * tau ** 2)
    assert y == pytest.approx(part + c * np.exp(-t / tau), abs=1e-12)


def test_quantisation_carries_remainder():
    rng = np.random.default_rng(2)
    inc = rng.normal(0.0, 3e-6, (500, 3))
    q = iru.quantise(inc, 2e-6, rng.uniform(0, 1, 3))
    counts = q / 2e-6
    assert np.allclose(counts, np.round(counts), atol=1e-9)
    # the running sum never strays from the truth by more than one count
    assert np.max(np.abs(np.cumsum(q, 0) - np.cumsum(inc, 0))) <= 2e-6 * (1 + 1e-9)


def test_integration_step_convergence(params):
    ref = simulate(params, SimOptions.for_case('1', duration=1.0, step=2.5e-5))
    errs = []
    for h in (4e-4, 2e-4, 1e-4):
        res = simulate(params, SimOptions.for_case('1', duration=1.0, step=h))
        assert [c[:4] for c in res.commands] == [c[:4] for c in ref.commands]
        errs.append(max(np.abs(res.iru_true['rate'] - ref.iru_true['rate']).max() / 1e-4,
                        np.abs(res.iru_true['accel'] - ref.iru_true['accel']).max() / 1e-2))
    # fourth order: halving the step divides the error by ~16 (8 leaves margin)
    assert errs[0] / errs[1] > 10.0 and errs[1] / errs[2] > 10.0
    # and the default step is far below the IRU noise (errors in units of 1e-4 rad/s,
    # 1e-2 m/s^2)
    assert errs[1] < 1e-3


# --- closed-loop hover -----------------------------------------------------------------

def test_distribution_pairs_give_pure_axis_torque(params):
    _, A_M = force_moment_matrices(params, (0, 0, 0), (0,) * 4, (0,) * 4)
    for axis in range(3):
        for sign in (1.0, -1.0):
            req = np.zeros(3)
            req[axis] = sign
            jets = distribute(req)
            assert jets.sum() == 2
            torque = A_M[:, :4] @ jets
            assert np.sign(torque[axis]) == sign
            assert np.allclose(np.delete(torque, axis), 0.0, atol=1e-12)


def test_hover_holds_altitude_with_realistic_divert_duty(hover, params):
    res, elapsed = hover
    alt = -res.position[:, 2]
    assert np.max(np.abs(alt)) < 0.5
    assert 0.4 < res.divert_duty(1) < 0.8
    assert elapsed < 8.0        # typically 1-2 s on one core
    # divert 1 fires in (nearly) every 50-ms frame, with varied pulse widths
    stamps = [(c.stamp_ns - res.start_time_ns, c.positions[0]) for c in res.commands
              if c.names[0] == 'dvt1']
    ons = [t for t, p in stamps if p == 1.0 and t % 50_000_000 == 0]
    assert len(ons) >= 0.9 * 200
    widths = [t1 - t0 for (t0, p0), (t1, p1) in zip(stamps, stamps[1:]) if p0 == 1 and p1 == 0]
    assert np.std(widths) / 1e6 > 2.0
    # the record starts from the parameter file's initial state and the ACS holds it
    assert res.rates[0] == pytest.approx(params.initial.rates)
    assert np.max(np.abs(res.attitude)) < 0.02
    # mass depletion follows the total impulse
    imp_d = np.trapezoid(res.thrust[:, 4:].sum(1), res.t)
    imp_a = np.trapezoid(res.thrust[:, :4].sum(1), res.t)
    dm = imp_d / (G0 * params.vehicle.isp_divert) + imp_a / (G0 * params.vehicle.isp_acs)
    assert params.vehicle.mass_initial - res.final_mass == pytest.approx(dm, rel=1e-4)


def test_initial_rates_and_attitude_are_honoured(params):
    from dataclasses import replace
    p = replace(params, initial=replace(params.initial, rates=(0.05, -0.02, 0.01),
                                        attitude=(0.01, 0.02, 0.3)))
    res = simulate(p, SimOptions.for_case('exact', duration=0.5))
    assert res.rates[0] == pytest.approx([0.05, -0.02, 0.01])
    assert res.attitude[0] == pytest.approx([0.01, 0.02, 0.3])
    # the first pure-delay sample is the mean over [0, T]: close to the initial rates
    assert res.iru[0].rate == pytest.approx([0.05, -0.02, 0.01], abs=0.005)


# --- outputs ---------------------------------------------------------------------------

def test_bag_round_trip(tmp_path, params):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    res = simulate(params, SimOptions.for_case('3', duration=1.0, seed=5, latency=0.004))
    bag = write_bag(res, tmp_path / 'flight')
    js, npz = write_truth(res, bag)
    assert (bag / 'metadata.yaml').exists() and list(bag.glob('*.mcap'))
    iru_stamps, cmds, out_of_order, prev = [], [], 0, 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {'/kew/iru': 'sensor_msgs/msg/Imu',
                         '/kew/valve_cmd': 'sensor_msgs/msg/JointState'}
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out_of_order += stamp < prev
            prev = max(prev, stamp)
            assert log_ns >= stamp
            if conn.topic == '/kew/iru':
                assert msg.header.frame_id == 'kew_iru'
                assert msg.orientation_covariance[0] == -1.0
                for cov in (msg.angular_velocity_covariance,
                            msg.linear_acceleration_covariance):
                    assert np.all(cov[[0, 4, 8]] > 0) and np.all(np.delete(cov, [0, 4, 8]) == 0)
                iru_stamps.append((stamp, msg.angular_velocity.x, msg.linear_acceleration.z))
            else:
                assert set(msg.name) <= set(VALVE_NAMES)
                assert set(msg.position.tolist()) <= {0.0, 1.0}
                cmds.append(stamp)
    assert out_of_order > 0     # latency made log order differ from stamp order
    recs = sorted((r.stamp_ns, r.rate[0], r.accel[2]) for r in res.iru)
    assert sorted(iru_stamps) == recs
    assert len(cmds) == len(res.commands)
    truth = json.loads(js.read_text())
    assert set(truth['states']) == set(flight.TRUTH_STATES)
    assert truth['states']['x_cg'] == 0.005 and truth['seed'] == 5
    assert truth['final_mass'] == pytest.approx(res.final_mass)
    hist = np.load(npz)
    assert {'t', 'rates', 'attitude', 'mass', 'inertia', 'thrust'} <= set(hist.files)


def test_events_helper(params):
    res = simulate(params, SimOptions.for_case('2', duration=0.3, latency=0.003, seed=2))
    ev = to_events(res, relative=True)
    assert {type(e) for e in ev} == {IruSample, ValveCommand}
    receipts = [e.receipt for e in ev]
    assert receipts == sorted(receipts)
    s = [e for e in to_events(res, relative=True, order='stamp')]
    assert [e.t for e in s] == sorted(e.t for e in s)
    first_iru = next(e for e in s if isinstance(e, IruSample))
    assert first_iru.t == pytest.approx(params.iru.sample_period + params.iru.delay, abs=1e-12)
    assert first_iru.gyro_var is not None     # quantisation gives a diagonal covariance


def test_reproducible_with_seed(params):
    opt = SimOptions.for_case('3', duration=1.0, seed=11, divert_jitter=0.008,
                              thrust_error=0.03, latency=0.002)
    a, b = simulate(params, opt), simulate(params, opt)
    assert a.iru == b.iru and a.commands == b.commands and a.truth == b.truth
    c = simulate(params, SimOptions.for_case('3', duration=1.0, seed=12, divert_jitter=0.008,
                                             thrust_error=0.03, latency=0.002))
    assert c.iru != a.iru and c.truth.thrust_factors != a.truth.thrust_factors


def test_cases_differ_as_documented(params):
    runs = {c: simulate(params, SimOptions.for_case(c, duration=1.0, seed=1))
            for c in ('exact', '1', '2', '3')}
    acc = {c: np.array([r.accel for r in res.iru]) for c, res in runs.items()}
    # same flight (same commands) in exact and 1: only the IRU lag model differs
    assert runs['exact'].commands == runs['1'].commands
    assert 0 < np.abs(acc['exact'] - acc['1']).max()
    # case 2 is case 1 quantised: within one delta-v count per sample (plus carry)
    assert np.abs(acc['2'] - acc['1']).max() <= 2 * 1e-4 / 0.01 + 1e-9
    counts = acc['2'] * 0.01 / 1e-4
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    # case 3 adds noise and vibration on top
    assert np.std(acc['3'] - acc['2']) > 0.005


def test_cli(tmp_path, capsys):
    out = tmp_path / 'c1'
    rc = cli_main(['--params', str(PARAMS), '--case', '1', '--duration', '0.5', '--seed', '3',
                   '--out', str(out), '--truth', 'x_cg=0.004,dphi1=0', '--latency', '0.002',
                   '--no-history', '-q'])
    assert rc == 0 and (out / 'metadata.yaml').exists()
    truth = json.loads((tmp_path / 'c1.truth.json').read_text())
    assert truth['states']['x_cg'] == 0.004 and truth['states']['dphi1'] == 0.0
    for bad in (['--truth', 'nope=1'], ['--duration', '-1'], ['--truth', 'x_cg=abc'],
                ['--thrust-factors', '1,2']):
        rc = cli_main(['--params', str(PARAMS), '--out', str(tmp_path / 'x')] + bad)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and err.startswith('kew-estimator')
    with pytest.raises(SystemExit) as exc:
        cli_main(['--params', str(PARAMS), '--out', str(tmp_path / 'x'), '--case', '7'])
    assert exc.value.code == 2
    assert cli_main(['--params', str(tmp_path / 'missing.yaml'), '--out',
                     str(tmp_path / 'x')]) == 2


def _numpy_step_response(resp, tau):
    """The step response and its rate as plain numpy expressions (the unfused formula)."""
    x = np.clip(tau, 0.0, resp.settle_time)
    a = resp.zeta * resp.wn
    s = 1.0 - np.exp(-a * x) * (np.cos(resp.wd * x) + (a / resp.wd) * np.sin(resp.wd * x))
    s = np.where(tau > 0.0, np.where(tau >= resp.settle_time, 1.0, s), 0.0)
    g = (resp.wn ** 2 / resp.wd) * np.exp(-resp.zeta * resp.wn * x) * np.sin(resp.wd * x)
    g = np.where((tau > 0.0) & (tau < resp.settle_time), g, 0.0)
    return s, g


def test_compiled_sim_kernels_equal_numpy_and_plain_python_to_the_bit():
    """The compiled loops give exactly what the numpy formulas and plain Python give."""
    from kew_estimator.core._jit import py
    from kew_estimator.sim import thrusters, vehicle

    rng = np.random.default_rng(5)
    resp = StepResponse(300.0, 0.4)
    tau = np.concatenate([rng.uniform(-0.01, 1.2 * resp.settle_time, 4000),
                          [0.0, resp.settle_time, -math.inf, math.inf]]).reshape(4, -1)
    s_ref, g_ref = _numpy_step_response(resp, tau)
    s, g = resp.value_and_rate(tau)
    assert np.array_equal(s, s_ref) and np.array_equal(g, g_ref)
    assert np.array_equal(resp(tau), s_ref) and np.array_equal(resp.rate(tau), g_ref)
    assert resp(0.01).shape == ()
    flat = tau.ravel()
    decay = np.exp(-resp.zeta * resp.wn * np.clip(flat, 0.0, resp.settle_time))
    args = (flat, decay, resp.wd, resp.zeta * resp.wn / resp.wd, resp.wn ** 2 / resp.wd,
            resp.settle_time)
    for a, b in zip(thrusters._underdamped(*args), py(thrusters._underdamped)(*args)):
        assert np.array_equal(a, b)
    q = rng.normal(size=(50, 4))
    assert np.array_equal(quat_to_matrix(q), py(vehicle._rotation_matrices)(q))
    n = 40
    t = np.cumsum(rng.uniform(1e-4, 3e-4, n + 1))
    ins = (t, rng.normal(size=(n + 1, 3)), rng.normal(size=(n, 3)),
           rng.uniform(1.0, 2.0, (n + 1, 3)), rng.uniform(1.0, 2.0, (n, 3)),
           np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]))
    compiled = integrate_rotation(*ins)
    plain = [np.empty((n + 1, 3)), np.empty((n + 1, 3)), np.empty((n + 1, 4))]
    py(vehicle._rk4_nodes)(*ins, *plain)
    for a, b in zip(compiled, plain):
        assert np.array_equal(a, b)
