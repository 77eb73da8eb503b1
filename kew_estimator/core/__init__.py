# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The ROS-free core: numpy in, numbers out; no ROS, no file formats."""
