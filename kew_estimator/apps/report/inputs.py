# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
What the report reads.

``summary.json``, columns of ``estimates.csv``, the parameter file (verified by its
sha256) and, for simulated flights, ``<bag>.truth.npz``.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional

import numpy as np

from kew_estimator.apps.report.common import MODE_CODES, ReportError

#: arrays of ``<bag>.truth.npz`` the figures use (the others are not decompressed)
_TRUTH_KEYS = ('t', 'mass', 'inertia', 'thrust', 'estimate_time', 'estimate_rates')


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


def param_info(summary: dict[str, Any], params: Any) -> ParamInfo:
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


def truth_history(summary: dict[str, Any], out_dir: Path,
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
