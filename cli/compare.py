"""``singularity-osc compare``: every paper scenario with every controller.

Runs each shipped scenario with each controller variant (``paper``, ``plain``,
``damped``, ``jparse``) in parallel worker processes, each run written into
``DIR/<scenario>_<variant>``, then prints one Markdown table of the runs and
writes it as ``compare.csv`` and ``compare.json`` in DIR. Every number in the
table is read from the runs' ``summary.json``. An error leaves no (or, when
DIR existed, an unchanged) output folder behind.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from singularity_osc.cli.common import (
    CliError,
    check_out_dir,
    check_robot_name,
    parse_integer,
    parse_seconds,
)
from singularity_osc.core.osc import VARIANTS
from singularity_osc.diagrams.scenarios import (
    LoadScenario,
    scenario_file,
    scenario_names,
)

DEFAULT_OUT = Path("out") / "compare"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "compare",
        help="run every scenario with every controller and tabulate the results",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help=f"only this scenario (repeatable): {', '.join(scenario_names())} "
        "(default: all)",
    )
    p.add_argument(
        "--robot",
        action="append",
        metavar="NAME",
        help="only the scenarios of this robot (repeatable; default: all)",
    )
    p.add_argument(
        "--duration",
        metavar="S",
        help="simulated time of every run [s] (default: each scenario's)",
    )
    p.add_argument(
        "--workers",
        metavar="K",
        help=f"worker processes (default: the number of CPUs, {os.cpu_count()})",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help=f"output folder (default {DEFAULT_OUT})",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress lines on stderr"
    )
    p.set_defaults(run=run)


def _scenarios(names: list[str] | None, robots: list[str] | None) -> list[str]:
    """The selected scenario names, checked (shipped order, no duplicates)."""
    known = scenario_names()
    for name in names or ():
        try:
            scenario_file(name)
        except ValueError as e:
            raise CliError(str(e)) from None
    for robot in robots or ():
        check_robot_name(robot)
    selected = [n for n in known if names is None or n in names]
    if robots is not None:
        try:
            selected = [n for n in selected if LoadScenario(name=n).robot in robots]
        except ValueError as e:
            raise CliError(str(e)) from None
        if not selected:
            raise CliError(f"no selected scenario runs robot {' or '.join(robots)}")
    return selected


def run(args) -> int:
    duration = (
        None if args.duration is None else parse_seconds(args.duration, "--duration")
    )
    workers = (
        os.cpu_count() or 1
        if args.workers is None
        else parse_integer(args.workers, "--workers")
    )
    names = _scenarios(args.scenario, args.robot)
    out = check_out_dir(args.out if args.out is not None else DEFAULT_OUT)

    def say(text: str) -> None:
        if not args.no_progress:
            print(f"compare: {text}", file=sys.stderr, flush=True)

    from singularity_osc.analysis.compare import TABLE_FILES, CompareError, run_compare

    count = min(workers, len(names) * len(VARIANTS))
    say(
        f"{len(names) * len(VARIANTS)} runs ({len(names)} scenario"
        f"{'s' if len(names) > 1 else ''} x {len(VARIANTS)} controllers) in "
        f"{count} worker process{'es' if count > 1 else ''} -> {out}"
    )
    try:
        table = run_compare(names, duration=duration, workers=workers, out=out, say=say)
    except CompareError as e:
        raise CliError(str(e)) from None
    say(f"wrote {out / TABLE_FILES[0]} and {out / TABLE_FILES[1]}")
    sys.stdout.write(table)
    return 0
