# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``smoothed.csv`` and the ``smoothed`` block of ``summary.json`` (``reduce --smooth``).

The core's :class:`~kew_estimator.core.smoother.RtsSmoother` yields the smoothed
estimates latest first; :func:`write_smoothed` puts them in time order in a disk-backed
table (memory does not grow with the flight), writes the table as CSV with the numbers
of ``estimates.csv`` (the shortest text that reads back as the same double) and returns
the time averages over the record, weighted by interval length.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from kew_estimator.core.smoother import RtsSmoother
from kew_estimator.io.csvtext import csv_lines, time_texts
from kew_estimator.io.writers import AtomicFile, OutputError, Outputs

SMOOTHED_NAME = 'smoothed.csv'
#: table rows per block of CSV text
_CSV_BLOCK = 1000


class _Averages:
    """Interval-weighted sums of the smoothed and forward estimates, sigmas and errors."""

    def __init__(self, n: int, truth: Optional[np.ndarray]) -> None:
        self.sums = {k: np.zeros(n) for k in ('x', 's', 'xf', 'sf', 'e', 'ef')}
        self.weight = 0.0
        self.truth = truth

    def add(self, w: float, x: np.ndarray, sig: np.ndarray, x_forward: np.ndarray,
            sig_forward: np.ndarray) -> None:
        """Add one record of weight ``w`` (its interval length, s)."""
        acc = self.sums
        self.weight += w
        acc['x'] += w * x
        acc['s'] += w * sig
        acc['xf'] += w * x_forward
        acc['sf'] += w * sig_forward
        if self.truth is not None:
            acc['e'] += w * np.abs(x - self.truth)
            acc['ef'] += w * np.abs(x_forward - self.truth)

    def mean(self, key: str) -> np.ndarray:
        """Return the weighted mean of one sum (``x``, ``s``, ``xf``, ``sf``, ``e``, ``ef``)."""
        return self.sums[key] / (self.weight or 1.0)


def write_smoothed(smoother: RtsSmoother, outputs: Optional[Outputs] = None,
                   path: Optional[str | Path] = None,
                   truth: Optional[dict] = None) -> dict[str, Any]:
    """
    Smooth, write ``smoothed.csv`` and return the ``summary.json`` block.

    Parameters
    ----------
    smoother : RtsSmoother
        After the forward pass.
    outputs : kew_estimator.io.writers.Outputs, optional
        A reduction's outputs: the file joins them and is moved into place with them
        by ``outputs.commit`` (before ``summary.json``).
    path : str or Path, optional
        Without ``outputs``: write here, atomically (temporary file and rename);
        ``smoothed.csv`` in the working folder by default.
    truth : dict, optional
        ``state: value`` of a simulated flight, for time-averaged errors.

    Returns
    -------
    dict
        ``file``, ``records``, ``t_start``, ``start`` and ``sigma_start`` (smoothed
        estimate and 1-sigma at the first record), ``time_average`` and
        ``sigma_time_average`` (means over the record weighted by interval length),
        the forward filter's ``forward_time_average`` and
        ``forward_sigma_time_average``, and with ``truth`` the time-averaged absolute
        errors ``errors_time_average`` and ``forward_errors_time_average``.

    Raises
    ------
    OutputError
        When the file cannot be written (one line naming it).
    """
    names = smoother.state_names
    rows = smoother.records or len(smoother)
    tv = None
    if truth:
        tv = np.array([truth.get(s, math.nan) for s in names], dtype=float)
    avg = _Averages(smoother.n, tv)
    # smoothed rows arrive latest first: collect them in a (disk-backed) table
    with tempfile.TemporaryFile(dir=smoother.directory) as table_fh:
        table = np.memmap(table_fh, dtype='<f8', mode='w+',
                          shape=(max(rows, 1), 1 + 2 * smoother.n))
        _fill_table(smoother, table, rows, avg)
        epoch = int(getattr(outputs, 'epoch_ns', 0))
        _write_table(table, rows, names, outputs, path, epoch)
        first = table[0].tolist()
        del table
    return _summary_block(first, rows, names, avg, truth, epoch)


def _fill_table(smoother: RtsSmoother, table: np.ndarray, rows: int, avg: _Averages) -> None:
    """Run the backward pass into ``table`` (``t``, states, sigmas per row, time order)."""
    n = smoother.n
    i = rows
    for sm in smoother.smooth():
        i -= 1
        with np.errstate(invalid='ignore'):
            sig = np.sqrt(np.diagonal(sm.P))
            sigf = np.sqrt(np.diagonal(sm.P_forward))
        table[i, 0] = sm.t
        table[i, 1:1 + n] = sm.x
        table[i, 1 + n:] = sig
        avg.add(sm.dt, sm.x, sig, sm.x_forward, sigf)


def _write_table(table: np.ndarray, rows: int, names: Sequence[str],
                 outputs: Optional[Outputs], path: Optional[str | Path], epoch: int) -> None:
    """Write the header and the first ``rows`` rows of ``table`` as ``smoothed.csv``."""
    try:
        if outputs is not None:
            out = outputs._open(SMOOTHED_NAME, binary=False)  # committed with the rest
        else:
            out = AtomicFile(Path(path if path is not None else SMOOTHED_NAME))
    except OSError as exc:
        raise OutputError(f'{SMOOTHED_NAME}: cannot write ({exc.strerror})') from None
    try:
        fh = out.fh
        fh.write(','.join(['t', *names, *(f'sigma_{s}' for s in names)]) + '\n')
        for r0 in range(0, rows, _CSV_BLOCK):
            # t as in estimates.csv: the exact decimal of its stamp on the input clock
            part = np.asarray(table[r0:min(rows, r0 + _CSV_BLOCK)])
            fh.write(csv_lines(part[:, 1:], lead=time_texts(part[:, 0], epoch)).decode())
        if outputs is None:
            out.commit()
    except OSError as exc:
        if outputs is None:
            out.abort()
        raise OutputError(f'{SMOOTHED_NAME}: cannot write ({exc.strerror})') from None
    except BaseException:
        if outputs is None:
            out.abort()
        raise


def _summary_block(first: list[float], rows: int, names: Sequence[str], avg: _Averages,
                   truth: Optional[dict], epoch: int) -> dict[str, Any]:
    """Assemble the ``smoothed`` block of ``summary.json`` (see :func:`write_smoothed`)."""
    n = len(names)

    def named(v: Any) -> dict[str, float]:
        return dict(zip(names, [float(a) for a in v]))

    block: dict[str, Any] = {
        'file': SMOOTHED_NAME,
        'method': 'rts',
        'records': rows,
        't_start': first[0] + epoch / 1e9,
        'start': named(first[1:1 + n]),
        'sigma_start': named(first[1 + n:]),
        'time_average': named(avg.mean('x')),
        'sigma_time_average': named(avg.mean('s')),
        'forward_time_average': named(avg.mean('xf')),
        'forward_sigma_time_average': named(avg.mean('sf')),
    }
    if avg.truth is not None and truth:
        keep = [k for k, s in enumerate(names) if s in truth]
        e, ef = avg.mean('e'), avg.mean('ef')
        block['errors_time_average'] = {names[k]: float(e[k]) for k in keep}
        block['forward_errors_time_average'] = {names[k]: float(ef[k]) for k in keep}
    return block


__all__ = ['SMOOTHED_NAME', 'write_smoothed']
