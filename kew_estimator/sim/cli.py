# Copyright 2026 kew_estimator developers. Apache License 2.0.
r"""
``kew-estimator simulate``: fly a simulated hover and write an ICD bag plus truth.

Example::

    kew-estimator simulate --params config/reference.yaml --case 3 --duration 10 \\
        --seed 3 --out bags/case3 [--jitter 0.008] [--thrust-error 0.03] \\
        [--latency 0.003] [--truth x_cg=0.004,dphi1=0.0]

Exit status 0 on success, 2 with a one-line reason on stderr for bad input.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import NoReturn, Optional, Sequence

from kew_estimator.progress import ProgressLine
from kew_estimator.sim.api import simulate_flight
from kew_estimator.sim.flight import CASES, SimError, Truth


class _Parser(argparse.ArgumentParser):
    """Argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102 - argparse hook
        print(f'kew-estimator simulate: {message}', file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog='kew-estimator simulate',
                description='Simulate a closed-loop hover flight with the independent '
                            'validation simulator and write an ICD bag plus truth files.')
    p.add_argument('--params', required=True, help='ROS 2 parameter file (ICD section 6)')
    p.add_argument('--case', default='1', choices=CASES,
                   help='exact: pure-delay IRU, no errors; 1: first-order IRU lag; '
                        '2: lag + quantisation; 3: lag + quantisation + noise + vibration')
    p.add_argument('--out', required=True, help='bag directory to write (replaced)')
    p.add_argument('--duration', type=float, default=10.0, help='flight length, s')
    p.add_argument('--seed', type=int, default=0, help='seed of every random effect')
    p.add_argument('--step', type=float, default=2.0e-4, help='integration step, s')
    p.add_argument('--jitter', type=float, default=0.0,
                   help='divert timing jitter, half-width of uniform per edge, s')
    p.add_argument('--acs-jitter', type=float, default=0.0,
                   help='ACS timing jitter, half-width of uniform per edge, s')
    p.add_argument('--thrust-error', type=float, default=0.0,
                   help='per-thruster thrust-level error, half-width of uniform (fraction)')
    p.add_argument('--latency', type=float, default=0.0,
                   help='largest delivery latency added to the bag log time, s')
    p.add_argument('--truth', default='',
                   help='comma-separated NAME=VALUE overrides of the true states '
                        '(x_cg, y_cg, z_cg, dtheta1, dphi1, dpsi2, dphi2, dtheta3, dphi3, '
                        'dpsi4, dphi4); the seed values are the defaults')
    p.add_argument('--thrust-factors', default='',
                   help='8 comma-separated true thrust factors acs1..acs4,dvt1..dvt4')
    p.add_argument('--iru-lag', choices=('delay', 'first_order'), default=None,
                   help="override the case's IRU lag model")
    p.add_argument('--gyro-noise', type=float, default=None,
                   help='rad/s 1-sigma per sample (default iru.gyro_noise when noisy)')
    p.add_argument('--accel-noise', type=float, default=None,
                   help='m/s^2 1-sigma per sample (default iru.accel_noise when noisy)')
    p.add_argument('--covariance', choices=('auto', 'diagonal', 'zero'), default='auto',
                   help='Imu covariance fields')
    p.add_argument('--divert-mode', choices=('pwm', 'bang'), default='pwm',
                   help='divert-1 command law')
    p.add_argument('--start-time', type=float, default=1.765e9,
                   help='absolute stamp of the flight start, s since the epoch')
    p.add_argument('--no-history', action='store_true', help='skip the truth .npz')
    p.add_argument('-q', '--quiet', action='store_true', help='no summary line')
    return p


def _truth_overrides(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in text.split(','))):
        name, sep, value = item.partition('=')
        if not sep:
            raise SimError(f'--truth: expected NAME=VALUE, got {item!r}')
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise SimError(f'--truth: {name.strip()}: not a number: {value!r}') from None
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the ``simulate`` sub-command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program and sub-command names.

    Returns
    -------
    int
        Exit status.
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from dataclasses import replace

    from kew_estimator.core.params import ParamError, load_params
    from kew_estimator.sim.bagwriter import write_bag, write_truth
    from kew_estimator.sim.control import ControlOptions

    try:
        params = load_params(args.params)
        truth = Truth.seed_case(params).with_values(_truth_overrides(args.truth))
        if args.thrust_factors:
            try:
                tf = tuple(float(x) for x in args.thrust_factors.split(','))
            except ValueError:
                raise SimError(f'--thrust-factors: not numbers: {args.thrust_factors!r}'
                               ) from None
            if len(tf) != 8 or min(tf) < 0:
                raise SimError('--thrust-factors: expected 8 non-negative numbers')
            truth = replace(truth, thrust_factors=tf)
        over = dict(duration=args.duration, seed=args.seed, step=args.step,
                    divert_jitter=args.jitter, acs_jitter=args.acs_jitter,
                    thrust_error=args.thrust_error, latency=args.latency,
                    gyro_noise=args.gyro_noise, accel_noise=args.accel_noise,
                    covariance=args.covariance,
                    start_time_ns=int(round(args.start_time * 1e6)) * 1000,
                    control=ControlOptions(divert_mode=args.divert_mode))
        if args.iru_lag:
            over['iru_lag'] = args.iru_lag
        with ProgressLine('kew-estimator simulate', ticker=True) as line:
            line.update(f'simulating a {args.duration:g}-s flight')
            t0 = time.perf_counter()
            result = simulate_flight(params, args.case, truth=truth, **over)
            elapsed = time.perf_counter() - t0
            line.update('writing the bag')
            bag = write_bag(result, args.out)
            line.update('writing the truth')
            js, _ = write_truth(result, bag, history=not args.no_history)
    except (ParamError, SimError, ValueError) as exc:
        print(f'kew-estimator simulate: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'kew-estimator simulate: {args.out}: {exc.strerror or exc}', file=sys.stderr)
        return 2
    if not args.quiet:
        alt = -result.position[:, 2]
        print(f'{bag}: case {args.case}, {len(result.iru)} IRU samples, '
              f'{len(result.commands)} valve messages, divert-1 duty '
              f'{result.divert_duty(1):.2f}, altitude {alt.min():+.3f}..{alt.max():+.3f} m, '
              f'final mass {result.final_mass:.2f} kg, simulated in {elapsed:.2f} s; '
              f'truth {js}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
