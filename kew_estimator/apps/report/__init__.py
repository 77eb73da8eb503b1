# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator report DIR``: the post-flight report of a reduction, for sign-off.

Reads ``DIR/summary.json`` and streams the columns it needs from ``DIR/estimates.csv``
(both written by ``kew-estimator reduce``, :mod:`.inputs`) and writes

- ``DIR/report/*.png``: the figures (:mod:`.figures`: the seed's Figs 3-10 for this
  flight, the adaptive switch's divert-force comparison, innovations, NIS, rates, mass
  and inertia);
- ``DIR/report.html``: one self-contained page (inline CSS, the PNGs as base64 data
  URIs, no network asset) rendered from the jinja2 template
  ``templates/report.html.j2`` (:mod:`.page`), with a header (bag, parameter file and
  sha256, tool version, dates, completeness), the summary tables (estimates ± 1-sigma
  in the ICD's display units, relative sigma, correlation with ``|rho| > 0.9`` flagged,
  innovation whiteness and NIS consistency (:mod:`.stats`), samples processed and
  rejected by reason, the parameter file) and the figures.

Every file is written to a temporary name and moved into place with ``os.replace``
(:class:`kew_estimator.io.writers.AtomicFile`); ``report.html`` comes last, so it never
refers to a figure that is not there.

Exit status of ``main``: 0 report written; 1 ``DIR`` is not a reduction or the report
could not be written (one line on stderr); 2 usage error.
"""
from kew_estimator.apps.report.command import EXIT_FAIL, EXIT_OK, main, write_report
from kew_estimator.apps.report.common import (CG_NAMES, CORR_FLAG, FIG_DIR, HTML_NAME,
                                              MISALIGNMENT_NAMES, MODE_CODES, PROG,
                                              RATE_NAMES, WHITENESS_LAGS, ReportError,
                                              display_unit, si_unit, state_label)
from kew_estimator.apps.report.figures import Figure, draw_figures
from kew_estimator.apps.report.inputs import Flight, ParamInfo, load_summary, read_estimates
from kew_estimator.apps.report.page import render
from kew_estimator.apps.report.stats import (Stats, autocorrelation, chi2_interval,
                                             decimate_index, innovation_stats, intervals)

__all__ = ['CG_NAMES', 'CORR_FLAG', 'EXIT_FAIL', 'EXIT_OK', 'FIG_DIR', 'HTML_NAME',
           'MISALIGNMENT_NAMES', 'MODE_CODES', 'PROG', 'RATE_NAMES', 'WHITENESS_LAGS', 'Figure',
           'Flight', 'ParamInfo', 'ReportError', 'Stats', 'autocorrelation', 'chi2_interval',
           'decimate_index', 'display_unit', 'draw_figures', 'innovation_stats', 'intervals',
           'load_summary', 'main', 'read_estimates', 'render', 'si_unit', 'state_label',
           'write_report']
