# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The ROS 2 layer: the only modules that import rclpy."""
