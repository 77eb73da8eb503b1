# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Rigid-body and IRU measurement model (ICD sections 2 and 4), as pure functions.

Forces and moments of the four divert thrusters (thrust ``d1..d4``) and the four ACS
thrusters (``a1..a4``) with the c.g. offset ``(x_cg, y_cg, z_cg)`` and the divert
misalignments, in body axes::

    Fx = -d1 dtheta1 - d2 dpsi2 + d3 dtheta3 + d4 dpsi4
    Fy =  d2 - d4 + (a1 + a2 - a3 - a4) sin(phi_acs) + d1 dphi1 - d3 dphi3
    Fz = -d1 + d3 + (-a1 + a2 + a3 - a4) cos(phi_acs) + d2 dphi2 - d4 dphi4
    Mx = Racs (-a1 + a2 - a3 + a4) - y_cg Fz + z_cg Fy
         - Rdvt (d1 dphi1 + d2 dphi2 + d3 dphi3 + d4 dphi4)
    My = Xacs (-a1 + a2 + a3 - a4) cos(phi_acs) - z_cg Fx + x_cg Fz
         - Rdvt (d1 dtheta1 + d3 dtheta3)
    Mz = Xacs (-a1 - a2 + a3 + a4) sin(phi_acs) - x_cg Fy + y_cg Fx
         - Rdvt (d2 dpsi2 + d4 dpsi4)

Everything is linear in the thrusts for fixed parameters, so the same functions give
force and moment *impulses* when fed thrust integrals (N s) instead of thrusts (N):
:func:`interval_model` uses this to predict a whole IRU interval from the valve
model's per-interval integrals, batched over many filter states at once (one call
serves a whole central-difference Jacobian).

All arrays broadcast: thrusts have a trailing axis of 4, parameters are arrays of any
common shape (e.g. a batch of Jacobian columns).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from kew_estimator.core._jit import jit
from kew_estimator.core.ekf import vecmat
from kew_estimator.icd import MISALIGNMENT_NAMES  # noqa: F401 - re-exported


@dataclass(frozen=True)
class Geometry:
    """
    Thruster geometry (ICD section 6 ``vehicle``).

    Attributes
    ----------
    acs_roll_arm : float
        Racs, m.
    acs_arm : float
        Xacs, m.
    acs_cant : float
        phi_acs, rad.
    divert_arm : float
        Rdvt, m.
    """

    acs_roll_arm: float
    acs_arm: float
    acs_cant: float
    divert_arm: float


def forces_moments(a: np.ndarray, d: np.ndarray, x_cg: np.ndarray, y_cg: np.ndarray,
                   z_cg: np.ndarray, mis: np.ndarray,
                   geo: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """
    Body-axis force and moment about the c.g. from all eight thrusters (ICD 2).

    Parameters
    ----------
    a : ndarray, shape (..., 4)
        ACS thrusts a1..a4, N (or impulses, N s).
    d : ndarray, shape (..., 4)
        Divert thrusts d1..d4, N (or impulses, N s).
    x_cg, y_cg, z_cg : ndarray
        c.g. offset from the nominal c.g., body axes, m.
    mis : ndarray, shape (..., 8)
        Misalignments in ICD order (:data:`MISALIGNMENT_NAMES`), rad.
    geo : Geometry
        Arms and cant.

    Returns
    -------
    F, M : ndarray, shape (..., 3)
        Force (N) and moment (N m), or their impulses when fed impulses.
    """
    a1, a2, a3, a4 = (a[..., i] for i in range(4))
    d1, d2, d3, d4 = (d[..., i] for i in range(4))
    dtheta1, dphi1, dpsi2, dphi2, dtheta3, dphi3, dpsi4, dphi4 = (
        mis[..., i] for i in range(8))
    s, c = np.sin(geo.acs_cant), np.cos(geo.acs_cant)
    fx = -d1 * dtheta1 - d2 * dpsi2 + d3 * dtheta3 + d4 * dpsi4
    fy = d2 - d4 + (a1 + a2 - a3 - a4) * s + d1 * dphi1 - d3 * dphi3
    fz = -d1 + d3 + (-a1 + a2 + a3 - a4) * c + d2 * dphi2 - d4 * dphi4
    r_dvt = geo.divert_arm
    mx = (geo.acs_roll_arm * (-a1 + a2 - a3 + a4) - y_cg * fz + z_cg * fy
          - r_dvt * (d1 * dphi1 + d2 * dphi2 + d3 * dphi3 + d4 * dphi4))
    my = (geo.acs_arm * (-a1 + a2 + a3 - a4) * c - z_cg * fx + x_cg * fz
          - r_dvt * (d1 * dtheta1 + d3 * dtheta3))
    mz = (geo.acs_arm * (-a1 - a2 + a3 + a4) * s - x_cg * fy + y_cg * fx
          - r_dvt * (d2 * dpsi2 + d4 * dpsi4))
    return np.stack([fx, fy, fz], axis=-1), np.stack([mx, my, mz], axis=-1)


_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """
    Cross product over the last axis (faster than ``np.cross`` for small arrays).

    Parameters
    ----------
    a, b : ndarray, shape (..., 3)
        Broadcastable vectors.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def gyroscopic(omega: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """
    Euler's gyroscopic angular acceleration ``((Iy - Iz) q r / Ix, ...)``.

    Parameters
    ----------
    omega : ndarray, shape (..., 3)
        Body rates p, q, r, rad/s.
    inertia : ndarray, shape (3,)
        Principal moments Ix, Iy, Iz, kg m^2.

    Returns
    -------
    ndarray, shape (..., 3)
        rad/s^2.
    """
    coef = (inertia[_NEXT] - inertia[_PREV]) / inertia
    return coef * omega[..., _NEXT] * omega[..., _PREV]


def rate_derivative(omega: np.ndarray, moment: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """
    Rigid-body rate dynamics ``p' = (Mx + (Iy - Iz) q r) / Ix`` etc. (ICD 2).

    Parameters
    ----------
    omega : ndarray, shape (..., 3)
        Body rates, rad/s.
    moment : ndarray, shape (..., 3)
        Moment about the c.g., N m.
    inertia : ndarray, shape (3,)
        Principal moments, kg m^2.

    Returns
    -------
    ndarray, shape (..., 3)
        Angular acceleration, rad/s^2.
    """
    return moment / inertia + gyroscopic(omega, inertia)


def specific_force(force: np.ndarray, mass: float, omega_dot: np.ndarray, omega: np.ndarray,
                   lever: np.ndarray) -> np.ndarray:
    """
    Specific force at the IRU, ``F/m + w' x l + w x (w x l)`` (ICD 2).

    Parameters
    ----------
    force : ndarray, shape (..., 3)
        Body-axis force, N.
    mass : float
        kg.
    omega_dot, omega : ndarray, shape (..., 3)
        Angular acceleration (rad/s^2) and rate (rad/s).
    lever : ndarray, shape (..., 3)
        ``r_iru - cg``, m.

    Returns
    -------
    ndarray, shape (..., 3)
        m/s^2.
    """
    # w x (w x l) = w (w . l) - l |w|^2
    wl = (omega * lever).sum(axis=-1)[..., None]
    ww = (omega * omega).sum(axis=-1)[..., None]
    return force / mass + cross(omega_dot, lever) + omega * wl - lever * ww


class ThrustMatrices(NamedTuple):
    """
    The bilinear structure of :func:`forces_moments` for one geometry.

    With thrusts ``u = [a1..a4, d1..d4]`` and misalignments ``mis`` (ICD order),
    ``[F, M0] = u @ C0 + sum_i d_i mis @ C1[i]`` and ``M = M0 + F x cg``, where ``M0`` is
    the moment about the nominal c.g. The matrices are *extracted from*
    :func:`forces_moments` by evaluating it on unit inputs, so the fast batched path
    and the readable equations cannot drift apart.

    Attributes
    ----------
    C0 : ndarray, shape (8, 6)
        Thrust to [F, M0] with no misalignment.
    C1 : ndarray, shape (4, 48)
        Divert thrust i times misalignment m to [F, M0]: ``C1[i].reshape(8, 6)[m]``.
    """

    C0: np.ndarray
    C1: np.ndarray


def thrust_matrices(geo: Geometry) -> ThrustMatrices:
    """
    Extract :class:`ThrustMatrices` from :func:`forces_moments`.

    Parameters
    ----------
    geo : Geometry
        Thruster geometry.

    Returns
    -------
    ThrustMatrices
    """
    zero = np.zeros(())
    eye8 = np.eye(8)
    f, m = forces_moments(eye8[:, :4], eye8[:, 4:], zero, zero, zero, np.zeros(8), geo)
    c0 = np.concatenate([f, m], axis=-1)
    c1 = np.zeros((4, 8, 6))
    eye4 = np.eye(4)
    for i in range(4):
        f, m = forces_moments(np.zeros(4), eye4[i], zero, zero, zero, eye8, geo)
        c1[i] = np.concatenate([f, m], axis=-1) - c0[4 + i]
    return ThrustMatrices(c0, c1.reshape(4, 48))


class IntervalInputs(NamedTuple):
    """
    What the valve and mass models say about one IRU interval (state independent).

    Attributes
    ----------
    dt : float
        Interval length, s.
    u : ndarray, shape (2, 8) or (3, 8)
        As :func:`interval_model`'s ``u``.
    mass : float
        Mass at the middle of the interval, kg.
    inertia : ndarray, shape (3,)
        Inertia at the middle of the interval, kg m^2.
    """

    dt: float
    u: np.ndarray
    mass: float
    inertia: np.ndarray


@jit
def interval_model(z: np.ndarray, u: np.ndarray, dt: float, mass: float, inertia: np.ndarray,
                   r_iru: np.ndarray, C0: np.ndarray, C1: np.ndarray, tau: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Propagate rates across one IRU interval and predict the IRU's interval means.

    The rates obey ``w' = M/I + gyro(w)``; with the moment linear in the thrust, the
    end rate and the interval-mean rate follow exactly from the thrust integrals
    (``w1 = w0 + int M/I``, ``mean w = w0 + (1/T) int (t1 - s) M/I ds``), the small
    gyroscopic term by the trapezoidal rule. The mean specific force is
    ``int F ds / (m T) + ((w1 - w0)/T) x l + wm x (wm x l)`` with the lever
    ``l = r_iru - cg`` and the mean rate ``wm`` (the last term is second order).
    Forces and moments come from :class:`ThrustMatrices`, i.e. from
    :func:`forces_moments`. Written row by row so that it compiles (``_jit``).

    With an IRU lag time constant ``tau > 0`` the measurements are the interval means
    of the first-order-lagged signals (``tau s' = x - s``, ICD section 4): the thrust
    terms of the specific force use the lagged thrust integrals of ``u[2]``, the
    angular acceleration its lagged moments, and the gyro mean is
    ``mean w - tau (w_lag(t1) - w_lag(t0)) / T`` (exact for the thrust-driven part, the
    small gyroscopic term taken unlagged).

    Parameters
    ----------
    z : ndarray, shape (B, 14) or (B, 22)
        Per row: rates p, q, r at the start of the interval (rad/s), the c.g. offset
        x_cg, y_cg, z_cg (m), the eight misalignments in ICD order (rad) and, optionally,
        the thrust-level factors of acs1..acs4, dvt1..dvt4 (true / nominal thrust;
        1 when absent).
    u : ndarray, shape (2, 8) or (3, 8)
        Row 0: thrust impulses over the interval of acs1..4, dvt1..4 (N s); row 1:
        ``integral (t1 - s) thrust(s) ds`` (N s^2); row 2 (needed when ``tau > 0``):
        integrals of the thrusts' first-order lags (N s).
    dt : float
        Interval length, s.
    mass : float
        kg, at the middle of the interval.
    inertia : ndarray, shape (3,)
        kg m^2, at the middle of the interval.
    r_iru : ndarray, shape (3,)
        IRU position from the nominal c.g., m.
    C0, C1 : ndarray
        :class:`ThrustMatrices` of the geometry.
    tau : float
        IRU first-order lag time constant, s (0: no lag, the interval means themselves).

    Returns
    -------
    omega1 : ndarray, shape (B, 3)
        Rates at the end of the interval, rad/s.
    omega_mean : ndarray, shape (B, 3)
        Mean rate over the interval as the gyro sees it, rad/s.
    f_mean : ndarray, shape (B, 3)
        Mean specific force at the IRU over the interval, m/s^2.
    f_impulse : ndarray, shape (B, 3)
        Force impulse over the interval, N s.
    """
    res = np.empty((z.shape[0], 12))
    _interval_rows(z, u, dt, mass, inertia, (r_iru, C0, C1, tau), res, (0, 3, 6, 9))
    return (np.ascontiguousarray(res[:, 0:3]), np.ascontiguousarray(res[:, 3:6]),
            np.ascontiguousarray(res[:, 6:9]), np.ascontiguousarray(res[:, 9:12]))


@jit
def _interval_rows(z: np.ndarray, u: np.ndarray, dt: float, mass: float,
                   inertia: np.ndarray, geo: tuple[np.ndarray, np.ndarray, np.ndarray, float],
                   out: np.ndarray, cols: tuple[int, int, int, int]) -> None:
    """
    :func:`interval_model`, its four results written into columns of ``out``.

    ``geo`` is ``(r_iru, C0, C1, tau)``. Row ``b`` of ``out`` gets ``omega1`` in columns
    ``cols[0] .. cols[0] + 2``, ``omega_mean`` at ``cols[1]``, ``f_mean`` at ``cols[2]``
    and ``f_impulse`` at ``cols[3]`` (-1: not written), so that a caller with its own
    output array needs no temporaries.
    """
    nr = 3 if geo[3] > 0.0 else 2
    # per row: [F, M0] of each thrust integral (rows of fm); base and dmat are the
    # parts without misalignment and per misalignment, reused while the row's
    # thrust-level factors stay those of the previous row
    base = np.empty((nr, 6))
    dmat = np.empty((8, nr * 6))
    fm = np.empty((nr, 6))
    mis = _misalignments_present(z)
    # rows are passed with their index, not as views: a view per row and call costs
    # more than some of the row's arithmetic
    for b in range(z.shape[0]):
        if _factors_changed(z, b):
            _thrust_terms(z, b, u, geo[1], geo[2], mis, base, dmat)
        _forces_moments(z, b, mis, base, dmat, fm)
        _interval_row(z, b, fm, dt, mass, inertia, geo, out, cols)


@jit
def _misalignments_present(z: np.ndarray) -> np.ndarray:
    """Return the misalignments (0..7) not zero in some row: the others add nothing."""
    mis = np.empty(8, dtype=np.int64)
    nm = 0
    for m in range(8):
        for b in range(z.shape[0]):
            if z[b, 6 + m] != 0.0:
                mis[nm] = m
                nm += 1
                break
    return mis[:nm]


@jit
def _factors_changed(z: np.ndarray, b: int) -> bool:
    """Whether row ``b`` needs its thrust terms anew (the first, or other factors)."""
    if b == 0:
        return True
    if z.shape[1] < 22:
        return False
    for i in range(8):
        if z[b, 14 + i] != z[b - 1, 14 + i]:
            return True
    return False


@jit
def _thrust_terms(z: np.ndarray, b: int, u: np.ndarray, C0: np.ndarray, C1: np.ndarray,
                  mis: np.ndarray, base: np.ndarray, dmat: np.ndarray) -> None:
    """
    Form ``[F, M0]`` of each thrust integral, without misalignment and per misalignment.

    ``base`` gets the terms without misalignment, ``dmat[m]`` the nr * 6 coefficients of
    misalignment ``m`` (row-major), both with the row's thrust-level factors.
    """
    nr = base.shape[0]
    factors = z.shape[1] >= 22
    uk = np.empty((nr, 8))
    for r in range(nr):
        for i in range(8):
            uk[r, i] = u[r, i] * z[b, 14 + i] if factors else u[r, i]
    # a loop, not a matrix product: a BLAS call costs more than these 144 terms
    for r in range(nr):
        for k in range(6):
            acc = 0.0
            for i in range(8):
                acc += uk[r, i] * C0[i, k]
            base[r, k] = acc
    dmat[:, :] = 0.0
    for r in range(nr):
        for i in range(4):
            d = uk[r, 4 + i]
            if d != 0.0:
                for m in mis:
                    for k in range(6):
                        dmat[m, r * 6 + k] += d * C1[i, m * 6 + k]


@jit
def _forces_moments(z: np.ndarray, b: int, mis: np.ndarray, base: np.ndarray,
                    dmat: np.ndarray, fm: np.ndarray) -> None:
    """``fm = base + sum_m z[b, 6 + m] dmat[m]``: [F, M0] of each thrust integral of row b."""
    nr = base.shape[0]
    fm_flat = fm.reshape(nr * 6)
    for r in range(nr):
        for k in range(6):
            fm[r, k] = base[r, k]
    for m in mis:
        zm = z[b, 6 + m]
        for j in range(nr * 6):
            fm_flat[j] += zm * dmat[m, j]


@jit
def _interval_row(z: np.ndarray, b: int, fm: np.ndarray, dt: float, mass: float,
                  inertia: np.ndarray, geo: tuple[np.ndarray, np.ndarray, np.ndarray, float],
                  out: np.ndarray, cols: tuple[int, int, int, int]) -> None:
    """
    Row ``b`` of :func:`interval_model` from its forces and moments ``fm``.

    The rates: ``w1 = w0 + int M/I + gyroscopic (trapezoidal)``, the mean rate
    ``w0 + (1/T) int (t1 - s) M/I ds + ...``; with the IRU lag, the lagged angular
    acceleration and gyro mean from the lagged moments (row 2 of ``fm``). The specific
    force at the IRU: ``F/m + w' x l + w x (w x l)``, ``l = r_iru - cg``.
    """
    r_iru, tau = geo[0], geo[3]
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    cx, cy, cz = (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz
    # the divisors as reciprocals (a division costs several multiplications)
    rx, ry, rz, rdt = 1.0 / ix, 1.0 / iy, 1.0 / iz, 1.0 / dt
    rxdt, rydt, rzdt, rmd = 1.0 / (ix * dt), 1.0 / (iy * dt), 1.0 / (iz * dt), 1.0 / (mass * dt)
    gx, gy, gz = z[b, 3], z[b, 4], z[b, 5]
    # moments about the true c.g.: M = M0 + F x cg, for both integrals
    mx0, my0, mz0 = _moment(fm, 0, gx, gy, gz)
    mx1, my1, mz1 = _moment(fm, 1, gx, gy, gz)
    p0, q0, r0 = z[b, 0], z[b, 1], z[b, 2]
    g0x, g0y, g0z = cx * q0 * r0, cy * r0 * p0, cz * p0 * q0
    pa, qa, ra = p0 + mx0 * rx, q0 + my0 * ry, r0 + mz0 * rz
    g1x, g1y, g1z = cx * qa * ra, cy * ra * pa, cz * pa * qa
    p1 = pa + 0.5 * dt * (g0x + g1x)
    q1 = qa + 0.5 * dt * (g0y + g1y)
    r1 = ra + 0.5 * dt * (g0z + g1z)
    third, sixth = 1.0 / 3.0, 1.0 / 6.0
    pm = p0 + mx1 * rxdt + dt * (g0x * third + g1x * sixth)
    qm = q0 + my1 * rydt + dt * (g0y * third + g1y * sixth)
    rm = r0 + mz1 * rzdt + dt * (g0z * third + g1z * sixth)
    lx, ly, lz = r_iru[0] - gx, r_iru[1] - gy, r_iru[2] - gz
    ax, ay, az = (p1 - p0) * rdt, (q1 - q0) * rdt, (r1 - r0) * rdt
    fr = 0
    if tau > 0.0:
        fr = 2
        mx2, my2, mz2 = _moment(fm, 2, gx, gy, gz)
        ax = mx2 * rxdt + 0.5 * (g0x + g1x)
        ay = my2 * rydt + 0.5 * (g0y + g1y)
        az = mz2 * rzdt + 0.5 * (g0z + g1z)
        pm -= tau * ax
        qm -= tau * ay
        rm -= tau * az
    wl = pm * lx + qm * ly + rm * lz
    ww = pm * pm + qm * qm + rm * rm
    c_w1, c_wm, c_f, c_imp = cols
    out[b, c_f] = fm[fr, 0] * rmd + (ay * lz - az * ly) + pm * wl - lx * ww
    out[b, c_f + 1] = fm[fr, 1] * rmd + (az * lx - ax * lz) + qm * wl - ly * ww
    out[b, c_f + 2] = fm[fr, 2] * rmd + (ax * ly - ay * lx) + rm * wl - lz * ww
    out[b, c_w1], out[b, c_w1 + 1], out[b, c_w1 + 2] = p1, q1, r1
    out[b, c_wm], out[b, c_wm + 1], out[b, c_wm + 2] = pm, qm, rm
    if c_imp >= 0:
        out[b, c_imp], out[b, c_imp + 1], out[b, c_imp + 2] = fm[0, 0], fm[0, 1], fm[0, 2]


@jit
def _moment(fm: np.ndarray, r: int, gx: float, gy: float, gz: float
            ) -> tuple[float, float, float]:
    """``M0 + F x cg`` of row ``r`` of ``fm``: the moment about the true c.g."""
    return (fm[r, 3] + fm[r, 1] * gz - fm[r, 2] * gy,
            fm[r, 4] + fm[r, 2] * gx - fm[r, 0] * gz,
            fm[r, 5] + fm[r, 0] * gy - fm[r, 1] * gx)


@jit
def state_model(X: np.ndarray, embed: np.ndarray, embed0: np.ndarray, u: np.ndarray,
                dt: float, mass: float, inertia: np.ndarray, r_iru: np.ndarray,
                C0: np.ndarray, C1: np.ndarray, tau: float = 0.0) -> np.ndarray:
    """
    Evaluate the filter's process and measurement model over one interval, batched.

    Parameters
    ----------
    X : ndarray, shape (B, n)
        Filter states at the start of the interval.
    embed, embed0 : ndarray, shapes (n, 22) and (22,)
        Map of a state to the :func:`interval_model` row: ``X @ embed + embed0``
        (fixed parameters such as an unestimated z_cg sit in ``embed0``).
    u, dt, mass, inertia, r_iru, C0, C1, tau
        As :func:`interval_model`.

    Returns
    -------
    ndarray, shape (B, n + 6)
        Per row: the state at the end of the interval (rates propagated, parameters
        constant), then the predicted IRU means [p, q, r, fx, fy, fz].
    """
    nb, n = X.shape
    nz = embed.shape[1]
    z = np.empty((nb, nz))
    for b in range(nb):
        for j in range(nz):
            z[b, j] = embed0[j]
    for i in range(n):          # embed is mostly zeros: only its non-zero terms are added
        for j in range(nz):
            e = embed[i, j]
            if e != 0.0:
                for b in range(nb):
                    z[b, j] += X[b, i] * e
    out = np.empty((nb, n + 6))
    _interval_rows(z, u, dt, mass, inertia, (r_iru, C0, C1, tau), out, (0, n, n + 3, -1))
    for b in range(nb):
        for i in range(3, n):
            out[b, i] = X[b, i]
    return out


@jit
def force_impulse(x: np.ndarray, embed: np.ndarray, embed0: np.ndarray, u: np.ndarray,
                  C0: np.ndarray, C1: np.ndarray) -> np.ndarray:
    """
    Force impulse over one interval at the filter state ``x``, N s.

    :func:`interval_model`'s ``f_impulse`` of the one row ``x @ embed + embed0`` (formed
    by :func:`~kew_estimator.core.ekf.vecmat`), with the same operations in the same order,
    so the same numbers to the last bit; only the terms it needs (the row's
    misalignments and thrust-level factors, row 0 of ``u``) are formed.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Filter state.
    embed, embed0 : ndarray, shapes (n, 14 or 22) and (14 or 22,)
        As :func:`state_model`'s.
    u : ndarray, shape (2, 8) or (3, 8)
        As :func:`interval_model`'s (row 0, the thrust impulses, N s).
    C0, C1 : ndarray
        :class:`ThrustMatrices` of the geometry.

    Returns
    -------
    ndarray, shape (3,)
        Body-axis force impulse, N s.
    """
    factors = embed.shape[1] >= 22
    z = vecmat(x, embed) + embed0
    uk = np.empty(8)
    for i in range(8):
        uk[i] = u[0, i] * z[14 + i] if factors else u[0, i]
    f = np.empty(3)
    for k in range(3):
        acc = 0.0
        for i in range(8):
            acc += uk[i] * C0[i, k]
        f[k] = acc
    for m in range(8):
        if z[6 + m] != 0.0:
            for k in range(3):
                d = 0.0
                for i in range(4):
                    if uk[4 + i] != 0.0:
                        d += uk[4 + i] * C1[i, m * 6 + k]
                f[k] += z[6 + m] * d
    return f


@jit
def euler_321_rates(phi: float, theta: float, omega: np.ndarray) -> np.ndarray:
    """
    Euler-angle rates (phi', theta', psi') of the 3-2-1 sequence (ICD 2), rad/s.

    Parameters
    ----------
    phi, theta : float
        Roll and pitch, rad.
    omega : ndarray, shape (3,)
        Body rates, rad/s.

    Returns
    -------
    ndarray, shape (3,)
        rad/s.
    """
    return np.array(euler_321_rates_of(phi, theta, omega[0], omega[1], omega[2]))


@jit
def euler_321_rates_of(phi: float, theta: float, p: float, q: float,
                       r: float) -> tuple[float, float, float]:
    """:func:`euler_321_rates` of the body rates ``p, q, r`` as a tuple (rad/s)."""
    sp, cp = np.sin(phi), np.cos(phi)
    ct = np.cos(theta)
    return (p + (q * sp + r * cp) * np.tan(theta), q * cp - r * sp,
            (q * sp + r * cp) / ct)


@jit
def inertial_to_body(phi: float, theta: float, psi: float) -> np.ndarray:
    """
    Inertial-to-body matrix ``T = Rx(phi) Ry(theta) Rz(psi)`` (ICD 1).

    Parameters
    ----------
    phi, theta, psi : float
        Roll, pitch, yaw, rad.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    sf, cf = np.sin(phi), np.cos(phi)
    st, ct = np.sin(theta), np.cos(theta)
    ss, cs = np.sin(psi), np.cos(psi)
    return np.array([
        [cs * ct, ss * ct, -st],
        [-ss * cf + cs * st * sf, cs * cf + ss * st * sf, ct * sf],
        [ss * sf + cs * st * cf, -cs * sf + ss * st * cf, ct * cf],
    ])
