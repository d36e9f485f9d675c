"""``singularity-osc simulate``: run one experiment of paper section 3.

Simulates a scenario (a shipped one by name, or a YAML file) with one
controller variant and writes ``log.npz``, ``summary.json``, ``plots.png``
and ``replay.html`` into the output folder (all at once at the end: an
error leaves no half-written folder). With ``--meshcat`` the run is also
shown live in a browser.
"""

from __future__ import annotations

from pathlib import Path

from singularity_osc.cli.common import CliError, check_out_dir, parse_seconds
from singularity_osc.core.osc import VARIANTS
from singularity_osc.diagrams.scenarios import LoadScenario, scenario_names

DEFAULT_SCENARIO = "panda_type1"
# What --compare-with may overlay: every variant but the paper's.
COMPARE_WITH = tuple(v for v in VARIANTS if v != "paper")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate a paper experiment (log, summary, plots, Meshcat replay)",
        description=__doc__.split("\n\n", 1)[1],
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--scenario",
        metavar="NAME",
        help=f"a shipped scenario: {', '.join(scenario_names())} "
        f"(default {DEFAULT_SCENARIO})",
    )
    which.add_argument("--scenario-file", metavar="FILE", help="a scenario YAML file")
    p.add_argument(
        "--scenario-text",
        metavar="YAML",
        help="YAML applied over the scenario, e.g. "
        "'{duration: 2, controller_params: {classifier: {lambda_min: 0.03}}}'",
    )
    p.add_argument(
        "--controller",
        metavar="VARIANT",
        help=f"{' | '.join(VARIANTS)} (default: the scenario's)",
    )
    p.add_argument(
        "--duration",
        metavar="S",
        help="simulated time [s] (default: the scenario's)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output folder (default out/<scenario>_<controller>)",
    )
    p.add_argument(
        "--meshcat",
        action="store_true",
        help="start Meshcat and show the run live (default: headless recording)",
    )
    p.add_argument(
        "--compare-with",
        metavar="VARIANT",
        help=f"also run one of {', '.join(COMPARE_WITH)} and overlay its torque",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bar on stderr"
    )
    p.set_defaults(run=run)


def _load(args):
    try:
        if args.scenario_file is not None:
            return LoadScenario(
                filename=args.scenario_file, scenario_text=args.scenario_text
            )
        return LoadScenario(
            name=args.scenario or DEFAULT_SCENARIO, scenario_text=args.scenario_text
        )
    except ValueError as e:
        raise CliError(str(e)) from None


def run(args) -> int:
    duration = (
        None if args.duration is None else parse_seconds(args.duration, "--duration")
    )
    if args.controller is not None and args.controller not in VARIANTS:
        raise CliError(
            f"unknown controller {args.controller!r}; choose from {', '.join(VARIANTS)}"
        )
    if args.compare_with is not None and args.compare_with not in COMPARE_WITH:
        raise CliError(
            f"--compare-with must be {', '.join(COMPARE_WITH[:-1])} or "
            f"{COMPARE_WITH[-1]}, got {args.compare_with!r}"
        )
    scenario = _load(args)
    controller = args.controller or scenario.controller
    if args.compare_with == controller:
        raise CliError(
            f"--compare-with {args.compare_with} is the simulated controller"
        )
    out = check_out_dir(args.out or Path("out") / f"{scenario.name}_{controller}")

    # Imported here: the simulation pulls in matplotlib and the controller.
    from singularity_osc.analysis.results import run_simulation

    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    try:
        summary = run_simulation(
            scenario,
            variant=controller,
            duration=duration,
            out_dir=out,
            meshcat=meshcat,
            progress=not args.no_progress,
            compare_with=args.compare_with,
        )
    except ValueError as e:
        raise CliError(str(e)) from None
    _report(summary, out)
    return 0


def _report(summary: dict, out: Path) -> None:
    j = summary["paper_joint"]
    print(
        f"{summary['scenario']} ({summary['controller']}): "
        f"{summary['duration']:g} s simulated, real-time factor "
        f"{summary['real_time_factor']:.2f}"
    )
    print(f"  files: {out}/{{log.npz, summary.json, plots.png, replay.html}}")
    print(
        f"  position error: final {summary['position_error_final'] * 1e3:.1f} mm, "
        f"RMS {summary['position_error_rms'] * 1e3:.1f} mm "
        f"(non-singular part RMS {summary['position_error_nonsingular_rms'] * 1e3:.1f}"
        " mm)"
    )
    print(
        f"  orientation error: final {summary['orientation_error_final']:.4f} rad, "
        f"RMS {summary['orientation_error_rms']:.4f} rad"
    )
    print(
        f"  in the singular neighbourhood {summary['time_in_neighbourhood']:.2f} s; "
        f"torque at a limit {summary['ticks_at_torque_limit_fraction'] * 100:.1f} % "
        "of ticks"
    )
    print(
        f"  joint {j}: peak |torque| {summary['peak_abs_torque_paper_joint']:.2f} N m, "
        f"peak step {summary['peak_torque_step_paper_joint']:.2f} N m/tick"
    )
    other = summary.get("compare_with")
    if other is not None:
        print(
            f"  {other['controller']}: joint {j} peak step "
            f"{other['peak_torque_step_paper_joint']:.2f} N m/tick, position error "
            f"RMS {other['position_error_rms'] * 1e3:.1f} mm"
        )
    if summary["any_nan"]:
        print("  warning: the state or torque has non-finite values")
