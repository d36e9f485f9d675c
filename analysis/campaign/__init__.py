"""A randomised campaign of short closed-loop runs through singular
neighbourhoods: ``sampling`` draws trial ``index`` of campaign ``seed``
reproducibly, ``trial`` simulates and measures it with one controller
variant (``analysis.metrics``; each trial runs with each of the campaign's
variants, on the same task), ``sign_flips`` checks the classifier's
verdicts under SVD sign flips, ``aggregate`` makes the campaign's table (per
variant), ``runners`` runs the runs in local worker processes and ``dask_runner`` on
a Dask cluster (both surviving dead workers), ``campaign_runner`` runs a
whole campaign, and ``journal`` keeps every finished run
on disk for ``--resume``."""

from singularity_osc.analysis.campaign.aggregate import (
    CONTROLLER_SUMMARY_KEYS,
    SUMMARY_KEYS,
    aggregate,
    aggregate_runs,
)
from singularity_osc.analysis.campaign.campaign_runner import (
    campaign_summary,
    run_campaign,
)
from singularity_osc.analysis.campaign.dask_runner import run_dask
from singularity_osc.analysis.campaign.journal import (
    CampaignIdentity,
    JournalError,
    JournalExists,
    TrialOutcome,
    open_journal,
    read_journal,
)
from singularity_osc.analysis.campaign.runners import (
    DEFAULT_RETRIES,
    SUMMARY_RUN_KEYS,
    CampaignError,
    CampaignInterrupted,
    run_local,
)
from singularity_osc.analysis.campaign.sampling import (
    DEFAULT_DURATION,
    TrialSpec,
    sample_trial,
    trial_trajectory,
)
from singularity_osc.analysis.campaign.trial import (
    TIMING_KEYS,
    check_variants,
    run_trial,
)

__all__ = [
    "CONTROLLER_SUMMARY_KEYS",
    "DEFAULT_DURATION",
    "DEFAULT_RETRIES",
    "SUMMARY_KEYS",
    "SUMMARY_RUN_KEYS",
    "TIMING_KEYS",
    "CampaignError",
    "CampaignIdentity",
    "CampaignInterrupted",
    "JournalError",
    "JournalExists",
    "TrialOutcome",
    "TrialSpec",
    "aggregate",
    "aggregate_runs",
    "campaign_summary",
    "check_variants",
    "open_journal",
    "read_journal",
    "run_campaign",
    "run_dask",
    "run_local",
    "run_trial",
    "sample_trial",
    "trial_trajectory",
]
