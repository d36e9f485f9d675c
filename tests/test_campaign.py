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
    assert checks == 2 * sign_flips.FLIPS_PER_STATE
    assert changes == 0


# --- one trial and aggregation ------------------------------------------------------


def test_run_trial_is_deterministic_and_reuses_the_built_loop():
    first = dut.run_trial("puma560", 5, 0, 0.05)
    second = dut.run_trial("puma560", 5, 0, 0.05)
    assert without_timing(first) == without_timing(second)
    assert second["build_time_s"] == 0.0  # the cached loop
    assert first["ticks"] == 51
    assert not first["any_nan"] and first["error"] is None
    json.dumps(first, allow_nan=False)  # plain values only
    with pytest.raises(ValueError, match="duration"):
        dut.run_trial("puma560", 5, 0, 0.0)


def hand_trial(index, **overrides):
    trial = {
        "index": index,
        "duration": 1.5,
        "start_singular": False,
        "goal_reachable": True,
        "error": None,
        "any_nan": False,
        "crossed_neighbourhood": False,
        "torque_limit_violation": False,
        "joint_limit_violation": False,
        "joints_at_limit": [],
        "velocity_limit_exceeded": False,
        "max_torque_step": 1.0,
        "max_command_step": 0.5,
        "max_torque_step_event": "",
        "final_position_error": 0.001,
        "final_orientation_error": 0.01,
        "sign_flip_checks": 10,
        "verdict_changes": 0,
    }
    trial.update(overrides)
    return trial


def test_aggregate_of_hand_made_trials():
    trials = [
        hand_trial(0, crossed_neighbourhood=True, start_singular=True),
        hand_trial(
            1,
            goal_reachable=False,
            crossed_neighbourhood=True,
            torque_limit_violation=True,
            max_torque_step=50.0,
            max_torque_step_event="entry",
            max_command_step=20.0,
            final_position_error=0.9,  # unreachable: not a reachable error
            joints_at_limit=[4],
        ),
        hand_trial(2, final_position_error=0.02, final_orientation_error=0.2),
        hand_trial(
            3,
            any_nan=True,
            error="RuntimeError: diverged",
            max_torque_step=math.nan,
            max_command_step=math.nan,
            final_position_error=math.nan,
            joint_limit_violation=True,
            verdict_changes=2,
        ),
    ]
    s = dut.aggregate("panda", trials, seed=4)
    assert set(dut.SUMMARY_KEYS) <= set(s)
    assert s["robot"] == "panda" and s["trials"] == 4 and s["seed"] == 4
    assert s["crossed_neighbourhood"] == 2
    assert s["nan_runs"] == 1 and s["failed_runs"] == 1
    assert s["errors"] == ["RuntimeError: diverged"]
    assert s["torque_limit_violations"] == 1
    assert s["joint_limit_violations"] == 1
    assert s["runs_at_joint_limit"] == 1
    assert s["worst_torque_step"] == 50.0 and s["worst_torque_step_trial"] == 1
    assert s["worst_command_step"] == 20.0
    assert s["worst_command_step_trial"] == 1
    assert s["max_torque_step_events"]["entry"] == 1
    assert s["max_torque_step_events"][""] == 3
    assert s["worst_final_error_reachable"] == 0.02
    assert s["worst_final_error_reachable_trial"] == 2
    assert s["worst_final_orientation_error_reachable"] == 0.2
    assert s["verdict_changes_under_sign_flip"] == 2
    assert s["sign_flip_checks"] == 40
    assert s["starts_singular"] == 1 and s["unreachable_goals"] == 1
    assert s["simulated_time_s"] == 6.0
    json.dumps(s, allow_nan=False)
    # Pure: the same input, the same table.
    assert dut.aggregate("panda", trials, seed=4) == s


def test_aggregate_without_reachable_goals_reports_none():
    s = dut.aggregate("puma560", [hand_trial(0, goal_reachable=False)])
    assert s["worst_final_error_reachable"] is None
    assert s["worst_final_orientation_error_reachable"] is None
    assert s["worst_final_error_reachable_trial"] is None
    assert s["worst_torque_step"] == 1.0


# --- the command ---------------------------------------------------------------------


def test_tiny_campaign_prints_one_json_object(capsys):
    code, out, err = run_cli(
        capsys,
        "campaign --robot panda --trials 4 --duration 0.3 --workers 2 --seed 1 --json",
    )
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert isinstance(summary, dict)
    assert set(dut.SUMMARY_KEYS) <= set(summary)
    assert summary["robot"] == "panda" and summary["trials"] == 4
    assert summary["seed"] == 1 and summary["duration"] == 0.3
    assert summary["nan_runs"] == 0
    assert summary["sign_flip_checks"] > 0
    assert err == ""  # no progress bar when stderr is not a terminal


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
    assert "crossed a singular neighbourhood" in out
    document = json.loads(out_file.read_text())
    assert document["summary"]["trials"] == 1
    assert [t["index"] for t in document["trials"]] == [0]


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
            "puma560", 2, cluster.scheduler_address, seed=3, duration=0.1
        )
    local = dut.run_local("puma560", 2, seed=3, duration=0.1, workers=0)
    assert [(o.index, o.attempts) for o in remote] == [(0, 1), (1, 1)]
    assert [without_timing(o.trial) for o in remote] == [
        without_timing(o.trial) for o in local
    ]
