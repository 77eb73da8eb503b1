# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Plain events into the estimator and records out of it.

These are the only types that cross the boundary between the ROS-free core and the
shells (live node, bag reducer). Times are float seconds on the input clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Union

import numpy as np

from kew_estimator.core.layout import MODE_NAMES, RecordColumns


@dataclass(frozen=True)
class IruSample:
    """
    One IRU sample (ICD sections 4 and 5).

    Attributes
    ----------
    t : float
        ``header.stamp``: end of the integration interval, s.
    rate : tuple of float
        Mean body rate over the interval, rad/s (``angular_velocity``).
    accel : tuple of float
        Mean specific force over the interval, m/s^2 (``linear_acceleration``).
    gyro_var, accel_var : tuple of float or None
        Diagonal variances from the message, or None when unknown (all zero).
    receipt : float or None
        Receipt time on the receiver's clock, when known (diagnostics only).
    """

    t: float
    rate: tuple[float, float, float]
    accel: tuple[float, float, float]
    gyro_var: Optional[tuple[float, float, float]] = None
    accel_var: Optional[tuple[float, float, float]] = None
    receipt: Optional[float] = None


@dataclass(frozen=True)
class ValveCommand:
    """
    Valve commands taking effect at the driver at time ``t`` (ICD section 5).

    Attributes
    ----------
    t : float
        ``header.stamp``, s.
    commands : tuple of (str, float)
        Valve name (``acs1..acs4``, ``dvt1..dvt4``) and command (>= 0.5 open).
        Entries have not been validated yet: the estimator counts and drops bad ones.
    receipt : float or None
        Receipt time on the receiver's clock, when known.
    """

    t: float
    commands: tuple[tuple[str, float], ...]
    receipt: Optional[float] = None


Event = Union[IruSample, ValveCommand]


@dataclass
class Record:
    """
    The estimator's output for one processed IRU sample.

    Attributes
    ----------
    t : float
        Estimate time, s: the end of the modelled IRU interval (``stamp`` with the
        first-order lag model, ``stamp - iru.delay`` with the pure delay).
    stamp : float
        The IRU sample's ``header.stamp``.
    x : ndarray, shape (n,)
        Posterior state at ``t`` in the order of ``Params.state_names``.
    P : ndarray, shape (n, n)
        Posterior covariance.
    mode : str
        ``active`` (c.g./misalignments being estimated), ``off`` (no estimated divert
        thruster firing: rates only), ``frozen`` (timing mismatch declared: rates only).
    active : ndarray of bool, shape (n,)
        Which states the update could change on this sample.
    innovation : ndarray, shape (6,)
        z - h(x) of [p, q, r, fx, fy, fz] (rad/s, m/s^2) before the update.
    S : ndarray, shape (6, 6)
        Innovation covariance of the rows used (unused rows carry NaN).
    nis : float
        Normalised innovation squared of the rows used.
    nis_dof : int
        Number of measurement rows used.
    divert_predicted : ndarray, shape (3,)
        Divert force over the interval from the valve model, body axes, N.
    divert_implied : ndarray, shape (3,)
        Divert force implied by the accelerometers, N.
    mismatch : float
        |divert_implied - divert_predicted|, N; compared with ``switch_bound``.
    switch_bound : float
        Timing-mismatch bound in force on this sample, N.
    mass : float
        kg at ``t``.
    inertia : ndarray, shape (3,)
        kg m^2 at ``t``.
    attitude : ndarray, shape (3,)
        phi, theta, psi (rad) integrated from the estimated rates, for the record.
    velocity, position : ndarray, shape (3,)
        Inertial velocity (m/s) and position (m), integrated for the record.
    thrust : ndarray, shape (8,)
        Mean thrust of acs1..acs4, dvt1..dvt4 over the interval, N.
    """

    t: float
    stamp: float
    x: np.ndarray
    P: np.ndarray
    mode: str
    active: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    nis: float
    nis_dof: int
    divert_predicted: np.ndarray
    divert_implied: np.ndarray
    mismatch: float
    switch_bound: float
    mass: float
    inertia: np.ndarray
    attitude: np.ndarray
    velocity: np.ndarray
    position: np.ndarray
    thrust: np.ndarray
    extras: dict = field(default_factory=dict)


#: kinds of events in the compiled loop's arrays (``loop.EventTable``)
EV_VALVE, EV_IRU, EV_OTHER = 0, 1, 2
#: why the compiled loop (``Estimator.run_events``) returned: all fed, a record at the
#: stop time, an event left to the per-event path, rows full, a non-finite state, log
#: full, an exception at the event
WHY_DONE, WHY_STOP, WHY_EVENT, WHY_FULL, WHY_NON_FINITE, WHY_LOG, WHY_ERROR = range(7)
#: the arrays of a :class:`~kew_estimator.core.events.Record`, in the order a record row
#: holds them, with their shapes (``n``: the number of states)
RECORD_ARRAYS = (('x', ('n',)), ('P', ('n', 'n')), ('innovation', (6,)), ('S', (6, 6)),
                 ('inertia', (3,)), ('attitude', (3,)), ('velocity', (3,)),
                 ('position', (3,)), ('divert_predicted', (3,)), ('divert_implied', (3,)),
                 ('thrust', (8,)))
#: the scalars after the arrays, in order, then ``active`` (n numbers, 0 or 1)
RECORD_SCALARS = ('t', 'stamp', 'nis', 'mass', 'mismatch', 'switch_bound', 'mode',
                  'nis_dof', 'dt')


class RecordLayout:
    """
    Where each number of a Record of ``n`` states sits in one float64 row.

    The compiled filter steps write records as rows of an array, many at a time; the
    writers take such rows as they are. First the record's arrays in the order of
    :data:`RECORD_ARRAYS` (``P`` and ``S`` row-major), then :data:`RECORD_SCALARS`
    (``mode`` as its index in :data:`MODE_NAMES`), then ``active``.

    Parameters
    ----------
    n : int
        Number of states.

    Attributes
    ----------
    slices, shapes : dict
        Columns and shape of each of :data:`RECORD_ARRAYS`.
    arrays : int
        Numbers of the arrays (``x`` to ``thrust``).
    columns : RecordColumns
        The first column of every part.
    width : int
        Numbers in a row.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.slices: dict[str, slice] = {}
        self.shapes: dict[str, tuple[int, ...]] = {}
        o = 0
        for name, shape in RECORD_ARRAYS:
            dims = tuple(n if d == 'n' else int(d) for d in shape)
            size = int(np.prod(dims))
            self.slices[name] = slice(o, o + size)
            self.shapes[name] = dims
            o += size
        self.arrays = o
        scalars = {name: o + i for i, name in enumerate(RECORD_SCALARS)}
        self.t, self.stamp, self.nis = scalars['t'], scalars['stamp'], scalars['nis']
        self.mass, self.mismatch = scalars['mass'], scalars['mismatch']
        self.switch_bound, self.mode = scalars['switch_bound'], scalars['mode']
        self.nis_dof, self.dt = scalars['nis_dof'], scalars['dt']
        self.active = o + len(RECORD_SCALARS)
        self.width = self.active + n
        starts = {name: sl.start for name, sl in self.slices.items()}
        self.columns = RecordColumns(**starts, **scalars, active=self.active)

    def record(self, row: np.ndarray) -> Record:
        """
        Return the record of one row (its arrays are copies).

        Parameters
        ----------
        row : ndarray, shape (width,)
            A row as the compiled steps write it.

        Returns
        -------
        Record
        """
        r = np.array(row, dtype=np.float64)
        arrays: dict[str, Any] = {name: r[sl].reshape(self.shapes[name])
                                  for name, sl in self.slices.items()}
        return Record(
            t=float(r[self.t]), stamp=float(r[self.stamp]), mode=MODE_NAMES[int(r[self.mode])],
            active=r[self.active:self.active + self.n] != 0.0, nis=float(r[self.nis]),
            nis_dof=int(r[self.nis_dof]), mismatch=float(r[self.mismatch]),
            switch_bound=float(r[self.switch_bound]), mass=float(r[self.mass]), **arrays)
