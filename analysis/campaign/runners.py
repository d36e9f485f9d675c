"""Running a campaign's runs (each trial index with each controller
variant): in local worker processes (spawned, in a ``pebble.ProcessPool``)
or on a Dask cluster (``dask.distributed``, an optional extra imported only
here), with every finished run handed on as it finishes (``on_outcome``:
``run_campaign`` writes it to the journal).

A worker that dies (killed, out of memory, a crash inside Drake) costs only
the run it was running: locally, pebble replaces the worker and the run
is run again on a fresh one, up to ``retries`` times, then recorded as lost
with the reason; on Dask, the scheduler does the same (up to its
``distributed.scheduler.allowed-failures``, then ``KilledWorker``). A run
is safe to run twice: it is a pure function of (robot, seed, index,
duration, variant), and only this process (the client) writes results.

A trial's dict is the same, bit for bit, whichever runner computed it,
except ``TIMING_KEYS``, provided every process runs numpy with one BLAS
thread (``OMP_NUM_THREADS=1``: the CLI, ``run_local``'s workers and Dask's
nannies set it); with OpenBLAS threads the last digits differ (and the
controller runs several times slower).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import logging
import math
import multiprocessing
import os
import pickle
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from singularity_osc.analysis.campaign.aggregate import aggregate
from singularity_osc.analysis.campaign.journal import (
    CampaignIdentity,
    TrialOutcome,
    open_journal,
    read_journal,
    run_name,
)
from singularity_osc.analysis.campaign.sampling import (
    DEFAULT_DURATION,
    check_seed_index,
)
from singularity_osc.analysis.campaign.trial import check_variants, run_trial
from singularity_osc.analysis.progress import progress_bar
from singularity_osc.analysis.run import check_duration
from singularity_osc.core.osc import VARIANTS
from singularity_osc.models import get_robot_spec

DASK_INSTALL_HINT = "pip install 'singularity-osc[dask]'"
# Times a local trial is run again after its worker process died under it.
DEFAULT_RETRIES = 2
# Summary keys about how a campaign was run rather than what it found: they
# differ between an undisturbed campaign and an interrupted, resumed or
# disturbed one with the same seed (the trials' own TIMING_KEYS likewise).
SUMMARY_RUN_KEYS = ("runner", "wall_time_s", "runs_per_second", "retried_runs")
# Pools in a row whose every worker died before it started a trial, after
# which run_local gives up (a script without a main guard, an unimportable
# trial function).
_FRUITLESS_POOLS = 3

# trial(robot, seed, index, duration, variant) -> the run's dict
TrialFunction = Callable[[str, int, int, float, str], dict]
RunKey = tuple[int, str]  # (trial index, controller variant)
Report = Callable[[str], None]

_logger = logging.getLogger(__name__)


class CampaignError(Exception):
    """A user-facing error of a campaign (missing extra, no scheduler, ...)."""


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C (``KeyboardInterrupt``) stopped a campaign; its workers were
    stopped (local) or its tasks cancelled (Dask).

    Attributes:
        outcomes: the runs that finished in this call (each was handed to
            ``on_outcome``, so ``run_campaign`` journaled them).
        done: runs of the campaign done so far (the journal's included).
        runs: the campaign's runs (trials x controllers).
        journal: the journal that holds them (None: none was kept).
    """

    def __init__(
        self,
        outcomes: list[TrialOutcome],
        done: int,
        runs: int,
        journal: Path | None = None,
    ):
        super().__init__(f"campaign interrupted after {done} of {runs} runs")
        self.outcomes = outcomes
        self.done = done
        self.runs = runs
        self.journal = journal


def _check_campaign(
    robot: str, trials: int, seed: int, duration: float, variants
) -> tuple[str, ...]:
    """Checks the campaign's arguments; returns ``check_variants(variants)``."""
    get_robot_spec(robot)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
    check_seed_index(seed, 0)
    check_duration(duration)
    return check_variants(variants)


def _check_runs(runs, trials: int, variants: tuple[str, ...]) -> list[RunKey]:
    """The runs to do, ``(index, variant)`` ordered by index then variant
    (default: every trial with every variant)."""
    if runs is None:
        return [(i, v) for i in range(trials) for v in variants]
    runs = sorted(
        {(i, v) for i, v in runs},
        key=lambda r: (r[0], variants.index(r[1]) if r[1] in variants else -1),
    )
    bad = [r for r in runs if not 0 <= r[0] < trials or r[1] not in variants]
    if bad:
        raise ValueError(
            f"runs must be (index, controller) with index in [0, {trials}) and "
            f"controller in {', '.join(variants)}, got {bad!r}"
        )
    return runs


def _check_count(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def describe_exit(exitcode: int | None) -> str:
    """What an exit code of a process says happened to it, e.g. "was killed
    by SIGKILL (kill -9, or the out-of-memory killer)"."""
    if exitcode is None:
        return "died"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        if -exitcode == signal.SIGKILL:
            name += " (kill -9, or the out-of-memory killer)"
        elif -exitcode in (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS):
            name += " (a crash)"
        return f"was killed by {name}"
    return f"exited with code {exitcode}"


def _lost(deaths: list[str]) -> str:
    """Why a trial whose worker died on each attempt is lost."""
    if len(set(deaths)) == 1:
        return f"its worker process {deaths[0]} on each of its {len(deaths)} attempts"
    return (
        f"its worker process died on each of its {len(deaths)} attempts: "
        + "; ".join(deaths)
    )


def _raised(e: BaseException) -> str:
    message = str(e).splitlines()[0] if str(e) else ""
    return f"the trial function raised {type(e).__name__}" + (
        f": {message}" if message else ""
    )


class _Finisher:
    """Collects the outcomes of a runner call, hands each on and counts it on
    the progress bar."""

    def __init__(self, bar, on_outcome):
        self.bar = bar
        self.on_outcome = on_outcome
        self.outcomes: list[TrialOutcome] = []

    def __call__(self, outcome: TrialOutcome) -> None:
        if self.on_outcome is not None:
            self.on_outcome(outcome)
        self.outcomes.append(outcome)
        self.bar.update(1)

    def sorted(self) -> list[TrialOutcome]:
        return sorted(self.outcomes, key=_order)


def _order(o: TrialOutcome) -> tuple[int, int]:
    """Outcomes by index, then controller (``VARIANTS`` order)."""
    return (o.index, VARIANTS.index(o.controller))


def run_local(
    robot: str,
    trials: int,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    variants: Sequence[str] = VARIANTS,
    workers: int | None = None,
    progress: bool = False,
    retries: int = DEFAULT_RETRIES,
    runs: Sequence[RunKey] | None = None,
    on_outcome: Callable[[TrialOutcome], None] | None = None,
    report: Report | None = None,
    trial: TrialFunction = run_trial,
) -> list[TrialOutcome]:
    """``trial(robot, seed, i, duration, v)`` (``run_trial``) for each run
    ``(i, v)`` of ``runs`` (default: every index ``0 .. trials - 1`` with
    every variant of ``variants``) in a ``pebble.ProcessPool`` of
    ``workers`` spawned processes (default ``os.cpu_count()``; ``workers=0``
    runs them in this process, without the protection of a worker process).

    Each outcome is handed to ``on_outcome`` as it finishes. A run whose
    worker process dies under it is run again on a fresh worker, up to
    ``retries`` times, then recorded as lost with the reason; a trial
    function that raises is recorded as lost at once (it would raise again).
    ``report`` (default: a warning of the ``logging`` module) gets a
    message for each worker death.

    The workers are spawned (not forked): a script that calls this needs the
    usual ``if __name__ == "__main__":`` guard, and ``trial`` must be
    importable by name (a module-level function, or a ``functools.partial``
    of one).

    Returns the outcomes ordered by index, then variant.

    Raises:
        CampaignInterrupted: Ctrl-C; the workers were stopped.
        CampaignError: the worker processes kept dying before they started
            any run.
    """
    variants = _check_campaign(robot, trials, seed, duration, variants)
    runs = _check_runs(runs, trials, variants)
    total = trials * len(variants)
    workers = (os.cpu_count() or 1) if workers is None else workers
    _check_count(workers, "workers", 0)
    _check_count(retries, "retries", 0)
    report = _logger.warning if report is None else report
    # Spawned workers inherit the environment: one BLAS thread each (OpenBLAS
    # threads on 7 x 7 matrices are orders of magnitude slower on a loaded
    # machine). This process's numpy is already loaded.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    bar = progress_bar(f"campaign {robot}", total, progress, unit="runs")
    bar.update(total - len(runs))
    finish = _Finisher(bar, on_outcome)
    try:
        if workers == 0:
            for i, v in runs:
                try:
                    result = trial(robot, seed, i, duration, v)
                except Exception as e:
                    finish(TrialOutcome(i, 1, lost=_raised(e), controller=v))
                else:
                    finish(TrialOutcome(i, 1, trial=result, controller=v))
        elif runs:
            try:
                pickle.dumps(trial)
            except Exception as e:
                raise ValueError(
                    "trial must be picklable for the worker processes (a "
                    f"module-level function, or a functools.partial of one): {e}"
                ) from None
            _run_pool(
                trial,
                (robot, seed, duration),
                runs,
                workers,
                retries,
                finish,
                report,
            )
    except KeyboardInterrupt:
        raise CampaignInterrupted(
            finish.sorted(), total - len(runs) + len(finish.outcomes), total
        ) from None
    finally:
        bar.close()
    return finish.sorted()


def _run_pool(trial, args, runs, workers, retries, finish, report) -> None:
    """``run_local``'s runs in a ``pebble.ProcessPool``: unlike
    ``concurrent.futures.ProcessPoolExecutor``, which breaks as a whole when
    one worker dies, it replaces a dead worker and fails only the future of
    the task that worker was running (``ProcessExpired``, with its exit code).
    A pool whose every worker died before any of them started a task breaks
    (``BrokenProcessPool``); its tasks are then given to a new pool, without
    counting an attempt."""
    import pebble  # the local runner's dependency; Dask users may skip it

    robot, seed, duration = args
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        # This process is a spawned worker importing the caller's script.
        raise CampaignError(
            "a campaign was started while a worker process was being spawned: "
            "a script that runs a campaign needs an `if __name__ == "
            "'__main__':` guard (the workers are spawned)"
        )
    context = multiprocessing.get_context("spawn")
    order = {key: k for k, key in enumerate(runs)}
    attempts = dict.fromkeys(runs, 0)
    deaths: dict[RunKey, list[str]] = {}  # describe_exit of each dead worker
    queue = list(runs)  # to be scheduled
    running: dict[concurrent.futures.Future, RunKey] = {}
    pool = None
    fruitless = 0  # pools in a row that broke before any run ended
    try:
        while queue or running:
            if pool is None:
                pool = pebble.ProcessPool(
                    max_workers=min(workers, len(queue) + len(running)),
                    context=context,
                )
                progressed = False
            broken = False
            while queue and not broken:
                key = queue[0]
                i, v = key
                try:
                    future = pool.schedule(trial, args=(robot, seed, i, duration, v))
                except RuntimeError:  # the pool broke: "Unexpected error ..."
                    broken = True
                else:
                    queue.pop(0)
                    attempts[key] += 1
                    running[future] = key
            if not broken:
                done, _ = concurrent.futures.wait(
                    running, return_when=concurrent.futures.FIRST_COMPLETED
                )
                for future in sorted(done, key=lambda f: order[running[f]]):
                    key = running.pop(future)
                    i, v = key
                    name = run_name(key)
                    try:
                        result = future.result()
                    except concurrent.futures.process.BrokenProcessPool:
                        broken = True
                        attempts[key] -= 1
                        queue.append(key)
                        continue
                    except pebble.ProcessExpired as e:
                        progressed = True
                        deaths.setdefault(key, []).append(describe_exit(e.exitcode))
                        if attempts[key] <= retries:
                            report(
                                f"{name}: its worker process {deaths[key][-1]} "
                                f"(pid {e.pid}); running it again on a fresh "
                                f"worker (retry {attempts[key]} of {retries})"
                            )
                            queue.append(key)
                            continue
                        outcome = TrialOutcome(
                            i, attempts[key], lost=_lost(deaths[key]), controller=v
                        )
                        report(f"{name} is lost: {outcome.lost}")
                    except Exception as e:
                        progressed = True
                        outcome = TrialOutcome(
                            i, attempts[key], lost=_raised(e), controller=v
                        )
                        report(f"{name} is lost: {outcome.lost}")
                    else:
                        progressed = True
                        outcome = TrialOutcome(
                            i, attempts[key], trial=result, controller=v
                        )
                    finish(outcome)
            if broken:
                for future, key in running.items():
                    future.cancel()
                    attempts[key] -= 1
                    queue.append(key)
                running.clear()
                pool.stop()
                pool.join()
                pool = None
                fruitless = 0 if progressed else fruitless + 1
                if fruitless >= _FRUITLESS_POOLS:
                    raise CampaignError(
                        f"the worker processes died before they started a run, "
                        f"{fruitless} times in a row; a script that runs a "
                        "campaign needs an `if __name__ == '__main__':` guard "
                        "(the workers are spawned), and the trial function must "
                        "be importable by name"
                    )
                report(
                    "all worker processes died before they started a run; "
                    "starting new ones"
                )
                queue.sort(key=order.__getitem__)
    except BaseException:  # Ctrl-C included: stop the workers now
        if pool is not None:
            pool.stop()
            pool.join()
        raise
    if pool is not None:
        pool.close()
        pool.join()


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
