"""Campaigns: one scenario flown over a grid of keys and seeds, on Dask (scenarios/README.md).

spec (--vary KEY=SPEC), grid (the checked flights), task (one flight in a worker -> a row),
engine (Dask client and submission), rows (rows.csv, campaign.json, pass rates), plots.
"""

from .grid import Campaign, Flight, build_campaign
from .spec import Axis, CampaignError, parse_vary

__all__ = ["Axis", "Campaign", "CampaignError", "Flight", "build_campaign", "parse_vary"]
