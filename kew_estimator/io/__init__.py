# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Bag reading and output writing (rosbags, mcap)."""
