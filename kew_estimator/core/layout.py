# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The state layout and the record layout, declared once.

:class:`StateLayout` says, for one parameter set, which states the filter carries and
in which order (``Params.state_names``), what kind each is (rate, c.g., misalignment,
thrust-level factor, structural deflection; estimated or considered), and how a state
vector maps onto the model's input row. :class:`RecordColumns` says where each part of
a record sits in the float64 row that the compiled steps write and the writers read
(:class:`~kew_estimator.core.events.RecordLayout` fills it). Every consumer (step,
writers, diagnostics, report, monitor) takes them from here; the units and display
scales of each kind of state are :func:`kew_estimator.icd.state_kind`'s.
"""
from __future__ import annotations

from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from kew_estimator.icd import CG_NAMES, IN_PLANE, MISALIGNMENT_NAMES, ROLL_PLANE
from kew_estimator.icd import VALVE_NAMES

if TYPE_CHECKING:
    from kew_estimator.core.params import Params

#: kinds of states, as the compiled steps tell them apart
(KIND_RATE, KIND_CG, KIND_MIS, KIND_FACTOR, KIND_CONSIDERED, KIND_FLEX,
 KIND_FLEX_CONSIDERED) = range(7)
#: record modes by the code a record row carries
MODE_NAMES = ('active', 'off', 'frozen')
MODE_ACTIVE, MODE_OFF, MODE_FROZEN = 0.0, 1.0, 2.0
#: Nominal body-axis direction of each divert thruster's force (ICD section 1).
DIVERT_AXES = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                        [0.0, -1.0, 0.0]])
#: width of the model's input row: rates, c.g., eight misalignments, eight thrust factors
MODEL_ROW = 22


class StateLayout:
    """
    The filter's states for one parameter set, and how the model sees them.

    Parameters
    ----------
    params : Params
        Validated parameters.

    Attributes
    ----------
    names : tuple of str
        State names in order (``Params.state_names``).
    kind, sdiv, svalve : ndarray of int64, shape (n,)
        Per state: ``KIND_*``; divert number of a misalignment (measurement row of a
        deflection); valve index of a factor or a deflection.
    i_cg, cg_cols : list of int
        State indices of the c.g. offsets and their axes (0 x, 1 y, 2 z).
    i_mis : dict
        Divert number -> state indices of its two misalignments (rate-only: of its two
        disturbance torques), updated only while it fires.
    i_k, i_flex, i_flexv : dict
        Valve index (and axis) -> state index of the factors, tilts, elastic velocities.
    embed, embed0 : ndarray, shapes (n, 22) and (22,)
        Model input row ``[p, q, r, x_cg, y_cg, z_cg, 8 misalignments, 8 factors] =
        x @ embed + embed0``.
    nl : int
        States before the (linear) structural-deflection ones.
    """

    def __init__(self, params: 'Params') -> None:
        self.names = params.state_names
        self.n = n = len(self.names)
        names = self.names
        self.rate_only = params.estimate.mode == 'rate_only'
        self.i_cg = [names.index(s) for s in CG_NAMES if s in names]
        self.cg_cols = [CG_NAMES.index(s) for s in CG_NAMES if s in names]
        self.i_mis_all = [names.index(s) for s in MISALIGNMENT_NAMES if s in names]
        self.mis_cols = [MISALIGNMENT_NAMES.index(s) for s in MISALIGNMENT_NAMES if s in names]
        if self.rate_only:
            self.i_mis = {params.estimate.divert_thrusters[0]: [3, 4]}
        else:
            self.i_mis = {d: [names.index(IN_PLANE[d]), names.index(ROLL_PLANE[d])]
                          for d in params.estimate.divert_thrusters}
        self.i_k = {VALVE_NAMES.index(v): names.index(f'k_{v}') for v in params.factor_valves}
        k_estimated = {VALVE_NAMES.index(v) for v in params.estimate.thrust_factors}
        self.i_flex = {(VALVE_NAMES.index(v), a): names.index(f'flex_{v}_{"xyz"[a]}')
                       for v in params.flex_valves for a in range(3)}
        self.i_flexv = {(VALVE_NAMES.index(v), a): names.index(f'flexv_{v}_{"xyz"[a]}')
                        for v in params.flex_velocity_valves for a in range(3)}
        self.kind = np.full(n, KIND_RATE, dtype=np.int64)
        self.sdiv = np.zeros(n, dtype=np.int64)
        self.svalve = np.zeros(n, dtype=np.int64)
        self.kind[self.i_cg] = KIND_CG
        for d, idx in self.i_mis.items():
            self.kind[idx] = KIND_MIS
            self.sdiv[idx] = d
        for vi, si in self.i_k.items():
            self.kind[si] = KIND_FACTOR if vi in k_estimated else KIND_CONSIDERED
            self.svalve[si] = vi
        for (vi, a), si in self.i_flexv.items():
            self.kind[si], self.sdiv[si], self.svalve[si] = KIND_FLEX_CONSIDERED, 3 + a, vi
        for (vi, a), si in self.i_flex.items():
            estimated = VALVE_NAMES[vi] in params.estimate.iru_flex
            self.kind[si] = KIND_FLEX if estimated else KIND_FLEX_CONSIDERED
            self.sdiv[si], self.svalve[si] = a, vi
        nl = n
        while nl > 0 and self.kind[nl - 1] in (KIND_FLEX, KIND_FLEX_CONSIDERED):
            nl -= 1
        self.nl = nl
        self.embed, self.embed0 = self._embedding(params)

    def _embedding(self, params: 'Params') -> tuple[np.ndarray, np.ndarray]:
        """Return ``embed, embed0`` (see the class docstring)."""
        embed = np.zeros((self.n, MODEL_ROW))
        embed[range(3), range(3)] = 1.0
        embed[self.i_cg, [3 + c for c in self.cg_cols]] = 1.0
        embed[self.i_mis_all, [6 + c for c in self.mis_cols]] = 1.0
        embed0 = np.zeros(MODEL_ROW)
        embed0[14:] = 1.0
        for vi, si in self.i_k.items():
            embed[si, 14 + vi] = 1.0
            embed0[14 + vi] = 0.0
        if not params.estimate.z_cg:
            embed0[5] = params.vehicle.z_cg
        if self.rate_only:
            # the torque T (N m at steady thrust F) of a divert thruster along unit axis a
            # with c.g. offset cg is, to first order, F a x cg: the effective c.g.
            # cg = (T x a) / F reproduces any torque perpendicular to a, which is all the
            # gyros see (c.g. and misalignment effects cannot be told apart)
            d = params.estimate.divert_thrusters[0]
            a = DIVERT_AXES[d - 1]
            f = params.thrusters.divert_thrust[d - 1]
            comps = [('x', 'y', 'z').index(s.split('_')[1]) for s in self.names[3:]]
            for si, j in zip((3, 4), comps):
                for i in range(3):
                    for k in range(3):
                        if len({i, j, k}) == 3:
                            eps = np.linalg.det(np.eye(3)[[i, j, k]])
                            embed[si, 3 + i] += eps * a[k] / f
        return embed, embed0

    def prior(self, params: 'Params') -> tuple[np.ndarray, np.ndarray]:
        """
        Return the prior state and its 1-sigma (``initial`` and ``filter`` parameters).

        Returns
        -------
        x, sigma : ndarray, shape (n,)
        """
        flt = params.filter
        x = np.zeros(self.n)
        x[:3] = params.initial.rates
        for i, col in zip(self.i_cg, self.cg_cols):
            x[i] = flt.initial_cg[col] if col < 2 else params.vehicle.z_cg
        sig = np.empty(self.n)
        sig[:3] = flt.initial_rate_sigma
        sig[self.i_cg] = flt.initial_cg_sigma
        sig[self.i_mis_all] = flt.initial_misalignment_sigma
        if self.rate_only:
            # prior of the torques: what the prior c.g. sigma gives at steady thrust
            d = params.estimate.divert_thrusters[0]
            sig[3:5] = flt.initial_cg_sigma * params.thrusters.divert_thrust[d - 1]
        for si in self.i_k.values():
            x[si] = 1.0
            sig[si] = flt.thrust_factor_sigma
        for si in self.i_flex.values():
            sig[si] = flt.iru_flex_sigma
        for si in self.i_flexv.values():
            sig[si] = flt.iru_flex_velocity_sigma
        return x, sig


class RecordColumns(NamedTuple):
    """First column of each part of a record row (what the compiled steps write by)."""

    x: int
    P: int
    innovation: int
    S: int
    inertia: int
    attitude: int
    velocity: int
    position: int
    divert_predicted: int
    divert_implied: int
    thrust: int
    t: int
    stamp: int
    nis: int
    mass: int
    mismatch: int
    switch_bound: int
    mode: int
    nis_dof: int
    dt: int
    active: int
