# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
One step of the adaptive EKF over one IRU interval, as named functions.

:func:`filter_step` reads next to the seed paper ("Data Reduction Based on Extended
Kalman Filter" and "Adaptive Estimation") and ICD sections 2-4:

1. :func:`integrate_valves` -- the valve model over ``[t0, t1]``: thrust integrals of
   every thruster, the mass and inertia at mid-interval (ICD 2, 3);
2. :func:`linearise` -- the interval-mean measurement prediction ``h(x)`` and the
   propagated state ``f(x)``, with their Jacobians ``H`` and ``F`` by central
   differences (the seed's numerical linearisation; ICD 4's interval mean);
3. :func:`measurement_noise` -- ``R``: sensor noise, in-interval rate noise, the IRU
   lag and valve-timing allowances, the adapted model error;
4. :func:`switching_test` -- seed modification 3: the divert force the accelerometers
   imply against the valve model's; beyond the bound a timing mismatch is declared;
5. :func:`updatable_states` -- seed modifications 1 and 2: which states the update may
   change (misalignments only while their thruster fires, the c.g. only while a divert
   thruster fires, neither on a mismatch) and the process noise ``Q``;
6. :func:`gated_update` -- the NIS gate and the Joseph-form update. **This is where a
   divert pulse ends for the filter**: a misalignment or c.g. state that may not update
   is *inactive*, and :func:`~kew_estimator.core.ekf.decouple` resets its
   cross-covariances with every other state, before and after the update;
7. :func:`~kew_estimator.core.ekf.predict` -- the prediction to ``t1``;
8. :func:`kinematics` -- attitude, velocity and position for the record.

Then :func:`commit` makes the result the filter's state, :func:`book_sample` keeps the
gating and switching bookkeeping and :func:`write_record` writes the record row laid out
by :class:`~kew_estimator.core.events.RecordLayout`. :func:`step_interval` is that
whole sequence for one interval; the event loop (:mod:`kew_estimator.core.loop`) and the
per-event path of :class:`~kew_estimator.core.estimator.Estimator` both call it.

The functions take a few named structures: :class:`Model` (the vehicle and the state
layout, constant), :class:`Tuning` (the filter tuning of this step),
:class:`FilterState` (the estimator's state, changed in place), the valve bank's
:class:`~kew_estimator.core.valve.BankArrays`, :class:`Work` (scratch arrays) and
:class:`Output` (records, log, counters). They compile with numba as written
(:mod:`kew_estimator.core._jit`) and run as plain Python without it.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from kew_estimator.core import ekf
from kew_estimator.core._jit import jit
from kew_estimator.core.layout import KIND_CG, KIND_FACTOR, KIND_FLEX
from kew_estimator.core.layout import KIND_FLEX_CONSIDERED, KIND_MIS, KIND_RATE
from kew_estimator.core.layout import DIVERT_AXES, MODE_ACTIVE, MODE_FROZEN, MODE_OFF
from kew_estimator.core.layout import RecordColumns
from kew_estimator.core.model import euler_321_rates_of, force_impulse, inertial_to_body
from kew_estimator.core.model import state_model
from kew_estimator.core.valve import advance_bank, BankArrays

# scalars of FilterState.st: filter time, last stamp used (NaN: none yet), mass, finite
# flag, mismatch declared, gated run, gate pause, log entries pending, then the estimate
# time of the records written since the last drain, per mode (ST_MODE_TIME + mode code)
(ST_T, ST_LAST, ST_MASS, ST_FINITE, ST_FROZEN, ST_GATED_RUN, ST_PAUSE, ST_NLOG,
 ST_MODE_TIME) = range(9)
ST_SIZE = ST_MODE_TIME + 3
# counters of Output.counts: rejected IRU samples, dropped valve entries, others
(N_NON_FINITE, N_DUPLICATE, N_OUT_OF_ORDER, N_OVERLAP, N_GATED, N_V_UNKNOWN, N_V_NON_FINITE,
 N_V_RANGE, N_V_LATE, N_COV_IGNORED, N_VALVE_MESSAGES) = range(11)
N_SIZE = 11
# codes of Output.log entries (estimate time, code)
LOG_FREEZE, LOG_RESUME, LOG_GATED_RUN = 1.0, 2.0, 3.0


class Model(NamedTuple):
    """
    The vehicle, the valves' thrust and the state layout, as one step needs them.

    Attributes
    ----------
    f_ss : ndarray, shape (8,)
        Steady thrust of acs1..acs4, dvt1..dvt4, N.
    mdot : ndarray, shape (8,)
        Propellant mass per thrust impulse of each valve, kg / (N s).
    inertia0, k_inertia : ndarray, shape (3,)
        Initial principal inertia (kg m^2) and its slope against mass (m^2).
    mass_initial : float
        kg.
    r_iru : ndarray, shape (3,)
        IRU position from the nominal c.g., m.
    C0, C1 : ndarray
        :class:`~kew_estimator.core.model.ThrustMatrices` of the geometry.
    embed, embed0 : ndarray
        Map of a state to the model's input row (``x @ embed + embed0``).
    scale : ndarray, shape (n,)
        Smallest magnitude of each state for the central-difference steps.
    kind, sdiv, svalve : ndarray of int64, shape (n,)
        Per state: ``KIND_*``, divert number (misalignments) or measurement row
        (deflections), valve index (factors, deflections).
    nl : int
        The states before the linear structural-deflection states (differenced).
    tau_lag : float
        First-order IRU lag time constant, s (0: the pure-delay model).
    rate_sigma : float
        Prior 1-sigma of restarted rates, rad/s.
    gate_reset : int
        Consecutive gated samples that restart the rates.
    """

    f_ss: np.ndarray
    mdot: np.ndarray
    inertia0: np.ndarray
    k_inertia: np.ndarray
    mass_initial: float
    r_iru: np.ndarray
    C0: np.ndarray
    C1: np.ndarray
    embed: np.ndarray
    embed0: np.ndarray
    scale: np.ndarray
    kind: np.ndarray
    sdiv: np.ndarray
    svalve: np.ndarray
    nl: int
    tau_lag: float
    rate_sigma: float
    gate_reset: int


class Tuning(NamedTuple):
    """
    The filter tuning of one step (``filter`` parameters, derived).

    Process noises are square roots of spectral densities; ``gate`` 0 disables the NIS
    gate and -1 rejects every update (a coasting step's predict-only branch); ``hold``
    holds the c.g. and misalignment states (the operator's switch: the rates go on).
    """

    rate_q: float
    cg_q: float
    cg_q_off: float
    mis_q: float
    k_q: float
    flex_q: float
    tau: float
    lag: float
    sigma_t: float
    frac: float
    bound: float
    gate: float
    adaptive: bool
    freeze_cg: bool
    freeze_mis: bool
    adapt_alpha: float
    gravity: float
    rate_only: bool
    jstep: float
    hold: bool = False


class FilterState(NamedTuple):
    """
    The estimator's state, changed in place by every step.

    Attributes
    ----------
    st : ndarray, shape (ST_SIZE,)
        Scalars (``ST_*``).
    x : ndarray, shape (n,)
        State estimate at the filter time.
    P : ndarray, shape (n, n)
        Its covariance.
    lag_prev : ndarray, shape (6,)
        The previous sample's IRU-lag allowance (carried into this one's R).
    extra : ndarray, shape (6,)
        Adapted variance of unmodelled measurement error per row.
    att, vel, pos : ndarray, shape (3,)
        Euler angles (rad), inertial velocity (m/s) and position (m), for the record.
    """

    st: np.ndarray
    x: np.ndarray
    P: np.ndarray
    lag_prev: np.ndarray
    extra: np.ndarray
    att: np.ndarray
    vel: np.ndarray
    pos: np.ndarray


class Work(NamedTuple):
    """Scratch arrays of a step, made once per estimator (each step writes what it reads)."""

    ell0: np.ndarray
    dflex: np.ndarray
    steps: np.ndarray
    xp: np.ndarray
    F: np.ndarray
    H: np.ndarray
    hx: np.ndarray
    R: np.ndarray
    residual: np.ndarray
    thrusting: np.ndarray
    active: np.ndarray
    inactive: np.ndarray
    held: np.ndarray
    Q: np.ndarray
    S_full: np.ndarray


class Output(NamedTuple):
    """
    Where steps put what they produce besides the state.

    Attributes
    ----------
    rows : ndarray, shape (cap, width)
        Record rows (:class:`~kew_estimator.core.layout.RecordLayout`).
    log : ndarray, shape (m, 2)
        Switching and gated-run events: estimate time, ``LOG_*`` code.
    counts : ndarray of int64, shape (N_SIZE,)
        Counters (``N_*``).
    progress : ndarray of int64, shape (2,)
        Next event and rows written, kept current for a caller that meets an exception.
    hist : ndarray
        Empty, or room for one transition for the smoother (:func:`write_history`).
    """

    rows: np.ndarray
    log: np.ndarray
    counts: np.ndarray
    progress: np.ndarray
    hist: np.ndarray


class Inputs(NamedTuple):
    """What the valve and mass models give one interval (state independent)."""

    dt: float
    u: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    dm: float
    mass: float
    inertia: np.ndarray


class Prediction(NamedTuple):
    """The linearised process and measurement model of one interval."""

    xp: np.ndarray
    F: np.ndarray
    hx: np.ndarray
    H: np.ndarray


class Switching(NamedTuple):
    """The adaptive switching test of one interval (seed modification 3)."""

    frozen: bool
    mismatch: float
    div_pred: np.ndarray
    residual: np.ndarray


class Update(NamedTuple):
    """The measurement update of one interval."""

    x0: np.ndarray
    P0: np.ndarray
    nis: float
    rows: int
    gated: bool


class StepResult(NamedTuple):
    """Everything one step gives besides the new state (for the record and the smoother)."""

    inputs: Inputs
    pred: Prediction
    sw: Switching
    upd: Update
    x1: np.ndarray
    P1: np.ndarray
    mass1: float
    param_on: bool


def make_work(n: int) -> Work:
    """
    Return the scratch arrays of a step with ``n`` states.

    Parameters
    ----------
    n : int
        Number of states.

    Returns
    -------
    Work
    """
    nv = 8
    return Work(np.empty(nv), np.empty(nv), np.empty(n), np.empty(n), np.zeros((n, n)),
                np.zeros((6, n)), np.empty(6), np.empty((6, 6)), np.empty(3),
                np.empty(nv, dtype=np.bool_), np.empty(n, dtype=np.bool_),
                np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_), np.zeros((n, n)),
                np.empty((6, 6)))


# --------------------------------------------------------------------- 1. valves
@jit
def integrate_valves(model: Model, bank: BankArrays, work: Work, mass: float, t0: float,
                     t1: float) -> Inputs:
    """
    Integrate the valve model over ``[t0, t1]``: thrust integrals, mass and inertia.

    Returns the thrust integrals ``u`` (rows 0, 1 and, with a first-order IRU lag, the
    lagged impulses of row 2; N s, N s^2), the thrust at both ends (N), the mass change
    (kg) and the mass (kg) and inertia (kg m^2) at the middle of the interval. Also
    leaves in ``work.dflex`` each valve's change of thrust fraction across the interval
    as the IRU sees it, per second (the structural-deflection regressor).
    """
    ell = bank.ell
    for i in range(ell.size):
        work.ell0[i] = ell[i]
    lagged = model.tau_lag > 0.0
    advance_bank(bank, t0, t1, model.tau_lag)
    out, f_ss = bank.out, model.f_ss
    dt = t1 - t0
    nv = f_ss.size
    u = np.empty((3 if lagged else 2, nv))
    y0 = np.empty(nv)
    y1 = np.empty(nv)
    dm = 0.0
    for i in range(nv):
        u[0, i] = out[0, i] * f_ss[i]
        u[1, i] = out[1, i] * f_ss[i]
        if lagged:
            u[2, i] = out[4, i] * f_ss[i]
        y0[i] = out[2, i] * f_ss[i]
        y1[i] = out[3, i] * f_ss[i]
        dm -= u[0, i] * model.mdot[i]
    m_mid = mass + 0.5 * dm
    inertia = model.inertia0 + model.k_inertia * (m_mid - model.mass_initial)
    for i in range(ell.size):
        work.dflex[i] = (ell[i] - work.ell0[i] if lagged else out[3, i] - out[2, i]) / dt
    return Inputs(dt, u, y0, y1, dm, m_mid, inertia)


# ------------------------------------------------------------ 2. linearisation
@jit
def linearise(model: Model, tun: Tuning, x: np.ndarray, inp: Inputs, work: Work
              ) -> Prediction:
    """
    Predict ``f(x)`` and the interval means ``h(x)`` with Jacobians by central differences.

    The half-steps are ``jacobian_step * max(|x_i|, scale_i)``. The structural-deflection
    states come last and are linear: they are not differenced; a deflection state ``s``
    of valve ``j`` adds ``s * dflex[j]`` to its measurement row.
    """
    n, nl = x.size, model.nl
    steps = work.steps
    for i in range(nl):
        steps[i] = tun.jstep * max(abs(x[i]), model.scale[i])
    xl = np.ascontiguousarray(x[:nl])
    out = state_model(ekf.perturbation_batch(xl, steps[:nl]),
                      np.ascontiguousarray(model.embed[:nl]), model.embed0, inp.u, inp.dt,
                      inp.mass, inp.inertia, model.r_iru, model.C0, model.C1, model.tau_lag)
    f0, J = ekf.difference_quotient(out, steps[:nl])
    if nl == n:
        return Prediction(f0[:n], np.ascontiguousarray(J[:n]), f0[n:],
                          np.ascontiguousarray(J[n:]))
    xp, F, H, hx = work.xp, work.F, work.H, work.hx
    for i in range(n):
        xp[i] = f0[i] if i < nl else x[i]
    for i in range(nl):
        for j in range(nl):
            F[i, j] = J[i, j]
    for i in range(nl, n):
        F[i, i] = 1.0
    for r in range(6):
        hx[r] = f0[nl + r]
        for j in range(nl):
            H[r, j] = J[nl + r, j]
    for i in range(nl, n):
        g = work.dflex[model.svalve[i]]
        H[model.sdiv[i], i] = g
        hx[model.sdiv[i]] += x[i] * g
    return Prediction(xp, F, hx, H)


# ------------------------------------------------------------ 3. measurement noise
@jit
def measurement_noise(model: Model, tun: Tuning, fs: FilterState, inp: Inputs,
                      base: np.ndarray, work: Work) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the known measurement noise (for covariance matching) and fill ``work.R``.

    ``R = known + extra`` (diagonal): sensor variances ``base``, the rate noise inside
    the interval, and the allowances for the IRU lag not being a pure delay and for the
    valve timing (:func:`lag_allowance`), this sample's and the previous one's.

    Returns
    -------
    R_known : ndarray, shape (6, 6)
    lag : ndarray, shape (6,)
        This sample's allowance, carried into the next sample.
    """
    lag = lag_allowance(model, tun, inp)
    rate_var = tun.rate_q ** 2 * inp.dt / 3.0
    R_known = np.zeros((6, 6))
    for i in range(6):
        R_known[i, i] = base[i] + lag[i] + fs.lag_prev[i] + (rate_var if i < 3 else 0.0)
    for i in range(6):
        for j in range(6):
            work.R[i, j] = R_known[i, j]
        work.R[i, i] += fs.extra[i]
    return R_known, lag


@jit
def lag_allowance(model: Model, tun: Tuning, inp: Inputs) -> np.ndarray:
    """
    Measurement variance allowed at thrust steps for the IRU lag and the valve timing.

    A real (e.g. first-order) lag of the delay ``tau`` gives interval means off by
    ~(tau/T) of any step of the specific force inside the interval and ~(tau^2/T) of
    any step of the angular acceleration, the remainder showing in the next sample;
    ``tun.lag`` scales that allowance. A valve edge off its predicted time by
    ``sigma_t`` (1-sigma, s) moves the interval mean of the specific force by
    ``step * sigma_t / T`` and that of the rate by about ``step * sigma_t / 2``.
    """
    dfm = ekf.vecmat(inp.y1 - inp.y0, model.C0)     # step of [F, M0] across the interval
    inertia, mass, dt, r_iru = inp.inertia, inp.mass, inp.dt, model.r_iru
    wx, wy, wz = dfm[3] / inertia[0], dfm[4] / inertia[1], dfm[5] / inertia[2]
    fx = dfm[0] / mass + (wy * r_iru[2] - wz * r_iru[1])
    fy = dfm[1] / mass + (wz * r_iru[0] - wx * r_iru[2])
    fz = dfm[2] / mass + (wx * r_iru[1] - wy * r_iru[0])
    lag = np.zeros(6)
    if tun.lag > 0.0:
        ka, kg = tun.lag * tun.tau / dt, tun.lag * tun.tau * tun.tau / dt
        lag[0], lag[1], lag[2] = (kg * wx) ** 2, (kg * wy) ** 2, (kg * wz) ** 2
        lag[3], lag[4], lag[5] = (ka * fx) ** 2, (ka * fy) ** 2, (ka * fz) ** 2
    if tun.sigma_t > 0.0:
        ka, kg = tun.sigma_t / dt, 0.5 * tun.sigma_t
        lag[0] += (kg * wx) ** 2
        lag[1] += (kg * wy) ** 2
        lag[2] += (kg * wz) ** 2
        lag[3] += (ka * fx) ** 2
        lag[4] += (ka * fy) ** 2
        lag[5] += (ka * fz) ** 2
    return lag


# ------------------------------------------------------ 4. adaptive switching
@jit
def switching_test(tun: Tuning, inp: Inputs, pred: Prediction, z: np.ndarray,
                   work: Work) -> Switching:
    """
    Seed modification 3: compare the accelerometer-implied divert force with the model's.

    The force the accelerometers imply beyond the model's prediction,
    ``m (z_f - h_f(x))``, is the residual; a timing mismatch is declared when its norm
    exceeds ``tun.bound`` (with adaptive switching on).
    """
    div_pred = ekf.vecmat(inp.u[0, 4:], DIVERT_AXES)
    residual = work.residual
    ss = 0.0
    for i in range(3):
        residual[i] = inp.mass * (z[3 + i] - pred.hx[3 + i])
        div_pred[i] = div_pred[i] / inp.dt
        ss += residual[i] * residual[i]
    mismatch = np.sqrt(ss)
    return Switching(tun.adaptive and mismatch > tun.bound, mismatch, div_pred, residual)


# ---------------------------------------------- 5. which states may update
@jit
def updatable_states(model: Model, tun: Tuning, inp: Inputs, frozen: bool,
                     work: Work) -> None:
    """
    Seed modifications 1 and 2: fill ``work.active``, ``work.inactive`` and ``work.Q``.

    A thruster *produces thrust* on the interval when its mean thrust exceeds
    ``thrust_on_fraction`` of its steady thrust. Misalignments update only while their
    thruster does, the c.g. only while any divert thruster does (with the reduced c.g.
    process noise otherwise), neither on a timing mismatch; estimated thrust-level
    factors only while their thruster fires (divert ones also held on a mismatch);
    considered states never; with ``tun.hold`` neither c.g. nor misalignments.
    ``inactive`` marks the held c.g., misalignment and factor states, whose
    cross-covariances are reset (:func:`gated_update`).
    """
    thrusting, active, inactive = work.thrusting, work.active, work.inactive
    for i in range(thrusting.size):
        thrusting[i] = inp.u[0, i] > tun.frac * model.f_ss[i] * inp.dt
    any_divert = thrusting[4] or thrusting[5] or thrusting[6] or thrusting[7]
    held = frozen or tun.hold
    for i in range(model.kind.size):
        kd = model.kind[i]
        if kd == KIND_RATE:
            active[i] = True
            qi = tun.rate_q ** 2
        elif kd == KIND_CG:
            cg_on = any_divert or not tun.freeze_cg
            active[i] = cg_on and not held
            qi = (tun.cg_q if cg_on else tun.cg_q_off) ** 2
        elif kd == KIND_MIS:
            active[i] = (thrusting[3 + model.sdiv[i]] or not tun.freeze_mis) and not held
            qi = tun.mis_q ** 2
        elif kd == KIND_FACTOR:
            sv = model.svalve[i]
            active[i] = thrusting[sv] and not (frozen and sv >= 4)
            qi = tun.k_q ** 2
        elif kd == KIND_FLEX:
            active[i] = not frozen
            qi = tun.flex_q ** 2
        elif kd == KIND_FLEX_CONSIDERED:
            active[i] = False
            qi = 0.0
        else:                                   # KIND_CONSIDERED
            active[i] = False
            qi = tun.k_q ** 2
        inactive[i] = not active[i] and (kd == KIND_CG or kd == KIND_MIS or kd == KIND_FACTOR)
        work.Q[i, i] = qi * inp.dt


# ------------------------------------------------------ 6. gated Joseph update
@jit
def gated_update(tun: Tuning, fs: FilterState, pred: Prediction, frozen: bool,
                 z: np.ndarray, R_known: np.ndarray, work: Work) -> Update:
    """
    Gate the sample by its NIS and update the interval's start state (Joseph form).

    The inactive states are decoupled (their cross-covariances reset to zero: a
    block-diagonal part of a PSD matrix stays PSD) before the update and after it, and
    held by it (zero gain rows, Schmidt-Kalman). On a timing mismatch, or in rate-only
    mode, only the gyro rows are used. A sample whose NIS exceeds the gate leaves the
    state as it is (``gated``); one that passes may adapt the model-error variances
    (covariance matching, when ``noise_adaptation_time`` is set).
    """
    P0 = ekf.decouple(fs.P, work.inactive)
    m = 3 if frozen or tun.rate_only else 6
    Hr = pred.H if m == 6 else np.ascontiguousarray(pred.H[:m])
    Rr = work.R if m == 6 else np.ascontiguousarray(work.R[:m, :m])
    innov, S, nis, HP = ekf.innovation(z[:m], pred.hx[:m], Hr, P0, Rr)
    work.S_full[:, :] = np.nan
    work.S_full[:m, :m] = S
    if tun.gate != 0.0 and nis > tun.gate:
        return Update(fs.x.copy(), P0, nis, m, True)
    if tun.adapt_alpha > 0.0:
        adapt_model_error(fs.extra, innov, S, R_known, m, tun.adapt_alpha)
    for i in range(fs.x.size):
        work.held[i] = not work.active[i]
    x0, P0u, _ = ekf.joseph_update(fs.x, P0, innov, Hr, Rr, S, work.held, HP)
    return Update(x0, ekf.decouple(P0u, work.inactive), nis, m, False)


@jit
def adapt_model_error(extra: np.ndarray, y: np.ndarray, S: np.ndarray, R_known: np.ndarray,
                      rows: int, alpha: float) -> None:
    """Exponentially weighted covariance matching of the unexplained variance, in place."""
    for i in range(rows):
        sample = y[i] * y[i] - (S[i, i] - extra[i])
        v = (1.0 - alpha) * extra[i] + alpha * sample
        extra[i] = min(max(v, 0.0), 1e4 * R_known[i, i] + 1e-12)


# ------------------------------------------------------------ the whole step
@jit
def filter_step(model: Model, tun: Tuning, fs: FilterState, bank: BankArrays, work: Work,
                t0: float, t1: float, z: np.ndarray, base: np.ndarray
                ) -> tuple[StepResult, np.ndarray, np.ndarray]:
    """
    Run steps 1 to 7 over ``[t0, t1]`` with the interval measurement ``z``.

    The filter's state is not changed (:func:`commit` does that).

    Returns
    -------
    result : StepResult
    lag : ndarray, shape (6,)
        This sample's lag allowance (:func:`measurement_noise`).
    f_imp : ndarray, shape (3,)
        Force impulse over the interval at the new state, N s (for the kinematics).
    """
    inp = integrate_valves(model, bank, work, fs.st[ST_MASS], t0, t1)
    pred = linearise(model, tun, fs.x, inp, work)
    R_known, lag = measurement_noise(model, tun, fs, inp, base, work)
    sw = switching_test(tun, inp, pred, z, work)
    updatable_states(model, tun, inp, sw.frozen, work)
    upd = gated_update(tun, fs, pred, sw.frozen, z, R_known, work)
    if upd.gated:
        x1, P1 = ekf.predict(pred.xp, pred.F, upd.P0, work.Q, None)
    else:
        x1, P1 = ekf.predict(pred.xp, pred.F, upd.P0, work.Q, upd.x0 - fs.x)
    param_on = False
    for i in range(model.kind.size):
        if work.active[i] and (model.kind[i] == KIND_CG or model.kind[i] == KIND_MIS):
            param_on = True
    f_imp = force_impulse(x1, model.embed, model.embed0, inp.u, model.C0, model.C1)
    res = StepResult(inp, pred, sw, upd, x1, P1, fs.st[ST_MASS] + inp.dm, param_on)
    return res, lag, f_imp


# ------------------------------------------------------------ 8. kinematics
@jit
def kinematics(fs: FilterState, w0: np.ndarray, w1: np.ndarray, f_imp: np.ndarray,
               mass: float, dt: float, gravity: float) -> None:
    """
    One midpoint step of Euler angles (3-2-1), inertial velocity and position, in place.

    As the array expressions ``w = (w0 + w1) / 2``, ``mid = att + dt/2
    euler_321_rates(att, w)``, ``att1 = att + dt euler_321_rates(mid, w)``,
    ``dv = f_imp T(mid) / mass + [0, 0, g dt]``, ``pos1 = pos + (vel + dv/2) dt``.
    """
    att, vel, pos = fs.att, fs.vel, fs.pos
    wx, wy, wz = 0.5 * (w0[0] + w1[0]), 0.5 * (w0[1] + w1[1]), 0.5 * (w0[2] + w1[2])
    e0, e1, e2 = euler_321_rates_of(att[0], att[1], wx, wy, wz)
    h = 0.5 * dt
    m0, m1, m2 = att[0] + h * e0, att[1] + h * e1, att[2] + h * e2
    e0, e1, e2 = euler_321_rates_of(m0, m1, wx, wy, wz)
    fT = ekf.vecmat(f_imp, inertial_to_body(m0, m1, m2))
    att[0], att[1], att[2] = att[0] + dt * e0, att[1] + dt * e1, att[2] + dt * e2
    for j in range(3):
        dv = fT[j] / mass
        if j == 2:
            dv += gravity * dt
        pos[j] = pos[j] + (vel[j] + 0.5 * dv) * dt
        vel[j] = vel[j] + dv


# ------------------------------------------------------------ state and record
@jit
def commit(fs: FilterState, res: StepResult, lag: np.ndarray, bank: BankArrays,
           t1: float) -> None:
    """Make a step's result the filter's state at ``t1`` (x, P, lag, mass, times)."""
    for i in range(fs.x.size):
        fs.x[i] = res.x1[i]
        for j in range(fs.x.size):
            fs.P[i, j] = res.P1[i, j]
    for i in range(6):
        fs.lag_prev[i] = lag[i]
    fs.st[ST_MASS] = res.mass1
    fs.st[ST_FINITE] = 1.0 if np.isfinite(np.sum(res.x1) + np.sum(res.P1)) else 0.0
    bank.time[0] = t1
    fs.st[ST_T] = t1


@jit
def bridge_gap(model: Model, tun: Tuning, fs: FilterState, bank: BankArrays, work: Work,
               t0: float, t1: float) -> None:
    """
    Carry the filter across a gap longer than ``max_gap`` without propagating the rates.

    Over such a gap nothing corrects the rates, which restart from the next sample
    anyway; integrated with the valves' torques they can grow without bound (an ACS
    valve held open for seconds makes them overflow through the gyroscopic terms).
    So the valves and the mass are integrated over the gap, the parameters get the
    gap's process noise (:func:`updatable_states` over the whole gap), and the state
    stays as it was.
    """
    inp = integrate_valves(model, bank, work, fs.st[ST_MASS], t0, t1)
    updatable_states(model, tun, inp, False, work)
    for i in range(fs.x.size):
        fs.P[i, i] += work.Q[i, i]
    fs.st[ST_MASS] += inp.dm
    bank.time[0] = t1
    fs.st[ST_T] = t1


@jit
def reset_rates(x: np.ndarray, P: np.ndarray, rates: np.ndarray, sigma: float) -> None:
    """Restart the rates from ``rates`` (rad/s), prior sigma ``sigma``; x, P in place."""
    n = x.size
    for i in range(3):
        x[i] = rates[i]
        for j in range(n):
            if j != i:
                P[i, j] = 0.0
                P[j, i] = 0.0
    for i in range(3):
        for j in range(3):
            P[i, j] = sigma * sigma if i == j else 0.0


@jit
def log_entry(st: np.ndarray, log: np.ndarray, t: float, code: float) -> None:
    """Append ``(t, code)`` to the log (the callers leave room)."""
    k = int(st[ST_NLOG])
    if k < log.shape[0]:
        log[k, 0] = t
        log[k, 1] = code
        st[ST_NLOG] = k + 1


@jit
def book_sample(model: Model, fs: FilterState, out: Output, res: StepResult, z: np.ndarray,
                t1: float, pause: float) -> None:
    """
    Bookkeeping of an IRU sample the filter stepped over: switching log and gating runs.

    A gate that rejects every sample for ``gate_reset`` in a row is not seeing outliers
    but a filter that lost the vehicle: the rates restart from the measurement and the
    next samples pass ungated to re-acquire.
    """
    st = fs.st
    frozen = res.sw.frozen
    if frozen != (st[ST_FROZEN] != 0.0):
        log_entry(st, out.log, t1, LOG_FREEZE if frozen else LOG_RESUME)
        st[ST_FROZEN] = 1.0 if frozen else 0.0
    if res.upd.gated:
        out.counts[N_GATED] += 1
        st[ST_GATED_RUN] += 1.0
        if st[ST_GATED_RUN] >= model.gate_reset:
            log_entry(st, out.log, t1, LOG_GATED_RUN)
            reset_rates(fs.x, fs.P, z, model.rate_sigma)
            st[ST_GATED_RUN] = 0.0
            st[ST_PAUSE] = model.gate_reset
    else:
        st[ST_GATED_RUN] = 0.0
        if pause > 0.0:
            st[ST_PAUSE] = pause - 1.0


@jit
def write_record(row: np.ndarray, lay: RecordColumns, model: Model, fs: FilterState,
                 res: StepResult, work: Work, z: np.ndarray, times: np.ndarray,
                 bound: float) -> float:
    """
    Write the record of a used sample into ``row`` at the columns of ``lay``.

    ``times`` holds ``t0, t1, stamp``. Returns the record's mode code.
    """
    n = fs.x.size
    put_flat(row, lay.x, res.x1)
    put_flat(row, lay.P, res.P1.ravel())
    for i in range(6):
        row[lay.innovation + i] = z[i] - res.pred.hx[i]
    put_flat(row, lay.S, work.S_full.ravel())
    dmass = res.mass1 - model.mass_initial
    for i in range(3):
        row[lay.inertia + i] = model.inertia0[i] + model.k_inertia[i] * dmass
    put_flat(row, lay.attitude, fs.att)
    put_flat(row, lay.velocity, fs.vel)
    put_flat(row, lay.position, fs.pos)
    put_flat(row, lay.divert_predicted, res.sw.div_pred)
    for i in range(3):
        row[lay.divert_implied + i] = res.sw.div_pred[i] + res.sw.residual[i]
    u, dt = res.inputs.u, res.inputs.dt
    for i in range(u.shape[1]):
        row[lay.thrust + i] = u[0, i] / dt
    mode = MODE_OFF
    if res.sw.frozen:
        mode = MODE_FROZEN
    elif res.param_on:
        mode = MODE_ACTIVE
    row[lay.t], row[lay.stamp], row[lay.nis] = times[1], times[2], res.upd.nis
    row[lay.mass], row[lay.mismatch], row[lay.switch_bound] = res.mass1, res.sw.mismatch, bound
    row[lay.mode], row[lay.nis_dof], row[lay.dt] = mode, res.upd.rows, times[1] - times[0]
    for i in range(n):
        row[lay.active + i] = 1.0 if work.active[i] else 0.0
    return mode


@jit
def put_flat(dst: np.ndarray, o: int, src: np.ndarray) -> None:
    """``dst[o:o + src.size] = src`` for 1-D arrays."""
    for i in range(src.size):
        dst[o + i] = src[i]


@jit
def write_history(hist: np.ndarray, res: StepResult, inactive: np.ndarray) -> None:
    """
    One transition for the smoother: start state and covariance after the update, F, end.

    Laid out as ``x0, x1, P0, F, P1, held`` (``held``: 1.0 for the decoupled states).
    """
    n = res.x1.size
    nn = n * n
    put_flat(hist, 0, res.upd.x0)
    put_flat(hist, n, res.x1)
    put_flat(hist, 2 * n, np.ascontiguousarray(res.upd.P0).ravel())
    put_flat(hist, 2 * n + nn, np.ascontiguousarray(res.pred.F).ravel())
    put_flat(hist, 2 * n + 2 * nn, np.ascontiguousarray(res.P1).ravel())
    for i in range(n):
        hist[2 * n + 3 * nn + i] = 1.0 if inactive[i] else 0.0


# ------------------------------------------------------------ one interval
@jit
def step_interval(model: Model, tunings: tuple[Tuning, Tuning], fs: FilterState,
                  bank: BankArrays, work: Work, out: Output, lay: RecordColumns,
                  times: np.ndarray, z: np.ndarray, base: np.ndarray, row: int) -> bool:
    """
    One IRU interval ``times = [t0, t1, stamp]``: the filter step, the state, the record.

    ``tunings`` holds the tuning with the gate and the one without (used while the
    start-up or post-reset pause lasts). ``row`` is the record row to write in
    ``out.rows``, or -1 for a coasting step (predict-only by its tuning, no
    bookkeeping). Returns whether a record was written (the sample was not gated).
    """
    t0, t1 = times[0], times[1]
    pause = fs.st[ST_PAUSE]
    tun = tunings[1] if pause > 0.0 else tunings[0]
    res, lag, f_imp = filter_step(model, tun, fs, bank, work, t0, t1, z, base)
    kinematics(fs, res.upd.x0[:3], res.x1[:3], f_imp, res.inputs.mass, res.inputs.dt,
               tun.gravity)
    commit(fs, res, lag, bank, t1)
    if out.hist.size:
        write_history(out.hist, res, work.inactive)
    if row < 0:
        return False
    book_sample(model, fs, out, res, z, t1, pause)
    if res.upd.gated:
        return False
    mode = write_record(out.rows[row], lay, model, fs, res, work, z, times, tunings[0].bound)
    fs.st[ST_MODE_TIME + int(mode)] += t1 - t0
    return True
