# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Thruster valve model: valve command history to thrust (ICD section 3).

Each valve's command ``c(t)`` in {0, 1} is held between command messages. The delayed
command ``u(t)`` is 1 on the union of the intervals ``[t_on + on_delay,
t_off + off_delay)``; a pulse whose delayed end falls before its delayed start gives
no thrust. The normalised thrust ``y`` obeys

    y'' + 2 zeta omega_n y' + omega_n^2 y = omega_n^2 u(t),   y(0) = y'(0) = 0,

and the thrust is ``F_ss * max(y, 0)``.

The response is integrated *exactly*: on every piece of constant ``u`` the error
``e = y - u`` is a sum of two exponentials ``c1 exp(l1 tau) + c2 exp(l2 tau)`` (complex
conjugates when underdamped), so the thrust and its integrals over an IRU interval
follow in closed form, with switching instants anywhere inside the interval and the
clamp at zero handled by locating the zero crossings of ``y``. Nothing here depends on
the filter state, so it runs once per IRU interval, not once per Jacobian column.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from kew_estimator.core._jit import jit

#: Below these |e| and |e'|/omega_n a valve is taken to be at rest (y == u exactly).
_REST = 1e-12


@dataclass(frozen=True)
class ValveDynamics:
    """
    Second-order response of one valve family.

    Attributes
    ----------
    on_delay, off_delay : float
        Command-to-valve delays, s.
    natural_frequency : float
        omega_n, rad/s.
    damping : float
        zeta (> 0). Exactly critical damping is evaluated at ``zeta = 1 - 1e-6``,
        which changes the response by about 1e-6 of its amplitude.
    """

    on_delay: float
    off_delay: float
    natural_frequency: float
    damping: float

    def roots(self) -> tuple[complex, complex]:
        """Return the characteristic roots ``l1, l2`` (1/s) of the response."""
        return _roots(self.natural_frequency, self.damping)


def _roots(wn: float, z: float) -> tuple[complex, complex]:
    """Characteristic roots of the response (critical damping nudged, see above)."""
    if abs(z - 1.0) < 1e-6:
        z = 1.0 - 1e-6
    disc = cmath.sqrt(complex(z * z - 1.0, 0.0))
    return wn * (-z + disc), wn * (-z - disc)


@jit
def _periodic(phase: float, wd: float, tau_s: float) -> np.ndarray:
    """Return the times ``(pi/2 + k pi - phase) / wd`` (integer ``k``) in ``(0, tau_s)``."""
    k = math.ceil((phase - 0.5 * math.pi) / math.pi)
    out = np.empty(int(tau_s * wd / math.pi) + 2)     # they are pi / wd apart
    n = 0
    while True:
        tau = (0.5 * math.pi + k * math.pi - phase) / wd
        if tau >= tau_s:
            return out[:n]
        if tau > 0.0:
            if n == out.size:
                out = np.concatenate((out, np.empty(out.size)))
            out[n] = tau
            n += 1
        k += 1


@jit
def _coeffs(e0: float, v0: float, l1: complex, l2: complex) -> tuple[complex, complex]:
    """Return ``c1, c2`` with ``e(tau) = c1 exp(l1 tau) + c2 exp(l2 tau)``."""
    c1 = (v0 - l2 * e0) / (l1 - l2)
    return c1, e0 - c1


@jit
def _e(tau: float, c1: complex, c2: complex, l1: complex, l2: complex) -> float:
    return (c1 * cmath.exp(l1 * tau) + c2 * cmath.exp(l2 * tau)).real


@jit
def _prim(tau: float, c: complex, inv: complex, ex: complex) -> tuple[complex, complex]:
    """
    Antiderivatives of ``c exp(lam tau)`` and ``tau c exp(lam tau)``.

    ``inv = 1 / lam`` and ``ex = exp(lam tau)`` are given (shared by every piece of a
    segment: products instead of the three complex divisions per call).
    """
    ex = c * ex
    return ex * inv, ex * (tau * inv - inv * inv)


@jit
def _piece(a: float, b: float, u: float, c1: complex, c2: complex, inv1: complex,
           inv2: complex, ea1: complex, eb1: complex, ea2: complex,
           eb2: complex) -> tuple[float, float]:
    """
    Return the integrals of ``y`` and ``tau * y`` over ``[a, b]`` (no clamp).

    ``inv1, inv2`` are ``1 / l1, 1 / l2``; ``ea1 .. eb2`` are ``exp(l1 a), exp(l1 b),
    exp(l2 a), exp(l2 b)`` (shared by the pieces of a segment).
    """
    pa1, qa1 = _prim(a, c1, inv1, ea1)
    pb1, qb1 = _prim(b, c1, inv1, eb1)
    pa2, qa2 = _prim(a, c2, inv2, ea2)
    pb2, qb2 = _prim(b, c2, inv2, eb2)
    i0 = u * (b - a) + (pb1 - pa1 + pb2 - pa2).real
    i1 = u * 0.5 * (b * b - a * a) + (qb1 - qa1 + qb2 - qa2).real
    return i0, i1


@jit
def _lag_piece(a: float, b: float, u: float, c1: complex, c2: complex, l1: complex,
               l2: complex, inv_tau: float, ell: float, eb1: complex, eb2: complex) -> float:
    """
    Carry a first-order lag ``tau l' = y - l`` of ``y`` across ``[a, b]`` (no clamp).

    With ``y = u + c1 exp(l1 s) + c2 exp(l2 s)`` the lag at ``b`` is exact:
    ``l(b) = l(a) E + u (1 - E) + sum c (exp(lam b) - exp(lam a) E) / (tau lam + 1)``
    with ``E = exp(-(b - a) / tau)``; ``eb1, eb2`` are ``exp(l1 b), exp(l2 b)``.
    """
    h = b - a
    E = math.exp(-h * inv_tau)
    out = ell * E + u * (1.0 - E)
    for c, lam, ex in ((c1, l1, eb1), (c2, l2, eb2)):
        x = (lam + inv_tau) * h
        eb = c * ex
        if abs(x) < 1e-4:
            # (1 - exp(-x)) / x by its series: no cancellation near lam = -1/tau
            g = h * (1.0 - 0.5 * x + x * x / 6.0)
        else:
            g = (1.0 - cmath.exp(-x)) / (lam + inv_tau)
        out += (inv_tau * eb * g).real
    return out


@jit
def _zero_crossings(tau_s: float, u: float, c1: complex, c2: complex, l1: complex,
                    l2: complex, underdamped: bool) -> np.ndarray:
    """Zero crossings of ``y = u + e(tau)`` inside ``(0, tau_s)``, sorted."""
    if u == 0.0:
        if underdamped:
            # e = 2|c1| exp(Re(l1) tau) cos(Im(l1) tau + arg c1): zeros are periodic.
            if abs(c1) == 0.0:
                return np.empty(0)
            return _periodic(cmath.phase(c1), l1.imag, tau_s)
        # overdamped: c1 e^{l1 t} = -c2 e^{l2 t} has at most one root
        if c1.real == 0.0:
            return np.empty(0)
        ratio = -c2.real / c1.real
        if ratio <= 0.0:
            return np.empty(0)
        tau = math.log(ratio) / (l1.real - l2.real)
        if 0.0 < tau < tau_s:
            return np.full(1, tau)
        return np.empty(0)
    # u == 1: |e| <= |c1| + |c2| for tau >= 0, so y > 0 unless that bound reaches 1
    if abs(c1) + abs(c2) < 1.0:
        return np.empty(0)
    # y is monotonic between the extrema of e, which are known in closed form: check
    # the sign at the ends and at every extremum, find the crossing where it changes
    ext = _extrema(tau_s, c1, c2, l1, l2, underdamped)
    m = ext.size + 2
    pts = np.empty(m)
    pts[0] = 0.0
    pts[1:m - 1] = ext
    pts[m - 1] = tau_s
    vals = np.empty(m)
    for j in range(m):
        vals[j] = u + _e(pts[j], c1, c2, l1, l2)
    out = np.empty(m - 1)
    n = 0
    for j in range(m - 1):
        lo, ylo, hi, yhi = pts[j], vals[j], pts[j + 1], vals[j + 1]
        if (ylo > 0.0) == (yhi > 0.0):
            continue
        # y is monotonic in between: an end where it is at rest level (a valve opening
        # from rest starts at y = 0) is the crossing, to within ~1e-9 s
        if abs(ylo) < _REST:
            out[n] = lo
        elif abs(yhi) < _REST:
            out[n] = hi
        else:
            out[n] = _crossing(lo, hi, ylo > 0.0, u, c1, c2, l1, l2)
        n += 1
    return out[:n]


@jit
def _crossing(lo: float, hi: float, pos_lo: bool, u: float, c1: complex, c2: complex,
              l1: complex, l2: complex) -> float:
    """
    Return the zero of ``y = u + e(tau)`` in ``(lo, hi)``, where ``y`` is monotonic.

    Newton steps (``e'`` costs nothing more than ``e``) kept inside the bracket, which
    each evaluation narrows, and a bisection step wherever Newton would leave it: to
    1e-15 s, in a handful of evaluations where bisection alone needs ~45.
    """
    t = 0.5 * (lo + hi)
    for _ in range(100):
        ex1, ex2 = cmath.exp(l1 * t), cmath.exp(l2 * t)
        y = u + (c1 * ex1 + c2 * ex2).real
        if (y > 0.0) == pos_lo:
            lo = t
        else:
            hi = t
        if hi - lo < 1e-15 or y == 0.0:
            break
        dy = (c1 * l1 * ex1 + c2 * l2 * ex2).real
        nt = t - y / dy if dy != 0.0 else 0.5 * (lo + hi)
        if not lo < nt < hi:
            nt = 0.5 * (lo + hi)
        if abs(nt - t) < 1e-15:
            return nt
        t = nt
    return t


@jit
def _extrema(tau_s: float, c1: complex, c2: complex, l1: complex, l2: complex,
             underdamped: bool) -> np.ndarray:
    """Return the times in ``(0, tau_s)`` where ``e'(tau) = 0``, sorted."""
    if underdamped:
        # e' = 2|c1 l1| exp(Re(l1) tau) cos(Im(l1) tau + arg(c1 l1))
        g = c1 * l1
        if abs(g) == 0.0:
            return np.empty(0)
        return _periodic(cmath.phase(g), l1.imag, tau_s)
    g1, g2 = (c1 * l1).real, (c2 * l2).real
    if g1 == 0.0 or -g2 / g1 <= 0.0:
        return np.empty(0)
    tau = math.log(-g2 / g1) / (l1.real - l2.real)
    if 0.0 < tau < tau_s:
        return np.full(1, tau)
    return np.empty(0)


def segment_response(y0: float, v0: float, u: float, tau_s: float,
                     dyn: ValveDynamics) -> tuple[float, float, float, float]:
    """
    Exact response of one valve over a piece of constant delayed command.

    Parameters
    ----------
    y0, v0 : float
        Normalised thrust and its rate (1/s) at the start of the piece.
    u : float
        Delayed command on the piece, 0.0 or 1.0.
    tau_s : float
        Duration of the piece, s (>= 0).
    dyn : ValveDynamics
        The valve family's response.

    Returns
    -------
    y1, v1 : float
        State at the end of the piece.
    i0 : float
        Integral of ``max(y, 0)`` over the piece, s.
    i1 : float
        Integral of ``tau * max(y, 0)`` over the piece (tau from its start), s^2.
    """
    l1, l2 = dyn.roots()
    return _segment(y0, v0, u, tau_s, dyn.natural_frequency, l1, l2)


@jit
def _segment(y0: float, v0: float, u: float, tau_s: float, wn: float, l1: complex,
             l2: complex) -> tuple[float, float, float, float]:
    """:func:`segment_response` with the characteristic roots given."""
    y1, v1, i0, i1, _ = _segment_lag(y0, v0, u, tau_s, wn, l1, l2, 0.0, 0.0)
    return y1, v1, i0, i1


@jit
def _segment_lag(y0: float, v0: float, u: float, tau_s: float, wn: float, l1: complex,
                 l2: complex, inv_tau: float, ell: float
                 ) -> tuple[float, float, float, float, float]:
    """
    :func:`_segment`, also carrying a first-order lag of ``max(y, 0)``.

    ``inv_tau`` is the lag's 1/time constant (0: no lag carried, ``ell`` returned as
    given); ``ell`` the lag's value at the start. Returns ``y1, v1, i0, i1, ell1``.
    """
    if tau_s <= 0.0:
        return y0, v0, 0.0, 0.0, ell
    e0 = y0 - u
    if abs(e0) < _REST and abs(v0) < _REST * wn:
        if inv_tau > 0.0:
            ell = u + (ell - u) * math.exp(-tau_s * inv_tau)
        return u, 0.0, u * tau_s, 0.5 * u * tau_s * tau_s, ell
    underdamped = l1.imag != 0.0
    c1, c2 = _coeffs(e0, v0, l1, l2)
    inv1, inv2 = 1.0 / l1, 1.0 / l2
    zc = _zero_crossings(tau_s, u, c1, c2, l1, l2, underdamped)
    # the pieces between crossings; exp(l tau) at each cut is computed once, for the
    # pieces on both sides of it
    i0 = 0.0
    i1 = 0.0
    a = 0.0
    ea1 = ea2 = complex(1.0, 0.0)          # exp(l 0)
    nz = len(zc)
    for j in range(nz + 1):
        b = zc[j] if j < nz else tau_s
        eb1, eb2 = cmath.exp(l1 * b), cmath.exp(l2 * b)
        if b > a:
            mid = 0.5 * (a + b)
            if u + _e(mid, c1, c2, l1, l2) > 0.0:
                p0, p1 = _piece(a, b, u, c1, c2, inv1, inv2, ea1, eb1, ea2, eb2)
                i0 += p0
                i1 += p1
                if inv_tau > 0.0:
                    ell = _lag_piece(a, b, u, c1, c2, l1, l2, inv_tau, ell, eb1, eb2)
            elif inv_tau > 0.0:
                ell *= math.exp(-(b - a) * inv_tau)
        a, ea1, ea2 = b, eb1, eb2
    # the end state, from exp(l tau_s)
    e1 = (c1 * ea1 + c2 * ea2).real
    v1 = (c1 * l1 * ea1 + c2 * l2 * ea2).real
    if abs(e1) < _REST and abs(v1) < _REST * wn:
        e1, v1 = 0.0, 0.0
    return u + e1, v1, i0, i1, ell


class BankArrays(NamedTuple):
    """
    The arrays of a :class:`ValveBank`, as the compiled steps take them.

    Attributes
    ----------
    y, v : ndarray, shape (nv,)
        Normalised thrust response and its rate.
    starts, ends : ndarray, shape (nv, room)
        Delayed pulses ``[start, end)`` per valve, in start order (end inf while open).
    pulses : ndarray of int64, shape (nv,)
        Pulses held per valve.
    wn, l1, l2 : ndarray, shape (nv,)
        Natural frequency and characteristic roots (complex) of each valve's response.
    out : ndarray, shape (5, nv)
        What :func:`advance_bank` gives per valve (see there).
    ell : ndarray, shape (nv,)
        First-order lag of each valve's normalised thrust.
    command : ndarray of bool, shape (nv,)
        Each valve's current command (open).
    on, off : ndarray, shape (nv,)
        Command-to-valve delays, s.
    time : ndarray, shape (1,)
        The bank's time, s (NaN before the first advance).
    """

    y: np.ndarray
    v: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    pulses: np.ndarray
    wn: np.ndarray
    l1: np.ndarray
    l2: np.ndarray
    out: np.ndarray
    ell: np.ndarray
    command: np.ndarray
    on: np.ndarray
    off: np.ndarray
    time: np.ndarray


@jit
def advance_bank(bank: BankArrays, t0: float, t1: float, tau: float) -> None:
    """
    Integrate every valve of a bank from ``t0`` to ``t1`` (in place).

    ``bank.out[0..4, i]``: integral of ``max(y, 0)`` (s), integral of ``(t1 - s) max(y, 0)``
    (s^2), ``max(y, 0)`` at ``t0`` and at ``t1``, and the integral of the first-order
    lag ``tau l' = max(y, 0) - l`` (s; equal to row 0 when ``tau`` is 0) of valve ``i``.
    ``bank.ell`` holds the lag states. Pulses that ended by ``t1`` are dropped. Pulses are in
    start order with non-decreasing ends, so one sweep unites overlapping ones.
    """
    y, v, starts, ends, count = bank.y, bank.v, bank.starts, bank.ends, bank.pulses
    wn, l1, l2, out, ell = bank.wn, bank.l1, bank.l2, bank.out, bank.ell
    inv_tau = 1.0 / tau if tau > 0.0 else 0.0
    span = t1 - t0
    decay = math.exp(-span * inv_tau) if tau > 0.0 else 1.0
    for i in range(y.size):
        out[2, i] = max(y[i], 0.0)
        ell0 = ell[i]
        j0 = 0.0
        j1 = 0.0
        n = count[i]
        if v[i] == 0.0 and y[i] == 0.0 and (n == 0 or starts[i, 0] >= t1):
            out[0, i], out[1, i], out[3, i] = 0.0, 0.0, 0.0
            ell[i] = ell0 * decay
            out[4, i] = tau * (ell0 - ell[i])
            continue
        if v[i] == 0.0 and y[i] == 1.0 and n == 1 and starts[i, 0] <= t0 and ends[i, 0] >= t1:
            out[0, i], out[1, i], out[3, i] = span, 0.5 * span * span, 1.0
            ell[i] = 1.0 - (1.0 - ell0) * decay
            out[4, i] = span - tau * (ell[i] - ell0)
            continue
        yy, vv, t, lg = y[i], v[i], t0, ell0
        for k in range(n):
            # closed until the next pulse starts, then open until it ends
            s, e = starts[i, k], ends[i, k]
            if e <= t:
                continue
            if s >= t1:
                break
            if s > t:
                yy, vv, i0, i1, lg = _segment_lag(yy, vv, 0.0, s - t, wn[i], l1[i], l2[i],
                                                  inv_tau, lg)
                j0 += i0
                j1 += (t1 - t) * i0 - i1
                t = s
            end = e if e < t1 else t1
            if end > t:
                yy, vv, i0, i1, lg = _segment_lag(yy, vv, 1.0, end - t, wn[i], l1[i], l2[i],
                                                  inv_tau, lg)
                j0 += i0
                j1 += (t1 - t) * i0 - i1
                t = end
            if t >= t1:
                break
        if t < t1:
            yy, vv, i0, i1, lg = _segment_lag(yy, vv, 0.0, t1 - t, wn[i], l1[i], l2[i],
                                              inv_tau, lg)
            j0 += i0
            j1 += (t1 - t) * i0 - i1
        y[i], v[i], ell[i] = yy, vv, lg
        out[0, i], out[1, i], out[3, i] = j0, j1, max(yy, 0.0)
        # integral of the lag: int l = int y - tau (l(t1) - l(t0)), exactly
        out[4, i] = j0 - tau * (lg - ell0)
        # pulses that ended before t1 can no longer matter
        drop = 0
        while drop < n and ends[i, drop] <= t1:
            drop += 1
        if drop:
            for k in range(n - drop):
                starts[i, k] = starts[i, k + drop]
                ends[i, k] = ends[i, k + drop]
            count[i] = n - drop


@jit
def set_command(bank: BankArrays, i: int, t: float, is_open: bool) -> bool:
    """
    Apply a command of valve ``i`` at driver time ``t`` (s) to its delayed pulses.

    An open starts a pulse ``[t + on, inf)``; a close ends the last one at ``t + off``,
    or removes it when that falls before its start (no thrust at all). A command equal
    to the current one changes nothing.

    Returns
    -------
    bool
        False, with nothing changed, when an open finds no room for another pulse
        (the caller grows the arrays and applies it again).
    """
    command, starts, ends, count = bank.command, bank.starts, bank.ends, bank.pulses
    if is_open == command[i]:
        return True
    n = count[i]
    if is_open:
        if n == starts.shape[1]:
            return False
        starts[i, n] = t + bank.on[i]
        ends[i, n] = np.inf
        count[i] = n + 1
    else:
        end = t + bank.off[i]
        if end <= starts[i, n - 1]:
            count[i] = n - 1
        else:
            ends[i, n - 1] = end
    command[i] = is_open
    return True


class ValveBank:
    """
    Valves integrated together: command histories, delayed pulses and response states.

    Commands must be applied in time order; a command older than the time the bank has
    already been integrated to cannot change the past and is applied from the bank's
    current time on (the caller counts it as late). All valves share the bank's time.

    Parameters
    ----------
    dyns : sequence of ValveDynamics
        Each valve's family delays and response.
    lag_time_constant : float
        Time constant (s) of a first-order lag of each valve's thrust, as an IRU with a
        first-order lag sees it; its integral over each span is row 4 of
        :meth:`advance`. 0 (default): no lag, row 4 equals row 0.
    """

    def __init__(self, dyns: list[ValveDynamics], lag_time_constant: float = 0.0) -> None:
        self.dyns = list(dyns)
        self.lag_time_constant = float(lag_time_constant)
        nv = len(self.dyns)
        roots = [d.roots() for d in self.dyns]
        self._wn = np.array([d.natural_frequency for d in self.dyns])
        self._l1 = np.array([r[0] for r in roots], dtype=np.complex128)
        self._l2 = np.array([r[1] for r in roots], dtype=np.complex128)
        self._on = np.array([d.on_delay for d in self.dyns], dtype=np.float64)
        self._off = np.array([d.off_delay for d in self.dyns], dtype=np.float64)
        #: each valve's current command (open), as the compiled kernels keep it
        self.command = np.zeros(nv, dtype=np.bool_)
        self.y = np.zeros(nv)
        self.v = np.zeros(nv)
        #: the bank's time in a one-element array (NaN before the first advance), so that
        #: compiled event loops advance it in place
        self.time = np.full(1, np.nan)
        # delayed pulses [start, end) per valve in start order; end inf while open
        self._starts = np.zeros((nv, 8))
        self._ends = np.zeros((nv, 8))
        self._count = np.zeros(nv, dtype=np.int64)
        self._out = np.zeros((5, nv))
        #: first-order lag of each valve's normalised thrust (see ``lag_time_constant``)
        self.ell = np.zeros(nv)

    @property
    def t(self) -> Optional[float]:
        """Time the bank has been integrated to, s (None before the first advance)."""
        t = float(self.time[0])
        return None if t != t else t

    @t.setter
    def t(self, value: Optional[float]) -> None:
        self.time[0] = np.nan if value is None else value

    def set_command(self, i: int, t: float, is_open: bool) -> None:
        """
        Apply a command to valve ``i`` taking effect at the driver at time ``t`` (s).

        Parameters
        ----------
        i : int
            Valve index.
        t : float
            Command time, s.
        is_open : bool
            True to open, False to close.
        """
        if not set_command(self.arrays, i, t, is_open):
            self.grow()
            set_command(self.arrays, i, t, is_open)

    def grow(self) -> None:
        """Double the room for delayed pulses per valve (the arrays are replaced)."""
        nv, n = self._starts.shape
        for name in ('_starts', '_ends'):
            grown = np.zeros((nv, 2 * n))
            grown[:, :n] = getattr(self, name)
            setattr(self, name, grown)

    @property
    def arrays(self) -> BankArrays:
        """
        The bank's arrays for compiled callers (changed in place by them).

        Fetch again after :meth:`grow`: the pulse arrays grow by replacement.
        """
        return BankArrays(self.y, self.v, self._starts, self._ends, self._count, self._wn,
                          self._l1, self._l2, self._out, self.ell, self.command, self._on,
                          self._off, self.time)

    def delayed_command(self, i: int, t: float) -> float:
        """Return ``u(t)`` of valve ``i``, the delayed command (union of its pulses)."""
        for k in range(int(self._count[i])):
            if self._starts[i, k] <= t < self._ends[i, k]:
                return 1.0
        return 0.0

    def advance(self, t1: float) -> np.ndarray:
        """
        Integrate every valve from the bank's time to ``t1``.

        Parameters
        ----------
        t1 : float
            New time, s.

        Returns
        -------
        ndarray, shape (5, n_valves)
            Per valve: integral of ``max(y, 0)`` over the span (s; multiply by F_ss for
            N s), integral of ``(t1 - s) max(y, 0) ds`` (s^2), ``max(y, 0)`` at the
            start and at the end of the span, and the integral of its first-order lag
            (s; row 0 again without a lag). Reused by the next call: copy to keep.
        """
        if self.t is None:
            self.t = t1
        t0 = self.t
        out = self._out
        if t1 <= t0:
            out[0:2] = 0.0
            out[4] = 0.0
            out[2] = out[3] = np.maximum(self.y, 0.0)
            return out
        advance_bank(self.arrays, t0, t1, self.lag_time_constant)
        self.t = t1
        return out


class Valve:
    """
    One valve: a :class:`ValveBank` of one.

    Parameters
    ----------
    dyn : ValveDynamics
        The valve family's delays and response.
    """

    def __init__(self, dyn: ValveDynamics) -> None:
        self.dyn = dyn
        self.bank = ValveBank([dyn])

    @property
    def t(self) -> Optional[float]:
        """Time the valve has been integrated to, s (None before the first advance)."""
        return self.bank.t

    @t.setter
    def t(self, value: Optional[float]) -> None:
        self.bank.t = value

    @property
    def y(self) -> float:
        """Normalised thrust (unclamped)."""
        return float(self.bank.y[0])

    def set_command(self, t: float, is_open: bool) -> None:
        """Apply a command taking effect at the valve driver at time ``t`` (s)."""
        self.bank.set_command(0, t, is_open)

    def delayed_command(self, t: float) -> float:
        """Return ``u(t)``, the delayed command (union of the pulses) at ``t``."""
        return self.bank.delayed_command(0, t)

    def advance(self, t1: float) -> tuple[float, float, float, float]:
        """
        Integrate the response from the valve's time to ``t1``.

        Returns
        -------
        j0, j1, y0, y1 : float
            As :meth:`ValveBank.advance` for this valve.
        """
        out = self.bank.advance(t1)
        return float(out[0, 0]), float(out[1, 0]), float(out[2, 0]), float(out[3, 0])
