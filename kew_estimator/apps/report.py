# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator report DIR``: the post-flight report of a reduction, for sign-off.

Reads ``DIR/summary.json`` and streams the columns it needs from ``DIR/estimates.csv``
(both written by ``kew-estimator reduce``) and writes

- ``DIR/report/*.png``: the figures (the seed's Figs 3-10 for this flight, the adaptive
  switch's divert-force comparison, innovations, NIS, rates, mass and inertia);
- ``DIR/report.html``: one self-contained page (inline CSS, the PNGs as base64 data
  URIs, no network asset) with a header (bag, parameter file and sha256, tool version,
  dates, completeness), the summary tables (estimates ± 1-sigma, relative sigma,
  correlation with ``|rho| > 0.9`` flagged, innovation whiteness, NIS consistency,
  samples processed and rejected by reason, the parameter file) and the figures.

Every file is written to a temporary name and moved into place with ``os.replace``;
``report.html`` comes last, so it never refers to a figure that is not there.

Statistics (whiteness, NIS) use every sample; only the plotted curves are decimated,
by keeping the minimum and maximum of each of about 1500 bins, so peaks survive.
When ``summary.json`` carries a ``truth`` block the true values are overlaid, and a
``<bag>.truth.npz`` beside the truth file adds true rates, mass, inertia and divert
thrust histories.

Exit status of ``main``: 0 report written; 1 ``DIR`` is not a reduction or the report
could not be written (one line on stderr); 2 usage error.
"""
from __future__ import annotations

import argparse
import base64
import datetime as _dt
import hashlib
import html
import io
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import numpy as np

from kew_estimator import __version__

PROG = 'kew-estimator report'
EXIT_OK, EXIT_FAIL = 0, 1
HTML_NAME = 'report.html'
FIG_DIR = 'report'
#: plotted points per curve are about twice this (min and max per bin)
PLOT_BINS = 1500
#: lags of the innovation autocorrelation in the whiteness table
WHITENESS_LAGS = (1, 2, 3, 4, 5)
#: |rho| above which a correlation is flagged
CORR_FLAG = 0.9
#: moving window of the averaged NIS, s
NIS_WINDOW = 1.0

CG_NAMES = ('x_cg', 'y_cg', 'z_cg')
RATE_NAMES = ('p', 'q', 'r')
MISALIGNMENT_NAMES = ('dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3', 'dphi3', 'dpsi4',
                      'dphi4')
AXES6 = ('p', 'q', 'r', 'fx', 'fy', 'fz')
MODE_CODES = {'active': 0, 'off': 1, 'frozen': 2}
MODE_TEXT = {
    'active': 'a divert thruster whose parameters are estimated produces thrust (valve '
              'model): c.g. and that thruster\'s misalignments are updated with all six '
              'IRU rows',
    'off': 'no estimated divert thruster fires: only the body rates are updated; c.g. and '
           'misalignments are held, their cross-covariances reset (seed modifications 1, 2)',
    'frozen': 'timing mismatch declared by the adaptive switch (accelerometer-implied '
              'divert force differs from the valve model by more than the bound): c.g. '
              'and misalignments frozen, only the gyro rows update the rates '
              '(seed modification 3)',
}

# one colour per meaning, in every figure
C_EST = '#1f4e79'
C_BAND1 = '#5b9bd5'
C_TRUTH = '#c00000'
C_DIVERT = '#bfbfbf'
C_FROZEN = '#f4a300'
C_PRED = '#1f4e79'
C_IMPL = '#e07b00'
C_BOUND = '#c00000'
C_MIS = '#404040'
C_DOF3 = '#e07b00'

#: display unit per state: (scale from SI, unit label)
UNITS = {'p': (1e3, 'mrad/s'), 'q': (1e3, 'mrad/s'), 'r': (1e3, 'mrad/s'),
         'x_cg': (1e3, 'mm'), 'y_cg': (1e3, 'mm'), 'z_cg': (1e3, 'mm')}
SI_UNITS = {'p': 'rad/s', 'q': 'rad/s', 'r': 'rad/s', 'x_cg': 'm', 'y_cg': 'm', 'z_cg': 'm'}
LABELS = {'p': 'p', 'q': 'q', 'r': 'r', 'x_cg': 'x_cg', 'y_cg': 'y_cg', 'z_cg': 'z_cg',
          'dtheta1': 'Δθ1', 'dphi1': 'Δφ1', 'dpsi2': 'Δψ2', 'dphi2': 'Δφ2',
          'dtheta3': 'Δθ3', 'dphi3': 'Δφ3', 'dpsi4': 'Δψ4', 'dphi4': 'Δφ4'}
REJECT_REASONS = ('non_finite', 'duplicate', 'out_of_order', 'gated')
#: arrays of ``<bag>.truth.npz`` the figures use (the others are not decompressed)
_TRUTH_KEYS = ('t', 'mass', 'inertia', 'thrust', 'estimate_time', 'estimate_rates')
DIVERT_AXES = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                        [0.0, -1.0, 0.0]])


class ReportError(RuntimeError):
    """The folder is not a reduction, or the report could not be written."""


def _unit(name: str) -> tuple[float, str]:
    """Return the display scale and unit of a state (misalignments in mrad)."""
    if name in MISALIGNMENT_NAMES:
        return 1e3, 'mrad'
    if name.startswith('flex_'):
        return 1e6, 'µrad'
    if name.startswith('flexv_'):
        return 1e3, 'mm/s'
    return UNITS.get(name, (1.0, _si_unit(name)))


def _si_unit(name: str) -> str:
    if name in MISALIGNMENT_NAMES or name.startswith('flex_'):
        return 'rad'
    if name.startswith('torque_'):
        return 'N m'
    if name.startswith('flexv_'):
        return 'm/s'
    return SI_UNITS.get(name, '-')


def _label(name: str) -> str:
    return LABELS.get(name, name)


# --- inputs ------------------------------------------------------------------------------

@dataclass
class Flight:
    """
    The columns of ``estimates.csv`` the report uses, at full rate.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Estimate time, s from ``t0``.
    t0 : float
        Estimate time of the first record, s on the input clock.
    cols : dict of str to ndarray
        Numeric columns by CSV name; ``mode`` holds the codes of :data:`MODE_CODES`.
    """

    t: np.ndarray
    t0: float
    cols: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """Return a column by its CSV name."""
        return self.cols[name]

    def has(self, name: str) -> bool:
        """Whether the CSV had the column."""
        return name in self.cols


def _mode_code(text: str) -> float:
    return float(MODE_CODES.get(text.strip(), -1))


def read_estimates(path: Path, wanted: Iterable[str]) -> Flight:
    """
    Stream the wanted columns of ``estimates.csv`` into arrays.

    Parameters
    ----------
    path : Path
        The CSV.
    wanted : iterable of str
        Column names (missing ones are skipped); ``t`` and ``mode`` are always read.

    Returns
    -------
    Flight
        The columns, full rate.

    Raises
    ------
    ReportError
        When the file is unreadable, has no ``t`` column or no rows.
    """
    try:
        fh = path.open('r', encoding='utf-8', newline='')
    except OSError as exc:
        raise ReportError(f'{path}: cannot read ({exc.strerror})') from None
    with fh:
        header = fh.readline().strip().split(',')
        index = {name: i for i, name in enumerate(header)}
        if 't' not in index or 'mode' not in index:
            raise ReportError(f'{path}: not an estimates.csv (no t/mode columns)')
        names = ['t', 'mode'] + [w for w in dict.fromkeys(wanted)
                                 if w in index and w not in ('t', 'mode')]
        usecols = [index[n] for n in names]
        try:
            # loadtxt reads the file in blocks and keeps only these columns
            data = np.loadtxt(fh, delimiter=',', usecols=usecols, ndmin=2,
                              converters={index['mode']: _mode_code}, dtype=float)
        except ValueError as exc:
            raise ReportError(f'{path}: malformed row ({exc})') from None
    if data.shape[0] == 0:
        raise ReportError(f'{path}: no rows')
    cols = {n: np.ascontiguousarray(data[:, i]) for i, n in enumerate(names)}
    t_abs = cols.pop('t')
    t0 = float(t_abs[0])
    return Flight(t=t_abs - t0, t0=t0, cols=cols)


def load_summary(out_dir: Path) -> dict[str, Any]:
    """
    Read ``summary.json`` of a reduction.

    Parameters
    ----------
    out_dir : Path
        The reduction's output folder.

    Returns
    -------
    dict
        Its content.

    Raises
    ------
    ReportError
        When the folder or the file is missing or not a reduction summary.
    """
    if not out_dir.is_dir():
        raise ReportError(f'{out_dir}: no such reduction folder')
    path = out_dir / 'summary.json'
    try:
        doc = json.loads(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise ReportError(f'{out_dir}: no summary.json (not a reduction output folder)') \
            from None
    except (OSError, ValueError) as exc:
        raise ReportError(f'{path}: unreadable ({exc})') from None
    if not isinstance(doc, dict) or not all(isinstance(doc.get(k), dict)
                                            for k in ('final', 'sigma', 'samples')):
        raise ReportError(f'{path}: not a reduction summary (final/sigma/samples missing)')
    return doc


def _sha256(path: Path) -> Optional[str]:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


@dataclass
class ParamInfo:
    """What the report knows about the parameter file of the reduction."""

    path: str
    sha256: str
    status: str                 # 'verified', 'mismatch', 'unavailable'
    text: Optional[str] = None
    params: Any = None          # kew_estimator.core.params.Params when it could be loaded


def _param_info(summary: dict[str, Any], params: Any) -> ParamInfo:
    """Find, verify (sha256) and, when possible, load the run's parameter file."""
    rec = summary.get('params') or {}
    path = str(rec.get('path') or '')
    sha = str(rec.get('sha256') or '')
    obj = None
    if params is not None and not isinstance(params, (str, os.PathLike)):
        obj = params
        path = path or str(getattr(params, 'source_path', '') or '')
        candidate = Path(getattr(params, 'source_path', '') or path)
    else:
        candidate = Path(params) if params is not None else Path(path)
    info = ParamInfo(path=path, sha256=sha, status='unavailable', params=obj)
    if not str(candidate) or not candidate.is_file():
        return info
    digest = _sha256(candidate)
    if digest is None:
        return info
    info.status = 'verified' if digest == sha else 'mismatch'
    if info.status == 'mismatch':
        info.path = f'{path} (compared with {candidate}, sha256 {digest})'
    try:
        info.text = candidate.read_text(encoding='utf-8', errors='replace')
    except OSError:
        pass
    if info.params is None and info.status == 'verified':
        try:
            from kew_estimator.core.params import load_params

            info.params = load_params(candidate)
        except Exception:  # noqa: BLE001 - the report works without it
            info.params = None
    return info


def _truth_history(summary: dict[str, Any], out_dir: Path,
                   bag: Optional[Path]) -> tuple[Optional[dict[str, np.ndarray]], float]:
    """
    Load ``<bag>.truth.npz`` when it lies beside the truth file the reduction used.

    Returns
    -------
    dict or None
        The arrays.
    float
        ``start_time_ns`` of the truth file in s (0 when unknown).
    """
    cands = []
    tf = summary.get('truth_file')
    if tf:
        for base in (Path(tf), out_dir / tf):
            cands.append((base, base.with_name(base.name.replace('.truth.json', '.truth.npz'))))
    if bag is not None:
        b = Path(str(bag).rstrip('/'))
        cands.append((b.with_name(b.name + '.truth.json'), b.with_name(b.name + '.truth.npz')))
    for js, npz in cands:
        if npz.is_file():
            start = 0.0
            try:
                start = float(json.loads(js.read_text()).get('start_time_ns', 0)) * 1e-9
            except (OSError, ValueError, AttributeError, TypeError):
                pass
            try:
                with np.load(npz) as d:
                    return {k: d[k] for k in _TRUTH_KEYS if k in d.files}, start
            except (OSError, ValueError):
                return None, 0.0
    return None, 0.0


# --- statistics (full rate) --------------------------------------------------------------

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
        outside = 0
        for d in np.unique(dof[ok]):
            sel = ok & (dof == d)
            plo, phi = chi2_interval(float(d))
            outside += int(((nis[sel] < plo) | (nis[sel] > phi)).sum())
        return Stats(rows, float(nis[ok].sum()) / tot, (lo / tot, hi / tot),
                     outside / int(ok.sum()), int(ok.sum()))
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


# --- figures -----------------------------------------------------------------------------

@dataclass
class Figure:
    """One rendered figure."""

    name: str
    title: str
    caption: str
    png: bytes


class _Plotter:
    """Draws the report's figures with the object-oriented Agg API (no pyplot state)."""

    def __init__(self, fl: Flight, summary: dict[str, Any], period: float,
                 divert_on: np.ndarray, truth_hist: Optional[dict[str, np.ndarray]],
                 truth_t0: float) -> None:
        import matplotlib

        matplotlib.use('Agg', force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure as MplFigure

        self._canvas = FigureCanvasAgg
        self._figure = MplFigure
        self.fl = fl
        self.summary = summary
        self.truth = summary.get('truth') or {}
        self.period = period
        span = float(fl.t[-1] - fl.t[0]) + period if fl.t.size else 1.0
        self.span = span
        merge = span / 2000.0
        self.div_iv = intervals(divert_on, fl.t, period, merge)
        self.frz_iv = intervals(fl['mode'] == MODE_CODES['frozen'], fl.t, period, merge)
        self.hist = truth_hist
        self.hist_dt = truth_t0 - fl.t0

    # -- helpers
    def new(self, rows: int, cols: int = 1, height: float = 2.3, sharex: bool = True) -> Any:
        h = 1.0 + height * rows
        fig = self._figure(figsize=(11.0, h), dpi=100)
        # fixed margins (inches): a layout engine costs more than drawing the data
        top, bottom, gap = 0.62, 0.78, 0.55
        axes_h = (h - top - bottom - (rows - 1) * gap) / rows
        fig.subplots_adjust(left=0.075 if cols == 1 else 0.07, right=0.985,
                            top=1.0 - top / h, bottom=bottom / h, hspace=gap / axes_h,
                            wspace=0.2)
        axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
        for ax in axes.flat:
            ax.grid(True, color='#e6e6e6', linewidth=0.6)
            ax.set_axisbelow(True)
            ax.tick_params(labelsize=8)
        return fig, axes

    def shade(self, ax: Any) -> None:
        tr = ax.get_xaxis_transform()
        if self.div_iv:
            ax.broken_barh(self.div_iv, (0, 1), transform=tr, facecolors=C_DIVERT,
                           alpha=0.35, linewidth=0, zorder=0)
        if self.frz_iv:
            ax.broken_barh(self.frz_iv, (0, 1), transform=tr, facecolors=C_FROZEN,
                           alpha=0.35, linewidth=0, zorder=0.5)

    def legend(self, fig: Any, items: Sequence[str]) -> None:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        proto = {
            'estimate': Line2D([], [], color=C_EST, linewidth=1.2),
            '±1σ': Patch(facecolor=C_BAND1, alpha=0.45),
            '±3σ': Patch(facecolor=C_BAND1, alpha=0.18),
            'truth': Line2D([], [], color=C_TRUTH, linewidth=1.2, linestyle='--'),
            'valve model (predicted)': Line2D([], [], color=C_PRED, linewidth=1.0),
            'accelerometer-implied': Line2D([], [], color=C_IMPL, linewidth=1.0),
            'switching bound': Line2D([], [], color=C_BOUND, linewidth=1.0,
                                      linestyle='--'),
            '|implied - predicted|': Line2D([], [], color=C_MIS, linewidth=1.0),
            'innovation': Line2D([], [], color=C_EST, linewidth=0.8),
            '±2σ from S': Patch(facecolor=C_BAND1, alpha=0.35),
            'NIS, 6 rows': Line2D([], [], color=C_EST, marker='.', linestyle='none'),
            'NIS, 3 rows (frozen)': Line2D([], [], color=C_DOF3, marker='.',
                                           linestyle='none'),
            'χ² 95 % band': Line2D([], [], color='k', linewidth=0.9, linestyle=':'),
            'divert on (valve model)': Patch(facecolor=C_DIVERT, alpha=0.5),
            'frozen (adaptive switch)': Patch(facecolor=C_FROZEN, alpha=0.5),
        }
        if not self.frz_iv:
            items = [i for i in items if i != 'frozen (adaptive switch)']
        if not self.div_iv:
            items = [i for i in items if i != 'divert on (valve model)']
        ncols = min(len(items), 6)
        lines = -(-len(items) // ncols)
        if lines > 1:
            h = fig.get_figheight()
            fig.subplots_adjust(bottom=(0.78 + 0.2 * (lines - 1)) / h)
        fig.legend([proto[i] for i in items], items, loc='lower center', ncols=ncols,
                   fontsize=8, frameon=False, bbox_to_anchor=(0.5, 0.0))

    def finish(self, fig: Any, title: str, xlabel: str = 'time from first estimate [s]'
               ) -> bytes:
        fig.suptitle(title, fontsize=11, fontweight='bold', x=0.01, ha='left',
                     y=1.0 - 0.12 / fig.get_figheight(), va='top')
        for ax in fig.axes:
            if ax.get_subplotspec().is_last_row():
                ax.set_xlabel(xlabel, fontsize=9)
        self._canvas(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format='png', dpi=100, metadata={'Software': None})
        return buf.getvalue()

    def truth_line(self, ax: Any, value: float) -> None:
        ax.axhline(value, color=C_TRUTH, linestyle='--', linewidth=1.2, zorder=3)

    def hist_t(self, key: str = 't') -> np.ndarray:
        return self.hist[key] + self.hist_dt

    # -- figures
    def states(self, names: Sequence[str], title: str, bands: bool = True) -> bytes:
        fl = self.fl
        fig, axes = self.new(len(names))
        for ax, name in zip(axes[:, 0], names):
            scale, unit = _unit(name)
            x = fl[name] * scale
            s = fl[f'sigma_{name}'] * scale
            idx = decimate_index(x)
            t = fl.t[idx]
            self.shade(ax)
            if bands:
                for k, alpha in ((3, 0.18), (1, 0.45)):
                    ax.fill_between(t, x[idx] - k * s[idx], x[idx] + k * s[idx],
                                    color=C_BAND1, alpha=alpha, linewidth=0, zorder=1)
            ax.plot(t, x[idx], color=C_EST, linewidth=1.1, zorder=2)
            if name in self.truth:
                self.truth_line(ax, self.truth[name] * scale)
            elif name in ('p', 'q', 'r') and self.hist is not None \
                    and 'estimate_rates' in self.hist:
                ht = self.hist['estimate_time'] - fl.t0
                hv = self.hist['estimate_rates'][:, 'pqr'.index(name)] * scale
                hi = decimate_index(hv)
                ax.plot(ht[hi], hv[hi], color=C_TRUTH, linestyle='--', linewidth=1.0,
                        zorder=3)
            ax.set_ylabel(f'{_label(name)} [{unit}]', fontsize=9)
            ax.set_title(f'{_label(name)} estimate [{unit}]', fontsize=9, loc='left')
            _zoom_to_band(ax, x, s, self.truth.get(name, math.nan) * scale)
        has_truth = any(n in self.truth for n in names) or (
            names[0] == 'p' and self.hist is not None and 'estimate_rates' in self.hist)
        self.legend(fig, ['estimate', '±1σ', '±3σ'] + (['truth'] if has_truth else [])
                    + ['divert on (valve model)', 'frozen (adaptive switch)'])
        return self.finish(fig, title)

    def variances(self, names: Sequence[str], title: str) -> bytes:
        fl = self.fl
        fig, axes = self.new(1, height=3.2)
        ax = axes[0, 0]
        self.shade(ax)
        styles = ('-', '--', ':', '-.')
        colours = (C_EST, C_IMPL, '#2e7d32', '#7030a0')
        from matplotlib.lines import Line2D

        handles = []
        for i, name in enumerate(names):
            scale, unit = _unit(name)
            v = (fl[f'sigma_{name}'] * scale) ** 2
            idx = decimate_index(v)
            ax.plot(fl.t[idx], v[idx], color=colours[i % 4], linestyle=styles[i % 4],
                    linewidth=1.2)
            handles.append(Line2D([], [], color=colours[i % 4], linestyle=styles[i % 4]))
        unit = _unit(names[0])[1]
        ax.set_yscale('log')
        ax.set_ylabel(f'variance [{unit}²]', fontsize=9)
        ax.set_title('error variance P_ii of ' + ', '.join(_label(n) for n in names)
                     + f' [{unit}²]', fontsize=9, loc='left')
        ax.legend(handles, [_label(n) for n in names], fontsize=8, loc='upper right')
        self.legend(fig, ['divert on (valve model)', 'frozen (adaptive switch)'])
        return self.finish(fig, title)

    def divert(self, title: str, window: Optional[tuple[float, float]] = None) -> bytes:
        fl = self.fl
        axes_shown = [a for a in 'xyz' if fl.has(f'divert_pred_{a}')]
        fig, axes = self.new(len(axes_shown) + 1, height=2.0 if window is None else 2.2)
        sel = np.ones(fl.t.size, dtype=bool) if window is None else \
            (fl.t >= window[0]) & (fl.t <= window[1])
        t_all = fl.t[sel]
        truth_f = None
        if self.hist is not None and 'thrust' in self.hist:
            ht = self.hist_t()
            hsel = (ht >= t_all[0] - self.period) & (ht <= t_all[-1]) if t_all.size else \
                np.zeros(ht.size, dtype=bool)
            truth_f = (ht[hsel], self.hist['thrust'][hsel, 4:8] @ DIVERT_AXES)
        if window is None:
            tt = t_all
            draw = _plot_line
        else:
            # full rate: each value is the mean over the IRU interval ending at t
            tt = t_all - self.period
            draw = _plot_steps
        for ax, a in zip(axes[:-1, 0], axes_shown):
            pred = fl[f'divert_pred_{a}'][sel]
            impl = fl[f'divert_implied_{a}'][sel]
            self.shade(ax)
            idx = np.unique(np.concatenate((decimate_index(pred), decimate_index(impl))))
            draw(ax, tt[idx], pred[idx], color=C_PRED, linewidth=1.0, zorder=3)
            draw(ax, tt[idx], impl[idx], color=C_IMPL, linewidth=0.9, alpha=0.9, zorder=2)
            if truth_f is not None and window is not None:
                ax.plot(truth_f[0], truth_f[1][:, 'xyz'.index(a)], color=C_TRUTH,
                        linestyle='--', linewidth=0.8, zorder=4)
            ax.set_ylabel(f'F_{a} [N]', fontsize=9)
            ax.set_title(f'divert force along body {a} [N], interval mean', fontsize=9,
                         loc='left')
        ax = axes[-1, 0]
        mis = fl['mismatch'][sel]
        bound = fl['switch_bound'][sel]
        self.shade(ax)
        idx = decimate_index(mis)
        draw(ax, tt[idx], mis[idx], color=C_MIS, linewidth=0.9, zorder=2)
        draw(ax, tt[idx], bound[idx], color=C_BOUND, linestyle='--', linewidth=1.1, zorder=3)
        ax.set_ylabel('mismatch [N]', fontsize=9)
        ax.set_title('|accelerometer-implied − predicted| against the switching bound [N]',
                     fontsize=9, loc='left')
        if window is not None:
            ax.set_xlim(*window)
        items = ['valve model (predicted)', 'accelerometer-implied']
        if truth_f is not None and window is not None:
            items.append('truth')
        self.legend(fig, items + ['|implied - predicted|', 'switching bound',
                                  'divert on (valve model)', 'frozen (adaptive switch)'])
        return self.finish(fig, title)

    def innovations(self, title: str) -> bytes:
        fl = self.fl
        fig, axes = self.new(3, 2, height=2.1)
        for j, a in enumerate(AXES6):
            ax = axes[j % 3, j // 3]
            if not fl.has(f'innov_{a}'):
                ax.set_visible(False)
                continue
            scale, unit = (1e3, 'mrad/s') if a in 'pqr' else (1.0, 'm/s²')
            v = fl[f'innov_{a}'] * scale
            s = fl[f'innov_sigma_{a}'] * scale
            idx = np.unique(np.concatenate((decimate_index(v), decimate_index(s))))
            self.shade(ax)
            # no band where the row was not used (NaN); NaN would also split the polygon
            # into thousands of pieces
            band = np.nan_to_num(2.0 * s[idx], nan=0.0)
            ax.fill_between(fl.t[idx], -band, band, color=C_BAND1, alpha=0.35,
                            linewidth=0, zorder=1)
            ax.plot(fl.t[idx], v[idx], color=C_EST, linewidth=0.6, zorder=2)
            name = a if a in 'pqr' else f'f_{a[1]}'
            ax.set_ylabel(f'{name} [{unit}]', fontsize=9)
            ax.set_title(f'innovation of {name} (measured − predicted) [{unit}]', fontsize=9,
                         loc='left')
            fin = np.isfinite(s)
            if fin.any():
                lim = 4.0 * float(np.nanpercentile(s[fin], 99))
                peak = float(np.nanmax(np.abs(v)))
                ax.set_ylim(-min(lim, max(peak, 1e-12)) * 1.05, min(lim, max(peak, 1e-12))
                            * 1.05)
        self.legend(fig, ['innovation', '±2σ from S', 'divert on (valve model)',
                          'frozen (adaptive switch)'])
        return self.finish(fig, title)

    def nis(self, title: str) -> bytes:
        fl = self.fl
        fig, axes = self.new(2, height=2.6)
        nis, dof = fl['nis'], fl['nis_dof']
        shown = []
        ax = axes[0, 0]
        self.shade(ax)
        for d, colour in ((6, C_EST), (3, C_DOF3)):
            sel = np.flatnonzero(dof == d)
            if not sel.size:
                continue
            shown.append(d)
            idx = sel[decimate_index(nis[sel])]
            ax.plot(fl.t[idx], nis[idx], linestyle='none', marker='.', markersize=2.0,
                    color=colour, zorder=2)
            lo, hi = chi2_interval(d)
            for y in (lo, hi):
                ax.axhline(y, color=colour, linestyle=':', linewidth=0.9, zorder=3)
        others = np.flatnonzero((dof != 6) & (dof != 3) & (dof > 0))
        if others.size:
            ax.plot(fl.t[others], nis[others], linestyle='none', marker='.', markersize=2.0,
                    color='k', zorder=2)
        ax.set_yscale('log')
        ax.set_ylabel('NIS [-]', fontsize=9)
        ax.set_title('normalised innovation squared per sample, with its χ² 95 % band',
                     fontsize=9, loc='left')
        ax = axes[1, 0]
        self.shade(ax)
        w = max(1, int(round(NIS_WINDOW / self.period)))
        good = np.isfinite(nis) & (dof > 0)
        cn = np.concatenate(([0.0], np.cumsum(np.where(good, nis, 0.0))))
        cd = np.concatenate(([0.0], np.cumsum(np.where(good, dof, 0.0))))
        if fl.t.size >= w:
            sn, sd = cn[w:] - cn[:-w], cd[w:] - cd[:-w]
            with np.errstate(invalid='ignore', divide='ignore'):
                avg = np.where(sd > 0, sn / sd, np.nan)
            tt = fl.t[w - 1:]
            idx = decimate_index(avg)
            ax.plot(tt[idx], avg[idx], color=C_EST, linewidth=1.0, zorder=2)
            typical = float(np.nanmedian(sd[sd > 0])) if (sd > 0).any() else 6.0 * w
            lo, hi = chi2_interval(typical)
            for y in (lo / typical, hi / typical):
                ax.axhline(y, color='k', linestyle=':', linewidth=0.9, zorder=3)
        ax.axhline(1.0, color='#7f7f7f', linewidth=0.8, zorder=1)
        ax.set_ylabel('NIS / dof [-]', fontsize=9)
        ax.set_title(f'NIS per degree of freedom, {NIS_WINDOW:g}-s moving average, with its '
                     'χ² 95 % band (expected 1)', fontsize=9, loc='left')
        kinds = [f for d, f in ((6, 'NIS, 6 rows'), (3, 'NIS, 3 rows (frozen)')) if d in shown]
        self.legend(fig, kinds + ['χ² 95 % band', 'divert on (valve model)',
                                  'frozen (adaptive switch)'])
        return self.finish(fig, title)

    def mass_inertia(self, title: str) -> bytes:
        fl = self.fl
        fig, axes = self.new(2, 2, height=2.4)
        spec = (('mass', 'mass', 'kg', None), ('Ix', 'I_x', 'kg·m²', 0),
                ('Iy', 'I_y', 'kg·m²', 1), ('Iz', 'I_z', 'kg·m²', 2))
        has_truth = False
        for ax, (col, label, unit, k) in zip(axes.flat, spec):
            if not fl.has(col):
                ax.set_visible(False)
                continue
            v = fl[col]
            idx = decimate_index(v)
            self.shade(ax)
            ax.plot(fl.t[idx], v[idx], color=C_EST, linewidth=1.2, zorder=2)
            key = 'mass' if k is None else 'inertia'
            if self.hist is not None and key in self.hist:
                hv = self.hist[key] if k is None else self.hist[key][:, k]
                hi = decimate_index(np.asarray(hv, dtype=float))
                ax.plot(self.hist_t()[hi], hv[hi], color=C_TRUTH, linestyle='--',
                        linewidth=1.0, zorder=3)
                has_truth = True
            ax.set_ylabel(f'{label} [{unit}]', fontsize=9)
            how = 'from the valve-model impulses and Isp' if k is None else \
                'I0 + K (m − m0)'
            ax.set_title(f'{label}, {how} [{unit}]', fontsize=9, loc='left')
            ax.ticklabel_format(axis='y', useOffset=False)
        self.legend(fig, ['estimate'] + (['truth'] if has_truth else [])
                    + ['divert on (valve model)', 'frozen (adaptive switch)'])
        return self.finish(fig, title)


def _plot_line(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    ax.plot(t, y, **kw)


def _plot_steps(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    ax.step(t, y, where='post', **kw)


def _zoom_to_band(ax: Any, x: np.ndarray, s: np.ndarray, truth: float) -> None:
    """Keep the start-up transient from flattening the converged part of the plot."""
    n = x.size
    if n < 20:
        return
    tail = slice(n // 10, n)
    lo = np.nanmin(x[tail] - 3 * s[tail])
    hi = np.nanmax(x[tail] + 3 * s[tail])
    full_lo, full_hi = np.nanmin(x), np.nanmax(x)
    if math.isfinite(truth):
        lo, hi = min(lo, truth), max(hi, truth)
        full_lo, full_hi = min(full_lo, truth), max(full_hi, truth)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return
    pad = 0.15 * (hi - lo)
    lo, hi = max(lo - pad, full_lo - pad), min(hi + pad, full_hi + pad)
    if hi > lo:
        ax.set_ylim(lo, hi)


# --- HTML --------------------------------------------------------------------------------

_CSS = '''
body{font-family:"DejaVu Sans",Arial,Helvetica,sans-serif;margin:0;color:#1a1a1a;
background:#fff;font-size:14px}
main{max-width:1160px;margin:0 auto;padding:16px 20px 40px}
h1{font-size:22px;margin:4px 0 2px}h2{font-size:17px;margin:26px 0 8px;
border-bottom:2px solid #1f4e79;padding-bottom:3px;color:#1f4e79}
h3{font-size:14px;margin:16px 0 6px}
.sub{color:#555;margin:0 0 10px}
table{border-collapse:collapse;margin:6px 0 10px}
th,td{border:1px solid #c8c8c8;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#eef3f8;font-weight:600}
td.num{text-align:right;font-family:"DejaVu Sans Mono",Consolas,monospace;
white-space:nowrap}
table.meta td:first-child{background:#f6f6f6;font-weight:600;white-space:nowrap}
td.flag{background:#ffd6d6;color:#a00000;font-weight:700}
td.diag{background:#f0f0f0;color:#888}
td.ok{color:#176117;font-weight:600}
.banner{padding:12px 16px;margin:10px 0;border-radius:3px;font-size:15px}
.banner.bad{background:#c00000;color:#fff;font-weight:700;font-size:17px}
.banner.warn{background:#fff1cc;border:1px solid #e0a800}
.banner.good{background:#e3f3e3;border:1px solid #7bb87b}
figure{margin:14px 0 22px;page-break-inside:avoid}
figure img{width:100%;max-width:1100px;border:1px solid #ddd}
figcaption{color:#444;font-size:13px;margin-top:4px}
code,pre{font-family:"DejaVu Sans Mono",Consolas,monospace;font-size:12px}
pre{background:#f6f6f6;border:1px solid #ddd;padding:8px;overflow:auto;max-height:420px}
nav a{margin-right:12px}
.sign td{height:34px;min-width:220px}
.small{font-size:12px;color:#555}
@media print{nav{display:none}.banner.bad{-webkit-print-color-adjust:exact}}
'''


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _num(value: Any, fmt: str = '.6g') -> str:
    if value is None:
        return '–'
    try:
        v = float(value)
    except (TypeError, ValueError):
        return _e(value)
    if not math.isfinite(v):
        return 'n/a'
    if fmt == 'd':
        return format(int(v), 'd')
    return format(v, fmt)


def _cell(cell_id: str, value: Any, fmt: str = '.6g', cls: str = 'num') -> str:
    """Return a table cell with the exact value in ``data-value`` and a formatted text."""
    if value is None:
        data = ''
    elif isinstance(value, bool):
        data = str(value).lower()
    elif isinstance(value, int):
        data = str(value)
    elif isinstance(value, float):
        data = repr(value)
    else:
        data = str(value)
    return (f'<td id="{_e(cell_id)}" class="{cls}" data-value="{_e(data)}">'
            f'{_num(value, fmt)}</td>')


def _utc(t: Optional[float]) -> str:
    if t is None or not math.isfinite(float(t)):
        return '–'
    return _dt.datetime.fromtimestamp(float(t), _dt.timezone.utc).strftime(
        '%Y-%m-%d %H:%M:%S.%f')[:-3] + ' UTC'


def _estimates_table(summary: dict[str, Any]) -> str:
    names = list(summary.get('states') or summary['final'].keys())
    truth = summary.get('truth') or {}
    errs = summary.get('errors') or {}
    errs_sig = summary.get('errors_sigma') or {}
    params = [n for n in names if n not in ('p', 'q', 'r')]
    rates = [n for n in names if n in ('p', 'q', 'r')]
    head = ['state', 'unit', 'final estimate', '1σ', 'relative σ [%]', 'estimate ± 1σ']
    if truth:
        head += ['truth', 'error', 'error / σ']
    rows = ['<table id="estimates" class="estimates"><tr>'
            + ''.join(f'<th>{h}</th>' for h in head) + '</tr>']
    for group, members in (('estimated parameters (end of record)', params),
                           ('body rates (end of record)', rates)):
        if not members:
            continue
        rows.append(f'<tr><th colspan="{len(head)}">{group}</th></tr>')
        for n in members:
            x = summary['final'].get(n)
            s = summary['sigma'].get(n)
            rel = (100.0 * s / abs(x)) if (x not in (None, 0) and s is not None) else None
            scale, unit = _unit(n)
            pm = (f'{_num(x * scale, ".4g")} ± {_num(s * scale, ".2g")} {unit}'
                  if x is not None and s is not None else '–')
            cells = [f'<td>{_e(_label(n))} <span class="small">({_e(n)})</span></td>',
                     f'<td>{_si_unit(n)}</td>', _cell(f'final-{n}', x), _cell(f'sigma-{n}', s),
                     _cell(f'relsigma-{n}', rel, '.3g'), f'<td class="num">{_e(pm)}</td>']
            if truth:
                cells += [_cell(f'truth-{n}', truth.get(n)), _cell(f'error-{n}', errs.get(n)),
                          _cell(f'errsigma-{n}', errs_sig.get(n), '+.2f')]
            rows.append('<tr>' + ''.join(cells) + '</tr>')
    rows.append('</table>')
    return '\n'.join(rows)


def _correlation_table(summary: dict[str, Any]) -> str:
    names = list(summary.get('states') or [])
    C = summary.get('correlation')
    if not names or not C:
        return '<p>No correlation matrix in summary.json.</p>'
    flagged = []
    rows = ['<table id="correlation" class="correlation"><tr><th>ρ</th>'
            + ''.join(f'<th>{_e(_label(n))}</th>' for n in names) + '</tr>']
    for i, a in enumerate(names):
        cells = [f'<th>{_e(_label(a))}</th>']
        for j, b in enumerate(names):
            v = C[i][j]
            if i == j:
                cls = 'num diag'
            elif v is not None and abs(v) > CORR_FLAG:
                cls = 'num flag'
                if i < j:
                    flagged.append((a, b, v))
            else:
                cls = 'num'
            cells.append(_cell(f'corr-{a}-{b}', v, '+.3f', cls).replace('>-0.000<', '>0.000<')
                         .replace('>+0.000<', '>0.000<'))
        rows.append('<tr>' + ''.join(cells) + '</tr>')
    rows.append('</table>')
    if flagged:
        pairs = ', '.join(f'{_e(_label(a))}–{_e(_label(b))} ({v:+.3f})' for a, b, v in flagged)
        note = ('<p class="banner warn" id="corr-flagged">Strongly correlated (|ρ| &gt; '
                f'{CORR_FLAG}): {pairs}. These estimates are not separately determined by '
                'this flight.</p>')
    else:
        note = (f'<p id="corr-flagged" class="small">No pair with |ρ| &gt; {CORR_FLAG} '
                'in the final covariance.</p>')
    return '\n'.join(rows) + note


def _whiteness_table(st: Stats) -> str:
    head = ['measurement', 'samples used', 'mean ν/σ', 'rms ν/σ'] + \
        [f'ρ({k})' for k in WHITENESS_LAGS] + ['95 % bound ±']
    rows = ['<table id="whiteness" class="whiteness"><tr>'
            + ''.join(f'<th>{h}</th>' for h in head) + '</tr>']
    for r in st.whiteness:
        a = r['axis']
        cells = [f'<td>{a if a in "pqr" else "f_" + a[1]}</td>',
                 _cell(f'white-n-{a}', r['n'], 'd'), _cell(f'white-mean-{a}', r['mean'], '+.3f'),
                 _cell(f'white-rms-{a}', r['rms'], '.3f')]
        for k, rho in zip(WHITENESS_LAGS, r['rho']):
            cls = 'num flag' if math.isfinite(rho) and abs(rho) > r['bound'] else 'num'
            cells.append(_cell(f'white-rho{k}-{a}', rho, '+.3f', cls))
        cells.append(_cell(f'white-bound-{a}', r['bound'], '.3f'))
        rows.append('<tr>' + ''.join(cells) + '</tr>')
    rows.append('</table>')
    lo, hi = st.nis_band
    m = st.nis_mean_per_dof
    if not math.isfinite(m):
        verdict = 'no NIS'
    elif m < lo:
        verdict = 'below the band: conservative (R, Q larger than the errors seen)'
    elif m > hi:
        verdict = 'ABOVE the band: optimistic (errors larger than R, Q allow)'
    else:
        verdict = 'consistent'
    rows.append(
        '<table id="nis-stats" class="meta"><tr><td>time-averaged NIS per degree of '
        f'freedom</td>{_cell("nis-mean", st.nis_mean_per_dof, ".3f")}<td>95 % band '
        f'{_num(lo, ".3f")} – {_num(hi, ".3f")}: {verdict}</td></tr>'
        '<tr><td>samples outside their per-sample χ² 95 % band</td>'
        f'{_cell("nis-outside", 100 * st.nis_outside_frac, ".1f")}<td>% of '
        f'{st.nis_samples} (5 % expected)</td></tr></table>')
    return '\n'.join(rows)


def _samples_table(summary: dict[str, Any]) -> str:
    s = summary['samples']
    rej = summary.get('rejected_by_reason') or {}
    vrej = summary.get('valve_rejected_by_reason') or {}
    inp = summary.get('input') or {}
    sw = summary.get('switches') or {}
    mt = summary.get('mode_time') or {}
    rows = ['<table id="samples" class="meta">',
            '<tr><td>IRU samples processed</td>'
            f'{_cell("samples-processed", s.get("processed"), "d")}</tr>',
            f'<tr><td>IRU samples rejected (total)</td>'
            f'{_cell("samples-rejected", s.get("rejected"), "d")}</tr>']
    for reason in sorted(set(REJECT_REASONS) | set(rej)):
        rows.append(f'<tr><td>&nbsp;&nbsp;rejected: {_e(reason)}</td>'
                    f'{_cell(f"rejected-{reason}", rej.get(reason, 0), "d")}</tr>')
    for reason in sorted(vrej):
        rows.append(f'<tr><td>valve entries dropped: {_e(reason)}</td>'
                    f'{_cell(f"valve-rejected-{reason}", vrej[reason], "d")}</tr>')
    if not vrej:
        rows.append('<tr><td>valve entries dropped</td>'
                    f'{_cell("valve-rejected-total", 0, "d")}</tr>')
    for key, label in (('iru_messages', 'IRU messages in the bag'),
                       ('valve_messages', 'valve-command messages in the bag'),
                       ('late_after_reorder_window', 'messages later than the reorder window')):
        if key in inp:
            rows.append(f'<tr><td>{label}</td>{_cell(f"input-{key}", inp[key], "d")}</tr>')
    rows.append(f'<tr><td>adaptive-switch events (freeze + resume)</td>'
                f'{_cell("switches-count", sw.get("count", 0), "d")}</tr>')
    for m in ('active', 'off', 'frozen'):
        if m in mt:
            rows.append(f'<tr><td>time in mode {m} [s]</td>'
                        f'{_cell(f"mode-time-{m}", mt[m], ".3f")}</tr>')
    resets = summary.get('resets')
    if isinstance(resets, (list, dict)):
        count = len(resets) if isinstance(resets, list) else resets.get('count', len(resets))
        rows.append(f'<tr><td>filter resets (gap, clock jump)</td>'
                    f'{_cell("resets-count", count, "d")}</tr>')
        by_reason = resets.get('by_reason') if isinstance(resets, dict) else None
        for reason, n in (by_reason or {}).items():
            rows.append(f'<tr><td>&nbsp;&nbsp;reset: {_e(reason)}</td>'
                        f'{_cell(f"resets-{reason}", n, "d")}</tr>')
    if 'isp_scale' in summary:
        rows.append(f'<tr><td>Isp calibration factor</td>'
                    f'{_cell("isp-scale", summary["isp_scale"], ".6g")}</tr>')
    notes = inp.get('notes') or {}
    for k, v in notes.items():
        rows.append(f'<tr><td>bag reader note: {_e(k)}</td><td class="num">{_e(v)}</td></tr>')
    rows.append('</table>')
    return '\n'.join(rows)


def _params_section(info: ParamInfo) -> str:
    status = {
        'verified': '<span class="ok">verified: the file on disk has this sha256</span>',
        'mismatch': '<span class="flag">the file on disk now has a DIFFERENT sha256: it is '
                    'not the file the reduction used</span>',
        'unavailable': 'the file is not available here to verify',
    }[info.status]
    out = ['<table id="params" class="meta">',
           f'<tr><td>parameter file</td><td id="params-path">{_e(info.path or "–")}</td></tr>',
           f'<tr><td>sha256</td><td id="params-sha256"><code>{_e(info.sha256 or "–")}</code>'
           '</td></tr>',
           f'<tr><td>check</td><td id="params-status" data-value="{info.status}">{status}'
           '</td></tr></table>']
    if info.text is not None and info.status == 'verified':
        out.append('<details><summary>contents of the parameter file</summary>'
                   f'<pre id="params-text">{_e(info.text)}</pre></details>')
    return '\n'.join(out)


def _header(summary: dict[str, Any], info: ParamInfo, out_dir: Path, fl: Flight,
            period: float) -> str:
    tool = summary.get('tool') or {}
    complete = bool(summary.get('complete', True))
    try:
        reduced = _utc((out_dir / 'summary.json').stat().st_mtime)
    except OSError:
        reduced = '–'
    now = _utc(time.time())
    bag = summary.get('bag', '–')
    span = float(fl.t[-1]) + period if fl.t.size else 0.0
    out = [f'<h1>Post-flight reduction report: {_e(Path(str(bag)).name or bag)}</h1>',
           '<p class="sub">Adaptive EKF estimate of c.g. offsets and divert-thruster '
           'misalignments (kew_estimator)</p>']
    if not complete:
        out.append('<div class="banner bad" id="incomplete">INCOMPLETE REDUCTION '
                   '(complete: false): the bag broke off part-way; everything below covers '
                   f'only the part that could be read. Reason: {_e(summary.get("failure"))}'
                   '</div>')
    else:
        out.append('<div class="banner good" id="complete">Complete reduction: the bag was '
                   'read to its end.</div>')
    if info.status == 'mismatch':
        out.append('<div class="banner warn">The parameter file on disk differs from the one '
                   'the reduction used (sha256 mismatch).</div>')
    rows = [('bag', f'<code>{_e(bag)}</code>'),
            ('parameter file', f'<code>{_e(info.path or "–")}</code>'),
            ('parameter sha256', f'<code id="header-sha256">{_e(info.sha256 or "–")}</code>'),
            ('reduced with', f'{_e(tool.get("name", "kew_estimator"))} '
                             f'{_e(tool.get("version", "?"))}'),
            ('report by', f'kew_estimator {_e(__version__)} report'),
            ('flight record', f'{_utc(summary.get("t_start", fl.t0))} – '
                              f'{_utc(summary.get("t_end"))} ({span:.2f} s of estimate time, '
                              f'{fl.t.size} samples)'),
            ('reduced', reduced), ('report generated', now),
            ('complete', f'<span id="header-complete" data-value="{str(complete).lower()}">'
                         f'{"yes" if complete else "<b>NO (complete: false)</b>"}</span>'),
            ('truth', 'simulated flight: truth overlaid (' + _e(summary.get('truth_file', ''))
             + ')' if summary.get('truth') else 'none (flight data)')]
    out.append('<table class="meta" id="header">' + ''.join(
        f'<tr><td>{k}</td><td>{v}</td></tr>' for k, v in rows) + '</table>')
    out.append('<h3>Filter modes (estimates.csv column <code>mode</code>)</h3><table '
               'class="meta" id="modes">' + ''.join(
                   f'<tr><td>{m}</td><td>{_e(t)}</td></tr>' for m, t in MODE_TEXT.items())
               + '</table>')
    out.append('<p class="small">Shading in the figures: grey = a divert thruster produces '
               'thrust according to the valve model; orange = frozen by the adaptive switch. '
               'Bands: ±1σ (dark) and ±3σ (light) of the filter covariance. Times are '
               f'estimate times from the first estimate, '
               f'{_utc(fl.t0)}.</p>')
    return '\n'.join(out)


def _html(summary: dict[str, Any], info: ParamInfo, out_dir: Path, fl: Flight, period: float,
          st: Stats, figures: Sequence[Figure]) -> str:
    title = f'kew_estimator report: {Path(str(summary.get("bag", ""))).name}'
    if not summary.get('complete', True):
        title = 'INCOMPLETE - ' + title
    nav = '<nav>' + ''.join(f'<a href="#fig-{f.name}">{_e(f.title.split(" (")[0])}</a>'
                            for f in figures) + '</nav>'
    figs = []
    for i, f in enumerate(figures, 1):
        b64 = base64.b64encode(f.png).decode('ascii')
        figs.append(f'<figure id="fig-{f.name}" class="figure" data-file="{FIG_DIR}/'
                    f'{f.name}.png"><img alt="{_e(f.title)}" src="data:image/png;base64,{b64}">'
                    f'<figcaption><b>Figure {i}.</b> {_e(f.title)}. {_e(f.caption)}'
                    '</figcaption></figure>')
    body = [
        _header(summary, info, out_dir, fl, period),
        '<h2 id="summary">Summary</h2>',
        '<h3>Estimates at the end of the record</h3>', _estimates_table(summary),
        '<p class="small">Relative σ = σ / |estimate|. The estimate ± 1σ column is in '
        'display units (mm, mrad, mrad/s).</p>',
        '<h3>Correlation matrix of the final estimate</h3>', _correlation_table(summary),
        '<h3>Innovation whiteness and NIS consistency</h3>', _whiteness_table(st),
        '<p class="small">ν/σ: innovation divided by its σ from S, on the samples where the '
        'row was used. ρ(k): autocorrelation at a lag of k samples; a white sequence stays '
        'within ±1.96/√N (flagged cells exceed it). Flagged lags mean correlated errors '
        '(structural vibration, the IRU lag, thrust-timing errors) that the white-noise '
        'measurement model does not describe; the σ of the estimates may then understate '
        'their uncertainty.</p>',
        '<h3>Samples</h3>', _samples_table(summary),
        '<h3>Parameter file</h3>', _params_section(info),
        '<h2 id="figures">Figures</h2>', nav, *figs,
        '<h2 id="signoff">Sign-off</h2><table class="meta sign"><tr><td>reviewed by</td>'
        '<td></td></tr><tr><td>date</td><td></td></tr><tr><td>signature</td><td></td></tr>'
        '</table>']
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="generator" content="kew_estimator {_e(__version__)}">'
            f'<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>\n'
            + '\n'.join(body) + '\n</main></body></html>\n')


# --- writing -----------------------------------------------------------------------------

def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, sync, and rename it into place."""
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _wanted_columns(names: Sequence[str]) -> list[str]:
    cols = [*names, *(f'sigma_{n}' for n in names), 'nis', 'nis_dof',
            *(f'innov_{a}' for a in AXES6), *(f'innov_sigma_{a}' for a in AXES6),
            'mass', 'Ix', 'Iy', 'Iz', 'divert_pred_x', 'divert_pred_y', 'divert_pred_z',
            'divert_implied_x', 'divert_implied_y', 'divert_implied_z', 'mismatch',
            'switch_bound', 'thrust_dvt1', 'thrust_dvt2', 'thrust_dvt3', 'thrust_dvt4']
    return cols


def _divert_on(fl: Flight, params: Any) -> np.ndarray:
    """Return which samples a divert thruster produces thrust on (estimator's threshold)."""
    cols = [f'thrust_dvt{i}' for i in range(1, 5)]
    if not all(fl.has(c) for c in cols):
        return fl['mode'] != MODE_CODES['off']
    thrust = np.column_stack([fl[c] for c in cols])
    try:
        frac = float(params.filter.thrust_on_fraction)
        f_ss = np.asarray(params.thrusters.divert_thrust, dtype=float)
    except AttributeError:
        frac = 0.02
        f_ss = np.full(4, max(float(np.nanmax(thrust)), 1e-9))
    return (thrust > frac * f_ss).any(axis=1)


def _zoom_window(fl: Flight, period: float, summary: dict[str, Any]) -> tuple[float, float]:
    """One second around the first freeze, else around the largest mismatch."""
    events = (summary.get('switches') or {}).get('events') or []
    settled = float(fl.t[-1]) * 0.1         # skip the start-up transient when possible
    times = [float(e[0]) - fl.t0 for e in events if e and e[1] == 'freeze']
    later = [t for t in times if t >= settled]
    if later or times:
        tc = (later or times)[0]
    else:
        mis = np.where(fl.t >= settled, fl['mismatch'], np.nan)
        tc = float(fl.t[int(np.nanargmax(mis))]) if np.isfinite(mis).any() else 0.0
    half = min(0.5, 0.5 * (float(fl.t[-1]) + period))
    lo = max(float(fl.t[0]) - period, tc - half)
    return lo, lo + 2 * half


def write_report(out_dir: str | Path, bag: Optional[str | Path] = None,
                 params: Any = None) -> Path:
    """
    Write ``report.html`` and ``report/*.png`` of a reduction.

    Parameters
    ----------
    out_dir : str or Path
        Output folder of ``kew-estimator reduce`` (``summary.json``, ``estimates.csv``).
    bag : str or Path, optional
        The bag reduced, to find ``<bag>.truth.npz`` when ``summary.json`` does not name
        a truth file.
    params : Params or str or Path, optional
        The run's parameters (the object ``reduce`` loaded, or a file); by default the
        file named in ``summary.json``. It is shown only when its sha256 matches.

    Returns
    -------
    Path
        ``out_dir / 'report.html'``.

    Raises
    ------
    ReportError
        When ``out_dir`` is not a reduction or the report cannot be written.
    """
    out_dir = Path(out_dir)
    summary = load_summary(out_dir)
    names = [n for n in (summary.get('states') or list(summary['final'])) if isinstance(n, str)]
    fl = read_estimates(out_dir / 'estimates.csv', _wanted_columns(names))
    missing = [n for n in names if not fl.has(n) or not fl.has(f'sigma_{n}')]
    if missing:
        raise ReportError(f'{out_dir / "estimates.csv"}: no column for {", ".join(missing)}')
    info = _param_info(summary, params)
    period = 0.0
    try:
        period = float(info.params.iru.sample_period)
    except AttributeError:
        pass
    if not period > 0.0:
        period = float(np.median(np.diff(fl.t))) if fl.t.size > 1 else 0.01
    hist, hist_t0 = _truth_history(summary, out_dir,
                                   Path(bag) if bag is not None else None)
    st = innovation_stats(fl)
    pl = _Plotter(fl, summary, period, _divert_on(fl, info.params), hist, hist_t0)

    cg = [n for n in names if n in CG_NAMES]
    mis = [n for n in names if n in MISALIGNMENT_NAMES]
    others = [n for n in names if n not in (*CG_NAMES, *RATE_NAMES, *MISALIGNMENT_NAMES)]
    figs: list[Figure] = []

    def add(name: str, title: str, caption: str, fn: Any, *args: Any) -> None:
        figs.append(Figure(name, title, caption, fn(*args)))

    if cg:
        add('cg', 'c.g. offset estimates (cf. seed Figs 3, 4 and 7)',
            'Estimate with ±1σ/±3σ bands of the filter covariance; c.g. is updated only '
            'while a divert thruster fires.', pl.states, cg, 'c.g. offset from the nominal '
            'c.g., body axes [mm] (cf. seed Figs 3, 4, 7)')
    if mis:
        add('misalignment', 'Divert-thruster misalignment estimates (cf. seed Figs 5, 6 and '
            '8)', 'Estimate with ±1σ/±3σ bands; a thruster\'s misalignments are updated only '
            'while it produces thrust.', pl.states, mis,
            'divert-thruster misalignments [mrad] (cf. seed Figs 5, 6, 8)')
    if others:
        add('other_states', 'Other estimated states', 'Estimate with ±1σ/±3σ bands.',
            pl.states, others, 'other estimated states [-]')
    if cg:
        add('cg_variance', 'Variances of the c.g. estimation errors (cf. seed Fig. 9)',
            'Diagonal of P, log scale.', pl.variances, cg,
            'variance of the c.g. estimation error [mm²] (cf. seed Fig. 9)')
    if mis:
        add('misalignment_variance', 'Variances of the misalignment estimation errors '
            '(cf. seed Fig. 10)', 'Diagonal of P, log scale.', pl.variances, mis,
            'variance of the misalignment estimation error [mrad²] (cf. seed Fig. 10)')
    if all(fl.has(c) for c in ('mismatch', 'switch_bound', 'divert_pred_z',
                               'divert_implied_z')):
        add('divert', 'Divert thrust: valve model against accelerometers, and the switching '
            'bound', 'The adaptive switch freezes c.g. and misalignment estimation (orange) '
            'while the mismatch exceeds the bound.', pl.divert,
            'divert force: valve model vs accelerometer-implied, and the adaptive switch [N]')
        win = _zoom_window(fl, period, summary)
        add('divert_zoom', f'Divert thrust, detail {win[0]:.2f}–{win[1]:.2f} s',
            'Full-rate interval means as steps over each IRU interval; truth (simulation) is '
            'the instantaneous thrust.', pl.divert,
            f'divert force detail, {win[0]:.2f} – {win[1]:.2f} s [N]', win)
    if any(fl.has(f'innov_{a}') for a in AXES6):
        add('innovations', 'Innovations of each IRU measurement with ±2σ from S',
            'Innovation = measured interval mean − predicted; the accelerometer rows are not '
            'used while frozen.', pl.innovations,
            'innovations (measured − predicted) with ±2σ of S')
    if fl.has('nis') and fl.has('nis_dof'):
        add('nis', 'Normalised innovation squared against its χ² band',
            'Per sample (top) and as a moving average per degree of freedom (bottom).',
            pl.nis, 'normalised innovation squared (NIS) and its χ² 95 % band')
    add('rates', 'Body-rate estimates', 'Estimate with ±1σ/±3σ bands; truth is the '
        'simulated rate at the estimate time.', pl.states, [n for n in ('p', 'q', 'r')
                                                            if n in names],
        'body rates [mrad/s]')
    if fl.has('mass'):
        add('mass_inertia', 'Mass and inertia histories', 'Mass from the valve-model impulses '
            'and Isp; inertia I = I0 + K (m − m0).', pl.mass_inertia,
            'mass [kg] and principal inertia [kg·m²]')

    page = _html(summary, info, out_dir, fl, period, st, figs).encode('utf-8')
    fig_dir = out_dir / FIG_DIR
    try:
        fig_dir.mkdir(exist_ok=True)
        for f in figs:
            _atomic_write(fig_dir / f'{f.name}.png', f.png)
        _atomic_write(out_dir / HTML_NAME, page)
    except OSError as exc:
        raise ReportError(f'{out_dir}: cannot write the report ({exc.strerror or exc})') \
            from None
    return out_dir / HTML_NAME


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description='Write DIR/report.html (self-contained) and DIR/report/*.png '
        'from the outputs of kew-estimator reduce in DIR.')
    ap.add_argument('dir', metavar='DIR', help='output folder of kew-estimator reduce')
    ap.add_argument('--bag', metavar='BAG', help='the bag reduced (to find its truth files)')
    ap.add_argument('--params', metavar='FILE',
                    help='parameter file to show (default: the one named in summary.json)')
    ap.add_argument('--quiet', action='store_true', help='no line on stdout')
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator report``.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after ``report``.

    Returns
    -------
    int
        Exit status (see the module docstring).
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    t0 = time.monotonic()
    try:
        path = write_report(args.dir, bag=args.bag, params=args.params)
    except ReportError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_FAIL
    if not args.quiet:
        print(f'{path} ({time.monotonic() - t0:.1f} s)')
    if not load_summary(Path(args.dir)).get('complete', True):
        print(f'{PROG}: warning: {args.dir} is an incomplete reduction (complete: false); '
              'the report says so', file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
