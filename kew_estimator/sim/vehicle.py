# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Rigid-body model of the validation simulator (ICD sections 1 and 2).

Forces and moments are the ICD's, applied with the true c.g. offset and the true
misalignments of all four divert and all four ACS thrusters. They are linear in the
eight thrusts, so they are precomputed as two 3x8 matrices (thrusts ordered
``acs1..acs4, dvt1..dvt4``):

    F = A_F @ thrust,   M = A_M @ thrust.

Attitude is a unit quaternion ``q = [w, x, y, z]`` rotating body vectors into the
inertial frame (``R(q) = T^T`` of ICD section 1), ``q' = q (x) [0, w_body] / 2``.
Rates follow Euler's equations with the gyroscopic terms; like the ICD (and the
estimator) the variable-mass term ``I' w`` is neglected. The rotational state is
integrated with classical RK4 in a scalar loop, compiled with numba when available
(``KEW_NO_JIT=1`` runs the same code as plain Python): the only nonlinearity (gyroscopic
coupling) is cheap and the moments and inertias at the stage times are precomputed,
vectorised, from the exact thrust histories.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from kew_estimator.core._jit import jit
from kew_estimator.core.params import Params


def force_moment_matrices(params: Params, cg: Sequence[float],
                          in_plane: Sequence[float], roll_plane: Sequence[float]
                          ) -> tuple[np.ndarray, np.ndarray]:
    """
    Build A_F and A_M of the ICD force and moment equations.

    Parameters
    ----------
    params : Params
        Vehicle geometry (``acs_roll_arm``, ``acs_arm``, ``acs_cant``, ``divert_arm``).
    cg : sequence of 3 float
        True c.g. offset (x_cg, y_cg, z_cg) from the nominal c.g., m.
    in_plane : sequence of 4 float
        dtheta1, dpsi2, dtheta3, dpsi4, rad.
    roll_plane : sequence of 4 float
        dphi1, dphi2, dphi3, dphi4, rad.

    Returns
    -------
    A_F : ndarray, shape (3, 8)
        Body force per newton of each thrust (acs1..4, dvt1..4).
    A_M : ndarray, shape (3, 8)
        Body moment about the true c.g. per newton of each thrust, m.
    """
    v = params.vehicle
    s, c = math.sin(v.acs_cant), math.cos(v.acs_cant)
    xcg, ycg, zcg = (float(x) for x in cg)
    dt1, dp2, dt3, dp4 = (float(x) for x in in_plane)
    df1, df2, df3, df4 = (float(x) for x in roll_plane)
    A_F = np.zeros((3, 8))
    # ACS (bow-tie): Fy = (a1 + a2 - a3 - a4) sin(cant), Fz = (-a1 + a2 + a3 - a4) cos(cant)
    A_F[1, 0:4] = np.array([1.0, 1.0, -1.0, -1.0]) * s
    A_F[2, 0:4] = np.array([-1.0, 1.0, 1.0, -1.0]) * c
    # divert, with misalignments
    A_F[0, 4:8] = [-dt1, -dp2, dt3, dp4]
    A_F[1, 4:8] = [df1, 1.0, -df3, -1.0]
    A_F[2, 4:8] = [-1.0, df2, 1.0, -df4]
    A_M = np.zeros((3, 8))
    A_M[0, 0:4] = v.acs_roll_arm * np.array([-1.0, 1.0, -1.0, 1.0])
    A_M[1, 0:4] = v.acs_arm * c * np.array([-1.0, 1.0, 1.0, -1.0])
    A_M[2, 0:4] = v.acs_arm * s * np.array([-1.0, -1.0, 1.0, 1.0])
    A_M[0, 4:8] = -v.divert_arm * np.array([df1, df2, df3, df4])
    A_M[1, 4:8] = -v.divert_arm * np.array([dt1, 0.0, dt3, 0.0])
    A_M[2, 4:8] = -v.divert_arm * np.array([0.0, dp2, 0.0, dp4])
    # c.g. terms: Mx += -ycg Fz + zcg Fy, My += -zcg Fx + xcg Fz, Mz += -xcg Fy + ycg Fx
    A_M[0] += -ycg * A_F[2] + zcg * A_F[1]
    A_M[1] += -zcg * A_F[0] + xcg * A_F[2]
    A_M[2] += -xcg * A_F[1] + ycg * A_F[0]
    return A_F, A_M


def euler_to_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    """
    Quaternion of 3-2-1 Euler angles (ICD section 1).

    Parameters
    ----------
    phi, theta, psi : float
        Roll, pitch, yaw, rad.

    Returns
    -------
    ndarray, shape (4,)
        [w, x, y, z], body-to-inertial.
    """
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cp * ct * cf + sp * st * sf,
                     cp * ct * sf - sp * st * cf,
                     cp * st * cf + sp * ct * sf,
                     sp * ct * cf - cp * st * sf])


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """
    3-2-1 Euler angles of body-to-inertial quaternions.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        [w, x, y, z].

    Returns
    -------
    ndarray, shape (..., 3)
        phi, theta, psi in rad.
    """
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


@jit
def _rotation_matrices(q: np.ndarray) -> np.ndarray:
    """:func:`quat_to_matrix` of an (n, 4) array, row by row."""
    R = np.empty((q.shape[0], 3, 3))
    for k in range(q.shape[0]):
        nrm = math.sqrt(q[k, 0] * q[k, 0] + q[k, 1] * q[k, 1] + q[k, 2] * q[k, 2]
                        + q[k, 3] * q[k, 3])
        w, x, y, z = q[k, 0] / nrm, q[k, 1] / nrm, q[k, 2] / nrm, q[k, 3] / nrm
        R[k, 0, 0] = 1 - 2 * (y * y + z * z)
        R[k, 0, 1] = 2 * (x * y - w * z)
        R[k, 0, 2] = 2 * (x * z + w * y)
        R[k, 1, 0] = 2 * (x * y + w * z)
        R[k, 1, 1] = 1 - 2 * (x * x + z * z)
        R[k, 1, 2] = 2 * (y * z - w * x)
        R[k, 2, 0] = 2 * (x * z - w * y)
        R[k, 2, 1] = 2 * (y * z + w * x)
        R[k, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """
    Body-to-inertial rotation matrices ``R = T^T``.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        [w, x, y, z], not necessarily normalised.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        R with ``v_inertial = R @ v_body``.
    """
    q = np.asarray(q, dtype=float)
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    return _rotation_matrices(flat).reshape(q.shape[:-1] + (3, 3))


@jit
def body_rates_dot(p: float, q: float, r: float, Mx: float, My: float, Mz: float,
                   Ix: float, Iy: float, Iz: float) -> tuple[float, float, float]:
    """
    Euler's equations: angular accelerations of principal axes, rad/s^2.

    Parameters
    ----------
    p, q, r : float
        Body rates, rad/s.
    Mx, My, Mz : float
        Body moments about the c.g., N m.
    Ix, Iy, Iz : float
        Principal inertias, kg m^2.

    Returns
    -------
    tuple of 3 float
    """
    return ((Mx + (Iy - Iz) * q * r) / Ix,
            (My + (Iz - Ix) * r * p) / Iy,
            (Mz + (Ix - Iy) * p * q) / Iz)


@jit
def quat_dot(a: float, b: float, c: float, d: float, p: float, q: float, r: float
             ) -> tuple[float, float, float, float]:
    """
    Quaternion derivative ``q (x) [0, w] / 2`` of ``[a, b, c, d]`` at body rates ``w``.

    Parameters
    ----------
    a, b, c, d : float
        Quaternion [w, x, y, z].
    p, q, r : float
        Body rates, rad/s.

    Returns
    -------
    tuple of 4 float
    """
    return (0.5 * (-b * p - c * q - d * r),
            0.5 * (a * p + c * r - d * q),
            0.5 * (a * q - b * r + d * p),
            0.5 * (a * r + b * q - c * p))


@jit
def _rk4_nodes(t: np.ndarray, Mn: np.ndarray, Mm: np.ndarray, In: np.ndarray,
               Im: np.ndarray, w0: np.ndarray, q0: np.ndarray,
               W: np.ndarray, WD: np.ndarray, Q: np.ndarray) -> None:
    """RK4 of :func:`integrate_rotation`, writing into ``W``, ``WD`` and ``Q``."""
    p, qr, r = w0[0], w0[1], w0[2]
    a, b, c, d = q0[0], q0[1], q0[2], q0[3]
    n = t.size - 1
    W[0, 0], W[0, 1], W[0, 2] = p, qr, r
    Q[0, 0], Q[0, 1], Q[0, 2], Q[0, 3] = a, b, c, d
    for j in range(n):
        h = t[j + 1] - t[j]
        h2 = 0.5 * h
        # stage 1
        k1p, k1q, k1r = body_rates_dot(p, qr, r, Mn[j, 0], Mn[j, 1], Mn[j, 2],
                                       In[j, 0], In[j, 1], In[j, 2])
        WD[j, 0], WD[j, 1], WD[j, 2] = k1p, k1q, k1r
        l1a, l1b, l1c, l1d = quat_dot(a, b, c, d, p, qr, r)
        # stage 2
        p2, q2, r2 = p + h2 * k1p, qr + h2 * k1q, r + h2 * k1r
        a2, b2, c2, d2 = a + h2 * l1a, b + h2 * l1b, c + h2 * l1c, d + h2 * l1d
        k2p, k2q, k2r = body_rates_dot(p2, q2, r2, Mm[j, 0], Mm[j, 1], Mm[j, 2],
                                       Im[j, 0], Im[j, 1], Im[j, 2])
        l2a, l2b, l2c, l2d = quat_dot(a2, b2, c2, d2, p2, q2, r2)
        # stage 3
        p3, q3, r3 = p + h2 * k2p, qr + h2 * k2q, r + h2 * k2r
        a3, b3, c3, d3 = a + h2 * l2a, b + h2 * l2b, c + h2 * l2c, d + h2 * l2d
        k3p, k3q, k3r = body_rates_dot(p3, q3, r3, Mm[j, 0], Mm[j, 1], Mm[j, 2],
                                       Im[j, 0], Im[j, 1], Im[j, 2])
        l3a, l3b, l3c, l3d = quat_dot(a3, b3, c3, d3, p3, q3, r3)
        # stage 4
        p4, q4, r4 = p + h * k3p, qr + h * k3q, r + h * k3r
        a4, b4, c4, d4 = a + h * l3a, b + h * l3b, c + h * l3c, d + h * l3d
        k4p, k4q, k4r = body_rates_dot(p4, q4, r4, Mn[j + 1, 0], Mn[j + 1, 1], Mn[j + 1, 2],
                                       In[j + 1, 0], In[j + 1, 1], In[j + 1, 2])
        l4a, l4b, l4c, l4d = quat_dot(a4, b4, c4, d4, p4, q4, r4)
        h6 = h / 6.0
        p += h6 * (k1p + 2 * (k2p + k3p) + k4p)
        qr += h6 * (k1q + 2 * (k2q + k3q) + k4q)
        r += h6 * (k1r + 2 * (k2r + k3r) + k4r)
        a += h6 * (l1a + 2 * (l2a + l3a) + l4a)
        b += h6 * (l1b + 2 * (l2b + l3b) + l4b)
        c += h6 * (l1c + 2 * (l2c + l3c) + l4c)
        d += h6 * (l1d + 2 * (l2d + l3d) + l4d)
        # RK4 does not preserve the norm; renormalising each step keeps it exact
        nrm = 1.0 / math.sqrt(a * a + b * b + c * c + d * d)
        a, b, c, d = a * nrm, b * nrm, c * nrm, d * nrm
        W[j + 1, 0], W[j + 1, 1], W[j + 1, 2] = p, qr, r
        Q[j + 1, 0], Q[j + 1, 1], Q[j + 1, 2], Q[j + 1, 3] = a, b, c, d
    WD[n, 0], WD[n, 1], WD[n, 2] = body_rates_dot(p, qr, r, Mn[n, 0], Mn[n, 1], Mn[n, 2],
                                                  In[n, 0], In[n, 1], In[n, 2])


def integrate_rotation(t: np.ndarray, M_node: np.ndarray, M_mid: np.ndarray,
                       I_node: np.ndarray, I_mid: np.ndarray, w0: np.ndarray | Sequence[float],
                       q0: np.ndarray | Sequence[float]
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Integrate Euler's equations and the quaternion with RK4 over given nodes.

    Parameters
    ----------
    t : ndarray, shape (n + 1,)
        Node times, s (steps may differ: they are split at switching instants).
    M_node, M_mid : ndarray, shape (n + 1, 3) and (n, 3)
        Body moments about the c.g. at the nodes and step mid-points, N m.
    I_node, I_mid : ndarray, shape (n + 1, 3) and (n, 3)
        Principal inertias at the nodes and mid-points, kg m^2.
    w0 : sequence of 3 float
        Body rates at ``t[0]``, rad/s.
    q0 : sequence of 4 float
        Attitude quaternion at ``t[0]``.

    Returns
    -------
    w : ndarray, shape (n + 1, 3)
        Body rates at the nodes, rad/s.
    wdot : ndarray, shape (n + 1, 3)
        Angular accelerations at the nodes, rad/s^2.
    q : ndarray, shape (n + 1, 4)
        Unit quaternions at the nodes.
    """
    t = np.ascontiguousarray(t, dtype=float)
    n = t.size - 1
    W = np.empty((n + 1, 3))
    WD = np.empty((n + 1, 3))
    Q = np.empty((n + 1, 4))

    def arr(x: np.ndarray | Sequence[float], shape: tuple[int, ...]) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x, dtype=float).reshape(shape))
    _rk4_nodes(t, arr(M_node, (n + 1, 3)), arr(M_mid, (n, 3)), arr(I_node, (n + 1, 3)),
               arr(I_mid, (n, 3)), arr(w0, (3,)), arr(q0, (4,)), W, WD, Q)
    return W, WD, Q
