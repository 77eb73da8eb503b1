# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Extended Kalman filter steps as pure functions.

Textbook symbols (as filterpy uses them): state ``x``, covariance ``P``, transition
Jacobian ``F``, process noise ``Q``, measurement Jacobian ``H``, measurement noise
``R``, innovation ``y``, its covariance ``S`` and gain ``K``.

The estimator's measurement is an IRU *interval mean*, a function of the state at the
start of the interval, while the filter carries the state at its end. The update is
therefore made on the start state and carried forward with the transition Jacobian,
which is the stochastic-cloning form of the EKF for such measurements
(:func:`joseph_update` then :func:`predict`): with ``x1 = f(x0)``,

    x0+ = x0 + K y,   P0+ = (I - K H) P (I - K H)^T + K R K^T     (Joseph form)
    x1  = f(x0) + F (x0+ - x0),   P1 = F P0+ F^T + Q.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from kew_estimator.core._jit import jit


def central_difference(fun: Callable, x: np.ndarray, steps: np.ndarray,
                       args: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """
    Value and Jacobian of ``fun`` at ``x`` by central differences, in one batched call.

    Parameters
    ----------
    fun : callable
        ``fun(X, *args)`` maps a batch of states, shape (B, n), to outputs, shape
        (B, m), row by row.
    x : ndarray, shape (n,)
        Point of linearisation.
    steps : ndarray, shape (n,)
        Half-step of each state.
    args : tuple
        Further arguments of ``fun``.

    Returns
    -------
    f0 : ndarray, shape (m,)
        ``fun(x)``.
    J : ndarray, shape (m, n)
        ``d fun / d x``.
    """
    return difference_quotient(fun(perturbation_batch(x, steps), *args), steps)


@jit
def perturbation_batch(x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """
    Rows ``x``, ``x + steps_i e_i`` (i = 0..n-1), ``x - steps_i e_i``: shape (2n+1, n).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Point of linearisation.
    steps : ndarray, shape (n,)
        Half-steps.

    Returns
    -------
    ndarray, shape (2n + 1, n)
    """
    n = x.size
    batch = np.empty((2 * n + 1, n))
    for i in range(2 * n + 1):
        batch[i, :] = x
    for i in range(n):
        batch[1 + i, i] += steps[i]
        batch[1 + n + i, i] -= steps[i]
    return batch


@jit
def difference_quotient(out: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Value and central-difference Jacobian from outputs on :func:`perturbation_batch`.

    Parameters
    ----------
    out : ndarray, shape (2n + 1, m)
        The function on the batch.
    steps : ndarray, shape (n,)
        Half-steps.

    Returns
    -------
    f0 : ndarray, shape (m,)
    J : ndarray, shape (m, n)
    """
    n = steps.size
    m = out.shape[1]
    jac = np.empty((m, n))
    for i in range(n):
        for k in range(m):
            jac[k, i] = (out[1 + i, k] - out[1 + n + i, k]) / (2.0 * steps[i])
    return out[0].copy(), jac


@jit
def symmetrize(P: np.ndarray) -> np.ndarray:
    """Return ``(P + P^T) / 2``."""
    n = P.shape[0]
    out = np.empty((n, n))
    for i in range(n):
        out[i, i] = P[i, i]
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            out[i, j] = v
            out[j, i] = v
    return out


# Small dense products written as loops: for the filter's sizes (n ~ 7..20, m <= 6) a
# compiled loop beats a BLAS call's set-up, and the results are the same to rounding.
@jit
def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Return ``A @ B`` for small 2-D arrays."""
    n, k = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@jit
def vecmat(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Return ``v @ M`` for a small vector and matrix (exact zeros of ``M`` skipped)."""
    k, m = M.shape
    out = np.zeros(m)
    for i in range(k):
        a = v[i]
        for j in range(m):
            b = M[i, j]
            if b != 0.0:
                out[j] += a * b
    return out


@jit
def _plus_product(v: np.ndarray, M: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Return ``v + M w``, the product summed as :func:`matmul` sums it (zeros of M skipped)."""
    out = np.empty(v.size)
    for i in range(v.size):
        acc = 0.0
        for p in range(w.size):
            if M[i, p] != 0.0:
                acc += M[i, p] * w[p]
        out[i] = v[i] + acc
    return out


@jit
def sandwich(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """
    Return the symmetric ``A @ P @ A.T`` for small 2-D arrays (P symmetric).

    Only the non-zero entries of ``A`` are multiplied: the filter's transition Jacobian
    is the identity but for the rate rows, and ``I - K H`` is on every held state. The
    sums run over the same terms in the same order as the dense product's, less exact
    zeros, so for finite numbers the result is the same to the last bit. It is
    symmetric by construction (each pair is computed once).
    """
    return _times_transpose(matmul(A, P), A)


@jit
def _times_transpose(AP: np.ndarray, A: np.ndarray) -> np.ndarray:
    """
    Return the symmetric ``AP @ A.T`` given ``AP = A @ P`` (P symmetric).

    The upper triangle is computed, over the non-zero entries of ``A`` only, and
    mirrored.
    """
    n, k = A.shape
    nz = np.empty((n, k), dtype=np.int64)
    cnt = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = 0
        for p in range(k):
            if A[i, p] != 0.0:
                nz[i, c] = p
                c += 1
        cnt[i] = c
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for c in range(cnt[j]):
                p = nz[j, c]
                acc += AP[i, p] * A[j, p]
            out[i, j] = acc
            out[j, i] = acc
    return out


@jit
def cholesky_solve(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """
    Solve ``S X = B`` for a small symmetric positive definite ``S``.

    Falls back to a general solve when the Cholesky factorisation meets a non-positive
    pivot (``S`` not numerically positive definite).
    """
    m = S.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        d = S[j, j]
        for p in range(j):
            d -= L[j, p] * L[j, p]
        if not d > 0.0:
            return np.linalg.solve(S, B)
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            acc = S[i, j]
            for p in range(j):
                acc -= L[i, p] * L[j, p]
            L[i, j] = acc / L[j, j]
    k = B.shape[1]
    X = np.empty((m, k))
    for c in range(k):
        for i in range(m):
            acc = B[i, c]
            for p in range(i):
                acc -= L[i, p] * X[p, c]
            X[i, c] = acc / L[i, i]
        for i in range(m - 1, -1, -1):
            acc = X[i, c]
            for p in range(i + 1, m):
                acc -= L[p, i] * X[p, c]
            X[i, c] = acc / L[i, i]
    return X


@jit
def decouple(P: np.ndarray, inactive: np.ndarray) -> np.ndarray:
    """
    Zero the cross-covariances of the ``inactive`` states with every other state.

    A block-diagonal part of a positive semi-definite matrix is positive semi-definite,
    so this keeps ``P`` a valid covariance.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Covariance (not modified).
    inactive : ndarray of bool, shape (n,)
        States to decouple.

    Returns
    -------
    ndarray, shape (n, n)
        The decoupled covariance.
    """
    out = P.copy()
    n = P.shape[0]
    for i in range(n):
        if inactive[i]:
            for j in range(n):
                if j != i:
                    out[i, j] = 0.0
                    out[j, i] = 0.0
    return out


@jit
def innovation(z: np.ndarray, hx: np.ndarray, H: np.ndarray, P: np.ndarray,
               R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """
    Innovation, its covariance and the normalised innovation squared.

    Parameters
    ----------
    z, hx : ndarray, shape (m,)
        Measurement and its prediction.
    H : ndarray, shape (m, n)
        Measurement Jacobian.
    P : ndarray, shape (n, n)
        Prior covariance.
    R : ndarray, shape (m, m)
        Measurement noise covariance.

    Returns
    -------
    y : ndarray, shape (m,)
        ``z - h(x)``.
    S : ndarray, shape (m, m)
        ``H P H^T + R``, symmetrised.
    nis : float
        ``y^T S^-1 y``.
    HP : ndarray, shape (m, n)
        ``H P``, which :func:`joseph_update` needs too.
    """
    y = z - hx
    HP = matmul(H, P)
    S = symmetrize(_times_transpose(HP, H) + R)
    w = cholesky_solve(S, y.reshape((y.size, 1)))
    nis = 0.0
    for i in range(y.size):
        nis += y[i] * w[i, 0]
    return y, S, nis, HP


@jit
def joseph_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray,
                  S: np.ndarray, frozen: Optional[np.ndarray] = None,
                  HP: Optional[np.ndarray] = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Kalman update in Joseph form, optionally with some states held (Schmidt-Kalman).

    ``K = P H^T S^-1`` with the rows of held states set to zero, ``x+ = x + K y`` and
    ``P+ = (I - K H) P (I - K H)^T + K R K^T``. The Joseph form is used because it
    keeps ``P+`` symmetric positive semi-definite for *any* gain, and the gain with
    held rows is not the optimal one, for which the short form ``(I - K H) P`` would do.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Prior state.
    P : ndarray, shape (n, n)
        Prior covariance.
    y : ndarray, shape (m,)
        Innovation.
    H : ndarray, shape (m, n)
        Measurement Jacobian.
    R, S : ndarray, shape (m, m)
        Measurement noise and innovation covariances.
    frozen : ndarray of bool, shape (n,), optional
        States the update must not change: their gain rows are zero. Their
        uncertainty still enters ``S`` (they are *considered*, not ignored).
    HP : ndarray, shape (m, n), optional
        ``H P`` as :func:`innovation` returns it (computed here otherwise).

    Returns
    -------
    x, P : ndarray
        Posterior state and covariance.
    K : ndarray, shape (n, m)
        The gain used.
    """
    n = x.size
    if HP is None:
        HP = matmul(H, P)
    K = np.ascontiguousarray(cholesky_solve(S, HP).T)      # S symmetric: (S^-1 H P)^T
    if frozen is not None:
        for i in range(n):
            if frozen[i]:
                K[i, :] = 0.0
    I_KH = -matmul(K, H)
    for i in range(n):
        I_KH[i, i] += 1.0
    return _plus_product(x, K, y), sandwich(I_KH, P) + sandwich(K, R), K


@jit
def predict(x1: np.ndarray, F: np.ndarray, P: np.ndarray, Q: np.ndarray,
            dx0: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Carry a (possibly updated) start state across the interval.

    ``x = f(x0) + F (x0+ - x0)`` and ``P1 = F P0+ F^T + Q``.

    Parameters
    ----------
    x1 : ndarray, shape (n,)
        ``f(x0)``, the propagated linearisation point.
    F : ndarray, shape (n, n)
        Transition Jacobian at ``x0``.
    P : ndarray, shape (n, n)
        Covariance of the start state.
    Q : ndarray, shape (n, n)
        Process noise over the interval.
    dx0 : ndarray, shape (n,), optional
        Correction of the start state by the update, ``x0+ - x0``.

    Returns
    -------
    x, P : ndarray
        State and covariance at the end of the interval.
    """
    x = x1 if dx0 is None else _plus_product(x1, F, dx0)
    return x, sandwich(F, P) + 0.5 * (Q + Q.T)
