# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Duck-typed conversion between ROS messages and the estimator core events/records."""
