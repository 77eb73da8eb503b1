# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Thruster valve model of the validation simulator (ICD section 3).

A valve command ``c(t)`` in {0, 1} becomes the delayed command ``u(t)``: the union of
the intervals ``[t_on + on_delay, t_off + off_delay)`` of the command history, a pulse
whose delayed end is not after its delayed start producing nothing. The normalised
thrust ``y`` obeys

    y'' + 2 zeta wn y' + wn^2 y = wn^2 u(t),    y(0) = y'(0) = 0,

and the thrust is ``F_ss * max(y, 0)``. The ODE is linear and starts at rest, so ``y``
is evaluated exactly by superposing the analytic unit-step response ``s`` at every
switching instant of ``u``: ``y(t) = sum_k (s(t - S_k) - s(t - E_k))`` over the open
intervals ``[S_k, E_k)``. No integration step is involved, so switching instants are
honoured exactly wherever they fall.

Per-edge timing jitter (unknown to the estimator) is added to the delays here; the
resulting delays are clamped at zero so that no thrust can precede its command.
"""
from __future__ import annotations

import math

import numpy as np

from kew_estimator.core._jit import jit

#: s(t) is taken as exactly 1 once the slowest mode has decayed by this many e-folds.
_SETTLE_EFOLDS = 36.0


@jit
def _underdamped(tau: np.ndarray, decay: np.ndarray, wd: float, ratio: float, gain: float,
                 settle: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Under-damped step response and its rate, element by element.

    Parameters
    ----------
    tau : ndarray, shape (n,)
        Time since the step, s.
    decay : ndarray, shape (n,)
        ``exp(-zeta wn x)`` with ``x = tau`` clipped to ``[0, settle]``.
    wd : float
        Damped frequency, rad/s.
    ratio, gain : float
        ``zeta wn / wd`` and ``wn^2 / wd``.
    settle : float
        Settling time, s.

    Returns
    -------
    s, ds : ndarray
        As :meth:`StepResponse.__call__` and :meth:`StepResponse.rate`.
    """
    s = np.zeros(tau.size)
    g = np.zeros(tau.size)
    for i in range(tau.size):
        x = tau[i]
        if x >= settle:
            s[i] = 1.0
        elif x > 0.0:
            sin = math.sin(wd * x)
            s[i] = 1.0 - decay[i] * (math.cos(wd * x) + ratio * sin)
            g[i] = gain * decay[i] * sin
    return s, g


class StepResponse:
    """
    Unit-step response of ``y'' + 2 zeta wn y' + wn^2 y = wn^2 u`` from rest.

    Parameters
    ----------
    wn : float
        Natural frequency, rad/s (> 0).
    zeta : float
        Damping ratio (> 0); under-, critically and over-damped cases are exact.
    """

    def __init__(self, wn: float, zeta: float) -> None:
        if not (wn > 0.0 and zeta > 0.0):
            raise ValueError(f'valve response needs wn > 0 and zeta > 0, got {wn}, {zeta}')
        self.wn = float(wn)
        self.zeta = float(zeta)
        if abs(zeta - 1.0) < 1e-6:
            self._kind = 'critical'
            slowest = wn
        elif zeta < 1.0:
            self._kind = 'under'
            self.wd = wn * math.sqrt(1.0 - zeta * zeta)
            slowest = zeta * wn
        else:
            self._kind = 'over'
            root = math.sqrt(zeta * zeta - 1.0)
            self.p1 = -wn * (zeta - root)
            self.p2 = -wn * (zeta + root)
            slowest = -self.p1
        #: s after this long (s) equals 1 to double precision.
        self.settle_time = _SETTLE_EFOLDS / slowest

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        """
        Evaluate the step response.

        Parameters
        ----------
        tau : ndarray
            Time since the step, s; negative (or -inf) gives 0, +inf gives 1.

        Returns
        -------
        ndarray
            s(tau), same shape as ``tau``.
        """
        return self.value_and_rate(tau, rate=False)[0]

    def rate(self, tau: np.ndarray) -> np.ndarray:
        """
        Evaluate ds/dtau (the impulse response), 1/s.

        Parameters
        ----------
        tau : ndarray
            Time since the step, s.

        Returns
        -------
        ndarray
            Same shape as ``tau``; 0 before the step and after settling.
        """
        g = self.value_and_rate(tau)[1]
        assert g is not None
        return g

    def value_and_rate(self, tau: np.ndarray, rate: bool = True
                       ) -> tuple[np.ndarray, np.ndarray | None]:
        """
        Evaluate s(tau) and, sharing its exponentials, ds/dtau.

        Parameters
        ----------
        tau : ndarray
            Time since the step, s.
        rate : bool
            Whether to evaluate ds/dtau too.

        Returns
        -------
        s : ndarray
            As :meth:`__call__`.
        ds : ndarray or None
            As :meth:`rate`; None unless ``rate``.
        """
        tau = np.asarray(tau, dtype=float)
        # minimum/maximum rather than np.clip: the same values without clip's overhead,
        # which dominated on the small arrays of one frame
        x = np.minimum(np.maximum(tau, 0.0), self.settle_time)
        g = None
        if self._kind == 'under':
            a = self.zeta * self.wn
            # numpy's exp (vectorised, its own rounding) for the decay, so the compiled
            # loop gives the values of the plain numpy expression to the bit
            flat = np.ascontiguousarray(tau).reshape(-1)
            s, g = _underdamped(flat, np.exp(-a * x).reshape(-1), self.wd, a / self.wd,
                                self.wn ** 2 / self.wd, self.settle_time)
            return s.reshape(tau.shape), (g.reshape(tau.shape) if rate else None)
        elif self._kind == 'critical':
            decay = np.exp(-self.wn * x)
            s = 1.0 - decay * (1.0 + self.wn * x)
            if rate:
                g = self.wn ** 2 * x * decay
        else:
            p1, p2 = self.p1, self.p2
            e1, e2 = np.exp(p1 * x), np.exp(p2 * x)
            s = 1.0 + (p2 * e1 - p1 * e2) / (p1 - p2)
            if rate:
                g = p1 * p2 * (e1 - e2) / (p1 - p2)
        settled = tau >= self.settle_time
        started = tau > 0.0
        s = np.where(started, np.where(settled, 1.0, s), 0.0)
        if g is not None:
            g = np.where(started & ~settled, g, 0.0)
        return s, g

    @property
    def peak(self) -> tuple[float, float]:
        """(time of the first peak in s, peak value) for zeta < 1; (inf, 1) otherwise."""
        if self._kind != 'under':
            return math.inf, 1.0
        return math.pi / self.wd, 1.0 + math.exp(-self.zeta * math.pi /
                                                 math.sqrt(1.0 - self.zeta ** 2))


class ValveTrack:
    """
    Command history of one valve and its delayed-command intervals.

    Commands must be given in time order; each may carry its own delay jitter. The
    union of delayed intervals is kept so that ``y`` can be evaluated at any time
    not earlier than the last command (the closed loop never needs earlier times).

    Parameters
    ----------
    on_delay, off_delay : float
        Command-to-valve delays, s.
    response : StepResponse
        The family's second-order response.
    """

    def __init__(self, on_delay: float, off_delay: float, response: StepResponse) -> None:
        self.on_delay = float(on_delay)
        self.off_delay = float(off_delay)
        self.response = response
        self.state = 0
        self._start = math.nan          # delayed start of the pulse now commanded open
        #: delayed intervals [S, E) (E may be inf), possibly overlapping, by start time
        self.intervals: list[list[float]] = []
        #: commanded edges as (t, value) for the record
        self.edges: list[tuple[float, int]] = []
        # union() is asked for several times per frame, the intervals change less often
        self._union: list[tuple[float, float]] | None = None

    def command(self, t: float, value: float, jitter: float = 0.0) -> None:
        """
        Apply a command taking effect at the driver at time ``t``.

        Parameters
        ----------
        t : float
            s.
        value : float
            >= 0.5 opens, < 0.5 closes; repeats of the current state are no-ops.
        jitter : float
            s, added to this edge's delay (clamped so the delay stays >= 0).
        """
        new = 1 if value >= 0.5 else 0
        if new == self.state:
            return
        self.state = new
        self.edges.append((t, new))
        self._union = None
        if new:
            self._start = t + max(self.on_delay + jitter, 0.0)
            self.intervals.append([self._start, math.inf])
        else:
            end = t + max(self.off_delay + jitter, 0.0)
            if end > self._start:
                self.intervals[-1][1] = end
            else:
                # the delayed end falls before the delayed start: no thrust at all
                self.intervals.pop()

    def union(self) -> list[tuple[float, float]]:
        """Return the merged delayed intervals [S, E) of u(t), sorted."""
        if self._union is not None:
            return self._union
        out: list[list[float]] = []
        for s, e in sorted(self.intervals):
            if out and s <= out[-1][1]:
                out[-1][1] = max(out[-1][1], e)
            else:
                out.append([s, e])
        self._union = [(s, e) for s, e in out]
        return self._union

    def forget_before(self, t: float) -> None:
        """Drop intervals that ended long enough before ``t`` to no longer matter."""
        horizon = t - self.response.settle_time
        kept = [iv for iv in self.intervals if iv[1] > horizon]
        if len(kept) != len(self.intervals):
            self.intervals = kept
            self._union = None

    def switches(self, t0: float, t1: float) -> list[float]:
        """Return the switching instants of u(t) within the open interval (t0, t1), s."""
        out = []
        for s, e in self.union():
            for x in (s, e):
                if t0 < x < t1:
                    out.append(x)
        return out

    def level(self, t: np.ndarray) -> np.ndarray:
        """
        Evaluate the linear normalised thrust response ``y`` (before the clamp).

        Parameters
        ----------
        t : ndarray
            Times, s (not earlier than the last command, see the class note).

        Returns
        -------
        ndarray
            y(t), same shape as ``t``.
        """
        t = np.asarray(t, dtype=float)
        y = np.zeros_like(t)
        for s, e in self.union():
            y += self.response(t - s)
            if math.isfinite(e):
                y -= self.response(t - e)
        return y


def delayed_command(intervals: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    """
    Evaluate the delayed command ``u(t)`` of a union of intervals.

    Parameters
    ----------
    intervals : list of (float, float)
        [S, E) intervals, s.
    t : ndarray
        Times, s.

    Returns
    -------
    ndarray of float
        1.0 inside an interval, 0.0 elsewhere.
    """
    t = np.asarray(t, dtype=float)
    u = np.zeros_like(t)
    for s, e in intervals:
        u[(t >= s) & (t < e)] = 1.0
    return u


class ValveBank:
    """
    All valves of the vehicle, evaluated together.

    Parameters
    ----------
    tracks : list of ValveTrack
        In thrust order (acs1..acs4, dvt1..dvt4); tracks sharing a ``StepResponse``
        object are evaluated in one vectorised call.
    """

    def __init__(self, tracks: list[ValveTrack]) -> None:
        self.tracks = tracks
        self.families: list[tuple[StepResponse, list[int]]] = []
        for i, tr in enumerate(tracks):
            for resp, idx in self.families:
                if resp is tr.response:
                    idx.append(i)
                    break
            else:
                self.families.append((tr.response, [i]))
        #: family number of each track
        self._family = np.empty(len(tracks), dtype=int)
        for k, (_, idx) in enumerate(self.families):
            self._family[idx] = k
        self._cache: list = []
        self.refresh()

    def refresh(self) -> None:
        """Rebuild the edge tables; call after commanding or forgetting."""
        self._cache = []
        for resp, idx in self.families:
            e, sg, own = self._edges(idx)
            W = np.zeros((e.size, len(self.tracks)))
            W[np.arange(e.size), own] = sg
            self._cache.append((resp, set(idx), e, sg, own, W))

    def _edges(self, idx: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        times, signs, owner = [], [], []
        for i in idx:
            for s, e in self.tracks[i].union():
                times.append(s)
                signs.append(1.0)
                owner.append(i)
                if math.isfinite(e):
                    times.append(e)
                    signs.append(-1.0)
                    owner.append(i)
        return np.array(times), np.array(signs), np.array(owner, dtype=int)

    def levels(self, t: np.ndarray) -> np.ndarray:
        """
        Linear normalised thrust responses ``y`` of every valve.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Times, s.

        Returns
        -------
        ndarray, shape (n, len(tracks))
        """
        t = np.asarray(t, dtype=float)
        y = np.zeros((t.size, len(self.tracks)))
        for resp, _, e, _, _, W in self._cache:
            if e.size:
                y += resp(t[:, None] - e[None, :]) @ W
        return y

    def crossings(self, t: np.ndarray, y: np.ndarray, min_slope: float = 0.01) -> np.ndarray:
        """
        Zero crossings of the clamped thrusts between consecutive sample times.

        A crossing is a kink of ``max(y, 0)``; those where ``|y'|`` is below
        ``min_slope`` (late ringing lobes) are too weak to matter and are skipped.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Increasing times, s, fine enough to see every crossing of interest.
        y : ndarray, shape (n, len(tracks))
            ``levels(t)``.
        min_slope : float
            1/s.

        Returns
        -------
        ndarray
            Crossing times, s.
        """
        # strict sign changes: y == 0 exactly is a valve at rest, whose kink is a node
        k, v = np.nonzero(y[:-1] * y[1:] < 0.0)
        if k.size == 0:
            return np.empty(0)
        lo, hi = t[k], t[k + 1]
        ylo, yhi = y[k, v], y[k + 1, v]
        keep = np.abs(yhi - ylo) >= min_slope * (hi - lo)
        if not keep.any():
            return np.empty(0)
        lo, hi, ylo, yhi, v = lo[keep], hi[keep], ylo[keep], yhi[keep], v[keep]
        # secant start, then safeguarded Newton (y is analytic between edges)
        x = lo - ylo * (hi - lo) / (yhi - ylo)
        # each crossing's valve picks its own edges of its family (zero weight elsewhere)
        picks = []
        for fam, (resp, _, e, sg, own, _) in enumerate(self._cache):
            sel = self._family[v] == fam
            if e.size and sel.any():
                picks.append((resp, sel, e, (own[None, :] == v[sel][:, None]) * sg[None, :]))
        for _ in range(4):
            fx = np.zeros(x.size)
            dfx = np.zeros(x.size)
            for resp, sel, e, mask in picks:
                f, df = resp.value_and_rate(x[sel][:, None] - e[None, :])
                fx[sel] = (f * mask).sum(axis=1)
                dfx[sel] = (df * mask).sum(axis=1)
            step = np.where(dfx != 0.0, fx / np.where(dfx != 0.0, dfx, 1.0), 0.0)
            x = np.minimum(np.maximum(x - step, lo), hi)
        return x
