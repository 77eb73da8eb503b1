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
import math
import time
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple, Optional, Sequence

from kew_estimator import __version__
from kew_estimator.apps.report.common import (CORR_FLAG, FIG_DIR, MODE_TEXT, RATE_NAMES,
                                              REJECT_REASONS, WHITENESS_LAGS, display_unit,
                                              si_unit, state_label)
from kew_estimator.apps.report.figures import Figure
from kew_estimator.apps.report.inputs import Flight, ParamInfo
from kew_estimator.apps.report.stats import Stats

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


def _estimates(summary: dict[str, Any]) -> dict[str, Any]:
    names = list(summary.get('states') or summary['final'].keys())
    truth = summary.get('truth') or {}
    errs = summary.get('errors') or {}
    errs_sig = summary.get('errors_sigma') or {}
    head = ['state', 'unit', 'final estimate', '1σ', 'relative σ [%]', 'estimate ± 1σ']
    if truth:
        head += ['truth', 'error', 'error / σ']
    groups = []
    for group, members in (('estimated parameters (end of record)',
                            [n for n in names if n not in RATE_NAMES]),
                           ('body rates (end of record)', [n for n in names if n in RATE_NAMES])):
        if not members:
            continue
        rows = []
        for n in members:
            x = summary['final'].get(n)
            s = summary['sigma'].get(n)
            rel = (100.0 * s / abs(x)) if (x not in (None, 0) and s is not None) else None
            scale, unit = display_unit(n)
            pm = (f'{_num(x * scale, ".4g")} ± {_num(s * scale, ".2g")} {unit}'
                  if x is not None and s is not None else '–')
            cells = [cell(f'final-{n}', x), cell(f'sigma-{n}', s),
                     cell(f'relsigma-{n}', rel, '.3g'), Cell(None, 'num', '', pm)]
            if truth:
                cells += [cell(f'truth-{n}', truth.get(n)), cell(f'error-{n}', errs.get(n)),
                          cell(f'errsigma-{n}', errs_sig.get(n), '+.2f')]
            rows.append({'label': state_label(n), 'name': n, 'unit': si_unit(n),
                         'cells': cells})
        groups.append((group, rows))
    return {'head': head, 'groups': groups}


def _correlation(summary: dict[str, Any]) -> Optional[dict[str, Any]]:
    names = list(summary.get('states') or [])
    C = summary.get('correlation')
    if not names or not C:
        return None
    flagged = []
    rows = []
    for i, a in enumerate(names):
        cells = []
        for j, b in enumerate(names):
            v = C[i][j]
            if i == j:
                cls = 'num diag'
            elif v is not None and abs(v) > CORR_FLAG:
                cls = 'num flag'
                if i < j:
                    flagged.append((state_label(a), state_label(b), v))
            else:
                cls = 'num'
            c = cell(f'corr-{a}-{b}', v, '+.3f', cls)
            if c.text in ('-0.000', '+0.000'):
                c = c._replace(text='0.000')
            cells.append(c)
        rows.append((state_label(a), cells))
    return {'labels': [state_label(n) for n in names], 'rows': rows, 'flagged': flagged}


def _whiteness(st: Stats) -> dict[str, Any]:
    rows = []
    for r in st.whiteness:
        a = r['axis']
        cells = [cell(f'white-n-{a}', r['n'], 'd'), cell(f'white-mean-{a}', r['mean'], '+.3f'),
                 cell(f'white-rms-{a}', r['rms'], '.3f')]
        for k, rho in zip(WHITENESS_LAGS, r['rho']):
            cls = 'num flag' if math.isfinite(rho) and abs(rho) > r['bound'] else 'num'
            cells.append(cell(f'white-rho{k}-{a}', rho, '+.3f', cls))
        cells.append(cell(f'white-bound-{a}', r['bound'], '.3f'))
        rows.append((a if a in 'pqr' else 'f_' + a[1], cells))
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
    return {'head': ['measurement', 'samples used', 'mean ν/σ', 'rms ν/σ']
            + [f'ρ({k})' for k in WHITENESS_LAGS] + ['95 % bound ±'],
            'rows': rows, 'nis_mean': cell('nis-mean', m, '.3f'),
            'nis_lo': _num(lo, '.3f'), 'nis_hi': _num(hi, '.3f'), 'verdict': verdict,
            'nis_outside': cell('nis-outside', 100 * st.nis_outside_frac, '.1f'),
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
             'png_base64': base64.b64encode(f.png).decode('ascii')} for f in figures]
    return _environment().get_template(TEMPLATE).render(
        version=__version__, title=title, header=_header(summary, out_dir, fl, period),
        params=info, modes=MODE_TEXT, estimates=_estimates(summary),
        correlation=_correlation(summary), corr_flag=CORR_FLAG, whiteness=_whiteness(st),
        samples=_samples(summary), figures=figs, fig_dir=FIG_DIR)
