# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Closed-loop hover flight of the validation simulator.

``simulate(params, SimOptions(...))`` flies the vehicle from ``initial.rates`` and
``initial.attitude`` for ``duration`` seconds with its own 6-DOF model (``vehicle``),
valve model (``thrusters``), hover controller (``control``) and IRU model (``iru``),
none of which shares code with the estimator. Time runs in 10-ms command frames; in
each frame the controller commands the valves from the true state at the frame start,
the exact thrust histories are evaluated on integration nodes (a uniform step plus
every valve switching instant, every zero crossing of a clamped thrust and every IRU
interval boundary), and the rotational state is integrated by RK4 over those nodes.

Clock: simulation time 0 is the start of the first IRU interval, where the rates are
``initial.rates``; all valves are closed and at rest there (as the estimator assumes
for a valve never commanded). IRU sample k (k = 1..N, N = floor(duration / T)) is
stamped ``t_k = k T + delay`` so that in the pure-delay model its interval is exactly
``[(k - 1) T, k T]``. ACS commands are stamped at ``0, 10 ms, ...``, divert commands at
``0, 50 ms, ...`` (plus the pulse-end commands of PWM). Stamps are integer nanoseconds
from ``start_time_ns`` (absolute, epoch based).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np

from kew_estimator.core.params import ACS_NAMES, DIVERT_NAMES, G0, Params
from kew_estimator.sim import iru as iru_model
from kew_estimator.sim.control import ControlOptions, HoverController, tilt_cosine
from kew_estimator.sim.iru import VibrationMode
from kew_estimator.sim.thrusters import StepResponse, ValveBank, ValveTrack
from kew_estimator.sim.vehicle import (euler_to_quat, force_moment_matrices,
                                       integrate_rotation, quat_to_euler, quat_to_matrix)

#: ICD state names of the parameters, in the truth file's order.
TRUTH_STATES = ('x_cg', 'y_cg', 'z_cg', 'dtheta1', 'dphi1', 'dpsi2', 'dphi2', 'dtheta3',
                'dphi3', 'dpsi4', 'dphi4')
CASES = ('exact', '1', '2', '3')
_NS = 1_000_000_000


class SimError(ValueError):
    """Simulation options were refused; the message names the option."""


@dataclass(frozen=True)
class Truth:
    """
    True c.g. offset, misalignments (ICD state names) and thrust-level factors.

    Attributes
    ----------
    x_cg, y_cg, z_cg : float
        m, body axes, from the nominal c.g.
    dtheta1, dphi1, dpsi2, dphi2, dtheta3, dphi3, dpsi4, dphi4 : float
        rad.
    thrust_factors : tuple of 8 float
        True thrust / nominal ``F_ss`` of acs1..acs4, dvt1..dvt4.
    """

    x_cg: float = 0.005
    y_cg: float = 0.003
    z_cg: float = 0.0
    dtheta1: float = 0.01
    dphi1: float = 0.01
    dpsi2: float = 0.0
    dphi2: float = 0.0
    dtheta3: float = 0.0
    dphi3: float = 0.0
    dpsi4: float = 0.0
    dphi4: float = 0.0
    thrust_factors: tuple[float, ...] = (1.0,) * 8

    @classmethod
    def seed_case(cls, params: Params) -> 'Truth':
        """Return the seed paper's truth, with z_cg from the parameter file."""
        return cls(z_cg=params.vehicle.z_cg)

    def with_values(self, values: dict[str, float]) -> 'Truth':
        """
        Return a copy with some ICD states replaced.

        Parameters
        ----------
        values : dict
            State name (``x_cg`` ... ``dphi4``) to value.

        Raises
        ------
        SimError
            For an unknown name.
        """
        for k in values:
            if k not in TRUTH_STATES:
                raise SimError(f'truth: unknown state {k!r} (expected one of '
                               f'{", ".join(TRUTH_STATES)})')
        return replace(self, **{k: float(v) for k, v in values.items()})

    def states(self) -> dict[str, float]:
        """Return the ICD states as a name-to-value mapping."""
        return {k: float(getattr(self, k)) for k in TRUTH_STATES}


@dataclass(frozen=True)
class SimOptions:
    """
    Everything that defines one simulated flight besides the parameter file.

    Attributes
    ----------
    case : str
        Label recorded in the truth file (``exact``, ``1``, ``2``, ``3`` or ``custom``).
    duration : float
        Flight length, s (N = floor(duration / T) IRU samples).
    seed : int
        Seeds every random effect (independent streams per effect).
    step : float
        Integration step, s (split further at switching instants).
    iru_lag : str
        ``delay`` (pure delay of ``iru.delay``) or ``first_order`` (time constant
        ``iru.delay``).
    noise : bool
        Add white noise per sample.
    gyro_noise, accel_noise : float or None
        1-sigma per sample, rad/s and m/s^2; None takes ``iru.gyro_noise`` /
        ``iru.accel_noise``.
    quantise : bool
        Quantise the accumulated counts.
    gyro_quantum, accel_quantum : float
        Delta-theta (rad) and delta-v (m/s) count weights.
    vibration : bool
        Add structural vibration.
    vibration_modes : tuple of VibrationMode or None
        None takes ``iru.default_vibration(params)``.
    divert_jitter, acs_jitter : float
        Half-width of the uniform random timing error added to each valve edge, s.
    thrust_error : float
        Half-width of uniform random thrust-level errors (fraction), applied on top of
        ``Truth.thrust_factors``.
    latency : float
        Largest uniform random delivery latency added to the bag log time, s.
    covariance : str
        Imu covariances: ``auto`` (diagonal when noise or quantisation is on, else
        zeros), ``diagonal`` or ``zero``.
    start_time_ns : int
        Absolute stamp of simulation time 0, ns.
    control : ControlOptions
        Hover controller settings.
    history_rate : float
        Sample rate of the stored truth histories, Hz.
    """

    case: str = 'custom'
    duration: float = 10.0
    seed: int = 0
    step: float = 2.0e-4
    iru_lag: str = 'first_order'
    noise: bool = False
    gyro_noise: Optional[float] = None
    accel_noise: Optional[float] = None
    quantise: bool = False
    gyro_quantum: float = 2.0e-6
    accel_quantum: float = 1.0e-4
    vibration: bool = False
    vibration_modes: Optional[tuple[VibrationMode, ...]] = None
    divert_jitter: float = 0.0
    acs_jitter: float = 0.0
    thrust_error: float = 0.0
    latency: float = 0.0
    covariance: str = 'auto'
    start_time_ns: int = 1_765_000_000 * _NS
    control: ControlOptions = field(default_factory=ControlOptions)
    history_rate: float = 500.0

    @classmethod
    def for_case(cls, case: str, **overrides) -> 'SimOptions':
        """
        Options of one of the seed's cases or the exact-model case.

        Parameters
        ----------
        case : str
            ``exact``: pure-delay IRU, no noise, quantisation or vibration; ``1``:
            first-order IRU lag only; ``2``: lag and quantisation; ``3``: lag,
            quantisation, noise and vibration.
        **overrides
            Any other SimOptions field.

        Returns
        -------
        SimOptions
        """
        presets = {
            'exact': dict(iru_lag='delay'),
            '1': dict(iru_lag='first_order'),
            '2': dict(iru_lag='first_order', quantise=True),
            '3': dict(iru_lag='first_order', quantise=True, noise=True, vibration=True),
        }
        if case not in presets:
            raise SimError(f'case: expected one of {", ".join(CASES)}, got {case!r}')
        kw = dict(presets[case], case=case)
        kw.update(overrides)
        return cls(**kw)

    def validate(self) -> None:
        """Refuse impossible options with a message naming the option."""
        if not self.duration > 0.0 or not math.isfinite(self.duration):
            raise SimError(f'duration: must be > 0 s, got {self.duration!r}')
        if not 1e-6 <= self.step <= 1e-3:
            raise SimError(f'step: must be within [1e-6, 1e-3] s, got {self.step!r}')
        if self.iru_lag not in ('delay', 'first_order'):
            raise SimError(f"iru_lag: expected 'delay' or 'first_order', got {self.iru_lag!r}")
        if self.covariance not in ('auto', 'diagonal', 'zero'):
            raise SimError(f"covariance: expected 'auto', 'diagonal' or 'zero', "
                           f'got {self.covariance!r}')
        for name in ('divert_jitter', 'acs_jitter', 'thrust_error', 'latency', 'gyro_quantum',
                     'accel_quantum'):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise SimError(f'{name}: must be >= 0, got {v!r}')
        for name in ('gyro_noise', 'accel_noise'):
            v = getattr(self, name)
            if v is not None and not (v >= 0.0 and math.isfinite(v)):
                raise SimError(f'{name}: must be >= 0, got {v!r}')
        if self.thrust_error >= 1.0:
            raise SimError(f'thrust_error: must be below 1, got {self.thrust_error!r}')
        if not self.history_rate > 0.0:
            raise SimError(f'history_rate: must be > 0 Hz, got {self.history_rate!r}')

    def to_dict(self) -> dict:
        """Return the options as plain JSON-able values."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == 'control':
                v = asdict(v)
            elif f.name == 'vibration_modes' and v is not None:
                v = [asdict(m) for m in v]
            out[f.name] = v
        return out


class IruRecord(NamedTuple):
    """One ``/kew/iru`` message: stamps in ns, rate rad/s, accel m/s^2, variances."""

    stamp_ns: int
    log_ns: int
    rate: tuple[float, float, float]
    accel: tuple[float, float, float]
    gyro_var: tuple[float, float, float]
    accel_var: tuple[float, float, float]


class CommandRecord(NamedTuple):
    """One ``/kew/valve_cmd`` message: stamps in ns, valve names and 1.0/0.0."""

    stamp_ns: int
    log_ns: int
    names: tuple[str, ...]
    positions: tuple[float, ...]


@dataclass
class SimResult:
    """
    A simulated flight.

    Attributes
    ----------
    params : Params
    options : SimOptions
    truth : Truth
        The truth actually flown (thrust factors include ``thrust_error`` draws).
    iru : list of IruRecord
        In stamp order.
    commands : list of CommandRecord
        In stamp order.
    t : ndarray, shape (n,)
        Integration node times, s from simulation start.
    rates : ndarray, shape (n, 3)
        True body rates, rad/s.
    quat : ndarray, shape (n, 4)
        True attitude quaternion (body to inertial).
    position, velocity : ndarray, shape (n, 3)
        Inertial, z down, m and m/s.
    mass : ndarray, shape (n,)
        kg.
    inertia : ndarray, shape (n, 3)
        kg m^2.
    thrust : ndarray, shape (n, 8)
        acs1..acs4, dvt1..dvt4, N.
    iru_true : dict of ndarray
        ``t`` (sample stamps, s from start), ``rate`` and ``accel`` (N, 3): the IRU
        outputs before noise and quantisation (with lag and vibration).
    bag, truth_file : Path or None
        Where :func:`~kew_estimator.sim.api.simulate_flight` wrote the bag and its
        ``.truth.json``, if it did.
    """

    params: Params
    options: SimOptions
    truth: Truth
    iru: list
    commands: list
    t: np.ndarray
    rates: np.ndarray
    quat: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    thrust: np.ndarray
    iru_true: dict
    bag: Optional[Path] = None
    truth_file: Optional[Path] = None

    @property
    def start_time_ns(self) -> int:
        """Absolute stamp of simulation time 0, ns."""
        return self.options.start_time_ns

    @property
    def attitude(self) -> np.ndarray:
        """3-2-1 Euler angles phi, theta, psi at the nodes, rad, shape (n, 3)."""
        return quat_to_euler(self.quat)

    @property
    def final_mass(self) -> float:
        """Mass at the end of the simulation, kg."""
        return float(self.mass[-1])

    def divert_duty(self, thruster: int = 1) -> float:
        """Fraction of the flight the given divert valve was commanded open."""
        name = f'dvt{thruster}'
        state, t_prev, on = 0.0, 0, 0
        end = int(round(self.options.duration * _NS))
        for c in self.commands:
            if name in c.names:
                t = c.stamp_ns - self.start_time_ns
                on += (min(t, end) - min(t_prev, end)) * (state >= 0.5)
                state, t_prev = c.positions[c.names.index(name)], t
        on += (end - min(t_prev, end)) * (state >= 0.5)
        return on / end

    def history(self, rate: Optional[float] = None) -> dict[str, np.ndarray]:
        """
        Truth time histories resampled on a uniform grid (linear interpolation).

        Parameters
        ----------
        rate : float, optional
            Hz; ``options.history_rate`` by default.

        Returns
        -------
        dict of ndarray
            ``t`` (s from start), ``stamp`` (absolute s), ``rates``, ``attitude``,
            ``position``, ``velocity``, ``mass``, ``inertia``, ``thrust``.
        """
        rate = rate or self.options.history_rate
        tt = np.arange(0.0, self.t[-1] + 0.5 / rate, 1.0 / rate)
        tt = tt[tt <= self.t[-1] + 1e-12]

        def col(a: np.ndarray) -> np.ndarray:
            if a.ndim == 1:
                return np.interp(tt, self.t, a)
            return np.stack([np.interp(tt, self.t, a[:, i]) for i in range(a.shape[1])], 1)
        return {
            't': tt,
            'stamp': self.start_time_ns / _NS + tt,
            'rates': col(self.rates),
            'attitude': quat_to_euler(col(self.quat)),
            'position': col(self.position),
            'velocity': col(self.velocity),
            'mass': col(self.mass),
            'inertia': col(self.inertia),
            'thrust': col(self.thrust),
        }


class _Streams(NamedTuple):
    """Independent random streams, one per effect, all spawned from ``options.seed``."""

    thrust: np.random.Generator
    jitter: np.random.Generator
    dither: np.random.Generator
    noise: np.random.Generator
    quant: np.random.Generator
    latency: np.random.Generator


class _Plant(NamedTuple):
    """
    What stays fixed over one flight: the clock (integer ns) and the vehicle's maps.

    Attributes
    ----------
    T_ns, d_ns, h_ns : int
        IRU period, IRU delay and integration step.
    frame_ns, div_ns : int
        ACS command frame and divert command period.
    n_samples : int
        IRU samples of the flight.
    end_ns, cmd_end_ns : int
        End of the integration (the last IRU stamp) and of the commands.
    bounds_ns : ndarray of int64, shape (n_samples + 1,)
        IRU interval boundaries (shifted by the delay for the first-order lag).
    A_F, A_M : ndarray, shape (3, 8)
        Body force and moment per N of thrust, acs1..acs4, dvt1..dvt4.
    f_ss : ndarray, shape (8,)
        True steady-state thrusts, N.
    mdot_per_n : ndarray, shape (8,)
        Mass flow per N of thrust, kg/s/N.
    K, I0 : ndarray, shape (3,)
        Inertia slope (m^2) and initial principal inertia (kg m^2).
    m0 : float
        Initial mass, kg.
    g_vec : ndarray, shape (3,)
        Gravity, inertial (z down), m/s^2.
    """

    T_ns: int
    d_ns: int
    h_ns: int
    frame_ns: int
    div_ns: int
    n_samples: int
    end_ns: int
    cmd_end_ns: int
    bounds_ns: np.ndarray
    A_F: np.ndarray
    A_M: np.ndarray
    f_ss: np.ndarray
    mdot_per_n: np.ndarray
    K: np.ndarray
    I0: np.ndarray
    m0: float
    g_vec: np.ndarray


class _State(NamedTuple):
    """True state at a frame boundary: rates, attitude, position, velocity, mass."""

    w: np.ndarray
    q: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    m: float


class _Segment(NamedTuple):
    """
    One frame integrated: values at its nodes and, ``*_mid``, at their mid-points.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Node times, s.
    w, wd : ndarray, shape (n, 3)
        Body rates and their derivatives.
    q : ndarray, shape (n, 4)
        Attitude quaternions.
    pos, vel : ndarray, shape (n, 3)
        Inertial position and velocity.
    mass : ndarray, shape (n,)
        kg.
    thrust : ndarray, shape (n, 8)
        N.
    thrust_mid : ndarray, shape (n - 1, 8)
        N, at the mid-points.
    mass_mid : ndarray, shape (n - 1,)
        kg, at the mid-points.
    """

    t: np.ndarray
    w: np.ndarray
    wd: np.ndarray
    q: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    mass: np.ndarray
    thrust: np.ndarray
    thrust_mid: np.ndarray
    mass_mid: np.ndarray

    def end(self) -> _State:
        """Return the state at the frame's last node (the next frame's start)."""
        return _State(self.w[-1], self.q[-1], self.pos[-1], self.vel[-1],
                      float(self.mass[-1]))

    def after_start(self) -> _Segment:
        """Return the segment without its first node, the previous frame's last."""
        return self._replace(t=self.t[1:], w=self.w[1:], wd=self.wd[1:], q=self.q[1:],
                             pos=self.pos[1:], vel=self.vel[1:], mass=self.mass[1:],
                             thrust=self.thrust[1:])


#: a valve command as the simulator keeps it: (ns from start, names, positions)
_Command = tuple[int, tuple[str, ...], tuple[float, ...]]


def _merge_nodes(t: np.ndarray) -> np.ndarray:
    """Sort node times and drop near-duplicates (closer than 1 ns)."""
    t = np.sort(t)
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    return t[keep]


def _with_midpoints(nodes: np.ndarray) -> np.ndarray:
    """Return the nodes with their mid-points in between, shape (2 n - 1,)."""
    mids = 0.5 * (nodes[1:] + nodes[:-1])
    dense = np.empty(2 * nodes.size - 1)
    dense[0::2], dense[1::2] = nodes, mids
    return dense


def _jitter(rng: np.random.Generator, width: float) -> float:
    """Draw one valve-edge timing error, uniform in ``[-width, width]`` s (0 for none)."""
    return float(rng.uniform(-width, width)) if width > 0.0 else 0.0


def simulate(params: Params, options: Optional[SimOptions] = None,
             truth: Optional[Truth] = None) -> SimResult:
    """
    Fly one closed-loop hover and produce IRU samples and valve commands.

    Parameters
    ----------
    params : Params
        Vehicle, thrusters, IRU and initial state (``kew_estimator.core.params``).
    options : SimOptions, optional
        Defaults to ``SimOptions()`` (10 s, first-order lag, no noise).
    truth : Truth, optional
        Defaults to ``Truth.seed_case(params)``.

    Returns
    -------
    SimResult

    Raises
    ------
    SimError
        For refused options.
    """
    opt = options or SimOptions()
    opt.validate()
    truth = truth or Truth.seed_case(params)
    if len(truth.thrust_factors) != 8 or min(truth.thrust_factors) < 0.0:
        raise SimError('truth.thrust_factors: expected 8 non-negative factors')
    rng = _Streams(*(np.random.default_rng(s)
                     for s in np.random.SeedSequence(opt.seed).spawn(6)))
    truth = _flown_truth(truth, opt, rng.thrust)
    plant = _plant(params, opt, truth)
    segments, commands = _fly(params, opt, plant, rng)
    track = _Segment(*(np.concatenate(parts) for parts in zip(*segments)))
    inertia = plant.I0[None, :] + plant.K[None, :] * (track.mass - plant.m0)[:, None]
    rate_mean, accel_mean = _iru_means(params, opt, truth, track.t, track.w, track.wd,
                                       track.thrust, track.thrust_mid, track.mass,
                                       track.mass_mid, plant.A_F, plant.bounds_ns / _NS)
    iru_recs, cmd_recs = _messages(params, opt, rate_mean, accel_mean, commands, plant.T_ns,
                                   plant.d_ns, rng.noise, rng.quant, rng.latency)
    iru_t = (np.arange(1, plant.n_samples + 1) * plant.T_ns + plant.d_ns) / _NS
    return SimResult(
        params=params, options=opt, truth=truth, iru=iru_recs, commands=cmd_recs,
        t=track.t, rates=track.w, quat=track.q, position=track.pos, velocity=track.vel,
        mass=track.mass, inertia=inertia, thrust=track.thrust,
        iru_true={'t': iru_t, 'rate': rate_mean, 'accel': accel_mean})


def _flown_truth(truth: Truth, opt: SimOptions, rng: np.random.Generator) -> Truth:
    """Return the truth with the drawn thrust-level errors applied to its factors."""
    factors = np.asarray(truth.thrust_factors, dtype=float)
    if opt.thrust_error > 0.0:
        factors = factors * (1.0 + rng.uniform(-opt.thrust_error, opt.thrust_error, 8))
    return replace(truth, thrust_factors=tuple(float(f) for f in factors))


def _plant(params: Params, opt: SimOptions, truth: Truth) -> _Plant:
    """Fix the flight's clock and the vehicle's force, moment and mass-flow maps."""
    v, th, ip, ctl = params.vehicle, params.thrusters, params.iru, opt.control
    T_ns = int(round(ip.sample_period * _NS))
    d_ns = int(round(ip.delay * _NS))
    frame_ns = int(round(ctl.acs_period * _NS))
    div_ns = int(round(ctl.divert_period * _NS))
    if frame_ns <= 0 or div_ns % frame_ns:
        raise SimError('control.divert_period: must be a multiple of control.acs_period')
    n_samples = int(math.floor(opt.duration / ip.sample_period + 1e-9))
    if n_samples < 1:
        raise SimError(f'duration: shorter than one IRU sample ({ip.sample_period} s)')
    lag_offset = 0 if opt.iru_lag == 'delay' else d_ns
    A_F, A_M = force_moment_matrices(
        params, (truth.x_cg, truth.y_cg, truth.z_cg),
        (truth.dtheta1, truth.dpsi2, truth.dtheta3, truth.dpsi4),
        (truth.dphi1, truth.dphi2, truth.dphi3, truth.dphi4))
    return _Plant(
        T_ns=T_ns, d_ns=d_ns, h_ns=int(round(opt.step * _NS)), frame_ns=frame_ns,
        div_ns=div_ns, n_samples=n_samples, end_ns=n_samples * T_ns + d_ns,
        cmd_end_ns=int(round(opt.duration * _NS)),
        bounds_ns=np.arange(n_samples + 1, dtype=np.int64) * T_ns + lag_offset,
        A_F=A_F, A_M=A_M,
        f_ss=np.array(th.acs_thrust + th.divert_thrust) * np.asarray(truth.thrust_factors),
        mdot_per_n=np.array([1.0 / (G0 * v.isp_acs)] * 4 + [1.0 / (G0 * v.isp_divert)] * 4),
        K=np.asarray(v.inertia_slope), I0=np.asarray(v.inertia_initial, dtype=float),
        m0=v.mass_initial, g_vec=np.array([0.0, 0.0, v.gravity]))


def _valve_tracks(params: Params) -> list[ValveTrack]:
    """Return the true valve models, acs1..acs4 then dvt1..dvt4."""
    th = params.thrusters
    acs_resp = StepResponse(th.acs_natural_frequency, th.acs_damping)
    dvt_resp = StepResponse(th.divert_natural_frequency, th.divert_damping)
    return ([ValveTrack(th.acs_on_delay, th.acs_off_delay, acs_resp) for _ in range(4)]
            + [ValveTrack(th.divert_on_delay, th.divert_off_delay, dvt_resp)
               for _ in range(4)])


def _fly(params: Params, opt: SimOptions, plant: _Plant, rng: _Streams
         ) -> tuple[list[_Segment], list[_Command]]:
    """
    Fly frame by frame: command the valves, place the nodes, integrate.

    Returns
    -------
    segments : list of _Segment
        One per frame; each but the first without its first node (the previous end).
    commands : list of (int, tuple of str, tuple of float)
        Valve commands as ``(ns from start, names, positions)``, in command order.
    """
    tracks = _valve_tracks(params)
    bank = ValveBank(tracks)
    q0 = euler_to_quat(*params.initial.attitude)
    controller = HoverController(params, opt.control, q0, rng.dither)
    state = _State(np.asarray(params.initial.rates, dtype=float), q0.copy(), np.zeros(3),
                   np.zeros(3), plant.m0)
    commands: list[_Command] = []
    segments: list[_Segment] = []
    start = 0
    while start < plant.end_ns:
        stop = min(start + plant.frame_ns, plant.end_ns)
        if start < plant.cmd_end_ns and start % plant.frame_ns == 0:
            commands += _command_frame(start, state, controller, tracks, plant, opt,
                                       rng.jitter)
        bank.refresh()
        nodes, y_n, y_m = _frame_nodes(start, stop, plant, tracks, bank)
        seg = _integrate_frame(nodes, y_n, y_m, state, plant)
        segments.append(seg.after_start() if segments else seg)
        state = seg.end()
        for tr in tracks:
            tr.forget_before(stop / _NS)
        start = stop
    return segments, commands


def _command_frame(start: int, state: _State, controller: HoverController,
                   tracks: list[ValveTrack], plant: _Plant, opt: SimOptions,
                   rng: np.random.Generator
                   ) -> list[_Command]:
    """
    Command the valves for the frame starting at ``start`` ns, from the true state there.

    The ACS valves every frame; divert 1 every divert period, with the pulse-end
    command of PWM when the pulse ends inside the period and before the commands end.
    Returns the commands as ``(ns from start, names, positions)``.
    """
    t0 = start / _NS
    acs = controller.acs(state.q, state.w)
    for i in range(4):
        tracks[i].command(t0, acs[i], _jitter(rng, opt.acs_jitter))
    commands: list[_Command] = [(start, ACS_NAMES, tuple(float(a) for a in acs))]
    if start % plant.div_ns:
        return commands
    width = controller.divert_width(-state.pos[2], -state.vel[2], state.m,
                                    tilt_cosine(state.q))
    on = 1.0 if width > 0.0 else 0.0
    tracks[4].command(t0, on, _jitter(rng, opt.divert_jitter))
    commands.append((start, DIVERT_NAMES, (on, 0.0, 0.0, 0.0)))
    w_ns = int(round(width * _NS))
    if 0 < w_ns < plant.div_ns and start + w_ns < plant.cmd_end_ns:
        tracks[4].command((start + w_ns) / _NS, 0.0, _jitter(rng, opt.divert_jitter))
        commands.append((start + w_ns, DIVERT_NAMES, (0.0, 0.0, 0.0, 0.0)))
    return commands


def _frame_nodes(start: int, stop: int, plant: _Plant, tracks: list[ValveTrack],
                 bank: ValveBank) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Integration nodes of one frame and the valve levels at them and their mid-points.

    The nodes are the uniform step, the IRU interval boundaries, every valve switching
    instant and every zero crossing of a clamped thrust inside ``[start, stop]`` ns.

    Returns
    -------
    nodes : ndarray, shape (n,)
        s, from ``start`` to ``stop``.
    y_n, y_m : ndarray, shape (n, 8) and (n - 1, 8)
        Valve levels (unclamped) at the nodes and at their mid-points.
    """
    t0, t1 = start / _NS, stop / _NS
    h_ns, bounds = plant.h_ns, plant.bounds_ns
    grid = np.arange(-(-start // h_ns) * h_ns, stop + 1, h_ns, dtype=np.int64)
    inb = bounds[(bounds > start) & (bounds < stop)]
    base = [grid / _NS, inb / _NS, np.array([t0, t1])]
    for tr in tracks:
        base.append(np.array(tr.switches(t0, t1)))
    nodes = _merge_nodes(np.concatenate(base))
    nodes = nodes[(nodes >= t0 - 1e-12) & (nodes <= t1 + 1e-12)]
    nodes[0], nodes[-1] = t0, t1
    dense = _with_midpoints(nodes)
    y_d = bank.levels(dense)
    roots = bank.crossings(dense, y_d)
    if roots.size:
        nodes = _merge_nodes(np.concatenate([nodes, roots]))
        nodes[0], nodes[-1] = t0, t1
        y_d = _levels_reusing(_with_midpoints(nodes), dense, y_d, bank)
    return nodes, y_d[0::2], y_d[1::2]


def _levels_reusing(dense: np.ndarray, known: np.ndarray, y_known: np.ndarray,
                    bank: ValveBank) -> np.ndarray:
    """
    Valve levels at ``dense``, evaluating only the times not among ``known``.

    A root splits a step, so most of the new dense times were evaluated already; each
    row of ``levels`` depends on its own time only, so reused rows are the same values.

    Parameters
    ----------
    dense, known : ndarray
        Increasing times, s.
    y_known : ndarray, shape (known.size, 8)
        ``bank.levels(known)``.
    bank : ValveBank

    Returns
    -------
    ndarray, shape (dense.size, 8)
    """
    at = np.minimum(np.searchsorted(known, dense), known.size - 1)
    same = known[at] == dense
    y = np.empty((dense.size, y_known.shape[1]))
    y[same] = y_known[at[same]]
    if not same.all():
        y[~same] = bank.levels(dense[~same])
    return y


def _integrate_frame(nodes: np.ndarray, y_n: np.ndarray, y_m: np.ndarray, state: _State,
                     plant: _Plant) -> _Segment:
    """
    Integrate mass, rotation and translation over one frame's nodes.

    Mass by Simpson's rule on the clamped thrusts, rotation by RK4
    (:func:`~kew_estimator.sim.vehicle.integrate_rotation`), translation by the
    trapezoidal rule (only the altitude loop and the record need it).
    """
    thr_n = np.maximum(y_n, 0.0) * plant.f_ss
    thr_m = np.maximum(y_m, 0.0) * plant.f_ss
    md_n = -(thr_n @ plant.mdot_per_n)
    md_m = -(thr_m @ plant.mdot_per_n)
    hh = np.diff(nodes)
    dm = hh / 6 * (md_n[:-1] + 4 * md_m + md_n[1:])
    m_n = state.m + np.concatenate([[0.0], np.cumsum(dm)])
    m_m = m_n[:-1] + hh / 24 * (5 * md_n[:-1] + 8 * md_m - md_n[1:])
    I0, K, m0 = plant.I0, plant.K, plant.m0
    I_n = I0[None, :] + K[None, :] * (m_n - m0)[:, None]
    I_m = I0[None, :] + K[None, :] * (m_m - m0)[:, None]
    M_n = thr_n @ plant.A_M.T
    M_m = thr_m @ plant.A_M.T
    w, wd, q = integrate_rotation(nodes, M_n, M_m, I_n, I_m, state.w, state.q)
    acc = (np.einsum('nij,nj->ni', quat_to_matrix(q), (thr_n @ plant.A_F.T) / m_n[:, None])
           + plant.g_vec)
    dv = 0.5 * hh[:, None] * (acc[:-1] + acc[1:])
    vel = state.vel + np.concatenate([np.zeros((1, 3)), np.cumsum(dv, axis=0)])
    dx = hh[:, None] * (vel[:-1] + hh[:, None] / 6 * (2 * acc[:-1] + acc[1:]))
    pos = state.pos + np.concatenate([np.zeros((1, 3)), np.cumsum(dx, axis=0)])
    return _Segment(nodes, w, wd, q, pos, vel, m_n, thr_n, thr_m, m_m)


def _iru_means(params: Params, opt: SimOptions, truth: Truth, t: np.ndarray, W: np.ndarray,
               WD: np.ndarray, thrust: np.ndarray, thrust_mid: np.ndarray, mass: np.ndarray,
               mass_mid: np.ndarray, A_F: np.ndarray, bounds: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free IRU outputs (lag and vibration included) of every sample."""
    T = params.iru.sample_period
    tau = params.iru.delay
    r = np.asarray(params.iru.position) - np.array([truth.x_cg, truth.y_cg, truth.z_cg])
    fm_n = (thrust @ A_F.T) / mass[:, None]
    fm_m = (thrust_mid @ A_F.T) / mass_mid[:, None]
    hh = np.diff(t)[:, None]
    w_mid = 0.5 * (W[:-1] + W[1:]) + hh / 8.0 * (WD[:-1] - WD[1:])
    cen_n = np.cross(W, np.cross(W, r[None, :]))
    cen_m = np.cross(w_mid, np.cross(w_mid, r[None, :]))
    # integrals from t[0] of the rate and of the specific force (w' x r exactly)
    int_rate = iru_model.cumulative_hermite(t, W, WD)
    int_acc = (iru_model.cumulative(t, fm_n, fm_m) + iru_model.cumulative(t, cen_n, cen_m)
               + np.cross(W - W[0][None, :], r[None, :]))
    # the signals themselves at the nodes and mid-points, for the IRU lag
    wd_mid = 1.5 * (W[1:] - W[:-1]) / hh - 0.25 * (WD[:-1] + WD[1:])
    x_n = np.concatenate([W, fm_n + np.cross(WD, r[None, :]) + cen_n], axis=1)
    x_m = np.concatenate([w_mid, fm_m + np.cross(wd_mid, r[None, :]) + cen_m], axis=1)
    if opt.vibration:
        modes = opt.vibration_modes or iru_model.default_vibration(params)
        dense = np.empty(2 * t.size - 1)
        dense[0::2], dense[1::2] = t, 0.5 * (t[1:] + t[:-1])
        thr_d = np.empty((dense.size, thrust.shape[1]))
        thr_d[0::2], thr_d[1::2] = thrust, thrust_mid
        th_v, rate_v, vel_v, acc_v = iru_model.modal_response(dense, thr_d, modes)
        int_rate += th_v[0::2]
        int_acc += vel_v[0::2] - vel_v[0][None, :]
        vib = np.concatenate([rate_v, acc_v], axis=1)
        x_n += vib[0::2]
        x_m += vib[1::2]
    idx = iru_model.interval_index(t, bounds)
    rate_mean = np.diff(int_rate[idx], axis=0) / T
    accel_mean = np.diff(int_acc[idx], axis=0) / T
    if opt.iru_lag == 'first_order' and tau > 0.0:
        # mean of the lagged signal = mean(x) - tau (y(b) - y(a)) / T exactly
        y = iru_model.first_order_response(t, x_n / tau, -1.0 / tau, x_n[0], u_mid=x_m / tau)
        corr = tau * np.diff(y[idx], axis=0) / T
        rate_mean = rate_mean - corr[:, :3]
        accel_mean = accel_mean - corr[:, 3:]
    return rate_mean, accel_mean


def _messages(params: Params, opt: SimOptions, rate_mean: np.ndarray, accel_mean: np.ndarray,
              commands: list, T_ns: int, d_ns: int, rng_noise: np.random.Generator,
              rng_quant: np.random.Generator, rng_lat: np.random.Generator
              ) -> tuple[list[IruRecord], list[CommandRecord]]:
    """Apply noise and quantisation, stamp everything and draw the delivery latencies."""
    T = params.iru.sample_period
    n = len(rate_mean)
    sg = (params.iru.gyro_noise if opt.gyro_noise is None else opt.gyro_noise) * opt.noise
    sa = (params.iru.accel_noise if opt.accel_noise is None else opt.accel_noise) * opt.noise
    rate = rate_mean + rng_noise.normal(0.0, 1.0, (n, 3)) * sg
    accel = accel_mean + rng_noise.normal(0.0, 1.0, (n, 3)) * sa
    gvar = sg ** 2
    avar = sa ** 2
    if opt.quantise:
        rate = iru_model.quantise(rate * T, opt.gyro_quantum, rng_quant.uniform(0, 1, 3)) / T
        accel = iru_model.quantise(accel * T, opt.accel_quantum, rng_quant.uniform(0, 1, 3)) / T
        # carried-remainder quantisation: per-sample error (e_k - e_k-1)/T, e ~ U(q)
        gvar += 2.0 * opt.gyro_quantum ** 2 / 12.0 / T ** 2
        avar += 2.0 * opt.accel_quantum ** 2 / 12.0 / T ** 2
    diag = opt.covariance == 'diagonal' or (opt.covariance == 'auto'
                                            and (opt.noise or opt.quantise))
    gv = (gvar,) * 3 if diag else (0.0,) * 3
    av = (avar,) * 3 if diag else (0.0,) * 3
    lat_ns = int(round(opt.latency * _NS))

    def latency() -> int:
        return int(rng_lat.integers(0, lat_ns + 1)) if lat_ns > 0 else 0

    base = opt.start_time_ns
    iru_recs = []
    for k in range(n):
        stamp = base + (k + 1) * T_ns + d_ns
        iru_recs.append(IruRecord(stamp, stamp + latency(), tuple(rate[k].tolist()),
                                  tuple(accel[k].tolist()), gv, av))
    cmd_recs = []
    for t_ns, names, pos in sorted(commands, key=lambda c: c[0]):
        stamp = base + t_ns
        cmd_recs.append(CommandRecord(stamp, stamp + latency(), tuple(names), tuple(pos)))
    return iru_recs, cmd_recs
