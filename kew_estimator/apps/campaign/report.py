# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``DIR/report.html``: one self-contained page for a whole campaign.

Read from ``campaign.csv`` and ``campaign.json`` only (:mod:`.stats`), drawn by
:mod:`.figures` and rendered from ``templates/campaign.html.j2`` with the PNGs as
base64 data URIs: error histograms per parameter with the normal curves of the
reported sigma, NEES against its chi-square band, 1/2/3-sigma coverage, RMS error
against RMS sigma, normalised error against divert duty and against truth magnitude,
failures grouped by reason, and the worst flights (largest NEES, or largest error in
sigma without full covariance), each linked to its own post-flight report, written
for them alone (:func:`kew_estimator.apps.report.write_report`). It aggregates, so it
reads the same for 10 flights and for 10 000.
"""
from __future__ import annotations

import base64
import json
from collections import Counter
from importlib import resources
from pathlib import Path
from typing import Any, Optional

import numpy as np

from kew_estimator.apps.campaign import figures
from kew_estimator.apps.campaign.runner import CSV_NAME, JSON_NAME, write_atomic
from kew_estimator.apps.campaign.stats import parameter_errors, read_table
from kew_estimator.apps.report.common import display_unit, state_label

HTML_NAME = 'report.html'
#: flights listed (and given their own report) as the worst
WORST = 6
#: failure reasons listed, most frequent first
REASONS = 12


def _uri(png: Optional[bytes]) -> Optional[str]:
    return None if png is None else 'data:image/png;base64,' + base64.b64encode(png).decode()


def _state_rows(stats: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for name, s in stats.items():
        scale, unit = display_unit(name)
        rows.append({'label': state_label(name), 'unit': unit, 'n': s['n'],
                     'mean': s['mean_error'] * scale, 'rms_error': s['rms_error'] * scale,
                     'rms_sigma': s['rms_sigma'] * scale,
                     'ratio': s['rms_error_over_sigma'], 'coverage': s['coverage']})
    return rows


def _worst(table: dict[str, np.ndarray], errors: dict[str, Any], out: Path) -> list[dict]:
    """Return the worst flights by NEES (by largest |error| / sigma without NEES)."""
    n = table['id'].size
    score = np.full(n, -np.inf)
    zmax = np.full(n, np.nan)
    for e in errors.values():
        z = np.abs(e['error'] / e['sigma'])
        zmax[e['index']] = np.fmax(zmax[e['index']], z)
    if 'nees' in table:
        score = np.where(np.isfinite(table['nees']), table['nees'], -np.inf)
    score = np.where(np.isfinite(score), score, np.where(np.isfinite(zmax), zmax ** 2, -np.inf))
    order = [i for i in np.argsort(-score, kind='stable')[:WORST] if np.isfinite(score[i])]
    rows = []
    for i in order:
        fid = str(table['id'][i])
        rows.append({'id': fid, 'nees': float(table['nees'][i]) if 'nees' in table else None,
                     'zmax': float(zmax[i]), 'link': _flight_report(out, fid)})
    return rows


def _flight_report(out: Path, fid: str) -> Optional[str]:
    """Write the post-flight report of one flight (once); return its relative link."""
    folder = out / 'flights' / fid
    if not (folder / 'report.html').is_file():
        from kew_estimator.apps.report import write_report

        try:
            summary = json.loads((folder / 'summary.json').read_text())
            write_report(folder, bag=summary.get('bag'))
        except Exception:   # the campaign report stands without that flight's page
            return f'flights/{fid}/summary.json' if (folder / 'summary.json').is_file() else None
    return f'flights/{fid}/report.html'


def _failures(table: dict[str, np.ndarray]) -> tuple[int, list[tuple[str, int, list[str]]]]:
    failed = [(str(i), str(s)) for i, s in zip(table['id'], table['status']) if s != 'ok']
    counts = Counter(s for _, s in failed)
    groups = [(reason, k, [i for i, s in failed if s == reason][:5])
              for reason, k in counts.most_common(REASONS)]
    return len(failed), groups


def render_page(out: Path) -> str:
    """
    Return the report's HTML for a campaign folder.

    Parameters
    ----------
    out : Path
        Holds ``campaign.csv`` and ``campaign.json``.

    Returns
    -------
    str
    """
    import jinja2

    data = json.loads((out / JSON_NAME).read_text())
    table = read_table(out / CSV_NAME)
    errors = parameter_errors(table)
    stats = data.get('statistics', {})
    nees = stats.get('nees')
    figs: dict[str, Optional[str]] = {}
    if errors:
        figs['errors'] = _uri(figures.error_histograms(errors))
        figs['coverage'] = _uri(figures.coverage_figure(stats['states']))
        figs['rms'] = _uri(figures.rms_figure(stats['states']))
        duty = table.get('divert_duty', np.full(table['id'].size, np.nan))
        figs['duty'] = _uri(figures.dependence_figure(errors, duty, 'duty'))
        figs['truth'] = _uri(figures.dependence_figure(errors, duty, 'truth'))
    if nees:
        ok = (table['status'] == 'ok') & np.isfinite(table['nees']) & \
            (table['nees_dof'] == nees['dof'])
        figs['nees'] = _uri(figures.nees_figure(table['nees'][ok], nees['dof'],
                                                tuple(nees['flight_band'])))
    n_failed, reasons = _failures(table)
    env = jinja2.Environment(autoescape=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    text = resources.files('kew_estimator.apps.campaign').joinpath(
        'templates/campaign.html.j2').read_text()
    return env.from_string(text).render(
        out=str(out), data=data, run=data.get('run', {}), states=_state_rows(stats['states']),
        nees=nees, figs=figs, worst=_worst(table, errors, out), n_failed=n_failed,
        reasons=reasons, expected=stats.get('expected_coverage', [0.683, 0.954, 0.997]))


def write_campaign_report(out: str | Path) -> Path:
    """
    Write ``DIR/report.html`` (atomically) from the campaign's CSV and JSON.

    Parameters
    ----------
    out : str or Path
        The campaign folder.

    Returns
    -------
    Path
    """
    out = Path(out)
    html = render_page(out)
    path = out / HTML_NAME
    write_atomic(path, lambda fh: fh.write(html))
    return path
