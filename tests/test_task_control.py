"""Task control laws (core.task_control) and the TaskCommand system without a
classification (the baselines' task command).

Oracles: rotations built from known axis-angles and scipy's rotation-vector
exponential, closed forms of the PD law written out by hand, and the steady
state of the catch-up-bounded law. The per-direction exit transition is in
``test_direction_exits.py``."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from robot_cases import plant_and_context
from scipy.spatial.transform import Rotation

from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.task_control import (
    ExitTransitionParams,
    TaskGains,
    normal_task_command,
    pose_error,
    ramp_max_velocity,
)
from singularity_osc.systems.task_command import TaskCommand

GAINS = TaskGains(kp_translation=100.0, kv_translation=20.0, kp_rotation=50.0,
                  kv_rotation=10.0)  # fmt: skip


def rotation(rotvec) -> RotationMatrix:
    return RotationMatrix(Rotation.from_rotvec(rotvec).as_matrix())


# ---------------------------------------------------------------- pose_error


def test_pose_error_of_a_known_axis_angle():
    X_WT = RigidTransform([0.1, 0.2, 0.3])
    X_WD = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.4, 0.0, 0.5])
    np.testing.assert_allclose(
        pose_error(X_WT, X_WD), [0.3, -0.2, 0.2, 0, 0, 0.3], atol=1e-15
    )
    X_WD = RigidTransform(RotationMatrix.MakeZRotation(-0.3), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(pose_error(X_WT, X_WD), [0, 0, 0, 0, 0, -0.3])


def test_pose_error_is_in_world_and_left_multiplied():
    # R_WD = R(axis, angle) R_WT with R_WT not the identity: the error is the
    # world-frame axis times the angle, whatever R_WT is.
    R_WT = rotation([0.4, -1.1, 0.7])
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    R_WD = RotationMatrix(AngleAxis(1.2, axis)).multiply(R_WT)
    e = pose_error(RigidTransform(R_WT, np.zeros(3)), RigidTransform(R_WD, [1, 0, 0]))
    np.testing.assert_allclose(e, [1, 0, 0, *(1.2 * axis)], atol=1e-12)


def test_pose_error_of_identical_poses_is_zero():
    X = RigidTransform(rotation([0.3, 0.2, -0.1]), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(pose_error(X, X), np.zeros(6), atol=1e-15)


@pytest.mark.parametrize("seed", range(5))
def test_exp_of_the_error_carries_R_WT_onto_R_WD(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        R_WT, R_WD = Rotation.random(2, random_state=rng).as_matrix()
        e = pose_error(
            RigidTransform(RotationMatrix(R_WT), np.zeros(3)),
            RigidTransform(RotationMatrix(R_WD), np.zeros(3)),
        )
        assert np.linalg.norm(e[3:]) <= np.pi + 1e-12
        np.testing.assert_allclose(
            Rotation.from_rotvec(e[3:]).as_matrix() @ R_WT, R_WD, atol=1e-10
        )


@pytest.mark.parametrize("angle", [np.pi - 1e-6, np.pi - 1e-9, np.pi])
def test_pose_error_near_pi(angle):
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    R_WT = rotation([0.2, 0.1, 0.0])
    R_WD = RotationMatrix(AngleAxis(angle, axis)).multiply(R_WT)
    e = pose_error(RigidTransform(R_WT, np.zeros(3)), RigidTransform(R_WD, np.zeros(3)))
    assert np.linalg.norm(e[3:]) == pytest.approx(angle, abs=1e-9)
    # At pi the axis sign is arbitrary; below pi it is the given one.
    if angle < np.pi:
        np.testing.assert_allclose(e[3:] / np.linalg.norm(e[3:]), axis, atol=1e-6)
    np.testing.assert_allclose(
        Rotation.from_rotvec(e[3:]).as_matrix() @ R_WT.matrix(),
        R_WD.matrix(),
        atol=1e-9,
    )


# ---------------------------------------------------------------- TaskGains


def test_default_gains_are_critically_damped():
    gains = TaskGains()
    assert gains.kv_translation == pytest.approx(2 * np.sqrt(gains.kp_translation))
    assert gains.kv_rotation == pytest.approx(2 * np.sqrt(gains.kp_rotation))
    np.testing.assert_array_equal(GAINS.kp, [100, 100, 100, 50, 50, 50])
    np.testing.assert_array_equal(GAINS.kv, [20, 20, 20, 10, 10, 10])


def test_gain_vectors_are_read_only_and_follow_the_fields():
    gains = TaskGains()
    with pytest.raises(ValueError):
        gains.kp[0] = 1.0
    # A config struct (loaded field by field from YAML): the vectors follow.
    gains.kp_translation = 64.0
    np.testing.assert_array_equal(gains.kp, [64, 64, 64, 100, 100, 100])


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(TaskGains)])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), "1"])
def test_bad_gain_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TaskGains(**{field: value})


@pytest.mark.parametrize(
    "field", [f.name for f in dataclasses.fields(ExitTransitionParams)]
)
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_exit_parameter_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ExitTransitionParams(**{field: value})


# ---------------------------------------------------------------- normal law


def normal(X_WT, V_WT, X_WD, V_WD, A_WD, gains=GAINS):
    return normal_task_command(pose_error(X_WT, X_WD), V_WT, V_WD, A_WD, gains)


def test_normal_command_is_the_pd_law_for_a_small_error():
    X_WT = RigidTransform([0.5, 0.0, 0.4])
    X_WD = RigidTransform(RotationMatrix.MakeXRotation(0.002), [0.501, -0.001, 0.4])
    V_WT = np.array([0.1, 0.0, -0.2, 0.0, 0.3, 0.0])
    V_WD = np.array([0.0, 0.1, 0.0, 0.1, 0.0, 0.0])
    A_WD = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    # e = [0.001, -0.001, 0, 0.002, 0, 0]: (kp / kv) |e| = 5 * 0.0014 < 0.2 and
    # 5 * 0.002 < 0.5, inside both catch-up speeds. V_d - V = [-0.1, 0.1,
    # 0.2, 0.1, -0.3, 0].
    expected = [
        1 + 100 * 0.001 + 20 * -0.1,
        2 + 100 * -0.001 + 20 * 0.1,
        3 + 0 + 20 * 0.2,
        4 + 50 * 0.002 + 10 * 0.1,
        5 + 0 + 10 * -0.3,
        6,
    ]
    np.testing.assert_allclose(
        normal(X_WT, V_WT, X_WD, V_WD, A_WD), expected, atol=1e-12
    )


def test_normal_command_refuses_wrong_sizes():
    for name, args in (
        ("error", (np.zeros(5), np.zeros(6), np.zeros(6), np.zeros(6))),
        ("V_WD", (np.zeros(6), np.zeros(6), np.zeros(3), np.zeros(6))),
        ("A_WD", (np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(7))),
    ):
        with pytest.raises(ValueError, match=name):
            normal_task_command(*args, GAINS)


def commanded_velocity(error, V_WD, gains):
    """The velocity at which F* = 0 with A_d = 0 (F* is linear in V)."""
    return normal_task_command(error, np.zeros(6), V_WD, np.zeros(6), gains) / gains.kv


def test_far_from_the_goal_the_catch_up_speed_is_bounded():
    gains = dataclasses.replace(GAINS, catch_up_translation=0.2, catch_up_rotation=0.5)
    error = np.array([0.3, -0.4, 0.0, 0.0, 1.0, 1.0])  # |e_p| = 0.5, |e_r| = 1.41
    V = commanded_velocity(error, np.zeros(6), gains)
    np.testing.assert_allclose(V[:3], 0.2 * error[:3] / 0.5)
    np.testing.assert_allclose(V[3:], 0.5 * error[3:] / np.sqrt(2))
    # And F* vanishes at that velocity.
    np.testing.assert_allclose(
        normal_task_command(error, V, np.zeros(6), np.zeros(6), gains), 0, atol=1e-12
    )
    # The plain PD law would ask for kp |e| = 50 m/s^2; this asks for kv V_c.
    F = normal_task_command(error, np.zeros(6), np.zeros(6), np.zeros(6), gains)
    assert np.linalg.norm(F[:3]) == pytest.approx(20 * 0.2)


def test_blocks_saturate_independently():
    error = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.01])
    F = normal_task_command(error, np.zeros(6), np.zeros(6), np.zeros(6), GAINS)
    V_c = GAINS.catch_up_translation
    np.testing.assert_allclose(F[:3], [20 * V_c, 0, 0])  # saturated: kv V_c
    np.testing.assert_allclose(F[3:], [0, 0, 50 * 0.01])  # PD: kp e


def test_normal_command_is_continuous_in_the_error():
    # Across the saturation edge |e| = V_c kv / kp the law is continuous.
    direction = np.array([0.6, 0.0, -0.8, 0.0, 0.0, 0.0])
    edge = GAINS.catch_up_translation * 20 / 100
    V = np.array([0.05, 0.0, 0.0, 0.1, 0.0, 0.0])
    values = [
        normal_task_command(x * direction, V, np.zeros(6), np.zeros(6), GAINS)
        for x in np.linspace(edge - 1e-3, edge + 1e-3, 201)
    ]
    steps = np.linalg.norm(np.diff(values, axis=0), axis=1)
    # Lipschitz with constant kp in e (steps of 1e-5).
    assert steps.max() <= 100 * 1e-5 * (1 + 1e-9)


def test_zero_error_damps_the_velocity():
    V = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    F = normal_task_command(np.zeros(6), V, np.zeros(6), np.zeros(6), GAINS)
    assert np.all(np.isfinite(F))
    np.testing.assert_allclose(F, -GAINS.kv * V, atol=1e-15)


def test_normal_command_feeds_the_goal_velocity_forward():
    """With V_d the law is ``kp e + kv (V_d - V)`` below the bound (no steady
    lag behind a moving goal) and still adds only V_c above it: the goal's
    own velocity is not saturated."""
    gains = TaskGains()
    V_d = np.array([0.5, 0.0, 0.0, 0.0, 0.02, 0.0])  # faster than V_c = 0.2
    F = normal_task_command(np.zeros(6), np.zeros(6), V_d, np.zeros(6), gains)
    np.testing.assert_allclose(F, gains.kv * V_d)
    e_far = np.array([0.0, 1.0, 0, 0, 0, 0])
    xdot = commanded_velocity(e_far, V_d, gains)
    catch_up = np.array([0.0, gains.catch_up_translation, 0.0])
    np.testing.assert_allclose(xdot[:3], V_d[:3] + catch_up)


# ---------------------------------------------------------------- eq. (20)


@pytest.mark.parametrize(("v0", "v_def"), [(0.03, 0.2), (0.9, 0.2), (0.2, 0.2)])
def test_ramp_reaches_the_default_exactly_without_overshoot(v0, v_def):
    rate, dt = 0.7, 1e-3
    v, history = v0, [v0]
    for _ in range(2000):
        v = ramp_max_velocity(v, v_def, rate, dt)
        history.append(v)
    history = np.array(history)
    steps = np.diff(history)
    assert v == v_def  # exactly, not approximately
    assert np.all(np.abs(steps) <= rate * dt * (1 + 1e-12))
    assert np.all(np.sign(steps) * np.sign(v_def - v0) >= 0)  # monotone
    assert history.min() >= min(v0, v_def) and history.max() <= max(v0, v_def)
    # It gets there in ceil(|V_def - V_0| / (rate dt)) steps, then stays.
    n = int(np.ceil(abs(v_def - v0) / (rate * dt) - 1e-9))
    assert history[n] == v_def and np.all(history[n:] == v_def)
    if n > 0:
        assert history[n - 1] != v_def


def test_ramp_is_elementwise():
    v = ramp_max_velocity(
        np.array([0.1, 1.0]), np.array([0.2, 0.5]), [10.0, 100.0], 1e-3
    )
    np.testing.assert_allclose(v, [0.11, 0.9])
    assert isinstance(ramp_max_velocity(0.1, 0.2, 1.0, 1e-3), float)


@pytest.mark.parametrize(("rate", "dt", "name"), [(0.0, 1e-3, "rate"), (1.0, 0, "dt")])
def test_ramp_refuses_bad_rate_or_period(rate, dt, name):
    with pytest.raises(ValueError, match=name):
        ramp_max_velocity(0.1, 0.2, rate, dt)


# ---------------------------------------------------------------- the system


@pytest.fixture(scope="module")
def robot_quantities():
    plant, info, context = plant_and_context("panda")
    plant.SetPositions(context, info.nominal_q)
    plant.SetVelocities(context, np.linspace(-0.3, 0.4, info.num_joints))
    return compute_robot_quantities(plant, context, info.task_frame)


def fixed_task_command(rq, X_WD, V_WD, A_WD, gains=GAINS):
    """A TaskCommand with fixed inputs and no classification (as in the
    baselines: no exit transitions)."""
    dut = TaskCommand(gains)
    context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_desired_pose().FixValue(context, X_WD)
    dut.get_input_port_desired_velocity().FixValue(context, V_WD)
    dut.get_input_port_desired_acceleration().FixValue(context, A_WD)
    return dut, context


def test_system_ports_and_feedthrough():
    dut = TaskCommand()
    assert dut.gains == TaskGains()
    names = [dut.get_input_port(i).get_name() for i in range(dut.num_input_ports())]
    assert names == [
        "robot_quantities",
        "desired_pose",
        "desired_velocity",
        "desired_acceleration",
        "classification",
    ]
    assert dut.get_input_port_desired_velocity().size() == 6
    assert dut.get_input_port_desired_acceleration().size() == 6
    outputs = [dut.get_output_port(i) for i in range(dut.num_output_ports())]
    assert [o.get_name() for o in outputs] == [
        "task_command",
        "exit_task_command",
        "exit_count",
    ]
    assert [o.size() for o in outputs] == [6, 6, 1]
    for i in range(dut.num_input_ports()):
        for o in range(dut.num_output_ports()):
            assert dut.HasDirectFeedthrough(i, o)


@pytest.mark.parametrize("period", [0.0, -1e-3, float("nan")])
def test_system_refuses_a_bad_control_period(period):
    with pytest.raises(ValueError, match="control_period"):
        TaskCommand(control_period=period)


def test_system_output_is_the_normal_command(robot_quantities):
    rq = robot_quantities
    X_WD = RigidTransform(rotation([0.1, -0.2, 0.3]), [0.4, 0.1, 0.6])
    V_WD = np.array([0.05, 0.0, -0.05, 0.1, 0.0, 0.2])
    A_WD = np.array([0.5, -0.5, 0.0, 1.0, 0.0, -1.0])
    dut, context = fixed_task_command(rq, X_WD, V_WD, A_WD)
    expected = normal_task_command(
        pose_error(rq.X_WT, X_WD), rq.V_WT, V_WD, A_WD, GAINS
    )
    np.testing.assert_allclose(
        dut.get_output_port_task_command().Eval(context), expected, rtol=1e-14
    )
    # Without a classification there are no exits: the same command.
    np.testing.assert_array_equal(
        dut.get_output_port_exit_task_command().Eval(context),
        dut.get_output_port_task_command().Eval(context),
    )
    assert dut.get_output_port_exit_count().Eval(context)[0] == 0


def test_system_at_the_desired_pose_is_feedforward_plus_damping(robot_quantities):
    # Independent of pose_error: e = 0 when X_WD = X_WT.
    rq = robot_quantities
    A_WD = np.arange(6.0)
    dut, context = fixed_task_command(rq, rq.X_WT, np.zeros(6), A_WD)
    np.testing.assert_allclose(
        dut.get_output_port_task_command().Eval(context),
        A_WD - GAINS.kv * rq.V_WT,
        atol=1e-12,
    )


@pytest.mark.parametrize("port", ["desired_velocity", "desired_acceleration"])
def test_system_refuses_non_finite_vectors_naming_the_port(robot_quantities, port):
    vectors = {"desired_velocity": np.zeros(6), "desired_acceleration": np.zeros(6)}
    vectors[port] = np.array([0, 0, np.nan, 0, 0, 0])
    dut, context = fixed_task_command(
        robot_quantities,
        RigidTransform(),
        vectors["desired_velocity"],
        vectors["desired_acceleration"],
    )
    with pytest.raises(ValueError, match=port):
        dut.get_output_port_task_command().Eval(context)


@pytest.mark.parametrize(
    "X_WD",
    [
        RigidTransform(RotationMatrix(), [0.0, np.inf, 0.0]),
        RigidTransform(RotationMatrix(np.full((3, 3), np.nan)), np.zeros(3)),
        # pydrake's release build accepts a non-orthonormal "rotation".
        RigidTransform(RotationMatrix(np.diag([1.0, 1.0, 1.1])), np.zeros(3)),
    ],
)
def test_system_refuses_a_bad_desired_pose(robot_quantities, X_WD):
    dut, context = fixed_task_command(robot_quantities, X_WD, np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="desired_pose"):
        dut.get_output_port_task_command().Eval(context)


def test_system_refuses_a_robot_quantities_port_of_another_type():
    dut, context = fixed_task_command(
        object(), RigidTransform(), np.zeros(6), np.zeros(6)
    )
    with pytest.raises(ValueError, match="robot_quantities"):
        dut.get_output_port_task_command().Eval(context)


def test_system_refuses_a_classification_of_another_type(robot_quantities):
    dut, context = fixed_task_command(
        robot_quantities, RigidTransform(), np.zeros(6), np.zeros(6)
    )
    dut.get_input_port_classification().FixValue(context, object())
    with pytest.raises(ValueError, match="classification"):
        dut.get_output_port_task_command().Eval(context)
