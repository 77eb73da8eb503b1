# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The campaign report's figures, drawn from arrays of per-flight numbers (never histories).

Each function returns PNG bytes, drawn with matplotlib's object-oriented Agg API. Every
figure aggregates: histograms and binned statistics read the same for 10 flights and
for 10 000; scatter points become a 2-D histogram past :data:`SCATTER_MAX` flights.
"""
from __future__ import annotations

import io
import math
from typing import Any, Optional

import numpy as np

from kew_estimator.apps.campaign.stats import NORMAL_COVERAGE
from kew_estimator.apps.report.common import display_unit, state_label

#: beyond this many flights, scatter plots become 2-D histograms
SCATTER_MAX = 2000
DPI = 90


def _figure(w: float = 6.4, h: float = 3.6) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=DPI, layout='constrained')


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format='png')
    return buf.getvalue()


def _bins(n: int) -> int:
    return int(np.clip(2.0 * n ** (1.0 / 3.0), 6, 80))


def error_histograms(errors: dict[str, dict[str, np.ndarray]]) -> bytes:
    """
    Return the per-parameter error histograms, each with its normal curve.

    The curve is the mixture of the flights' normals N(0, sigma_i): what the errors
    would look like if every reported sigma were right.

    Parameters
    ----------
    errors : dict
        State -> ``error``, ``sigma`` arrays (SI).
    """
    names = list(errors)
    cols = min(2, len(names)) or 1
    rows = max(1, math.ceil(len(names) / cols))
    fig = _figure(6.4 if cols > 1 else 4.0, 2.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, name in zip(axes, names):
        scale, unit = display_unit(name)
        e, s = errors[name]['error'] * scale, errors[name]['sigma'] * scale
        lim = max(float(np.max(np.abs(e))), 3.5 * float(np.sqrt(np.mean(s ** 2))))
        edges = np.linspace(-lim, lim, _bins(e.size) + 1)
        ax.hist(e, bins=edges, density=True, color='#8fb3d9', edgecolor='#4a6f96', lw=0.5)
        x = np.linspace(-lim, lim, 241)
        # the mixture, in chunks so 10 000 flights never make a 241 x 10 000 matrix at once
        pdf = np.zeros_like(x)
        for i in range(0, s.size, 2048):
            ss = s[i:i + 2048][None, :]
            pdf += np.sum(np.exp(-0.5 * (x[:, None] / ss) ** 2) / (ss * math.sqrt(2 * math.pi)),
                          axis=1)
        ax.plot(x, pdf / s.size, color='#c0392b', lw=1.4, label='from reported σ')
        ax.set_title(f'{state_label(name)} error ({unit})', fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    if names:
        axes[0].legend(fontsize=7, loc='upper right')
    return _png(fig)


def nees_figure(nees: np.ndarray, dof: int, band: tuple[float, float]) -> bytes:
    """
    Return the NEES histogram against the chi-square density of ``dof`` and its 95 % band.

    Parameters
    ----------
    nees : ndarray
        Per flight.
    dof : int
    band : tuple of float
        Per-flight 95 % band.
    """
    from scipy.stats import chi2

    fig = _figure(6.4, 3.2)
    ax = fig.subplots()
    hi = max(float(np.percentile(nees, 99.5)), band[1] * 1.3)
    edges = np.linspace(0.0, hi, _bins(nees.size) + 1)
    clipped = np.minimum(nees, hi)
    ax.hist(clipped, bins=edges, density=True, color='#8fb3d9', edgecolor='#4a6f96', lw=0.5,
            label=f'{nees.size} flights (last bin: ≥ {hi:.3g})')
    x = np.linspace(1e-6, hi, 300)
    ax.plot(x, chi2.pdf(x, dof), color='#c0392b', lw=1.4, label=f'χ²({dof})')
    for b in band:
        ax.axvline(b, color='#555', ls='--', lw=0.9)
    ax.axvline(float(np.mean(nees)), color='#27ae60', lw=1.6, label=f'mean {np.mean(nees):.2f}')
    ax.set_xlabel('NEES = eᵀP⁻¹e over the parameter states with truth', fontsize=8)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=7)
    return _png(fig)


def coverage_figure(stats: dict[str, Any]) -> bytes:
    """
    Return the fraction of flights within 1, 2 and 3 sigma per parameter.

    Parameters
    ----------
    stats : dict
        State -> figures with ``coverage`` (three fractions).
    """
    names = list(stats)
    fig = _figure(6.4, 3.0)
    ax = fig.subplots()
    x = np.arange(len(names))
    colors = ('#4a6f96', '#8fb3d9', '#cfe0f1')
    for k in range(3):
        ax.bar(x + (k - 1) * 0.27, [stats[n]['coverage'][k] for n in names], 0.25,
               color=colors[k], edgecolor='#333', lw=0.4, label=f'{k + 1}σ')
        ax.axhline(NORMAL_COVERAGE[k], color='#c0392b', ls='--', lw=0.8)
    ax.set_xticks(x, [state_label(n) for n in names], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel('fraction of flights', fontsize=8)
    ax.legend(fontsize=7, ncol=3, loc='lower right')
    ax.tick_params(labelsize=7)
    return _png(fig)


def rms_figure(stats: dict[str, Any]) -> bytes:
    """
    Return RMS error against RMS reported sigma per parameter (display units).

    Parameters
    ----------
    stats : dict
        State -> figures with ``rms_error`` and ``rms_sigma``.
    """
    names = list(stats)
    fig = _figure(6.4, 3.0)
    ax = fig.subplots()
    x = np.arange(len(names))
    ratio = [stats[n]['rms_error'] / stats[n]['rms_sigma'] for n in names]
    ax.bar(x, ratio, 0.5, color='#8fb3d9', edgecolor='#333', lw=0.4)
    ax.axhline(1.0, color='#c0392b', ls='--', lw=0.9, label='consistent: RMS error = RMS σ')
    ax.set_xticks(x, [state_label(n) for n in names], fontsize=8)
    ax.set_ylabel('RMS error / RMS σ', fontsize=8)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=7)
    return _png(fig)


def _scatter(ax: Any, x: np.ndarray, z: np.ndarray) -> None:
    """Points for a few flights, a 2-D histogram for many; binned mean |z| on top."""
    if x.size <= SCATTER_MAX:
        ax.plot(x, z, '.', ms=3 if x.size > 200 else 5, alpha=0.6, color='#4a6f96')
    else:
        ax.hist2d(x, np.clip(z, -5, 5), bins=(40, 40), cmap='Blues', cmin=1)
    # bins of equal count; with few flights a bin's RMS is noise, not a trend
    edges = np.unique(np.quantile(x, np.linspace(0, 1, 9)))
    if edges.size > 2 and x.size >= 40:
        idx = np.clip(np.searchsorted(edges, x, side='right') - 1, 0, edges.size - 2)
        centres = 0.5 * (edges[:-1] + edges[1:])
        rms = [float(np.sqrt(np.mean(z[idx == i] ** 2))) if np.any(idx == i) else np.nan
               for i in range(edges.size - 1)]
        ax.plot(centres, rms, '-o', color='#c0392b', ms=3, lw=1.2, label='RMS in bin')
    for s in (-2, 2):
        ax.axhline(s, color='#777', ls=':', lw=0.7)
    ax.tick_params(labelsize=7)


def dependence_figure(errors: dict[str, dict[str, np.ndarray]], duty: np.ndarray,
                      which: str) -> Optional[bytes]:
    """
    Return the normalised errors against the divert duty or against the truth magnitude.

    Parameters
    ----------
    errors : dict
        State -> ``error``, ``sigma``, ``truth``, ``index`` arrays.
    duty : ndarray
        Divert-1 duty per table row (nan when unknown).
    which : str
        ``duty`` or ``truth``.

    Returns
    -------
    bytes or None
        None when there is nothing to plot (no duty known).
    """
    names = list(errors)
    cols = min(2, len(names)) or 1
    rows = max(1, math.ceil(len(names) / cols))
    fig = _figure(6.4, 2.4 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    drew = False
    for ax, name in zip(axes, names):
        e = errors[name]
        z = e['error'] / e['sigma']
        if which == 'duty':
            x = duty[e['index']]
            label = 'divert-1 duty'
        else:
            scale, unit = display_unit(name)
            x = np.abs(e['truth']) * scale
            label = f'|true {state_label(name)}| ({unit})'
        use = np.isfinite(x)
        if use.sum() < 2:
            ax.set_visible(False)
            continue
        _scatter(ax, x[use], z[use])
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel(f'{state_label(name)} error / σ', fontsize=8)
        drew = True
    for ax in axes[len(names):]:
        ax.set_visible(False)
    return _png(fig) if drew else None
