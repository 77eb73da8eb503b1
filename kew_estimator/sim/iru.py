# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
IRU model of the validation simulator (ICD section 4).

Sample k at ``t_k`` carries the mean body rate and the mean specific force

    f = F/m + w' x (r_iru - cg) + w x (w x (r_iru - cg))

over ``[t_k - T, t_k]`` as seen through the IRU's lag, in one of two lag models:

``delay``
    a pure delay ``d``: the sample is the true mean over ``[t_k - T - d, t_k - d]``
    (the estimator's own model, the "exact" case);
``first_order``
    a first-order lag ``tau y' = x - y`` with ``tau = d``, started in steady state.
    Its interval mean is exact in terms of the true mean and the lag state at the
    interval ends: ``mean(y) = mean(x) - tau (y(b) - y(a)) / T``.

Interval means are computed on the integrator's nodes, which include every interval
boundary: the rate mean by Hermite (4th-order) quadrature from w and w', the w' x r
term exactly from the rate difference, F/m by Simpson with the exact thrust at the
step mid-points.

Options on top: structural vibration (lightly damped modes driven by the thrusts, seen
as rate and specific-force oscillations), white noise per sample, and quantisation of
the accumulated delta-theta / delta-v counts with the remainder carried over.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class VibrationMode:
    """
    One structural bending mode as the IRU sees it.

    The modal coordinate ``eta`` (m, the elastic displacement at the IRU along
    ``accel_dir``) obeys ``eta'' + 2 zeta w eta' + w^2 eta = sum_j excitation_j
    thrust_j(t)``, so a thrust step of ``F`` newtons starts an oscillation of
    ``excitation_j * F`` m/s^2 peak elastic acceleration that decays with ``zeta``.
    The IRU sees ``accel_dir * eta''`` (m/s^2) and ``rate_gain * eta'`` (rad/s; the
    mode-shape slope at the IRU, rad per m of modal displacement).

    Attributes
    ----------
    frequency : float
        Hz.
    damping : float
        Damping ratio, 0 < zeta < 1.
    excitation : tuple of 8 float
        (m/s^2)/N per thruster acs1..acs4, dvt1..dvt4.
    accel_dir : tuple of 3 float
        Body-axis direction (unit or scaled) of the elastic acceleration at the IRU.
    rate_gain : tuple of 3 float
        rad/m, body axes.
    """

    frequency: float
    damping: float
    excitation: tuple[float, ...]
    accel_dir: tuple[float, float, float]
    rate_gain: tuple[float, float, float]


def default_vibration(params) -> tuple[VibrationMode, VibrationMode]:
    """
    Two bending modes with documented, realistic amplitudes for the reference vehicle.

    Mode 1 (43 Hz, zeta 0.015) is the first bending mode in the pitch (x-z) plane,
    driven mainly by divert 1/3 (0.25 m/s^2 peak elastic acceleration at the IRU per
    divert step, about 1.6 % of the rigid-body divert acceleration) and by the vertical
    component of the ACS jets (0.05 m/s^2 per jet), with a mode-shape slope of 3 rad/m
    (pitch-rate ripple about 3e-3 rad/s peak per divert step). Mode 2 (71 Hz,
    zeta 0.02) bends in the yaw (x-y) plane, driven by divert 2/4, the lateral ACS
    component and, through coupling, a little by divert 1 (0.06 m/s^2 per step).

    Parameters
    ----------
    params : Params
        Supplies the steady thrusts used to scale the excitation per newton.

    Returns
    -------
    tuple of VibrationMode
    """
    dv = [max(f, 1.0) for f in params.thrusters.divert_thrust]
    ac = [max(f, 1.0) for f in params.thrusters.acs_thrust]
    m1 = VibrationMode(
        frequency=43.0, damping=0.015,
        excitation=tuple([0.05 / f for f in ac] + [0.25 / dv[0], 0.0, 0.25 / dv[2], 0.0]),
        accel_dir=(0.0, 0.0, 1.0), rate_gain=(0.0, 3.0, 0.0))
    m2 = VibrationMode(
        frequency=71.0, damping=0.02,
        excitation=tuple([0.04 / f for f in ac] + [0.06 / dv[0], 0.2 / dv[1], 0.0,
                                                   0.2 / dv[3]]),
        accel_dir=(0.0, 1.0, 0.0), rate_gain=(0.0, 0.0, 2.5))
    return m1, m2


def _moments(pole: complex, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_k = int_0^h exp(pole (h - s)) s^k ds for k = 0, 1, 2 (series for small |pole h|)."""
    x = pole * h
    small = np.abs(x) < 0.1
    xs = np.where(small, 0.0, x)
    xs = np.where(small, 1.0, xs)
    em1 = np.expm1(xs) if not np.iscomplexobj(xs) else np.exp(xs) - 1.0
    J0 = em1 / xs
    J1 = (em1 - xs) / xs ** 2
    J2 = (2.0 * (em1 - xs) - xs ** 2) / xs ** 3
    # series sum_n k! x^n / (n + k + 1)!, to x^7
    s0 = s1 = s2 = 0.0
    for n in range(7, -1, -1):
        s0 = s0 * x + 1.0 / math.factorial(n + 1)
        s1 = s1 * x + 1.0 / math.factorial(n + 2)
        s2 = s2 * x + 2.0 / math.factorial(n + 3)
    J0 = np.where(small, s0, J0) * h
    J1 = np.where(small, s1, J1) * h ** 2
    J2 = np.where(small, s2, J2) * h ** 3
    return J0, J1, J2


def first_order_response(t: np.ndarray, u: np.ndarray, pole: complex, z0: complex | np.ndarray,
                         u_mid: np.ndarray | None = None,
                         block_efolds: float = 40.0) -> np.ndarray:
    """
    Solve ``z' = pole z + u(t)`` exactly for u piecewise linear (or quadratic) in time.

    The linear recurrence over the nodes is solved in closed form, vectorised, in
    blocks short enough that ``exp(pole (t - t_block))`` stays representable.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Increasing node times, s.
    u : ndarray, shape (n,) or (n, k)
        Input at the nodes (k channels share the pole).
    pole : complex or float
        Re(pole) < 0, 1/s.
    z0 : complex or ndarray, shape (k,)
        State at ``t[0]``.
    u_mid : ndarray, shape (n - 1,) or (n - 1, k), optional
        Input at the step mid-points: u is then the quadratic through the three values.
    block_efolds : float
        Largest decay within one block.

    Returns
    -------
    ndarray, shape like ``u`` (complex if the pole is)
        z at the nodes.
    """
    u = np.asarray(u)
    squeeze = u.ndim == 1
    if squeeze:
        u = u[:, None]
        if u_mid is not None:
            u_mid = np.asarray(u_mid)[:, None]
    dtype = complex if isinstance(pole, complex) else float
    h = np.diff(t)
    J0, J1, J2 = _moments(pole, h)
    u0, u1 = u[:-1], u[1:]
    if u_mid is None:
        b = u0 * J0[:, None] + (u1 - u0) * (J1 / h)[:, None]
    else:
        c1 = (-3.0 * u0 + 4.0 * u_mid - u1) / h[:, None]
        c2 = (2.0 * u0 - 4.0 * u_mid + 2.0 * u1) / (h * h)[:, None]
        b = u0 * J0[:, None] + c1 * J1[:, None] + c2 * J2[:, None]
    z = np.empty(u.shape, dtype=dtype)
    z[0] = z0
    span = block_efolds / max(-pole.real, 1e-12)
    start = 0
    n = len(t)
    while start < n - 1:
        stop = int(np.searchsorted(t, t[start] + span, side='right'))
        stop = min(max(stop, start + 2), n)
        tb = t[start:stop] - t[start]
        A = np.exp(pole * tb)                     # A_j = prod of exp(pole h) over the block
        terms = b[start:stop - 1] / A[1:, None]
        acc = np.concatenate([np.zeros((1, u.shape[1]), dtype=dtype),
                              np.cumsum(terms, axis=0)])
        z[start:stop] = A[:, None] * (z[start][None, :] + acc)
        start = stop - 1
    return z[:, 0] if squeeze else z


def interval_index(t_nodes: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """
    Node indices of interval boundaries (which must be nodes).

    Parameters
    ----------
    t_nodes : ndarray, shape (n,)
        Node times, s.
    bounds : ndarray
        Boundary times, s.

    Returns
    -------
    ndarray of int
    """
    idx = np.searchsorted(t_nodes, bounds - 1e-10)
    idx = np.clip(idx, 0, len(t_nodes) - 1)
    if np.any(np.abs(t_nodes[idx] - bounds) > 1e-9):
        raise ValueError('IRU interval boundary is not an integration node')
    return idx


def cumulative(t: np.ndarray, f_node: np.ndarray, f_mid: np.ndarray) -> np.ndarray:
    """
    Cumulative Simpson integral over the nodes using step mid-point values.

    Parameters
    ----------
    t : ndarray, shape (n + 1,)
    f_node : ndarray, shape (n + 1, k)
    f_mid : ndarray, shape (n, k)

    Returns
    -------
    ndarray, shape (n + 1, k)
        Integral from ``t[0]``.
    """
    h = np.diff(t)[:, None]
    inc = h / 6.0 * (f_node[:-1] + 4.0 * f_mid + f_node[1:])
    return np.concatenate([np.zeros((1, f_node.shape[1])), np.cumsum(inc, axis=0)])


def cumulative_hermite(t: np.ndarray, f: np.ndarray, fdot: np.ndarray) -> np.ndarray:
    """
    Cumulative two-point Hermite (4th-order) integral from values and derivatives.

    Parameters
    ----------
    t : ndarray, shape (n + 1,)
    f, fdot : ndarray, shape (n + 1, k)

    Returns
    -------
    ndarray, shape (n + 1, k)
    """
    h = np.diff(t)[:, None]
    inc = 0.5 * h * (f[:-1] + f[1:]) + h * h / 12.0 * (fdot[:-1] - fdot[1:])
    return np.concatenate([np.zeros((1, f.shape[1])), np.cumsum(inc, axis=0)])


def quantise(increments: np.ndarray, quantum: float, phase: np.ndarray) -> np.ndarray:
    """
    Quantise accumulated increments, carrying the remainder as a real IRU does.

    Parameters
    ----------
    increments : ndarray, shape (n, 3)
        True delta-theta (rad) or delta-v (m/s) per sample.
    quantum : float
        Count weight, same unit; 0 disables quantisation.
    phase : ndarray, shape (3,)
        Residual in the accumulator at power-on, in [0, 1) counts.

    Returns
    -------
    ndarray, shape (n, 3)
        Quantised increments (integer counts times ``quantum``).
    """
    if quantum <= 0.0:
        return increments
    total = np.cumsum(increments, axis=0) / quantum + phase[None, :]
    counts = np.floor(total)
    first = np.floor(phase)[None, :]
    return np.diff(np.concatenate([first, counts]), axis=0) * quantum


def modal_response(t: np.ndarray, force: np.ndarray, modes: Sequence[VibrationMode]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Elastic IRU rate and acceleration of the vibration modes at the nodes.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Node times, s.
    force : ndarray, shape (n, 8)
        Thrusts acs1..acs4, dvt1..dvt4 at the nodes, N (piecewise linear between).
    modes : sequence of VibrationMode

    Returns
    -------
    theta : ndarray, shape (n, 3)
        Integral of the elastic rate seen by the gyros (rate_gain * eta), rad.
    rate : ndarray, shape (n, 3)
        Elastic rate, rad/s (rate_gain * eta').
    vel : ndarray, shape (n, 3)
        Elastic velocity at the IRU (accel_dir * eta'), m/s.
    accel : ndarray, shape (n, 3)
        Elastic acceleration at the IRU (accel_dir * eta''), m/s^2.
    """
    n = len(t)
    theta = np.zeros((n, 3))
    rate = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    accel = np.zeros((n, 3))
    for mode in modes:
        w = 2.0 * np.pi * mode.frequency
        zeta = mode.damping
        if not 0.0 < zeta < 1.0:
            raise ValueError(f'vibration mode damping must be in (0, 1), got {zeta}')
        wd = w * np.sqrt(1.0 - zeta ** 2)
        pole = complex(-zeta * w, wd)
        u = force @ np.asarray(mode.excitation, dtype=float)
        # eta = Im(z)/wd, eta' = Im(p z)/wd for z' = p z + u (other pole is conjugate)
        z = first_order_response(t, u.astype(complex), pole, 0j)
        eta = z.imag / wd
        eta_d = (pole * z).imag / wd
        eta_dd = u - 2 * zeta * w * eta_d - w * w * eta
        g = np.asarray(mode.rate_gain, dtype=float)
        e = np.asarray(mode.accel_dir, dtype=float)
        theta += eta[:, None] * g[None, :]
        rate += eta_d[:, None] * g[None, :]
        vel += eta_d[:, None] * e[None, :]
        accel += eta_dd[:, None] * e[None, :]
    return theta, rate, vel, accel
