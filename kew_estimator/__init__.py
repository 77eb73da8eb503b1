# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Estimate c.g. offsets and divert-thruster misalignments of a hovering KEW vehicle.

The Python interface, for scripts and notebooks (the commands call the same)::

    import kew_estimator as kew
    params = kew.load_params('config/reference.yaml')
    summary = kew.reduce_bag('bags/case3', params, 'out/case3')
    print(summary.final['x_cg'], summary.sigma['x_cg'], summary.samples['processed'])

- :func:`load_params`: read and validate a ROS 2 parameter file -> :class:`Params`;
- :func:`reduce_bag`: replay a bag through the filter, write the outputs of
  ``kew-estimator reduce`` -> :class:`Summary`;
- :func:`run_estimator`: the same filter over events in stamp order
  (:class:`IruSample`, :class:`ValveCommand`) -> a list of :class:`Record`;
- :func:`simulate_flight`: fly the validation simulator (optionally writing a bag).

Failures raise :class:`ParamError`, :class:`BagError`, :class:`OutputError` or
:class:`ReduceError`, each with a one-line message naming the file, key or topic.

Names are imported on first use, so ``import kew_estimator`` stays cheap and never
imports rclpy.
"""
from __future__ import annotations

from importlib import import_module
from typing import Any, TYPE_CHECKING

__version__ = '0.1.0'

#: public name -> module that defines it
_EXPORTS = {
    'load_params': 'kew_estimator.core.params',
    'Params': 'kew_estimator.core.params',
    'ParamError': 'kew_estimator.core.params',
    'IruSample': 'kew_estimator.core.events',
    'ValveCommand': 'kew_estimator.core.events',
    'Record': 'kew_estimator.core.events',
    'run_estimator': 'kew_estimator.core.replay',
    'reduce_bag': 'kew_estimator.apps.reduce',
    'Summary': 'kew_estimator.apps.reduce',
    'ReduceError': 'kew_estimator.apps.reduce',
    'BagError': 'kew_estimator.io.bagio',
    'OutputError': 'kew_estimator.io.writers',
    'simulate_flight': 'kew_estimator.sim.api',
}

__all__ = [
    'BagError', 'IruSample', 'OutputError', 'ParamError', 'Params', 'Record', 'ReduceError',
    'Summary', 'ValveCommand', '__version__', 'load_params', 'reduce_bag', 'run_estimator',
    'simulate_flight',
]

if TYPE_CHECKING:
    from kew_estimator.apps.reduce import reduce_bag, ReduceError, Summary
    from kew_estimator.core.events import IruSample, Record, ValveCommand
    from kew_estimator.core.params import load_params, ParamError, Params
    from kew_estimator.core.replay import run_estimator
    from kew_estimator.io.bagio import BagError
    from kew_estimator.io.writers import OutputError
    from kew_estimator.sim.api import simulate_flight


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(module), name)
    globals()[name] = value          # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    """List the module's names with the lazily imported ones."""
    return sorted(set(globals()) | set(_EXPORTS))
