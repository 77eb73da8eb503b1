# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Validation simulator: independent 6-DOF hover simulation writing ICD bags."""
