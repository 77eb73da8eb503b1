# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The core never stays stuck: long gaps with a valve open, and exceptions in a row."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kew_estimator.core.estimator import Estimator
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import CoreGuard, MAX_ERRORS_IN_ROW
from kew_estimator.core.params import load_params

ROOT = Path(__file__).resolve().parents[1]
PARAMS = load_params(ROOT / 'config' / 'reference.yaml')
T = PARAMS.iru.sample_period


def _guard() -> CoreGuard:
    return CoreGuard(lambda: Estimator(PARAMS), sample_period=T)


def _hover(guard: CoreGuard, t: float, n: int) -> float:
    """Feed ``n`` quiet samples with every valve closed; return the next stamp."""
    for _ in range(n):
        guard.process(ValveCommand(t, (('acs1', 0.0),)))
        guard.process(IruSample(t + 0.5 * T, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        t += T
    return t


@pytest.mark.parametrize('gap', [2.0, 8.0, 14.0])
def test_acs_valve_held_open_across_a_long_gap_does_not_stick_the_filter(gap):
    """The seed-reported trap: rates coasted with a valve open overflowed every later step."""
    guard = _guard()
    t = _hover(guard, 100.0, 100)
    guard.process(ValveCommand(t, (('acs1', 1.0),)))          # held open, then silence
    t += gap
    used = 0
    for _ in range(50):
        used += guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))) is not None
        t += T
    est = guard.estimator
    assert used == 50
    assert not guard.errors and est.stats.rejected['estimator_error'] == 0
    assert np.isfinite(est.x).all() and np.isfinite(est.P).all()
    assert np.abs(est.x[:3]).max() < 1.0                      # rates from the samples
    assert any(reason == 'gap' for _, reason in est.stats.resets)
    # the mass went on being consumed across the gap by the open valve
    assert est.mass < PARAMS.vehicle.mass_initial


def test_a_run_of_exceptions_restarts_the_core(monkeypatch):
    """A finite state that no step can continue from is a restart, not a stuck filter."""
    guard = _guard()
    t = _hover(guard, 100.0, 50)
    calls = {'n': 0}
    real = Estimator._step

    def broken(self, *args):
        calls['n'] += 1
        raise np.linalg.LinAlgError('Array must not contain infs or NaNs')

    monkeypatch.setattr(Estimator, '_step', broken)
    for _ in range(MAX_ERRORS_IN_ROW - 1):
        guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        t += T
    assert guard.restarts == 0
    guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    t += T
    assert guard.restarts == 1
    assert guard.estimator.stats.resets[-1][1] == 'repeated_errors'
    assert guard.estimator.stats.rejected['estimator_error'] == MAX_ERRORS_IN_ROW
    monkeypatch.setattr(Estimator, '_step', real)
    t = _hover(guard, t, 20)
    assert guard.estimator.stats.processed > 50            # and it estimates again


def test_errors_apart_do_not_restart(monkeypatch):
    """Isolated bad samples are rejections: the run resets with every sample used."""
    guard = _guard()
    t = _hover(guard, 100.0, 30)
    real = Estimator._step
    for _ in range(3 * MAX_ERRORS_IN_ROW):
        monkeypatch.setattr(Estimator, '_step', lambda self, *a: 1 / 0)
        guard.process(IruSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        t += T
        monkeypatch.setattr(Estimator, '_step', real)
        t = _hover(guard, t, 1)
    assert guard.restarts == 0
    assert guard.errors['ZeroDivisionError'] == 3 * MAX_ERRORS_IN_ROW



def test_parameter_estimation_can_be_held_and_resumed():
    """The operator's switch: held, c.g. and misalignments stay; the rates go on."""
    from helpers import self_flight

    events = self_flight(PARAMS, duration=2.0, seed=2, noise=True)
    est = Estimator(PARAMS)
    names = PARAMS.state_names
    params_i = [names.index(s) for s in PARAMS.parameter_names]
    half = len(events) // 2
    for ev in events[:half]:
        est.process(ev)
    est.set_parameter_estimation(False)
    assert not est.parameter_estimation
    before, rates = est.x[params_i].copy(), est.x[:3].copy()
    modes = set()
    for ev in events[half:]:
        rec = est.process(ev)
        if rec is not None:
            modes.add(rec.mode)
            assert not rec.active[params_i].any()
    np.testing.assert_array_equal(est.x[params_i], before)
    assert not np.array_equal(est.x[:3], rates)
    assert 'active' not in modes
    est.set_parameter_estimation(True)
    assert est.parameter_estimation
    resumed = Estimator(PARAMS)
    for ev in events:
        resumed.process(ev)
    assert not np.array_equal(resumed.x[params_i], before)
