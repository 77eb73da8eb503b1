# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Validation simulator: independent 6-DOF hover simulation writing ICD bags.

It shares no model code with the estimator (only the parameter loader), so that the
estimator is validated against independently written physics, as in the seed paper.
"""
from kew_estimator.sim.bagwriter import to_events, truth_dict, write_bag, write_truth
from kew_estimator.sim.control import ControlOptions
from kew_estimator.sim.flight import (CASES, CommandRecord, IruRecord, SimError, SimOptions,
                                      SimResult, Truth, TRUTH_STATES, simulate)
from kew_estimator.sim.iru import VibrationMode, default_vibration
from kew_estimator.sim.api import simulate_flight

__all__ = [
    'CASES', 'CommandRecord', 'ControlOptions', 'IruRecord', 'SimError', 'SimOptions',
    'SimResult', 'TRUTH_STATES', 'Truth', 'VibrationMode', 'default_vibration', 'simulate',
    'simulate_flight', 'to_events', 'truth_dict', 'write_bag', 'write_truth',
]
