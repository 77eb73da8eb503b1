# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The report's figures, as PNG bytes.

The seed's Figs 3-10 for this flight, the adaptive switch's divert-force comparison,
innovations, NIS, rates, mass and inertia. Drawn with matplotlib's object-oriented Agg
API (no pyplot state). When ``summary.json`` carries a ``truth`` block the true values
are overlaid, and a ``<bag>.truth.npz`` beside the truth file adds true rates, mass,
inertia and divert thrust histories.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.apps.report.common import (AXES6, CG_NAMES, MISALIGNMENT_NAMES, MODE_CODES,
                                              NIS_WINDOW, RATE_NAMES, display_unit,
                                              state_label)
from kew_estimator.apps.report.inputs import Flight
from kew_estimator.apps.report.stats import chi2_interval, decimate_index, intervals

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
#: thrust direction of dvt1..dvt4, body axes (truth thrust magnitudes to a force)
DIVERT_AXES = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                        [0.0, -1.0, 0.0]])


@dataclass
class Figure:
    """One rendered figure; ``limits``: what its axes hold, for the page's ``data-limits``."""

    name: str
    title: str
    caption: str
    png: bytes
    limits: dict[str, Any] = field(default_factory=dict)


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
        #: axis limits of the figure drawn last, by panel
        self.limits: dict[str, Any] = {}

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
        assert self.hist is not None    # only called where a truth history was found
        return self.hist[key] + self.hist_dt

    # -- figures
    def states(self, names: Sequence[str], title: str, bands: bool = True) -> bytes:
        fl = self.fl
        fig, axes = self.new(len(names))
        for ax, name in zip(axes[:, 0], names):
            scale, unit = display_unit(name)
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
            ax.set_ylabel(f'{state_label(name)} [{unit}]', fontsize=9)
            ax.set_title(f'{state_label(name)} estimate [{unit}]', fontsize=9, loc='left')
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
        styles: Sequence[Any] = ('-', '--', ':', '-.')
        colours = (C_EST, C_IMPL, '#2e7d32', '#7030a0')
        from matplotlib.lines import Line2D

        handles = []
        for i, name in enumerate(names):
            scale, unit = display_unit(name)
            v = (fl[f'sigma_{name}'] * scale) ** 2
            idx = decimate_index(v)
            ax.plot(fl.t[idx], v[idx], color=colours[i % 4], linestyle=styles[i % 4],
                    linewidth=1.2)
            handles.append(Line2D([], [], color=colours[i % 4], linestyle=styles[i % 4]))
        unit = display_unit(names[0])[1]
        ax.set_yscale('log')
        ax.set_ylabel(f'variance [{unit}²]', fontsize=9)
        ax.set_title('error variance P_ii of ' + ', '.join(state_label(n) for n in names)
                     + f' [{unit}²]', fontsize=9, loc='left')
        ax.legend(handles, [state_label(n) for n in names], fontsize=8, loc='upper right')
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
        self.limits = {}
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
            half = innovation_half_range(v, s)
            if half is not None:
                ax.set_ylim(-half, half)
                self.limits[name] = {'ylim': [-half, half], 'unit': unit}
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


def innovation_half_range(v: np.ndarray, s: np.ndarray) -> Optional[float]:
    """
    Return the half-height of an innovation panel: the 2σ band's edge and the peaks.

    Both the largest innovation and the band that judges it must be in view (a band
    running past the axes hides its edge; cut to the innovations, the band is never
    seen when the filter is conservative). The band is taken at its 99th percentile, so
    the wide band of the first samples does not flatten the rest.

    Parameters
    ----------
    v, s : ndarray
        Innovation and its σ from S, in the unit plotted (NaN where the row was unused).

    Returns
    -------
    float or None
        None when no σ is finite.
    """
    fin = np.isfinite(s)
    if not fin.any():
        return None
    band = 2.0 * float(np.percentile(s[fin], 99))
    ok = np.isfinite(v)
    peak = float(np.max(np.abs(v[ok]))) if ok.any() else 0.0
    return 1.08 * max(band, peak, 1e-12)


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


def divert_on(fl: Flight, params: Any) -> np.ndarray:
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
    return np.asarray((thrust > frac * f_ss).any(axis=1))


def zoom_window(fl: Flight, period: float, summary: dict[str, Any]) -> tuple[float, float]:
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


def draw_figures(fl: Flight, summary: dict[str, Any], period: float, names: Sequence[str],
                 params: Any, truth_hist: Optional[dict[str, np.ndarray]],
                 truth_t0: float) -> list[Figure]:
    """
    Draw every figure the flight's columns allow, in the report's order.

    Parameters
    ----------
    fl : Flight
        Full-rate columns.
    summary : dict
        ``summary.json``.
    period : float
        IRU sample period, s.
    names : sequence of str
        Estimated states.
    params : Params or None
        The run's parameters (for the thrust-on threshold), when they could be loaded.
    truth_hist : dict or None
        Arrays of ``<bag>.truth.npz``.
    truth_t0 : float
        Its start time, s.

    Returns
    -------
    list of Figure
    """
    pl = _Plotter(fl, summary, period, divert_on(fl, params), truth_hist, truth_t0)
    figs = _estimate_figures(pl, names)
    if all(fl.has(c) for c in ('mismatch', 'switch_bound', 'divert_pred_z',
                               'divert_implied_z')):
        figs += _divert_figures(pl, zoom_window(fl, period, summary))
    if any(fl.has(f'innov_{a}') for a in AXES6):
        png = pl.innovations('innovations (measured − predicted) with ±2σ of S')
        figs.append(Figure(
            'innovations', 'Innovations of each IRU measurement with ±2σ from S',
            'Innovation = measured interval mean − predicted; the accelerometer rows are not '
            'used while frozen. Each panel holds both its largest innovation and the 2σ band '
            '(99th percentile).', png, dict(pl.limits)))
    if fl.has('nis') and fl.has('nis_dof'):
        figs.append(Figure(
            'nis', 'Normalised innovation squared against its χ² band',
            'Per sample (top) and as a moving average per degree of freedom (bottom).',
            pl.nis('normalised innovation squared (NIS) and its χ² 95 % band')))
    figs.append(Figure(
        'rates', 'Body-rate estimates', 'Estimate with ±1σ/±3σ bands; truth is the simulated '
        'rate at the estimate time.', pl.states([n for n in RATE_NAMES if n in names],
                                                'body rates [mrad/s]')))
    if fl.has('mass'):
        figs.append(Figure(
            'mass_inertia', 'Mass and inertia histories', 'Mass from the valve-model '
            'impulses and Isp; inertia I = I0 + K (m − m0).',
            pl.mass_inertia('mass [kg] and principal inertia [kg·m²]')))
    return figs


def _estimate_figures(pl: _Plotter, names: Sequence[str]) -> list[Figure]:
    """Draw the estimates of c.g., misalignments and other states, then their variances."""
    cg = [n for n in names if n in CG_NAMES]
    mis = [n for n in names if n in MISALIGNMENT_NAMES]
    others = [n for n in names if n not in (*CG_NAMES, *RATE_NAMES, *MISALIGNMENT_NAMES)]
    figs = []
    if cg:
        figs.append(Figure(
            'cg', 'c.g. offset estimates (cf. seed Figs 3, 4 and 7)',
            'Estimate with ±1σ/±3σ bands of the filter covariance; c.g. is updated only '
            'while a divert thruster fires.',
            pl.states(cg, 'c.g. offset from the nominal c.g., body axes [mm] (cf. seed Figs '
                      '3, 4, 7)')))
    if mis:
        figs.append(Figure(
            'misalignment', 'Divert-thruster misalignment estimates (cf. seed Figs 5, 6 and '
            '8)', "Estimate with ±1σ/±3σ bands; a thruster's misalignments are updated only "
            'while it produces thrust.',
            pl.states(mis, 'divert-thruster misalignments [mrad] (cf. seed Figs 5, 6, 8)')))
    if others:
        figs.append(Figure('other_states', 'Other estimated states',
                           'Estimate with ±1σ/±3σ bands.',
                           pl.states(others, 'other estimated states, each in its display unit')))
    if cg:
        figs.append(Figure(
            'cg_variance', 'Variances of the c.g. estimation errors (cf. seed Fig. 9)',
            'Diagonal of P, log scale.',
            pl.variances(cg, 'variance of the c.g. estimation error [mm²] (cf. seed Fig. 9)')))
    if mis:
        figs.append(Figure(
            'misalignment_variance', 'Variances of the misalignment estimation errors '
            '(cf. seed Fig. 10)', 'Diagonal of P, log scale.',
            pl.variances(mis, 'variance of the misalignment estimation error [mrad²] '
                         '(cf. seed Fig. 10)')))
    return figs


def _divert_figures(pl: _Plotter, win: tuple[float, float]) -> list[Figure]:
    """Draw the divert force against the switching bound: the flight and one second."""
    return [
        Figure('divert', 'Divert thrust: valve model against accelerometers, and the '
               'switching bound', 'The adaptive switch freezes c.g. and misalignment '
               'estimation (orange) while the mismatch exceeds the bound.',
               pl.divert('divert force: valve model vs accelerometer-implied, and the '
                         'adaptive switch [N]')),
        Figure('divert_zoom', f'Divert thrust, detail {win[0]:.2f}–{win[1]:.2f} s',
               'Full-rate interval means as steps over each IRU interval; truth (simulation) '
               'is the instantaneous thrust.',
               pl.divert(f'divert force detail, {win[0]:.2f} – {win[1]:.2f} s [N]', win)),
    ]
