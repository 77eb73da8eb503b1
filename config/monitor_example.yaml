# Copyright 2026 kew_estimator developers. Apache License 2.0.
# Go/no-go tolerances for the live monitor (kew-estimator monitor): an example to copy.
#
# The monitor section sits under ros__parameters, beside estimate: and filter:, in the
# parameter file the node runs with (keyed `/**:` or `kew_estimator:`):
#
#   /**:
#     ros__parameters:
#       estimate: {...}
#       monitor:
#         tolerance: {...}
#
# or stays in a file of its own, like this one, given after the vehicle's file:
#
#   kew-estimator monitor --params config/reference.yaml --params config/monitor_example.yaml
#
# (later files win, as with ROS 2's repeated --params-file). The node's own checks accept
# the section and do not use it.
#
# A parameter is GO when |estimate - nominal| + k*sigma <= tolerance, NO-GO when
# |estimate - nominal| - k*sigma > tolerance, MARGINAL in between. Values are SI (m, rad),
# as the estimates; the page shows them in mm and mrad. The numbers below are examples
# (c.g. within 10 mm, misalignments within 20 mrad): set your test plan's bands.
/**:
  ros__parameters:
    monitor:
      tolerance:        # allowed |estimate - nominal| per state
        x_cg: 0.01      # m
        y_cg: 0.01      # m
        dtheta1: 0.02   # rad
        dphi1: 0.02     # rad
      nominal:          # optional centre of each band (default 0)
        x_cg: 0.0
        y_cg: 0.0
      sigma_factor: 3.0 # optional k of the k-sigma test (default 3)
