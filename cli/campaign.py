"""``singularity-osc campaign``: many short random runs through singularities.

Each trial starts the arm at rest at a random posture (30 % exactly
singular) and moves it to a random goal pose (40 % unreachable) inside the
robot's Cartesian speed limits in 1 s or more, then holds it (4 s per run by
default); every trial runs with each controller of --controllers (default
all four: paper, plain, damped, jparse), on the same task. Prints one table, a
column per controller (or, with --json, one JSON object): runs that crossed
a singular neighbourhood, NaN runs, torque- and joint-limit violations, runs
over a velocity limit, runs where the torque-rate limiter engaged or the
command stepped by more than the rate limit in one tick, runs that reach a
position limit, reachable goals reached within 1 mm and 0.01 rad, the
command's per-tick change (worst, median, mean p99.9), the mean settle
time, the worst final error on reachable goals; and, once, the classifier's
verdict changes under SVD sign flips (checked in the paper runs). Trials
are reproducible from (--seed, index); they run in local worker processes,
or on a Dask cluster with --dask-scheduler (needs the optional extra: pip
install 'singularity-osc[dask]').

A worker that dies costs only the run it was doing: it is run again on a
fresh worker (--retries times locally; Dask's allowed-failures on a
cluster), then recorded as lost with the reason. With --out (or --journal),
every finished run is written to a journal (FILE.trials.jsonl next to
--out) as it finishes; Ctrl-C (or SIGTERM: kill, a batch scheduler's time
limit) stops the workers, keeps the journal and prints the command that
resumes the campaign (--resume: only the missing runs
run, and the figures are those of an uninterrupted campaign; a journal of
other controllers is refused).
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import signal
import sys
from pathlib import Path

from tqdm import tqdm

from singularity_osc.analysis.campaign.sampling import DEFAULT_DURATION
from singularity_osc.cli.common import (
    CliError,
    check_robot_name,
    parse_integer,
    parse_seconds,
)
from singularity_osc.core.osc import VARIANTS
from singularity_osc.models import robot_names

DEFAULT_DASK_TIMEOUT = 10.0  # [s]
DEFAULT_RETRIES = 2  # the runners' DEFAULT_RETRIES (not imported: pydrake)
JOURNAL_SUFFIX = ".trials.jsonl"
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="random runs through singular neighbourhoods, one summary table",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--robot", required=True, metavar="R", help=" | ".join(robot_names())
    )
    p.add_argument("--trials", required=True, metavar="N", help="number of runs")
    p.add_argument("--seed", default="0", metavar="S", help="campaign seed (0)")
    p.add_argument(
        "--controllers",
        metavar="LIST",
        help=f"comma-separated controller variants each trial runs with "
        f"(default: all, {','.join(VARIANTS)})",
    )
    p.add_argument(
        "--workers",
        metavar="K",
        help=f"local worker processes (default: os.cpu_count() = {os.cpu_count()}; "
        "not used with --dask-scheduler)",
    )
    p.add_argument(
        "--dask-scheduler",
        metavar="ADDRESS",
        help="run the trials on this Dask scheduler (e.g. tcp://host:8786)",
    )
    p.add_argument(
        "--dask-timeout",
        metavar="S",
        help=f"seconds to wait for the scheduler and a worker "
        f"({DEFAULT_DASK_TIMEOUT:g})",
    )
    p.add_argument(
        "--duration",
        default=str(DEFAULT_DURATION),
        metavar="S",
        help=f"simulated time per run [s] ({DEFAULT_DURATION:g})",
    )
    p.add_argument(
        "--retries",
        metavar="N",
        help=f"times a trial whose worker process died is run again on a fresh "
        f"worker ({DEFAULT_RETRIES}; on Dask the scheduler's allowed-failures "
        "applies)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help=f"also write summary and trials (JSON); journal in FILE{JOURNAL_SUFFIX}",
    )
    p.add_argument(
        "--journal",
        type=Path,
        metavar="FILE",
        help=f"write each finished trial to this JSON Lines file as it finishes "
        f"(default: the --out file name + {JOURNAL_SUFFIX})",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the campaign of the journal: run only the trials it "
        "lacks (and those it lists as lost)",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bar on stderr"
    )
    p.set_defaults(run=run)


def parse_controllers(text: str | None) -> tuple[str, ...]:
    """``"paper,damped"`` -> ``("paper", "damped")`` in ``VARIANTS`` order
    (None: all of them); a ``CliError`` naming ``--controllers``."""
    if text is None:
        return VARIANTS
    names = [name.strip() for name in text.split(",")]
    if not any(names):
        raise CliError(f"--controllers names no controller: {text!r}")
    for name in names:
        if name not in VARIANTS:
            raise CliError(
                f"--controllers: unknown controller {name!r}; choose from "
                f"{', '.join(VARIANTS)}"
            )
        if names.count(name) > 1:
            raise CliError(f"--controllers: {name!r} is given more than once")
    return tuple(v for v in VARIANTS if v in names)


def run(args) -> int:
    robot = check_robot_name(args.robot)
    trials = parse_integer(args.trials, "--trials", 1)
    seed = parse_integer(args.seed, "--seed", 0)
    variants = parse_controllers(args.controllers)
    workers = (
        parse_integer(args.workers, "--workers", 1)
        if args.workers is not None
        else os.cpu_count() or 1
    )
    duration = parse_seconds(args.duration, "--duration")
    timeout = (
        parse_seconds(args.dask_timeout, "--dask-timeout")
        if args.dask_timeout is not None
        else DEFAULT_DASK_TIMEOUT
    )
    retries = (
        parse_integer(args.retries, "--retries", 0)
        if args.retries is not None
        else DEFAULT_RETRIES
    )
    if args.out is not None and args.out.is_dir():
        raise CliError(f"--out {args.out} is a folder; give a file name")
    journal = journal_path(args)
    if args.resume and journal is None:
        raise CliError("--resume needs the journal: give --out or --journal")
    if journal is not None and journal.is_dir():
        raise CliError(f"--journal {journal} is a folder; give a file name")
    if journal is not None and args.out is not None and journal == args.out:
        raise CliError("--journal and --out must be different files")

    # Imported here: the campaign pulls in the controller and pydrake.
    from singularity_osc.analysis import campaign
    from singularity_osc.analysis.outputs import json_ready, write_json

    # The journal is flushed run by run, so a kill loses only unfinished runs;
    # SIGTERM is caught so that it also prints how to resume.
    with _sigterm_as_interrupt() as terminated:
        try:
            summary, results = campaign.run_campaign(
                robot,
                trials,
                seed=seed,
                duration=duration,
                variants=variants,
                workers=workers,
                dask_scheduler=args.dask_scheduler,
                dask_timeout=timeout,
                progress=not args.no_progress,
                retries=retries,
                journal=journal,
                resume=args.resume,
                report=_report,
            )
        except campaign.CampaignInterrupted as e:
            _print_interrupted(e, args, journal)
            return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
        except campaign.JournalExists as e:
            raise CliError(
                f"the journal {e.path} exists ({e.done} of {e.runs} runs done); "
                "add --resume to continue it, or delete it to start over"
            ) from None
        except (campaign.CampaignError, campaign.JournalError, ValueError) as e:
            raise CliError(str(e)) from None
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, {"summary": summary, "trials": results}, indent=1)
    if args.json:
        print(json.dumps(json_ready(summary), allow_nan=False))
    else:
        _print_table(summary)
    return 0


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (``kill``, a batch scheduler's time limit) stops the campaign
    as Ctrl-C does: workers stopped, journal kept, the resume command
    printed. Yields a list that holds the signal once one arrived; a second
    SIGTERM while the workers stop is ignored, so that the stop completes.
    Outside the main thread (no signal handlers there) nothing changes."""
    received: list[int] = []

    def handler(signum, frame):
        if received:
            return
        received.append(signum)
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield received
        return
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def journal_path(args) -> Path | None:
    """--journal, else the --out file name + JOURNAL_SUFFIX, else None."""
    if args.journal is not None:
        return args.journal
    if args.out is not None:
        return args.out.with_name(args.out.name + JOURNAL_SUFFIX)
    return None


def resume_command(args) -> str:
    """The command line that resumes the campaign of ``args`` (the options
    as they were given, with ``--resume``)."""
    argv = ["singularity-osc", "campaign", "--robot", args.robot]
    argv += ["--trials", args.trials, "--seed", args.seed, "--duration", args.duration]
    if args.controllers is not None:
        argv += ["--controllers", args.controllers]
    for option in ("workers", "dask_scheduler", "dask_timeout", "retries"):
        value = getattr(args, option)
        if value is not None:
            argv += [f"--{option.replace('_', '-')}", value]
    for option in ("out", "journal"):
        if getattr(args, option) is not None:
            argv += [f"--{option}", str(getattr(args, option))]
    argv += [
        flag
        for flag in ("--json", "--no-progress")
        if getattr(args, flag[2:].replace("-", "_"))
    ]
    return shlex.join([*argv, "--resume"])


def _report(message: str) -> None:
    """A runner's message (a dead worker, a lost trial) on stderr, above the
    progress bar."""
    tqdm.write(f"singularity-osc campaign: {message}", file=sys.stderr)


def _print_interrupted(e, args, journal: Path | None) -> None:
    head = f"singularity-osc campaign: interrupted; {e.done} of {e.runs} runs done"
    if journal is None:
        print(
            f"{head}, not kept (no --out or --journal: nothing to resume from)",
            file=sys.stderr,
        )
        return
    print(
        f"{head}, kept in {journal}; resume with:\n  {resume_command(args)}",
        file=sys.stderr,
    )


def _fmt(x, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if x is None:
        return "-"
    return f"{x * scale:.{digits}g}{unit}"


def _trial(index) -> str:
    return "" if index is None else f" (trial {index})"


def _controller_rows(c: dict) -> list[tuple[str, str]]:
    """(label, text) of one controller's block of the summary."""
    lost = c.get("lost_runs", 0)
    reachable = c["reachable_goals"]
    percent = c["reached_goals_percent"]
    return [
        ("runs", f"{c['runs']}" + (f" ({lost} lost)" if lost else "")),
        ("crossed a singular neighbourhood", f"{c['crossed_neighbourhood']}"),
        ("NaN runs", f"{c['nan_runs']} ({c['failed_runs'] - lost} raised)"),
        ("failed runs", f"{c['failed_runs']} ({lost} lost)"),
        ("torque-limit violations", f"{c['torque_limit_violations']}"),
        ("joint-limit violations (> 1e-6 rad)", f"{c['joint_limit_violations']}"),
        ("runs at a joint limit (1e-3 rad)", f"{c['runs_at_joint_limit']}"),
        ("runs in the activation zone", f"{c['activation_zone_runs']}"),
        ("runs over a velocity limit", f"{c['velocity_limit_exceeded_runs']}"),
        ("runs where the rate limiter engaged", f"{c['rate_limited_runs']}"),
        (
            "runs with a command step over the rate limit",
            (f"{c['command_over_limit_runs']}"),
        ),
        ("runs where the rate rows held a joint", f"{c['rate_bound_runs']}"),
        (
            "runs where the law's own torque stepped over the rate limit",
            f"{c['law_over_limit_runs']}",
        ),
        (
            "reachable goals reached (1 mm, 0.01 rad)",
            f"{c['reached_goals']} of {reachable}"
            + ("" if percent is None else f" ({percent:.1f} %)"),
        ),
        ("mean settle time, reached goals", _fmt(c["mean_settle_time"], " s")),
        (
            "worst command step",
            _fmt(c["worst_command_step"], " N m/tick")
            + _trial(c["worst_command_step_trial"]),
        ),
        ("median command step", _fmt(c["median_command_step"], " N m/tick")),
        ("mean p99.9 command step", _fmt(c["mean_command_step_p999"], " N m/tick")),
        ("mean p99.9 law step", _fmt(c["mean_law_step_p999"], " N m/tick")),
        (
            "largest command step at entry/exit/types/clip/other",
            "/".join(f"{count}" for count in c["max_command_step_events"].values()),
        ),
        (
            "worst applied torque step",
            _fmt(c["worst_torque_step"], " N m/tick")
            + _trial(c["worst_torque_step_trial"]),
        ),
        (
            "worst final error, reachable goals",
            f"{_fmt(c['worst_final_error_reachable'], ' mm', 1e3)}, "
            f"{_fmt(c['worst_final_orientation_error_reachable'], ' rad')}"
            + _trial(c["worst_final_error_reachable_trial"]),
        ),
    ]


def _print_table(s: dict) -> None:
    controllers = list(s["controllers"])
    blocks = [_controller_rows(s["by_controller"][v]) for v in controllers]
    labels = [label for label, _ in blocks[0]]
    columns = [[text for _, text in block] for block in blocks]
    widths = [
        max(len(v), *map(len, col)) for v, col in zip(controllers, columns, strict=True)
    ]
    lost = s.get("lost_runs", 0)
    once = [
        ("trials (each run with every controller)", f"{s['trials']}"),
        ("  singular starts", f"{s['starts_singular']}"),
        ("  unreachable goals", f"{s['unreachable_goals']}"),
        (
            "verdict changes under SVD sign flips",
            f"{s['verdict_changes_under_sign_flip']} of {s['sign_flip_checks']} "
            "checks (the classifier, at the paper runs' states)",
        ),
        (
            "runs lost / retried (a worker died)",
            f"{lost} / {s.get('retried_runs', 0)}",
        ),
    ]
    if "wall_time_s" in s:
        once.append(
            (
                "wall time",
                f"{s['wall_time_s']:.1f} s ({s['runs_per_second']:.3g} runs/s, "
                f"{s['runner']})",
            )
        )
    width = max(len(label) for label in [*labels, *(r[0] for r in once)])
    print(
        f"campaign {s['robot']}: seed {s['seed']}, {s['duration']:g} s per run, "
        f"controllers {', '.join(controllers)}"
    )
    for name, value in once:
        print(f"  {name:<{width}}  {value}")
    head = "  ".join(v.ljust(w) for v, w in zip(controllers, widths, strict=True))
    print(f"  {'':<{width}}  {head}".rstrip())
    for k, label in enumerate(labels):
        cells = "  ".join(
            col[k].ljust(w) for col, w in zip(columns, widths, strict=True)
        )
        print(f"  {label:<{width}}  {cells}".rstrip())
    for e in s["errors"]:
        print(f"  error: {e}", file=sys.stderr)
