# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The adaptive extended Kalman filter of the seed paper: events in, records out.

Events go in header-stamp order. The live node calls :meth:`Estimator.process` once per
event: an IRU sample yields one :class:`~kew_estimator.core.events.Record`, a valve command
updates the valve model. The bag reducer hands whole runs of events to
:meth:`Estimator.run_events`, a compiled loop over the ordinary events (valve commands,
IRU samples one period after the last) that returns before any other, which then goes
through :meth:`Estimator.process`. Both paths run the same compiled code for an IRU
interval (the step of :func:`_run_events`: the filter step and its bookkeeping, which
the per-event path enters for one interval) and for a valve command's entries
(:func:`_valve_entries`); they differ only in how they decide that an event is
ordinary. ``test_batch_loop.py`` checks that they give the same
records, bit for bit, on fuzzed flights.

State: ``[p, q, r, x_cg, y_cg, (z_cg), misalignments of the configured divert
thrusters, (thrust-level factors), (structural deflections at the IRU)]``. Process
model: rigid-body rate dynamics driven by the valve-model thrusts, random walks for the
parameters. Measurement: the IRU's interval means of rate and specific force (ICD
section 4) over ``[t_k - T, t_k]`` with the first-order IRU lag modelled, or over
``[t_k - T - delay, t_k - delay]`` with the pure delay.

The seed's three modifications, each switchable in the ``filter`` parameters, all live
in the compiled step (of :func:`_run_events`):

1. a divert thruster's misalignments are updated only on intervals in which it
   produces thrust; otherwise (in particular at the end of each pulse) their
   cross-covariances with every other state are reset to zero;
2. the c.g. is updated only while a divert thruster fires, with reduced c.g. process
   noise while none fires; cross-covariances reset likewise;
3. adaptive switching: the divert force implied by the accelerometers is compared
   with the valve-model prediction; beyond ``filter.switch_threshold`` a timing
   mismatch is declared, c.g. and misalignments are frozen (cross-covariances reset)
   and only the gyro rows update the rates on that sample.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Optional, Sequence

import numpy as np

from kew_estimator.core import ekf
from kew_estimator.core.columns import EventColumns, ROW_IRU, ROW_OBJECT, ROW_VALVE
from kew_estimator.core.params import DIVERT_NAMES, G0, IN_PLANE, Params, ROLL_PLANE, VALVE_NAMES
from kew_estimator.core.events import Event, EV_IRU, EV_OTHER, EV_VALVE, IruSample, MODE_NAMES, Record
from kew_estimator.core.events import RecordLayout
from kew_estimator.core.events import ValveCommand, WHY_DONE, WHY_ERROR, WHY_EVENT, WHY_FULL, WHY_LOG
from kew_estimator.core.events import WHY_NON_FINITE, WHY_STOP
from kew_estimator.core._jit import jit
from kew_estimator.core.model import euler_321_rates_of, force_impulse, Geometry, inertial_to_body
from kew_estimator.core.model import MISALIGNMENT_NAMES, state_model, thrust_matrices
from kew_estimator.core.valve import _advance_bank, _set_command, ValveBank, ValveDynamics

#: Nominal body-axis direction of each divert thruster's force (ICD section 1).
DIVERT_AXES = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                        [0.0, -1.0, 0.0]])
#: Plausible bounds of message variances; outside them the configured noise is used.
_VAR_BOUNDS = (1e-16, 1e4)
MODES = MODE_NAMES
_MODE_ACTIVE, _MODE_OFF, _MODE_FROZEN = 0.0, 1.0, 2.0
_VALVE_INDEX = {name: i for i, name in enumerate(VALVE_NAMES)}


#: the estimator's scalar state, as the compiled steps keep it (``Estimator._st``): filter
#: time, last stamp used (NaN: none yet), mass, finite flag, mismatch declared, gated run,
#: gate pause, log entries pending, then the estimate time of the records written since
#: the last drain, per mode (``_ST_MODE_TIME + mode code``)
(_ST_T, _ST_LAST, _ST_MASS, _ST_FINITE, _ST_FROZEN, _ST_GATED_RUN, _ST_PAUSE,
 _ST_NLOG, _ST_MODE_TIME) = range(9)
_ST_SIZE = _ST_MODE_TIME + 3
#: counters the compiled steps increment (``Estimator._counts``), and their names in
#: ``EstimatorStats`` (rejected IRU samples, then dropped valve entries)
(_N_NON_FINITE, _N_DUPLICATE, _N_OUT_OF_ORDER, _N_GATED, _N_V_UNKNOWN, _N_V_NON_FINITE,
 _N_V_RANGE, _N_V_LATE, _N_COV_IGNORED, _N_VALVE_MESSAGES) = range(10)
_N_SIZE = 10
_COUNT_NAMES = ((_N_NON_FINITE, 'rejected', 'non_finite'),
                (_N_DUPLICATE, 'rejected', 'duplicate'),
                (_N_OUT_OF_ORDER, 'rejected', 'out_of_order'),
                (_N_GATED, 'rejected', 'gated'),
                (_N_V_UNKNOWN, 'valve_rejected', 'unknown_name'),
                (_N_V_NON_FINITE, 'valve_rejected', 'non_finite'),
                (_N_V_RANGE, 'valve_rejected', 'out_of_range'),
                (_N_V_LATE, 'valve_rejected', 'late'))
#: log entries of the compiled steps: (estimate time, code)
_LOG_FREEZE, _LOG_RESUME, _LOG_GATED_RUN = 1.0, 2.0, 3.0
_LOG_SIZE = 64
#: records one call of the compiled loop writes at most
_ROWS = 512


@dataclass
class EstimatorStats:
    """
    Counters of what the estimator did with its input.

    Attributes
    ----------
    processed : int
        IRU samples used (one Record each).
    rejected : Counter
        IRU samples not used, by reason.
    valve_messages : int
        Valve command events received.
    valve_rejected : Counter
        Valve command entries dropped (or applied late), by reason.
    switches : list of (float, str)
        Adaptive-switching events: estimate time and ``freeze`` or ``resume``.
    mode_time : dict
        Seconds of estimate time spent in each mode.
    resets : list of (float, str)
        Filter resets: time and reason (``gap``, ``clock_jump``).
    message_covariance_ignored : int
        IRU samples whose message variances were implausible (configured noise used).
    """

    processed: int = 0
    rejected: Counter = field(default_factory=Counter)
    valve_messages: int = 0
    valve_rejected: Counter = field(default_factory=Counter)
    switches: list = field(default_factory=list)
    mode_time: dict = field(default_factory=lambda: {m: 0.0 for m in MODES})
    resets: list = field(default_factory=list)
    message_covariance_ignored: int = 0


class EventArrays:
    """
    A list of events as the arrays :func:`_run_events` reads, made once per list.

    Valve command entries are kept per distinct ``commands`` tuple (valve commands
    repeat, and the bag reader hands the same tuple for the same bytes); the table of
    these is shared by all lists an instance of :class:`EventEncoder` encodes.

    Attributes
    ----------
    events : list
        The events.
    kind, t, z, base, ignored, pattern : ndarray
        Per event: ``EV_*``, stamp (s), IRU measurement [p, q, r, fx, fy, fz], sensor
        variances to use and whether the message's own were implausible (IRU), entry
        pattern (valve commands).
    pidx, pval, pcnt : ndarray
        The entry patterns: valve indices, values and number of entries.
    """

    def __init__(self, events: list, kind: np.ndarray, t: np.ndarray, z: np.ndarray,
                 base: np.ndarray, ignored: np.ndarray, pattern: np.ndarray,
                 tables: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.events = events
        self.kind, self.t, self.z, self.base, self.ignored = kind, t, z, base, ignored
        self.pattern = pattern
        self.pidx, self.pval, self.pcnt = tables

    def __len__(self) -> int:
        """Return the number of events."""
        return len(self.events)


class EntryTable:
    """
    The entries (:func:`valve_entries`) of each distinct valve ``commands`` tuple, numbered.

    Looked up by the tuple's identity first (the bag reader hands the same tuple for the
    same bytes; the tuple is held here, so that its id cannot be reused while it is a
    key), then by its value (decoders that make a fresh tuple per message). Numbers stay
    valid until :meth:`trim`, which the owner calls only where none is held.

    Parameters
    ----------
    limit : int
        :meth:`trim` forgets everything beyond this many tuples.
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.rows: list[tuple[np.ndarray, np.ndarray]] = []
        self._by_id: dict[int, tuple[tuple, int]] = {}
        self._by_value: dict[tuple, int] = {}

    def number(self, commands: tuple) -> int:
        """
        Return the number of a commands tuple's entries in :attr:`rows`.

        Raises
        ------
        Exception
            What :func:`valve_entries` raises for entries that are not (name, value).
        """
        got = self._by_id.get(id(commands))
        if got is not None and got[0] is commands:
            return got[1]
        try:
            p = self._by_value.get(commands)
        except TypeError:                     # an unhashable entry
            p = None
        if p is None:
            p = len(self.rows)
            self.rows.append(valve_entries(commands))
            try:
                self._by_value[commands] = p
            except TypeError:
                pass
        self._by_id[id(commands)] = (commands, p)
        return p

    def trim(self) -> bool:
        """Forget every tuple when more than :attr:`limit` are known; whether it did."""
        if len(self._by_id) <= self.limit and len(self.rows) <= self.limit:
            return False
        self.rows.clear()
        self._by_id.clear()
        self._by_value.clear()
        return True


class EventEncoder:
    """
    Encode event lists as :class:`EventArrays` for one estimator configuration.

    Parameters
    ----------
    estimator : Estimator
        Gives the sensor variances of each sample (its configuration only is used).
    """

    #: valve command entries per message the compiled loop takes (more: per event)
    MAX_ENTRIES = 16
    #: distinct commands tuples remembered from one list to the next
    MAX_PATTERNS = 4096

    def __init__(self, estimator: 'Estimator') -> None:
        self.variances = estimator._variances
        self.variances_many = estimator._variances_many
        self._entries = EntryTable(self.MAX_PATTERNS)
        self._tables: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None
        self._tabled = 0

    def _pattern(self, commands: tuple) -> int:
        """Return the number of a commands tuple's entries; -1 when not encodable."""
        try:
            p = self._entries.number(commands)
        except Exception:  # noqa: BLE001 - the per-event path meets the same and counts it
            return -1
        return p if len(self._entries.rows[p][0]) <= self.MAX_ENTRIES else -1

    def _table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = self._entries.rows
        if self._tables is None or self._tabled != len(rows):
            m = max(1, len(rows))
            pidx = np.full((m, self.MAX_ENTRIES), -1, dtype=np.int64)
            pval = np.zeros((m, self.MAX_ENTRIES))
            pcnt = np.zeros(m, dtype=np.int64)
            for p, (idx, val) in enumerate(rows):
                if len(idx) <= self.MAX_ENTRIES:
                    pidx[p, :len(idx)] = idx
                    pval[p, :len(val)] = val
                    pcnt[p] = len(idx)
            self._tables, self._tabled = (pidx, pval, pcnt), len(rows)
        return self._tables

    def encode(self, events: list | EventColumns) -> EventArrays:
        """
        Return the arrays of ``events``.

        Parameters
        ----------
        events : list of IruSample or ValveCommand, or EventColumns
            In the order they are to be fed.

        Returns
        -------
        EventArrays
            Its ``events`` are ``events`` as given (columns give event objects by index).
        """
        # numbers handed out below stay valid for this list: the table is trimmed only here
        if self._entries.trim():
            self._tables = None
        cols = events if type(events) is EventColumns else None
        m = len(events)
        kind = np.full(m, EV_OTHER, dtype=np.int64)
        t = np.zeros(m)
        z = np.zeros((m, 6))
        base = np.zeros((m, 6))
        ignored = np.zeros(m, dtype=np.bool_)
        pattern = np.zeros(m, dtype=np.int64)
        if cols is None:
            self._encode_objects(events, range(m), kind, t, z, base, ignored, pattern)
        else:
            row = cols.row
            ii = np.flatnonzero(row == ROW_IRU)
            if len(ii):
                kind[ii] = EV_IRU
                t[ii] = cols.t[ii]
                z[ii] = cols.z[ii]
                base[ii], ignored[ii] = self.variances_many(cols.var[ii], cols.known[ii])
            vi = np.flatnonzero(row == ROW_VALVE)
            if len(vi):
                # commands tuples repeat, often as the same object: each object once
                ref = cols.ref
                refs = [ref[i] for i in vi.tolist()]
                ids = np.fromiter(map(id, refs), np.int64, len(refs))
                _, first, which = np.unique(ids, return_index=True, return_inverse=True)
                pat = self._pattern
                p = np.empty(len(first), dtype=np.int64)
                for j in np.argsort(first).tolist():        # numbered as first met
                    p[j] = pat(refs[first[j]])
                p = p[which]
                vi = vi[p >= 0]
                kind[vi] = EV_VALVE
                t[vi] = cols.t[vi]
                pattern[vi] = p[p >= 0]
            oi = np.flatnonzero(row == ROW_OBJECT)
            if len(oi):
                self._encode_objects(cols.ref, oi.tolist(), kind, t, z, base, ignored,
                                     pattern)
        return EventArrays(events, kind, t, z, base, ignored, pattern, self._table())

    def _encode_objects(self, events: Sequence[Any], which: Iterable[int], kind: np.ndarray,
                        t: np.ndarray, z: np.ndarray, base: np.ndarray, ignored: np.ndarray,
                        pattern: np.ndarray) -> None:
        """Fill the arrays' rows ``which`` from the event objects ``events[i]``."""
        iru_i, iru_z, iru_b, iru_ign = [], [], [], []
        valve_i, valve_t, valve_p = [], [], []
        variances, pat = self.variances, self._pattern
        for i in which:
            ev = events[i]
            typ = type(ev)
            if typ is IruSample:
                zi = ev.rate + ev.accel
                if type(zi) is not tuple or len(zi) != 6:
                    continue
                b, ign = variances(ev)
                iru_i.append(i)
                iru_z.append(zi)
                iru_b.append(b)
                iru_ign.append(ign)
            elif typ is ValveCommand:
                p = pat(ev.commands)
                if p >= 0:
                    valve_i.append(i)
                    valve_t.append(ev.t)
                    valve_p.append(p)
        if iru_i:
            try:
                zs = np.array(iru_z, dtype=np.float64)
                ts = np.array([events[i].t for i in iru_i], dtype=np.float64)
            except (TypeError, ValueError):
                zs = None            # something not a number: per event, as it would be
            if zs is not None and zs.shape == (len(iru_i), 6):
                ii = np.array(iru_i, dtype=np.int64)
                kind[ii] = EV_IRU
                t[ii] = ts
                z[ii] = zs
                base[ii] = np.array(iru_b)
                ignored[ii] = iru_ign
        if valve_i:
            try:
                vt = np.array(valve_t, dtype=np.float64)
            except (TypeError, ValueError):
                vt = None
            if vt is not None:
                vi = np.array(valve_i, dtype=np.int64)
                kind[vi] = EV_VALVE
                t[vi] = vt
                pattern[vi] = valve_p


class Estimator:
    """
    Adaptive EKF for c.g. offsets and divert misalignments.

    Parameters
    ----------
    params : Params
        Validated parameters.
    isp_scale : float
        Common factor on both specific impulses (offline Isp calibration, ICD 2).
    """

    def __init__(self, params: Params, isp_scale: float = 1.0) -> None:
        self.params = params
        self.isp_scale = float(isp_scale)
        self.state_names = params.state_names
        self.parameter_names = params.parameter_names
        self.n = len(self.state_names)
        veh, thr, iru = params.vehicle, params.thrusters, params.iru
        self.geo = Geometry(veh.acs_roll_arm, veh.acs_arm, veh.acs_cant, veh.divert_arm)
        self.tm = thrust_matrices(self.geo)
        self.r_iru = np.array(iru.position)
        #: IRU lag: a modelled first-order lag of time constant tau_lag (s), or (0) a
        #: pure delay that shifts the interval by the estimate-time offset (s)
        self.time_offset = params.estimate_time_offset
        self.tau_lag = float(iru.delay) if params.filter.iru_lag == 'first_order' else 0.0
        acs = ValveDynamics(thr.acs_on_delay, thr.acs_off_delay, thr.acs_natural_frequency,
                            thr.acs_damping)
        div = ValveDynamics(thr.divert_on_delay, thr.divert_off_delay,
                            thr.divert_natural_frequency, thr.divert_damping)
        self._valve_dyn = {name: (acs if name.startswith('acs') else div)
                           for name in VALVE_NAMES}
        self.f_ss = np.array(thr.acs_thrust + thr.divert_thrust)
        self._valve_min_delay = [min(self._valve_dyn[n].on_delay, self._valve_dyn[n].off_delay)
                                 for n in VALVE_NAMES]
        self._min_delay = min(self._valve_min_delay)
        #: propellant mass per thrust impulse of each valve, kg / (N s)
        s = self.isp_scale
        self._mdot = np.array([1.0 / (G0 * params.vehicle.isp_acs * s)] * 4
                              + [1.0 / (G0 * params.vehicle.isp_divert * s)] * 4)
        self.inertia0 = np.array(veh.inertia_initial)
        self.k_inertia = np.array(veh.inertia_slope)
        # state layout
        names = self.state_names
        self.i_rates = np.arange(3)
        self.i_cg = [names.index(s) for s in ('x_cg', 'y_cg', 'z_cg') if s in names]
        self._cg_cols = [('x_cg', 'y_cg', 'z_cg').index(s) for s in ('x_cg', 'y_cg', 'z_cg')
                         if s in names]
        self._mis_state = [names.index(s) for s in MISALIGNMENT_NAMES if s in names]
        self._mis_cols = [MISALIGNMENT_NAMES.index(s) for s in MISALIGNMENT_NAMES
                          if s in names]
        self.rate_only = params.estimate.mode == 'rate_only'
        #: state indices of each estimated divert thruster's two misalignments (rate-only
        #: mode: of its two disturbance torques), updated only while it fires
        if self.rate_only:
            self.i_mis = {params.estimate.divert_thrusters[0]: [3, 4]}
        else:
            self.i_mis = {n: [names.index(IN_PLANE[n]), names.index(ROLL_PLANE[n])]
                          for n in params.estimate.divert_thrusters}
        #: state index of each thrust-level factor, by valve index 0..7
        self.i_k = {VALVE_NAMES.index(v): names.index(f'k_{v}') for v in params.factor_valves}
        self._k_estimated = {VALVE_NAMES.index(v) for v in params.estimate.thrust_factors}
        # model input row [p, q, r, x_cg, y_cg, z_cg, 8 misalignments, 8 thrust factors]
        # = x @ embed + embed0
        self._embed = np.zeros((self.n, 22))
        self._embed[self.i_rates, self.i_rates] = 1.0
        self._embed[self.i_cg, [3 + c for c in self._cg_cols]] = 1.0
        self._embed[self._mis_state, [6 + c for c in self._mis_cols]] = 1.0
        self._embed0 = np.zeros(22)
        self._embed0[14:] = 1.0
        for vi, si in self.i_k.items():
            self._embed[si, 14 + vi] = 1.0
            self._embed0[14 + vi] = 0.0
        if not params.estimate.z_cg:
            self._embed0[5] = veh.z_cg
        if self.rate_only:
            # the torque T (N m at steady thrust F) of a divert thruster along unit axis a
            # with c.g. offset cg is, to first order, F a x cg: the effective c.g.
            # cg = (T x a) / F reproduces any torque perpendicular to a, which is all the
            # gyros see (c.g. and misalignment effects cannot be told apart)
            n = params.estimate.divert_thrusters[0]
            a = DIVERT_AXES[n - 1]
            f = thr.divert_thrust[n - 1]
            comps = [('x', 'y', 'z').index(s.split('_')[1]) for s in names[3:]]
            for si, j in zip((3, 4), comps):
                for i in range(3):
                    for k in range(3):
                        eps = np.linalg.det(np.eye(3)[[i, j, k]]) if len({i, j, k}) == 3 \
                            else 0.0
                        self._embed[si, 3 + i] += eps * a[k] / f
        scale = np.full(self.n, 0.01)
        self._scale = scale
        self._cg_fixed = np.array([0.0, 0.0, veh.z_cg])
        # per state: kind, divert number (misalignments), valve index (factors)
        self._kind = np.full(self.n, KIND_RATE, dtype=np.int64)
        self._sdiv = np.zeros(self.n, dtype=np.int64)
        self._svalve = np.zeros(self.n, dtype=np.int64)
        self._kind[self.i_cg] = KIND_CG
        for d, idx in self.i_mis.items():
            self._kind[idx] = KIND_MIS
            self._sdiv[idx] = d
        for vi, si in self.i_k.items():
            self._kind[si] = KIND_FACTOR if vi in self._k_estimated else KIND_CONSIDERED
            self._svalve[si] = vi
        #: state indices of the structural-deflection states, by (valve index, axis)
        self.i_flex = {(VALVE_NAMES.index(v), a): names.index(f'flex_{v}_{"xyz"[a]}')
                       for v in params.flex_valves for a in range(3)}
        #: and of the considered elastic velocities at the IRU (accelerometer rows)
        self.i_flexv = {(VALVE_NAMES.index(v), a): names.index(f'flexv_{v}_{"xyz"[a]}')
                        for v in params.flex_velocity_valves for a in range(3)}
        for (vi, a), si in self.i_flexv.items():
            self._kind[si] = KIND_FLEX_CONSIDERED
            self._sdiv[si] = 3 + a
            self._svalve[si] = vi
        for (vi, a), si in self.i_flex.items():
            self._kind[si] = (KIND_FLEX if VALVE_NAMES[vi] in params.estimate.iru_flex
                              else KIND_FLEX_CONSIDERED)
            self._sdiv[si] = a
            self._svalve[si] = vi
        flt = params.filter
        cfg = np.zeros(19)
        cfg[_C_RATE_Q] = flt.rate_process_noise
        cfg[_C_CG_Q] = flt.cg_process_noise
        cfg[_C_CG_Q_OFF] = flt.cg_process_noise_off
        cfg[_C_MIS_Q] = flt.misalignment_process_noise
        cfg[_C_K_Q] = flt.thrust_factor_process_noise
        cfg[_C_FLEX_Q] = flt.iru_flex_process_noise
        cfg[_C_TAU] = iru.delay
        cfg[_C_LAG] = 0.5 * flt.lag_model_error
        cfg[_C_SIGMA_T] = flt.timing_uncertainty
        cfg[_C_FRAC] = flt.thrust_on_fraction
        cfg[_C_BOUND] = max(flt.switch_threshold * float(self.f_ss[4:].max()),
                            flt.switch_threshold_min)
        cfg[_C_GATE] = flt.gate_threshold
        cfg[_C_ADAPTIVE] = float(flt.adaptive_switching)
        cfg[_C_FREEZE_CG] = float(flt.freeze_cg)
        cfg[_C_FREEZE_MIS] = float(flt.freeze_misalignment)
        if flt.noise_adaptation_time > 0.0:
            cfg[_C_ADAPT_ALPHA] = min(1.0, iru.sample_period / flt.noise_adaptation_time)
        cfg[_C_GRAVITY] = veh.gravity
        cfg[_C_JSTEP] = flt.jacobian_step
        if self.rate_only:
            # accelerometers untrusted: gyro rows only, and no accelerometer-based switching
            cfg[_C_RATE_ONLY] = 1.0
            cfg[_C_ADAPTIVE] = 0.0
        self._fcfg = cfg
        self._fcfg_nogate = cfg.copy()
        self._fcfg_nogate[_C_GATE] = 0.0
        # a gate below any NIS: the step's predict-only branch, for coasting across gaps
        self._fcfg_predict = cfg.copy()
        self._fcfg_predict[_C_GATE] = -1.0
        self._gate_reset = max(1, int(flt.gate_reset_count))
        self._vmin = np.array(self._valve_min_delay, dtype=float)
        self._counts = np.zeros(_N_SIZE, dtype=np.int64)
        self._entries = EntryTable(4096)
        self._log = np.zeros((_LOG_SIZE, 2))
        #: where the compiled steps put each number of a record in its row
        self.layout = RecordLayout(self.n)
        self.row_width = self.layout.width
        self._empty = np.empty(0)        # the history buffer of a step that writes none
        self._no_rows = np.empty((0, self.row_width))
        #: no events, as the encoder gives them (its types): a direct step's (_direct_step)
        self._no_events = EventEncoder(self).encode([])
        self._hist_width = 3 * self.n + 3 * self.n ** 2    # see _run_events's hist
        self._rows: Optional[np.ndarray] = None
        self._progress = np.zeros(2, dtype=np.int64)
        self.last_exception: Optional[BaseException] = None
        self.stats = EstimatorStats()
        self._last_row: Optional[np.ndarray] = None
        self._last_record: Optional[Record] = None
        #: Optional callable receiving every transition of the filter, for a fixed-
        #: interval smoother: ``history(t0, t1, xs, Ps, F, x1, P1, held)`` with the
        #: start state and covariance given the data up to this step (after its update,
        #: if any), the transition Jacobian, the resulting state and covariance at
        #: ``t1`` (the filter's new state) and the states held on this step.
        self.history: Optional[Callable[..., None]] = None
        self._reset_all()

    # ------------------------------------------------------------------ set-up
    def _reset_all(self) -> None:
        """Forget everything but the configuration (start, or a clock jump)."""
        p = self.params
        flt = p.filter
        self.valves = ValveBank([self._valve_dyn[name] for name in VALVE_NAMES],
                                lag_time_constant=self.tau_lag)
        x = np.zeros(self.n)
        x[:3] = p.initial.rates
        for i, col in zip(self.i_cg, self._cg_cols):
            x[i] = flt.initial_cg[col] if col < 2 else p.vehicle.z_cg
        sig = np.empty(self.n)
        sig[:3] = flt.initial_rate_sigma
        sig[self.i_cg] = flt.initial_cg_sigma
        sig[self._mis_state] = flt.initial_misalignment_sigma
        if self.rate_only:
            # prior of the torques: what the prior c.g. sigma gives at steady thrust
            n = p.estimate.divert_thrusters[0]
            sig[3:5] = flt.initial_cg_sigma * p.thrusters.divert_thrust[n - 1]
        for si in self.i_k.values():
            x[si] = 1.0
            sig[si] = flt.thrust_factor_sigma
        for si in self.i_flex.values():
            sig[si] = flt.iru_flex_sigma
        for si in self.i_flexv.values():
            sig[si] = flt.iru_flex_velocity_sigma
        # the scalar state the compiled steps carry from one interval to the next (see
        # the properties below); x, P and the record's kinematics change in place
        self._st = np.zeros(_ST_SIZE)
        self._st[_ST_T] = self._st[_ST_LAST] = np.nan
        self.x = x
        self.P = np.diag(sig ** 2)
        self.state_finite = True
        self.mass = p.vehicle.mass_initial
        self.attitude = np.array(p.initial.attitude, dtype=float)
        self.velocity = np.zeros(3)
        self.position = np.zeros(3)
        self._lag_prev = np.zeros(6)
        # no gating until the filter has seen some samples: the prior is arbitrary
        self._gate_pause = max(1, int(self.params.filter.gate_reset_count))
        self._var_key: tuple = (None, None)
        self._var_value = np.zeros(6)
        flt = self.params.filter
        iru = self.params.iru
        self._base_var = np.array([(iru.gyro_noise or flt.gyro_noise_default) ** 2] * 3
                                  + [(iru.accel_noise or flt.accel_noise_default) ** 2] * 3)
        #: estimated variance of unmodelled measurement error per channel (covariance
        #: matching), starting from the configured model-error floors
        self.extra_var = np.array([flt.gyro_model_error ** 2] * 3
                                  + [flt.accel_model_error ** 2] * 3)

    # ------------------------------------------------------------------ state
    def _st_time(index: int, doc: str) -> property:        # type: ignore[misc]
        def get(self: 'Estimator') -> Optional[float]:
            v = float(self._st[index])
            return None if v != v else v

        def put(self: 'Estimator', value: Optional[float]) -> None:
            self._st[index] = np.nan if value is None else value

        return property(get, put, doc=doc)

    def _st_number(index: int, kind: type, doc: str) -> property:  # type: ignore[misc]
        def get(self: 'Estimator') -> object:
            return kind(self._st[index])

        def put(self: 'Estimator', value: object) -> None:
            self._st[index] = value

        return property(get, put, doc=doc)

    t = _st_time(_ST_T, 'Filter time (estimate clock), s; None before the first sample.')
    last_stamp = _st_time(_ST_LAST, 'Stamp of the last IRU sample used, s, or None.')
    mass = _st_number(_ST_MASS, float, 'Vehicle mass at the filter time, kg.')
    state_finite = _st_number(_ST_FINITE, bool,
                              'Whether x and P are finite (checked after each interval).')
    _frozen = _st_number(_ST_FROZEN, bool, 'Timing mismatch declared.')
    _gated_run = _st_number(_ST_GATED_RUN, int, 'Consecutive gated samples.')
    _gate_pause = _st_number(_ST_PAUSE, int, 'Samples left with the gate open.')
    del _st_time, _st_number

    # ------------------------------------------------------------------ events
    def process(self, event: Event) -> Optional[Record]:
        """
        Feed one event, in header-stamp order.

        Parameters
        ----------
        event : IruSample or ValveCommand
            The next input.

        Returns
        -------
        Record or None
            The estimate for an IRU sample that was used; None otherwise.
        """
        if isinstance(event, ValveCommand):
            self._valve_command(event)
            return None
        return self._iru(event)

    def _valve_command(self, ev: ValveCommand) -> None:
        self.stats.valve_messages += 1
        if not math.isfinite(ev.t):
            self.stats.valve_rejected['non_finite'] += 1
            return
        entries = self._entries
        entries.trim()
        idx, val = entries.rows[entries.number(ev.commands)]
        bank = self.valves
        j = 0
        while True:
            j = _valve_entries(idx, val, j, ev.t, bank._starts, bank._ends, bank._count,
                               *bank.command_arrays(), self._vmin, self._min_delay,
                               self._counts)
            if j < 0:
                break
            bank.grow()            # entry j opens a valve with no room left for a pulse
        self._drain()

    def _iru(self, ev: IruSample) -> Optional[Record]:
        stats, flt, T = self.stats, self.params.filter, self.params.iru.sample_period
        z = np.array(ev.rate + ev.accel, dtype=float)
        if z.shape != (6,) or not math.isfinite(ev.t) or not np.isfinite(z).all():
            stats.rejected['non_finite'] += 1
            return None
        if self.last_stamp is not None:
            if ev.t == self.last_stamp:
                stats.rejected['duplicate'] += 1
                return None
            if ev.t < self.last_stamp:
                if self.last_stamp - ev.t > max(flt.max_gap, 10 * T):
                    # a clock jump backwards (looped bag, restarted bridge): start over
                    stats.resets.append((ev.t, 'clock_jump'))
                    self._reset_all()
                else:
                    stats.rejected['out_of_order'] += 1
                    return None
        t_end = ev.t - self.time_offset
        if self.t is None:
            self._start(t_end - T)
        elif t_end <= self.t + 0.5 * T:
            # overlaps the interval already used (stamp far off the sample period)
            stats.rejected['out_of_order'] += 1
            return None
        self.last_stamp = ev.t
        t_start = max(t_end - T, self.t)
        gap = t_start - self.t
        if gap < 1e-3 * T:
            # stamps are integer nanoseconds; float seconds of epoch stamps round by
            # ~0.1 us, which is no gap
            t_start, gap = self.t, 0.0
        if gap > flt.max_gap:
            self._coast(t_start)
            stats.resets.append((t_start, 'gap'))
            self._reset_rates(z[:3])
        elif gap > 0.0:
            self._coast(t_start)
        return self._step(t_start, t_end, z, ev)

    # ------------------------------------------------------------------ filter
    def _start(self, t0: float) -> None:
        """Begin the record at ``t0`` (start of the first IRU interval)."""
        bank = self.valves
        if bank.t is None or bank.t > t0:
            bank.t = t0
        else:
            bank.advance(t0)
        self.t = t0

    def _reset_rates(self, rates: np.ndarray) -> None:
        _reset_rates(self.x, self.P, np.asarray(rates, dtype=float),
                     self.params.filter.initial_rate_sigma)

    def _coast(self, t1: float) -> None:
        """Propagate without measurements to ``t1`` (gaps), in steps of at most T."""
        T = self.params.iru.sample_period
        while self.t < t1 - 1e-12:
            tb = min(self.t + T, t1)
            # the filter step with a gate that rejects everything: its predict-only branch
            # (the valves and mass advance with it; the bank is at the filter's time)
            self._direct_step(self.t, tb, tb, np.zeros(6), self._base_var, self._fcfg_predict,
                              self._no_rows, False)
            self.t = tb

    def _step(self, t0: float, t1: float, z: np.ndarray, ev: IruSample) -> Optional[Record]:
        """Update with the interval measurement ``z`` and propagate to ``t1``."""
        base, ignored = self._variances(ev)
        if ignored:
            self.stats.message_covariance_ignored += 1
        rows = np.empty((1, self.row_width))
        used = self._direct_step(t0, t1, ev.t, z, base, None, rows, True)
        self._drain()
        if not used:
            return None
        self._book(rows)
        return self.last_record

    def _direct_step(self, t0: float, t1: float, stamp: float, z: np.ndarray,
                     base: np.ndarray, cfg: Optional[np.ndarray], rows: np.ndarray,
                     record: bool) -> bool:
        """
        Step over ``[t0, t1]`` in :func:`_run_events` (``direct``); whether it wrote a record.

        ``cfg``, when given, is the filter configuration of a coasting step; ``rows`` has
        room for the one record (none without ``record``).
        """
        bank = self.valves
        hist = self._empty if self.history is None else np.empty(self._hist_width)
        ev = self._no_events
        _, nrows, _ = _run_events(
            ev.kind, ev.t, ev.z, ev.base, ev.ignored, ev.pattern, ev.pidx, ev.pval, ev.pcnt,
            0, 1, math.inf, math.inf, self.params.iru.sample_period, self.time_offset,
            self._vmin, self._min_delay, *bank.command_arrays()[:3], *bank.kernel_arrays(),
            bank.time, *self._step_args(cfg), rows, self._log, self._progress, True,
            float(t0), float(t1), float(stamp), z, base, record, hist)
        if self.history is not None:
            self._history(t0, t1, hist)
        return nrows > 0

    def _step_args(self, cfg: Optional[np.ndarray] = None) -> tuple:
        """
        Arguments of :func:`_run_events` after the bank's, up to the records.

        ``cfg``, when given, is the filter configuration with the gate open or not
        (a coasting step's).
        """
        return (self._st, self.x, self.P, self.tau_lag, self._mdot, self.inertia0,
                self.k_inertia, self.params.vehicle.mass_initial, self.r_iru, self.tm.C0,
                self.tm.C1, self._embed, self._embed0, self._scale, self._lag_prev,
                self.extra_var, self._kind, self._sdiv, self._svalve, self.f_ss,
                self._fcfg if cfg is None else cfg, self._fcfg_nogate if cfg is None else cfg,
                self.attitude, self.velocity, self.position, self._gate_reset,
                self.params.filter.initial_rate_sigma, self._counts)

    def _history(self, t0: float, t1: float, hist: np.ndarray) -> None:
        """Hand one transition, as :func:`_run_events` wrote it into ``hist``, to the hook."""
        n = self.x.size
        nn = n * n
        xs, x1 = hist[:n], hist[n:2 * n]
        Ps = hist[2 * n:2 * n + nn].reshape(n, n)
        F = hist[2 * n + nn:2 * n + 2 * nn].reshape(n, n)
        P1 = hist[2 * n + 2 * nn:2 * n + 3 * nn].reshape(n, n)
        held = hist[2 * n + 3 * nn:] != 0.0
        self.history(t0, t1, xs, Ps, F, x1, P1, held)

    def _variances(self, ev: IruSample) -> tuple[np.ndarray, bool]:
        """Sensor variances of a sample and whether its own were implausible (ignored)."""
        if not self.params.filter.use_message_covariance or (ev.gyro_var is None
                                                             and ev.accel_var is None):
            return self._base_var, False
        key = (ev.gyro_var, ev.accel_var)
        if key == self._var_key:
            return self._var_value, False
        base = self._base_var.copy()
        for var, sl in ((ev.gyro_var, slice(0, 3)), (ev.accel_var, slice(3, 6))):
            if var is None:
                continue
            v = np.asarray(var, dtype=float)
            if v.shape == (3,) and np.all((v >= _VAR_BOUNDS[0]) & (v <= _VAR_BOUNDS[1])):
                base[sl] = v
            else:
                return self._base_var, True
        self._var_key, self._var_value = key, base
        return base, False

    def _variances_many(self, var: np.ndarray, known: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """
        :meth:`_variances` of many samples given as columns.

        Parameters
        ----------
        var : ndarray, shape (m, 6)
            Gyro then accelerometer variances from the messages.
        known : ndarray of bool, shape (m, 2)
            Whether each sample's gyro / accelerometer variances are given.

        Returns
        -------
        base : ndarray, shape (m, 6)
            Sensor variances to use.
        ignored : ndarray of bool, shape (m,)
            Whether a sample's own variances were implausible (and not used).
        """
        m = len(var)
        base = np.broadcast_to(self._base_var, (m, 6)).copy()
        if not self.params.filter.use_message_covariance:
            return base, np.zeros(m, np.bool_)
        lo, hi = _VAR_BOUNDS
        with np.errstate(invalid='ignore'):
            inside = (var >= lo) & (var <= hi)
        g_ok = inside[:, :3].all(axis=1)
        a_ok = inside[:, 3:].all(axis=1)
        gk, ak = known[:, 0], known[:, 1]
        ignored = (gk & ~g_ok) | (ak & ~a_ok)
        use_g = gk & ~ignored
        use_a = ak & ~ignored
        base[use_g, :3] = var[use_g, :3]
        base[use_a, 3:] = var[use_a, 3:]
        return base, ignored

    # ----------------------------------------------------------------- batches
    def run_events(self, arrays: EventArrays, k: int, stop_t: float = math.inf,
                   max_coast: float = math.inf) -> tuple[int, np.ndarray, int]:
        """
        Feed ``arrays.events[k:]`` through the compiled loop as far as it goes.

        The same as feeding them one at a time to :meth:`process` (same records, same
        statistics), for the events it takes; it stops before one it leaves to
        :meth:`process` (see :func:`_run_events`). Not with a :attr:`history` hook.

        Parameters
        ----------
        arrays : EventArrays
            The events, encoded by an :class:`EventEncoder` of this configuration.
        k : int
            First event to feed.
        stop_t : float
            Return after the first record whose estimate time is at or past this (s).
        max_coast : float
            An IRU stamp more than this after the last one is left to the caller (the
            guard's forward clock jump), s.

        Returns
        -------
        k : int
            The next event to feed.
        rows : ndarray, shape (k_rows, width)
            The records, as :class:`~kew_estimator.core.events.RecordLayout` rows (valid
            until the next call).
        why : int
            ``WHY_*`` of :func:`_run_events`; ``WHY_ERROR`` when event ``k`` raised
            (the exception is :attr:`last_exception`; what came before it stands).
        """
        if self._rows is None:
            self._rows = np.empty((_ROWS, self.row_width))
        bank = self.valves
        progress = self._progress
        T = self.params.iru.sample_period
        try:
            k, nrows, why = _run_events(
                arrays.kind, arrays.t, arrays.z, arrays.base, arrays.ignored, arrays.pattern,
                arrays.pidx, arrays.pval, arrays.pcnt, k, len(arrays), stop_t, max_coast, T,
                self.time_offset, self._vmin, self._min_delay, *bank.command_arrays()[:3],
                *bank.kernel_arrays(), bank.time, *self._step_args(), self._rows, self._log,
                progress, False, 0.0, 0.0, 0.0, self._empty, self._empty, True, self._empty)
        except Exception as exc:  # noqa: BLE001 - handed to the caller with the event
            # what was done before the failing event stands
            k, nrows, why = int(progress[0]), int(progress[1]), WHY_ERROR
            self.last_exception = exc
        rows = self._rows[:nrows]
        self._drain()
        if nrows:
            self._book(rows)
        return k, rows, why

    # ------------------------------------------------------------- bookkeeping
    def _drain(self) -> None:
        """Move the compiled steps' counters, mode times and log into :attr:`stats`."""
        counts, stats, st = self._counts, self.stats, self._st
        c = counts.tolist()
        if any(c):
            for i, group, reason in _COUNT_NAMES:
                if c[i]:
                    getattr(stats, group)[reason] += c[i]
            stats.valve_messages += c[_N_VALVE_MESSAGES]
            stats.message_covariance_ignored += c[_N_COV_IGNORED]
            counts[:] = 0
        spent = st[_ST_MODE_TIME:].tolist()
        if any(spent):
            for mode, secs in zip(MODES, spent):
                if secs:
                    stats.mode_time[mode] += secs
            st[_ST_MODE_TIME:] = 0.0
        nlog = int(st[_ST_NLOG])
        if nlog:
            for t, code in self._log[:nlog].tolist():
                if code == _LOG_GATED_RUN:
                    stats.resets.append((t, 'gated_run'))
                else:
                    stats.switches.append((t, 'freeze' if code == _LOG_FREEZE else 'resume'))
            st[_ST_NLOG] = 0

    def _book(self, rows: np.ndarray) -> None:
        """Count the records ``rows`` and keep the last (as a row, made a record on demand)."""
        self.stats.processed += len(rows)
        self._last_row = rows[-1].copy()
        self._last_record = None

    @property
    def last_record(self) -> Optional[Record]:
        """The record of the last IRU sample used; None before the first."""
        if self._last_record is None and self._last_row is not None:
            self._last_record = self.layout.record(self._last_row)
        return self._last_record

    @last_record.setter
    def last_record(self, record: Optional[Record]) -> None:
        self._last_record = record
        self._last_row = None


def valve_entries(commands: Iterable[tuple[str, float]]) -> tuple[np.ndarray, np.ndarray]:
    """
    Valve indices and command values of a message's entries, for :func:`_valve_entries`.

    Parameters
    ----------
    commands : iterable of (str, float)
        ``ValveCommand.commands``.

    Returns
    -------
    idx : ndarray of int64
        Index of each entry's valve in ``VALVE_NAMES``, -1 for an unknown name.
    val : ndarray of float64
        Each entry's value as a float, NaN where it is not a number.
    """
    names, values = [], []
    for name, value in commands:
        names.append(_VALVE_INDEX.get(name, -1))
        if type(value) is not float:
            try:
                value = float(value)
            except (TypeError, ValueError):
                value = math.nan
        values.append(value)
    return np.array(names, dtype=np.int64), np.array(values, dtype=np.float64)


@jit
def _valve_entries(idx, val, j0, t, starts, ends, count, command, on, off, btime, vmin,
                   min_delay, counts):
    """
    Apply the entries ``j0..`` of one valve command message stamped ``t`` (s).

    Each entry: an unknown valve (``idx`` -1), a value that is not finite or outside
    [0, 1] is counted and dropped; one whose effect would begin before the bank's time
    is counted ``late`` (and applied from then on); ``>= 0.5`` opens the valve.

    Returns
    -------
    int
        -1 when all are applied; else the entry that found no room for another pulse
        (nothing of it counted or applied: grow the bank and call again from there).
    """
    bt = btime[0]
    late = bt == bt and t + min_delay < bt
    for j in range(j0, idx.size):
        i = idx[j]
        if i < 0:
            counts[_N_V_UNKNOWN] += 1
            continue
        value = val[j]
        if not (0.0 <= value <= 1.0):
            if value != value or np.isinf(value):
                counts[_N_V_NON_FINITE] += 1
            else:
                counts[_N_V_RANGE] += 1
            continue
        is_open = value >= 0.5
        if is_open and not command[i] and count[i] == starts.shape[1]:
            return j
        if late and t + vmin[i] < bt:
            counts[_N_V_LATE] += 1
        # most entries repeat the valve's command, which changes nothing: no call (each
        # costs a reference-count update per array, each way)
        if is_open != command[i]:
            _set_command(starts, ends, count, command, on, off, i, t, is_open)
    return -1


@jit
def _reset_rates(x, P, rates, sigma):
    """Restart the rates from ``rates`` (rad/s), prior sigma ``sigma``; x, P in place."""
    n = x.size
    for i in range(3):
        x[i] = rates[i]
        for j in range(n):
            if j != i:
                P[i, j] = 0.0
                P[j, i] = 0.0
    for i in range(3):
        for j in range(3):
            P[i, j] = sigma * sigma if i == j else 0.0


@jit
def _put(dst, o, src):
    """``dst[o:o + src.size] = src`` for 1-D arrays (a loop: cheaper than a slice here)."""
    for i in range(src.size):
        dst[o + i] = src[i]


@jit
def _put_matrix(dst, o, M):
    """``dst[o:o + M.size] = M.ravel()`` for a 2-D ``M``, row by row."""
    m = M.shape[1]
    for i in range(M.shape[0]):
        for j in range(m):
            dst[o + i * m + j] = M[i, j]


@jit
def _log_entry(st, log, t, code):
    """Append ``(t, code)`` to the log (the callers leave room)."""
    k = int(st[_ST_NLOG])
    if k < log.shape[0]:
        log[k, 0] = t
        log[k, 1] = code
        st[_ST_NLOG] = k + 1


@jit
def _run_events(ek, et, ez, ebase, eign, epat, pidx, pval, pcnt, k, k_end, stop_t, max_coast, T,
                time_offset, vmin, min_delay, command, on, off, y, v, starts, ends, count, wn,
                l1, l2, out, ell, btime, st, x, P, tau_lag, mdot, inertia0, k_inertia,
                mass_initial, r_iru, C0, C1, embed, embed0, scale, lag_prev, extra, kind, sdiv,
                svalve, f_ss, cfg, cfg_nogate, att, vel, pos, gate_reset, rate_sigma, counts,
                rows, log, progress, direct, d_t0, d_t1, d_stamp, d_z, d_base, record, hist):
    """
    Feed the events ``k .. k_end - 1`` of :class:`EventArrays` in order, as far as they go.

    The ordinary case of :meth:`Estimator.process` (and of the guard around it),
    compiled: valve commands with known room for their pulses (through
    :func:`_valve_entries`, as the per-event path), and IRU samples that follow the last
    one used by about a sample period; rejections that need no decision (non-finite,
    duplicate, overlapping) are counted as it counts them. It returns before any other
    event (``WHY_EVENT``: the first sample, one out of stamp order, a gap to coast over,
    a forward clock jump, a message it cannot take), which the caller then feeds
    through the per-event path; after the first record at or past ``stop_t``
    (``WHY_STOP``); after a step that left the state non-finite (``WHY_NON_FINITE``);
    when ``rows`` or the log are full. ``progress`` holds the next event and the rows
    written so far, kept current for a caller that meets an exception. With the events,
    ``record`` is True and ``hist``, ``d_z`` and ``d_base`` are empty.

    With ``direct`` it takes no event but steps once, over the IRU interval
    ``[d_t0, d_t1]`` with measurement ``d_z``, sensor variances ``d_base`` and stamp
    ``d_stamp``, as the caller decided (``k_end = k + 1``; ``rows`` holds the one
    record): the per-event path's step (:meth:`Estimator._step`), and its coasting
    steps (without ``record``). So both paths run this one function for every IRU
    interval, and the loop runs the step in its own body: a compiled call costs a
    reference-count update of each array it takes, each way, and the step takes
    forty, which cost as much as some of its arithmetic.

    The step of ``[t0, t1]``, ``t1 > t0``, is the valves, the mass, the filter step and
    the bookkeeping.

    ``y .. ell`` are :meth:`ValveBank.kernel_arrays`, integrated in place from ``t0``
    (the bank's time ``btime``, which is the filter's) to ``t1``; passed one by one,
    since a tuple argument costs the dispatcher far more than its arrays do.

    The filter step is everything numeric of :meth:`Estimator._step` (see the module
    docstring for the method): linearisation by central differences, the
    accelerometer-implied divert force against the valve model (adaptive switching),
    which states the update may change (seed modifications 1 and 2, thrust-level
    factors), the decoupling of held states' cross-covariances before and after the
    update (a block-diagonal part of a PSD matrix stays PSD), the NIS gate (open while
    the start-up or post-reset pause lasts), the Joseph-form update of the start state,
    the prediction to the interval end, and the attitude/velocity/position record.
    ``kind``, ``sdiv`` and ``svalve`` describe each state (kind, divert number of a
    misalignment, valve index of a factor); ``cfg`` holds the tuning (``_C_*``
    indices); the central-difference half-steps are ``jacobian_step * max(|x|, scale)``.

    A structural-deflection state ``s`` of valve ``j`` (per steady thrust; ``svalve``
    holds the valve, ``sdiv`` the measurement row) adds ``s * dflex[j]`` to that row: a
    tilt (rad, rows 0-2) follows the thrust fraction, so the mean rate over the interval
    sees its change across the interval over ``dt`` (``dflex``, 1/s); an elastic
    velocity (m/s, rows 3-5) likewise shows in the mean specific force. Both are linear
    and outside the rigid-body model, so they enter the prediction and ``H`` directly;
    an estimated tilt is held (not decoupled) on a timing mismatch. Considered ones
    (``KIND_FLEX_CONSIDERED``) are never updated, only carried with their correlations
    (a Schmidt consider filter), so that the gain discounts what a deflection of their
    size would do to the measurements at the valve's edges.

    The step becomes the filter's state: ``st``, ``x``, ``P``, ``lag_prev`` and the
    record's kinematics change in place. With ``record`` (an IRU sample the filter
    uses) it then logs a change of the timing-mismatch declaration, and either counts
    the sample ``gated`` (after ``gate_reset`` in a row: the rates restart from the
    measurement, logged, and the gate stays open as long again) or writes the record
    into ``rows[nrows]`` (:class:`~kew_estimator.core.events.RecordLayout`); without (a
    coasting step, predict-only by its ``cfg``) it stops at the state.

    ``hist``, unless empty, receives what the :attr:`Estimator.history` hook is given
    (:meth:`Estimator._history`): the updated start state and covariance, the
    transition Jacobian, the state and covariance at ``t1``, and which states were
    held, as numbers. The step's results are not returned: a tuple of arrays handed
    back costs its caller a reference-count update per array.

    Returns
    -------
    k : int
        The next event to feed.
    nrows : int
        Records written into ``rows``.
    why : int
        ``WHY_*``.
    """
    nrows = 0
    room = log.shape[0] - 2
    cap = rows.shape[0]
    nv = count.size
    n = x.size
    # the structural-deflection states come last and are linear: central differences
    # over the others only
    nl = n
    while nl > 0 and (kind[nl - 1] == KIND_FLEX or kind[nl - 1] == KIND_FLEX_CONSIDERED):
        nl -= 1
    # the step's working arrays, made once per call: each is written in full by every
    # step before it is read (F, H and Q: their entries outside what a step writes stay
    # zero), and none outlives the step
    ell0 = np.empty(ell.size)
    dflex = np.empty(ell.size)
    steps = np.empty(nl)
    xp_buf = np.empty(n)
    F_buf = np.zeros((n, n))
    H_buf = np.zeros((6, n))
    hx_buf = np.empty(6)
    R = np.empty((6, 6))
    residual = np.empty(3)
    thrusting = np.empty(nv, dtype=np.bool_)
    active = np.empty(n, dtype=np.bool_)
    inactive = np.empty(n, dtype=np.bool_)
    held = np.empty(n, dtype=np.bool_)
    Q = np.zeros((n, n))
    S_full = np.empty((6, 6))
    while k < k_end:
        progress[0] = k
        progress[1] = nrows
        if direct:
            t0, t1, stamp, z, base = d_t0, d_t1, d_stamp, d_z, d_base
        else:
            kind_k = ek[k]
            t = et[k]
            if kind_k == EV_VALVE:
                counts[_N_VALVE_MESSAGES] += 1
                if not np.isfinite(t):
                    counts[_N_V_NON_FINITE] += 1
                    k += 1
                    continue
                p = epat[k]
                m = pcnt[p]
                for i in range(nv):
                    if count[i] + m > starts.shape[1]:
                        counts[_N_VALVE_MESSAGES] -= 1
                        return k, nrows, WHY_EVENT
                _valve_entries(pidx[p, :m], pval[p, :m], 0, t, starts, ends, count, command, on,
                               off, btime, vmin, min_delay, counts)
                k += 1
                continue
            if kind_k != EV_IRU:
                return k, nrows, WHY_EVENT
            last = st[_ST_LAST]
            if last == last and t - last > max_coast:
                return k, nrows, WHY_EVENT
            z = ez[k]
            finite = np.isfinite(t)
            for i in range(6):
                if not np.isfinite(z[i]):
                    finite = False
            if not finite:
                counts[_N_NON_FINITE] += 1
                k += 1
                continue
            if last != last or t < last:
                return k, nrows, WHY_EVENT
            if t == last:
                counts[_N_DUPLICATE] += 1
                k += 1
                continue
            tf = st[_ST_T]
            t_end = t - time_offset
            if tf != tf:
                return k, nrows, WHY_EVENT
            if t_end <= tf + 0.5 * T:
                counts[_N_OUT_OF_ORDER] += 1
                k += 1
                continue
            if max(t_end - T, tf) - tf >= 1e-3 * T:
                return k, nrows, WHY_EVENT
            if nrows == cap:
                return k, nrows, WHY_FULL
            if st[_ST_NLOG] > room:
                return k, nrows, WHY_LOG
            st[_ST_LAST] = t
            if eign[k]:
                counts[_N_COV_IGNORED] += 1
            t0, t1, stamp, base = tf, t_end, t, ebase[k]
        # == one IRU interval [t0, t1], t1 > t0: valves, mass, filter step, bookkeeping
        pause = st[_ST_PAUSE]
        use = cfg_nogate if pause > 0.0 else cfg
        # -- valves and mass over the interval
        for i in range(ell.size):
            ell0[i] = ell[i]
        _advance_bank(y, v, t0, t1, starts, ends, count, wn, l1, l2, out, ell, tau_lag)
        dt = t1 - t0
        mass = st[_ST_MASS]
        u, y0, y1, dm, m_mid, inertia = _interval_inputs(out, f_ss, tau_lag > 0.0, mass, mdot,
                                                         inertia0, k_inertia, mass_initial)
        # change of each valve's thrust fraction across the interval as the IRU sees it
        # (lagged with the first-order lag), per second: the structural-deflection regressor
        for i in range(ell.size):
            dflex[i] = (ell[i] - ell0[i] if tau_lag > 0.0 else out[3, i] - out[2, i]) / dt
        # -- linearisation
        for i in range(nl):
            steps[i] = use[_C_JSTEP] * max(abs(x[i]), scale[i])
        f0, J = _linearize_kernel(np.ascontiguousarray(x[:nl]), steps,
                                  np.ascontiguousarray(embed[:nl]), embed0, u, dt, m_mid, inertia,
                                  r_iru, C0, C1, tau_lag)
        if nl == n:
            xp, F = f0[:n], np.ascontiguousarray(J[:n])
            hx, H = f0[n:], np.ascontiguousarray(J[n:])
        else:
            # (loops for xp = x with xp[:nl] = f0[:nl], F = I with F[:nl, :nl] = J[:nl],
            # H[:, :nl] = J[nl:], hx = f0[nl:])
            xp, F, H, hx = xp_buf, F_buf, H_buf, hx_buf
            for i in range(n):
                xp[i] = f0[i] if i < nl else x[i]
            for i in range(nl):
                for j in range(nl):
                    F[i, j] = J[i, j]
            for i in range(nl, n):
                F[i, i] = 1.0
            for r in range(6):
                hx[r] = f0[nl + r]
                for j in range(nl):
                    H[r, j] = J[nl + r, j]
            for i in range(nl, n):
                g = dflex[svalve[i]]
                H[sdiv[i], i] = g
                hx[sdiv[i]] += x[i] * g
        R_known, lag = _known_noise(base, use[_C_RATE_Q] ** 2 * dt / 3.0, y0, y1, C0, inertia,
                                    m_mid, dt, r_iru, use[_C_TAU], use[_C_LAG], use[_C_SIGMA_T],
                                    lag_prev)
        for i in range(6):
            for j in range(6):
                R[i, j] = R_known[i, j]
            R[i, i] += extra[i]
        # seed modification 3: accelerometer-implied divert force vs the valve model
        # (element by element, as the array expressions m_mid * (z[3:] - hx[3:]),
        # vecmat(u[0, 4:], DIVERT_AXES) / dt, sqrt(sum(residual**2)) and
        # u[0] > frac * f_ss * dt compute them)
        div_pred = ekf.vecmat(u[0, 4:], DIVERT_AXES)
        ss = 0.0
        for i in range(3):
            residual[i] = m_mid * (z[3 + i] - hx[3 + i])
            div_pred[i] = div_pred[i] / dt
            ss += residual[i] * residual[i]
        mismatch = np.sqrt(ss)
        frozen = use[_C_ADAPTIVE] > 0.0 and mismatch > use[_C_BOUND]
        # which thrusters produce thrust on this interval
        for i in range(nv):
            thrusting[i] = u[0, i] > use[_C_FRAC] * f_ss[i] * dt
        any_divert = thrusting[4] or thrusting[5] or thrusting[6] or thrusting[7]
        # seed modifications 1 and 2, and the thrust-level factors: estimated factors only
        # while their thruster fires (divert ones also held on a timing mismatch), decoupled
        # like the misalignments; considered factors never updated and never decoupled
        for i in range(n):
            kd = kind[i]
            if kd == KIND_RATE:
                active[i] = True
                qi = use[_C_RATE_Q] ** 2
            elif kd == KIND_CG:
                cg_on = any_divert or use[_C_FREEZE_CG] == 0.0
                active[i] = cg_on and not frozen
                qi = (use[_C_CG_Q] if cg_on else use[_C_CG_Q_OFF]) ** 2
            elif kd == KIND_MIS:
                active[i] = (thrusting[3 + sdiv[i]] or use[_C_FREEZE_MIS] == 0.0) and not frozen
                qi = use[_C_MIS_Q] ** 2
            elif kd == KIND_FACTOR:
                sv = svalve[i]
                active[i] = thrusting[sv] and not (frozen and sv >= 4)
                qi = use[_C_K_Q] ** 2
            elif kd == KIND_FLEX:
                active[i] = not frozen
                qi = use[_C_FLEX_Q] ** 2
            elif kd == KIND_FLEX_CONSIDERED:
                active[i] = False
                qi = 0.0
            else:
                active[i] = False
                qi = use[_C_K_Q] ** 2
            inactive[i] = not active[i] and (kd == KIND_CG or kd == KIND_MIS or kd == KIND_FACTOR)
            Q[i, i] = qi * dt
        P0 = ekf.decouple(P, inactive)
        m = 3 if frozen or use[_C_RATE_ONLY] > 0.0 else 6
        Hr = H if m == 6 else np.ascontiguousarray(H[:m])
        Rr = R if m == 6 else np.ascontiguousarray(R[:m, :m])
        innov, S, nis, HP = ekf.innovation(z[:m], hx[:m], Hr, P0, Rr)
        S_full[:, :] = np.nan
        S_full[:m, :m] = S
        gated = use[_C_GATE] != 0.0 and nis > use[_C_GATE]
        if gated:
            x0p, P0p = x.copy(), P0
            x1, P1 = ekf.predict(xp, F, P0, Q, None)
        else:
            if use[_C_ADAPT_ALPHA] > 0.0:
                _adapt_extra(extra, innov, S, R_known, m, use[_C_ADAPT_ALPHA])
            for i in range(n):
                held[i] = not active[i]
            x0p, P0p, _ = ekf.joseph_update(x, P0, innov, Hr, Rr, S, held, HP)
            P0p = ekf.decouple(P0p, inactive)
            x1, P1 = ekf.predict(xp, F, P0p, Q, x0p - x)
        # the record's attitude, velocity and position (not estimated)
        f_imp = force_impulse(x1, embed, embed0, u, C0, C1)
        att1, vel1, pos1 = _kinematics(att, vel, pos, x0p[:3], x1[:3], f_imp, m_mid, dt,
                                       use[_C_GRAVITY])
        mass1 = mass + dm
        param_on = False
        for i in range(kind.size):
            if active[i] and (kind[i] == KIND_CG or kind[i] == KIND_MIS):
                param_on = True
        finite = np.isfinite(np.sum(x1) + np.sum(P1))
        # -- the step's result is the filter's state
        _put(x, 0, x1)
        for i in range(P.shape[0]):
            for j in range(P.shape[1]):
                P[i, j] = P1[i, j]
        _put(lag_prev, 0, lag)
        _put(att, 0, att1)
        _put(vel, 0, vel1)
        _put(pos, 0, pos1)
        st[_ST_MASS] = mass1
        st[_ST_FINITE] = 1.0 if finite else 0.0
        btime[0] = t1
        st[_ST_T] = t1
        if hist.size:
            _put(hist, 0, x0p)
            _put(hist, n, x1)
            _put_matrix(hist, 2 * n, P0p)
            _put_matrix(hist, 2 * n + n * n, F)
            _put_matrix(hist, 2 * n + 2 * n * n, P1)
            for i in range(n):
                hist[2 * n + 3 * n * n + i] = 1.0 if inactive[i] else 0.0
        used = record and not gated
        if record:
            # -- bookkeeping of a sample the filter uses
            if frozen != (st[_ST_FROZEN] != 0.0):
                _log_entry(st, log, t1, _LOG_FREEZE if frozen else _LOG_RESUME)
                st[_ST_FROZEN] = 1.0 if frozen else 0.0
            if gated:
                # a gate that rejects everything for this long is not seeing outliers but a
                # filter that lost the vehicle: restart the rates from the measurement and let
                # the next samples through ungated to re-acquire
                counts[_N_GATED] += 1
                st[_ST_GATED_RUN] += 1.0
                if st[_ST_GATED_RUN] >= gate_reset:
                    _log_entry(st, log, t1, _LOG_GATED_RUN)
                    _reset_rates(x, P, z, rate_sigma)
                    st[_ST_GATED_RUN] = 0.0
                    st[_ST_PAUSE] = gate_reset
            else:
                st[_ST_GATED_RUN] = 0.0
                if pause > 0.0:
                    st[_ST_PAUSE] = pause - 1.0
        if used:
            row = rows[nrows]
            # the record row, in the order of events.RECORD_ARRAYS (RecordLayout reads it back):
            # the state, covariance, innovation z - h(x), its covariance S, the inertia at t1
            # (inertia0 + k_inertia (mass1 - mass_initial)), attitude, velocity, position, the
            # predicted and the accelerometer-implied divert force, each valve's mean thrust
            # over the interval, then the scalars
            _put(row, 0, x1)
            o = n
            _put_matrix(row, o, P1)
            o += n * n
            for i in range(6):
                row[o + i] = z[i] - hx[i]
            o += 6
            _put_matrix(row, o, S_full)
            o += 36
            dmass = mass1 - mass_initial
            for i in range(3):
                row[o + i] = inertia0[i] + k_inertia[i] * dmass
            _put(row, o + 3, att1)
            _put(row, o + 6, vel1)
            _put(row, o + 9, pos1)
            _put(row, o + 12, div_pred)
            for i in range(3):
                row[o + 15 + i] = div_pred[i] + residual[i]
            for i in range(u.shape[1]):
                row[o + 18 + i] = u[0, i] / dt
            o += 26
            row[o] = t1
            row[o + 1] = stamp
            row[o + 2] = nis
            row[o + 3] = mass1
            row[o + 4] = mismatch
            row[o + 5] = cfg[_C_BOUND]
            mode = _MODE_OFF
            if frozen:
                mode = _MODE_FROZEN
            elif param_on:
                mode = _MODE_ACTIVE
            row[o + 6] = mode
            row[o + 7] = m
            row[o + 8] = t1 - t0
            st[_ST_MODE_TIME + int(mode)] += t1 - t0
            for i in range(n):
                row[o + 9 + i] = 1.0 if active[i] else 0.0
        k += 1
        if used:
            nrows += 1
        if direct:
            break
        if st[_ST_FINITE] == 0.0:
            return k, nrows, WHY_NON_FINITE
        if used and t1 >= stop_t:
            return k, nrows, WHY_STOP
    progress[0] = k
    progress[1] = nrows
    return k, nrows, WHY_DONE


@jit
def _interval_inputs(out: np.ndarray, f_ss: np.ndarray, lagged: bool, mass: float,
                     mdot: np.ndarray, inertia0: np.ndarray, k_inertia: np.ndarray,
                     mass_initial: float) -> tuple:
    """
    Model inputs of one interval from :meth:`ValveBank.advance`'s rows.

    Returns the thrust integrals ``u`` (rows 0, 1 and, with a first-order IRU lag, the
    lagged impulses of row 4; N s, N s^2), the thrust at both ends (N), the mass change
    (kg), and the mass (kg) and inertia (kg m^2) at the middle of the interval.
    """
    nv = f_ss.size
    u = np.empty((3 if lagged else 2, nv))
    y0 = np.empty(nv)
    y1 = np.empty(nv)
    dm = 0.0
    for i in range(nv):
        u[0, i] = out[0, i] * f_ss[i]
        u[1, i] = out[1, i] * f_ss[i]
        if lagged:
            u[2, i] = out[4, i] * f_ss[i]
        y0[i] = out[2, i] * f_ss[i]
        y1[i] = out[3, i] * f_ss[i]
        dm -= u[0, i] * mdot[i]
    m_mid = mass + 0.5 * dm
    inertia = inertia0 + k_inertia * (m_mid - mass_initial)
    return u, y0, y1, dm, m_mid, inertia


# indices into the filter configuration vector handed to _run_events
(_C_RATE_Q, _C_CG_Q, _C_CG_Q_OFF, _C_MIS_Q, _C_K_Q, _C_TAU, _C_LAG, _C_SIGMA_T, _C_FRAC,
 _C_BOUND, _C_GATE, _C_ADAPTIVE, _C_FREEZE_CG, _C_FREEZE_MIS, _C_ADAPT_ALPHA,
 _C_GRAVITY, _C_RATE_ONLY, _C_JSTEP, _C_FLEX_Q) = range(19)
#: state kinds handed to _run_events
KIND_RATE, KIND_CG, KIND_MIS, KIND_FACTOR, KIND_CONSIDERED, KIND_FLEX, \
    KIND_FLEX_CONSIDERED = range(7)


@jit
def _linearize_kernel(x0: np.ndarray, steps: np.ndarray, embed: np.ndarray,
                      embed0: np.ndarray, u: np.ndarray, dt: float, mass: float,
                      inertia: np.ndarray, r_iru: np.ndarray, C0: np.ndarray,
                      C1: np.ndarray, tau_lag: float) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of :func:`~kew_estimator.core.model.state_model` at ``x0``."""
    out = state_model(ekf.perturbation_batch(x0, steps), embed, embed0, u, dt, mass, inertia,
                      r_iru, C0, C1, tau_lag)
    return ekf.difference_quotient(out, steps)


@jit
def _known_noise(base: np.ndarray, rate_var: float, y0: np.ndarray, y1: np.ndarray,
                 C0: np.ndarray, inertia: np.ndarray, mass: float, dt: float,
                 r_iru: np.ndarray, tau: float, c: float, sigma_t: float,
                 lag_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Known measurement noise: sensors, in-interval rate noise, IRU lag, valve timing.

    The IRU lag is modelled as a pure delay; a real (e.g. first-order) lag of the same
    delay ``tau`` gives interval means off by ~(tau/T) of any step of the specific force
    inside the interval and ~(tau^2/T) of any step of the angular acceleration, the
    remainder showing in the next sample; ``c`` scales that allowance. A valve edge off
    its predicted time by ``sigma_t`` (1-sigma, s) moves the interval mean of the
    specific force by ``step * sigma_t / T`` and that of the rate by about
    ``step * sigma_t / 2``.

    Returns
    -------
    R : ndarray, shape (6, 6)
        Diagonal measurement noise [p, q, r, fx, fy, fz].
    lag : ndarray, shape (6,)
        This sample's lag allowance, carried into the next sample.
    """
    dfm = ekf.vecmat(y1 - y0, C0)             # step of [F, M0] across the interval
    lag = np.zeros(6)
    if c > 0.0:
        wx, wy, wz = dfm[3] / inertia[0], dfm[4] / inertia[1], dfm[5] / inertia[2]
        fx = dfm[0] / mass + (wy * r_iru[2] - wz * r_iru[1])
        fy = dfm[1] / mass + (wz * r_iru[0] - wx * r_iru[2])
        fz = dfm[2] / mass + (wx * r_iru[1] - wy * r_iru[0])
        ka, kg = c * tau / dt, c * tau * tau / dt
        lag[0], lag[1], lag[2] = (kg * wx) ** 2, (kg * wy) ** 2, (kg * wz) ** 2
        lag[3], lag[4], lag[5] = (ka * fx) ** 2, (ka * fy) ** 2, (ka * fz) ** 2
    if sigma_t > 0.0:
        wx, wy, wz = dfm[3] / inertia[0], dfm[4] / inertia[1], dfm[5] / inertia[2]
        fx = dfm[0] / mass + (wy * r_iru[2] - wz * r_iru[1])
        fy = dfm[1] / mass + (wz * r_iru[0] - wx * r_iru[2])
        fz = dfm[2] / mass + (wx * r_iru[1] - wy * r_iru[0])
        ka, kg = sigma_t / dt, 0.5 * sigma_t
        lag[0] += (kg * wx) ** 2
        lag[1] += (kg * wy) ** 2
        lag[2] += (kg * wz) ** 2
        lag[3] += (ka * fx) ** 2
        lag[4] += (ka * fy) ** 2
        lag[5] += (ka * fz) ** 2
    R = np.zeros((6, 6))
    for i in range(6):
        R[i, i] = base[i] + lag[i] + lag_prev[i] + (rate_var if i < 3 else 0.0)
    return R, lag


@jit
def _adapt_extra(extra: np.ndarray, y: np.ndarray, S: np.ndarray, R_known: np.ndarray,
                 rows: int, alpha: float) -> None:
    """Exponentially weighted covariance matching of the unexplained variance, in place."""
    for i in range(rows):
        sample = y[i] * y[i] - (S[i, i] - extra[i])
        v = (1.0 - alpha) * extra[i] + alpha * sample
        extra[i] = min(max(v, 0.0), 1e4 * R_known[i, i] + 1e-12)


@jit
def _kinematics(att: np.ndarray, vel: np.ndarray, pos: np.ndarray, w0: np.ndarray,
                w1: np.ndarray, f_imp: np.ndarray, mass: float, dt: float,
                gravity: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    One midpoint step of Euler angles (3-2-1), inertial velocity and position.

    Element by element, as the array expressions ``w = (w0 + w1) / 2``,
    ``mid = att + dt/2 euler_321_rates(att, w)``, ``att1 = att + dt
    euler_321_rates(mid, w)``, ``dv = f_imp T(mid) / mass + [0, 0, g dt]`` (the product
    as :func:`~kew_estimator.core.ekf.vecmat` forms it), ``pos1 = pos + (vel + dv/2) dt``
    would compute them, without their temporary arrays.
    """
    wx, wy, wz = 0.5 * (w0[0] + w1[0]), 0.5 * (w0[1] + w1[1]), 0.5 * (w0[2] + w1[2])
    e0, e1, e2 = euler_321_rates_of(att[0], att[1], wx, wy, wz)
    h = 0.5 * dt
    m0, m1, m2 = att[0] + h * e0, att[1] + h * e1, att[2] + h * e2
    e0, e1, e2 = euler_321_rates_of(m0, m1, wx, wy, wz)
    att1 = np.empty(3)
    att1[0], att1[1], att1[2] = att[0] + dt * e0, att[1] + dt * e1, att[2] + dt * e2
    fT = ekf.vecmat(f_imp, inertial_to_body(m0, m1, m2))
    vel1 = np.empty(3)
    pos1 = np.empty(3)
    for j in range(3):
        dv = fT[j] / mass
        if j == 2:
            dv += gravity * dt
        pos1[j] = pos[j] + (vel[j] + 0.5 * dv) * dt
        vel1[j] = vel[j] + dv
    return att1, vel1, pos1


def warm_up(params: Params) -> float:
    """
    Run a short synthetic flight so every compiled kernel is compiled or loaded now.

    The first call of each numba kernel compiles it (or loads it from the cache); the
    live node calls this before it subscribes, so that the first real samples are not
    held up by compilation and counted late.

    Parameters
    ----------
    params : Params
        The flight's parameters (the kernels are specialised on their types only).

    Returns
    -------
    float
        Seconds spent.
    """
    import time

    t0 = time.perf_counter()
    est = Estimator(params)
    T = params.iru.sample_period
    names = [n for n in VALVE_NAMES]
    for k in range(12):
        t = 100.0 + k * T
        est.process(ValveCommand(t, tuple((n, float((k // 3 + i) % 2)) for i, n in
                                          enumerate(names))))
        est.process(IruSample(t + 0.5 * T, (0.01, -0.01, 0.0), (0.1, 0.0, -9.0 * (k % 2))))
    return time.perf_counter() - t0


def isp_scale_from_commands(params: Params, commands: Iterable[ValveCommand], t_start: float,
                            t_end: float) -> float:
    """
    Return the Isp factor that makes the integrated mass at ``t_end`` ``mass_final``.

    Parameters
    ----------
    params : Params
        Parameters; ``vehicle.mass_final`` must be measured (> 0).
    commands : iterable of ValveCommand
        The flight's valve commands in stamp order.
    t_start, t_end : float
        Span of the record (start of the first and end of the last IRU interval), s.

    Returns
    -------
    float
        Factor on both Isp values (1.0 when the flight fired no thruster).
    """
    veh = params.vehicle
    if veh.mass_final <= 0.0:
        return 1.0
    est = Estimator(params)
    for ev in commands:
        if ev.t > t_end:
            break
        est.process(ev)
    bank = est.valves
    bank.t = min(t_start, bank.t) if bank.t is not None else t_start
    impulse = bank.advance(t_end)[0] * est.f_ss
    used = impulse[4:].sum() / veh.isp_divert + impulse[:4].sum() / veh.isp_acs
    if used <= 0.0:
        return 1.0
    return float(used / (G0 * (veh.mass_initial - veh.mass_final)))


__all__ = ['EntryTable', 'Estimator', 'EstimatorStats', 'EventArrays', 'EventEncoder',
           'isp_scale_from_commands', 'valve_entries', 'warm_up', 'DIVERT_NAMES']
