"""The random campaign (``analysis.campaign``) and the ``campaign`` command."""

import importlib.util
import json
import math
import sys
import time

import numpy as np
import pytest

from singularity_osc import cli
from singularity_osc.analysis import campaign as dut
from singularity_osc.analysis.campaign import sampling, sign_flips
from singularity_osc.analysis.campaign.trial import simulate_trial
from singularity_osc.core.osc import VARIANTS
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.models import get_robot_spec, robot_names

HAVE_DASK = importlib.util.find_spec("dask") is not None and (
    importlib.util.find_spec("distributed") is not None
)


def run_cli(capsys, argv):
    """``cli.main(argv)`` (a list, or a string split at spaces); returns
    (exit code, stdout, stderr)."""
    if isinstance(argv, str):
        argv = argv.split()
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def without_timing(trial: dict) -> dict:
    return {k: v for k, v in trial.items() if k not in dut.TIMING_KEYS}


# --- sampling ---------------------------------------------------------------------


@pytest.mark.parametrize("robot", robot_names())
def test_sampling_is_reproducible_from_seed_and_index_alone(robot):
    later = dut.sample_trial(robot, 11, 7)
    for i in range(7):  # other draws in between change nothing
        dut.sample_trial(robot, 11, i)
    again = dut.sample_trial(robot, 11, 7)
    np.testing.assert_array_equal(later.q0, again.q0)
    assert later.X_goal.IsExactlyEqualTo(again.X_goal)
    assert later.start_family == again.start_family
    assert later.goal_reachable == again.goal_reachable
    other_index = dut.sample_trial(robot, 11, 8)
    other_seed = dut.sample_trial(robot, 12, 7)
    assert not np.array_equal(later.q0, other_index.q0)
    assert not np.array_equal(later.q0, other_seed.q0)


@pytest.mark.parametrize("robot", robot_names())
def test_sampling_covers_singular_starts_and_unreachable_goals(robot):
    model = sampling.robot_model(robot)
    info = model.info
    specs = [dut.sample_trial(robot, 0, i) for i in range(200)]
    singular = [s for s in specs if s.start_singular]
    unreachable = [s for s in specs if not s.goal_reachable]
    assert 0.2 <= len(singular) / len(specs) <= 0.4
    assert 0.3 <= len(unreachable) / len(specs) <= 0.5
    assert {s.start_family for s in singular} == set(
        get_robot_spec(robot).singular_families
    )
    for s in specs:
        assert np.all(s.q0 >= info.q_lower) and np.all(s.q0 <= info.q_upper)
        model.plant.SetPositions(model.context, s.q0)
        rq = compute_robot_quantities(model.plant, model.context, info.task_frame)
        assert s.X0.IsNearlyEqualTo(rq.X_WT, 1e-12)
        if s.start_singular:  # exactly singular
            assert rq.sigma[-1] < 1e-9 * rq.sigma[0], (s.start_family, rq.sigma)
        else:
            assert np.all(s.q0 >= info.q_lower + sampling.LIMIT_MARGIN)
            assert np.all(s.q0 <= info.q_upper - sampling.LIMIT_MARGIN)
        if s.goal_reachable:
            assert s.X_goal.IsNearlyEqualTo(sampling.task_pose(model, s.q_goal), 1e-12)
            assert np.all(s.q_goal >= info.q_lower + sampling.LIMIT_MARGIN)
            assert np.all(s.q_goal <= info.q_upper - sampling.LIMIT_MARGIN)
        else:
            distance = np.linalg.norm(s.X_goal.translation() - model.shoulder)
            assert distance >= sampling.UNREACHABLE_FACTOR[0] * model.reach - 1e-12
            np.testing.assert_array_equal(
                s.X_goal.rotation().matrix(), s.X0.rotation().matrix()
            )


@pytest.mark.parametrize("robot", robot_names())
def test_reach_bound_bounds_the_task_point_distance(robot):
    model = sampling.robot_model(robot)
    info = model.info
    rng = np.random.default_rng(0)
    distances = [
        np.linalg.norm(
            sampling.task_pose(
                model, rng.uniform(info.q_lower, info.q_upper)
            ).translation()
            - model.shoulder
        )
        for _ in range(300)
    ]
    assert max(distances) <= model.reach
    assert max(distances) > 0.7 * model.reach  # and is not a loose bound


@pytest.mark.parametrize("robot", robot_names())
def test_goals_stay_inside_the_cartesian_limits(robot):
    # The trajectory's peak speed (sampled finely) is within the robot's
    # Cartesian speed limits for every trial of the default duration.
    v_max, w_max = sampling.robot_model(robot).info.task_speed_limit
    for index in range(60):
        spec = dut.sample_trial(robot, 2, index)
        trajectory = dut.trial_trajectory(spec, dut.DEFAULT_DURATION)
        speeds = np.array(
            [
                trajectory.evaluate(t)[1]
                for t in np.linspace(0, trajectory.duration, 801)
            ]
        )
        assert np.linalg.norm(speeds[:, :3], axis=1).max() <= v_max * (1 + 1e-9)
        assert np.linalg.norm(speeds[:, 3:], axis=1).max() <= w_max * (1 + 1e-9)
        if spec.goal_reachable:  # held long enough to settle
            assert trajectory.duration - sampling.move_time(spec) >= 2.0


def test_bad_sampling_arguments_are_refused():
    with pytest.raises(ValueError, match="unknown robot"):
        dut.sample_trial("kr6", 0, 0)
    with pytest.raises(ValueError, match="index"):
        dut.sample_trial("panda", 0, -1)
    with pytest.raises(ValueError, match="seed"):
        dut.sample_trial("panda", 1.5, 0)


def test_trial_trajectory_moves_to_the_goal_then_holds():
    spec = dut.sample_trial("panda", 0, 3)
    trajectory = dut.trial_trajectory(spec, dut.DEFAULT_DURATION)
    T = sampling.move_time(spec)
    assert sampling.MOVE_TIME <= T <= sampling.MAX_MOVE_TIME
    assert trajectory.breaks == pytest.approx((0.0, T, dut.DEFAULT_DURATION))
    assert trajectory.evaluate(0.0)[0].IsNearlyEqualTo(spec.X0, 1e-12)
    assert trajectory.evaluate(T)[0].IsNearlyEqualTo(spec.X_goal, 1e-9)
    short = dut.trial_trajectory(spec, 0.3)
    assert short.breaks == pytest.approx((0.0, 0.2, 0.3))
    assert short.final_pose.IsNearlyEqualTo(spec.X_goal, 1e-9)


# --- the classifier check ---------------------------------------------------------


@pytest.mark.parametrize(
    ("robot", "pose"), [("panda", "axes137"), ("puma560", "elbow_wrist_double")]
)
def test_flipped_svd_is_an_svd_of_the_same_jacobian(robot, pose):
    model = sampling.robot_model(robot)
    model.plant.SetPositions(model.context, model.info.named_poses[pose])
    rq = compute_robot_quantities(model.plant, model.context, model.info.task_frame)
    rng = np.random.default_rng(1)
    permuted = False
    for _ in range(20):
        U, sigma, V = sign_flips.flipped_svd(rq.U, rq.sigma, rq.V, rng)
        np.testing.assert_allclose(U @ np.diag(sigma) @ V[:, :6].T, rq.J, atol=1e-12)
        np.testing.assert_allclose(U.T @ U, np.eye(6), atol=1e-12)
        np.testing.assert_allclose(V.T @ V, np.eye(len(V)), atol=1e-12)
        permuted |= not np.allclose(np.abs(U), np.abs(rq.U))
    # A zero singular value (twice at the PUMA's double zero, or with the
    # Panda's ker J column) makes column permutations possible.
    assert permuted or robot == "panda"


def test_sign_flip_check_counts_no_change_on_singular_postures():
    from singularity_osc.core.classification import ClassifierParams

    model = sampling.robot_model("puma560")
    q = np.array([model.info.named_poses[p] for p in ("elbow_wrist_double", "qr")])
    checks, changes = sign_flips.sign_flip_check(
        model, q, np.zeros_like(q), [0, 1], ClassifierParams(), np.random.default_rng(0)
    )
    # Two states, each corner's parameters (the controller classifies with
    # the four), FLIPS_PER_STATE flips each.
    assert checks == 2 * 4 * sign_flips.FLIPS_PER_STATE
    assert changes == 0


# --- one trial and aggregation ------------------------------------------------------


def test_run_trial_is_deterministic_and_reuses_the_built_loop():
    first = dut.run_trial("puma560", 5, 0, 0.05)
    second = dut.run_trial("puma560", 5, 0, 0.05)
    assert without_timing(first) == without_timing(second)
    assert second["build_time_s"] == 0.0  # the cached loop
    assert first["controller"] == "paper"  # the default variant
    assert first["ticks"] == 51
    assert not first["any_nan"] and first["error"] is None
    json.dumps(first, allow_nan=False)  # plain values only
    with pytest.raises(ValueError, match="duration"):
        dut.run_trial("puma560", 5, 0, 0.0)
    with pytest.raises(ValueError, match="controller must be one of"):
        dut.run_trial("puma560", 5, 0, 0.05, "pid")


def test_panda_trial_0_of_seed_0_reaches_its_goal():
    """A goal that the paper controller missed by 2.2 mm (in the
    neighbourhood the whole run, on the Type 1 / Type 2 border): Type 1
    decided toward / away by c = g_hat . a_hat, which had the opposite sign
    of the rate of sigma of the motion along v_s it commands, and drove
    against the Type 2 rotation it was blended with (``core.strategies``
    docstring). Fails on the previous rule (measured: 2.19 mm)."""
    trial = dut.run_trial("panda", 0, 0)
    assert trial["goal_reachable"] and trial["crossed_neighbourhood"]
    assert set(trial["singular_types_seen"]) == {1, 2}
    assert trial["goal_reached"], trial["final_position_error"]
    assert trial["command_over_limit_ticks"] == trial["law_over_limit_ticks"] == 0
    assert trial["max_velocity_ratio"] < 1.0


def test_ur5_trial_1_of_seed_9_releases_the_type2_memory_and_closes_in():
    """A reachable goal with the Type 2 singular value inside
    ``Type2Params.side_band`` the whole run (4e-4 .. 4e-3 before, 1.5e-3 ..
    6e-3 now): the side taken
    while F*_s > 0 was kept after F*_s changed sign, and the rotation pushed
    the task away from the goal and lowered sigma (measured: 5.43 mm off at
    the end). With the memory released where F*_s crosses 0
    (``Type2Params.side_release``) the error shrinks through the hold (1.30
    mm at 4 s; sigma 4e-3 times 0.4 rad/s closes it at about 1.5 mm/s, so
    the goal is not yet within 1 mm: the README's UR5 campaign says so)."""
    trial = dut.run_trial("ur5", 9, 1)
    assert trial["goal_reachable"] and trial["crossed_neighbourhood"]
    assert trial["final_position_error"] < 2e-3
    assert trial["command_over_limit_ticks"] == trial["law_over_limit_ticks"] == 0
    assert trial["max_velocity_ratio"] < 1.0


def test_panda_trial_304_of_seed_0_leaves_the_singularity_toward_its_posture():
    """Starts at the outstretched singularity (q4 = -0.467) with the goal's
    q4 at -1.03, on the bent-elbow side. Leaving it by joint-limit headroom
    (``Type1Params.crossing = "headroom"``, the rule before) took the
    hyperextended side toward q4's upper limit (0.49 rad of room against
    0.33 to q2's limit on the other) and stalled with q3 and q4 at their
    stop points (measured: 16.9 mm off); toward the nominal posture (q4 =
    -2.36) it reaches the goal."""
    trial = dut.run_trial("panda", 0, 304)
    assert trial["goal_reachable"] and trial["start_family"] == "outstretched"
    assert trial["goal_reached"], trial["final_position_error"]
    assert trial["command_over_limit_ticks"] == 0
    assert trial["max_velocity_ratio"] < 1.0


def test_panda_trial_75_of_seed_0_keeps_the_type2_memory_near_sigma_zero():
    """Starts exactly singular with F* = 0: the Type 2 side is remembered
    from the first tick and F*_s changes sign on the second, at sigma ~ 0,
    where the induced side is a weak guide (b = w(sigma / side_band) < 1/2)
    and the memory is not released (measured: released there too, the trial
    ended 1.37 mm off; kept, it reaches its goal)."""
    trial = dut.run_trial("panda", 0, 75)
    assert trial["goal_reachable"] and trial["start_singular"]
    assert trial["goal_reached"], trial["final_position_error"]
    assert trial["command_over_limit_ticks"] == trial["law_over_limit_ticks"] == 0


def test_ur5_trial_313_of_seed_0_has_no_weight_swap_in_its_degenerate_cluster():
    """Two Type 1 directions of a degenerate cluster whose inverse inertias
    cross at t = 0.429 s: with the cluster's eigenvalues handed out by their
    order, their strategy weights (0.25 and 0.98) swapped on that tick and
    the law's torque stepped by 69.7 N m on joint 2
    (``ClassifierParams.inertia_band``; measured now: 4.7 N m at most)."""
    run = simulate_trial("ur5", 0, 313, 4.0, "paper")
    assert run.error is None
    law = np.asarray(run.log["osc_torque"])
    steps = np.abs(np.diff(law, axis=0)).max(axis=1)
    assert steps.max() < 10.0, (steps.max(), run.log["time"][steps.argmax() + 1])


@pytest.mark.xfail(
    strict=True,
    reason=(
        "known miss, not fixed: starts at axes137 with the goal's q4 0.05 rad "
        "below joint 4's stop point; the paper's controller drives q4 to the "
        "stop point (held there in 2323 of 4001 ticks) and stalls 3.93 mm off "
        "with two directions in the neighbourhood (sigma 0.035 and 0.023), "
        "the task command 0.38 m/s^2 unrealised; damped never reaches the "
        "stop point and ends 8e-9 m off"
    ),
)
def test_panda_trial_114_of_seed_0_reaches_its_goal():
    trial = dut.run_trial("panda", 0, 114)
    assert trial["goal_reached"], trial["final_position_error"]


TASK_KEYS = (
    "robot",
    "seed",
    "index",
    "duration",
    "start_family",
    "start_singular",
    "goal_reachable",
    "q0",
    "goal_position",
    "goal_quaternion_wxyz",
)


def test_run_trial_runs_the_same_task_with_each_variant():
    runs = {v: dut.run_trial("puma560", 6, 1, 0.05, v) for v in VARIANTS}
    for v, trial in runs.items():
        assert trial["controller"] == v
        assert {k: trial[k] for k in TASK_KEYS} == {
            k: runs["paper"][k] for k in TASK_KEYS
        }
        json.dumps(trial, allow_nan=False)
    # The classifier's sign-flip check runs once per index: in the paper run.
    for v in VARIANTS[1:]:
        assert runs[v]["sign_flip_checks"] == runs[v]["verdict_changes"] == 0


def test_check_variants():
    assert dut.check_variants(["damped", "paper"]) == ("paper", "damped")
    for bad, message in [
        ("paper", "got the string"),
        ((), "at least one"),
        (("paper", "pid"), "unknown controller 'pid'"),
        (("plain", "plain"), "'plain' is given more than once"),
    ]:
        with pytest.raises(ValueError, match=message):
            dut.check_variants(bad)


def hand_trial(index, controller="paper", **overrides):
    trial = {
        "index": index,
        "controller": controller,
        "duration": 1.5,
        "start_singular": False,
        "goal_reachable": True,
        "error": None,
        "any_nan": False,
        "crossed_neighbourhood": False,
        "torque_limit_violation": False,
        "joint_limit_violation": False,
        "joints_at_limit": [],
        "activation_zone_ticks": 0,
        "velocity_limit_exceeded": False,
        "rate_limited_ticks": 0,
        "rate_bound_ticks": 0,
        "law_over_limit_ticks": 0,
        "command_steps_over_limit": 0,
        "max_torque_step": 1.0,
        "max_command_step": 0.5,
        "command_step_p999_max": 0.25,
        "law_step_p999_max": 0.5,
        "max_command_step_event": "",
        "final_position_error": 0.001,
        "final_orientation_error": 0.01,
        "goal_reached": True,
        "settle_time": 1.25,
        "sign_flip_checks": 10 if controller == "paper" else 0,
        "verdict_changes": 0,
    }
    trial.update(overrides)
    return trial


def test_the_laws_p999_of_runs_journaled_before_it_was_measured_is_left_out():
    # A journal of an older version has no law_step_p999_max: its runs
    # count for nothing in the mean, and with none at all the mean is None.
    old = hand_trial(0)
    del old["law_step_p999_max"]
    new = hand_trial(1, law_step_p999_max=0.125)
    mixed = dut.aggregate("panda", [old, new])["by_controller"]["paper"]
    assert mixed["mean_law_step_p999"] == 0.125
    assert mixed["mean_command_step_p999"] == 0.25  # both runs
    only_old = dut.aggregate("panda", [old])["by_controller"]["paper"]
    assert only_old["mean_law_step_p999"] is None


def test_aggregate_of_hand_made_trials():
    trials = [
        hand_trial(0, crossed_neighbourhood=True, start_singular=True),
        hand_trial(
            1,
            goal_reachable=False,
            goal_reached=False,
            crossed_neighbourhood=True,
            torque_limit_violation=True,
            max_torque_step=50.0,
            max_command_step=20.0,
            command_step_p999_max=0.75,
            command_steps_over_limit=3,
            rate_limited_ticks=2,
            max_command_step_event="entry",
            final_position_error=0.9,  # unreachable: not a reachable error
            joints_at_limit=[4],
            activation_zone_ticks=100,
            velocity_limit_exceeded=True,
            settle_time=None,
        ),
        hand_trial(
            2,
            final_position_error=0.02,
            final_orientation_error=0.2,
            goal_reached=False,
            settle_time=None,
            max_command_step=1.5,
        ),
        hand_trial(
            3,
            any_nan=True,
            error="RuntimeError: diverged",
            max_torque_step=math.nan,
            max_command_step=math.nan,
            command_step_p999_max=None,
            final_position_error=math.nan,
            goal_reached=False,
            settle_time=None,
            joint_limit_violation=True,
            verdict_changes=2,
        ),
        hand_trial(4, settle_time=2.75, max_command_step=1.0),
    ]
    s = dut.aggregate("panda", trials, seed=4)
    assert set(dut.SUMMARY_KEYS) <= set(s)
    assert s["robot"] == "panda" and s["trials"] == 5 and s["seed"] == 4
    assert s["controllers"] == ["paper"] and s["runs"] == 5
    assert s["starts_singular"] == 1 and s["unreachable_goals"] == 1
    assert s["verdict_changes_under_sign_flip"] == 2
    assert s["sign_flip_checks"] == 50
    assert s["simulated_time_s"] == 7.5
    c = s["by_controller"]["paper"]
    assert set(dut.CONTROLLER_SUMMARY_KEYS) <= set(c)
    assert c["runs"] == 5
    assert c["crossed_neighbourhood"] == 2
    assert c["nan_runs"] == 1 and c["failed_runs"] == 1
    assert c["errors"] == ["RuntimeError: diverged"]
    assert c["torque_limit_violations"] == 1
    assert c["joint_limit_violations"] == 1
    assert c["runs_at_joint_limit"] == 1
    assert c["activation_zone_runs"] == 1
    assert c["velocity_limit_exceeded_runs"] == 1
    assert c["rate_limited_runs"] == 1
    assert c["command_over_limit_runs"] == 1
    # Reachable: 0, 2, 3 (NaN: not reached), 4; reached: 0 and 4.
    assert c["reachable_goals"] == 4 and c["reached_goals"] == 2
    assert c["reached_goals_percent"] == 50.0
    assert c["mean_settle_time"] == 2.0  # (1.25 + 2.75) / 2
    assert c["worst_command_step"] == 20.0 and c["worst_command_step_trial"] == 1
    assert c["median_command_step"] == 1.25  # of 0.5, 20, 1.5, 1.0 (NaN left out)
    assert c["mean_command_step_p999"] == 0.375  # (3 x 0.25 + 0.75) / 4, None out
    assert c["mean_law_step_p999"] == 0.5
    assert c["worst_torque_step"] == 50.0 and c["worst_torque_step_trial"] == 1
    assert c["max_command_step_events"]["entry"] == 1
    assert c["max_command_step_events"][""] == 4
    assert c["worst_final_error_reachable"] == 0.02
    assert c["worst_final_error_reachable_trial"] == 2
    assert c["worst_final_orientation_error_reachable"] == 0.2
    json.dumps(s, allow_nan=False)
    # Pure: the same input, the same table.
    assert dut.aggregate("panda", trials, seed=4) == s


def test_aggregate_per_controller_counts_the_task_and_the_classifier_once():
    trials = [
        hand_trial(i, v, start_singular=i == 0, verdict_changes=int(v == "paper"))
        for i in range(3)
        for v in ("paper", "damped")
    ]
    trials[1]["max_command_step"] = 7.0  # trial 0, damped
    s = dut.aggregate("puma560", trials, ["paper", "damped"])
    assert s["controllers"] == ["paper", "damped"]
    assert s["trials"] == 3 and s["runs"] == 6
    assert s["starts_singular"] == 1
    assert s["sign_flip_checks"] == 30 and s["verdict_changes_under_sign_flip"] == 3
    assert s["by_controller"]["paper"]["runs"] == 3
    assert s["by_controller"]["damped"]["worst_command_step"] == 7.0
    assert s["by_controller"]["paper"]["worst_command_step"] == 0.5
    # The controllers default to the trials', in VARIANTS order.
    assert dut.aggregate("puma560", trials[::-1])["controllers"] == ["paper", "damped"]
    with pytest.raises(ValueError, match="damped are not of this campaign"):
        dut.aggregate("puma560", trials, ["paper"])


def test_aggregate_without_reachable_goals_reports_none():
    s = dut.aggregate(
        "puma560", [hand_trial(0, goal_reachable=False, goal_reached=False)]
    )
    c = s["by_controller"]["paper"]
    assert c["worst_final_error_reachable"] is None
    assert c["worst_final_orientation_error_reachable"] is None
    assert c["worst_final_error_reachable_trial"] is None
    assert c["reachable_goals"] == 0 and c["reached_goals_percent"] is None
    assert c["mean_settle_time"] is None
    assert c["worst_torque_step"] == 1.0


# --- the command ---------------------------------------------------------------------


def test_tiny_campaign_prints_one_json_object(capsys):
    code, out, err = run_cli(
        capsys,
        "campaign --robot panda --trials 4 --duration 0.3 --workers 2 --seed 1 "
        "--controllers paper --json",
    )
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert isinstance(summary, dict)
    assert set(dut.SUMMARY_KEYS) <= set(summary)
    assert summary["robot"] == "panda" and summary["trials"] == 4
    assert summary["seed"] == 1 and summary["duration"] == 0.3
    assert summary["controllers"] == ["paper"]
    paper = summary["by_controller"]["paper"]
    assert set(dut.CONTROLLER_SUMMARY_KEYS) <= set(paper)
    assert paper["runs"] == 4 and paper["nan_runs"] == 0
    assert summary["sign_flip_checks"] > 0
    assert err == ""  # no progress bar when stderr is not a terminal


def test_tiny_ur5_campaign_with_the_paper_and_jparse(capsys):
    # The UR5's campaign: its singular families for the starts, its
    # Cartesian speed limit for the goals, both controllers on each task.
    code, out, err = run_cli(
        capsys,
        "campaign --robot ur5 --trials 3 --duration 0.2 --workers 1 --seed 2 "
        "--controllers paper,jparse --json",
    )
    assert code == 0, err
    summary = json.loads(out)
    assert summary["robot"] == "ur5" and summary["trials"] == 3
    assert summary["controllers"] == ["paper", "jparse"]
    assert summary["runs"] == 6 and summary["failed_runs"] == 0
    for name in ("paper", "jparse"):
        c = summary["by_controller"][name]
        assert set(dut.CONTROLLER_SUMMARY_KEYS) <= set(c)
        assert c["runs"] == 3 and c["nan_runs"] == 0
    assert summary["sign_flip_checks"] > 0  # the classifier's, in the paper runs


def test_table_and_out_file(capsys, tmp_path):
    out_file = tmp_path / "campaign.json"
    code, out, err = run_cli(
        capsys,
        [
            *"campaign --robot puma560 --trials 1 --duration 0.05".split(),
            *["--workers", "1", "--no-progress", "--out", str(out_file)],
        ],
    )
    assert code == 0, err
    assert err == ""
    lines = out.splitlines()
    assert lines[0] == (
        "campaign puma560: seed 0, 0.05 s per run, controllers " + ", ".join(VARIANTS)
    )
    # A column per controller (all four by default).
    (head,) = [line for line in lines if line.split() == list(VARIANTS)]
    (runs,) = [line for line in lines if line.startswith("  runs  ")]
    assert runs.split() == ["runs", *["1"] * len(VARIANTS)]
    assert head.index("paper") == runs.index("1")
    assert "crossed a singular neighbourhood" in out
    assert "reachable goals reached (1 mm, 0.01 rad)" in out
    document = json.loads(out_file.read_text())
    assert document["summary"]["trials"] == 1
    assert [(t["index"], t["controller"]) for t in document["trials"]] == [
        (0, v) for v in VARIANTS
    ]


def test_two_controllers_run_the_same_tasks_and_are_summarised_apart():
    summary, trials = dut.run_campaign(
        "puma560", 3, seed=7, duration=0.1, variants=("damped", "paper"), workers=0
    )
    assert summary["controllers"] == ["paper", "damped"]  # VARIANTS order
    assert set(summary["by_controller"]) == {"paper", "damped"}
    assert summary["trials"] == 3 and summary["runs"] == 6
    for c in summary["by_controller"].values():
        assert set(dut.CONTROLLER_SUMMARY_KEYS) <= set(c)
        assert c["runs"] == 3 and c["lost_runs"] == 0
    assert [(t["index"], t["controller"]) for t in trials] == [
        (i, v) for i in range(3) for v in ("paper", "damped")
    ]
    by_index = {}
    for t in trials:
        by_index.setdefault(t["index"], []).append(t)
    for paper, damped in by_index.values():
        assert {k: paper[k] for k in TASK_KEYS} == {k: damped[k] for k in TASK_KEYS}
        assert damped["sign_flip_checks"] == 0
    # The sign-flip checks are the paper runs', counted once.
    assert summary["sign_flip_checks"] == sum(
        t["sign_flip_checks"] for t in trials if t["controller"] == "paper"
    )
    # The tasks of a one-controller campaign are the same.
    _, damped_only = dut.run_campaign(
        "puma560", 3, seed=7, duration=0.1, variants=("damped",), workers=0
    )
    assert [without_timing(t) for t in damped_only] == [
        without_timing(t) for t in trials if t["controller"] == "damped"
    ]
    json.dumps(summary, allow_nan=False)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "kr6", "--trials", "2"], "unknown robot 'kr6'"),
        (["--robot", "panda", "--trials", "0"], "--trials must be at least 1"),
        (["--robot", "panda", "--trials", "two"], "--trials expects an integer"),
        (["--robot", "panda", "--trials", "2", "--workers", "0"], "--workers"),
        (["--robot", "panda", "--trials", "2", "--seed", "-1"], "--seed"),
        (["--robot", "panda", "--trials", "2", "--duration", "0"], "--duration"),
        (["--robot", "panda", "--trials", "2", "--duration", "nan"], "--duration"),
        (
            ["--robot", "panda", "--trials", "2", "--controllers", "paper,pid"],
            "--controllers: unknown controller 'pid'; choose from paper, plain",
        ),
        (
            ["--robot", "panda", "--trials", "2", "--controllers", "plain,plain"],
            "--controllers: 'plain' is given more than once",
        ),
        (
            ["--robot", "panda", "--trials", "2", "--controllers", ","],
            "--controllers names no controller",
        ),
    ],
)
def test_bad_arguments_give_one_line_errors(capsys, argv, message):
    code, out, err = run_cli(capsys, ["campaign", *argv])
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and message in err
    assert err.startswith("singularity-osc campaign: error: ")


def test_unreachable_scheduler_fails_fast_with_one_line(capsys):
    t0 = time.perf_counter()
    code, out, err = run_cli(
        capsys,
        "campaign --robot panda --trials 2 --dask-scheduler tcp://127.0.0.1:9 "
        "--dask-timeout 1",
    )
    assert time.perf_counter() - t0 < 10
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    if HAVE_DASK:
        assert "cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'" in err
    else:
        assert "pip install 'singularity-osc[dask]'" in err


def test_missing_dask_names_the_extra(monkeypatch, capsys):
    for name in ("dask", "dask.distributed", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError
    code, out, err = run_cli(
        capsys,
        "campaign --robot panda --trials 2 --dask-scheduler tcp://127.0.0.1:8786",
    )
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert "pip install 'singularity-osc[dask]'" in err


@pytest.mark.dask
@pytest.mark.skipif(not HAVE_DASK, reason="dask.distributed is not installed")
def test_dask_runner_matches_the_local_runner():
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        remote = dut.run_dask(
            "puma560",
            2,
            cluster.scheduler_address,
            seed=3,
            duration=0.1,
            variants=("paper", "damped"),
        )
    local = dut.run_local(
        "puma560", 2, seed=3, duration=0.1, variants=("damped", "paper"), workers=0
    )
    assert [(o.index, o.controller, o.attempts) for o in remote] == [
        (0, "paper", 1),
        (0, "damped", 1),
        (1, "paper", 1),
        (1, "damped", 1),
    ]
    assert [without_timing(o.trial) for o in remote] == [
        without_timing(o.trial) for o in local
    ]
