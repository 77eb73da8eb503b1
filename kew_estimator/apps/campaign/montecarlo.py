# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator monte-carlo SPEC --out DIR``: N simulated flights, drawn, flown and reduced.

The spec (YAML) names the vehicle's parameter file, the number of flights, a seed and
the dispersions; every dispersed quantity is a number (fixed) or a distribution
``{normal: [mean, sd]}``, ``{uniform: [low, high]}`` or ``{choice: [a, b, ...]}``::

    params: ../config/reference.yaml   # simulated and reduced with (relative to the spec)
    flights: 200
    seed: 2026
    duration: 10.0                     # s
    case: '3'                          # simulator preset: exact, 1, 2 or 3
    truth:                             # any ICD parameter state; the others: seed values
      x_cg: {normal: [0.0, 0.005]}
      y_cg: {normal: [0.0, 0.005]}
      dtheta1: {uniform: [-0.02, 0.02]}
      dphi1: {uniform: [-0.02, 0.02]}
    thrust_error: 0.03                 # half-width of the per-thruster level error
    divert_jitter: 0.001               # s, half-width of the per-edge valve timing error
    acs_jitter: 0.0005                 # s
    gyro_noise: 0.0005                 # rad/s per sample
    accel_noise: 0.005                 # m/s^2 per sample
    vibration: {uniform: [0.5, 1.5]}   # scale of the bending modes' excitation (0: none)
    iru_lag: {uniform: [0.0015, 0.0025]}  # s, the true IRU time constant
    reduce_params: null                # reduce with another parameter file

Flight ``i`` draws from its own stream, ``SeedSequence(seed, spawn_key=(i,))``, in a
fixed order of the spec's keys, on the client before anything runs: the draw is the
same whatever the number of workers or the order they finish in. What was drawn is
written first, as ``DIR/manifest.json`` (each entry's ``draw``), so that ``kew-estimator
campaign DIR/manifest.json --out DIR2 --params OTHER.yaml`` reduces the same flights
with another filter tuning. Each flight is then simulated by
:func:`kew_estimator.simulate_flight` on a worker into ``DIR/bags/<id>`` (with
``<id>.truth.json``; moved into place whole) and reduced like a manifest flight.
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any, Optional, Sequence

from kew_estimator.apps.campaign.flights import (PARAMETER_STATES, failed_row, is_done,
                                                 one_line, reduce_flight, flight_dir, flight_row)
from kew_estimator.apps.campaign.manifest import Flight

PROG = 'kew-estimator monte-carlo'
MANIFEST_NAME = 'manifest.json'
BAGS = 'bags'
PARTIAL = '.partial'
#: dispersed simulator options (spec key -> SimOptions field), drawn in this order
OPTION_KEYS = ('duration', 'thrust_error', 'divert_jitter', 'acs_jitter', 'gyro_noise',
               'accel_noise', 'vibration', 'iru_lag')
CASES = ('exact', '1', '2', '3')
#: largest number of flights of one spec
MAX_FLIGHTS = 1_000_000


class SpecError(ValueError):
    """A Monte Carlo spec was refused; one line naming the file and the key."""


def _check_distribution(value: Any, key: str, where: str) -> None:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise SpecError(f'{where}: {key}: not a finite number')
        return
    if not isinstance(value, dict) or len(value) != 1:
        raise SpecError(f'{where}: {key}: expected a number or one of '
                        '{normal: [mean, sd]}, {uniform: [low, high]}, {choice: [...]}')
    (kind, args), = value.items()
    if kind not in ('normal', 'uniform', 'choice') or not isinstance(args, list) or not args:
        raise SpecError(f'{where}: {key}: unknown distribution {kind!r} or no arguments')
    if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
               for a in args):
        raise SpecError(f'{where}: {key}: {kind} takes finite numbers')
    if kind in ('normal', 'uniform') and len(args) != 2:
        raise SpecError(f'{where}: {key}: {kind} takes two numbers')
    if kind == 'normal' and args[1] < 0 or kind == 'uniform' and args[1] < args[0]:
        raise SpecError(f'{where}: {key}: {kind}{args} is empty or has a negative spread')


def draw(value: Any, rng: Any) -> float:
    """
    Draw one number from a spec value.

    Parameters
    ----------
    value : number or dict
        Fixed number, or ``{normal|uniform|choice: [...]}``.
    rng : numpy.random.Generator

    Returns
    -------
    float
    """
    if not isinstance(value, dict):
        return float(value)
    (kind, args), = value.items()
    if kind == 'normal':
        return float(rng.normal(args[0], args[1]))
    if kind == 'uniform':
        return float(rng.uniform(args[0], args[1]))
    return float(args[int(rng.integers(len(args)))])


def load_spec(path: str | Path) -> dict[str, Any]:
    """
    Read and check a Monte Carlo spec.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The spec with ``params`` (and ``reduce_params``) resolved against its folder.

    Raises
    ------
    SpecError
    """
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise SpecError(f'{path}: cannot read the spec ({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        raise SpecError(f'{path}: not valid YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(spec, dict):
        raise SpecError(f'{path}: expected a mapping')
    known = {'params', 'reduce_params', 'flights', 'seed', 'case', 'truth', *OPTION_KEYS}
    for key in spec:
        if key not in known:
            raise SpecError(f'{path}: unknown key {key!r}')
    for key in ('params', 'flights', 'seed'):
        if key not in spec:
            raise SpecError(f'{path}: missing {key!r}')
    n, seed = spec['flights'], spec['seed']
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_FLIGHTS:
        raise SpecError(f'{path}: flights: expected an integer 1..{MAX_FLIGHTS}')
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SpecError(f'{path}: seed: expected a non-negative integer')
    case = str(spec.setdefault('case', '3'))
    if case not in CASES:
        raise SpecError(f'{path}: case: expected one of {", ".join(CASES)}')
    spec['case'] = case
    truth = spec.setdefault('truth', {}) or {}
    if not isinstance(truth, dict):
        raise SpecError(f'{path}: truth: expected a mapping of state to distribution')
    for key, value in truth.items():
        if key not in PARAMETER_STATES:
            raise SpecError(f'{path}: truth: unknown state {key!r}')
        _check_distribution(value, f'truth.{key}', str(path))
    for key in OPTION_KEYS:
        if spec.get(key) is not None:
            _check_distribution(spec[key], key, str(path))
    base = path.resolve().parent
    for key in ('params', 'reduce_params'):
        if spec.get(key) is not None:
            if not isinstance(spec[key], str):
                raise SpecError(f'{path}: {key}: expected a path')
            spec[key] = str(base / Path(spec[key]).expanduser())
    return spec


def draw_flights(spec: dict[str, Any], out: Path) -> list[Flight]:
    """
    Draw every flight of a spec (on the client, whatever the cluster).

    Parameters
    ----------
    spec : dict
        From :func:`load_spec`.
    out : Path
        The campaign folder (the flights' bags go to ``out/bags/<id>``).

    Returns
    -------
    list of Flight
        Each with ``extra['draw']``: ``sim_seed``, ``truth`` and ``options``.
    """
    import numpy as np

    n = spec['flights']
    width = max(5, len(str(n - 1)))
    reduce_params = spec.get('reduce_params') or spec['params']
    flights = []
    for i in range(n):
        rng = np.random.default_rng(np.random.SeedSequence(spec['seed'], spawn_key=(i,)))
        sim_seed = int(rng.integers(2 ** 31))
        truth = {k: draw(spec['truth'][k], rng) for k in sorted(spec['truth'])}
        options = {k: draw(spec[k], rng) for k in OPTION_KEYS if spec.get(k) is not None}
        fid = f'mc{i:0{width}d}'
        bag = out / BAGS / fid
        flights.append(Flight(
            id=fid, bag=str(bag), params=reduce_params,
            truth=str(bag.with_name(fid + '.truth.json')),
            extra={'draw': {'index': i, 'sim_seed': sim_seed, 'case': spec['case'],
                            'params': spec['params'], 'truth': truth, 'options': options}}))
    return flights


_PARAMS: dict[str, Any] = {}


def _params(path: str) -> Any:
    """Load a parameter file once per worker process."""
    from kew_estimator import load_params

    if path not in _PARAMS:
        _PARAMS[path] = load_params(path)
    return _PARAMS[path]


def _sim_inputs(d: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Return the parameters the vehicle flies with and the simulator options of a draw."""
    opts = dict(d['options'])
    params = _params(d['params'])
    lag = opts.pop('iru_lag', None)
    if lag is not None:
        # the flown IRU's time constant; the filter keeps the parameter file's delay
        params = replace(params, iru=replace(params.iru, delay=max(0.0, lag)))
    scale = opts.pop('vibration', None)
    if scale is not None:
        from kew_estimator.sim.iru import default_vibration

        modes = tuple(replace(m, excitation=tuple(e * scale for e in m.excitation))
                      for m in default_vibration(params))
        opts.update(vibration=scale > 0, vibration_modes=modes)
    for key in ('thrust_error', 'divert_jitter', 'acs_jitter', 'gyro_noise', 'accel_noise'):
        if key in opts:
            opts[key] = max(0.0, opts[key])
    return params, opts


def simulate_bag(flight: Flight, out: str) -> tuple[float, float]:
    """
    Simulate a drawn flight into ``DIR/bags/<id>`` (whole or absent); return the time taken.

    Parameters
    ----------
    flight : Flight
        With ``extra['draw']``.
    out : str
        The campaign folder.

    Returns
    -------
    tuple of float
        Wall and CPU seconds in the simulator (0 when the bag was already there).
    """
    from kew_estimator import simulate_flight

    bag = Path(flight.bag)
    truth = bag.with_name(bag.name + '.truth.json')
    if truth.is_file() and (bag / 'metadata.yaml').is_file():
        return 0.0, 0.0
    d = flight.extra['draw']
    params, opts = _sim_inputs(d)
    tmp = Path(out) / BAGS / PARTIAL / f'{flight.id}.{os.getpid()}.{uuid.uuid4().hex[:8]}'
    tmp.mkdir(parents=True)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        simulate_flight(params, d['case'], duration=opts.pop('duration', 10.0),
                        seed=d['sim_seed'], truth=d['truth'], out=tmp / flight.id,
                        history=False, **opts)
        elapsed = (time.perf_counter() - t0, time.process_time() - c0)
        shutil.rmtree(bag, ignore_errors=True)
        os.rename(tmp / flight.id, bag)
        # the truth file last: with it, the bag is known to be whole
        os.replace(tmp / f'{flight.id}.truth.json', truth)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return elapsed


def simulate_and_reduce(flights: Sequence[Flight], out: str) -> list[dict[str, Any]]:
    """
    Simulate (unless its bag is there) and reduce each drawn flight of a batch.

    Parameters
    ----------
    flights : sequence of Flight
    out : str
        The campaign folder.

    Returns
    -------
    list of dict
        One row per flight (:func:`~.flights.flight_row`), with ``simulate_s``;
        ``elapsed_s`` and ``cpu_s`` count simulation and reduction.
    """
    rows = []
    for f in flights:
        if is_done(out, f.id):
            rows.append(dict(flight_row(f, flight_dir(out, f.id)), reduced=False))
            continue
        try:
            sim_s, sim_cpu = simulate_bag(f, out)
        except Exception as exc:   # this flight's draw alone
            rows.append(failed_row(f, f'simulation failed: {one_line(exc)}'))
            continue
        row = reduce_flight(f, out)
        row['simulate_s'] = sim_s
        row['elapsed_s'] = row.get('elapsed_s', 0.0) + sim_s
        row['cpu_s'] = row.get('cpu_s', 0.0) + sim_cpu
        rows.append(row)
    return rows


def _parser() -> argparse.ArgumentParser:
    from kew_estimator.apps.campaign.command import _Parser, add_cluster_options

    ap = _Parser(prog=PROG, description='Draw N flights from a YAML spec, simulate and reduce '
                 'each on dask.distributed, and write DIR/manifest.json (what was drawn), '
                 'DIR/campaign.csv, DIR/campaign.json and DIR/report.html.')
    ap.add_argument('spec', metavar='SPEC', help='YAML Monte Carlo spec')
    add_cluster_options(ap)
    return ap


def _write_drawn(out: Path, spec_path: str, spec: dict[str, Any],
                 flights: list[Flight]) -> None:
    """Write ``manifest.json``; refuse a folder that holds another spec's draw."""
    from kew_estimator.apps.campaign.manifest import write_manifest

    path = out / MANIFEST_NAME
    out.mkdir(parents=True, exist_ok=True)
    header = {'drawn_from': str(Path(spec_path).resolve()), 'spec': spec}
    fresh = out / f'.{MANIFEST_NAME}.new'
    write_manifest(fresh, flights, header)
    if path.is_file() and path.read_bytes() != fresh.read_bytes():
        fresh.unlink()
        raise SpecError(f'{out}: holds the flights of another draw ({path}); '
                        'use another --out')
    os.replace(fresh, path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator monte-carlo``.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after ``monte-carlo``.

    Returns
    -------
    int
        0 every flight simulated and reduced; 1 some failed or the campaign could not
        run; 2 a bad spec or usage error.
    """
    from kew_estimator.apps.campaign.command import finish, show_dashboard
    from kew_estimator.apps.campaign.runner import (CampaignError, run_campaign,
                                                    terminal_progress)

    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    out = Path(args.out)
    try:
        spec = load_spec(args.spec)
        flights = draw_flights(spec, out.resolve())
        _write_drawn(out, args.spec, spec, flights)
    except SpecError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    try:
        result = run_campaign(flights, out, scheduler=args.scheduler, workers=args.workers,
                              batch=args.batch or 1, task=simulate_and_reduce,
                              progress=terminal_progress(PROG), on_connect=show_dashboard,
                              extra={'manifest': str((out / MANIFEST_NAME).resolve()),
                                     'spec': str(Path(args.spec).resolve())})
    except CampaignError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 1
    return finish(result, args, PROG)


if __name__ == '__main__':
    sys.exit(main())
