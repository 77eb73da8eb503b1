# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The ROS-free core: numpy in, numbers out; no ROS, no file formats.

Where to start reading:

- :meth:`estimator.Estimator.process` -- the one function the live node and the
  reducer both call for each event (through :class:`ordering.CoreGuard`);
- :mod:`step` -- one filter step over one IRU interval, as the seed's named steps;
  :func:`step.updatable_states` and :func:`step.gated_update` are where a divert pulse
  ends for the filter: its misalignments become inactive and their cross-covariances
  are reset (:func:`ekf.decouple`);
- :mod:`loop` -- which IRU samples the filter takes (:func:`loop.accept_iru`) and the
  reducer's compiled batch loop over the same functions;
- :mod:`layout` -- the state layout, declared once; :mod:`params` -- the parameter
  file, one declaration per key;
- :mod:`model`, :mod:`valve`, :mod:`ekf` -- the ICD's equations as pure functions.
"""
