"""Campaigns: many captures of drawn targets, every variant on the same draws, on Dask.

A campaign file (:mod:`.spec`) names a base scenario, the variants, the number of draws and the
distributions of the target and of any scenario key. Every (draw, variant) is one task
(:mod:`.engine`), a pure function of the file, the draw index and the variant, run on a
``dask.distributed`` cluster (a ``LocalCluster`` by default). The results table, the summary per
variant and the paper's claims as paired statistics (:mod:`.stats`) go into a report
(:mod:`.report`).
"""

from .cli import add_campaign_arguments, run_campaign_cli
from .draws import Draw, draw
from .engine import CampaignOutcome, execute, run_task
from .plan import Campaign, TaskKey, load_campaign
from .spec import DEFAULT_CLAIMS, METRICS, CampaignError, CampaignSpec, ClaimSpec
from .stats import ClaimResult, bootstrap_median_ratio_ci, evaluate_claims, summarize
from .table import campaign_table, write_tables

__all__ = [
    "DEFAULT_CLAIMS",
    "METRICS",
    "Campaign",
    "CampaignError",
    "CampaignOutcome",
    "CampaignSpec",
    "ClaimResult",
    "ClaimSpec",
    "Draw",
    "TaskKey",
    "add_campaign_arguments",
    "bootstrap_median_ratio_ci",
    "campaign_table",
    "draw",
    "evaluate_claims",
    "execute",
    "load_campaign",
    "run_campaign_cli",
    "run_task",
    "summarize",
    "write_tables",
]
