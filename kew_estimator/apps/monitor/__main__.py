# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""``python -m kew_estimator.apps.monitor``: the same as ``kew-estimator monitor``."""
import sys

from kew_estimator.apps.monitor.command import main

sys.exit(main())
