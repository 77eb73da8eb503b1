# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The campaign report (placeholder until written)."""


def write_campaign_report(out):
    """Write nothing yet."""
    return None
