# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Parameter file loading and validation (ICD section 6).

One ROS 2 parameter file serves the live node and the offline commands. This module
turns its ``kew_estimator.ros__parameters`` mapping (or the flat dotted-name mapping
the node gets from ``rclpy``) into frozen dataclasses, refusing anything a careful
engineer would refuse: a missing MUST key, a wrong type or length, or a physically
impossible value. Every error names the key, e.g.
``vehicle.inertia_initial: expected 3 numbers, got 2``.

Filter-tuning keys live under ``filter`` and ``estimate`` and all have defaults that
work for the ICD reference vehicle without editing; their units are given below and in
``config/reference.yaml``.
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from kew_estimator.icd import ACS_NAMES, DIVERT_NAMES, IN_PLANE, ROLL_PLANE, VALVE_NAMES

G0 = 9.80665


class ParamError(ValueError):
    """A parameter file was refused; the message names the key."""


@dataclass(frozen=True)
class VehicleParams:
    """
    Vehicle mass properties and geometry (ICD section 6, ``vehicle``).

    Attributes
    ----------
    mass_initial, mass_final : float
        kg; ``mass_final == 0`` means not measured (inertia then stays constant).
    inertia_initial, inertia_final : tuple of float
        Principal moments Ix, Iy, Iz in kg m^2.
    isp_divert, isp_acs : float
        Specific impulse in s.
    acs_roll_arm, acs_arm, divert_arm : float
        Racs, Xacs and Rdvt in m.
    acs_cant : float
        phi_acs, angle of the ACS thrust vectors from the z axis, rad.
    z_cg : float
        m, used when z_cg is not estimated.
    gravity : float
        m/s^2, local gravity for the attitude/velocity record.
    """

    mass_initial: float
    mass_final: float
    inertia_initial: tuple[float, float, float]
    inertia_final: tuple[float, float, float]
    isp_divert: float
    isp_acs: float
    acs_roll_arm: float
    acs_arm: float
    acs_cant: float
    divert_arm: float
    z_cg: float
    gravity: float

    @property
    def inertia_slope(self) -> tuple[float, float, float]:
        """K per axis in kg m^2 / kg: zero when ``mass_final`` is not measured."""
        if self.mass_final == 0.0:
            return (0.0, 0.0, 0.0)
        dm = self.mass_initial - self.mass_final
        return tuple((a - b) / dm for a, b in zip(self.inertia_initial, self.inertia_final))


@dataclass(frozen=True)
class ThrusterParams:
    """
    Steady thrust and valve dynamics per family (ICD sections 3 and 6).

    Attributes
    ----------
    divert_thrust, acs_thrust : tuple of float
        Steady-state thrust F_ss in N of dvt1..dvt4 and acs1..acs4.
    divert_on_delay, divert_off_delay, acs_on_delay, acs_off_delay : float
        Command-to-valve delays in s.
    divert_natural_frequency, acs_natural_frequency : float
        omega_n of the second-order thrust response, rad/s.
    divert_damping, acs_damping : float
        zeta of the second-order thrust response (> 0).
    """

    divert_thrust: tuple[float, float, float, float]
    divert_on_delay: float
    divert_off_delay: float
    divert_natural_frequency: float
    divert_damping: float
    acs_thrust: tuple[float, float, float, float]
    acs_on_delay: float
    acs_off_delay: float
    acs_natural_frequency: float
    acs_damping: float


@dataclass(frozen=True)
class IruParams:
    """
    Inertial reference unit (ICD sections 4 and 6, ``iru``).

    Attributes
    ----------
    sample_period : float
        T in s.
    delay : float
        IRU lag taken as a pure delay, s.
    position : tuple of float
        r_iru from the nominal c.g. in body axes, m.
    gyro_noise, accel_noise : float
        1-sigma per sample in rad/s and m/s^2; 0 means use the filter default.
    """

    sample_period: float
    delay: float
    position: tuple[float, float, float]
    gyro_noise: float
    accel_noise: float


@dataclass(frozen=True)
class InitialParams:
    """Initial rates (rad/s) at the start of the first IRU interval, attitude (rad)."""

    rates: tuple[float, float, float]
    attitude: tuple[float, float, float]


@dataclass(frozen=True)
class EstimateParams:
    """
    Which parameters are estimated (``estimate``).

    Attributes
    ----------
    divert_thrusters : tuple of int
        Divert thrusters (1..4) whose two misalignments are states.
    z_cg : bool
        Estimate z_cg too (it is second-order observable only; off by default).
    thrust_factors : tuple of str
        Valves (``acs1..acs4``, ``dvt1..dvt4``) whose thrust-level factor (true / nominal
        thrust, state ``k_<valve>``) is estimated. Empty in the seed-faithful set-up.
    iru_flex : tuple of str
        Valves whose structural deflection at the IRU is estimated: three states
        ``flex_<valve>_<x|y|z>`` per valve, the IRU's attitude offset (rad, body axes)
        while that thruster produces its steady thrust, proportional to its thrust.
        Empty in the seed-faithful set-up.
    mode : str
        ``full`` (rates, c.g. offsets, misalignments from gyros and accelerometers) or
        ``rate_only`` (the seed's alternative for untrusted accelerometers: rates and
        the divert-induced disturbance torque of one divert thruster, from the gyros
        alone; states ``torque_<axis>_dvtN``, N m at steady thrust).
    """

    divert_thrusters: tuple[int, ...] = (1,)
    z_cg: bool = False
    thrust_factors: tuple[str, ...] = ()
    iru_flex: tuple[str, ...] = ()
    mode: str = 'full'


@dataclass(frozen=True)
class FilterParams:
    """
    Filter tuning (``filter``), all defaulted for the reference vehicle.

    Process noises are square roots of continuous white-noise spectral densities, so
    a random walk grows by ``noise * sqrt(dt)`` in ``dt`` seconds.

    Attributes
    ----------
    rate_process_noise : float
        rad/s^2/sqrt(Hz): unmodelled angular acceleration (ACS thrust errors).
    cg_process_noise : float
        m/sqrt(s) while a divert thruster fires.
    cg_process_noise_off : float
        m/sqrt(s) while none fires (the seed's reduced c.g. process noise).
    misalignment_process_noise : float
        rad/sqrt(s).
    initial_rate_sigma, initial_cg_sigma, initial_misalignment_sigma : float
        Prior 1-sigma of rates (rad/s), c.g. offsets (m), misalignments (rad).
    initial_cg : tuple of float
        Prior x_cg, y_cg (m); the prior of an estimated z_cg is ``vehicle.z_cg``.
    gyro_noise_default, accel_noise_default : float
        1-sigma per sample used when ``iru.*_noise`` is 0 and the message gives none.
    gyro_model_error, accel_model_error : float
        1-sigma per sample of unmodelled measurement error (vibration, quantisation,
        IRU dynamics that are not a pure delay), rad/s and m/s^2, added to R: the
        starting value of the covariance-matching estimate when that is on.
    timing_uncertainty : float
        s, 1-sigma of the valve timing against the configured delays: measurement noise
        is added at every predicted thrust step in proportion to it.
    noise_adaptation_time : float
        s; time constant of the covariance-matching estimate of the unmodelled
        measurement error from the innovations; 0 keeps the model errors fixed.
    lag_model_error : float
        Scale of the measurement-noise allowance for the IRU lag not being a pure delay:
        1.0 allows, per sample, half the difference a first-order lag of time constant
        ``iru.delay`` makes at a step inside the sample (``0.5 tau/T`` of a specific-force
        step, ``0.5 tau^2/T`` of an angular-acceleration step), also on the next
        sample; 0 trusts the pure-delay model exactly.
    iru_lag : str
        How the filter models the IRU's lag (ICD section 4): ``first_order`` (a lag
        ``tau s' = x - s`` with ``tau = iru.delay``; the interval is
        ``[t_k - T, t_k]`` and the estimate time is the stamp) or ``delay`` (the
        ICD's pure delay: the interval is ``[t_k - T - delay, t_k - delay]``).
    use_message_covariance : bool
        Use the Imu message's diagonal variances when present and plausible.
    freeze_misalignment : bool
        Seed modification 1: misalignments estimated only while their thruster fires.
    freeze_cg : bool
        Seed modification 2: c.g. estimated only while a divert thruster fires.
    adaptive_switching : bool
        Seed modification 3: freeze c.g./misalignment estimation on timing mismatch.
    switch_threshold : float
        Timing-mismatch bound, as a fraction of the largest estimated divert thrust,
        on the difference between accelerometer-implied and valve-model divert force.
    switch_threshold_min : float
        Lower bound of the timing-mismatch threshold, N.
    thrust_on_fraction : float
        A thruster produces thrust in an interval when its mean thrust exceeds this
        fraction of its steady thrust.
    gate_threshold : float
        Mahalanobis (NIS) gate of one IRU sample; 0 disables gating. Good samples of the
        reference vehicle's cases stay below 30 and of a 3x heavier vehicle with a 200-Hz
        IRU below 300; a 0.1 rad/s gyro spike gives 300-900, a 1 rad/s one 1e4-1e5.
    gate_reset_count : float
        After this many consecutive gated samples the rates restart from the measurement
        and as many samples pass ungated, so the gate cannot lock a lost filter out; a
        (re)started filter also runs that many samples ungated (its prior is arbitrary).
    jacobian_step : float
        Central-difference half-steps are ``jacobian_step * max(|x_i|, scale_i)``.
    max_gap : float
        s; a gap between IRU samples longer than this resets the rate states.
    reorder_window : float
        s; live messages are released in stamp order after this window.
    calibrate_isp : bool
        Offline only: scale both Isp so that the integrated final mass is mass_final.
    thrust_factor_sigma : float
        Prior 1-sigma of the thrust-level factors (fraction of nominal thrust).
    thrust_factor_process_noise : float
        1/sqrt(s): slow random walk of the thrust-level factors.
    consider_thrust_factors : bool
        Carry the thrust-level uncertainty of the ACS and the estimated divert thrusters
        as considered states (never updated), so that the reported sigma covers it.
    iru_flex_sigma : float
        rad, prior 1-sigma of the structural-deflection states (estimated or considered).
    iru_flex_process_noise : float
        rad/sqrt(s): slow random walk of the structural-deflection states.
    consider_iru_flex : bool
        Carry the structural deflection at the IRU under each estimated divert thruster
        as considered states (never updated), so that the gain discounts it and sigma
        covers it: the tilt (``flex_<valve>_<axis>``, unless estimated) and the elastic
        velocity (``flexv_<valve>_<axis>``).
    iru_flex_velocity_sigma : float
        m/s, prior 1-sigma of the considered elastic-velocity states: the IRU's velocity
        relative to the rigid body, per steady thrust, whose jump at each valve edge the
        accelerometers see over the interval that contains it.
    """

    rate_process_noise: float = 0.01
    cg_process_noise: float = 1.0e-4
    cg_process_noise_off: float = 1.0e-6
    misalignment_process_noise: float = 2.0e-4
    initial_rate_sigma: float = 0.01
    initial_cg_sigma: float = 0.02
    initial_misalignment_sigma: float = 0.03
    initial_cg: tuple[float, float] = (0.0, 0.0)
    gyro_noise_default: float = 0.0005
    accel_noise_default: float = 0.005
    gyro_model_error: float = 0.002
    accel_model_error: float = 0.01
    noise_adaptation_time: float = 0.0
    timing_uncertainty: float = 0.002
    lag_model_error: float = 1.0
    iru_lag: str = 'first_order'
    use_message_covariance: bool = True
    freeze_misalignment: bool = True
    freeze_cg: bool = True
    adaptive_switching: bool = True
    switch_threshold: float = 0.10
    switch_threshold_min: float = 20.0
    thrust_on_fraction: float = 0.02
    gate_threshold: float = 1000.0
    gate_reset_count: float = 20.0
    jacobian_step: float = 1.0e-4
    max_gap: float = 0.5
    reorder_window: float = 0.05
    calibrate_isp: bool = False
    thrust_factor_sigma: float = 0.03
    thrust_factor_process_noise: float = 1.0e-3
    consider_thrust_factors: bool = True
    iru_flex_sigma: float = 2.0e-5
    iru_flex_process_noise: float = 1.0e-6
    consider_iru_flex: bool = True
    iru_flex_velocity_sigma: float = 2.0e-4


@dataclass(frozen=True)
class Params:
    """Everything the estimator needs, validated."""

    vehicle: VehicleParams
    thrusters: ThrusterParams
    iru: IruParams
    initial: InitialParams
    estimate: EstimateParams = field(default_factory=EstimateParams)
    filter: FilterParams = field(default_factory=FilterParams)
    #: sha256 of the file the parameters came from ('' when built in code)
    source_sha256: str = ''
    source_path: str = ''

    @property
    def estimate_time_offset(self) -> float:
        """
        Header stamp minus estimate time, s (the end of the modelled IRU interval).

        0 with the first-order lag model, ``iru.delay`` with the pure delay.
        """
        return 0.0 if self.filter.iru_lag == 'first_order' else float(self.iru.delay)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the filter states in order (ICD section 1)."""
        if self.estimate.mode == 'rate_only':
            n = self.estimate.divert_thrusters[0]
            axes = ('x', 'y') if n in (1, 3) else ('x', 'z')
            return ('p', 'q', 'r') + tuple(f'torque_{a}_dvt{n}' for a in axes)
        names = ['p', 'q', 'r', 'x_cg', 'y_cg']
        if self.estimate.z_cg:
            names.append('z_cg')
        for n in self.estimate.divert_thrusters:
            names += [IN_PLANE[n], ROLL_PLANE[n]]
        names += [f'k_{v}' for v in self.factor_valves]
        names += [f'flex_{v}_{a}' for v in self.flex_valves for a in 'xyz']
        names += [f'flexv_{v}_{a}' for v in self.flex_velocity_valves for a in 'xyz']
        return tuple(names)

    @property
    def factor_valves(self) -> tuple[str, ...]:
        """
        Valves with a thrust-level factor state, estimated or considered.

        Estimated: ``estimate.thrust_factors``. Considered (never updated, but their
        uncertainty and correlations carried, so that sigma is honest about unknown
        thrust levels): with ``filter.consider_thrust_factors``, every ACS thruster and
        every divert thruster whose misalignments are estimated.
        """
        if self.estimate.mode == 'rate_only':
            return ()
        valves = set(self.estimate.thrust_factors)
        if self.filter.consider_thrust_factors:
            valves |= {v for v, f in zip(ACS_NAMES, self.thrusters.acs_thrust) if f > 0}
            valves |= set(self._estimated_diverts)
        return tuple(v for v in VALVE_NAMES if v in valves)

    @property
    def _estimated_diverts(self) -> tuple[str, ...]:
        """Valve names of the divert thrusters whose misalignments are estimated."""
        return tuple(DIVERT_NAMES[n - 1] for n in self.estimate.divert_thrusters)

    @property
    def flex_valves(self) -> tuple[str, ...]:
        """
        Valves with structural-deflection states, estimated or considered.

        Estimated: ``estimate.iru_flex``. Considered (never updated): with
        ``filter.consider_iru_flex``, every divert thruster whose misalignments are
        estimated.
        """
        if self.estimate.mode == 'rate_only':
            return ()
        valves = set(self.estimate.iru_flex)
        if self.filter.consider_iru_flex:
            valves |= set(self._estimated_diverts)
        return tuple(v for v in VALVE_NAMES if v in valves)

    @property
    def flex_velocity_valves(self) -> tuple[str, ...]:
        """Valves with considered elastic-velocity states (``filter.consider_iru_flex``)."""
        if self.estimate.mode == 'rate_only' or not self.filter.consider_iru_flex:
            return ()
        return self._estimated_diverts

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The c.g. offsets and misalignments (rate-only: the torques) among the states."""
        return tuple(s for s in self.state_names[3:]
                     if not s.startswith(('k_', 'flex_', 'flexv_')))

    @property
    def factor_names(self) -> tuple[str, ...]:
        """The thrust-level factor states (``k_<valve>``)."""
        return tuple(s for s in self.state_names if s.startswith('k_'))

    @property
    def flex_names(self) -> tuple[str, ...]:
        """The structural-deflection states (``flex_`` tilts, ``flexv_`` velocities)."""
        return tuple(s for s in self.state_names if s.startswith(('flex_', 'flexv_')))

    def to_dict(self) -> dict[str, Any]:
        """Return the nested mapping (as in the file) of all values, defaults included."""
        out = {}
        for f in fields(self):
            if f.name.startswith('source'):
                continue
            out[f.name] = asdict(getattr(self, f.name))
        return out


# --- schema ---------------------------------------------------------------------------
# kind: 'pos' > 0, 'nonneg' >= 0, 'any' finite, 'bool', 'int' ; length: None for scalar

_MUST: dict[str, dict[str, tuple[str, int | None]]] = {
    'vehicle': {
        'mass_initial': ('pos', None),
        'mass_final': ('nonneg', None),
        'inertia_initial': ('pos', 3),
        'inertia_final': ('pos', 3),
        'isp_divert': ('pos', None),
        'isp_acs': ('pos', None),
        'acs_roll_arm': ('pos', None),
        'acs_arm': ('pos', None),
        'acs_cant': ('any', None),
        'divert_arm': ('pos', None),
        'z_cg': ('any', None),
        'gravity': ('nonneg', None),
    },
    'thrusters': {
        'divert_thrust': ('nonneg', 4),
        'divert_on_delay': ('nonneg', None),
        'divert_off_delay': ('nonneg', None),
        'divert_natural_frequency': ('pos', None),
        'divert_damping': ('pos', None),
        'acs_thrust': ('nonneg', 4),
        'acs_on_delay': ('nonneg', None),
        'acs_off_delay': ('nonneg', None),
        'acs_natural_frequency': ('pos', None),
        'acs_damping': ('pos', None),
    },
    'iru': {
        'sample_period': ('pos', None),
        'delay': ('nonneg', None),
        'position': ('any', 3),
        'gyro_noise': ('nonneg', None),
        'accel_noise': ('nonneg', None),
    },
    'initial': {
        'rates': ('any', 3),
        'attitude': ('any', 3),
    },
}

_FILTER_KINDS: dict[str, tuple[str, int | None]] = {
    'rate_process_noise': ('nonneg', None),
    'cg_process_noise': ('nonneg', None),
    'cg_process_noise_off': ('nonneg', None),
    'misalignment_process_noise': ('nonneg', None),
    'initial_rate_sigma': ('pos', None),
    'initial_cg_sigma': ('pos', None),
    'initial_misalignment_sigma': ('pos', None),
    'initial_cg': ('any', 2),
    'gyro_noise_default': ('pos', None),
    'accel_noise_default': ('pos', None),
    'gyro_model_error': ('nonneg', None),
    'accel_model_error': ('nonneg', None),
    'noise_adaptation_time': ('nonneg', None),
    'timing_uncertainty': ('nonneg', None),
    'lag_model_error': ('nonneg', None),
    'iru_lag': ('lag', None),
    'use_message_covariance': ('bool', None),
    'freeze_misalignment': ('bool', None),
    'freeze_cg': ('bool', None),
    'adaptive_switching': ('bool', None),
    'switch_threshold': ('pos', None),
    'switch_threshold_min': ('nonneg', None),
    'thrust_on_fraction': ('pos', None),
    'gate_threshold': ('nonneg', None),
    'gate_reset_count': ('pos', None),
    'jacobian_step': ('pos', None),
    'max_gap': ('pos', None),
    'reorder_window': ('nonneg', None),
    'calibrate_isp': ('bool', None),
    'thrust_factor_sigma': ('pos', None),
    'thrust_factor_process_noise': ('nonneg', None),
    'consider_thrust_factors': ('bool', None),
    'iru_flex_sigma': ('pos', None),
    'iru_flex_process_noise': ('nonneg', None),
    'consider_iru_flex': ('bool', None),
    'iru_flex_velocity_sigma': ('pos', None),
}


def _valve_list(section: Mapping[str, Any], key: str, thr: Mapping[str, Any]) -> list[str]:
    """
    ``estimate.<key>``: distinct valve names with non-zero thrust, in the given order.

    An unset value (what a ROS 2 parameter override makes of ``[]``) is no valves.
    """
    names = section.get(key)
    if names is None:
        return []
    if isinstance(names, (str, bytes)) or not hasattr(names, '__iter__'):
        raise ParamError(f'estimate.{key}: expected a list of valve names, got {names!r}')
    out = []
    for i, name in enumerate(names):
        if name not in VALVE_NAMES:
            raise ParamError(f'estimate.{key}[{i}]: expected one of '
                             f'{", ".join(VALVE_NAMES)}, got {name!r}')
        f_ss = (thr['acs_thrust'] + thr['divert_thrust'])[VALVE_NAMES.index(name)]
        if f_ss <= 0.0:
            raise ParamError(f'estimate.{key}[{i}]: {name} has zero thrust')
        if name not in out:
            out.append(name)
    return out


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParamError(f'{key}: expected a number, got {type(v).__name__} {v!r}')
    x = float(v)
    if not math.isfinite(x):
        raise ParamError(f'{key}: expected a finite number, got {v!r}')
    return x


def _check(key: str, v: Any, kind: str, length: int | None) -> Any:
    if kind == 'bool':
        if not isinstance(v, bool):
            raise ParamError(f'{key}: expected true or false, got {v!r}')
        return v
    if kind == 'lag':
        if v not in ('delay', 'first_order'):
            raise ParamError(f"{key}: expected 'delay' or 'first_order', got {v!r}")
        return v
    if length is not None:
        if isinstance(v, (str, bytes)) or not hasattr(v, '__len__'):
            raise ParamError(f'{key}: expected a list of {length} numbers, got {v!r}')
        if len(v) != length:
            raise ParamError(f'{key}: expected {length} numbers, got {len(v)}')
        vals = tuple(_number(f'{key}[{i}]', e) for i, e in enumerate(v))
        for i, x in enumerate(vals):
            _bound(f'{key}[{i}]', x, kind)
        return vals
    x = _number(key, v)
    _bound(key, x, kind)
    return x


def _bound(key: str, x: float, kind: str) -> None:
    if kind == 'pos' and not x > 0.0:
        raise ParamError(f'{key}: must be > 0, got {x!r}')
    if kind == 'nonneg' and x < 0.0:
        raise ParamError(f'{key}: must be >= 0, got {x!r}')


def _section(root: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    sec = root.get(name, {})
    if not isinstance(sec, Mapping):
        raise ParamError(f'{name}: expected a mapping of keys, got {sec!r}')
    return sec


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """
    Turn dotted parameter names (``vehicle.mass_initial``) into nested mappings.

    Parameters
    ----------
    flat : Mapping
        Parameter name to value, as rclpy lists them.

    Returns
    -------
    dict
        Nested mapping as in the YAML file.
    """
    out: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split('.')
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
            if not isinstance(cur, dict):
                raise ParamError(f'{key}: conflicts with a scalar parameter')
        cur[parts[-1]] = value
    return out


def params_from_mapping(root: Mapping[str, Any], *, source_sha256: str = '',
                        source_path: str = '') -> Params:
    """
    Validate a nested parameter mapping and build :class:`Params`.

    Parameters
    ----------
    root : Mapping
        The ``ros__parameters`` mapping (sections ``vehicle``, ``thrusters``, ``iru``,
        ``initial``, optional ``estimate`` and ``filter``).
    source_sha256, source_path : str
        Provenance recorded in the outputs.

    Returns
    -------
    Params
        The validated, frozen parameters.

    Raises
    ------
    ParamError
        Naming the first offending key.
    """
    if not isinstance(root, Mapping):
        raise ParamError('ros__parameters: expected a mapping')
    # 'node' holds the live node's own settings (validated by the node), 'monitor' the live
    # monitor's tolerances (validated by kew-estimator monitor); use_sim_time is ROS's
    known = set(_MUST) | {'estimate', 'filter', 'monitor', 'node', 'use_sim_time'}
    for name in root:
        if name not in known:
            raise ParamError(f'{name}: unknown parameter section')
    built: dict[str, Any] = {}
    for sec_name, schema in _MUST.items():
        sec = _section(root, sec_name)
        vals = {}
        for key, (kind, length) in schema.items():
            full = f'{sec_name}.{key}'
            if key not in sec:
                raise ParamError(f'{full}: missing (required by the ICD)')
            vals[key] = _check(full, sec[key], kind, length)
        for key in sec:
            if key not in schema:
                raise ParamError(f'{sec_name}.{key}: unknown key')
        built[sec_name] = vals

    v = built['vehicle']
    if v['mass_final'] != 0.0 and not v['mass_final'] < v['mass_initial']:
        raise ParamError('vehicle.mass_final: must be 0 (not measured) or below '
                         f'vehicle.mass_initial, got {v["mass_final"]!r}')
    if not 0.0 <= v['acs_cant'] <= math.pi / 2:
        raise ParamError(f'vehicle.acs_cant: must be within [0, pi/2] rad, got {v["acs_cant"]!r}')
    thr = built['thrusters']
    if max(thr['divert_thrust']) <= 0.0:
        raise ParamError('thrusters.divert_thrust: at least one thruster must have thrust')
    iru = built['iru']
    if iru['delay'] >= 10 * iru['sample_period']:
        raise ParamError(f'iru.delay: {iru["delay"]!r} s is implausible for a sample period '
                         f'of {iru["sample_period"]!r} s')

    est_sec = _section(root, 'estimate')
    for key in est_sec:
        if key not in ('divert_thrusters', 'z_cg', 'thrust_factors', 'iru_flex', 'mode'):
            raise ParamError(f'estimate.{key}: unknown key')
    dts = est_sec.get('divert_thrusters', [1])
    if isinstance(dts, (str, bytes)) or not hasattr(dts, '__iter__'):
        raise ParamError(f'estimate.divert_thrusters: expected a list of thruster numbers, '
                         f'got {dts!r}')
    dt_list = []
    for i, n in enumerate(dts):
        if isinstance(n, bool) or not isinstance(n, (int, float)) or n != int(n) \
                or int(n) not in (1, 2, 3, 4):
            raise ParamError(f'estimate.divert_thrusters[{i}]: expected 1, 2, 3 or 4, got {n!r}')
        if int(n) in dt_list:
            raise ParamError(f'estimate.divert_thrusters[{i}]: thruster {int(n)} listed twice')
        if thr['divert_thrust'][int(n) - 1] <= 0.0:
            raise ParamError(f'estimate.divert_thrusters[{i}]: thruster {int(n)} has zero '
                             'thrust in thrusters.divert_thrust')
        dt_list.append(int(n))
    z_cg = est_sec.get('z_cg', False)
    if not isinstance(z_cg, bool):
        raise ParamError(f'estimate.z_cg: expected true or false, got {z_cg!r}')
    tf_list = _valve_list(est_sec, 'thrust_factors', thr)
    flex_list = _valve_list(est_sec, 'iru_flex', thr)
    mode = est_sec.get('mode', 'full')
    if mode not in ('full', 'rate_only'):
        raise ParamError(f"estimate.mode: expected 'full' or 'rate_only', got {mode!r}")
    if mode == 'rate_only':
        if len(dt_list) != 1:
            raise ParamError('estimate.divert_thrusters: rate_only mode takes exactly one '
                             f'divert thruster, got {dt_list!r}')
        if z_cg or tf_list or flex_list:
            raise ParamError('estimate.mode: rate_only cannot estimate z_cg, thrust '
                             'factors or IRU flex (rates cannot separate them)')
    estimate = EstimateParams(divert_thrusters=tuple(sorted(dt_list)), z_cg=z_cg,
                              thrust_factors=tuple(v for v in VALVE_NAMES if v in tf_list),
                              iru_flex=tuple(v for v in VALVE_NAMES if v in flex_list),
                              mode=mode)

    filt_sec = _section(root, 'filter')
    fvals = {}
    for key, value in filt_sec.items():
        if key not in _FILTER_KINDS:
            raise ParamError(f'filter.{key}: unknown key')
        kind, length = _FILTER_KINDS[key]
        fvals[key] = _check(f'filter.{key}', value, kind, length)
    filt = FilterParams(**fvals)
    if filt.cg_process_noise_off > filt.cg_process_noise:
        raise ParamError('filter.cg_process_noise_off: must not exceed filter.cg_process_noise')

    return Params(
        vehicle=VehicleParams(**v),
        thrusters=ThrusterParams(**thr),
        iru=IruParams(**iru),
        initial=InitialParams(**built['initial']),
        estimate=estimate,
        filter=filt,
        source_sha256=source_sha256,
        source_path=source_path,
    )


def yaml_load(stream: Any) -> Any:
    """
    Parse YAML as the ROS 2 parameter parser reads numbers.

    PyYAML follows YAML 1.1, where ``1e-5`` (no dot) is a string; ROS 2 (rcl) reads
    it as a double. This safe loader resolves such unquoted scalars as floats too, so
    that the node and the command line accept the same files.

    Parameters
    ----------
    stream : bytes, str or file
        The YAML text.

    Returns
    -------
    Any
        The parsed document.
    """
    import yaml

    global _YamlLoader
    if _YamlLoader is None:
        class _Loader(yaml.SafeLoader):
            pass

        _Loader.add_implicit_resolver(
            'tag:yaml.org,2002:float',
            re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
            list('-+0123456789.'))
        _YamlLoader = _Loader
    return yaml.load(stream, Loader=_YamlLoader)  # noqa: S506 - a SafeLoader subclass


_YamlLoader: Any = None


def load_params(path: str | Path, node_name: str = 'kew_estimator') -> Params:
    """
    Load and validate a ROS 2 parameter file.

    Parameters
    ----------
    path : str or Path
        YAML file with ``<node_name>: ros__parameters: ...`` (``/**`` and
        ``/<node_name>`` are accepted as the node key too, as ROS 2 does).
    node_name : str
        Node whose parameters are read.

    Returns
    -------
    Params
        The validated parameters.

    Raises
    ------
    ParamError
        When the file cannot be read or parsed, or a key is refused.
    """
    import yaml

    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ParamError(f'{p}: cannot read parameter file ({exc.strerror})') from None
    try:
        doc = yaml_load(raw)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else 'invalid YAML'
        raise ParamError(f'{p}: not valid YAML ({first})') from None
    if not isinstance(doc, Mapping):
        raise ParamError(f'{p}: expected a mapping with a {node_name} key')
    node = None
    for key in (node_name, f'/{node_name}', '/**'):
        if key in doc:
            node = doc[key]
            break
    if node is None:
        raise ParamError(f'{node_name}: no such node key in {p}')
    if not isinstance(node, Mapping) or 'ros__parameters' not in node:
        raise ParamError(f'{node_name}.ros__parameters: missing in {p}')
    return params_from_mapping(node['ros__parameters'] or {},
                               source_sha256=hashlib.sha256(raw).hexdigest(),
                               source_path=str(p))
