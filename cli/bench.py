"""``singularity-osc bench``: the controller's cost per control tick inside a
running simulation (the default), the per-call cost of the kinematic core,
of the classifier and of sharing ``RobotQuantities``, and what a Python
system costs a tick before it computes anything.

Prints medians and 99th percentiles per robot (``bench/`` documents each
method): ``controller``, per 1 ms tick of a closed loop held at a regular,
a near-singular and a degenerate pose, the whole controller of each
variant, the exclusive time of each system of the paper controller and the
plant step (also p99.9, max and the fraction of ticks over 1 ms), with the
ratio to ``plain``, the real-time factor of a tracking run per robot and of
each shipped scenario (paper controller, no visualisation), and the
targets; ``kinematics``, ``classifier`` and ``sharing``, per call or per
simulator step; ``dispatch``, per tick of chains of 0 to 8 trivial Python
systems shaped like the controller's, and the cost per system. ``--section
all`` runs every section; with ``--json`` its controller rows also carry
``"section": "controller"``.
"""

from __future__ import annotations

import json
import sys

from singularity_osc.bench.controller import DEFAULT_TICKS, WARM_UP_TICKS
from singularity_osc.bench.sections import SECTIONS
from singularity_osc.cli.common import parse_integer, parse_seconds


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="time the controller, the kinematic core, the classifier, sharing "
        "and system dispatch",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--section",
        choices=("controller", *SECTIONS, "all"),
        default="controller",
        help="which measurements to run (default: controller)",
    )
    p.add_argument(
        "--calls",
        default="3000",
        metavar="N",
        help="calls (or simulator steps) per measurement of the kinematics, "
        "classifier, sharing and dispatch sections (default 3000)",
    )
    p.add_argument(
        "--ticks",
        default=str(DEFAULT_TICKS),
        metavar="N",
        help="measured control ticks per run of the controller section, after "
        f"{WARM_UP_TICKS} warm-up ticks (default {DEFAULT_TICKS})",
    )
    p.add_argument(
        "--scenario-duration",
        default=None,
        metavar="S",
        help="simulated time of each shipped scenario's real-time-factor run "
        "in the controller section [s] (default: each scenario's own)",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(run=run)


def _progress(text: str) -> None:
    print(f"bench controller: {text}", file=sys.stderr, flush=True)


def run(args) -> int:
    calls = parse_integer(args.calls, "--calls")
    ticks = parse_integer(args.ticks, "--ticks")
    scenario_duration = (
        None
        if args.scenario_duration is None
        else parse_seconds(args.scenario_duration, "--scenario-duration")
    )
    sections = (*SECTIONS, "controller") if args.section == "all" else (args.section,)

    # Imported here: the benchmarks pull in the controller and pydrake.
    from singularity_osc.bench import report
    from singularity_osc.bench import sections as per_call
    from singularity_osc.diagrams.scenarios import scenario_names
    from singularity_osc.models import robot_names

    rows = []
    for section in sections:
        if section in per_call.SECTION_ROWS:
            for robot in robot_names():
                rows += per_call.SECTION_ROWS[section](robot, calls)
    controller = None
    if "controller" in sections:
        controller = report.controller_bench(
            robot_names(),
            ticks,
            scenarios=scenario_names(),
            scenario_duration=scenario_duration,
            progress=_progress,
        )
    if args.json:
        if controller is not None:
            extra = {"section": "controller"} if rows else {}
            rows += [{**extra, **r} for r in report.json_rows(controller)]
        print(json.dumps(rows))
        return 0
    if rows:
        per_call.print_table(rows)
    if controller is not None:
        if rows:
            print()
        report.print_report(controller, ticks, WARM_UP_TICKS)
    return 0
