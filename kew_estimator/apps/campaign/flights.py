# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
What runs on a worker: one flight reduced (or simulated, then reduced) into its folder.

Every function here is a plain function of picklable arguments, so dask.distributed
ships it to any worker by reference; the workers import ``kew_estimator`` themselves.
A flight is reduced by :func:`kew_estimator.reduce_bag` into
``DIR/flights/.partial/<id>.<pid>.<token>/`` and that folder is renamed to
``DIR/flights/<id>/`` only once ``reduce_bag`` has committed every file: a flight
folder is whole or absent. A task that is run twice (its worker died after the rename)
finds the folder and reports it without reducing again.

The row of a flight (:func:`flight_row`) is what ``campaign.csv`` holds: ``id``,
``status``, ``final_<state>``, ``sigma_<state>``, ``truth_<state>`` and a few numbers
for the campaign's statistics (``nees``, ``divert_duty``, ...).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import time
import uuid
from pathlib import Path
from typing import Any, Optional, Sequence

from kew_estimator.apps.campaign.manifest import Flight

FLIGHTS = 'flights'
PARTIAL = '.partial'
SUMMARY = 'summary.json'
#: the ICD's parameter states: the ones a truth file gives and NEES is taken over
PARAMETER_STATES = ('x_cg', 'y_cg', 'z_cg', 'dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3',
                    'dphi3', 'dpsi4', 'dphi4')


def one_line(exc: BaseException) -> str:
    """
    Return an exception as the one-line reason a failed flight is recorded with.

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    str
    """
    from kew_estimator import ParamError

    text = ' '.join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, ParamError):
        return f'refused parameter file: {text}'
    known = ('BagError', 'BagTruncated', 'ReduceError', 'NoSamplesError', 'OutputError',
             'SimError')
    return text if type(exc).__name__ in known else f'{type(exc).__name__}: {text}'


def flight_dir(out: str | Path, flight_id: str) -> Path:
    """Return ``DIR/flights/<id>``."""
    return Path(out) / FLIGHTS / flight_id


def is_done(out: str | Path, flight_id: str) -> bool:
    """Return whether the flight has its outputs (its folder is only ever whole)."""
    return (flight_dir(out, flight_id) / SUMMARY).is_file()


def reduce_flight(flight: Flight, out: str) -> dict[str, Any]:
    """
    Reduce one flight into ``DIR/flights/<id>/`` exactly as ``kew-estimator reduce`` would.

    Parameters
    ----------
    flight : Flight
        The flight.
    out : str
        The campaign folder ``DIR``.

    Returns
    -------
    dict
        Its row (:func:`flight_row`), with ``reduced`` (whether this call reduced it),
        ``elapsed_s`` and ``cpu_s`` (wall and CPU time in the reduction); a failure
        gives ``status`` = the one-line reason and no outputs.
    """
    from kew_estimator import reduce_bag

    dest = flight_dir(out, flight.id)
    if (dest / SUMMARY).is_file():
        return dict(flight_row(flight, dest), reduced=False, elapsed_s=0.0, cpu_s=0.0)
    partial = Path(out) / FLIGHTS / PARTIAL / f'{flight.id}.{os.getpid()}.{uuid.uuid4().hex[:8]}'
    partial.parent.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        reduce_bag(flight.bag, flight.params, partial)
    except Exception as exc:   # any failure is this flight's alone
        shutil.rmtree(partial, ignore_errors=True)
        return failed_row(flight, one_line(exc), elapsed_s=time.perf_counter() - t0)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    try:
        os.rename(partial, dest)
    except OSError:
        # an earlier attempt of this task got there first: its folder stands
        shutil.rmtree(partial, ignore_errors=True)
        if not (dest / SUMMARY).is_file():
            raise
    return dict(flight_row(flight, dest), reduced=True, elapsed_s=elapsed, cpu_s=cpu)


def reduce_flights(flights: Sequence[Flight], out: str) -> list[dict[str, Any]]:
    """
    Reduce a batch of flights one after the other (one task for several short flights).

    Parameters
    ----------
    flights : sequence of Flight
    out : str
        The campaign folder.

    Returns
    -------
    list of dict
        One row per flight, in order.
    """
    return [reduce_flight(f, out) for f in flights]


def failed_row(flight: Flight, reason: str, **extra: Any) -> dict[str, Any]:
    """Return the row of a flight that failed."""
    return {'id': flight.id, 'status': reason, 'reduced': False, **extra}


def read_truth(path: Optional[str]) -> dict[str, float]:
    """
    Return the ``state: value`` pairs of a truth file (flat or under ``states``/``truth``).

    Parameters
    ----------
    path : str or None

    Returns
    -------
    dict
        Empty when there is no file or it gives no state.
    """
    if path is None:
        return {}
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return _states_of(doc)


def _states_of(doc: Any) -> dict[str, float]:
    if not isinstance(doc, dict):
        return {}
    flat = {k: float(v) for k, v in doc.items()
            if k in PARAMETER_STATES and isinstance(v, (int, float)) and not isinstance(v, bool)}
    if flat:
        return flat
    for key in ('states', 'truth', 'final', 'values'):
        found = _states_of(doc.get(key))
        if found:
            return found
    return {}


def _divert_duty(summary: dict[str, Any], flight: Flight) -> float:
    """Return the divert-1 duty of the flight from its truth file (nan without one)."""
    for path in (flight.truth, summary.get('truth_file')):
        if path:
            try:
                duty = json.loads(Path(path).read_text()).get('divert1_duty')
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(duty, (int, float)):
                return float(duty)
    return math.nan


def nees(summary: dict[str, Any], truth: dict[str, float]) -> tuple[float, int]:
    """
    Return the normalised estimation error squared over the parameter states with truth.

    Parameters
    ----------
    summary : dict
        ``summary.json`` (``final``, ``sigma``, ``states``, ``correlation``).
    truth : dict
        State to true value.

    Returns
    -------
    tuple of (float, int)
        ``e^T P^-1 e`` and its degrees of freedom (nan, 0 when none or P is singular).
    """
    import numpy as np

    names = list(summary.get('states') or summary['final'])
    idx = [i for i, n in enumerate(names) if n in truth and n in PARAMETER_STATES]
    if not idx:
        return math.nan, 0
    sig = np.array([summary['sigma'][names[i]] for i in idx], dtype=float)
    err = np.array([summary['final'][names[i]] - truth[names[i]] for i in idx], dtype=float)
    corr = np.asarray(summary.get('correlation') or np.eye(len(names)), dtype=float)
    C = corr[np.ix_(idx, idx)]
    P = C * np.outer(sig, sig)
    try:
        value = float(err @ np.linalg.solve(P, err))
    except np.linalg.LinAlgError:
        return math.nan, 0
    return (value, len(idx)) if math.isfinite(value) else (math.nan, 0)


def flight_row(flight: Flight, dest: Path) -> dict[str, Any]:
    """
    Return the ``campaign.csv`` row of a reduced flight from its ``summary.json``.

    Parameters
    ----------
    flight : Flight
    dest : Path
        Its folder.

    Returns
    -------
    dict
        ``id``, ``status`` (``ok``, or ``incomplete: <reason>`` for a bag that broke off),
        ``final_*``, ``sigma_*``, ``truth_*``, ``nees``, ``nees_dof``, ``divert_duty``,
        ``processed``, ``rejected``.
    """
    summary = json.loads((dest / SUMMARY).read_text())
    truth = read_truth(flight.truth) or {k: float(v) for k, v in
                                          (summary.get('truth') or {}).items()}
    complete = bool(summary.get('complete', True))
    row: dict[str, Any] = {
        'id': flight.id,
        'status': 'ok' if complete else f'incomplete: {summary.get("failure")}'}
    for name, value in summary['final'].items():
        row[f'final_{name}'] = value
    for name, value in summary['sigma'].items():
        row[f'sigma_{name}'] = value
    for name in summary['final']:
        if name in truth:
            row[f'truth_{name}'] = truth[name]
    row['nees'], row['nees_dof'] = nees(summary, truth)
    row['divert_duty'] = _divert_duty(summary, flight)
    row['processed'] = summary['samples']['processed']
    row['rejected'] = summary['samples']['rejected']
    return row
