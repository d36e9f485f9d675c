"""``TaskCommand`` as a Drake system: the normal command against
``core.task_control.normal_task_command``, the exit transition of a direction
whose strategy weight leaves 1 (started, applied at once, stepped by eq. (20)
in the update, cancelled when the weight is back at 1), ports, input
validation."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from robot_cases import robot_plant

from singularity_osc.core.classification_blend import TickClassification
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.task_control import (
    ExitTransitionParams,
    TaskGains,
    exit_task_command,
    normal_task_command,
    pose_error,
    update_direction_exits,
)
from singularity_osc.models.panda import Q_OUTSTRETCHED
from singularity_osc.systems.task_command import TaskCommand

DT = 1e-3
GAINS = TaskGains()
EXIT = ExitTransitionParams()
INPUTS = [
    "robot_quantities",
    "desired_pose",
    "desired_velocity",
    "desired_acceleration",
    "classification",
]
OUTPUTS = ["task_command", "exit_task_command", "exit_count"]


def quantities(dq=0.0):
    plant, info, context = robot_plant("panda")
    q = np.array(Q_OUTSTRETCHED)
    q[3] += 0.05 + dq
    plant.SetPositions(context, q)
    plant.SetVelocities(context, np.linspace(-0.3, 0.3, 7))
    return compute_robot_quantities(plant, context, info.task_frame)


def goal(rq, shift=(0.05, -0.02, 0.03)):
    return RigidTransform(
        RotationMatrix.MakeZRotation(0.05) @ rq.X_WT.rotation(),
        rq.X_WT.translation() + np.asarray(shift),
    )


V_D = np.array([0.01, 0.0, -0.02, 0.0, 0.03, 0.0])
A_D = np.array([0.1, 0.2, 0.0, 0.0, 0.0, -0.1])


def tick_with(weights, previous, count=1):
    """A classification that carries only what TaskCommand reads."""
    w = np.full(6, np.nan)
    p = np.full(6, np.nan)
    w[: len(weights)] = weights
    p[: len(previous)] = previous
    return TickClassification(
        corners=(),
        primary=0,
        eigenvalues=np.zeros(6),
        count=count,
        rank_weights=w,
        previous_rank_weights=p,
    )


def fixed(rq, X_WD, tick=None):
    dut = TaskCommand(GAINS, EXIT, DT)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_desired_pose().FixValue(context, AbstractValue.Make(X_WD))
    dut.get_input_port_desired_velocity().FixValue(context, V_D)
    dut.get_input_port_desired_acceleration().FixValue(context, A_D)
    if tick is not None:
        dut.get_input_port_classification().FixValue(context, tick)
    return dut, simulator, context


def test_ports_and_feedthrough():
    dut = TaskCommand()
    assert [dut.get_input_port(i).get_name() for i in range(5)] == INPUTS
    assert [dut.get_output_port(i).get_name() for i in range(3)] == OUTPUTS
    assert [dut.get_output_port(i).size() for i in range(3)] == [6, 6, 1]
    for i in range(5):
        for o in range(3):
            assert dut.HasDirectFeedthrough(i, o)


def test_without_a_classification_both_commands_are_the_normal_one():
    rq = quantities()
    X_WD = goal(rq)
    dut, _, context = fixed(rq, X_WD)
    expected = normal_task_command(pose_error(rq.X_WT, X_WD), rq.V_WT, V_D, A_D, GAINS)
    np.testing.assert_array_equal(
        dut.get_output_port_task_command().Eval(context), expected
    )
    np.testing.assert_array_equal(
        dut.get_output_port_exit_task_command().Eval(context), expected
    )
    assert dut.get_output_port_exit_count().Eval(context)[0] == 0


def test_a_direction_whose_weight_leaves_1_exits_at_once_and_is_stepped():
    rq = quantities()
    # A goal far along the weakest direction: the exit saturates its catch-up.
    u = rq.U[:, 5]
    X_WD = goal(rq, shift=0.3 * u[:3] / max(np.linalg.norm(u[:3]), 1e-9))
    dut, simulator, context = fixed(rq, X_WD, tick_with([0.9], [1.0]))
    e = pose_error(rq.X_WT, X_WD)
    F = normal_task_command(e, rq.V_WT, V_D, A_D, GAINS)
    exits = update_direction_exits(
        [],
        rq.U,
        *(np.r_[[w], np.full(5, np.nan)] for w in (0.9, 1.0)),
        rq.V_WT - V_D,
        EXIT,
    )
    assert len(exits) == 1
    F_exit, remaining = exit_task_command(F, exits, e, rq.V_WT, V_D, A_D, GAINS, DT)
    np.testing.assert_array_equal(dut.get_output_port_task_command().Eval(context), F)
    np.testing.assert_allclose(
        dut.get_output_port_exit_task_command().Eval(context), F_exit, atol=1e-15
    )
    assert not np.allclose(F_exit, F)  # the exit changed the command along u
    # Other directions keep the normal command.
    other = rq.U[:, :5]
    np.testing.assert_allclose(other.T @ F_exit, other.T @ F, atol=1e-12)
    assert dut.get_output_port_exit_count().Eval(context)[0] == 1
    # The update stores the stepped exit: the next tick (weight still below 1,
    # no new start) applies it with V_max moved by eq. (20).
    simulator.AdvanceTo(DT)
    dut.get_input_port_classification().FixValue(context, tick_with([0.8], [0.9]))
    F_next, _ = exit_task_command(F, remaining, e, rq.V_WT, V_D, A_D, GAINS, DT)
    np.testing.assert_allclose(
        dut.get_output_port_exit_task_command().Eval(context), F_next, atol=1e-15
    )
    assert remaining[0].v_max == pytest.approx(
        min(exits[0].v_default, exits[0].v_max + exits[0].ramp * DT)
        if exits[0].v_max < exits[0].v_default
        else max(exits[0].v_default, exits[0].v_max - exits[0].ramp * DT)
    )
    # Back at weight 1: the strategy owns the direction again, no exit.
    simulator.AdvanceTo(2 * DT)
    dut.get_input_port_classification().FixValue(context, tick_with([1.0], [0.8]))
    assert dut.get_output_port_exit_count().Eval(context)[0] == 0
    np.testing.assert_allclose(
        dut.get_output_port_exit_task_command().Eval(context), F, atol=1e-15
    )


def test_a_weight_below_1_without_having_been_1_starts_no_exit():
    rq = quantities()
    dut, _, context = fixed(rq, goal(rq), tick_with([0.5], [0.4]))
    assert dut.get_output_port_exit_count().Eval(context)[0] == 0
    np.testing.assert_array_equal(
        dut.get_output_port_exit_task_command().Eval(context),
        dut.get_output_port_task_command().Eval(context),
    )


@pytest.mark.parametrize(
    ("port", "value", "message"),
    [
        ("desired_velocity", [0, 0, np.nan, 0, 0, 0], r"'desired_velocity'.*\[2\]"),
        ("desired_acceleration", [np.inf, 0, 0, 0, 0, 0], "'desired_acceleration'"),
        ("robot_quantities", 3.0, "'robot_quantities' must carry"),
        ("classification", 3.0, "'classification' must carry a TickClassification"),
    ],
)
def test_bad_inputs_are_refused_naming_the_port(port, value, message):
    rq = quantities()
    dut, _, context = fixed(rq, goal(rq), tick_with([1.0], [1.0]))
    dut.GetInputPort(port).FixValue(
        context, value if not isinstance(value, list) else np.array(value, float)
    )
    with pytest.raises(ValueError, match=message):
        dut.get_output_port_exit_task_command().Eval(context)


def test_a_bad_desired_pose_is_refused():
    rq = quantities()
    bad = RigidTransform(RotationMatrix(np.diag([1.0, 1.0, 2.0])), np.zeros(3))
    dut, _, context = fixed(rq, bad)
    with pytest.raises(ValueError, match="'desired_pose' is not a finite rigid"):
        dut.get_output_port_task_command().Eval(context)


def test_a_bad_control_period_is_refused():
    with pytest.raises(ValueError, match="control_period"):
        TaskCommand(control_period=0.0)
