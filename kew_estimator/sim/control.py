# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Hover flight control of the validation simulator.

Its only purpose is realistic valve-command histories, so it is the simple logic of
the seed's test vehicle: bang-bang with a deadband.

ACS (100 Hz). Per axis a switching function ``s_i = e_i + tau_i w_i`` of the attitude
error ``e`` (small-angle vector of the error quaternion against the initial attitude)
and the rate; an axis asks for torque ``-sign(s_i)`` when ``|s_i|`` exceeds its
deadband. From the ICD moment equations each ACS jet gives a torque whose signs on
(roll, pitch, yaw) are

    acs1 (-, -, -)   acs2 (+, +, -)   acs3 (-, +, +)   acs4 (+, -, +)

so a pair gives one pure axis (acs2+acs4 = +roll, acs2+acs3 = +pitch, acs3+acs4 =
+yaw and the complementary pairs the negatives), a single jet or the triple without
the opposite jet gives a three-axis corner, and no on/off set gives a pure two-axis
torque. The distribution law picks, of the 16 on/off sets, the one whose torque,
normalised by each axis's pair authority, is nearest the request (fewest jets on a tie).

Divert 1 (20 Hz frames). Altitude hold (the vehicle hovers with z down, divert 1
pushing toward body -z): ``a_up = kp (h_ref - h) - kd h' + ki int(h_ref - h)`` sets
the thrust ``m (g + a_up) / cos(tilt)`` needed; in ``pwm`` mode the frame starts with
an on command and an off command follows after the pulse width that delivers that
impulse (the valve stretches a pulse by ``off_delay - on_delay``), plus a uniform
dither so that pulse widths vary; ``bang`` mode fires whole frames when the switching
function asks for more thrust.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from kew_estimator.core.params import Params


@dataclass(frozen=True)
class ControlOptions:
    """
    Gains and limits of the hover controller.

    Attributes
    ----------
    acs_period, divert_period : float
        Command frames, s (100 Hz and 20 Hz).
    attitude_deadband : tuple of 3 float
        Deadband of the roll/pitch/yaw switching functions, rad.
    rate_time : tuple of 3 float
        tau_i weighting the rate in the switching functions, s.
    altitude_kp, altitude_kd, altitude_ki : float
        1/s^2, 1/s, 1/s^3.
    divert_mode : str
        ``pwm`` or ``bang``.
    pwm_resolution : float
        Pulse-width quantum, s.
    pwm_min : float
        Shortest pulse, s (shorter requests give none).
    pwm_dither : float
        Half-width of the uniform pulse-width dither, s.
    """

    acs_period: float = 0.01
    divert_period: float = 0.05
    attitude_deadband: tuple[float, float, float] = (0.002, 0.002, 0.002)
    rate_time: tuple[float, float, float] = (0.15, 0.3, 0.3)
    altitude_kp: float = 4.0
    altitude_kd: float = 3.2
    altitude_ki: float = 1.0
    divert_mode: str = 'pwm'
    pwm_resolution: float = 0.001
    pwm_min: float = 0.005
    pwm_dither: float = 0.006


def _subsets() -> tuple[np.ndarray, np.ndarray]:
    """All 16 on/off sets of the four ACS jets and their normalised torque signs."""
    signs = np.array([[-1, -1, -1], [1, 1, -1], [-1, 1, 1], [1, -1, 1]], dtype=float)
    sets = np.array(list(itertools.product((0, 1), repeat=4)), dtype=float)
    # a pair is the unit of authority on each axis (two jets of unit torque sign)
    torque = sets @ signs / 2.0
    return sets, torque


_SETS, _TORQUE = _subsets()


def distribute(request: np.ndarray) -> np.ndarray:
    """
    ACS distribution law: on/off set nearest a requested torque direction.

    Parameters
    ----------
    request : ndarray, shape (3,)
        Requested roll/pitch/yaw torque in units of one jet pair's authority,
        typically in {-1, 0, 1}.

    Returns
    -------
    ndarray, shape (4,)
        1.0/0.0 for acs1..acs4.
    """
    cost = np.sum((_TORQUE - request[None, :]) ** 2, axis=1) + 1e-3 * _SETS.sum(axis=1)
    return _SETS[int(np.argmin(cost))].copy()


class HoverController:
    """
    Attitude hold (ACS) and altitude hold (divert 1) from the simulator's true state.

    Parameters
    ----------
    params : Params
        Nominal vehicle and thruster values (the controller does not know the truth).
    options : ControlOptions
    q_ref : ndarray, shape (4,)
        Attitude to hold (the initial attitude).
    rng : numpy.random.Generator
        For the pulse-width dither.
    """

    def __init__(self, params: Params, options: ControlOptions, q_ref: np.ndarray,
                 rng: np.random.Generator) -> None:
        self.params = params
        self.opt = options
        if options.divert_mode not in ('pwm', 'bang'):
            raise ValueError(f"divert_mode must be 'pwm' or 'bang', got {options.divert_mode!r}")
        self.q_ref_conj = np.array([q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]])
        self.rng = rng
        self.h_int = 0.0
        self.h_ref = 0.0

    def attitude_error(self, q: np.ndarray) -> np.ndarray:
        """Small-angle attitude error of body vs reference, body axes, rad."""
        a, b, c, d = self.q_ref_conj
        w, x, y, z = q
        # q_err = q_ref^* (x) q
        ew = a * w - b * x - c * y - d * z
        ex = a * x + b * w + c * z - d * y
        ey = a * y - b * z + c * w + d * x
        ez = a * z + b * y - c * x + d * w
        sgn = 1.0 if ew >= 0 else -1.0
        return 2.0 * sgn * np.array([ex, ey, ez])

    def acs(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """
        ACS commands for one 100-Hz frame.

        Parameters
        ----------
        q : ndarray, shape (4,)
            True attitude quaternion.
        w : ndarray, shape (3,)
            True body rates, rad/s.

        Returns
        -------
        ndarray, shape (4,)
            acs1..acs4 commands.
        """
        e = self.attitude_error(q)
        s = e + np.asarray(self.opt.rate_time) * w
        db = np.asarray(self.opt.attitude_deadband)
        request = np.where(np.abs(s) > db, -np.sign(s), 0.0)
        return distribute(request)

    def divert_width(self, h: float, h_dot: float, mass: float, tilt_cos: float) -> float:
        """
        Divert-1 on-time for one 20-Hz frame.

        Parameters
        ----------
        h, h_dot : float
            Altitude (m, up = -z inertial) and its rate, m/s.
        mass : float
            kg (the controller's own mass estimate; here the true one).
        tilt_cos : float
            Cosine of the angle between body -z and inertial up.

        Returns
        -------
        float
            Commanded on-time, s, in [0, divert_period] (0 = no pulse).
        """
        o = self.opt
        th = self.params.thrusters
        g = self.params.vehicle.gravity
        frame = o.divert_period
        err = self.h_ref - h
        self.h_int = float(np.clip(self.h_int + err * frame, -2.0, 2.0))
        if o.divert_mode == 'bang':
            s = err - 0.4 * h_dot
            return frame if s > -0.002 else 0.0
        a_up = o.altitude_kp * err - o.altitude_kd * h_dot + o.altitude_ki * self.h_int
        force = mass * (g + a_up) / max(tilt_cos, 0.5)
        duty = force / th.divert_thrust[0]
        width = duty * frame - (th.divert_off_delay - th.divert_on_delay)
        width += self.rng.uniform(-o.pwm_dither, o.pwm_dither) if o.pwm_dither > 0 else 0.0
        width = round(width / o.pwm_resolution) * o.pwm_resolution
        if width < o.pwm_min:
            return 0.0
        return min(width, frame)


def tilt_cosine(q: np.ndarray) -> float:
    """Cosine between body -z and inertial -z for a body-to-inertial quaternion."""
    w, x, y, z = q
    return float(1.0 - 2.0 * (x * x + y * y))
