"""``singularity-osc bench``: each section runs and prints well-formed JSON rows.

Timings are noisy, so only the structure and the sanity of the numbers are
asserted, never their size.
"""

import contextlib
import functools
import io
import json
import math

import numpy as np
import pytest

from singularity_osc.bench import controller as bench_controller
from singularity_osc.bench import report
from singularity_osc.cli import main
from singularity_osc.diagrams.scenarios import LoadScenario, scenario_names
from singularity_osc.models import get_robot_spec, robot_names

REQUIRED = {"section", "robot", "case", "median_us", "p99_us"}


@functools.cache
def section_rows(section):
    """The JSON rows of one section with 50 calls (run once per session)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["bench", "--section", section, "--calls", "50", "--json"])
    assert code == 0 and err.getvalue() == ""
    rows = json.loads(out.getvalue())
    assert isinstance(rows, list) and rows
    return rows


@pytest.mark.parametrize("section", ["kinematics", "classifier", "sharing", "dispatch"])
def test_section_rows_are_well_formed(section):
    rows = section_rows(section)
    for r in rows:
        assert REQUIRED <= set(r), r
        assert r["section"] == section
        assert r["robot"] in robot_names()
        assert isinstance(r["case"], str) and r["case"]
        assert r["calls"] == 50
        for key in ("median_us", "p99_us"):
            assert math.isfinite(r[key]) and r[key] > 0, (key, r)
        assert r["p99_us"] >= r["median_us"]
        for key, value in r.items():
            if isinstance(value, float):
                assert math.isfinite(value), (key, r)
    # Every robot, and one row per case and robot.
    assert {r["robot"] for r in rows} == set(robot_names())
    keys = [(r["robot"], r["case"]) for r in rows]
    assert len(keys) == len(set(keys))


def test_kinematics_rows_keep_their_original_keys():
    rows = section_rows("kinematics")
    assert {r["call"] for r in rows} >= {"svd(J)", "set_positions+all_quantities"}
    assert all(r["call"] == r["case"] for r in rows)


def test_classifier_cases_classify_what_they_name():
    rows = section_rows("classifier")
    types = {(r["robot"], r["case"]): r["types"] for r in rows}
    assert types[("puma560", "regular")] == "-"
    assert types[("puma560", "one_at(elbow_lock)")] == "1"
    assert sorted(types[("puma560", "double_zero_warm")]) == ["1", "2"]
    assert types[("panda", "outstretched_exact_cold")] == "1"


def test_sharing_rows_name_the_three_designs():
    rows = section_rows("sharing")
    for robot in robot_names():
        cases = {r["case"]: r for r in rows if r["robot"] == robot}
        assert {"plant_only", "shared_robot_model", "private_quantities"} <= set(cases)
        assert cases["shared_robot_model"]["quantities_per_step"] == 1
        assert cases["private_quantities"]["quantities_per_step"] == 3
        assert cases["shared_robot_model"]["ratio_to_shared"] == 1.0


def test_dispatch_rows_are_the_chains_and_their_slope():
    rows = section_rows("dispatch")
    for robot in robot_names():
        mine = {r["systems"]: r for r in rows if r["robot"] == robot}
        assert sorted(mine) == [0, 1, 2, 4, 8]
        n = len(get_robot_spec(robot).nominal_q)
        for k, r in mine.items():
            assert r["case"] == f"chain_of_{k}" and r["joints"] == n
        # The slope is the one the rows' own medians give.
        slope = (mine[8]["median_us"] - mine[0]["median_us"]) / 8
        assert all(r["per_system_us"] == pytest.approx(slope) for r in mine.values())


def test_text_table(capsys):
    code = main(["bench", "--section", "kinematics", "--calls", "20"])
    out, _ = capsys.readouterr()
    assert code == 0
    assert out.splitlines()[0].split()[:3] == ["section", "robot", "case"]
    assert len(out.splitlines()) == 1 + len(section_rows("kinematics"))


@pytest.mark.parametrize("option", ["--calls", "--ticks"])
@pytest.mark.parametrize("count", ["0", "-5", "ten"])
def test_bad_count_is_a_one_line_error(capsys, option, count):
    code = main(["bench", "--section", "kinematics", f"{option}={count}"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    (line,) = err.strip().splitlines()
    assert line.startswith(f"singularity-osc bench: error: {option}")


# --- the controller section (the default) -----------------------------------


@functools.cache
def controller_output():
    """stdout and stderr of the default section with 20 ticks (run once)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["bench", "--ticks", "20", "--scenario-duration", "0.02", "--json"])
    assert code == 0
    return out.getvalue(), err.getvalue()


def test_controller_json_has_every_row_and_nothing_else():
    out, err = controller_output()
    rows = json.loads(out)  # the whole of stdout is one JSON list
    assert isinstance(rows, list)
    assert "bench controller:" in err  # progress went to stderr
    runs = ("scenario", "tracking")
    timed = [r for r in rows if r["component"] not in runs]
    tracking = [r for r in rows if r["component"] == "tracking"]
    scenarios = [r for r in rows if r["component"] == "scenario"]
    keys = [(r["robot"], r["pose"], r["component"]) for r in timed]
    assert len(keys) == len(set(keys))
    assert set(keys) == {
        (robot, pose, component)
        for robot in robot_names()
        for pose in ("regular", "neighbourhood", "degenerate")
        for component in (
            "controller_paper",
            "controller_plain",
            "controller_damped",
            "plant_step",
            *bench_controller.SYSTEMS,
        )
    }
    for r in timed:
        assert set(r) == {
            "robot",
            "pose",
            "component",
            "median_us",
            "p99_us",
            "p999_us",
            "max_us",
            "over_1ms",
            "ratio_to_plain",
        }, r
    assert sorted(r["robot"] for r in tracking) == sorted(robot_names())
    for r in tracking:
        assert set(r) == {"robot", "component", "real_time_factor"}
        assert math.isfinite(r["real_time_factor"]) and r["real_time_factor"] > 0
    assert [r["scenario"] for r in scenarios] == scenario_names()
    for r in scenarios:
        assert set(r) == {"robot", "component", "scenario", "real_time_factor"}
        assert r["robot"] == LoadScenario(name=r["scenario"]).robot
        assert math.isfinite(r["real_time_factor"]) and r["real_time_factor"] > 0


def test_controller_numbers_are_finite_and_positive():
    rows = json.loads(controller_output()[0])
    for r in rows:
        if r["component"] in ("scenario", "tracking"):
            continue
        values = [r["median_us"], r["p99_us"], r["ratio_to_plain"]]
        assert all(math.isfinite(v) for v in values), r
        assert r["max_us"] >= r["p999_us"] >= r["p99_us"] >= r["median_us"], r
        assert 0.0 <= r["over_1ms"] <= 1.0, r
        # A system that a tick never calls has 0: the Type 1 strategy at a
        # regular pose (nothing reads its tasks outside the neighbourhood).
        may_be_zero = r["component"] in bench_controller.SYSTEMS and (
            r["pose"] == "regular"
        )
        if may_be_zero:
            assert r["median_us"] >= 0, r
        else:
            assert r["median_us"] > 0 and r["ratio_to_plain"] > 0, r
        if r["component"] == "controller_plain":
            assert r["ratio_to_plain"] == 1.0
    regular = {
        r["component"]: r
        for r in rows
        if r.get("pose") == "regular" and r["robot"] == "panda"
    }
    for name in bench_controller.SYSTEMS:
        if name != "type1_strategy":
            assert regular[name]["median_us"] > 0, name


@pytest.mark.parametrize("robot", ["panda", "puma560"])
def test_neighbourhood_poses_have_exactly_one_singular_direction(robot):
    pose = bench_controller.bench_pose(robot, "neighbourhood")
    (direction,) = bench_controller.classify_pose(robot, np.array(pose.q)).directions
    assert direction.kind == 1 and not direction.at_zero
    regular = bench_controller.bench_pose(robot, "regular")
    assert bench_controller.classify_pose(robot, np.array(regular.q)).directions == ()
    degenerate = bench_controller.bench_pose(robot, "degenerate")
    c = bench_controller.classify_pose(robot, np.array(degenerate.q))
    assert all(d.at_zero and d.degenerate for d in c.directions)


def test_measurement_functions_run_on_a_few_ticks():
    q = bench_controller.bench_pose("puma560", "degenerate").q
    run = bench_controller.measure_controller("puma560", "paper", q, 5, 2)
    for clock in (run.timings.wall, run.timings.cpu):
        assert clock.shape == (5,) and np.all(clock > 0)
    assert "in nbhd 100%" in run.case
    systems = bench_controller.measure_systems("puma560", q, 5, 2)
    assert set(systems.timings) == set(bench_controller.SYSTEMS)
    # Every system runs at the double zero; the classifier once for its
    # classification (cached) and once for its memory update.
    for t in systems.timings.values():
        assert t.wall.shape == t.cpu.shape == (5,)
        assert np.all(t.wall > 0)
    assert systems.calls_per_tick["singularity_classifier"] == 2
    # ... and no callback of any system runs twice in a tick.
    assert systems.max_calls_per_callback == dict.fromkeys(
        bench_controller.SYSTEMS, 1.0
    )
    assert systems.callbacks["singularity_classifier"] == 2
    assert np.all(systems.controller.wall > 0)
    plant = bench_controller.measure_plant_step("puma560", q, 5, 2)
    assert plant.wall.shape == (5,) and np.all(plant.wall > 0)


def test_panda_degenerate_run_stays_at_the_exact_singularity():
    # Unlocked, the arm leaves sigma_min ~ 0 within ~5 ticks; the bench
    # locks q4 and q5 in the simulated plant so that the kernel search runs
    # on every measured tick.
    pose = bench_controller.bench_pose("panda", "degenerate")
    assert pose.locked_joints == (3, 4)
    run = bench_controller.measure_controller(
        "panda", "paper", pose.q, 3, 10, pose.locked_joints
    )
    assert "at zero 100%" in run.case


def test_scenario_goals_move_and_come_back():
    # The tracking scenarios' goals are trajectory segments of the product's
    # own TaskTrajectory (checked in test_trajectories.py).
    q0, segments = bench_controller.scenario_segments("puma560")
    assert [seg.type for seg in segments] == ["move", "return"]
    assert np.linalg.norm(segments[0].offset) == pytest.approx(0.1)
    q0, (move,) = bench_controller.scenario_segments("panda")
    np.testing.assert_array_equal(q0, get_robot_spec("panda").named_poses["ready"])
    assert (move.type, move.offset, move.duration) == ("move", [0.8, 0.0, 0.0], 2.0)


def test_controller_text_report(capsys):
    bench = report.controller_bench(
        ["puma560"],
        ticks=3,
        warm_up=2,
        with_tracking=False,
        scenarios=["puma_multi"],
        scenario_duration=0.02,
    )
    report.print_report(bench, 3, 2)
    out = capsys.readouterr().out
    assert "p99.9" in out and ">1ms %" in out
    assert "scenario puma_multi" in out
    assert "scenario puma_multi: real-time factor >= 5:" in out
    assert "puma560 degenerate: controller_paper p99 <= 500 us:" in out
    assert "elbow_lock, q3 = Q3_ELBOW_LOCK + 0.05: 1 singular direction" in out
    assert "exactly one singular direction, as intended" in out
    table = [line for line in out.splitlines() if line.startswith("puma560 ")]
    assert sum(line.split()[2] == "controller_paper" for line in table) == 3
    assert "targets (judged on wall time):" in out
    assert "puma560 degenerate: singularity_classifier < 1 ms" in out


# --- the statistics and the table, on made-up numbers ------------------------


def test_tick_stats_against_sorted_values():
    # 1000 ticks: 1, 2, ..., 1000 us, then the 5 slowest made > 1 ms.
    values = np.arange(1.0, 1001.0)
    values[-5:] = [1000.5, 1200.0, 1500.0, 2000.0, 9000.0]
    rng = np.random.default_rng(3)
    stats = report.tick_stats(rng.permutation(values))
    assert set(stats) == set(report.STAT_KEYS)
    assert stats["median_us"] == 500.5
    # numpy's linear interpolation: rank p/100 * (n - 1) of the sorted values.
    assert stats["p99_us"] == pytest.approx(990.0 + 0.01 * 1.0)
    ordered = np.sort(values)
    rank = 0.999 * 999
    expected = ordered[int(rank)] + (rank - int(rank)) * (
        ordered[int(rank) + 1] - ordered[int(rank)]
    )
    assert stats["p999_us"] == pytest.approx(expected)
    assert stats["max_us"] == 9000.0
    assert stats["over_1ms"] == 5 / 1000  # 1000.0 itself is not over


def test_tick_stats_rejects_no_ticks():
    with pytest.raises(ValueError, match="tick_stats"):
        report.tick_stats([])


def test_format_row_prints_every_statistic():
    row = {
        "robot": "panda",
        "pose": "degenerate",
        "component": "controller_paper",
        **report.tick_stats([100.0, 200.0, 300.0, 2500.0]),
        "ratio_to_plain": 1.25,
        "cpu_median_us": 240.0,
        "cpu_p99_us": 2000.0,
        "cpu_ratio_to_plain": 1.5,
    }
    fields = report.format_row(row, "a note").split()
    assert fields[:3] == ["panda", "degenerate", "controller_paper"]
    assert fields[3:12] == [
        "250.0",  # median
        "2434.0",  # p99: 300 + 0.97 * 2200
        "2493.4",  # p99.9: 300 + 0.997 * 2200
        "2500.0",  # max
        "25.0",  # % over 1 ms
        "1.25",
        "240.0",
        "2000.0",
        "1.50",
    ]
    assert fields[12:] == ["a", "note"]


def test_targets_cover_every_pose_and_scenario():
    def paper(robot, pose, median, p99, ratio):
        return {
            "robot": robot,
            "pose": pose,
            "component": "controller_paper",
            "median_us": median,
            "p99_us": p99,
            "over_1ms": 0.0,
            "ratio_to_plain": ratio,
        }

    rows = [
        paper("panda", "neighbourhood", 90.0, 400.0, 1.4),
        paper("puma560", "degenerate", 300.0, 700.0, 1.6),
        {
            "robot": "panda",
            "component": "scenario",
            "scenario": "panda_type1",
            "real_time_factor": 6.0,
        },
        {"robot": "panda", "component": "tracking", "real_time_factor": 1.0},
    ]
    ratio = "controller_paper <= 1.5x controller_plain (medians)"
    p99 = "controller_paper p99 <= 500 us"
    assert report.targets(rows) == [
        (True, f"panda neighbourhood: {ratio}: x1.40"),
        (False, f"puma560 degenerate: {ratio}: x1.60"),
        (True, f"panda neighbourhood: {p99}: 400.0 us (0.0 % of ticks over 1 ms)"),
        (False, f"puma560 degenerate: {p99}: 700.0 us (0.0 % of ticks over 1 ms)"),
        (
            True,
            "panda neighbourhood: controller_paper <= 100 us per tick "
            "(median): 90.0 us",
        ),
        (True, "scenario panda_type1: real-time factor >= 5: 6.00"),
    ]
