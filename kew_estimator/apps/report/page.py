# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The report's HTML: the numbers the page shows, as a context for ``report.html.j2``.

The functions here decide what each table holds and how each number is written; the
template (``templates/report.html.j2``, autoescaped) only lays them out. Every value
cell carries the exact number in ``data-value`` beside its formatted text, so a test
or a script can read the page without parsing the text.
"""
from __future__ import annotations

import base64
import datetime as _dt
import json
import math
import time
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple, Optional, Sequence

import numpy as np

from kew_estimator import __version__
from kew_estimator.apps.report.common import (CORR_FLAG, FIG_DIR, MODE_TEXT, RATE_NAMES,
                                              REJECT_REASONS, WHITENESS_LAGS, display_unit,
                                              si_unit, state_label)
from kew_estimator.apps.report.figures import Figure
from kew_estimator.apps.report.inputs import Flight, ParamInfo
from kew_estimator.apps.report.stats import consistency, Stats

TEMPLATE = 'report.html.j2'


class Cell(NamedTuple):
    """One table cell: ``id`` (None: a plain cell), css class, ``data-value`` and text."""

    id: Optional[str]
    cls: str
    data: str
    text: str


def _num(value: Any, fmt: str = '.6g') -> str:
    if value is None:
        return '–'
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return 'n/a'
    if fmt == 'd':
        return format(int(v), 'd')
    return format(v, fmt)


def cell(cell_id: str, value: Any, fmt: str = '.6g', cls: str = 'num') -> Cell:
    """Return a value cell: the exact value in ``data-value``, ``value`` formatted as text."""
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
    return Cell(cell_id, cls, data, _num(value, fmt))


def sigma_decimals(sigma: Optional[float], figures: int = 2) -> Optional[int]:
    """
    Return the decimals that show ``sigma`` to ``figures`` significant figures.

    The estimate, its truth and its error are written with the same decimals, so that
    every number of a row stops at the digit its σ still supports.

    Parameters
    ----------
    sigma : float or None
        σ in the unit shown.
    figures : int
        Significant figures of σ.

    Returns
    -------
    int or None
        None when σ is missing, zero or not finite.
    """
    if sigma is None or not math.isfinite(sigma) or sigma <= 0.0:
        return None
    exp = math.floor(math.log10(sigma))
    if round(sigma, figures - 1 - exp) >= 10.0 ** (exp + 1):
        exp += 1        # 0.0996 to two figures is 0.10, not 0.100
    return max(0, figures - 1 - exp)


def fixed(value: Optional[float], decimals: Optional[int], sign: bool = False) -> str:
    """Return ``value`` with ``decimals`` decimals (4 significant figures when None)."""
    if value is None:
        return '–'
    if not math.isfinite(value):
        return 'n/a'
    if decimals is None:
        return format(value, '+.4g' if sign else '.4g')
    text = format(value, f'{"+" if sign else ""}.{decimals}f')
    if text.lstrip('+-').strip('0.') == '':
        text = format(0.0, f'.{decimals}f')     # no "-0.00"
    return text


def two_figures(value: Optional[float]) -> str:
    """Return a positive quantity (a relative σ) to two significant figures."""
    if value is None or not math.isfinite(value):
        return '–' if value is None else 'n/a'
    return fixed(value, sigma_decimals(abs(value)) if value else 0)


def utc(t: Optional[float]) -> str:
    """Return a Unix time as ``YYYY-MM-DD HH:MM:SS.mmm UTC`` (``–`` when unknown)."""
    if t is None or not math.isfinite(float(t)):
        return '–'
    return _dt.datetime.fromtimestamp(float(t), _dt.timezone.utc).strftime(
        '%Y-%m-%d %H:%M:%S.%f')[:-3] + ' UTC'


def _header(summary: dict[str, Any], out_dir: Path, fl: Flight,
            period: float) -> dict[str, Any]:
    tool = summary.get('tool') or {}
    try:
        reduced = utc((out_dir / 'summary.json').stat().st_mtime)
    except OSError:
        reduced = '–'
    bag = summary.get('bag', '–')
    return {
        'bag': bag, 'bag_name': Path(str(bag)).name or bag,
        'complete': bool(summary.get('complete', True)), 'failure': summary.get('failure'),
        'tool_name': tool.get('name', 'kew_estimator'), 'tool_version': tool.get('version', '?'),
        't_start': utc(summary.get('t_start', fl.t0)), 't_end': utc(summary.get('t_end')),
        'span': float(fl.t[-1]) + period if fl.t.size else 0.0, 'samples': fl.t.size,
        'reduced': reduced, 'generated': utc(time.time()), 't0': utc(fl.t0),
        'truth_file': summary.get('truth_file', '') if summary.get('truth') else None,
    }


def _estimate_row(summary: dict[str, Any], n: str, truth_cols: bool) -> dict[str, Any]:
    """Return one row of an estimates table: every number in the state's display unit."""
    truth = summary.get('truth') or {}
    x = summary['final'].get(n)
    s = summary['sigma'].get(n)
    rel = (100.0 * s / abs(x)) if (x not in (None, 0) and s is not None) else None
    scale, unit = display_unit(n)
    dec = sigma_decimals(None if s is None else s * scale)
    cells = [Cell(f'final-{n}', 'num', _data(x), fixed(_scaled(x, scale), dec)),
             Cell(f'sigma-{n}', 'num', _data(s),
                  fixed(_scaled(s, scale), dec if dec is not None else None)),
             Cell(f'relsigma-{n}', 'num', _data(rel), two_figures(rel))]
    if truth_cols:
        t = truth.get(n)
        e = (summary.get('errors') or {}).get(n)
        cells += [Cell(f'truth-{n}', 'num', _data(t), fixed(_scaled(t, scale), dec)),
                  Cell(f'error-{n}', 'num', _data(e), fixed(_scaled(e, scale), dec, sign=True)),
                  cell(f'errsigma-{n}', (summary.get('errors_sigma') or {}).get(n), '+.2f')]
    return {'label': state_label(n), 'name': n, 'unit': unit, 'si_unit': si_unit(n),
            'cells': cells}


def _data(value: Any) -> str:
    return cell('', value).data


def _scaled(value: Optional[float], scale: float) -> Optional[float]:
    return None if value is None else float(value) * scale


def _estimates(summary: dict[str, Any], considered: Sequence[str]) -> dict[str, Any]:
    """Return the estimated states (parameters, then rates) and the considered ones, apart."""
    names = list(summary.get('states') or summary['final'].keys())
    truth = bool(summary.get('truth'))
    head = ['state', 'unit', 'estimate', '1σ', 'relative σ [%]']
    if truth:
        head += ['truth', 'error', 'error / σ']
    groups = []
    for group, members in (('estimated parameters (end of record)',
                            [n for n in names if n not in RATE_NAMES and n not in considered]),
                           ('body rates (end of record)', [n for n in names if n in RATE_NAMES])):
        if members:
            groups.append((group, [_estimate_row(summary, n, truth) for n in members]))
    return {'head': head, 'groups': groups,
            'considered_head': ['state', 'unit', 'value (prior)', '1σ (prior)',
                                'relative σ [%]'],
            'considered': [_estimate_row(summary, n, False) for n in names if n in considered]}


def considered_states(names: Sequence[str], params: Any, fl: Flight) -> list[str]:
    """
    Return the states the filter carries but never updates (considered states).

    From the run's parameters (:class:`kew_estimator.core.layout.StateLayout`) when they
    could be loaded, else from the record: a state other than a rate whose estimate
    never moved over the whole flight.
    """
    if params is not None:
        try:
            from kew_estimator.core.layout import (KIND_CONSIDERED, KIND_FLEX_CONSIDERED,
                                                   StateLayout)

            layout = StateLayout(params)
            if tuple(layout.names) == tuple(names):
                return [n for n, k in zip(layout.names, layout.kind.tolist())
                        if k in (KIND_CONSIDERED, KIND_FLEX_CONSIDERED)]
        except Exception:  # noqa: BLE001 - the record still tells
            pass
    out = []
    for n in names:
        if n in RATE_NAMES or not fl.has(n):
            continue
        col = fl[n]
        if col.size and bool(np.all(col == col[0])):
            out.append(n)
    return out


def _correlation(summary: dict[str, Any], considered: Sequence[str],
                 ) -> Optional[dict[str, Any]]:
    """Return the estimated states' correlation matrix, and the full one (``corr-a-b``)."""
    names = list(summary.get('states') or [])
    C = summary.get('correlation')
    if not names or not C:
        return None
    flagged = []
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            v = C[i][j]
            if i < j and v is not None and abs(v) > CORR_FLAG:
                flagged.append((state_label(a), state_label(b), v))
    shown = [i for i, n in enumerate(names) if n not in considered]
    return {'full': _matrix(names, C, range(len(names)), 'corr'),
            'estimated': _matrix(names, C, shown, 'corre'),
            'flagged': flagged, 'n_full': len(names), 'n_estimated': len(shown)}


def _matrix(names: Sequence[str], C: Sequence[Sequence[Any]], index: Sequence[int],
            prefix: str) -> dict[str, Any]:
    rows = []
    for i in index:
        cells = []
        for j in index:
            v = C[i][j]
            if i == j:
                cls = 'num diag'
            elif v is not None and abs(v) > CORR_FLAG:
                cls = 'num flag'
            else:
                cls = 'num'
            c = cell(f'{prefix}-{names[i]}-{names[j]}', v, '+.3f', cls)
            if c.text in ('-0.000', '+0.000'):
                c = c._replace(text='0.000')
            cells.append(c)
        rows.append((state_label(names[i]), cells))
    return {'labels': [state_label(names[i]) for i in index], 'rows': rows}


def _whiteness(st: Stats, summary: dict[str, Any]) -> dict[str, Any]:
    rows = []
    for r in st.whiteness:
        a = r['axis']
        cells = [cell(f'white-n-{a}', r['n'], 'd'), cell(f'white-mean-{a}', r['mean'], '+.3f'),
                 cell(f'white-rms-{a}', r['rms'], '.3f')]
        for k, rho in zip(WHITENESS_LAGS, r['rho']):
            cls = 'num over' if math.isfinite(rho) and abs(rho) > r['bound'] else 'num'
            cells.append(cell(f'white-rho{k}-{a}', rho, '+.3f', cls))
        cells.append(cell(f'white-bound-{a}', r['bound'], '.3f'))
        rows.append((a if a in 'pqr' else 'f_' + a[1], cells))
    lo, hi = st.nis_band
    verdict = consistency(st, summary.get('errors_sigma'))
    return {'head': ['measurement', 'samples used', 'mean ν/σ', 'rms ν/σ']
            + [f'ρ({k})' for k in WHITENESS_LAGS] + ['95 % bound ±'],
            'rows': rows, 'nis_mean': cell('nis-mean', st.nis_mean_per_dof, '.3f'),
            'nis_lo': _num(lo, '.3f'), 'nis_hi': _num(hi, '.3f'),
            'verdict': verdict,
            'nis_outside': cell('nis-outside', 100 * st.nis_outside_frac, '.1f'),
            'nis_below': cell('nis-below', 100 * st.nis_below_frac, '.1f'),
            'nis_above': cell('nis-above', 100 * st.nis_above_frac, '.1f'),
            'nis_samples': st.nis_samples}


def _samples(summary: dict[str, Any]) -> list[tuple[str, bool, Cell]]:
    """Rows (label, indented, value cell) of the samples table."""
    s = summary['samples']
    rej = summary.get('rejected_by_reason') or {}
    vrej = summary.get('valve_rejected_by_reason') or {}
    inp = summary.get('input') or {}
    mt = summary.get('mode_time') or {}
    rows = [('IRU samples processed', False, cell('samples-processed', s.get('processed'), 'd')),
            ('IRU samples rejected (total)', False,
             cell('samples-rejected', s.get('rejected'), 'd'))]
    rows += [(f'rejected: {reason}', True, cell(f'rejected-{reason}', rej.get(reason, 0), 'd'))
             for reason in sorted(set(REJECT_REASONS) | set(rej))]
    rows += [(f'valve entries dropped: {reason}', False,
              cell(f'valve-rejected-{reason}', vrej[reason], 'd')) for reason in sorted(vrej)]
    if not vrej:
        rows.append(('valve entries dropped', False, cell('valve-rejected-total', 0, 'd')))
    for key, text in (('iru_messages', 'IRU messages in the bag'),
                      ('valve_messages', 'valve-command messages in the bag'),
                      ('late_after_reorder_window', 'messages later than the reorder window')):
        if key in inp:
            rows.append((text, False, cell(f'input-{key}', inp[key], 'd')))
    rows.append(('adaptive-switch events (freeze + resume)', False,
                 cell('switches-count', (summary.get('switches') or {}).get('count', 0), 'd')))
    rows += [(f'time in mode {m} [s]', False, cell(f'mode-time-{m}', mt[m], '.3f'))
             for m in ('active', 'off', 'frozen') if m in mt]
    resets = summary.get('resets')
    if isinstance(resets, (list, dict)):
        count = len(resets) if isinstance(resets, list) else resets.get('count', len(resets))
        rows.append(('filter resets (gap, clock jump)', False,
                     cell('resets-count', count, 'd')))
        by_reason = resets.get('by_reason') if isinstance(resets, dict) else None
        rows += [(f'reset: {reason}', True, cell(f'resets-{reason}', n, 'd'))
                 for reason, n in (by_reason or {}).items()]
    if 'isp_scale' in summary:
        rows.append(('Isp calibration factor', False,
                     cell('isp-scale', summary['isp_scale'], '.6g')))
    rows += [(f'bag reader note: {k}', False, Cell(None, 'num', '', str(v)))
             for k, v in (inp.get('notes') or {}).items()]
    return rows


@lru_cache(maxsize=1)
def _environment() -> Any:
    import jinja2

    templates = resources.files(__package__).joinpath('templates')

    def load(name: str) -> tuple[str, str, Any]:
        path = templates.joinpath(name)
        # the path names the template in tracebacks; the files do not change in a run
        return path.read_text(encoding='utf-8'), str(path), lambda: True

    # a function loader over importlib.resources: the templates are found in a wheel, an
    # egg or colcon's install alike, zipped or not
    return jinja2.Environment(loader=jinja2.FunctionLoader(load), autoescape=True,
                              trim_blocks=True, lstrip_blocks=True,
                              undefined=jinja2.StrictUndefined)


def render(summary: dict[str, Any], info: ParamInfo, out_dir: Path, fl: Flight,
           period: float, st: Stats, figures: Sequence[Figure]) -> str:
    """
    Return the report page.

    Parameters
    ----------
    summary : dict
        ``summary.json``.
    info : ParamInfo
        The parameter file and its check.
    out_dir : Path
        The reduction's folder (for the date it was reduced).
    fl : Flight
        Full-rate columns.
    period : float
        IRU sample period, s.
    st : Stats
        Innovation and NIS statistics.
    figures : sequence of Figure
        In the order shown.

    Returns
    -------
    str
        The HTML document.
    """
    title = f'kew_estimator report: {Path(str(summary.get("bag", ""))).name}'
    if not summary.get('complete', True):
        title = 'INCOMPLETE - ' + title
    figs = [{'name': f.name, 'title': f.title, 'caption': f.caption,
             'limits': json.dumps(f.limits, allow_nan=False) if f.limits else '',
             'png_base64': base64.b64encode(f.png).decode('ascii')} for f in figures]
    names = [n for n in (summary.get('states') or list(summary['final'])) if isinstance(n, str)]
    considered = considered_states(names, info.params, fl)
    return _environment().get_template(TEMPLATE).render(
        version=__version__, title=title, header=_header(summary, out_dir, fl, period),
        params=info, modes=MODE_TEXT, estimates=_estimates(summary, considered),
        correlation=_correlation(summary, considered), corr_flag=CORR_FLAG,
        whiteness=_whiteness(st, summary), samples=_samples(summary), figures=figs,
        fig_dir=FIG_DIR)
