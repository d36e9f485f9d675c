"""Running a campaign's runs (each trial index with each controller
variant): in local worker processes (spawned, in a ``pebble.ProcessPool``)
or on a Dask cluster (``dask_runner``), with every finished run handed on
as it finishes (``on_outcome``: ``campaign_runner.run_campaign`` writes it to
the journal).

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

import concurrent.futures
import logging
import multiprocessing
import os
import pickle
import signal
from collections.abc import Callable, Sequence
from pathlib import Path

from singularity_osc.analysis.campaign.journal import (
    TrialOutcome,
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
