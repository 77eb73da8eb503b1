# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Estimate c.g. offsets and divert-thruster misalignments of a hovering KEW vehicle."""

__version__ = '0.1.0'
