"""Task trajectories (``core.trajectories``) and their source system."""

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from singularity_osc.core.trajectories import (
    Hold,
    Move,
    Return,
    Sinusoid,
    TaskTrajectory,
    min_jerk,
)
from singularity_osc.systems.task_trajectory import TaskTrajectorySource

X0 = RigidTransform(RollPitchYaw(0.3, -0.2, 0.5), [0.3, -0.1, 0.6])
AXIS = np.array([0.296, -0.955, 0.0]) / np.linalg.norm([0.296, -0.955, 0.0])


def every_kind() -> TaskTrajectory:
    return TaskTrajectory(
        X0,
        [
            Move(2.0, [0.4, 0.3, 0.2], AXIS, 0.4),
            Hold(1.0),
            Sinusoid([0.0, 0.15, 0.05], period=1.5, cycles=2),
            Move(1.0, [0.0, 0.0, -0.1], [1.0, 0.0, 0.0], -0.3),
            Return(1.5),
        ],
    )


def rotation_vector(R: RotationMatrix) -> np.ndarray:
    aa = R.ToAngleAxis()
    return aa.angle() * aa.axis()


def test_min_jerk_profile():
    assert min_jerk(0.0) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(min_jerk(1.0), (1.0, 0.0, 0.0), atol=1e-12)
    s, ds, dds = min_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(1.875) and dds == 0.0
    assert min_jerk(-1.0) == min_jerk(0.0) and min_jerk(2.0) == min_jerk(1.0)


def test_move_endpoints_and_midpoint():
    offset = np.array([0.8, 0.0, 0.0])
    traj = TaskTrajectory(X0, [Move(2.0, offset, AXIS, 0.4)])
    assert traj.duration == 2.0
    X, V, A = traj.evaluate(0.0)
    assert X.IsExactlyEqualTo(X0)
    np.testing.assert_array_equal(V, 0.0)
    np.testing.assert_array_equal(A, 0.0)
    X, V, A = traj.evaluate(2.0)
    np.testing.assert_allclose(X.translation(), X0.translation() + offset, atol=1e-12)
    R_end = RotationMatrix(AngleAxis(0.4, AXIS)).multiply(X0.rotation())
    np.testing.assert_allclose(X.rotation().matrix(), R_end.matrix(), atol=1e-12)
    np.testing.assert_allclose(V, 0.0, atol=1e-12)
    np.testing.assert_allclose(A, 0.0, atol=1e-12)
    # Halfway along, at the peak speed 1.875 / T of the min-jerk scaling.
    X, V, A = traj.evaluate(1.0)
    np.testing.assert_allclose(X.translation(), X0.translation() + offset / 2)
    np.testing.assert_allclose(V[:3], offset * 1.875 / 2.0)
    np.testing.assert_allclose(V[3:], AXIS * 0.4 * 1.875 / 2.0)
    np.testing.assert_allclose(A, 0.0, atol=1e-12)


def test_return_goes_back_to_the_start_pose():
    traj = every_kind()
    X, V, A = traj.evaluate(traj.duration)
    assert X.IsNearlyEqualTo(X0, 1e-12)
    assert traj.final_pose.IsNearlyEqualTo(X0, 1e-12)
    np.testing.assert_array_equal(V, 0.0)
    # Held after the end and before the start.
    X, V, A = traj.evaluate(traj.duration + 5.0)
    assert X.IsNearlyEqualTo(X0, 1e-12)
    np.testing.assert_array_equal(A, 0.0)
    X, V, _ = traj.evaluate(-1.0)
    assert X.IsExactlyEqualTo(X0)
    np.testing.assert_array_equal(V, 0.0)


def test_segments_start_from_the_current_target():
    traj = TaskTrajectory(X0, [Move(1.0, [0.1, 0, 0]), Move(1.0, [0, 0.2, 0])])
    X, _, _ = traj.evaluate(2.0)
    np.testing.assert_allclose(
        X.translation(), X0.translation() + np.array([0.1, 0.2, 0.0])
    )
    np.testing.assert_allclose(
        X.rotation().matrix(), X0.rotation().matrix(), atol=1e-12
    )
    assert traj.breaks == (0.0, 1.0, 2.0)


def test_velocity_and_acceleration_are_continuous_at_the_breaks():
    traj = every_kind()
    eps = 1e-7
    for b in traj.breaks:
        _, V_before, A_before = traj.evaluate(b - eps)
        _, V_after, A_after = traj.evaluate(b + eps)
        np.testing.assert_allclose(V_before, V_after, atol=1e-5, err_msg=f"t={b}")
        np.testing.assert_allclose(A_before, A_after, atol=1e-4, err_msg=f"t={b}")
        # Every segment of this trajectory starts and ends at rest.
        np.testing.assert_allclose(V_after, 0.0, atol=1e-5)
        np.testing.assert_allclose(A_after, 0.0, atol=1e-4)


@pytest.mark.parametrize("t", np.linspace(0.05, 9.45, 37))
def test_finite_differences_match_velocity_and_acceleration(t):
    traj = every_kind()
    h = 1e-5
    X_minus, V_minus, _ = traj.evaluate(t - h)
    _, V, A = traj.evaluate(t)
    X_plus, V_plus, _ = traj.evaluate(t + h)
    v_fd = (X_plus.translation() - X_minus.translation()) / (2 * h)
    # w: R(t + h) = exp([w]x 2h) R(t - h), rotation vector in world.
    dR = X_plus.rotation().multiply(X_minus.rotation().inverse())
    w_fd = rotation_vector(dR) / (2 * h)
    np.testing.assert_allclose(v_fd, V[:3], atol=1e-7)
    np.testing.assert_allclose(w_fd, V[3:], atol=1e-7)
    np.testing.assert_allclose((V_plus - V_minus) / (2 * h), A, atol=1e-5)


def test_sinusoid_amplitude_and_period():
    amplitude = np.array([0.0, 0.15, 0.0])
    T = 4.0
    traj = TaskTrajectory(X0, [Hold(0.5), Sinusoid(amplitude, period=T, cycles=3)])
    assert traj.duration == pytest.approx(12.5)
    c = X0.translation()
    # The envelope is 1 between the quarter-period ramps: exact sinusoid.
    ts = np.linspace(0.5 + T / 4, 0.5 + 3 * T - T / 4, 2001)
    p = np.array([traj.evaluate(t)[0].translation() for t in ts])
    np.testing.assert_allclose(
        p - c, np.outer(np.sin(2 * np.pi * (ts - 0.5) / T), amplitude), atol=1e-12
    )
    assert np.max(p[:, 1] - c[1]) == pytest.approx(0.15, abs=1e-6)
    assert np.min(p[:, 1] - c[1]) == pytest.approx(-0.15, abs=1e-6)
    # The first peak already has the full amplitude; orientation is held.
    X, V, _ = traj.evaluate(0.5 + T / 4)
    np.testing.assert_allclose(X.translation() - c, amplitude, atol=1e-12)
    np.testing.assert_array_equal(X.rotation().matrix(), X0.rotation().matrix())
    np.testing.assert_array_equal(V[3:], 0.0)
    # Periodic in the middle.
    for t in (3.0, 4.2, 5.9):
        np.testing.assert_allclose(
            traj.evaluate(t)[0].translation(),
            traj.evaluate(t + T)[0].translation(),
            atol=1e-12,
        )
    # At rest at both ends (blended), back at the centre at the end.
    for t in (0.5, 12.5):
        X, V, A = traj.evaluate(t)
        np.testing.assert_allclose(X.translation(), c, atol=1e-12)
        np.testing.assert_allclose(V, 0.0, atol=1e-12)
        np.testing.assert_allclose(A, 0.0, atol=1e-12)


def test_sinusoid_without_ramp_starts_with_its_full_velocity():
    amplitude = np.array([0.1, 0.0, 0.0])
    traj = TaskTrajectory(X0, [Sinusoid(amplitude, period=2.0, ramp=0.0)])
    _, V, _ = traj.evaluate(0.0)
    np.testing.assert_allclose(V[:3], amplitude * 2 * np.pi / 2.0)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Move(0.0, [1, 0, 0]), "Move.duration"),
        (lambda: Move(-1.0), "Move.duration"),
        (lambda: Move(math.nan), "Move.duration"),
        (lambda: Move(1.0, [1, 0]), "Move.offset"),
        (lambda: Move(1.0, [1, 0, math.inf]), "Move.offset"),
        (lambda: Move(1.0, rotation_angle=0.2), "Move.rotation_axis"),
        (
            lambda: Move(1.0, rotation_axis=[0, 0, 0], rotation_angle=0.2),
            "rotation_axis",
        ),
        (
            lambda: Move(1.0, rotation_axis=[0, 0, 1], rotation_angle="x"),
            "rotation_angle",
        ),
        (lambda: Hold(0.0), "Hold.duration"),
        (lambda: Return(-2.0), "Return.duration"),
        (lambda: Sinusoid([0, 1, 0], period=0.0), "Sinusoid.period"),
        (lambda: Sinusoid([0, 1], period=1.0), "Sinusoid.amplitude"),
        (lambda: Sinusoid([0, 1, 0], period=1.0, cycles=0), "Sinusoid.cycles"),
        (lambda: Sinusoid([0, 1, 0], period=1.0, cycles=1.5), "Sinusoid.cycles"),
        (lambda: Sinusoid([0, 1, 0], period=1.0, ramp=0.6), "Sinusoid.ramp"),
        (lambda: Sinusoid([0, 1, 0], period=1.0, ramp=-0.1), "Sinusoid.ramp"),
        (lambda: TaskTrajectory("X0", []), "X0"),
        (lambda: TaskTrajectory(X0, [Hold(1.0), "hold"]), "segments[1]"),
        (lambda: TaskTrajectory(X0, [Hold(1.0)]).evaluate(math.nan), "t must"),
    ],
)
def test_validation_errors_name_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.").replace("[", r"\[")):
        make()


def test_rotation_axis_is_normalised():
    m = Move(1.0, rotation_axis=[0, 0, 2], rotation_angle=0.1)
    np.testing.assert_array_equal(m.rotation_axis, [0, 0, 1])


# --- TaskTrajectorySource -----------------------------------------------------


class CountingTrajectory(TaskTrajectory):
    calls = 0

    def evaluate(self, t):
        CountingTrajectory.calls += 1
        return super().evaluate(t)


def test_source_outputs_the_trajectory_at_the_context_time():
    traj = every_kind()
    dut = TaskTrajectorySource(traj)
    assert dut.num_input_ports() == 0
    assert [dut.get_output_port(i).get_name() for i in range(3)] == [
        "desired_pose",
        "desired_velocity",
        "desired_acceleration",
    ]
    context = dut.CreateDefaultContext()
    for t in (0.0, 0.7, 3.3, 6.1, 100.0):
        context.SetTime(t)
        X, V, A = traj.evaluate(t)
        assert dut.get_output_port_desired_pose().Eval(context).IsExactlyEqualTo(X)
        np.testing.assert_array_equal(
            dut.get_output_port_desired_velocity().Eval(context), V
        )
        np.testing.assert_array_equal(
            dut.get_output_port_desired_acceleration().Eval(context), A
        )


def test_source_evaluates_once_per_time():
    traj = CountingTrajectory(X0, [Move(1.0, [0.1, 0, 0])])
    dut = TaskTrajectorySource(traj)
    context = dut.CreateDefaultContext()
    CountingTrajectory.calls = 0
    context.SetTime(0.5)
    for _ in range(2):
        dut.get_output_port_desired_pose().Eval(context)
        dut.get_output_port_desired_velocity().Eval(context)
        dut.get_output_port_desired_acceleration().Eval(context)
    assert CountingTrajectory.calls == 1
    context.SetTime(0.6)
    dut.get_output_port_desired_velocity().Eval(context)
    assert CountingTrajectory.calls == 2


def test_source_rejects_other_objects():
    with pytest.raises(ValueError, match="TaskTrajectory"):
        TaskTrajectorySource([Hold(1.0)])


def test_source_plays_another_trajectory_in_one_context_only():
    default = TaskTrajectory(X0, [Move(1.0, [0.1, 0, 0])])
    other = TaskTrajectory(X0, [Move(1.0, [0, 0, -0.2])])
    dut = TaskTrajectorySource(default)
    changed, untouched = dut.CreateDefaultContext(), dut.CreateDefaultContext()
    dut.set_trajectory(changed, other)
    for context in (changed, untouched):
        context.SetTime(0.5)
    port = dut.get_output_port_desired_velocity()
    np.testing.assert_array_equal(port.Eval(changed), other.evaluate(0.5)[1])
    np.testing.assert_array_equal(port.Eval(untouched), default.evaluate(0.5)[1])
    assert dut.trajectory is default
    with pytest.raises(ValueError, match="TaskTrajectory"):
        dut.set_trajectory(changed, [Hold(1.0)])
