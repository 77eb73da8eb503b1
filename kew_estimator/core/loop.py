# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Which events the filter takes, and the compiled loop over a batch of them.

:func:`accept_iru` is the one statement of the rules for an IRU sample (ICD section 5:
a sample is *rejected* when it is non-finite, a duplicate or out of order; a gap is
coasted over, a long one restarts the rates, a clock jump backwards restarts the
filter). :func:`valve_message` applies one valve command message. Both the per-event
path (:meth:`kew_estimator.core.estimator.Estimator.process`) and :func:`run_events`
call them, and both step through :func:`~kew_estimator.core.step.step_interval`.

:func:`run_events` is the reducer's fast path: it feeds a batch of encoded events
through the same functions and returns to the caller before any event that needs more
than a step (the first sample, a gap, a clock jump, a message it cannot encode), which
the caller then feeds through the per-event path.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from kew_estimator.core._jit import jit
from kew_estimator.core.events import EV_IRU, EV_OTHER, EV_VALVE, WHY_DONE, WHY_ERROR  # noqa: F401
from kew_estimator.core.events import WHY_EVENT, WHY_FULL, WHY_LOG, WHY_NON_FINITE, WHY_STOP
from kew_estimator.core.layout import RecordColumns
from kew_estimator.core.step import FilterState, Model, N_NON_FINITE
from kew_estimator.core.step import N_V_LATE, N_V_NON_FINITE, N_V_RANGE
from kew_estimator.core.step import N_V_UNKNOWN, N_VALVE_MESSAGES, N_COV_IGNORED, Output
from kew_estimator.core.step import ST_LAST, ST_NLOG, ST_FINITE, ST_T, step_interval
from kew_estimator.core.step import Tuning, Work
from kew_estimator.core.valve import advance_bank, BankArrays, set_command

#: what :func:`accept_iru` says of a sample: rejected (by reason: not finite, a repeated
#: stamp, an earlier stamp, in order but less than half a period after the last), a step
#: from the filter time, the first sample, a gap to coast over (and a long one: the rates
#: restart), a clock jump backwards (restart the filter)
(A_NON_FINITE, A_DUPLICATE, A_OUT_OF_ORDER, A_OVERLAP, A_STEP, A_START, A_COAST,
 A_GAP_RESET, A_CLOCK_BACK) = range(9)
#: the reasons of the rejections, by action (their counters are N_NON_FINITE + action)
REJECT_REASONS = ('non_finite', 'duplicate', 'out_of_order', 'overlap')
#: the rejections' actions are numbered as their counters (N_NON_FINITE + action)


class Rules(NamedTuple):
    """
    The constants of the acceptance rules.

    Attributes
    ----------
    T : float
        IRU sample period, s.
    time_offset : float
        Header stamp minus estimate time, s.
    max_gap : float
        A gap longer than this restarts the rates, s.
    vmin : ndarray, shape (8,)
        Each valve's smaller delay, s (a command older than the bank by more is late).
    min_delay : float
        The smallest of them, s.
    """

    T: float
    time_offset: float
    max_gap: float
    vmin: np.ndarray
    min_delay: float


class Filter(NamedTuple):
    """What every step of one estimator takes that does not change."""

    model: Model
    tunings: tuple[Tuning, Tuning]
    rules: Rules
    columns: RecordColumns


class EventTable(NamedTuple):
    """
    A batch of events as arrays, for :func:`run_events`.

    Attributes
    ----------
    kind, t : ndarray, shape (m,)
        ``EV_*`` and stamp (s) of each event.
    z, base : ndarray, shape (m, 6)
        IRU measurement [p, q, r, fx, fy, fz] and the sensor variances to use.
    ignored : ndarray of bool, shape (m,)
        Whether an IRU message's own variances were implausible (not used).
    pattern : ndarray of int64, shape (m,)
        A valve command's entry pattern (a row of the three tables below).
    pidx, pval, pcnt : ndarray
        Per pattern: valve indices, values and number of entries.
    """

    kind: np.ndarray
    t: np.ndarray
    z: np.ndarray
    base: np.ndarray
    ignored: np.ndarray
    pattern: np.ndarray
    pidx: np.ndarray
    pval: np.ndarray
    pcnt: np.ndarray


@jit
def accept_iru(st: np.ndarray, rules: Rules, t: float, z: np.ndarray
               ) -> tuple[int, float, float]:
    """
    Decide what an IRU sample stamped ``t`` with measurement ``z`` is to the filter.

    Returns the action (``A_*``) and, for a step, the interval ``[t0, t1]`` the filter
    steps over (after coasting to ``t0`` for ``A_COAST`` / ``A_GAP_RESET``; the start of
    the record for ``A_START``). Nothing is changed.
    """
    finite = np.isfinite(t)
    for i in range(6):
        if not np.isfinite(z[i]):
            finite = False
    if not finite:
        return A_NON_FINITE, 0.0, 0.0
    T = rules.T
    last = st[ST_LAST]
    if last == last:
        if t == last:
            return A_DUPLICATE, 0.0, 0.0
        if t < last:
            # far back: a looped bag or a restarted bridge, not a late sample
            if last - t > max(rules.max_gap, 10.0 * T):
                return A_CLOCK_BACK, 0.0, 0.0
            return A_OUT_OF_ORDER, 0.0, 0.0
    t_end = t - rules.time_offset
    tf = st[ST_T]
    if tf != tf:
        return A_START, t_end - T, t_end
    if t_end <= tf + 0.5 * T:
        # in order, but overlaps the interval already used (stamp far off the period)
        return A_OVERLAP, 0.0, 0.0
    t_start = max(t_end - T, tf)
    gap = t_start - tf
    # stamps are integer nanoseconds; their float seconds round by ~0.1 us, no gap
    if gap < 1e-3 * T:
        return A_STEP, tf, t_end
    if gap > rules.max_gap:
        return A_GAP_RESET, t_start, t_end
    return A_COAST, t_start, t_end


@jit
def start_filter(st: np.ndarray, bank: BankArrays, t0: float, tau: float) -> None:
    """Begin the record at ``t0`` (start of the first IRU interval): the valves get there."""
    bt = bank.time[0]
    if bt != bt or bt > t0:
        bank.time[0] = t0
    elif t0 > bt:
        advance_bank(bank, bt, t0, tau)
        bank.time[0] = t0
    st[ST_T] = t0


@jit
def valve_message(bank: BankArrays, rules: Rules, counts: np.ndarray, idx: np.ndarray,
                  val: np.ndarray, t: float, j0: int) -> int:
    """
    Apply the entries ``j0..`` of one valve command message stamped ``t`` (s).

    The message is counted when ``j0`` is 0. A non-finite stamp drops it; each entry of
    an unknown valve (``idx`` -1), or with a value that is not finite or outside
    [0, 1], is counted and dropped; one whose effect would begin before the bank's time
    is counted ``late`` (and applied from then on); ``>= 0.5`` opens the valve.

    Returns
    -------
    int
        -1 when all are applied; else the entry that found no room for another pulse
        (nothing of it counted or applied: grow the bank and call again from there).
    """
    if j0 == 0:
        counts[N_VALVE_MESSAGES] += 1
        if not np.isfinite(t):
            counts[N_V_NON_FINITE] += 1
            return -1
    bt = bank.time[0]
    late = bt == bt and t + rules.min_delay < bt
    for j in range(j0, idx.size):
        i = idx[j]
        if i < 0:
            counts[N_V_UNKNOWN] += 1
            continue
        value = val[j]
        if not (0.0 <= value <= 1.0):
            if value != value or np.isinf(value):
                counts[N_V_NON_FINITE] += 1
            else:
                counts[N_V_RANGE] += 1
            continue
        is_open = value >= 0.5
        if is_open and not bank.command[i] and bank.pulses[i] == bank.starts.shape[1]:
            return j
        if late and t + rules.vmin[i] < bt:
            counts[N_V_LATE] += 1
        set_command(bank, i, t, is_open)
    return -1


@jit
def run_events(ev: EventTable, k: int, k_end: int, stop_t: float, max_coast: float,
               flt: Filter, fs: FilterState, bank: BankArrays, work: Work,
               out: Output) -> tuple[int, int, int]:
    """
    Feed the events ``k .. k_end - 1`` in order, as far as they go.

    Valve commands with room for their pulses go through :func:`valve_message`; IRU
    samples through :func:`accept_iru`: rejections are counted, steps taken
    (:func:`~kew_estimator.core.step.step_interval`). It returns before any other event
    (``WHY_EVENT``: the first sample, a gap, a clock jump, an IRU stamp more than
    ``max_coast`` after the last one, a message it cannot take), after the first record
    at or past ``stop_t`` (``WHY_STOP``), after a step that left the state non-finite
    (``WHY_NON_FINITE``), and when the rows or the log are full. ``out.progress`` holds
    the next event and the rows written, kept current for a caller that meets an
    exception.

    Returns
    -------
    k : int
        The next event to feed.
    nrows : int
        Records written into ``out.rows``.
    why : int
        ``WHY_*``.
    """
    nrows = 0
    room = out.log.shape[0] - 2
    times = np.empty(3)
    while k < k_end:
        out.progress[0] = k
        out.progress[1] = nrows
        kind, t = ev.kind[k], ev.t[k]
        if kind == EV_VALVE:
            p = ev.pattern[k]
            m = ev.pcnt[p]
            for i in range(bank.pulses.size):
                if bank.pulses[i] + m > bank.starts.shape[1]:
                    return k, nrows, WHY_EVENT
            valve_message(bank, flt.rules, out.counts, ev.pidx[p, :m], ev.pval[p, :m], t, 0)
            k += 1
            continue
        if kind != EV_IRU:
            return k, nrows, WHY_EVENT
        last = fs.st[ST_LAST]
        if last == last and t - last > max_coast:
            return k, nrows, WHY_EVENT
        action, t0, t1 = accept_iru(fs.st, flt.rules, t, ev.z[k])
        if action <= A_OVERLAP:
            out.counts[N_NON_FINITE + action] += 1
            k += 1
            continue
        if action != A_STEP:
            return k, nrows, WHY_EVENT
        if nrows == out.rows.shape[0]:
            return k, nrows, WHY_FULL
        if fs.st[ST_NLOG] > room:
            return k, nrows, WHY_LOG
        fs.st[ST_LAST] = t
        if ev.ignored[k]:
            out.counts[N_COV_IGNORED] += 1
        times[0], times[1], times[2] = t0, t1, t
        used = step_interval(flt.model, flt.tunings, fs, bank, work, out, flt.columns, times,
                             ev.z[k], ev.base[k], nrows)
        k += 1
        if used:
            nrows += 1
        if fs.st[ST_FINITE] == 0.0:
            return k, nrows, WHY_NON_FINITE
        if used and t1 >= stop_t:
            return k, nrows, WHY_STOP
    out.progress[0] = k
    out.progress[1] = nrows
    return k, nrows, WHY_DONE
