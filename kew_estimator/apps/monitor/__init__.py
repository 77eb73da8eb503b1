# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator monitor``: the live web page for the test conductor.

A small HTTP server (standard library ``ThreadingHTTPServer``, :mod:`.server`) and an
rclpy subscriber in a background executor thread
(:mod:`kew_estimator.ros.monitor_bridge`). The subscriber keeps the node's outputs
(ICD section 5 and the README's further topics) in a :class:`MonitorState`
(:mod:`.state`):

- ``/kew/estimate/state`` (``sensor_msgs/JointState``: position = estimate,
  velocity = 1σ): the latest estimate and its history over the flight, decimated to
  ``--history-rate``;
- ``/kew/estimate/cg`` (``geometry_msgs/PointStamped``): the ICD c.g. as published;
- ``/diagnostics``: the ``kew_estimator: filter`` status (filter mode, σ, counters and
  the node's input health) and the ``kew_estimator: inputs`` status.

The page (``static/``: ``index.html``, ``monitor.css``, ``monitor.js``) polls
``/api/state`` every 100 ms (JSON, incremental history via ``?since=SEQ&flight=ID``)
and draws each estimated state with its σ band in the display unit of its kind
(:func:`kew_estimator.icd.state_kind`, sent as ``kinds``), the filter mode as a banner,
input health, and a go/no-go verdict against the tolerances of the parameter file's
optional ``monitor`` section (:mod:`.config`; ``config/monitor_example.yaml`` is an
example, which may also be given as a second ``--params``). The section goes under the
node's ``ros__parameters``::

    kew_estimator:
      ros__parameters:
        monitor:
          tolerance: {x_cg: 0.01, y_cg: 0.01, dtheta1: 0.02, dphi1: 0.02}  # m, rad
          nominal: {x_cg: 0.0}       # optional centre of each band (default 0)
          sigma_factor: 3.0          # optional, the k of the k-sigma test (default 3)

A parameter is GO when ``|estimate - nominal| + k·σ <= tolerance``, NO-GO when
``|estimate - nominal| - k·σ > tolerance`` (or the estimate is not finite), and
MARGINAL (not yet decided) in between; the overall verdict is NO-GO if any parameter
is, GO when all are.

Security: bound to 127.0.0.1 by default (``--host`` exposes it on the range network);
only GET/HEAD of the fixed :data:`ASSETS` (read once from the package) and
``/api/state`` are served, every other path is 404 and no path from a request is ever
opened or executed. While bound to a loopback address the ``Host`` header must name a
loopback host (DNS rebinding).
"""
from kew_estimator.apps.monitor.command import DEFAULT_PORT, main
from kew_estimator.apps.monitor.config import (DEFAULT_SIGMA_FACTOR, ICD_STATES, NODE_NAME,
                                               MonitorConfig, MonitorConfigError, assess,
                                               load_monitor_config, load_monitor_configs,
                                               monitor_config)
from kew_estimator.apps.monitor.server import (ASSETS, MonitorHandler, MonitorServer,
                                               _host_of, _is_loopback)
from kew_estimator.apps.monitor.state import (FILTER_STATUS, INPUTS_STATUS, LEVELS,
                                              NEW_FLIGHT_GAP_S, RATE_STATES, MonitorState,
                                              banner, display_kinds, filter_rows,
                                              flight_time_text, health_rows, input_ended,
                                              utc_text, verdicts)

__all__ = ['ASSETS', 'DEFAULT_PORT', 'DEFAULT_SIGMA_FACTOR', 'FILTER_STATUS', 'ICD_STATES',
           'INPUTS_STATUS', 'LEVELS', 'NEW_FLIGHT_GAP_S', 'NODE_NAME', 'RATE_STATES',
           'MonitorConfig', 'MonitorConfigError', 'MonitorHandler', 'MonitorServer',
           'MonitorState', '_host_of', '_is_loopback', 'assess', 'banner', 'display_kinds',
           'filter_rows', 'flight_time_text', 'health_rows', 'input_ended',
           'load_monitor_config', 'load_monitor_configs', 'main', 'monitor_config', 'utc_text',
           'verdicts']
