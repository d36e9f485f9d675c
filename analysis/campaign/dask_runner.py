"""Running a campaign's runs on a Dask cluster (``dask.distributed``, an
optional extra imported only here): the scheduler reschedules the runs of a
worker that dies (up to its ``distributed.scheduler.allowed-failures``, then
``KilledWorker``: the run is lost), and every finished run is handed on as
it finishes (``runners`` has the local runner and what both share).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence

from singularity_osc.analysis.campaign.journal import TrialOutcome, run_name
from singularity_osc.analysis.campaign.runners import (
    DASK_INSTALL_HINT,
    CampaignError,
    CampaignInterrupted,
    Report,
    RunKey,
    TrialFunction,
    _check_campaign,
    _check_runs,
    _Finisher,
    _raised,
)
from singularity_osc.analysis.campaign.sampling import DEFAULT_DURATION
from singularity_osc.analysis.campaign.trial import run_trial
from singularity_osc.analysis.progress import progress_bar
from singularity_osc.core.osc import VARIANTS

_logger = logging.getLogger(__name__)


def _import_dask():
    try:
        from dask import distributed
    except ImportError:
        raise CampaignError(
            f"--dask-scheduler needs dask.distributed; install it with "
            f"{DASK_INSTALL_HINT}"
        ) from None
    return distributed


def _event_loop_running() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


async def _probe(distributed, address: str, timeout: float) -> None:
    """Opens and closes one connection to ``address`` (raises if it fails)."""
    args = distributed.Security().get_connection_args("client")
    comm = await distributed.comm.connect(address, timeout=timeout, **args)
    await comm.close()


def _times_lost(client, key) -> int | None:
    """How many workers died while the scheduler had task ``key`` on them
    (its ``TaskState.suspicious``), or None when the scheduler cannot say
    (e.g. ``distributed.scheduler.pickle`` is off)."""

    # Defined here so that it is pickled by value: the scheduler needs no
    # copy of this package.
    def suspicious(dask_scheduler, key):
        ts = dask_scheduler.tasks.get(key)
        return None if ts is None else ts.suspicious

    try:
        return client.run_on_scheduler(suspicious, key=key)
    except Exception:
        return None


def run_dask(
    robot: str,
    trials: int,
    address: str,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    variants: Sequence[str] = VARIANTS,
    progress: bool = False,
    timeout: float = 10.0,
    runs: Sequence[RunKey] | None = None,
    on_outcome: Callable[[TrialOutcome], None] | None = None,
    report: Report | None = None,
    trial: TrialFunction = run_trial,
) -> list[TrialOutcome]:
    """The ``trial`` calls of ``run_local`` on the Dask cluster at
    ``address`` (``dask.distributed.Client(address)``, ``client.map`` and
    ``as_completed``: each outcome is handed to ``on_outcome`` as it
    arrives). The workers need this package installed (and ``trial``
    importable).

    When a worker is lost, the scheduler runs its tasks again elsewhere; a
    task whose workers died ``allowed-failures`` + 1 times (the scheduler's
    ``distributed.scheduler.allowed-failures``, 3 by default) ends as
    ``KilledWorker`` and is recorded as lost with the reason (``runs``,
    ``variants``: as in ``run_local``). An outcome's
    ``attempts`` is 1 + the scheduler's count of the workers that died
    while they held the task (``TaskState.suspicious``: running it, or
    assigned to run it next).

    Raises:
        CampaignInterrupted: Ctrl-C; the campaign's tasks were cancelled
            (a trial running on a worker finishes there, unused).
        CampaignError: dask.distributed is not installed, the scheduler does
            not answer within ``timeout`` [s], or it has no worker then.
    """
    variants = _check_campaign(robot, trials, seed, duration, variants)
    runs = _check_runs(runs, trials, variants)
    total = trials * len(variants)
    report = _logger.warning if report is None else report
    distributed = _import_dask()
    try:
        # Probed first: a Client whose constructor fails to connect hangs for
        # 2 x timeout in its __del__ and prints a traceback at exit.
        if not _event_loop_running():  # e.g. Jupyter: no asyncio.run there
            asyncio.run(_probe(distributed, address, timeout))
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as e:
        message = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CampaignError(
            f"cannot connect to the Dask scheduler at {address!r} within "
            f"{timeout:g} s: {message}"
        ) from None
    bar = None
    futures = []
    finish = None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception:
            raise CampaignError(
                f"the Dask scheduler at {address!r} has no worker "
                f"(waited {timeout:g} s)"
            ) from None
        bar = progress_bar(f"campaign {robot} (dask)", total, progress, unit="runs")
        bar.update(total - len(runs))
        finish = _Finisher(bar, on_outcome)
        if runs:
            futures = client.map(
                trial,
                [robot] * len(runs),
                [seed] * len(runs),
                [i for i, _ in runs],
                [duration] * len(runs),
                [v for _, v in runs],
                pure=False,
            )
        run_of = {f.key: key for f, key in zip(futures, runs, strict=True)}
        for future in distributed.as_completed(futures, loop=client.loop):
            key = run_of[future.key]
            i, v = key
            name = run_name(key)
            lost_workers = _times_lost(client, future.key) or 0
            attempts = 1 + lost_workers
            if future.status == "finished":
                outcome = TrialOutcome(i, attempts, trial=future.result(), controller=v)
            elif future.status == "error":
                e = future.exception()
                if isinstance(e, distributed.KilledWorker):
                    # Each of its workers died: no attempt after the last.
                    attempts = e.allowed_failures + 1
                    lost = (
                        f"its Dask worker died on each of its {attempts} attempts "
                        f"(KilledWorker; the last one: {e.last_worker.address})"
                    )
                else:
                    lost = _raised(e)
                outcome = TrialOutcome(i, attempts, lost=lost, controller=v)
                report(f"{name} is lost: {lost}")
            else:  # cancelled from outside, e.g. by another client
                outcome = TrialOutcome(
                    i, attempts, lost=f"its task was {future.status}", controller=v
                )
                report(f"{name} is lost: {outcome.lost}")
            if outcome.done and lost_workers:
                report(
                    f"{name}: {lost_workers} Dask worker(s) were lost while "
                    "they held it; the scheduler ran it again"
                )
            future.release()  # done with: the cluster need not keep (or redo) it
            finish(outcome)
    except KeyboardInterrupt:
        client.cancel(futures)
        outcomes = [] if finish is None else finish.sorted()
        raise CampaignInterrupted(
            outcomes, total - len(runs) + len(outcomes), total
        ) from None
    finally:
        if bar is not None:
            bar.close()
        client.close()
    return finish.sorted()
