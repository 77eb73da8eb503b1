# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""``kew-estimator report DIR``: read a reduction, draw, render and write the report."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.progress import ProgressLine
from kew_estimator.apps.report.common import AXES6, FIG_DIR, HTML_NAME, PROG, ReportError
from kew_estimator.apps.report.figures import draw_figures
from kew_estimator.apps.report.inputs import (Flight, ParamInfo, param_info, truth_history,
                                              load_summary, read_estimates)
from kew_estimator.apps.report.page import render
from kew_estimator.apps.report.stats import innovation_stats
from kew_estimator.io.writers import AtomicFile

EXIT_OK, EXIT_FAIL = 0, 1


def _wanted_columns(names: Sequence[str]) -> list[str]:
    cols = [*names, *(f'sigma_{n}' for n in names), 'nis', 'nis_dof',
            *(f'innov_{a}' for a in AXES6), *(f'innov_sigma_{a}' for a in AXES6),
            'mass', 'Ix', 'Iy', 'Iz', 'divert_pred_x', 'divert_pred_y', 'divert_pred_z',
            'divert_implied_x', 'divert_implied_y', 'divert_implied_z', 'mismatch',
            'switch_bound', 'thrust_dvt1', 'thrust_dvt2', 'thrust_dvt3', 'thrust_dvt4']
    return cols


def _sample_period(info: ParamInfo, fl: Flight) -> float:
    """Return the IRU period of the run's parameters, else the estimates' median spacing."""
    period = 0.0
    try:
        period = float(info.params.iru.sample_period)
    except AttributeError:
        pass
    if not period > 0.0:
        period = float(np.median(np.diff(fl.t))) if fl.t.size > 1 else 0.01
    return period


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` under a temporary name beside ``path``, sync, and move it into place."""
    out = AtomicFile(path, binary=True)
    try:
        out.fh.write(data)
        out.commit()
    except BaseException:
        out.abort()
        raise


def write_report(out_dir: str | Path, bag: Optional[str | Path] = None,
                 params: Any = None, progress: Optional[ProgressLine] = None) -> Path:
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
    progress : ProgressLine, optional
        Where to show each stage (the command's terminal line); by default nothing is
        shown.

    Returns
    -------
    Path
        ``out_dir / 'report.html'``.

    Raises
    ------
    ReportError
        When ``out_dir`` is not a reduction or the report cannot be written.
    """
    line = ProgressLine(PROG, enabled=False) if progress is None else progress
    return _write_report(Path(out_dir), bag, params, line)


def _write_report(out_dir: Path, bag: Optional[str | Path], params: Any,
                  line: ProgressLine) -> Path:
    """Do :func:`write_report`, showing each stage on ``line``."""
    line.update('reading the estimates', 0.0)
    summary = load_summary(out_dir)
    names = [n for n in (summary.get('states') or list(summary['final'])) if isinstance(n, str)]
    fl = read_estimates(out_dir / 'estimates.csv', _wanted_columns(names))
    missing = [n for n in names if not fl.has(n) or not fl.has(f'sigma_{n}')]
    if missing:
        raise ReportError(f'{out_dir / "estimates.csv"}: no column for {", ".join(missing)}')
    info = param_info(summary, params)
    period = _sample_period(info, fl)
    hist, hist_t0 = truth_history(summary, out_dir, Path(bag) if bag is not None else None)
    line.update('innovation statistics', 0.2)
    st = innovation_stats(fl)
    line.update('drawing the figures', 0.3)
    figs = draw_figures(fl, summary, period, names, info.params, hist, hist_t0)
    line.update('rendering the page', 0.9)
    page = render(summary, info, out_dir, fl, period, st, figs).encode('utf-8')
    line.update('writing', 0.95)
    fig_dir = out_dir / FIG_DIR
    try:
        fig_dir.mkdir(exist_ok=True)
        for f in figs:
            _write(fig_dir / f'{f.name}.png', f.png)
        # the page last, so it never refers to a figure that is not there
        _write(out_dir / HTML_NAME, page)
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
        with ProgressLine(PROG, ticker=True) as line:
            path = write_report(args.dir, bag=args.bag, params=args.params, progress=line)
    except ReportError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_FAIL
    if not args.quiet:
        print(f'{path} ({time.monotonic() - t0:.1f} s)')
    if not load_summary(Path(args.dir)).get('complete', True):
        print(f'{PROG}: warning: {args.dir} is an incomplete reduction (complete: false); '
              'the report says so', file=sys.stderr)
    return EXIT_OK
