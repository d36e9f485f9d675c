"""The controller benchmark's measurements put together: rows (median, p99,
p99.9, max, fraction of ticks over 1 ms, ratio to ``plain`` per robot, pose
and component; the real-time factor of the tracking runs and of the shipped
scenarios), the targets they are judged against, the text table and the
JSON rows."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from singularity_osc.bench.controller import (
    CONTROLLER_VARIANTS,
    DEFAULT_TICKS,
    POSES,
    SYSTEMS,
    WARM_UP_TICKS,
    Timings,
    bench_pose,
    classify_pose,
    describe_classification,
    measure_controller,
    measure_plant_step,
    measure_scenario,
    measure_shipped_scenario,
    measure_systems,
)
from singularity_osc.bench.timing import measure_overhead
from singularity_osc.diagrams.scenarios import LoadScenario

STAT_KEYS = ("median_us", "p99_us", "p999_us", "max_us", "over_1ms")
ROW_KEYS = ("robot", "pose", "component", *STAT_KEYS, "ratio_to_plain")
TRACKING_KEYS = ("robot", "component", "real_time_factor")
SCENARIO_KEYS = ("robot", "component", "scenario", "real_time_factor")
TICK_US = 1000.0  # the control period the ticks must fit in
# Targets of issue 10.
PAPER_OVER_PLAIN_MAX = 1.5
PAPER_P99_MAX_US = 500.0
PAPER_MAX_US = 100.0  # the Panda's median in the neighbourhood
REAL_TIME_FACTOR_MIN = 5.0
DEGENERATE_CLASSIFICATION_MAX_US = 1000.0


def tick_stats(values_us) -> dict[str, float]:
    """``STAT_KEYS`` of per-tick times [us]: the median, the 99th and 99.9th
    percentiles (numpy's linear interpolation), the maximum, and the
    fraction of the ticks that took longer than ``TICK_US``."""
    values = np.asarray(values_us, dtype=float)
    if values.ndim != 1 or values.size == 0:
        raise ValueError("tick_stats: needs a non-empty 1-D array of times")
    return {
        "median_us": float(np.median(values)),
        "p99_us": float(np.percentile(values, 99)),
        "p999_us": float(np.percentile(values, 99.9)),
        "max_us": float(np.max(values)),
        "over_1ms": float(np.count_nonzero(values > TICK_US)) / values.size,
    }


@dataclasses.dataclass
class ControllerBench:
    """Everything one controller bench measured.

    ``rows`` carry, besides the documented keys, ``cpu_median_us`` and
    ``cpu_p99_us`` (the thread's CPU time, for the text table; ``json_rows``
    drops them) and, for tracking runs and scenarios,
    ``cpu_real_time_factor``.
    """

    rows: list[dict]
    # (robot, pose name, BenchPose, classification, as intended)
    poses: list[tuple[str, str, object, str, bool]]
    notes: dict[tuple[str, str, str], str]
    overhead_us: dict[str, float]


def _row(robot, pose, component, timings: Timings, plain: Timings) -> dict:
    stats = tick_stats(timings.wall)
    cpu_median = float(np.median(timings.cpu))
    return {
        "robot": robot,
        "pose": pose,
        "component": component,
        **stats,
        "ratio_to_plain": stats["median_us"] / float(np.median(plain.wall)),
        "cpu_median_us": cpu_median,
        "cpu_p99_us": float(np.percentile(timings.cpu, 99)),
        "cpu_ratio_to_plain": cpu_median / float(np.median(plain.cpu)),
    }


def _expected_directions(pose: str) -> tuple[int, ...]:
    return {"regular": (0,), "neighbourhood": (1,), "degenerate": (1, 2)}[pose]


def controller_bench(
    robots: Sequence[str],
    ticks: int = DEFAULT_TICKS,
    warm_up: int = WARM_UP_TICKS,
    *,
    with_tracking: bool = True,
    scenarios: Sequence[str] = (),
    scenario_duration: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> ControllerBench:
    """Runs every measurement of the module docstring for ``robots``: with
    ``with_tracking`` the tracking run of each robot, and the shipped
    ``scenarios`` (for ``scenario_duration`` seconds each; None: their
    own)."""

    def say(text: str) -> None:
        if progress is not None:
            progress(text)

    rows, poses, notes = [], [], {}
    for robot in robots:
        for pose in POSES:
            bp = bench_pose(robot, pose)
            c = classify_pose(robot, np.array(bp.q))
            poses.append(
                (
                    robot,
                    pose,
                    bp,
                    describe_classification(c),
                    len(c.directions) in _expected_directions(pose),
                )
            )
            runs = {}
            for variant in CONTROLLER_VARIANTS:
                say(f"{robot} {pose}: controller_{variant}")
                runs[variant] = measure_controller(
                    robot, variant, bp.q, ticks, warm_up, bp.locked_joints
                )
            say(f"{robot} {pose}: plant_step")
            plant_step = measure_plant_step(
                robot, bp.q, ticks, warm_up, bp.locked_joints
            )
            say(f"{robot} {pose}: systems of the paper controller")
            systems = measure_systems(robot, bp.q, ticks, warm_up, bp.locked_joints)
            plain = runs["plain"].timings
            for variant, run in runs.items():
                rows.append(
                    _row(robot, pose, f"controller_{variant}", run.timings, plain)
                )
            notes[(robot, pose, "controller_paper")] = runs["paper"].case
            rows.append(_row(robot, pose, "plant_step", plant_step, plain))
            for name in SYSTEMS:
                rows.append(_row(robot, pose, name, systems.timings[name], plain))
                notes[(robot, pose, name)] = _calls_note(systems, name)
            wall = sum(systems.timings[name].wall for name in SYSTEMS)
            cpu = sum(systems.timings[name].cpu for name in SYSTEMS)
            notes[(robot, pose, "systems_sum")] = (
                f"{np.median(wall):9.1f} {np.percentile(wall, 99):9.1f} "
                f"{'':9s} {'':9s} {'':7s} {'':8s} "
                f"{np.median(cpu):9.1f} {np.percentile(cpu, 99):9.1f}  "
                f"(whole controller in the timed run: "
                f"{np.median(systems.controller.wall):.1f}, "
                f"CPU {np.median(systems.controller.cpu):.1f})"
            )
    if with_tracking:
        for robot in robots:
            say(f"{robot}: tracking")
            s = measure_scenario(robot)
            rows.append(
                {
                    "robot": robot,
                    "component": "tracking",
                    "real_time_factor": s.real_time_factor,
                    "cpu_real_time_factor": s.duration / s.cpu,
                }
            )
            notes[(robot, "", "tracking")] = _run_note(s)
    for name in scenarios:
        say(f"scenario {name}")
        s = measure_shipped_scenario(name, scenario_duration)
        rows.append(
            {
                "robot": LoadScenario(name=name).robot,
                "component": "scenario",
                "scenario": name,
                "real_time_factor": s.real_time_factor,
                "cpu_real_time_factor": s.duration / s.cpu,
            }
        )
        notes[(name, "", "scenario")] = _run_note(s)
    say("timing hook overhead")
    return ControllerBench(rows, poses, notes, measure_overhead())


def _calls_note(systems, name: str) -> str:
    """How often a system's callbacks ran: in total per tick, and the most
    any one of them ran in a tick (above 1: something computed twice)."""
    per_tick = systems.calls_per_tick[name]
    if not per_tick:
        return "not called"
    count = systems.callbacks[name]
    return (
        f"{per_tick:.2f} calls/tick over {count} callback"
        f"{'s' if count > 1 else ''}, each at most "
        f"{systems.max_calls_per_callback[name]:.0f}/tick"
    )


def _run_note(s) -> str:
    return (
        f"{s.duration:.1f} s simulated in {s.wall:.2f} s wall, "
        f"{s.cpu:.2f} s CPU; {s.case}"
    )


# --- output -----------------------------------------------------------------


def _find(rows, robot, pose, component) -> dict | None:
    for r in rows:
        if (r["robot"], r.get("pose"), r["component"]) == (robot, pose, component):
            return r
    return None


def targets(rows: list[dict]) -> list[tuple[bool, str]]:
    """(met, text) for each target of issue 10 that the rows cover, judged
    on the wall-clock numbers (the JSON ones); the CPU-time figures are
    added to the text when the rows have them."""

    def cpu(r: dict, key: str) -> str:
        value = r.get(f"cpu_{key}")
        if value is None:
            return ""
        text = f"x{value:.2f}" if key.startswith("ratio") else f"{value:.1f} us"
        return f" [CPU time: {text}]"

    out = []
    timed = [r for r in rows if r["component"] == "controller_paper"]
    for r in timed:
        where = f"{r['robot']} {r['pose']}"
        ratio = r["ratio_to_plain"]
        out.append(
            (
                ratio <= PAPER_OVER_PLAIN_MAX,
                f"{where}: controller_paper <= {PAPER_OVER_PLAIN_MAX}x "
                f"controller_plain (medians): x{ratio:.2f}" + cpu(r, "ratio_to_plain"),
            )
        )
    for r in timed:
        out.append(
            (
                r["p99_us"] <= PAPER_P99_MAX_US,
                f"{r['robot']} {r['pose']}: controller_paper p99 <= "
                f"{PAPER_P99_MAX_US:.0f} us: {r['p99_us']:.1f} us "
                f"({100.0 * r['over_1ms']:.1f} % of ticks over 1 ms)",
            )
        )
    paper = _find(rows, "panda", "neighbourhood", "controller_paper")
    if paper is not None:
        out.append(
            (
                paper["median_us"] <= PAPER_MAX_US,
                f"panda neighbourhood: controller_paper <= {PAPER_MAX_US:.0f} us "
                f"per tick (median): {paper['median_us']:.1f} us"
                + cpu(paper, "median_us"),
            )
        )
    for r in rows:
        if r["component"] == "scenario":
            out.append(
                (
                    r["real_time_factor"] >= REAL_TIME_FACTOR_MIN,
                    f"scenario {r['scenario']}: real-time factor >= "
                    f"{REAL_TIME_FACTOR_MIN:.0f}: {r['real_time_factor']:.2f}",
                )
            )
    for robot in dict.fromkeys(r["robot"] for r in rows):
        c = _find(rows, robot, "degenerate", "singularity_classifier")
        if c is None:
            continue
        for key in ("median_us", "p99_us"):
            out.append(
                (
                    c[key] < DEGENERATE_CLASSIFICATION_MAX_US,
                    f"{robot} degenerate: singularity_classifier < 1 ms per tick "
                    f"({key[:-3]}): {c[key]:.1f} us" + cpu(c, key),
                )
            )
    return out


_HEAD = f"{'robot':8s} {'pose':13s} {'component':22s}"
_WALL = ("median", "p99", "p99.9", "max", ">1ms %", "x plain")
_CPU = ("median", "p99", "x plain")


def format_row(r: dict, note: str = "") -> str:
    """One line of the text table: wall median, p99, p99.9, max [us], the
    percentage of ticks over 1 ms, the ratio to plain, then the CPU
    median, p99 and ratio."""
    return (
        f"{r['robot']:8s} {r['pose']:13s} {r['component']:22s} "
        f"{r['median_us']:9.1f} {r['p99_us']:9.1f} {r['p999_us']:9.1f} "
        f"{r['max_us']:9.1f} {100.0 * r['over_1ms']:7.1f} "
        f"{r['ratio_to_plain']:8.2f} "
        f"{r['cpu_median_us']:9.1f} {r['cpu_p99_us']:9.1f} "
        f"{r['cpu_ratio_to_plain']:8.2f}  {note}"
    ).rstrip()


def print_report(bench: ControllerBench, ticks: int, warm_up: int) -> None:
    """The readable table of ``bench``, then the targets."""
    print(
        f"controller bench: per 1 ms control tick in a closed-loop simulation "
        f"(discrete plant, goal = initial task pose), {ticks} ticks after "
        f"{warm_up} warm-up ticks; times in us; wall time (the JSON numbers), "
        f"then the thread's CPU time"
    )
    print("poses (SingularityClassifier defaults, at q0):")
    for robot, pose, bp, classification, ok in bench.poses:
        verdict = "as intended" if ok else "NOT AS INTENDED"
        if pose == "neighbourhood" and ok:
            verdict = "exactly one singular direction, as intended"
        print(f"  {robot:8s} {pose:13s} {bp.description}: {classification} [{verdict}]")
    print()
    wall_width = 9 * 4 + 4 + 7 + 1 + 8
    print(
        f"{'':{len(_HEAD)}s} {' wall '.center(wall_width, '-')} "
        f"{' CPU '.center(9 * 2 + 8 + 2, '-')}"
    )
    widths = (9, 9, 9, 9, 7, 8)
    print(
        f"{_HEAD} "
        + " ".join(f"{h:>{w}s}" for h, w in zip(_WALL, widths, strict=True))
        + " "
        + " ".join(f"{h:>{w}s}" for h, w in zip(_CPU, (9, 9, 8), strict=True))
        + "  notes"
    )
    last = None
    for r in bench.rows:
        if r["component"] in ("scenario", "tracking"):
            continue
        key = (r["robot"], r["pose"])
        if last is not None and key != last:
            _print_sum(bench, *last)
            print()
        last = key
        print(
            format_row(r, bench.notes.get((r["robot"], r["pose"], r["component"]), ""))
        )
    if last is not None:
        _print_sum(bench, *last)
    runs = [r for r in bench.rows if r["component"] in ("scenario", "tracking")]
    if runs:
        print()
        print("real-time factor (simulated / wall time; no visualisation):")
        for r in runs:
            if r["component"] == "tracking":
                label = f"{r['robot']} tracking"
                note = bench.notes.get((r["robot"], "", "tracking"), "")
            else:
                label = f"scenario {r['scenario']}"
                note = bench.notes.get((r["scenario"], "", "scenario"), "")
            print(
                f"  {label:28s} {r['real_time_factor']:7.2f} (CPU time: "
                f"{r['cpu_real_time_factor']:.2f}; {note})"
            )
    print()
    print("targets (judged on wall time):")
    for met, text in targets(bench.rows):
        print(f"  [{'met' if met else 'NOT MET'}] {text}")
    o = bench.overhead_us
    print()
    print(
        f"timing hook (@timed): {1e3 * o['inactive']:.0f} ns per call inactive, "
        f"{o['active']:.2f} us per call while a CallTimer records "
        f"({o['active_cpu']:.2f} us with cpu=True)"
    )


def _print_sum(bench: ControllerBench, robot: str, pose: str) -> None:
    text = bench.notes.get((robot, pose, "systems_sum"))
    if text is not None:
        print(f"{'':8s} {'':13s} {'sum of the systems':22s} {text}")


def json_rows(bench: ControllerBench) -> list[dict]:
    """The rows with exactly the documented keys."""
    out = []
    for r in bench.rows:
        keys = {"scenario": SCENARIO_KEYS, "tracking": TRACKING_KEYS}.get(
            r["component"], ROW_KEYS
        )
        out.append({k: r[k] for k in keys})
    return out
