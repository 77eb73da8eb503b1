# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The adaptive extended Kalman filter of the seed paper: events in, records out.

Events go in header-stamp order. :meth:`Estimator.process` is the one function the live
node and the reducer both call per event (through the guard of
:mod:`kew_estimator.core.ordering`): an IRU sample yields one
:class:`~kew_estimator.core.events.Record`, a valve command updates the valve model.
The reducer may hand whole runs of events to :meth:`Estimator.run_events` instead, the
compiled loop of :mod:`kew_estimator.core.loop`, which applies the same rules
(:func:`~kew_estimator.core.loop.accept_iru`, :func:`~kew_estimator.core.loop.valve_message`)
and the same step (:func:`~kew_estimator.core.step.step_interval`) and leaves every
event that needs more than a step (the first sample, a gap, a clock jump) to
:meth:`Estimator.process`. ``test_batch_loop.py`` checks that the two give the same
records, bit for bit, on fuzzed flights.

State (:class:`~kew_estimator.core.layout.StateLayout`): ``[p, q, r, x_cg, y_cg, (z_cg),
misalignments of the configured divert thrusters, (thrust-level factors), (structural
deflections at the IRU)]``. Process model: rigid-body rate dynamics driven by the
valve-model thrusts, random walks for the parameters. Measurement: the IRU's interval
means of rate and specific force (ICD section 4) over ``[t_k - T, t_k]`` with the
first-order IRU lag modelled, or over ``[t_k - T - delay, t_k - delay]`` with the pure
delay. The step, with the seed's three modifications, is :mod:`kew_estimator.core.step`.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, cast, Iterable, Optional, Sequence

import numpy as np

from kew_estimator.core import ekf  # noqa: F401 - the step's algebra, patched by tests
from kew_estimator.core.columns import EventColumns, ROW_IRU, ROW_OBJECT, ROW_VALVE
from kew_estimator.core.events import Event, IruSample, Record, RecordLayout, ValveCommand
from kew_estimator.core.layout import MODE_NAMES, StateLayout
from kew_estimator.core.loop import A_CLOCK_BACK, A_GAP_RESET, A_OVERLAP, A_START
from kew_estimator.core.loop import accept_iru, EV_IRU, EV_OTHER, EV_VALVE, EventTable
from kew_estimator.core.loop import Filter, Rules, run_events, start_filter, valve_message
from kew_estimator.core.loop import REJECT_REASONS, WHY_ERROR
from kew_estimator.core.model import Geometry, thrust_matrices
from kew_estimator.core.params import DIVERT_NAMES, G0, Params, VALVE_NAMES
from kew_estimator.core.step import FilterState, LOG_FREEZE, LOG_GATED_RUN, make_work, Model
from kew_estimator.core.step import N_COV_IGNORED, N_DUPLICATE, N_GATED, N_NON_FINITE
from kew_estimator.core.step import N_OUT_OF_ORDER, N_OVERLAP, N_SIZE, N_V_LATE, N_V_NON_FINITE
from kew_estimator.core.step import N_V_RANGE, N_V_UNKNOWN, N_VALVE_MESSAGES, Output
from kew_estimator.core.step import bridge_gap, reset_rates, ST_FINITE
from kew_estimator.core.step import ST_LAST, ST_MASS, ST_MODE_TIME, ST_NLOG, ST_PAUSE
from kew_estimator.core.step import ST_SIZE, ST_T, step_interval, Tuning
from kew_estimator.core.valve import ValveBank, ValveDynamics

#: Plausible bounds of message variances; outside them the configured noise is used.
_VAR_BOUNDS = (1e-16, 1e4)
MODES = MODE_NAMES
_VALVE_INDEX = {name: i for i, name in enumerate(VALVE_NAMES)}
#: counters of the compiled steps and their names in EstimatorStats
_COUNT_NAMES = ((N_NON_FINITE, 'rejected', 'non_finite'),
                (N_DUPLICATE, 'rejected', 'duplicate'),
                (N_OUT_OF_ORDER, 'rejected', 'out_of_order'),
                (N_OVERLAP, 'rejected', 'overlap'),
                (N_GATED, 'rejected', 'gated'),
                (N_V_UNKNOWN, 'valve_rejected', 'unknown_name'),
                (N_V_NON_FINITE, 'valve_rejected', 'non_finite'),
                (N_V_RANGE, 'valve_rejected', 'out_of_range'),
                (N_V_LATE, 'valve_rejected', 'late'))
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
    A list of events and its :class:`~kew_estimator.core.loop.EventTable`.

    Valve command entries are kept per distinct ``commands`` tuple (valve commands
    repeat, and the bag reader hands the same tuple for the same bytes); the table of
    these is shared by all lists an instance of :class:`EventEncoder` encodes.

    Attributes
    ----------
    events : list or EventColumns
        The events.
    table : EventTable
        Their arrays; its fields are also attributes of this object.
    """

    def __init__(self, events: Any, table: EventTable) -> None:
        self.events = events
        self.table = table

    def __getattr__(self, name: str) -> Any:
        """Return a field of :attr:`table` (``kind``, ``t``, ``z``, ...)."""
        if name == 'table':
            raise AttributeError(name)
        return getattr(self.table, name)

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
            self._encode_objects(cast(list, events), range(m), kind, t, z, base, ignored,
                                 pattern)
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
        return EventArrays(events, EventTable(kind, t, z, base, ignored, pattern,
                                              *self._table()))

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

    Attributes
    ----------
    stats : EstimatorStats
        What was done with the input.
    layout : RecordLayout
        Where the compiled steps put each number of a record.
    history : callable or None
        Receives every transition of the filter, for a fixed-interval smoother:
        ``history(t0, t1, xs, Ps, F, x1, P1, held)`` with the start state and covariance
        given the data up to this step (after its update, if any), the transition
        Jacobian, the resulting state and covariance at ``t1`` and the states held.
    """

    def __init__(self, params: Params, isp_scale: float = 1.0) -> None:
        self.params = params
        self.isp_scale = float(isp_scale)
        self.states = StateLayout(params)
        self.state_names = params.state_names
        self.parameter_names = params.parameter_names
        self.n = self.states.n
        veh, thr, iru = params.vehicle, params.thrusters, params.iru
        self.geo = Geometry(veh.acs_roll_arm, veh.acs_arm, veh.acs_cant, veh.divert_arm)
        self.tm = thrust_matrices(self.geo)
        self.r_iru = np.array(iru.position, dtype=float)
        #: IRU lag: a modelled first-order lag of time constant tau_lag (s), or (0) a
        #: pure delay that shifts the interval by the estimate-time offset (s)
        self.time_offset = params.estimate_time_offset
        self.tau_lag = float(iru.delay) if params.filter.iru_lag == 'first_order' else 0.0
        acs = ValveDynamics(thr.acs_on_delay, thr.acs_off_delay, thr.acs_natural_frequency,
                            thr.acs_damping)
        div = ValveDynamics(thr.divert_on_delay, thr.divert_off_delay,
                            thr.divert_natural_frequency, thr.divert_damping)
        self._valve_dyn = [acs if name.startswith('acs') else div for name in VALVE_NAMES]
        self.f_ss = np.array(thr.acs_thrust + thr.divert_thrust, dtype=float)
        #: propellant mass per thrust impulse of each valve, kg / (N s)
        s = self.isp_scale
        self._mdot = np.array([1.0 / (G0 * veh.isp_acs * s)] * 4
                              + [1.0 / (G0 * veh.isp_divert * s)] * 4)
        self.inertia0 = np.array(veh.inertia_initial, dtype=float)
        self.k_inertia = np.array(veh.inertia_slope, dtype=float)
        self.i_mis, self.i_k = self.states.i_mis, self.states.i_k
        self._embed, self._embed0 = self.states.embed, self.states.embed0
        self.layout = RecordLayout(self.n)
        self.row_width = self.layout.width
        self.filter = Filter(self._model(), self._tunings(), self._rules(), self.layout.columns)
        self._work = make_work(self.n)
        self._counts = np.zeros(N_SIZE, dtype=np.int64)
        self._log = np.zeros((_LOG_SIZE, 2))
        self._progress = np.zeros(2, dtype=np.int64)
        self._hist = np.empty(3 * self.n + 3 * self.n ** 2)
        self._no_hist = np.empty(0)
        self._rows = np.empty((_ROWS, self.row_width))
        self._one_row = np.empty((1, self.row_width))
        self._entries = EntryTable(4096)
        self.last_exception: Optional[BaseException] = None
        self.stats = EstimatorStats()
        self._last_row: Optional[np.ndarray] = None
        self._last_record: Optional[Record] = None
        self.history: Optional[Callable[..., None]] = None
        self._reset_all()

    # ------------------------------------------------------------------ set-up
    def _model(self) -> Model:
        """Return the step's :class:`~kew_estimator.core.step.Model` of this vehicle."""
        lay, flt = self.states, self.params.filter
        return Model(self.f_ss, self._mdot, self.inertia0, self.k_inertia,
                     float(self.params.vehicle.mass_initial), self.r_iru, self.tm.C0,
                     self.tm.C1, lay.embed, lay.embed0, np.full(self.n, 0.01), lay.kind,
                     lay.sdiv, lay.svalve, lay.nl, self.tau_lag, float(flt.initial_rate_sigma),
                     max(1, int(flt.gate_reset_count)))

    def _tunings(self) -> tuple[Tuning, Tuning]:
        """Return the step's tuning with its gate and without (start-up pause)."""
        p = self.params
        flt, iru = p.filter, p.iru
        rate_only = p.estimate.mode == 'rate_only'
        alpha = (min(1.0, iru.sample_period / flt.noise_adaptation_time)
                 if flt.noise_adaptation_time > 0.0 else 0.0)
        tun = Tuning(
            rate_q=float(flt.rate_process_noise), cg_q=float(flt.cg_process_noise),
            cg_q_off=float(flt.cg_process_noise_off),
            mis_q=float(flt.misalignment_process_noise),
            k_q=float(flt.thrust_factor_process_noise), flex_q=float(flt.iru_flex_process_noise),
            tau=float(iru.delay), lag=0.5 * flt.lag_model_error,
            sigma_t=float(flt.timing_uncertainty), frac=float(flt.thrust_on_fraction),
            bound=max(flt.switch_threshold * float(self.f_ss[4:].max()),
                      flt.switch_threshold_min),
            gate=float(flt.gate_threshold),
            # rate-only: accelerometers untrusted, so no accelerometer-based switching
            adaptive=bool(flt.adaptive_switching) and not rate_only,
            freeze_cg=bool(flt.freeze_cg), freeze_mis=bool(flt.freeze_misalignment),
            adapt_alpha=alpha, gravity=float(p.vehicle.gravity), rate_only=rate_only,
            jstep=float(flt.jacobian_step))
        return tun, tun._replace(gate=0.0)

    def _rules(self) -> Rules:
        """Return the constants of the acceptance rules."""
        vmin = np.array([min(d.on_delay, d.off_delay) for d in self._valve_dyn], dtype=float)
        return Rules(float(self.params.iru.sample_period), float(self.time_offset),
                     float(self.params.filter.max_gap), vmin, float(vmin.min()))

    def _reset_all(self) -> None:
        """Forget everything but the configuration (start, or a clock jump)."""
        p = self.params
        flt, iru = p.filter, p.iru
        self.valves = ValveBank(self._valve_dyn, lag_time_constant=self.tau_lag)
        x, sig = self.states.prior(p)
        st = np.zeros(ST_SIZE)
        st[ST_T] = st[ST_LAST] = np.nan
        st[ST_MASS] = p.vehicle.mass_initial
        st[ST_FINITE] = 1.0
        # no gating until the filter has seen some samples: the prior is arbitrary
        st[ST_PAUSE] = max(1, int(flt.gate_reset_count))
        #: estimated variance of unmodelled measurement error per channel (covariance
        #: matching), starting from the configured model-error floors
        extra = np.array([flt.gyro_model_error ** 2] * 3 + [flt.accel_model_error ** 2] * 3)
        self.fs = FilterState(st, x, np.diag(sig ** 2), np.zeros(6), extra,
                              np.array(p.initial.attitude, dtype=float), np.zeros(3),
                              np.zeros(3))
        self._var_key: tuple = (None, None)
        self._var_value = np.zeros(6)
        self._base_var = np.array([(iru.gyro_noise or flt.gyro_noise_default) ** 2] * 3
                                  + [(iru.accel_noise or flt.accel_noise_default) ** 2] * 3)

    def set_parameter_estimation(self, enabled: bool) -> None:
        """
        Hold the c.g. and misalignment states (``False``) or resume estimating them.

        While held they are not updated and their cross-covariances are reset, as
        between divert pulses; the rates go on being estimated.

        Parameters
        ----------
        enabled : bool
            Whether the parameters are estimated.
        """
        t0, t1 = self.filter.tunings
        hold = not enabled
        self.filter = self.filter._replace(tunings=(t0._replace(hold=hold),
                                                    t1._replace(hold=hold)))

    @property
    def parameter_estimation(self) -> bool:
        """Whether the c.g. and misalignment states are being estimated."""
        return not self.filter.tunings[0].hold

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> np.ndarray:
        """State estimate at the filter time (changed in place by every step)."""
        return self.fs.x

    @property
    def P(self) -> np.ndarray:
        """Its covariance (changed in place by every step)."""
        return self.fs.P

    @property
    def extra_var(self) -> np.ndarray:
        """Adapted variance of unmodelled measurement error per IRU row."""
        return self.fs.extra

    @property
    def attitude(self) -> np.ndarray:
        """Euler angles (rad) integrated from the estimated rates, for the record."""
        return self.fs.att

    @property
    def velocity(self) -> np.ndarray:
        """Inertial velocity (m/s) integrated for the record."""
        return self.fs.vel

    @property
    def position(self) -> np.ndarray:
        """Inertial position (m) integrated for the record."""
        return self.fs.pos

    def _scalar(self, index: int) -> Optional[float]:
        v = float(self.fs.st[index])
        return None if v != v else v

    @property
    def t(self) -> Optional[float]:
        """Filter time (estimate clock), s; None before the first sample."""
        return self._scalar(ST_T)

    @property
    def last_stamp(self) -> Optional[float]:
        """Stamp of the last IRU sample used, s, or None."""
        return self._scalar(ST_LAST)

    @property
    def mass(self) -> float:
        """Vehicle mass at the filter time, kg."""
        return float(self.fs.st[ST_MASS])

    @property
    def state_finite(self) -> bool:
        """Whether x and P are finite (checked after each interval)."""
        return bool(self.fs.st[ST_FINITE])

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
        """Apply one valve command message (growing the pulse room as needed)."""
        entries = self._entries
        entries.trim()
        idx, val = entries.rows[entries.number(ev.commands)]
        j = 0
        while True:
            j = valve_message(self.valves.arrays, self.filter.rules, self._counts, idx, val,
                              float(ev.t), j)
            if j < 0:
                break
            self.valves.grow()     # entry j opens a valve with no room left for a pulse
        self._drain()

    def _iru(self, ev: IruSample) -> Optional[Record]:
        """Apply the acceptance rules to one IRU sample and step the filter over it."""
        z = np.array(ev.rate + ev.accel, dtype=float)
        t = float(ev.t)
        if z.shape != (6,):
            self.stats.rejected['non_finite'] += 1
            return None
        action, t0, t1 = accept_iru(self.fs.st, self.filter.rules, t, z)
        if action == A_CLOCK_BACK:
            self.stats.resets.append((t, 'clock_jump'))
            self._reset_all()
            action, t0, t1 = accept_iru(self.fs.st, self.filter.rules, t, z)
        if action <= A_OVERLAP:
            self.stats.rejected[REJECT_REASONS[action]] += 1
            return None
        if action == A_START:
            start_filter(self.fs.st, self.valves.arrays, t0, self.tau_lag)
        self.fs.st[ST_LAST] = t
        if action == A_GAP_RESET:
            self._bridge(t0)
            self.stats.resets.append((t0, 'gap'))
            reset_rates(self.fs.x, self.fs.P, z[:3], self.params.filter.initial_rate_sigma)
        elif t0 > self.fs.st[ST_T]:
            self._coast(t0)
        return self._step(t0, t1, z, ev)

    # ------------------------------------------------------------------ filter
    def _start(self, t0: float) -> None:
        """Begin the record at ``t0`` (start of the first IRU interval)."""
        start_filter(self.fs.st, self.valves.arrays, t0, self.tau_lag)

    def _coast(self, t1: float) -> None:
        """Propagate without measurements to ``t1`` (gaps), in steps of at most T."""
        T = self.params.iru.sample_period
        tun = self.filter.tunings[0]._replace(gate=-1.0)     # predict-only: rejects all
        predict = self.filter._replace(tunings=(tun, tun))
        while self.fs.st[ST_T] < t1 - 1e-12:
            t0 = float(self.fs.st[ST_T])
            tb = min(t0 + T, t1)
            self._direct_step(predict, np.array([t0, tb, tb]), np.zeros(6), self._base_var,
                              -1)

    def _bridge(self, t1: float) -> None:
        """Carry the filter across a long gap to ``t1`` (:func:`~.step.bridge_gap`)."""
        t0 = float(self.fs.st[ST_T])
        x0, P0 = self.fs.x.copy(), self.fs.P.copy()
        flt = self.filter
        bridge_gap(flt.model, flt.tunings[0], self.fs, self.valves.arrays, self._work, t0, t1)
        if self.history is not None:
            held = self._work.inactive.copy()
            self.history(t0, t1, x0, P0, np.eye(self.n), self.fs.x.copy(), self.fs.P.copy(),
                         held)

    def _step(self, t0: float, t1: float, z: np.ndarray, ev: IruSample) -> Optional[Record]:
        """Update with the interval measurement ``z`` and propagate to ``t1``."""
        base, ignored = self._variances(ev)
        if ignored:
            self.stats.message_covariance_ignored += 1
        used = self._direct_step(self.filter, np.array([t0, t1, float(ev.t)]), z, base, 0)
        self._drain()
        if not used:
            return None
        self._book(self._one_row)
        return self.last_record

    def _direct_step(self, flt: Filter, times: np.ndarray, z: np.ndarray, base: np.ndarray,
                     row: int) -> bool:
        """One :func:`~kew_estimator.core.step.step_interval` (record in ``_one_row``)."""
        hist = self._no_hist if self.history is None else self._hist
        out = Output(self._one_row, self._log, self._counts, self._progress, hist)
        used = step_interval(flt.model, flt.tunings, self.fs, self.valves.arrays, self._work,
                             out, flt.columns, times, z, base, row)
        if self.history is not None:
            self._history(float(times[0]), float(times[1]), hist)
        return bool(used)

    def _history(self, t0: float, t1: float, hist: np.ndarray) -> None:
        """Hand one transition, as the step wrote it into ``hist``, to the hook."""
        n = self.n
        nn = n * n
        xs, x1 = hist[:n], hist[n:2 * n]
        Ps = hist[2 * n:2 * n + nn].reshape(n, n)
        F = hist[2 * n + nn:2 * n + 2 * nn].reshape(n, n)
        P1 = hist[2 * n + 2 * nn:2 * n + 3 * nn].reshape(n, n)
        held = hist[2 * n + 3 * nn:] != 0.0
        assert self.history is not None
        self.history(t0, t1, xs, Ps, F, x1, P1, held)

    def _variances(self, ev: IruSample) -> tuple[np.ndarray, bool]:
        """Sensor variances of a sample and whether its own were implausible (ignored)."""
        if not self.params.filter.use_message_covariance or (ev.gyro_var is None
                                                             and ev.accel_var is None):
            return self._base_var, False
        key = (ev.gyro_var, ev.accel_var)
        if key == self._var_key:
            return self._var_value, False
        var = np.full((1, 6), np.nan)
        known = np.zeros((1, 2), dtype=np.bool_)
        for j, v in enumerate((ev.gyro_var, ev.accel_var)):
            if v is None:
                continue
            known[0, j] = True
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                return self._base_var, True
            if arr.shape != (3,):
                return self._base_var, True
            var[0, 3 * j:3 * j + 3] = arr
        base, ignored = self._variances_many(var, known)
        if ignored[0]:
            return self._base_var, True
        self._var_key, self._var_value = key, base[0]
        return base[0], False

    def _variances_many(self, var: np.ndarray, known: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """
        Sensor variances to use for many samples, and whether each one's own were ignored.

        A message's variances of a sensor are used when given and all within
        ``_VAR_BOUNDS``; given but implausible, the configured ones are used instead
        and the sample is counted.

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
        :meth:`process` (see :func:`~kew_estimator.core.loop.run_events`). Not with a
        :attr:`history` hook.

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
            The records, as :class:`~kew_estimator.core.layout.RecordLayout` rows (valid
            until the next call).
        why : int
            ``WHY_*`` of :mod:`kew_estimator.core.loop`; ``WHY_ERROR`` when event ``k``
            raised (the exception is :attr:`last_exception`; what came before it stands).
        """
        out = Output(self._rows, self._log, self._counts, self._progress, self._no_hist)
        try:
            k, nrows, why = run_events(arrays.table, k, len(arrays), stop_t, max_coast,
                                       self.filter, self.fs, self.valves.arrays, self._work,
                                       out)
        except Exception as exc:  # noqa: BLE001 - handed to the caller with the event
            # what was done before the failing event stands
            k, nrows, why = int(self._progress[0]), int(self._progress[1]), WHY_ERROR
            self.last_exception = exc
        rows = self._rows[:nrows]
        self._drain()
        if nrows:
            self._book(rows)
        return k, rows, why

    # ------------------------------------------------------------- bookkeeping
    def _drain(self) -> None:
        """Move the compiled steps' counters, mode times and log into :attr:`stats`."""
        counts, stats, st = self._counts, self.stats, self.fs.st
        c = counts.tolist()
        if any(c):
            for i, group, reason in _COUNT_NAMES:
                if c[i]:
                    getattr(stats, group)[reason] += c[i]
            stats.valve_messages += c[N_VALVE_MESSAGES]
            stats.message_covariance_ignored += c[N_COV_IGNORED]
            counts[:] = 0
        spent = st[ST_MODE_TIME:].tolist()
        if any(spent):
            for mode, secs in zip(MODES, spent):
                if secs:
                    stats.mode_time[mode] += secs
            st[ST_MODE_TIME:] = 0.0
        nlog = int(st[ST_NLOG])
        if nlog:
            for t, code in self._log[:nlog].tolist():
                if code == LOG_GATED_RUN:
                    stats.resets.append((t, 'gated_run'))
                else:
                    stats.switches.append((t, 'freeze' if code == LOG_FREEZE else 'resume'))
            st[ST_NLOG] = 0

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
