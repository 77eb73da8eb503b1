# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The valve model against a fine numerical integration of ICD section 3."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kew_estimator.core.valve import segment_response, Valve, ValveDynamics


def _reference(valve: Valve, dyn: ValveDynamics, t_end: float):
    """Integrate the ODE numerically with u(t) from the valve's own pulse list."""
    wn, z = dyn.natural_frequency, dyn.damping

    def rhs(t, s):
        return [s[1], wn * wn * (valve.delayed_command(t) - s[0]) - 2 * z * wn * s[1]]

    return solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], max_step=1e-5, rtol=1e-10, atol=1e-12,
                     dense_output=True)


@pytest.mark.parametrize('zeta', [0.3, 0.5, 1.0, 2.0])
@pytest.mark.parametrize('seed', [0])
def test_interval_integrals_match_numerical_integration(zeta, seed):
    rng = np.random.default_rng(seed)
    dyn = ValveDynamics(0.008, 0.012, 400.0, zeta)
    valve = Valve(dyn)
    t, state, cmds = 0.0, False, []
    while t < 0.1:
        t += rng.uniform(0.0005, 0.02)
        state = not state
        cmds.append((t, state))
    for tc, s in cmds:
        valve.set_command(tc, s)
    ref_valve = Valve(dyn)
    for tc, s in cmds:
        ref_valve.set_command(tc, s)
    sol = _reference(ref_valve, dyn, 0.12)
    valve.t = 0.0
    for a in np.arange(0.0, 0.11, 0.01):
        b = a + 0.01
        j0, j1, _, yb = valve.advance(b)
        tt = np.linspace(a, b, 4001)
        yy = np.maximum(sol.sol(tt)[0], 0.0)
        assert j0 == pytest.approx(np.trapezoid(yy, tt), abs=2e-8)
        assert j1 == pytest.approx(np.trapezoid((b - tt) * yy, tt), abs=2e-10)
        assert yb == pytest.approx(max(sol.sol(b)[0], 0.0), abs=1e-6)


def test_step_response_overshoot_and_delay():
    dyn = ValveDynamics(0.004, 0.006, 800.0, 0.6)
    valve = Valve(dyn)
    valve.set_command(0.0, True)
    valve.t = 0.0
    assert valve.advance(0.004)[0] == 0.0          # nothing before the on delay
    ys = [valve.advance(0.004 + k * 1e-4)[3] for k in range(1, 200)]
    overshoot = np.exp(-np.pi * 0.6 / np.sqrt(1 - 0.36))
    assert max(ys) == pytest.approx(1.0 + overshoot, rel=1e-3)
    assert ys[-1] == pytest.approx(1.0, abs=1e-3)


def test_overlapping_pulses_are_a_union_and_short_pulses_vanish():
    # off delay longer than on delay: two pulses 1 ms apart overlap when delayed
    dyn = ValveDynamics(0.002, 0.010, 400.0, 0.5)
    v = Valve(dyn)
    v.set_command(0.0, True)
    v.set_command(0.010, False)
    v.set_command(0.011, True)
    v.set_command(0.020, False)
    assert v.delayed_command(0.019) == 1.0          # gap [0.020, 0.013) is empty
    assert v.delayed_command(0.029) == 1.0
    assert v.delayed_command(0.0305) == 0.0
    # on delay longer than off delay: a 1-ms command pulse gives no thrust at all
    dyn2 = ValveDynamics(0.010, 0.002, 400.0, 0.5)
    v2 = Valve(dyn2)
    v2.set_command(0.0, True)
    v2.set_command(0.001, False)
    v2.t = 0.0
    assert v2.advance(0.05)[0] == 0.0


def test_clamp_at_zero_after_shutdown():
    dyn = ValveDynamics(0.0, 0.0, 400.0, 0.2)
    y, v = 1.0, 0.0
    y1, v1, i0, _ = segment_response(y, v, 0.0, 0.05, dyn)
    # the unclamped response integrates to less than the clamped one
    t = np.linspace(0.0, 0.05, 200001)
    wd = 400.0 * np.sqrt(1 - 0.04)
    e = np.exp(-0.2 * 400.0 * t) * (np.cos(wd * t) + 0.2 * 400.0 / wd * np.sin(wd * t))
    assert i0 == pytest.approx(np.trapezoid(np.maximum(e, 0.0), t), rel=1e-6)
    assert i0 > np.trapezoid(e, t) + 1e-5


@pytest.mark.slow
@pytest.mark.parametrize('zeta', [0.3, 0.6, 1.0, 2.0])
@pytest.mark.parametrize('tau', [0.002, 0.0025])
def test_first_order_lag_integrals_match_numerical_integration(zeta, tau):
    """Row 4 of the bank: integral of the IRU-side first-order lag of max(y, 0)."""
    from kew_estimator.core.valve import ValveBank

    rng = np.random.default_rng(7)
    dyn = ValveDynamics(0.004, 0.006, 800.0, zeta)
    bank = ValveBank([dyn, dyn], lag_time_constant=tau)
    ref = Valve(dyn)
    t, state = 0.0, False
    while t < 0.1:
        t += rng.uniform(0.0005, 0.02)
        state = not state
        bank.set_command(0, t, state)
        ref.set_command(t, state)
    wn = dyn.natural_frequency

    def rhs(t, s):
        y, v, lag, _ = s
        return [v, wn * wn * (ref.delayed_command(t) - y) - 2 * zeta * wn * v,
                (max(y, 0.0) - lag) / tau, lag]

    sol = solve_ivp(rhs, (0.0, 0.13), [0.0] * 4, max_step=2e-6, rtol=1e-10, atol=1e-12,
                    dense_output=True)
    assert sol.status == 0, sol.message
    bank.t = 0.0
    for b in np.arange(0.01, 0.12, 0.01):
        out = bank.advance(b)
        want = sol.sol(b)[3] - sol.sol(b - 0.01)[3]
        assert out[4, 0] == pytest.approx(want, abs=1e-8)     # of ~1e-2 s
        assert out[4, 1] == 0.0 and out[0, 1] == 0.0     # never commanded
        assert bank.ell[0] == pytest.approx(sol.sol(b)[2], abs=1e-6)


def test_without_lag_row_four_is_the_impulse():
    from kew_estimator.core.valve import ValveBank

    dyn = ValveDynamics(0.004, 0.006, 800.0, 0.6)
    bank = ValveBank([dyn])
    bank.set_command(0, 0.001, True)
    bank.set_command(0, 0.013, False)
    bank.t = 0.0
    for b in (0.01, 0.02, 0.03):
        out = bank.advance(b)
        assert out[4, 0] == out[0, 0]
