# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The report's statistics over every sample, and the decimation of the plotted curves.

Statistics (whiteness, NIS) use every sample; only the plotted curves are decimated,
by keeping the minimum and maximum of each of about 1500 bins, so peaks survive.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.apps.report.common import AXES6, PLOT_BINS, WHITENESS_LAGS
from kew_estimator.apps.report.inputs import Flight


def chi2_interval(dof: float, prob: float = 0.95) -> tuple[float, float]:
    """
    Two-sided chi-square interval.

    Parameters
    ----------
    dof : float
        Degrees of freedom (> 0).
    prob : float
        Probability inside.

    Returns
    -------
    (float, float)
        Lower and upper quantiles.
    """
    from scipy.special import chdtri

    a = 0.5 * (1.0 - prob)
    return float(chdtri(dof, 1.0 - a)), float(chdtri(dof, a))


def autocorrelation(e: np.ndarray, lags: Sequence[int]) -> tuple[list[float], int]:
    """
    Sample autocorrelation of a sequence with gaps (NaN), at the given lags.

    ``rho(k) = c(k) / c(0)`` with ``c(k)`` the mean product of the deviations from the
    mean over the pairs ``(i, i + k)`` whose two members are both present and ``c(0)``
    the variance.

    Parameters
    ----------
    e : ndarray, shape (N,)
        The sequence (normalised innovations), NaN where absent.
    lags : sequence of int
        Lags in samples.

    Returns
    -------
    list of float
        rho at each lag (NaN when no pair).
    int
        Number of samples present.
    """
    ok = np.isfinite(e)
    n = int(ok.sum())
    if n < 2:
        return [math.nan] * len(lags), n
    x = np.where(ok, e - e[ok].mean(), 0.0)
    var = float(np.dot(x, x)) / n
    out = []
    for k in lags:
        if k >= e.size or var <= 0.0:
            out.append(math.nan)
            continue
        both = ok[:-k] & ok[k:]
        m = int(both.sum())
        out.append(float(np.dot(x[:-k][both], x[k:][both])) / m / var if m else math.nan)
    return out, n


@dataclass
class Stats:
    """Statistics of the innovations and NIS over every sample."""

    whiteness: list[dict[str, Any]]
    nis_mean_per_dof: float
    nis_band: tuple[float, float]
    nis_outside_frac: float
    nis_samples: int
    nis_below_frac: float = math.nan
    nis_above_frac: float = math.nan


#: |rho(1)| from which the innovations count as correlated in time for the verdict: the
#: 95 % white-noise bound (0.06 at 1000 samples) flags effects too small to matter
RHO_NOTABLE = 0.3


@dataclass
class Consistency:
    """
    One verdict on the filter's consistency, with its reason, for the signer.

    Attributes
    ----------
    verdict : str
        ``consistent``, ``conservative``, ``optimistic`` or ``unknown``.
    level : str
        ``good``, ``bad`` or ``none`` (css class).
    title : str
        The verdict in words.
    reason : str
        Why, from the NIS.
    notes : list of str
        What qualifies it: correlated innovations, errors against truth.
    """

    verdict: str
    level: str
    title: str
    reason: str
    notes: list[str]


def consistency(st: Stats, errors_sigma: Optional[dict[str, Any]] = None) -> Consistency:
    """
    Judge whether the filter's σ describe its errors, from the NIS and the whiteness.

    The time-averaged NIS per degree of freedom against its 95 % χ² band decides:
    inside, consistent; below, conservative (the σ are upper bounds: the noise the
    filter assumes is larger than the errors seen, acceptable for sign-off); above,
    optimistic (the errors are larger than the σ say: not acceptable without review).
    Correlated innovations and, for a simulated flight, the errors against truth are
    given as notes.

    Parameters
    ----------
    st : Stats
        Innovation and NIS statistics.
    errors_sigma : dict, optional
        State name to (estimate - truth) / σ, for a simulated flight.

    Returns
    -------
    Consistency
    """
    lo, hi = st.nis_band
    m = st.nis_mean_per_dof
    if not math.isfinite(m):
        return Consistency('unknown', 'none', 'NO NIS', 'no sample had an innovation', [])
    shares = (f'{100 * st.nis_below_frac:.1f} % of the samples lie below their per-sample '
              f'χ² 95 % band and {100 * st.nis_above_frac:.1f} % above it (2.5 % expected '
              'each)')
    band = f'time-averaged NIS per degree of freedom {m:.3f}, 95 % band {lo:.3f} – {hi:.3f}'
    if m > hi:
        out = Consistency('optimistic', 'bad', 'OPTIMISTIC: σ understate the errors',
                          f"{band}: above it. The errors are larger than the filter's σ "
                          f'allow; do not rely on these σ without review. {shares}.', [])
    elif m < lo:
        out = Consistency('conservative', 'good', 'CONSERVATIVE: σ are upper bounds',
                          f'{band}: below it. The noise the filter assumes is larger than '
                          f'the errors seen, so the reported σ overstate the uncertainty. '
                          f'{shares}.', [])
    else:
        out = Consistency('consistent', 'good', 'CONSISTENT', f'{band}: inside it. {shares}.',
                          [])
    rho1 = [(abs(r['rho'][0]), r['axis']) for r in st.whiteness
            if r['rho'] and math.isfinite(r['rho'][0])]
    notable = [a for v, a in rho1 if v > RHO_NOTABLE]
    if notable:
        top, axis = max(rho1)
        out.notes.append(
            f'Innovations correlated in time on {len(notable)} of {len(rho1)} measurements '
            f'(largest |ρ(1)| {top:.2f}, {_axis_label(axis)}): the white-noise measurement '
            'model does not describe them (structural vibration, IRU lag, thrust timing), '
            'and the χ² band assumes it does.')
    elif rho1:
        out.notes.append(f'Innovations close to white: every |ρ(1)| is at most '
                         f'{max(rho1)[0]:.2f}.')
    errs = [(abs(float(v)), k) for k, v in (errors_sigma or {}).items()
            if v is not None and math.isfinite(float(v))]
    if errs:
        top, name = max(errs)
        out.notes.append(f'Against truth (simulated flight): the largest |error| / σ is '
                         f'{top:.2f} ({name}).')
    return out


def _axis_label(axis: str) -> str:
    return axis if axis in 'pqr' else f'f_{axis[1]}'


def innovation_stats(fl: Flight) -> Stats:
    """
    Whiteness of each measurement's normalised innovation and the NIS consistency.

    Parameters
    ----------
    fl : Flight
        Full-rate columns.

    Returns
    -------
    Stats
        Per channel: samples used, mean and rms of ``innovation / sigma_S``, rho at
        :data:`WHITENESS_LAGS` and the 95 % white-noise bound ``1.96 / sqrt(N)``; NIS
        time average per degree of freedom with its 95 % band, share of samples outside
        the per-sample 95 % band.
    """
    rows = []
    for a in AXES6:
        if not (fl.has(f'innov_{a}') and fl.has(f'innov_sigma_{a}')):
            continue
        s = fl[f'innov_sigma_{a}']
        with np.errstate(invalid='ignore', divide='ignore'):
            e = np.where(np.isfinite(s) & (s > 0), fl[f'innov_{a}'] / s, np.nan)
        rho, n = autocorrelation(e, WHITENESS_LAGS)
        ok = np.isfinite(e)
        rows.append({'axis': a, 'n': n,
                     'mean': float(e[ok].mean()) if n else math.nan,
                     'rms': float(np.sqrt(np.mean(e[ok] ** 2))) if n else math.nan,
                     'rho': rho, 'bound': 1.96 / math.sqrt(n) if n else math.nan})
    nis = fl['nis'] if fl.has('nis') else np.array([])
    dof = fl['nis_dof'] if fl.has('nis_dof') else np.array([])
    ok = np.isfinite(nis) & (dof > 0) if nis.size else np.zeros(0, dtype=bool)
    if ok.any():
        tot = float(dof[ok].sum())
        lo, hi = chi2_interval(tot)
        below = above = 0
        for d in np.unique(dof[ok]):
            sel = ok & (dof == d)
            plo, phi = chi2_interval(float(d))
            below += int((nis[sel] < plo).sum())
            above += int((nis[sel] > phi).sum())
        n = int(ok.sum())
        return Stats(rows, float(nis[ok].sum()) / tot, (lo / tot, hi / tot),
                     (below + above) / n, n, below / n, above / n)
    return Stats(rows, math.nan, (math.nan, math.nan), math.nan, 0)


def intervals(mask: np.ndarray, t: np.ndarray, period: float,
              merge: float = 0.0) -> list[tuple[float, float]]:
    """
    Time intervals ``(start, width)`` where ``mask`` holds; sample i covers ``t_i - T .. t_i``.

    Parameters
    ----------
    mask : ndarray of bool, shape (N,)
        Per-sample condition.
    t : ndarray, shape (N,)
        Sample (interval end) times, s.
    period : float
        Sample period T, s.
    merge : float
        Gaps shorter than this are closed (plot resolution), s.

    Returns
    -------
    list of (float, float)
        For ``broken_barh``.
    """
    if not mask.any():
        return []
    m = mask.astype(np.int8)
    d = np.diff(np.concatenate(([0], m, [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    t0 = t[starts] - period
    t1 = t[ends]
    if merge > 0.0 and t0.size > 1:
        keep = np.concatenate(([True], t0[1:] - t1[:-1] > merge))
        t0 = t0[keep]
        t1 = np.maximum.reduceat(t1, np.flatnonzero(keep))
    return list(zip(t0.tolist(), (t1 - t0).tolist()))


def decimate_index(y: np.ndarray, bins: int = PLOT_BINS) -> np.ndarray:
    """
    Return the indices of the minimum and maximum of ``y`` in each of ``bins`` bins.

    Parameters
    ----------
    y : ndarray, shape (N,)
        Curve (NaN allowed).
    bins : int
        Number of bins.

    Returns
    -------
    ndarray of int
        Sorted indices (all of them when N <= 2 bins), first and last included.
    """
    n = y.size
    if n <= 2 * bins:
        return np.arange(n)
    k = n // bins
    m = k * bins
    Y = y[:m].reshape(bins, k)
    fin = np.isfinite(Y)
    imin = np.argmin(np.where(fin, Y, np.inf), axis=1)
    imax = np.argmax(np.where(fin, Y, -np.inf), axis=1)
    off = np.arange(bins) * k
    idx = np.concatenate((imin + off, imax + off, np.arange(m, n), [0, n - 1]))
    return np.unique(idx)
