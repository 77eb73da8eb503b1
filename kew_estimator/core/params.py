# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Parameter file loading and validation (ICD section 6).

One ROS 2 parameter file serves the live node and the offline commands. Every key is
declared once, in :data:`KEYS`: section, name, type, default (none for the ICD's MUST
keys), physical bounds, unit and one line of meaning. Validation, the live node's
parameter declarations (:func:`ros_declarations`) and ``docs/parameters.md``
(:func:`parameters_markdown`) are all derived from that table. The section dataclasses
below only give the validated values typed attribute names for the code that reads
them; their fields are built from the table and must name the same keys.

The table is a small schema of this module's own rather than pydantic: the package
then needs no runtime dependency beyond PyYAML (which rclpy already brings), the same
rows must also yield ROS 2 parameter descriptors and a documentation table (glue that
pydantic would not save), and a refusal must be one line naming the key
(``vehicle.mass_initial: must be > 0, got -1``), not pydantic's multi-line report.

Files are read defensively, as they come from people and scripts: at most
:data:`MAX_FILE_BYTES`, no YAML anchors or aliases (an alias bomb expands
exponentially), at most :data:`MAX_DEPTH` levels and :data:`MAX_NODES` values, no
integer longer than :data:`MAX_NUMBER_CHARS` characters, and every value quoted in a
refusal is shortened. The node key may be ``kew_estimator``, ``/**`` or anything else
ROS 2 matches against the node's fully qualified name.
"""
from __future__ import annotations

import difflib
import hashlib
import math
import re
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from kew_estimator.icd import ACS_NAMES, DIVERT_NAMES, IN_PLANE, NODE_NAME, ROLL_PLANE
from kew_estimator.icd import VALVE_NAMES

G0 = 9.80665
#: bytes; the shipped files are under 8 kB
MAX_FILE_BYTES = 256 * 1024
#: nesting levels of a document (the shipped files need 5)
MAX_DEPTH = 32
#: scalars, lists and mappings in a document (the shipped files have under 200)
MAX_NODES = 5_000
#: characters of an integer (a 64-bit integer has at most 20 digits)
MAX_NUMBER_CHARS = 40


class ParamError(ValueError):
    """A parameter file was refused; the message names the key."""


class UnsafeYaml(yaml.YAMLError):
    """A document was refused before it was read in full (size, aliases, depth, numbers)."""


# --- the declaration table ------------------------------------------------------------

#: value kinds: a number, true/false, one of ``choices``, ``length`` numbers, a list of
#: divert thruster numbers 1..4, a list of valve names
FLOAT, BOOL, ENUM, FLOATS, THRUSTERS, VALVES = (
    'float', 'bool', 'enum', 'floats', 'thrusters', 'valves')
_REQUIRED = object()
_ROS_TYPES = {FLOAT: 'double', BOOL: 'bool', ENUM: 'string', FLOATS: 'double_array',
              THRUSTERS: 'integer_array', VALVES: 'string_array'}
_CONSTANTS = {'pi/2': math.pi / 2, 'pi': math.pi, '2pi': 2 * math.pi, '-2pi': -2 * math.pi}
_INTERVAL = re.compile(r'^([\[(])\s*(\S+)\s*,\s*(\S+)\s*([\])])$')


@dataclass(frozen=True)
class Key:
    """
    One parameter key: everything known about it, in one place.

    Attributes
    ----------
    section, name : str
        ``section.name`` is the key, e.g. ``vehicle.mass_initial``.
    kind : str
        ``float``, ``bool``, ``enum``, ``floats`` (``length`` numbers), ``thrusters``
        (divert thruster numbers 1..4) or ``valves`` (valve names).
    default : Any
        Value when the key is left out; none for the ICD's MUST keys.
    bounds : str
        Interval of every number, e.g. ``(0, 1e5]`` (``(`` excludes, ``[`` includes the
        end); empty for kinds without numbers.
    unit : str
        Unit of the numbers (empty when dimensionless).
    meaning : str
        One line.
    length : int
        Number of elements of a ``floats`` value.
    choices : tuple of str
        Accepted strings of an ``enum`` value.
    """

    section: str
    name: str
    kind: str
    default: Any = _REQUIRED
    bounds: str = ''
    unit: str = ''
    meaning: str = ''
    length: int = 0
    choices: tuple[str, ...] = ()

    @property
    def path(self) -> str:
        """The dotted key, ``section.name``."""
        return f'{self.section}.{self.name}'

    @property
    def required(self) -> bool:
        """True for the ICD's MUST keys, which have no default."""
        return self.default is _REQUIRED

    @property
    def interval(self) -> tuple[float, float, bool, bool] | None:
        """``(low, high, low included, high included)``, or None without bounds."""
        return _parse_interval(self.bounds) if self.bounds else None


def _parse_interval(text: str) -> tuple[float, float, bool, bool]:
    found = _INTERVAL.match(text)
    if found is None:
        raise ValueError(f'bad interval {text!r}')
    lo, hi = (_CONSTANTS[t] if t in _CONSTANTS else float(t) for t in found.group(2, 3))
    return lo, hi, found.group(1) == '[', found.group(4) == ']'


def _k(section: str, name: str, kind: str, default: Any, bounds: str, unit: str,
       meaning: str, **extra: Any) -> Key:
    """Shorthand of the table below: the fields in the order a reader wants them."""
    return Key(section, name, kind, default, bounds, unit, meaning, **extra)


_R = _REQUIRED
_V, _T, _I, _0, _E, _F = 'vehicle', 'thrusters', 'iru', 'initial', 'estimate', 'filter'

#: every key of the parameter file
KEYS: tuple[Key, ...] = (
    # vehicle (ICD, MUST)
    _k(_V, 'mass_initial', FLOAT, _R, '(0, 1e5]', 'kg', 'mass measured before the test'),
    _k(_V, 'mass_final', FLOAT, _R, '[0, 1e5]', 'kg',
       'mass measured after the test, below mass_initial; 0 = not measured '
       '(inertia then stays constant)'),
    _k(_V, 'inertia_initial', FLOATS, _R, '(0, 1e6]', 'kg m^2',
       'principal moments Ix, Iy, Iz before the test', length=3),
    _k(_V, 'inertia_final', FLOATS, _R, '(0, 1e6]', 'kg m^2',
       'principal moments Ix, Iy, Iz at mass_final', length=3),
    _k(_V, 'isp_divert', FLOAT, _R, '(0, 1e4]', 's', 'specific impulse of the divert thrusters'),
    _k(_V, 'isp_acs', FLOAT, _R, '(0, 1e4]', 's', 'specific impulse of the ACS thrusters'),
    _k(_V, 'acs_roll_arm', FLOAT, _R, '(0, 100]', 'm', 'Racs, roll moment arm of the ACS'),
    _k(_V, 'acs_arm', FLOAT, _R, '(0, 100]', 'm', 'Xacs, axial distance of the ACS from the c.g.'),
    _k(_V, 'acs_cant', FLOAT, _R, '[0, pi/2]', 'rad',
       'phi_acs, angle of the ACS thrust vectors from the z axis'),
    _k(_V, 'divert_arm', FLOAT, _R, '(0, 100]', 'm', 'Rdvt, radius of the divert thrusters'),
    _k(_V, 'z_cg', FLOAT, _R, '[-100, 100]', 'm',
       'z c.g. offset, used when z_cg is not estimated'),
    _k(_V, 'gravity', FLOAT, _R, '[0, 100]', 'm/s^2', 'local gravity for the attitude record'),
    # thrusters (ICD, MUST)
    _k(_T, 'divert_thrust', FLOATS, _R, '[0, 1e6]', 'N',
       'steady-state thrust F_ss of dvt1..dvt4 (at least one > 0)', length=4),
    _k(_T, 'divert_on_delay', FLOAT, _R, '[0, 1]', 's', 'divert command-to-valve delay, opening'),
    _k(_T, 'divert_off_delay', FLOAT, _R, '[0, 1]', 's', 'divert command-to-valve delay, closing'),
    _k(_T, 'divert_natural_frequency', FLOAT, _R, '(0, 1e5]', 'rad/s',
       'omega_n of the divert thrust response'),
    _k(_T, 'divert_damping', FLOAT, _R, '(0, 10]', '', 'zeta of the divert thrust response'),
    _k(_T, 'acs_thrust', FLOATS, _R, '[0, 1e6]', 'N', 'steady-state thrust F_ss of acs1..acs4',
       length=4),
    _k(_T, 'acs_on_delay', FLOAT, _R, '[0, 1]', 's', 'ACS command-to-valve delay, opening'),
    _k(_T, 'acs_off_delay', FLOAT, _R, '[0, 1]', 's', 'ACS command-to-valve delay, closing'),
    _k(_T, 'acs_natural_frequency', FLOAT, _R, '(0, 1e5]', 'rad/s',
       'omega_n of the ACS thrust response'),
    _k(_T, 'acs_damping', FLOAT, _R, '(0, 10]', '', 'zeta of the ACS thrust response'),
    # IRU (ICD, MUST)
    _k(_I, 'sample_period', FLOAT, _R, '(0, 1]', 's', 'T, IRU sample period'),
    _k(_I, 'delay', FLOAT, _R, '[0, 1]', 's',
       'IRU lag (pure delay or first-order time constant), below 10 sample periods'),
    _k(_I, 'position', FLOATS, _R, '[-100, 100]', 'm', 'r_iru from the nominal c.g., body axes',
       length=3),
    _k(_I, 'gyro_noise', FLOAT, _R, '[0, 10]', 'rad/s',
       '1-sigma gyro noise per sample; 0 = filter default'),
    _k(_I, 'accel_noise', FLOAT, _R, '[0, 1000]', 'm/s^2',
       '1-sigma accelerometer noise per sample; 0 = filter default'),
    # initial state (ICD, MUST)
    _k(_0, 'rates', FLOATS, _R, '[-100, 100]', 'rad/s',
       'p, q, r at the start of the first IRU interval', length=3),
    _k(_0, 'attitude', FLOATS, _R, '[-2pi, 2pi]', 'rad', 'phi, theta, psi at the start',
       length=3),
    # what is estimated
    _k(_E, 'divert_thrusters', THRUSTERS, (1,), '', '',
       'divert thrusters (1..4, with thrust) whose two misalignments are states'),
    _k(_E, 'z_cg', BOOL, False, '', '', 'estimate z_cg too (second-order observable only)'),
    _k(_E, 'thrust_factors', VALVES, (), '', '',
       'valves whose thrust-level factor (true / nominal thrust, state k_<valve>) is estimated'),
    _k(_E, 'iru_flex', VALVES, (), '', '',
       'valves whose structural deflection at the IRU (states flex_<valve>_x/y/z) is estimated'),
    _k(_E, 'mode', ENUM, 'full', '', '',
       "full: rates, c.g. and misalignments; rate_only: rates and one divert thruster's "
       'disturbance torque, from the gyros alone', choices=('full', 'rate_only')),
    # filter tuning
    _k(_F, 'rate_process_noise', FLOAT, 0.01, '[0, 10]', 'rad/s^2/sqrt(Hz)',
       'unmodelled angular acceleration (ACS thrust errors)'),
    _k(_F, 'cg_process_noise', FLOAT, 1.0e-4, '[0, 1]', 'm/sqrt(s)',
       'c.g. random walk while a divert thruster fires'),
    _k(_F, 'cg_process_noise_off', FLOAT, 1.0e-6, '[0, 1]', 'm/sqrt(s)',
       'c.g. random walk while none fires, at most cg_process_noise'),
    _k(_F, 'misalignment_process_noise', FLOAT, 2.0e-4, '[0, 1]', 'rad/sqrt(s)',
       'misalignment random walk'),
    _k(_F, 'initial_rate_sigma', FLOAT, 0.01, '(0, 10]', 'rad/s', 'prior 1-sigma of the rates'),
    _k(_F, 'initial_cg_sigma', FLOAT, 0.02, '(0, 10]', 'm', 'prior 1-sigma of the c.g. offsets'),
    _k(_F, 'initial_misalignment_sigma', FLOAT, 0.03, '(0, 1]', 'rad',
       'prior 1-sigma of the misalignments'),
    _k(_F, 'initial_cg', FLOATS, (0.0, 0.0), '[-10, 10]', 'm',
       'prior x_cg, y_cg (an estimated z_cg starts at vehicle.z_cg)', length=2),
    _k(_F, 'gyro_noise_default', FLOAT, 0.0005, '(0, 10]', 'rad/s',
       'gyro 1-sigma per sample when iru.gyro_noise is 0 and the message gives none'),
    _k(_F, 'accel_noise_default', FLOAT, 0.005, '(0, 1000]', 'm/s^2',
       'accelerometer 1-sigma per sample likewise'),
    _k(_F, 'gyro_model_error', FLOAT, 0.002, '[0, 10]', 'rad/s',
       'unmodelled gyro error per sample (vibration, quantisation), added to R'),
    _k(_F, 'accel_model_error', FLOAT, 0.01, '[0, 1000]', 'm/s^2',
       'unmodelled accelerometer error per sample, added to R'),
    _k(_F, 'noise_adaptation_time', FLOAT, 0.0, '[0, 1e5]', 's',
       'time constant of the covariance matching of the model errors; 0 = fixed'),
    _k(_F, 'timing_uncertainty', FLOAT, 0.002, '[0, 1]', 's',
       '1-sigma valve timing against the configured delays'),
    _k(_F, 'lag_model_error', FLOAT, 1.0, '[0, 100]', '',
       'scale of the allowance for the IRU lag having the other form; 0 = exact'),
    _k(_F, 'iru_lag', ENUM, 'first_order', '', '',
       'IRU lag model: first_order (tau = iru.delay, estimate at the stamp) or delay (the '
       "ICD's pure delay)", choices=('first_order', 'delay')),
    _k(_F, 'use_message_covariance', BOOL, True, '', '',
       "use the Imu messages' diagonal variances when present and plausible"),
    _k(_F, 'freeze_misalignment', BOOL, True, '', '',
       'seed modification 1: misalignments estimated only while their thruster fires'),
    _k(_F, 'freeze_cg', BOOL, True, '', '',
       'seed modification 2: c.g. estimated only while a divert thruster fires'),
    _k(_F, 'adaptive_switching', BOOL, True, '', '',
       'seed modification 3: freeze c.g. and misalignments on a timing mismatch'),
    _k(_F, 'switch_threshold', FLOAT, 0.10, '(0, 10]', '',
       'timing-mismatch bound, fraction of the largest estimated divert thrust'),
    _k(_F, 'switch_threshold_min', FLOAT, 20.0, '[0, 1e6]', 'N',
       'lower limit of the timing-mismatch bound'),
    _k(_F, 'thrust_on_fraction', FLOAT, 0.02, '(0, 1]', '',
       'mean thrust / F_ss above which a thruster fires in an interval'),
    _k(_F, 'gate_threshold', FLOAT, 1000.0, '[0, 1e12]', '',
       'NIS gate of one IRU sample; 0 = off'),
    _k(_F, 'gate_reset_count', FLOAT, 20.0, '(0, 1e6]', '',
       'consecutive gated samples before the rates restart (as many pass ungated then)'),
    _k(_F, 'jacobian_step', FLOAT, 1.0e-4, '(0, 0.1]', '',
       'relative central-difference half-step of the Jacobians'),
    _k(_F, 'max_gap', FLOAT, 0.5, '(0, 1e4]', 's',
       'longer gaps between IRU samples reset the rates'),
    _k(_F, 'reorder_window', FLOAT, 0.05, '[0, 10]', 's',
       'live messages are released in stamp order after this window'),
    _k(_F, 'calibrate_isp', BOOL, False, '', '',
       'offline: scale both Isp so that the integrated final mass is mass_final'),
    _k(_F, 'thrust_factor_sigma', FLOAT, 0.03, '(0, 1]', '',
       'prior 1-sigma of the thrust-level factors'),
    _k(_F, 'thrust_factor_process_noise', FLOAT, 1.0e-3, '[0, 1]', '1/sqrt(s)',
       'random walk of the thrust-level factors'),
    _k(_F, 'consider_thrust_factors', BOOL, True, '', '',
       'carry ACS and estimated-divert thrust levels as considered states'),
    _k(_F, 'iru_flex_sigma', FLOAT, 2.0e-5, '(0, 0.1]', 'rad',
       'prior 1-sigma of the structural-deflection (tilt) states'),
    _k(_F, 'iru_flex_process_noise', FLOAT, 1.0e-6, '[0, 0.1]', 'rad/sqrt(s)',
       'random walk of the structural-deflection states'),
    _k(_F, 'consider_iru_flex', BOOL, True, '', '',
       'carry the IRU tilt and elastic velocity under each estimated divert as considered states'),
    _k(_F, 'iru_flex_velocity_sigma', FLOAT, 2.0e-4, '(0, 10]', 'm/s',
       'prior 1-sigma of the considered elastic-velocity states'),
)
#: the sections of :data:`KEYS`, in file order
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(k.section for k in KEYS))
#: sections other programs validate (``node``, ``monitor``) and ROS's own key
FOREIGN_SECTIONS = ('node', 'monitor', 'use_sim_time')
#: sections whose keys the live node declares read-only (they fix the state vector and
#: describe the vehicle); the filter's tuning keys are writable
READ_ONLY_SECTIONS = (_V, _T, _I, _0, _E)
_BY_SECTION: dict[str, dict[str, Key]] = {
    s: {k.name: k for k in KEYS if k.section == s} for s in SECTIONS}


# --- validated values -------------------------------------------------------------------
# Typed attribute names for the code that reads the values; what each key means, its
# unit, default and bounds are in KEYS (and docs/parameters.md), nowhere else.

@dataclass(frozen=True)
class VehicleParams:
    """Vehicle mass properties and geometry (section ``vehicle``)."""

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
        a0, a1, a2 = ((a - b) / dm for a, b in zip(self.inertia_initial, self.inertia_final))
        return (a0, a1, a2)


@dataclass(frozen=True)
class ThrusterParams:
    """Steady thrust and valve dynamics per family (section ``thrusters``)."""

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
    """Inertial reference unit (section ``iru``)."""

    sample_period: float
    delay: float
    position: tuple[float, float, float]
    gyro_noise: float
    accel_noise: float


@dataclass(frozen=True)
class InitialParams:
    """Initial rates and attitude (section ``initial``)."""

    rates: tuple[float, float, float]
    attitude: tuple[float, float, float]


@dataclass(frozen=True)
class EstimateParams:
    """
    Which parameters are estimated (section ``estimate``).

    Lists come sorted: ``divert_thrusters`` by number, valve lists in
    :data:`VALVE_NAMES` order, without repeats.
    """

    divert_thrusters: tuple[int, ...]
    z_cg: bool
    thrust_factors: tuple[str, ...]
    iru_flex: tuple[str, ...]
    mode: str


@dataclass(frozen=True)
class FilterParams:
    """
    Filter tuning (section ``filter``), every key defaulted for the reference vehicle.

    Process noises are square roots of continuous white-noise spectral densities, so a
    random walk grows by ``noise * sqrt(dt)`` in ``dt`` seconds.
    """

    rate_process_noise: float
    cg_process_noise: float
    cg_process_noise_off: float
    misalignment_process_noise: float
    initial_rate_sigma: float
    initial_cg_sigma: float
    initial_misalignment_sigma: float
    initial_cg: tuple[float, float]
    gyro_noise_default: float
    accel_noise_default: float
    gyro_model_error: float
    accel_model_error: float
    noise_adaptation_time: float
    timing_uncertainty: float
    lag_model_error: float
    iru_lag: str
    use_message_covariance: bool
    freeze_misalignment: bool
    freeze_cg: bool
    adaptive_switching: bool
    switch_threshold: float
    switch_threshold_min: float
    thrust_on_fraction: float
    gate_threshold: float
    gate_reset_count: float
    jacobian_step: float
    max_gap: float
    reorder_window: float
    calibrate_isp: bool
    thrust_factor_sigma: float
    thrust_factor_process_noise: float
    consider_thrust_factors: bool
    iru_flex_sigma: float
    iru_flex_process_noise: float
    consider_iru_flex: bool
    iru_flex_velocity_sigma: float


_CLASSES: dict[str, type] = {_V: VehicleParams, _T: ThrusterParams, _I: IruParams,
                             _0: InitialParams, _E: EstimateParams, _F: FilterParams}


@dataclass(frozen=True)
class Params:
    """Everything the estimator needs, validated."""

    vehicle: VehicleParams
    thrusters: ThrusterParams
    iru: IruParams
    initial: InitialParams
    estimate: EstimateParams
    filter: FilterParams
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


# --- validation -----------------------------------------------------------------------

_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxstring, _SHORT.maxother = 2, 40, 40
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = _SHORT.maxset = 5


def short(value: Any, limit: int = 60) -> str:
    """
    Quote a value for a one-line message, however large or deep it is.

    Parameters
    ----------
    value : Any
        What a file or caller gave.
    limit : int
        Longest text returned.

    Returns
    -------
    str
        A ``repr`` with long strings, lists and mappings elided.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f'<an integer of about {int(value.bit_length() * 0.30103)} digits>'
    try:
        text = ' '.join(_SHORT.repr(value).split())
    except Exception:  # noqa: BLE001 - a message must never fail on the value it quotes
        text = f'<{type(value).__name__}>'
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _text(name: Any) -> str:
    """Quote a key or anchor as written (shortened), without the quotes of ``repr``."""
    if isinstance(name, str) and len(name) <= 40 and name.isprintable():
        return name
    return short(name, 40)


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f'{path}: expected a number, got {type(value).__name__} '
                         f'{short(value)}')
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise ParamError(f'{path}: expected a finite number, got {short(value)}')
    return x


def _bounded(path: str, value: Any, key: Key) -> float:
    x = _number(path, value)
    interval = key.interval
    if interval is not None:
        lo, hi, lo_in, hi_in = interval
        lo_text, hi_text = (t.strip() for t in key.bounds[1:-1].split(','))
        unit = f' {key.unit}' if key.unit else ''
        if x < lo or (x == lo and not lo_in):
            raise ParamError(f'{path}: must be {">=" if lo_in else ">"} {lo_text}{unit}, '
                             f'got {short(value)}')
        if x > hi or (x == hi and not hi_in):
            raise ParamError(f'{path}: must be {"<=" if hi_in else "<"} {hi_text}{unit}, '
                             f'got {short(value)}')
    return x


def _is_list(value: Any) -> bool:
    return (hasattr(value, '__len__') and hasattr(value, '__iter__')
            and not isinstance(value, (str, bytes, Mapping)))


def _thrusters(path: str, value: Any) -> tuple[int, ...]:
    if not _is_list(value):
        raise ParamError(f'{path}: expected a list of thruster numbers, got {short(value)}')
    out: list[int] = []
    for i, n in enumerate(value):
        if isinstance(n, bool) or not isinstance(n, (int, float)) or n not in (1, 2, 3, 4):
            raise ParamError(f'{path}[{i}]: expected 1, 2, 3 or 4, got {short(n)}')
        if int(n) in out:
            raise ParamError(f'{path}[{i}]: thruster {int(n)} listed twice')
        out.append(int(n))
    return tuple(out)


def _valves(path: str, value: Any) -> tuple[str, ...]:
    if value is None:   # what a ROS 2 parameter override makes of []
        return ()
    if not _is_list(value):
        raise ParamError(f'{path}: expected a list of valve names, got {short(value)}')
    out: list[str] = []
    for i, name in enumerate(value):
        if not isinstance(name, str) or name not in VALVE_NAMES:
            raise ParamError(f'{path}[{i}]: expected one of {", ".join(VALVE_NAMES)}, '
                             f'got {short(name)}')
        if name not in out:
            out.append(name)
    return tuple(out)


def check_value(key: Key, value: Any) -> Any:
    """
    Validate one key's value against its declaration (kind, length, bounds).

    Parameters
    ----------
    key : Key
        The declaration.
    value : Any
        What the file gave.

    Returns
    -------
    Any
        The value as the dataclasses hold it (floats, tuples).

    Raises
    ------
    ParamError
        Naming the key (and the element of a list).
    """
    path = key.path
    if key.kind == FLOAT:
        return _bounded(path, value, key)
    if key.kind == BOOL:
        if not isinstance(value, bool):
            raise ParamError(f'{path}: expected true or false, got {short(value)}')
        return value
    if key.kind == ENUM:
        if not isinstance(value, str) or value not in key.choices:
            choices = ' or '.join(repr(c) for c in key.choices)
            raise ParamError(f'{path}: expected {choices}, got {short(value)}')
        return value
    if key.kind == FLOATS:
        if not _is_list(value):
            raise ParamError(f'{path}: expected a list of {key.length} numbers, '
                             f'got {short(value)}')
        if len(value) != key.length:
            raise ParamError(f'{path}: expected {key.length} numbers, got {len(value)}')
        return tuple(_bounded(f'{path}[{i}]', e, key) for i, e in enumerate(value))
    if key.kind == THRUSTERS:
        return _thrusters(path, value)
    return _valves(path, value)


def _close(name: Any, candidates: Iterable[str]) -> str:
    """Return the declared name a misspelt one most resembles, or ''."""
    if not isinstance(name, str) or len(name) > 100:
        return ''
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return close[0] if close else ''


def _check_names(root: Mapping[str, Any]) -> None:
    """Refuse unknown sections and keys, suggesting the declared name they resemble."""
    for name in root:
        if name not in _BY_SECTION and name not in FOREIGN_SECTIONS:
            close = _close(name, SECTIONS + FOREIGN_SECTIONS)
            raise ParamError(f'unknown section `{_text(name)}`'
                             + (f' (did you mean `{close}`?)' if close else ''))
    for section in SECTIONS:
        sec = _section(root, section)
        declared = _BY_SECTION[section]
        for name in sec:
            if name in declared:
                continue
            text = f'unknown key `{section}.{_text(name)}`'
            close = _close(name, declared)
            if close:
                text += f' (did you mean `{close}`?)'
                if close not in sec and declared[close].required:
                    text += f'; {section}.{close}: missing (required by the ICD)'
            raise ParamError(text)


def _section(root: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    sec = root.get(name, {})
    if sec is None and name in (_E, _F):
        return {}
    if not isinstance(sec, Mapping):
        raise ParamError(f'{name}: expected a mapping of keys, got {short(sec)}')
    return sec


def _section_values(root: Mapping[str, Any], section: str) -> dict[str, Any]:
    sec = _section(root, section)
    out = {}
    for name, key in _BY_SECTION[section].items():
        if name in sec:
            out[name] = check_value(key, sec[name])
        elif key.required:
            raise ParamError(f'{key.path}: missing (required by the ICD)')
        else:
            out[name] = key.default
    return out


def _check_relations(v: dict[str, dict[str, Any]]) -> None:
    """Apply the rules that tie one key to another, naming the dependent key."""
    veh, thr, iru, est, filt = v[_V], v[_T], v[_I], v[_E], v[_F]
    if veh['mass_final'] != 0.0 and not veh['mass_final'] < veh['mass_initial']:
        raise ParamError('vehicle.mass_final: must be 0 (not measured) or below '
                         f'vehicle.mass_initial, got {short(veh["mass_final"])}')
    if max(thr['divert_thrust']) <= 0.0:
        raise ParamError('thrusters.divert_thrust: at least one thruster must have thrust')
    if iru['delay'] >= 10 * iru['sample_period']:
        raise ParamError(f'iru.delay: {short(iru["delay"])} s is implausible for a sample '
                         f'period of {short(iru["sample_period"])} s')
    for i, n in enumerate(est['divert_thrusters']):
        if thr['divert_thrust'][n - 1] <= 0.0:
            raise ParamError(f'estimate.divert_thrusters[{i}]: thruster {n} has zero '
                             'thrust in thrusters.divert_thrust')
    thrust = thr['acs_thrust'] + thr['divert_thrust']
    for name in ('thrust_factors', 'iru_flex'):
        for i, valve in enumerate(est[name]):
            if thrust[VALVE_NAMES.index(valve)] <= 0.0:
                raise ParamError(f'estimate.{name}[{i}]: {valve} has zero thrust')
    if est['mode'] == 'rate_only':
        if len(est['divert_thrusters']) != 1:
            raise ParamError('estimate.divert_thrusters: rate_only mode takes exactly one '
                             f'divert thruster, got {list(est["divert_thrusters"])!r}')
        if est['z_cg'] or est['thrust_factors'] or est['iru_flex']:
            raise ParamError('estimate.mode: rate_only cannot estimate z_cg, thrust '
                             'factors or IRU flex (rates cannot separate them)')
    if filt['cg_process_noise_off'] > filt['cg_process_noise']:
        raise ParamError('filter.cg_process_noise_off: must not exceed filter.cg_process_noise')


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
        raise ParamError(f'ros__parameters: expected a mapping, got {short(root)}')
    _check_names(root)
    values = {section: _section_values(root, section) for section in SECTIONS}
    _check_relations(values)
    est = values[_E]
    est['divert_thrusters'] = tuple(sorted(est['divert_thrusters']))
    for name in ('thrust_factors', 'iru_flex'):
        est[name] = tuple(v for v in VALVE_NAMES if v in est[name])
    built = {section: _CLASSES[section](**vals) for section, vals in values.items()}
    return Params(**built, source_sha256=source_sha256, source_path=source_path)


# --- reading files ----------------------------------------------------------------------

# None when PyYAML was built without libyaml: slower, as safe
_CParser: Any = getattr(getattr(yaml, 'cyaml', None), 'CParser', None)

if _CParser is not None:
    class _FastSafeLoader(yaml.composer.Composer, yaml.constructor.SafeConstructor,
                          yaml.resolver.Resolver, _CParser):
        """
        SafeLoader whose events come from libyaml's scanner and parser (C).

        The pure-Python scanner takes seconds over a file of the size cap; composing,
        resolving and constructing stay PyYAML's Python classes, so that the checks of
        :class:`_ParamLoader` see every event.
        """

        def __init__(self, stream: Any) -> None:
            _CParser.__init__(self, stream)
            yaml.composer.Composer.__init__(self)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)
else:
    _FastSafeLoader = yaml.SafeLoader  # type: ignore[misc,assignment]


class _ParamLoader(_FastSafeLoader):
    """
    A safe loader that refuses what no parameter file needs before it costs anything.

    Anchors and aliases are refused where they appear (ROS 2's own parser does not take
    them either), so an alias bomb is refused at its first anchor; nesting and the
    number of values are counted as the document is composed, so neither a deep nor a
    huge document is ever built; an integer is refused by its length before Python
    converts it. Unquoted exponent forms without a dot (``1e-5``) are floats, as ROS 2
    (rcl) reads them, although YAML 1.1 makes them strings.
    """

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0

    def _refuse(self, what: str, mark: Any) -> UnsafeYaml:
        line = f' at line {mark.line + 1}' if mark is not None else ''
        return UnsafeYaml(f'{what}{line}')

    def compose_node(self, parent: Any, index: Any) -> Any:
        event: Any = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise self._refuse(f'YAML alias `*{_text(event.anchor)}`: anchors and aliases '
                               'are not accepted', event.start_mark)
        if getattr(event, 'anchor', None) is not None:
            raise self._refuse(f'YAML anchor `&{_text(event.anchor)}`: anchors and '
                               'aliases are not accepted', event.start_mark)
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise self._refuse(f'more than {MAX_NODES} values', event.start_mark)
        nested = isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent))
        self._depth += nested
        try:
            if self._depth > MAX_DEPTH:
                raise self._refuse(f'nested deeper than {MAX_DEPTH} levels', event.start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= nested

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError, TypeError) as exc:   # e.g. a 13th month
            raise self._refuse(f'cannot read {short(node.value, 30)} as {node.tag} '
                               f'({short(str(exc), 40)})', node.start_mark) from None

    def construct_yaml_int(self, node: Any) -> Any:
        text = self.construct_scalar(node)
        if len(text) > MAX_NUMBER_CHARS:
            raise self._refuse(f'an integer of {len(text)} characters', node.start_mark)
        return super().construct_yaml_int(node)


_ParamLoader.add_constructor('tag:yaml.org,2002:int',
                             _ParamLoader.construct_yaml_int)
_ParamLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


def yaml_load(stream: Any) -> Any:
    """
    Parse a parameter file's YAML safely, reading numbers as ROS 2 does.

    Parameters
    ----------
    stream : bytes, str or binary file
        The YAML text; at most :data:`MAX_FILE_BYTES` of it.

    Returns
    -------
    Any
        The parsed document.

    Raises
    ------
    yaml.YAMLError
        Invalid YAML, or :class:`UnsafeYaml` for a document refused as too large, too
        deep or too many values, holding an anchor, alias or absurd integer.
    """
    if hasattr(stream, 'read'):
        stream = stream.read(MAX_FILE_BYTES + 1)
    if len(stream) > MAX_FILE_BYTES:
        raise UnsafeYaml(f'larger than {MAX_FILE_BYTES} bytes')
    loader = _ParamLoader(stream)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_param_file(path: str | Path) -> tuple[Any, bytes]:
    """
    Read and parse a parameter file safely.

    Parameters
    ----------
    path : str or Path
        The YAML file.

    Returns
    -------
    doc : Any
        The parsed document.
    raw : bytes
        The file's bytes (for its sha256).

    Raises
    ------
    ParamError
        One line naming the file: unreadable, too large, not YAML, or refused.
    """
    p = Path(path)
    try:
        with open(p, 'rb') as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as exc:   # ValueError: a NUL in the path
        reason = getattr(exc, 'strerror', None) or exc
        raise ParamError(f'{p}: cannot read parameter file ({reason})') from None
    if len(raw) > MAX_FILE_BYTES:
        raise ParamError(f'{p}: refused: larger than {MAX_FILE_BYTES} bytes, which no '
                         'parameter file needs')
    try:
        return yaml_load(raw), raw
    except UnsafeYaml as exc:
        raise ParamError(f'{p}: refused: {exc}') from None
    except yaml.YAMLError as exc:
        text = ' '.join(str(exc).split()) or 'invalid YAML'
        if len(text) > 160:
            text = text[:157] + '...'
        raise ParamError(f'{p}: not valid YAML ({text})') from None


def _fqn(node_name: str) -> str:
    return node_name if node_name.startswith('/') else '/' + node_name


def node_key_matches(key: Any, node_name: str) -> bool:
    """
    Tell whether a parameter file's top key applies to a node, as ROS 2 matches it.

    Parameters
    ----------
    key : Any
        The top key, e.g. ``kew_estimator``, ``/**``, ``/veh1/*``.
    node_name : str
        The node's fully qualified name (``/veh1/kew2``) or bare name (``kew2``).

    Returns
    -------
    bool
        True when ``*`` (one name token) and ``**`` (any number) make them equal.
    """
    if not isinstance(key, str):
        return False
    pattern = _fqn(key).strip('/').split('/')
    name = _fqn(node_name).strip('/').split('/')
    if len(pattern) > 16:
        return False

    def match(i: int, j: int) -> bool:
        if i == len(pattern):
            return j == len(name)
        if pattern[i] == '**':
            return any(match(i + 1, k) for k in range(j, len(name) + 1))
        return j < len(name) and pattern[i] in ('*', name[j]) and match(i + 1, j + 1)

    return match(0, 0)


def _merge(into: dict[str, Any], more: Mapping[str, Any]) -> None:
    for k, v in more.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = dict(v) if isinstance(v, Mapping) else v


def node_parameters(doc: Any, node_name: str = NODE_NAME, source: str = '') -> dict[str, Any]:
    """
    Return the ``ros__parameters`` a ROS 2 parameter file gives one node.

    Parameters
    ----------
    doc : Any
        The parsed file.
    node_name : str
        The node's name or fully qualified name.
    source : str
        The file, for messages.

    Returns
    -------
    dict
        Every matching top key's ``ros__parameters``, merged in file order.

    Raises
    ------
    ParamError
        When no top key matches the node (saying which keys there are) or a matching
        one holds no ``ros__parameters`` mapping.
    """
    if not isinstance(doc, Mapping):
        raise ParamError(f'{source}: expected a mapping with a `/**` or `{node_name}` key, '
                         f'got {short(doc)}')
    out: dict[str, Any] = {}
    matched = [k for k in doc if node_key_matches(k, node_name)]
    if not matched:
        found = ', '.join(f'`{_text(k)}`' for k in list(doc)[:3]) or 'none'
        raise ParamError(f"{source}: no parameters for node {_fqn(node_name)}: the file's "
                         f'top keys ({found}) do not match it; key the file `/**:`')
    for key in matched:
        node = doc[key]
        if not isinstance(node, Mapping) or 'ros__parameters' not in node \
                or not isinstance(node['ros__parameters'], (Mapping, type(None))):
            raise ParamError(f'{_text(key)}.ros__parameters: missing in {source}')
        _merge(out, node['ros__parameters'] or {})
    return out


def node_key_mismatch(files: Sequence[str | Path], node_name: str) -> str:
    """
    Explain why a node got no parameters from its files: their top keys do not match.

    Parameters
    ----------
    files : sequence of str or Path
        The ``--params-file`` arguments.
    node_name : str
        The node's fully qualified name.

    Returns
    -------
    str
        One line naming the files' top keys and the node, or '' when a file's top key
        matches the node (or there are no files).
    """
    keys: list[Any] = []
    for path in files:
        try:
            doc, _ = read_param_file(path)
        except ParamError:
            continue
        if not isinstance(doc, Mapping):
            continue
        if any(node_key_matches(k, node_name) for k in doc):
            return ''
        keys += list(doc)
    if not keys:
        return ''
    found = ', '.join(f'`{_text(k)}`' for k in keys[:3])
    return (f"the parameter file's top keys ({found}) do not match node "
            f'{_fqn(node_name)}; key the file `/**:`')


def load_params(path: str | Path, node_name: str = NODE_NAME) -> Params:
    """
    Load and validate a ROS 2 parameter file.

    Parameters
    ----------
    path : str or Path
        YAML file with ``/**: ros__parameters: ...`` or ``<node_name>: ...`` (any key
        ROS 2 would match against the node, see :func:`node_key_matches`).
    node_name : str
        Node whose parameters are read, bare or fully qualified.

    Returns
    -------
    Params
        The validated parameters.

    Raises
    ------
    ParamError
        When the file cannot be read or parsed, or a key is refused.
    """
    doc, raw = read_param_file(path)
    root = node_parameters(doc, node_name, str(path))
    return params_from_mapping(root, source_sha256=hashlib.sha256(raw).hexdigest(),
                               source_path=str(Path(path)))


# --- what the table gives the node and the documentation ------------------------------

@dataclass(frozen=True)
class RosDeclaration:
    """
    One ROS 2 parameter the live node declares.

    Attributes
    ----------
    name : str
        Dotted parameter name, e.g. ``vehicle.mass_initial``.
    ros_type : str
        ``double``, ``bool``, ``string``, ``double_array``, ``integer_array`` or
        ``string_array``.
    value : Any
        The validated value (lists as lists).
    default : Any
        The declared default, None for a required key.
    description : str
        Meaning and unit, one line.
    constraints : str
        Bounds (or choices) as text.
    read_only : bool
        Vehicle, thruster, IRU, initial-state and estimate keys are read-only; filter
        tuning keys are not.
    low, high : float or None
        Closed range of a scalar double (an open end is given as its limit).
    """

    name: str
    ros_type: str
    value: Any
    default: Any
    description: str
    constraints: str
    read_only: bool
    low: float | None = None
    high: float | None = None


def _constraints(key: Key) -> str:
    if key.kind == ENUM:
        return 'one of ' + ', '.join(key.choices)
    if key.kind == THRUSTERS:
        return 'distinct numbers 1..4'
    if key.kind == VALVES:
        return 'distinct names of ' + ', '.join(VALVE_NAMES)
    if not key.bounds:
        return ''
    return f'{key.bounds} {key.unit}'.rstrip()


def ros_declarations(params: Params) -> tuple[RosDeclaration, ...]:
    """
    Return the node's parameter declarations, one per key of :data:`KEYS`.

    Parameters
    ----------
    params : Params
        The validated values the node declares.

    Returns
    -------
    tuple of RosDeclaration
        In table order.
    """
    out = []
    for key in KEYS:
        value = getattr(getattr(params, key.section), key.name)
        interval = key.interval if key.kind == FLOAT else None
        unit = f' [{key.unit}]' if key.unit else ''
        out.append(RosDeclaration(
            name=key.path, ros_type=_ROS_TYPES[key.kind],
            value=list(value) if isinstance(value, tuple) else value,
            default=None if key.required else key.default,
            description=key.meaning + unit, constraints=_constraints(key),
            read_only=key.section in READ_ONLY_SECTIONS,
            low=interval[0] if interval else None, high=interval[1] if interval else None))
    return tuple(out)


def _type_text(key: Key) -> str:
    return {FLOAT: 'float', BOOL: 'bool', ENUM: 'string', FLOATS: f'{key.length} floats',
            THRUSTERS: 'list of int', VALVES: 'list of valve names'}[key.kind]


def _default_text(key: Key) -> str:
    if key.required:
        return 'required'
    d = key.default
    if isinstance(d, bool):
        return 'true' if d else 'false'
    if isinstance(d, tuple):
        return '[' + ', '.join(str(e) for e in d) + ']'
    return f'`{d}`' if isinstance(d, str) else repr(d)


def parameters_markdown() -> str:
    """
    Render ``docs/parameters.md``: one table row per key of :data:`KEYS`.

    Returns
    -------
    str
        The Markdown text (regenerate the file with
        ``python -m kew_estimator.core.params > docs/parameters.md``).
    """
    lines = [
        '# Parameter file keys',
        '',
        ('Generated from `kew_estimator/core/params.py` (`python -m '
         'kew_estimator.core.params > docs/parameters.md`); edit the table there.'),
        '',
        'Every key lives under `/**: ros__parameters:` (or `kew_estimator:`) in its section.',
        "Keys marked *required* are the ICD's (section 6); every other key may be left out.",
        ("Bounds: `(` excludes and `[` includes the end; a list's bounds hold for every "
         'element. The sections `node` and `monitor` belong to the live node and the '
         'monitor, which validate them.'),
    ]
    for section in SECTIONS:
        lines += ['', f'## `{section}`', '',
                  '| key | type | default | bounds | unit | meaning |',
                  '|---|---|---|---|---|---|']
        for key in _BY_SECTION[section].values():
            bounds = key.bounds or _constraints(key)
            cells = [f'`{key.path}`', _type_text(key), _default_text(key), bounds,
                     key.unit, key.meaning]
            lines.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(parameters_markdown(), end='')
