# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Properties of the adaptive EKF: covariance algebra, the seed's modifications, inputs."""
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from helpers import python_env, self_flight, TRUTH
from kew_estimator.core import ekf
from kew_estimator.core.params import load_params
from kew_estimator.core.estimator import Estimator
from kew_estimator.core.events import IruSample, ValveCommand
from pathlib import Path

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'reference.yaml'


@pytest.fixture(scope='module')
def params():
    return load_params(CONFIG)


def _with_filter(params, **kw):
    return replace(params, filter=replace(params.filter, **kw))


def _run(params, events):
    est = Estimator(params)
    recs = [r for r in (est.process(e) for e in events) if r is not None]
    return est, recs


@pytest.fixture(scope='module')
def noisy(params):
    ev = self_flight(params, duration=3.0, seed=4, noise=True)
    return ev, _run(params, ev)


def test_covariance_stays_symmetric_positive_definite(noisy):
    _, (_, recs) = noisy
    for r in recs:
        assert np.array_equal(r.P, r.P.T)
        assert np.linalg.eigvalsh(r.P).min() > 0.0


def test_misalignment_decoupled_and_held_while_thruster_off(params, noisy):
    _, (est, recs) = noisy
    idx = est.i_mis[1]
    others = [i for i in range(est.n) if i not in idx]
    off = [k for k, r in enumerate(recs) if r.thrust[4] < 1e-9 and k > 0]
    assert len(off) > 10
    for k in off:
        r, prev = recs[k], recs[k - 1]
        assert not r.active[idx].any()
        np.testing.assert_array_equal(r.x[idx], prev.x[idx])
        # reset at the end of the pulse: no cross-covariance with rates or c.g. at the
        # start of the interval; the transition recreates only what ACS thrust couples
        assert np.abs(r.P[np.ix_(idx, others)]).max() < 1e-3 * np.sqrt(
            np.outer(np.diag(r.P)[idx], np.diag(r.P)[others])).max()


def test_cg_held_while_no_divert_fires(params):
    ev = self_flight(params, duration=1.0, seed=2, divert_probability=0.0)
    est, recs = _run(params, ev)
    assert {r.mode for r in recs} == {'off'}
    x0 = np.array(params.filter.initial_cg)
    for r in recs:
        np.testing.assert_array_equal(r.x[3:5], x0)


def test_freezing_off_updates_everything(params):
    p = _with_filter(params, freeze_cg=False, freeze_misalignment=False,
                     adaptive_switching=False, consider_thrust_factors=False,
                     consider_iru_flex=False)
    ev = self_flight(params, duration=1.0, seed=2)
    _, recs = _run(p, ev)
    assert all(r.active.all() for r in recs)


def test_considered_thrust_factors_are_never_updated_but_stay_correlated(params):
    est, recs = _run(params, self_flight(params, duration=1.0, seed=2))
    ik = [params.state_names.index(f'k_{v}') for v in params.factor_valves]
    assert len(ik) == 5                                    # acs1..4, dvt1
    for r in recs:
        assert not r.active[ik].any()
        np.testing.assert_array_equal(r.x[ik], 1.0)
    # their correlation with the c.g. while it is estimated is what makes its sigma honest
    P = [r for r in recs if r.mode == 'active'][-1].P
    rho = P[3, ik] / np.sqrt(P[3, 3] * np.diag(P)[ik])
    assert np.abs(rho).max() > 0.05


def test_zero_noise_self_consistent_flight_is_tracked(params):
    _, recs = _run(params, self_flight(params, duration=4.0, seed=1))
    x = recs[-1].x
    for name in params.parameter_names:
        assert x[params.state_names.index(name)] == pytest.approx(TRUTH[name], rel=0.01), name


FILTERPY_SCRIPT = r'''
from dataclasses import replace
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from helpers import self_flight
from kew_estimator.core import _jit
from kew_estimator.core import estimator as estimator_module
from kew_estimator.core.params import load_params
from kew_estimator.core.estimator import Estimator
assert not _jit.ENABLED
calls = {{'update': 0, 'predict': 0}}


def fp_update(x, P, y, H, R, S, frozen=None, HP=None):
    assert frozen is None or not frozen.any()
    calls['update'] += 1
    kf = ExtendedKalmanFilter(dim_x=x.size, dim_z=y.size)
    kf.x, kf.P = x.copy(), P.copy()
    kf.update(y, HJacobian=lambda _: H, Hx=lambda _: np.zeros(y.size), R=R)
    return kf.x, kf.P, kf.K


def fp_predict(x1, F, P, Q, dx0=None):
    calls['predict'] += 1
    kf = ExtendedKalmanFilter(dim_x=x1.size, dim_z=1)
    kf.x = np.zeros(x1.size) if dx0 is None else dx0.copy()
    kf.P, kf.F, kf.Q, kf.B = P.copy(), F, Q, np.eye(x1.size)
    kf.predict(u=x1)
    return kf.x, kf.P


p = load_params({config!r})
p = replace(p, filter=replace(p.filter, freeze_cg=False, freeze_misalignment=False,
                                  adaptive_switching=False, consider_thrust_factors=False,
                                  consider_iru_flex=False))
ev = self_flight(p, duration=1.0, seed=3, noise=True)


def run():
    est = Estimator(p)
    return [r for r in (est.process(e) for e in ev) if r is not None]


ours = run()
estimator_module.ekf.joseph_update = fp_update
estimator_module.ekf.predict = fp_predict
theirs = run()
assert calls['update'] >= len(ours) > 50 and calls['predict'] >= len(ours), calls
assert len(ours) == len(theirs)
for a, b in zip(ours, theirs):
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-15)
print('ok', len(ours), calls)
'''


def test_update_and_predict_agree_with_filterpy():
    """
    With the seed's modifications off, the core's EKF is filterpy's EKF.

    Run with compilation off, so that the filter step looks the update and prediction
    up at call time and filterpy's can be swapped in (the script checks they were).
    """
    code = FILTERPY_SCRIPT.format(config=str(CONFIG))
    out = subprocess.run([sys.executable, '-c', code], env=python_env(KEW_NO_JIT='1'),
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith('ok')


def test_central_difference_jacobian_matches_analytic():
    A = np.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]])

    def f(X):
        return X @ A.T + (X[:, :1] * X[:, 1:2]) * np.array([1.0, 0.0, 2.0])

    x = np.array([0.3, -0.7])
    f0, J = ekf.central_difference(f, x, np.full(2, 1e-5))
    expected = A + np.outer([1.0, 0.0, 2.0], [x[1], x[0]])
    np.testing.assert_allclose(J, expected, atol=1e-9)
    np.testing.assert_allclose(f0, f(x[None])[0])


def test_joseph_update_with_held_states_stays_positive_definite():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n, m = 7, 6
        L = rng.normal(size=(n, n))
        P = L @ L.T + 1e-6 * np.eye(n)
        H = rng.normal(size=(m, n))
        R = np.diag(rng.uniform(0.1, 2.0, m))
        frozen = rng.random(n) < 0.4
        P = ekf.decouple(P, frozen)
        y, S, _, _ = ekf.innovation(rng.normal(size=m), np.zeros(m), H, P, R)
        _, Pp, K = ekf.joseph_update(np.zeros(n), P, y, H, R, S, frozen)
        Pp = ekf.decouple(Pp, frozen)
        assert np.all(K[frozen] == 0.0)
        assert np.linalg.eigvalsh(Pp).min() > 0.0
        # held states keep their variance
        np.testing.assert_allclose(np.diag(Pp)[frozen], np.diag(P)[frozen])


def _joseph_dense(x, P, y, H, R, K):
    """The Joseph-form update as the dense products of ``ekf`` form it."""
    m = y.size
    IKH = -ekf.matmul(K, H)
    for i in range(x.size):
        IKH[i, i] += 1.0
    return (x + ekf.matmul(K, y.reshape((m, 1)))[:, 0],
            ekf.sandwich(IKH, P) + ekf.sandwich(K, R))


def test_joseph_update_is_the_dense_products_to_the_last_bit():
    """Held states' rows skipped, the sums the dense products' sums: the same bits."""
    rng = np.random.default_rng(4)
    for trial in range(300):
        n, m = int(rng.integers(2, 20)), int(rng.choice([3, 6]))
        L = rng.normal(size=(n, n)) * rng.uniform(1e-4, 1.0, n)
        P = L @ L.T + 1e-9 * np.eye(n)
        P[rng.random((n, n)) < 0.1] = 0.0       # exact zeros, as decoupling leaves them
        P = 0.5 * (P + P.T) + n * 1e-3 * np.eye(n)
        H = rng.normal(size=(m, n))
        H[:, rng.random(n) < 0.3] = 0.0          # states the measurements do not see
        if trial % 5 == 0:
            H[0, 0] = -0.0
        R = np.diag(rng.uniform(0.1, 2.0, m))
        frozen = rng.random(n) < rng.choice([0.0, 0.5, 0.9, 1.0])
        x = rng.normal(size=n)
        x[0] = -0.0
        y, S, _, HP = ekf.innovation(rng.normal(size=m), np.zeros(m), H, P, R)
        xp, Pp, K = ekf.joseph_update(x, P, y, H, R, S, frozen, HP)
        xd, Pd = _joseph_dense(x, P, y, H, R, K)
        assert xp.tobytes() == xd.tobytes()
        assert Pp.tobytes() == Pd.tobytes()
        assert np.array_equal(Pp, Pp.T)
        # and the textbook formula, in plain numpy
        I_KH = np.eye(n) - K @ H
        np.testing.assert_allclose(Pp, I_KH @ P @ I_KH.T + K @ R @ K.T, rtol=1e-9,
                                   atol=1e-12 * np.abs(P).max())


def test_predict_is_the_dense_products_to_the_last_bit():
    """F's identity-like rows used as such, the sums sandwich()'s sums: the same bits."""
    rng = np.random.default_rng(6)
    for trial in range(300):
        n = int(rng.integers(1, 20))
        F = np.diag(1.0 + rng.normal(0.0, 1e-9, n))
        F[rng.random(n) < 0.1] = 0.0                     # an all-zero row
        for i in rng.choice(n, size=int(rng.integers(0, min(n, 4) + 1)), replace=False):
            F[i] = rng.normal(size=n) * (rng.random(n) < 0.7)   # a full row (the rates')
        L = rng.normal(size=(n, n))
        P = L @ L.T
        P[rng.random((n, n)) < 0.1] = 0.0
        P = 0.5 * (P + P.T)
        Q = np.diag(rng.uniform(0.0, 1e-6, n))
        x1, dx = rng.normal(size=n), rng.normal(size=n) * (rng.random(n) < 0.5)
        x, P1 = ekf.predict(x1, F, P, Q, dx)
        want = ekf.sandwich(F, P)
        for i in range(n):
            for j in range(i, n):
                v = want[i, j] + 0.5 * (Q[i, j] + Q[j, i])
                want[i, j] = want[j, i] = v
        assert P1.tobytes() == want.tobytes()
        assert x.tobytes() == (x1 + ekf.matmul(F, dx.reshape((n, 1)))[:, 0]).tobytes()
        np.testing.assert_allclose(P1, F @ P @ F.T + Q, rtol=1e-9, atol=1e-12 * np.abs(P).max())
        x0, _ = ekf.predict(x1, F, P, Q)
        assert x0 is x1


def test_innovation_covariance_is_the_dense_products_to_the_last_bit():
    rng = np.random.default_rng(8)
    for trial in range(200):
        n, m = int(rng.integers(1, 20)), int(rng.choice([1, 3, 6]))
        L = rng.normal(size=(n, n))
        P = L @ L.T
        H = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.7)
        R = rng.normal(size=(m, m)) if trial % 2 else np.diag(rng.uniform(0.1, 1.0, m))
        z, hx = rng.normal(size=m), rng.normal(size=m)
        y, S, nis, HP = ekf.innovation(z, hx, H, P, R)
        want = ekf.symmetrize(ekf._times_transpose(ekf.matmul(H, P), H) + R)
        assert S.tobytes() == want.tobytes()
        assert HP.tobytes() == ekf.matmul(H, P).tobytes()
        assert y.tobytes() == (z - hx).tobytes()


def test_rejections_are_counted_by_reason(params):
    ev = self_flight(params, duration=0.5, seed=1)
    irus = [e for e in ev if isinstance(e, IruSample)]
    est = Estimator(params)
    for e in ev[:20]:
        est.process(e)
    last = est.last_stamp
    assert est.process(IruSample(last, (0.0,) * 3, (0.0,) * 3)) is None          # duplicate
    assert est.process(IruSample(last - 0.005, (0.0,) * 3, (0.0,) * 3)) is None  # older
    assert est.process(IruSample(last + 0.01, (np.nan, 0, 0), (0.0,) * 3)) is None
    est.process(ValveCommand(last, (('acs9', 1.0), ('dvt1', 7.0), ('acs1', np.inf))))
    assert est.stats.rejected == {'duplicate': 1, 'out_of_order': 1, 'non_finite': 1}
    assert est.stats.valve_rejected == {'unknown_name': 1, 'out_of_range': 1,
                                        'non_finite': 1}
    assert len(irus) > 20


def test_gap_is_coasted_and_clock_jump_resets(params):
    ev = self_flight(params, duration=2.0, seed=1)
    irus = [e for e in ev if isinstance(e, IruSample)]
    t_cut = irus[60].t
    gapped = [e for e in ev if not (isinstance(e, IruSample) and t_cut < e.t < t_cut + 0.2)]
    est, recs = _run(params, gapped)
    assert len(recs) == sum(isinstance(e, IruSample) for e in gapped) < len(irus) - 15
    k = next(i for i, r in enumerate(recs) if r.stamp > t_cut)
    # the covariance of the rates grows honestly across the 200-ms gap: the first
    # sample after it is predicted with a much wider innovation covariance
    assert recs[k].S[1, 1] > 3 * recs[k - 1].S[1, 1]
    assert recs[k].P[1, 1] > recs[k - 1].P[1, 1]
    assert all(np.linalg.eigvalsh(r.P).min() > 0 for r in recs)
    # a clock jump back by more than max_gap restarts the filter
    est.process(IruSample(irus[0].t, irus[0].rate, irus[0].accel))
    assert est.stats.resets[-1][1] == 'clock_jump'


def test_timing_mismatch_freezes_and_is_counted(params):
    ev = self_flight(params, duration=2.0, seed=5, jitter=0.008)
    est, recs = _run(params, ev)
    frozen = [r for r in recs if r.mode == 'frozen']
    assert frozen, 'an 8-ms divert timing jitter must trip the adaptive switching'
    assert all(r.mismatch > r.switch_bound for r in frozen)
    assert len(est.stats.switches) >= 2 * len(
        [1 for a, b in zip(recs, recs[1:]) if a.mode != 'frozen' and b.mode == 'frozen'])
    for k, r in enumerate(recs[1:], 1):
        if r.mode == 'frozen':
            np.testing.assert_array_equal(r.x[3:], recs[k - 1].x[3:])
            assert r.nis_dof == 3
    off = _with_filter(params, adaptive_switching=False)
    est_off, recs_off = _run(off, ev)
    assert not est_off.stats.switches and all(r.mode != 'frozen' for r in recs_off)


def test_gate_rejects_a_spike_and_recovers_from_a_lost_filter(params):
    ev = self_flight(params, duration=2.0, seed=1, noise=True)
    irus = [i for i, e in enumerate(ev) if isinstance(e, IruSample)]
    spiked = list(ev)
    k = irus[100]
    e = spiked[k]
    spiked[k] = IruSample(e.t, (e.rate[0] + 0.5, e.rate[1], e.rate[2]), e.accel)
    clean_est, clean = _run(params, ev)
    est, recs = _run(params, spiked)
    assert est.stats.rejected['gated'] == 1
    np.testing.assert_allclose(recs[-1].x[3:7], clean[-1].x[3:7], rtol=0.02)
    # a sustained offset the gate keeps rejecting (a lost filter): after gate_reset_count
    # gated samples the rates restart from the measurement and the filter re-acquires
    shifted = [IruSample(x.t, (x.rate[0] + 5.0, x.rate[1], x.rate[2]), x.accel)
               if isinstance(x, IruSample) and x.t > e.t else x for x in ev]
    est2, recs2 = _run(params, shifted)
    assert any(reason == 'gated_run' for _, reason in est2.stats.resets)
    assert recs2[-1].x[0] == pytest.approx(5.0 + clean[-1].x[0], abs=0.05)


def test_isp_calibration_brings_the_mass_to_mass_final():
    """Offline Isp calibration: both Isp scaled so the integrated mass ends at mass_final."""
    from kew_estimator.core.estimator import isp_scale_from_commands
    from kew_estimator.core.events import IruSample, ValveCommand
    from kew_estimator.sim.flight import SimOptions, simulate
    from helpers import sim_events

    nominal = load_params(CONFIG)
    veh = nominal.vehicle
    flown = replace(nominal, vehicle=replace(veh, isp_divert=0.9 * veh.isp_divert,
                                             isp_acs=0.9 * veh.isp_acs))
    res = simulate(flown, SimOptions.for_case('1', duration=3.0, seed=2))
    events = sim_events(res)
    params = replace(nominal, vehicle=replace(nominal.vehicle, mass_final=res.final_mass))
    stamps = [e.t for e in events if isinstance(e, IruSample)]
    off, T = params.estimate_time_offset, params.iru.sample_period
    scale = isp_scale_from_commands(params, [e for e in events if isinstance(e, ValveCommand)],
                                    stamps[0] - T - off, stamps[-1] - off)
    assert scale == pytest.approx(0.9, rel=2e-3)
    masses = []
    for s in (1.0, scale):
        est = Estimator(params, isp_scale=s)
        for e in events:
            est.process(e)
        masses.append(est.mass)
    used = params.vehicle.mass_initial - res.final_mass
    assert abs(masses[0] - res.final_mass) > 0.08 * used        # nominal Isp: 10 % off
    assert masses[1] == pytest.approx(res.final_mass, abs=2e-3 * used)


def test_sparse_sandwich_is_the_dense_product_to_the_last_bit():
    """A P A^T skips A's zeros; the sums keep the dense order, so nothing changes."""
    rng = np.random.default_rng(5)
    for n, k in ((18, 18), (7, 7), (6, 18), (18, 6)):
        A = rng.normal(size=(n, k)) * (rng.random((n, k)) < 0.3)
        A[: n // 2] = np.eye(n, k)[: n // 2] * rng.normal(size=(n // 2, 1))
        L = rng.normal(size=(k, k))
        P = L @ L.T
        AP = np.zeros((n, k))
        for i in range(n):
            for p in range(k):
                for j in range(k):
                    AP[i, j] += A[i, p] * P[p, j]
        dense = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for p in range(k):
                    acc += AP[i, p] * A[j, p]
                dense[i, j] = acc
        out = ekf.sandwich(A, P)
        assert np.array_equal(out, np.triu(dense) + np.triu(dense, 1).T)
        assert np.allclose(out, A @ P @ A.T, rtol=1e-12, atol=1e-12 * np.abs(P).max())
