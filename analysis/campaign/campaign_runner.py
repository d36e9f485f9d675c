"""A whole campaign: its runs on the local or the Dask runner, every finished
run written to the journal as it finishes, ``resume`` from it, and the
summary (``campaign_summary``)."""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

from singularity_osc.analysis.campaign.aggregate import aggregate
from singularity_osc.analysis.campaign.dask_runner import run_dask
from singularity_osc.analysis.campaign.journal import (
    CampaignIdentity,
    TrialOutcome,
    open_journal,
    read_journal,
)
from singularity_osc.analysis.campaign.runners import (
    DEFAULT_RETRIES,
    CampaignInterrupted,
    Report,
    RunKey,
    TrialFunction,
    _check_campaign,
    run_local,
)
from singularity_osc.analysis.campaign.sampling import DEFAULT_DURATION
from singularity_osc.analysis.campaign.trial import check_variants, run_trial
from singularity_osc.core.osc import VARIANTS

_logger = logging.getLogger(__name__)


def campaign_summary(
    robot: str,
    outcomes: Sequence[TrialOutcome],
    variants: Sequence[str] | None = None,
    **extra,
) -> dict:
    """The campaign's table (``aggregate`` over the runs that have a result,
    ``variants``: the campaign's, default those of ``outcomes``) with the
    runners' counts:

    - ``trials``: the campaign's trial indices, lost runs included;
      ``runs``: its runs (trials x controllers);
    - per controller (``by_controller[variant]``): ``runs`` lost ones
      included, ``lost_runs`` (no result: their worker died on every
      attempt, or the trial function raised) and ``lost_trials`` (their
      indices), ``failed_runs`` (runs whose simulation raised, plus the lost
      ones), ``errors`` (plus one ``"trial I: reason"`` per lost run);
    - ``lost_runs``, ``failed_runs``: their sums over controllers;
      ``errors``: each controller's, as ``"variant: message"``;
    - ``retried_runs``: runs started more than once because a worker died
      under them (lost ones included).

    ``extra`` is added as is (``aggregate``'s ``extra``).
    """
    if variants is None:
        variants = check_variants({o.controller for o in outcomes})
    measured = [o.trial for o in outcomes if o.done]
    summary = aggregate(robot, measured, variants, **extra)
    summary["trials"] = len({o.index for o in outcomes})
    summary["runs"] = len(outcomes)
    for v, row in summary["by_controller"].items():
        mine = [o for o in outcomes if o.controller == v]
        lost = [o for o in mine if not o.done]
        row["runs"] = len(mine)
        row["failed_runs"] += len(lost)
        row["errors"] = [*row["errors"], *(f"trial {o.index}: {o.lost}" for o in lost)]
        row["lost_runs"] = len(lost)
        row["lost_trials"] = [o.index for o in lost]
    rows = summary["by_controller"]
    summary["lost_runs"] = sum(row["lost_runs"] for row in rows.values())
    summary["failed_runs"] = sum(row["failed_runs"] for row in rows.values())
    summary["errors"] = [f"{v}: {e}" for v, row in rows.items() for e in row["errors"]]
    summary["retried_runs"] = sum(o.attempts > 1 for o in outcomes)
    return summary


def run_campaign(
    robot: str,
    trials: int,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    variants: Sequence[str] = VARIANTS,
    workers: int | None = None,
    dask_scheduler: str | None = None,
    dask_timeout: float = 10.0,
    progress: bool = False,
    retries: int = DEFAULT_RETRIES,
    journal: Path | None = None,
    resume: bool = False,
    report: Report | None = None,
    trial: TrialFunction = run_trial,
) -> tuple[dict, list[dict]]:
    """Runs the campaign: each trial index ``0 .. trials - 1`` with each
    controller of ``variants`` (``core.osc.VARIANTS`` names, all four by
    default; the sampled task of an index is the same for all), locally or
    on Dask with ``dask_scheduler``. Returns ``(campaign_summary(...), trial
    dicts)`` (ordered by index, then variant in ``VARIANTS`` order; lost
    runs left out: they are in the summary).

    With ``journal`` (a path), every finished run is appended to it as it
    finishes (``journal.py``); with ``resume`` too, the runs already done
    there are not run again (the lost ones are), and the result is the same
    as that of an uninterrupted campaign except ``SUMMARY_RUN_KEYS`` (and
    the trials' ``TIMING_KEYS``). A journal of another campaign (other
    robot, seed, duration, trials or controllers) is refused. The summary
    also holds ``seed``, ``duration``, ``runner``, and ``wall_time_s`` and
    ``runs_per_second`` of this call's runs.

    Raises:
        CampaignInterrupted: Ctrl-C (``journal`` keeps what finished).
        CampaignError: see ``run_local`` and ``run_dask``.
        JournalError: the journal exists without ``resume``, is of another
            campaign, or is damaged.
        ValueError: a bad argument.
    """
    variants = _check_campaign(robot, trials, seed, duration, variants)
    if resume and journal is None:
        raise ValueError("resume needs a journal")
    everything = [(i, v) for i in range(trials) for v in variants]
    total = len(everything)
    before: dict[RunKey, TrialOutcome] = {}
    log = None
    if journal is not None:
        identity = CampaignIdentity.of(robot, seed, duration, trials, variants)
        log, contents = open_journal(journal, identity, resume=resume)
        wanted = set(everything)
        before = {k: o for k, o in contents.outcomes.items() if k in wanted}
        if contents.dropped_partial_line:
            (report or _logger.warning)(
                f"dropped the half-written last line of the journal {journal}"
            )
    todo = [k for k in everything if k not in before or not before[k].done]

    def carried(o: TrialOutcome) -> TrialOutcome:
        """``o`` with the attempts of the journal's lost outcome added."""
        if o.key not in before:
            return o
        return dataclasses.replace(o, attempts=o.attempts + before[o.key].attempts)

    common = dict(
        seed=seed,
        duration=duration,
        variants=variants,
        progress=progress,
        runs=todo,
        on_outcome=None if log is None else lambda o: log.write(carried(o)),
        report=report,
        trial=trial,
    )
    t0 = time.perf_counter()
    try:
        if dask_scheduler is not None:
            new = run_dask(
                robot, trials, dask_scheduler, timeout=dask_timeout, **common
            )
            runner = f"dask {dask_scheduler}"
        else:
            workers = (os.cpu_count() or 1) if workers is None else workers
            new = run_local(robot, trials, workers=workers, retries=retries, **common)
            runner = (
                f"local, {workers} worker process(es)"
                if workers
                else "local, in this process"
            )
    except CampaignInterrupted as e:
        if log is None:
            done = sum(o.done for o in e.outcomes)
        else:  # what it holds (Ctrl-C may have come between a write and its count)
            log.close()
            done = read_journal(journal).done
        raise CampaignInterrupted(e.outcomes, done, total, journal) from None
    finally:
        if log is not None:
            log.close()
    wall = time.perf_counter() - t0
    outcomes = dict(before)
    for o in new:
        outcomes[o.key] = carried(o).as_journaled()
    ordered = [outcomes[k] for k in everything]
    summary = campaign_summary(
        robot,
        ordered,
        variants,
        seed=seed,
        duration=duration,
        runner=runner,
        wall_time_s=wall,
        runs_per_second=len(new) / wall if wall > 0 else math.inf,
    )
    return summary, [o.trial for o in ordered if o.done]
