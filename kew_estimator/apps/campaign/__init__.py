# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Campaigns: many flights reduced, or simulated and reduced, on dask.distributed.

- ``kew-estimator campaign MANIFEST --out DIR`` (:mod:`.command`, ICD section 8): every
  flight of a manifest (:mod:`.manifest`) reduced by
  :func:`kew_estimator.reduce_bag` on a worker (:mod:`.flights`) into
  ``DIR/flights/<id>/``, ``DIR/campaign.csv`` and ``DIR/campaign.json`` written from
  the results (:mod:`.runner`, :mod:`.stats`), ``DIR/report.html`` (:mod:`.report`);
- ``kew-estimator monte-carlo SPEC --out DIR`` (:mod:`.montecarlo`): N flights drawn
  from a YAML spec, each simulated by :func:`kew_estimator.simulate_flight` and reduced
  on a worker, with the manifest of what was drawn, for ``campaign`` to re-reduce.

The user page is ``docs/campaign.md``.
"""
from kew_estimator.apps.campaign.command import main
from kew_estimator.apps.campaign.manifest import Flight, load_manifest, ManifestError
from kew_estimator.apps.campaign.runner import CampaignError, CampaignResult, run_campaign

__all__ = ['CampaignError', 'CampaignResult', 'Flight', 'ManifestError', 'load_manifest',
           'main', 'run_campaign']
