# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The validation simulator's entry: :func:`simulate_flight`, for the command line and notebooks.

``kew-estimator simulate`` (:mod:`kew_estimator.sim.cli`) calls it with the options of
its flags; ``simulate_flight(params, '3', duration=10, seed=3, out='bags/case3')`` does
what ``kew-estimator simulate --case 3 --duration 10 --seed 3 --out bags/case3`` does.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, Optional

from kew_estimator.core.params import load_params, Params
from kew_estimator.sim.flight import SimError, SimOptions, SimResult, simulate, Truth


def simulate_flight(params: Params | str | Path, case: str = '1', *, duration: float = 10.0,
                    seed: int = 0, truth: Optional[Truth | Mapping[str, float]] = None,
                    out: Optional[str | Path] = None, history: bool = True,
                    **options: Any) -> SimResult:
    """
    Fly one simulated hover; optionally write it as an ICD bag with its truth files.

    Parameters
    ----------
    params : Params or str or Path
        The parameters (``load_params``) or their ROS 2 parameter file.
    case : str
        ``exact`` (pure-delay IRU, no errors), ``1`` (first-order IRU lag), ``2`` (lag
        and quantisation) or ``3`` (lag, quantisation, noise and vibration).
    duration : float
        Flight length, s.
    seed : int
        Seeds every random effect: the same seed gives the same flight, to the bit.
    truth : Truth or mapping, optional
        The true c.g. offset and misalignments: a :class:`~kew_estimator.sim.flight.Truth`,
        or ICD state names and values that replace the seed paper's; by default the
        seed paper's (``z_cg`` from the parameter file).
    out : str or Path, optional
        Write the bag here (a rosbag2 directory, replaced) with ``<out>.truth.json``
        beside it, as ``kew-estimator simulate --out`` does.
    history : bool
        With ``out``, also write the truth histories ``<out>.truth.npz``.
    **options
        Any other :class:`~kew_estimator.sim.flight.SimOptions` field (``step``,
        ``divert_jitter``, ``thrust_error``, ``latency``, ``control``, ...).

    Returns
    -------
    SimResult
        With ``bag`` and ``truth_file`` set when ``out`` was given.

    Raises
    ------
    SimError
        For a refused or unknown option (the message names it).
    ParamError
        For a refused parameter file.
    """
    if not isinstance(params, Params):
        params = load_params(params)
    known = {f.name for f in fields(SimOptions)}
    for name in options:
        if name not in known:
            raise SimError(f'{name}: unknown simulation option')
    opt = SimOptions.for_case(case, duration=duration, seed=seed, **options)
    if truth is None or isinstance(truth, Truth):
        flown = truth
    else:
        flown = Truth.seed_case(params).with_values(dict(truth))
    result = simulate(params, opt, flown)
    if out is not None:
        from kew_estimator.sim.bagwriter import write_bag, write_truth

        result.bag = write_bag(result, out)
        result.truth_file, _ = write_truth(result, result.bag, history=history)
    return result


__all__ = ['simulate_flight']
