# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Campaign statistics from ``campaign.csv``: errors against truth, in units of sigma.

Read column by column (:func:`read_table`), so 10 000 flights cost a few arrays of
10 000 numbers, never the flights' histories. For every parameter state with truth:
the mean and RMS error, the RMS reported sigma and their ratio (near 1 for a consistent
filter), and the fraction of flights whose error lies within 1, 2 and 3 sigma (68.3,
95.4 and 99.7 % for a consistent filter). NEES (``e^T P^-1 e`` over the parameter
states with truth, computed per flight from its full covariance) is compared with the
chi-square distribution of its degrees of freedom: its mean against the 95 % band of
the mean of n draws, and the fraction of flights inside the per-flight 95 % band.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.apps.campaign.flights import PARAMETER_STATES

#: expected fractions within 1, 2, 3 sigma of a normal error
NORMAL_COVERAGE = (0.6826894921370859, 0.9544997361036416, 0.9973002039367398)


def read_table(path: str | Path, columns: Optional[Sequence[str]] = None
               ) -> dict[str, np.ndarray]:
    """
    Read ``campaign.csv`` into one array per column (numbers as float, nan when empty).

    Parameters
    ----------
    path : str or Path
    columns : sequence of str, optional
        Only these (``id`` and ``status`` always).

    Returns
    -------
    dict of ndarray
        ``id`` and ``status`` as object arrays, the others as float.
    """
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        keep = [i for i, c in enumerate(header)
                if columns is None or c in columns or c in ('id', 'status')]
        cols: dict[str, list[Any]] = {header[i]: [] for i in keep}
        for rec in reader:
            for i in keep:
                cols[header[i]].append(rec[i] if i < len(rec) else '')
    out: dict[str, np.ndarray] = {}
    for name, values in cols.items():
        if name in ('id', 'status'):
            out[name] = np.array(values, dtype=object)
        else:
            out[name] = np.array([float(v) if v not in ('', 'None') else math.nan
                                  for v in values], dtype=float)
    return out


def chi2_band(dof: int, n: int = 1, level: float = 0.95) -> tuple[float, float]:
    """
    Return the two-sided ``level`` band of the mean of ``n`` chi-square(dof) draws.

    Parameters
    ----------
    dof, n : int
    level : float

    Returns
    -------
    tuple of float
    """
    from scipy.stats import chi2

    a = (1.0 - level) / 2.0
    k = dof * n
    return float(chi2.ppf(a, k) / n), float(chi2.ppf(1.0 - a, k) / n)


def parameter_errors(table: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """
    Return per parameter state the error, sigma and truth of the ok flights that have it.

    Parameters
    ----------
    table : dict of ndarray
        From :func:`read_table`.

    Returns
    -------
    dict
        State -> ``{'error', 'sigma', 'truth', 'index'}`` (index into the table's rows).
    """
    ok = table['status'] == 'ok'
    out = {}
    for name in PARAMETER_STATES:
        keys = (f'final_{name}', f'sigma_{name}', f'truth_{name}')
        if not all(k in table for k in keys):
            continue
        final, sigma, truth = (table[k] for k in keys)
        use = ok & np.isfinite(final) & np.isfinite(truth) & np.isfinite(sigma) & (sigma > 0)
        if use.any():
            out[name] = {'error': final[use] - truth[use], 'sigma': sigma[use],
                         'truth': truth[use], 'index': np.flatnonzero(use)}
    return out


def _state_stats(err: np.ndarray, sig: np.ndarray) -> dict[str, Any]:
    z = np.abs(err / sig)
    rms_e, rms_s = float(np.sqrt(np.mean(err ** 2))), float(np.sqrt(np.mean(sig ** 2)))
    return {'n': int(err.size), 'mean_error': float(np.mean(err)), 'rms_error': rms_e,
            'rms_sigma': rms_s, 'rms_error_over_sigma': rms_e / rms_s if rms_s > 0 else None,
            'coverage': [float(np.mean(z <= k)) for k in (1, 2, 3)]}


def nees_stats(table: dict[str, np.ndarray]) -> Optional[dict[str, Any]]:
    """
    Return the NEES figures of the ok flights, or None when no flight has truth.

    Parameters
    ----------
    table : dict of ndarray

    Returns
    -------
    dict or None
        ``n``, ``dof`` (the most common), ``mean``, ``band_of_mean`` (95 %),
        ``inside_flight_band`` (fraction of flights inside the per-flight 95 % band).
    """
    if 'nees' not in table:
        return None
    ok = table['status'] == 'ok'
    nees, dof = table['nees'], table['nees_dof']
    use = ok & np.isfinite(nees) & (dof > 0)
    if not use.any():
        return None
    values, counts = np.unique(dof[use].astype(int), return_counts=True)
    k = int(values[np.argmax(counts)])
    x = nees[use & (dof == k)]
    lo, hi = chi2_band(k, 1)
    return {'n': int(x.size), 'dof': k, 'mean': float(np.mean(x)),
            'median': float(np.median(x)), 'band_of_mean': list(chi2_band(k, int(x.size))),
            'flight_band': [lo, hi], 'inside_flight_band': float(np.mean((x >= lo) & (x <= hi)))}


def campaign_stats(path: str | Path) -> dict[str, Any]:
    """
    Return the statistics ``campaign.json`` reports, from ``campaign.csv``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``states`` (per parameter state with truth: errors, sigma, coverage), ``nees``,
        ``expected_coverage``; empty figures when no flight has truth.
    """
    table = read_table(path)
    errors = parameter_errors(table)
    return {'states': {n: _state_stats(e['error'], e['sigma']) for n, e in errors.items()},
            'nees': nees_stats(table), 'expected_coverage': list(NORMAL_COVERAGE)}
