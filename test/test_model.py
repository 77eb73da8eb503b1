# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Model functions: the fast interval path against the ICD equations integrated finely."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kew_estimator.core.ekf import vecmat
from kew_estimator.core.model import cross, force_impulse, forces_moments, Geometry, interval_model
from kew_estimator.core.model import IntervalInputs, rate_derivative, specific_force
from kew_estimator.core.model import thrust_matrices

GEO = Geometry(0.2, 0.8, np.pi / 4, 0.2)


def test_thrust_matrices_reproduce_forces_moments():
    rng = np.random.default_rng(3)
    tm = thrust_matrices(GEO)
    for _ in range(20):
        a, d = rng.uniform(0, 40, 4), rng.uniform(0, 1600, 4)
        cg, mis = rng.normal(0, 0.01, 3), rng.normal(0, 0.02, 8)
        f, m = forces_moments(a, d, cg[0], cg[1], cg[2], mis, GEO)
        u = np.concatenate([a, d])
        fm = u @ tm.C0 + mis @ (d @ tm.C1).reshape(8, 6)
        np.testing.assert_allclose(fm[:3], f, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(fm[3:] + cross(fm[:3], cg), m, rtol=1e-12, atol=1e-9)


def test_seed_first_order_effects_of_dtheta1():
    # the seed's Delta-equations for divert 1 alone
    d = np.array([1557.0, 0, 0, 0])
    mis = np.zeros(8)
    mis[0], mis[1] = 0.01, 0.02
    f, m = forces_moments(np.zeros(4), d, 0.005, 0.003, 0.0, mis, GEO)
    assert f[0] == pytest.approx(-d[0] * 0.01)
    assert f[1] == pytest.approx(d[0] * 0.02)
    assert m[1] == pytest.approx(0.005 * -d[0] - 0.2 * d[0] * 0.01)


@pytest.mark.slow
@pytest.mark.parametrize('rate, tol', [(0.05, 1e-6), (0.3, 1e-5)])
def test_interval_model_matches_fine_integration(rate, tol):
    """
    Thrust profiles inside one interval, rates with gyroscopic coupling.

    The gyroscopic term is integrated by the trapezoidal rule: its error grows with the
    rates and with their change inside the interval: here a 5-ms roll pulse changes p
    by 0.03 rad/s, giving ~6e-7 rad/s at hover rates (0.05 rad/s), ~5e-6 at 0.3 rad/s,
    against a gyro noise of 5e-4 rad/s.
    """
    rng = np.random.default_rng(7)
    T, mass = 0.01, 98.0
    inertia = np.array([2.5, 20.0, 20.5])
    r_iru = np.array([0.3, 0.0, 0.05])
    cg = np.array([0.005, 0.003, 0.001])
    mis = rng.normal(0, 0.01, 8)
    w0 = rate * np.array([1.0, -0.7, 0.8])

    def thrust(t):
        on = (t > 0.0032) & (t < 0.0081)
        return np.concatenate([35.6 * on * np.ones(4) * [1, 0, 1, 0],
                               1557 * (0.5 + 0.5 * np.sin(300 * t)) * np.array([1, 0, 0, 0.2])])

    def rhs(t, w):
        u = thrust(t)
        _, m = forces_moments(u[:4], u[4:], *cg, mis, GEO)
        return rate_derivative(w, m, inertia)

    # integrate piecewise so the reference never steps across the ACS discontinuities
    on_a, on_b = 0.0032, 0.0081
    tt = np.linspace(0, T, 20001)
    w = np.empty((tt.size, 3))
    w_start = w0
    for lo, hi in ((0.0, on_a), (on_a, on_b), (on_b, T)):
        piece = solve_ivp(rhs, (lo, hi), w_start, max_step=1e-5, rtol=1e-12, atol=1e-14,
                          dense_output=True)
        sel = (tt >= lo) & (tt <= hi)
        w[sel] = piece.sol(tt[sel]).T
        w_start = piece.y[:, -1]
    u = np.array([thrust(t) for t in tt])
    j0 = np.trapezoid(u, tt, axis=0)
    j1 = np.trapezoid((T - tt)[:, None] * u, tt, axis=0)
    # the ACS pulse is a step: integrate it exactly, the quadrature would be off by h/2
    j0[:4] = 35.6 * (on_b - on_a) * np.array([1, 0, 1, 0])
    j1[:4] = 35.6 * 0.5 * ((T - on_a) ** 2 - (T - on_b) ** 2) * np.array([1, 0, 1, 0])
    inp = IntervalInputs(T, np.array([j0, j1]), mass, inertia)
    z = np.concatenate([w0, cg, mis])[None]
    tm = thrust_matrices(GEO)
    w1, wm, fmean, _ = interval_model(z, inp.u, inp.dt, inp.mass, inp.inertia, r_iru, tm.C0,
                                      tm.C1)
    wdot = np.array([rhs(t, wi) for t, wi in zip(tt, w)])
    forces = np.array([forces_moments(ui[:4], ui[4:], *cg, mis, GEO)[0] for ui in u])
    # specific force: the step in the ACS force integrates exactly through j0 instead
    f_rest = specific_force(forces * 0.0, mass, wdot, w, r_iru - cg)
    f_total, _ = forces_moments(j0[:4], j0[4:], *cg, mis, GEO)
    f_true = np.trapezoid(f_rest, tt, axis=0) / T + f_total / (mass * T)
    np.testing.assert_allclose(w1[0], w_start, atol=tol)
    np.testing.assert_allclose(wm[0], np.trapezoid(w, tt, axis=0) / T, atol=tol)
    np.testing.assert_allclose(fmean[0], f_true, atol=max(2e-6, 100 * tol))


@pytest.mark.parametrize('width,rows', [(14, 2), (22, 2), (22, 3)])
def test_force_impulse_is_interval_models_to_the_last_bit(width, rows):
    """The record's force impulse: interval_model's on the embedded row, same bits."""
    tm = thrust_matrices(GEO)
    rng = np.random.default_rng(width + rows)
    for trial in range(200):
        n = int(rng.integers(3, 19))
        embed = np.zeros((n, width))
        for i in range(n):               # each state feeds one row entry, scaled
            embed[i, int(rng.integers(0, width))] = rng.choice([1.0, -1.0, 0.5e-3])
        embed0 = np.zeros(width)
        if width == 22:
            embed0[14:] = 1.0            # thrust-level factors default to nominal
        embed0[int(rng.integers(0, width))] += rng.normal(0, 1e-2)
        x = rng.normal(0, 1e-2, n)
        x[rng.random(n) < 0.3] = 0.0     # misalignments and offsets exactly zero
        u = rng.uniform(0.0, 20.0, (rows, 8)) * (rng.random(8) < 0.6)
        z = (vecmat(x, embed) + embed0)[None]
        want = interval_model(z, u, 0.01, 100.0, np.array([10.0, 20.0, 21.0]),
                              np.array([0.3, 0.0, 0.05]), tm.C0, tm.C1,
                              0.002 if rows == 3 else 0.0)[3][0]
        assert force_impulse(x, embed, embed0, u, tm.C0, tm.C1).tobytes() == want.tobytes()
