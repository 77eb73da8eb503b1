# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
What the parts of the report share: names, file names, the error, and how a state reads.

Units are the ICD's (:func:`kew_estimator.icd.state_kind`); the report adds only the
Greek labels of the misalignments.
"""
from __future__ import annotations

from kew_estimator.icd import CG_NAMES, MEASUREMENT_NAMES, MISALIGNMENT_NAMES, RATE_NAMES
from kew_estimator.icd import state_kind

__all__ = ['CG_NAMES', 'MISALIGNMENT_NAMES', 'RATE_NAMES']

PROG = 'kew-estimator report'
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
#: IRU measurement rows, as the innovation columns of estimates.csv name them
AXES6 = MEASUREMENT_NAMES
MODE_CODES = {'active': 0, 'off': 1, 'frozen': 2}
MODE_TEXT = {
    'active': 'a divert thruster whose parameters are estimated produces thrust (valve '
              "model): c.g. and that thruster's misalignments are updated with all six "
              'IRU rows',
    'off': 'no estimated divert thruster fires: only the body rates are updated; c.g. and '
           'misalignments are held, their cross-covariances reset (seed modifications 1, 2)',
    'frozen': 'timing mismatch declared by the adaptive switch (accelerometer-implied '
              'divert force differs from the valve model by more than the bound): c.g. '
              'and misalignments frozen, only the gyro rows update the rates '
              '(seed modification 3)',
}
LABELS = {'dtheta1': 'Δθ1', 'dphi1': 'Δφ1', 'dpsi2': 'Δψ2', 'dphi2': 'Δφ2',
          'dtheta3': 'Δθ3', 'dphi3': 'Δφ3', 'dpsi4': 'Δψ4', 'dphi4': 'Δφ4'}
REJECT_REASONS = ('non_finite', 'duplicate', 'out_of_order', 'overlap', 'gated')


class ReportError(RuntimeError):
    """The folder is not a reduction, or the report could not be written."""


def display_unit(name: str) -> tuple[float, str]:
    """
    Return the scale from SI and the unit a state is shown in.

    Parameters
    ----------
    name : str
        State name.

    Returns
    -------
    (float, str)
        From the ICD's state kind; ``(1, '-')`` for a name it does not know.
    """
    try:
        kind = state_kind(name)
    except KeyError:
        return 1.0, '-'
    return kind.display_scale, kind.display_unit


def si_unit(name: str) -> str:
    """Return the SI unit of a state (``-`` for a name the ICD does not know)."""
    try:
        return state_kind(name).unit
    except KeyError:
        return '-'


def state_label(name: str) -> str:
    """Return how the report names a state (Greek letters for the misalignments)."""
    return LABELS.get(name, name)
