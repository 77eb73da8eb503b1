# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Fixed-interval (Rauch-Tung-Striebel) smoothing of a reduction, over the filter history.

The forward filter hands every transition to :attr:`Estimator.history
<kew_estimator.core.estimator.Estimator>`; :meth:`RtsSmoother.append` has that signature and
stores each transition as one fixed-size binary record in an anonymous file (created
in the output folder and unlinked at once, so memory does not grow with the flight and
nothing is left behind whatever way the process ends). After the forward pass
:meth:`RtsSmoother.smooth` runs the RTS recursion backwards over the file (memory
mapped) and :meth:`RtsSmoother.write` writes ``smoothed.csv``. The live node never
smooths: it has no future data.

Recursion
---------
A transition ``j`` over ``[t0, t1]`` brings the start state ``xs`` with covariance
``Ps`` given the data up to and including its own sample (the filter updates the state
at the interval start, since an IRU sample is an interval mean of the state there), the
transition Jacobian ``F`` and the state ``x1, P1`` the filter carries to ``t1``, which
is the forward record at ``t1``. The next transition starts at the same time with
``xs`` the same state updated by the next sample: ``(x1, P1)`` is the prediction to,
and ``(xs, Ps)`` of transition ``j + 1`` the filtered estimate at, one node ``t1``.
Backwards from the last node, where the smoothed state is the filter's last state,

    C = Ps F^T P1^-1,
    x_s(t0) = xs + C (x_s(t1) - x1),     P_s(t0) = Ps + C (P_s(t1) - P1) C^T.

The value reported at a record time ``t1`` is the smoothed state *at the record*,
i.e. before the next update, which is the quantity the forward record ``(x1, P1)``
estimates; it uses every sample of the flight, and ``P_s <= P1`` there (below).

Frozen intervals
----------------
Between a record and the next update the filter decouples the states that update
holds (a misalignment while its thruster does not fire, the c.g. while no divert
fires, both on a timing mismatch): ``D = decouple(P1)``. The smoother takes that as
what it is, a step of the filter's model: ``x' = L x + w`` with ``L P1 L^T + N = D``,
``N >= 0`` (the other states regressed on the held ones, the held ones made
uncorrelated with each other in state order), undone with the gain ``P1 L^T D^-1``.
A held state therefore passes such a node unchanged; across the held step itself it is
a random walk whose row of ``F`` is a unit row, so its row of ``C`` is exactly ``e_h^T
- q_h e_h^T P1^-1``: constant up to its (small) process noise. Samples the filter
refused for it (a timing mismatch) are not brought back. With that, each step of the
backward pass maps ``P_s <= P`` of its input to ``P_s <= P`` of its output (the update
gives ``Ps <= D``), so the smoothed covariance is never larger than the forward one,
in the matrix sense, at every record. Treating ``D`` as if it were ``P1`` (plain RTS)
does not have that property.

Considered states
-----------------
States that no update of the flight ever changed (the considered thrust-level
factors, a misalignment of a thruster that never fired) carry no information from the
samples. They are reported as the forward filter's (value and sigma), and the
recursion runs on the other states with their marginal covariances, which keep the
considered states' contribution (their sigma stays honest). Smoothing the considered
states as random walks would not be consistent with the filter's Schmidt update,
which keeps their cross-covariances but not what the update learnt about them.

Resets
------
A transition that does not start where the last one ended, or follows a restart of
the filter (``stats.resets`` other than ``gap``), starts a new, independently smoothed
segment. A long gap makes the filter reset the rates to the next sample's after
coasting (reason ``gap``): given the estimator's ``stats.resets`` list, the smoother
cuts the rates' link across that node (their smoothed values before the gap are
regressed on the other states only).
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple, Optional, Sequence

import numpy as np

SMOOTHED_NAME = 'smoothed.csv'
#: transition flags
RECORD, RESET, SEGMENT = 1, 2, 4
_RATES = ('p', 'q', 'r')


class Smoothed(NamedTuple):
    """
    The smoothed and forward estimates at one record time.

    Attributes
    ----------
    t : float
        Record (estimate) time, s.
    x, P : ndarray
        Smoothed state and covariance.
    x_forward, P_forward : ndarray
        The forward filter's record at ``t``.
    dt : float
        Length of the record's interval (its weight in time averages), s.
    """

    t: float
    x: np.ndarray
    P: np.ndarray
    x_forward: np.ndarray
    P_forward: np.ndarray
    dt: float


def _dtype(n: int) -> np.dtype:
    return np.dtype([('t0', '<f8'), ('t1', '<f8'), ('flags', '<u8'), ('xs', '<f8', (n,)),
                     ('Ps', '<f8', (n, n)), ('F', '<f8', (n, n)), ('x1', '<f8', (n,)),
                     ('P1', '<f8', (n, n)), ('held', '<u8', (n,))])


class RtsSmoother:
    """
    Store a filter history on disk and smooth it backwards.

    Parameters
    ----------
    state_names : sequence of str
        The estimator's state order.
    directory : str or Path, optional
        Where the (anonymous, already unlinked) history file lives; the system's
        temporary folder by default.
    resets : list of (float, str), optional
        The estimator's ``stats.resets`` (the list object itself, read as it grows), to
        cut the rates' link at a rate reset after a long gap.
    buffer : int
        Transitions kept in memory before they are written out.
    """

    def __init__(self, state_names: Sequence[str], directory: Optional[str | Path] = None,
                 resets: Optional[list] = None, buffer: int = 1024) -> None:
        self.state_names = list(state_names)
        self.n = n = len(self.state_names)
        self.dtype = _dtype(n)
        self._resets = resets
        self._n_resets = len(resets) if resets is not None else 0
        self._i_rates = [i for i, s in enumerate(self.state_names) if s in _RATES]
        self._dir = None if directory is None else str(directory)
        fd, path = tempfile.mkstemp(prefix='.smoother.', suffix='.tmp', dir=self._dir)
        self._fh = os.fdopen(fd, 'w+b')
        os.unlink(path)
        self._buf = np.zeros(max(int(buffer), 1), dtype=self.dtype)
        self._nbuf = 0
        self._written = 0
        self._last_t1: Optional[float] = None
        self._prev_x1: Optional[np.ndarray] = None
        #: states some update changed (the others, considered or always held, carry no
        #: information from the samples and are reported as the forward filter's)
        self._changed = np.zeros(n, dtype=bool)
        self.records = 0

    # ------------------------------------------------------------------ forward pass
    def __len__(self) -> int:
        """Return the number of transitions stored."""
        return self._written + self._nbuf

    def append(self, t0: float, t1: float, xs: np.ndarray, Ps: np.ndarray, F: np.ndarray,
               x1: np.ndarray, P1: np.ndarray, held: np.ndarray) -> None:
        """
        Store one filter transition (the :attr:`Estimator.history` hook).

        Parameters
        ----------
        t0, t1 : float
            Start and end of the transition, s (estimate time).
        xs, Ps : ndarray
            Start state and covariance given the data up to this step.
        F : ndarray, shape (n, n)
            Transition Jacobian over ``[t0, t1]``.
        x1, P1 : ndarray
            State and covariance the filter carries on at ``t1``.
        held : ndarray of bool, shape (n,)
            States the update did not change on this step.
        """
        flags = 0
        if self._last_t1 is None or abs(t0 - self._last_t1) > 1e-9:
            flags |= SEGMENT
        if self._resets is not None and len(self._resets) != self._n_resets:
            reasons = {reason for _, reason in self._resets[self._n_resets:]}
            self._n_resets = len(self._resets)
            if reasons - {'gap'}:
                flags |= SEGMENT           # the filter started afresh
            else:
                flags |= RESET
        if not (np.isfinite(x1).all() and np.isfinite(P1).all() and np.isfinite(xs).all()
                and np.isfinite(Ps).all() and np.isfinite(F).all()):
            self._last_t1 = None           # dropped: the next transition starts a segment
            self._prev_x1 = None
            return
        if self._nbuf == self._buf.size:
            self._flush()
        if self._prev_x1 is not None and not flags & (SEGMENT | RESET):
            self._changed |= np.asarray(xs) != self._prev_x1
        self._prev_x1 = np.array(x1, dtype=float)
        rec = self._buf[self._nbuf]
        rec['t0'], rec['t1'], rec['flags'] = t0, t1, flags
        rec['xs'], rec['Ps'], rec['F'] = xs, Ps, F
        rec['x1'], rec['P1'], rec['held'] = x1, P1, held
        self._nbuf += 1
        self._last_t1 = float(t1)

    def mark(self, t: float) -> None:
        """
        Mark the last transition as the one that produced the forward record at ``t``.

        Parameters
        ----------
        t : float
            The record's time; a record whose time is not the last transition's end
            is ignored.
        """
        if self._nbuf and self._buf[self._nbuf - 1]['t1'] == t:
            self._buf[self._nbuf - 1]['flags'] |= RECORD
            self.records += 1

    def recording(self, write: Callable[[Any], None]) -> Callable[[Any], None]:
        """
        Wrap a per-record callable so that it also marks each record.

        Parameters
        ----------
        write : callable
            Called with each forward :class:`~kew_estimator.core.events.Record`.

        Returns
        -------
        callable
            ``write`` that also calls :meth:`mark` with the record's time.
        """
        mark = self.mark

        def write_and_mark(record: Any) -> None:
            mark(record.t)
            write(record)

        return write_and_mark

    def _flush(self) -> None:
        if self._nbuf:
            self._fh.seek(self._written * self.dtype.itemsize)
            self._fh.write(self._buf[:self._nbuf].tobytes())
            self._written += self._nbuf
            self._nbuf = 0

    def close(self) -> None:
        """Release the history file (it was never linked into the folder)."""
        self._fh.close()

    # ------------------------------------------------------------------ backward pass
    def smooth(self, block: int = 4096) -> Iterator[Smoothed]:
        """
        Run the RTS recursion backwards over the stored history.

        Parameters
        ----------
        block : int
            Transitions read from the file at a time.

        Yields
        ------
        Smoothed
            At every marked record, latest first (at every transition end when no
            record was marked).
        """
        self._flush()
        self._fh.flush()
        total = self._written
        if total == 0:
            return
        hist = np.memmap(self._fh, dtype=self.dtype, mode='r', shape=(total,))
        every = self.records == 0
        sub = np.flatnonzero(self._changed)
        ss = np.ix_(sub, sub)
        rates = [k for k, i in enumerate(sub) if i in self._i_rates]
        others = [k for k in range(sub.size) if k not in rates]
        xp = Pp = None         # smoothed (sub)state at the start of transition j + 1
        next_flags = SEGMENT
        nxt: tuple = ()        # (xs, Ps, held) of transition j + 1, on the substate
        try:
            for hi in range(total, 0, -block):
                chunk = np.array(hist[max(hi - block, 0):hi])
                for k in range(chunk.size - 1, -1, -1):
                    rec = chunk[k]
                    x1, P1 = rec['x1'][sub], rec['P1'][ss]
                    if next_flags & SEGMENT:
                        xm, Pm = x1, P1
                    elif next_flags & RESET and rates:
                        xm, Pm = _cut_rates(x1, P1, xp, Pp, rates, others)
                    else:
                        xm, Pm = _node(x1, P1, *nxt, xp, Pp)
                    flags = int(rec['flags'])
                    if every or flags & RECORD:
                        xf, Pf = rec['x1'].copy(), rec['P1'].copy()
                        x, P = xf.copy(), Pf.copy()
                        P[sub, :] = 0.0
                        P[:, sub] = 0.0
                        x[sub], P[ss] = xm, Pm
                        yield Smoothed(float(rec['t1']), x, P, xf, Pf,
                                       float(rec['t1'] - rec['t0']))
                    xs, Ps = rec['xs'][sub], rec['Ps'][ss]
                    # cross-covariance of the start and end states: (Ps F^T) on the substate
                    cross = rec['F'][sub, :] @ rec['Ps'][:, sub]
                    xp, Pp = _rts_step(xs, Ps, cross, x1, P1, xm, Pm)
                    next_flags = flags
                    nxt = (xs, Ps, rec['held'][sub].astype(bool))
        finally:
            del hist

    def write(self, outputs: Any = None, path: Optional[str | Path] = None,
              truth: Optional[dict] = None) -> dict[str, Any]:
        """
        Smooth, write ``smoothed.csv`` and return the ``summary.json`` block.

        Parameters
        ----------
        outputs : kew_estimator.io.writers.Outputs, optional
            A reduction's outputs: the file joins them and is moved into place with them
            by ``outputs.commit`` (before ``summary.json``).
        path : str or Path, optional
            Without ``outputs``: write here, atomically (temporary file and rename).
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
        """
        from kew_estimator.io.csvtext import csv_lines, time_texts
        from kew_estimator.io.writers import AtomicFile, OutputError

        n, names = self.n, self.state_names
        rows = self.records or len(self)
        # smoothed rows arrive latest first: collect them in a (disk-backed) table
        table_fh = tempfile.TemporaryFile(dir=self._dir)
        table = np.memmap(table_fh, dtype='<f8', mode='w+', shape=(max(rows, 1), 1 + 2 * n))
        tv = None
        if truth:
            tv = np.array([truth.get(s, math.nan) for s in names], dtype=float)
        acc = {k: np.zeros(n) for k in ('x', 's', 'xf', 'sf', 'e', 'ef')}
        wsum = 0.0
        i = rows
        for sm in self.smooth():
            i -= 1
            with np.errstate(invalid='ignore'):
                sig = np.sqrt(np.diagonal(sm.P))
                sigf = np.sqrt(np.diagonal(sm.P_forward))
            table[i, 0] = sm.t
            table[i, 1:1 + n] = sm.x
            table[i, 1 + n:] = sig
            w = sm.dt
            wsum += w
            acc['x'] += w * sm.x
            acc['s'] += w * sig
            acc['xf'] += w * sm.x_forward
            acc['sf'] += w * sigf
            if tv is not None:
                acc['e'] += w * np.abs(sm.x - tv)
                acc['ef'] += w * np.abs(sm.x_forward - tv)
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
            # numbers as in estimates.csv: the shortest text that reads back as the
            # same double
            # and t, as there, the exact decimal of its stamp on the input clock
            epoch = getattr(outputs, 'epoch_ns', 0)
            for r0 in range(0, rows, 1000):
                part = np.asarray(table[r0:min(rows, r0 + 1000)])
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
        first = table[0].tolist()
        del table
        table_fh.close()
        wsum = wsum or 1.0

        def named(v: Any) -> dict[str, float]:
            return dict(zip(names, [float(a) for a in v]))

        block: dict[str, Any] = {
            'file': SMOOTHED_NAME,
            'method': 'rts',
            'records': rows,
            't_start': first[0] + getattr(outputs, 'epoch_ns', 0) / 1e9,
            'start': named(first[1:1 + n]),
            'sigma_start': named(first[1 + n:]),
            'time_average': named(acc['x'] / wsum),
            'sigma_time_average': named(acc['s'] / wsum),
            'forward_time_average': named(acc['xf'] / wsum),
            'forward_sigma_time_average': named(acc['sf'] / wsum),
        }
        if tv is not None:
            keep = [k for k, s in enumerate(names) if s in truth]
            block['errors_time_average'] = {names[k]: float(acc['e'][k] / wsum) for k in keep}
            block['forward_errors_time_average'] = {names[k]: float(acc['ef'][k] / wsum)
                                                    for k in keep}
        return block


def _rts_step(xs: np.ndarray, Ps: np.ndarray, cross: np.ndarray, x1: np.ndarray,
              P1: np.ndarray, xm: np.ndarray, Pm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    One backward RTS step across a transition.

    Parameters
    ----------
    xs, Ps : ndarray
        Filtered start state and covariance.
    cross : ndarray
        ``F Ps``, covariance of the end with the start state.
    x1, P1 : ndarray
        Predicted end state and covariance.
    xm, Pm : ndarray
        Smoothed end state and covariance.

    Returns
    -------
    x, P : ndarray
        Smoothed start state and covariance.
    """
    C = np.linalg.solve(P1, cross).T        # Ps F^T P1^-1 (P1 symmetric)
    x = xs + C @ (xm - x1)
    P = Ps + C @ (Pm - P1) @ C.T
    return x, 0.5 * (P + P.T)


def _node(x1: np.ndarray, P1: np.ndarray, xs: np.ndarray, Ps: np.ndarray, held: np.ndarray,
          xp: np.ndarray, Pp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Smoothed state at a record time from the smoothed start of the next transition.

    Between its record ``(x1, P1)`` and the next start state ``(xs, Ps)`` the forward
    filter decouples the states the next update holds, ``D = decouple(P1)``, and then
    updates ``D`` with the next sample (the same time: no smoother step). The
    decoupling is written as the linear-Gaussian step ``x' = L x + w``, ``D = L P1 L^T +
    N`` with ``N >= 0`` (:func:`_decoupling_link`), and undone with the RTS gain
    ``P1 L^T D^-1``. A held state passes unchanged (its row of that gain is a unit row
    when it is the only held state or uncorrelated with the other held ones). Since the
    update gives ``Ps <= D``, a smoothed ``Pp <= Ps`` makes the result ``<= P1``.
    """
    if not held.any():
        return xp, Pp
    h = np.flatnonzero(held)
    D = P1.copy()
    keep = np.diagonal(P1)[h].copy()
    D[h, :] = 0.0
    D[:, h] = 0.0
    D[h, h] = keep
    L = _decoupling_link(P1, held)
    C = np.linalg.solve(D, L @ P1).T                 # P1 L^T D^-1
    x = x1 + C @ (xp - x1)
    P = P1 + C @ (Pp - D) @ C.T
    return x, 0.5 * (P + P.T)


def _decoupling_link(P: np.ndarray, held: np.ndarray) -> np.ndarray:
    """
    ``L`` with ``decouple(P) = L P L^T + N``, ``N >= 0`` (see :func:`_node`).

    The held states are made uncorrelated with each other by a unit lower-triangular
    transform (Gram-Schmidt in state order) and the others are regressed on them.
    """
    n = P.shape[0]
    h, o = np.flatnonzero(held), np.flatnonzero(~held)
    L = np.eye(n)
    Phh = P[np.ix_(h, h)]
    chol = np.linalg.cholesky(Phh)
    U = chol / np.diagonal(chol)                     # Phh = U diag U^T, U unit lower
    L[np.ix_(h, h)] = np.linalg.inv(U)
    if o.size:
        L[np.ix_(o, h)] = -np.linalg.solve(Phh, P[np.ix_(h, o)]).T
    return L


def _cut_rates(x1: np.ndarray, P1: np.ndarray, xp: np.ndarray, Pp: np.ndarray,
               rates: list, others: list) -> tuple[np.ndarray, np.ndarray]:
    """
    Smoothed state before a rate reset from the smoothed state after it.

    The reset replaces the rates by a new, independent value (``x+ = R x + w``, ``R``
    zeroing the rate rows): the other states pass unchanged, the rates before it are
    regressed on the other states.
    """
    n = x1.size
    C = np.zeros((n, n))
    C[others, others] = 1.0
    if others:
        Poo = P1[np.ix_(others, others)]
        C[np.ix_(rates, others)] = np.linalg.solve(Poo, P1[np.ix_(others, rates)]).T
    d = xp - x1
    d[rates] = 0.0
    M = Pp - P1
    M[rates, :] = 0.0
    M[:, rates] = 0.0
    P = P1 + C @ M @ C.T
    return x1 + C @ d, 0.5 * (P + P.T)


__all__ = ['RtsSmoother', 'Smoothed', 'SMOOTHED_NAME']
