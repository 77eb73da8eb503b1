# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""``python -m kew_estimator.apps.report``: the same as ``kew-estimator report``."""
import sys

from kew_estimator.apps.report.command import main

sys.exit(main())
