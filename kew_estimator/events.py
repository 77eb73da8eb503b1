# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Plain events into the estimator and records out of it.

These are the only types that cross the boundary between the ROS-free core and the
shells (live node, bag reducer). Times are float seconds on the input clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np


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
