# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The applications: command line, reduction, report, monitor."""
