"""``MakeController``: exported ports, the robot's default parameters, and the
closed loop with a discrete ``MultibodyPlant`` (no algebraic loop, holds a
pose, survives a start at the PUMA's double zero, the rate limiter reads the
plant's last actuation)."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    LogVectorOutput,
)

from singularity_osc.core.osc import VARIANTS
from singularity_osc.core.strategies import Type1Params
from singularity_osc.diagrams.controller import (
    COMMON_OUTPUTS,
    DAMPED_FLOOR_FRACTION,
    PAPER_OUTPUTS,
    MakeController,
    default_controller_params,
)
from singularity_osc.models import add_robot, get_robot_spec, make_robot_plant
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK

ROBOTS = {"puma560": 6, "panda": 7}
INPUTS = [
    "estimated_state",
    "desired_pose",
    "desired_velocity",
    "desired_acceleration",
    "applied_actuation",
]
ABSTRACT = {"robot_quantities", "classification", "desired_pose"}
SIZES = {
    "torque_saturated": 1,
    "singular_values": 6,
    "lambda_per_direction": 6,
    "task_command": 6,
    "exit_task_command": 6,
    "exit_count": 1,
    "in_neighbourhood": 1,
    "singular_types": 6,
    "singular_sigma": 6,
    "singular_lambda": 6,
    "singular_d_s": 6,
    "singular_weights": 6,
    "singular_directions": 36,
    "type1_active": 6,
    "type2_active": 6,
    "desired_velocity": 6,
    "desired_acceleration": 6,
}
PER_JOINT = (
    "actuation",
    "torque_command",
    "osc_torque",
    "rate_limited",
    "joint_limit_active",
    "position_limit_active",
    "rate_limit_active",
    "applied_actuation",
)


def names(ports):
    return [p.get_name() for p in ports]


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_controller_ports(robot, variant):
    n = ROBOTS[robot]
    controller = MakeController(robot, variant=variant)
    assert controller.get_name() == f"{robot}_{variant}_controller"
    inputs = names(controller.get_input_port(i) for i in range(5))
    assert controller.num_input_ports() == 5 and inputs == INPUTS
    outputs = names(
        controller.get_output_port(i) for i in range(controller.num_output_ports())
    )
    expected = [*COMMON_OUTPUTS, *(PAPER_OUTPUTS if variant == "paper" else ())]
    assert outputs == expected
    assert outputs[0] == "actuation"
    sizes = {**SIZES, **dict.fromkeys(PER_JOINT, n), "estimated_state": 2 * n}
    for port in (
        *(controller.get_input_port(i) for i in range(5)),
        *(controller.get_output_port(i) for i in range(len(outputs))),
    ):
        if port.get_name() in ABSTRACT:
            assert port.get_data_type() == PortDataType.kAbstractValued
        else:
            assert port.get_data_type() == PortDataType.kVectorValued
            assert port.size() == sizes[port.get_name()], port.get_name()


@pytest.mark.parametrize("robot", ["panda", "puma560", "ur5"])
def test_default_parameters_are_the_robots(robot):
    params = default_controller_params(robot)
    lambda_min = get_robot_spec(robot).lambda_min
    assert params.classifier.lambda_min == lambda_min
    assert params.osc.damped_lambda_min == pytest.approx(
        DAMPED_FLOOR_FRACTION * lambda_min
    )
    # MakeController without params uses them.
    controller = MakeController(robot)
    classifier = controller.GetSubsystemByName("singularity_classifier")
    assert classifier.params.lambda_min == lambda_min


def test_controller_refuses_a_bad_variant():
    with pytest.raises(ValueError, match="'sloppy'"):
        MakeController("puma560", variant="sloppy")


def test_controller_refuses_an_unknown_robot():
    with pytest.raises(ValueError, match="'r2d2'"):
        MakeController("r2d2")


def closed_loop(robot, variant, q0, params=None, goal_shift=(0.0, 0.0, 0.0)):
    """Discrete plant (1 ms) + controller; the desired pose is the initial
    task pose, translated by ``goal_shift`` [m] (world)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=1e-3))
    info = add_robot(plant, robot)
    plant.Finalize()
    controller = builder.AddSystem(
        MakeController(robot, variant=variant, params=params)
    )
    builder.Connect(
        plant.get_state_output_port(), controller.GetInputPort("estimated_state")
    )
    builder.Connect(
        controller.GetOutputPort("actuation"), plant.get_actuation_input_port()
    )
    builder.Connect(
        plant.get_net_actuation_output_port(),
        controller.GetInputPort("applied_actuation"),
    )
    model, model_info = make_robot_plant(robot)
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, q0)
    X_WT0 = model_info.task_frame.CalcPoseInWorld(model_context)
    X_WD = RigidTransform(X_WT0.rotation(), X_WT0.translation() + goal_shift)
    pose = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WD)))
    builder.Connect(pose.get_output_port(), controller.GetInputPort("desired_pose"))
    for name in ("desired_velocity", "desired_acceleration"):
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
        builder.Connect(zero.get_output_port(), controller.GetInputPort(name))
    logs = {"state": LogVectorOutput(plant.get_state_output_port(), builder, 1e-3)}
    for name in ("actuation", "torque_command", "torque_saturated", "rate_limited"):
        logs[name] = LogVectorOutput(controller.GetOutputPort(name), builder, 1e-3)
    if variant == "paper":
        for name in ("type1_active", "type2_active", "in_neighbourhood"):
            logs[name] = LogVectorOutput(controller.GetOutputPort(name), builder, 1e-3)
    # Build() refuses algebraic loops: the loop is closed through the
    # discrete plant's state only.
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    return simulator, logs, info


def logged(simulator, logs):
    return {
        name: log.FindLog(simulator.get_context()).data() for name, log in logs.items()
    }


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_closed_loop_holds_the_nominal_pose(robot, variant):
    info = make_robot_plant(robot)[1]
    q0 = info.nominal_q
    simulator, logs, info = closed_loop(robot, variant, q0)
    simulator.AdvanceTo(0.1)
    data = logged(simulator, logs)
    n = info.num_joints
    X = data["state"]
    assert X.shape == (2 * n, 101)
    assert np.all(np.isfinite(X))
    # Gravity and Coriolis are compensated with the plant's own model and
    # the desired pose is the initial one: what moves the arm is only the
    # discrete plant's 1 ms time stepping. 1e-3 rad leaves room for that,
    # while an uncompensated gravity would drop the arm by ~0.1 rad in 0.1 s.
    drift = np.abs(X[:n] - q0[:, None]).max()
    assert drift < 1e-3
    assert np.all(np.abs(data["actuation"]) <= info.torque_limit[:, None])
    assert not data["torque_saturated"].any()
    # The controller does hold the arm against gravity (not a zero torque).
    assert np.abs(data["actuation"][:, 0]).max() > 1.0
    if variant == "paper":
        # A regular posture: no strategy runs.
        assert not data["in_neighbourhood"].any()
        assert not data["type1_active"].any() and not data["type2_active"].any()


def test_closed_loop_starting_at_the_puma_double_zero():
    q0 = np.array(PUMA_POSES["elbow_wrist_double"])
    simulator, logs, info = closed_loop("puma560", "paper", q0)
    simulator.AdvanceTo(0.3)
    data = logged(simulator, logs)
    X = data["state"]
    assert X.shape == (12, 301)
    assert np.all(np.isfinite(X))
    # Both strategies run from the first tick (the classification is this
    # tick's: it has direct feedthrough from the state).
    assert data["type1_active"][:, 0].any()
    assert data["type2_active"][:, 0].any()
    assert data["in_neighbourhood"][0, 0] == 1.0
    assert np.all(np.abs(data["actuation"]) <= info.torque_limit[:, None])
    assert not data["torque_saturated"].any()
    # Smooth at the robot's rate limit: the limiter never engaged.
    steps = np.abs(np.diff(data["torque_command"], axis=1))
    assert np.all(steps <= info.torque_rate_limit[:, None] * 1e-3 + 1e-9)
    assert not data["rate_limited"].any()
    # Within the joint velocity limits.
    assert np.all(np.abs(X[6:]) <= info.v_limit[:, None])


def test_the_rate_limiter_reads_the_plants_last_actuation():
    # The controller's applied_actuation at tick k is the actuation it output
    # at tick k - 1 (the plant's net actuation of its last step).
    info = make_robot_plant("panda")[1]
    simulator, logs, _ = closed_loop(
        "panda", "paper", info.nominal_q, goal_shift=(0.2, 0.0, 0.0)
    )
    controller = simulator.get_system().GetSystems()[1]
    applied = []
    for k in range(1, 21):
        simulator.AdvanceTo(k * 1e-3)
        context = controller.GetMyContextFromRoot(simulator.get_context())
        applied.append(controller.GetInputPort("applied_actuation").Eval(context))
    actuation = logged(simulator, logs)["actuation"]
    np.testing.assert_allclose(np.array(applied).T, actuation[:, :20], atol=1e-12)
    # The command moved (the goal is 0.2 m away), within the rate limit.
    assert np.abs(actuation[:, 20] - actuation[:, 0]).max() > 0.1
    assert np.abs(np.diff(actuation, axis=1)).max() <= 1.0 + 1e-9


def reach_direction(q):
    """Unit shoulder -> flange direction of the PUMA at q (world)."""
    plant, info = make_robot_plant("puma560")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    S = plant.GetFrameByName("puma_link1").CalcPoseInWorld(context).translation()
    T = info.task_frame.CalcPoseInWorld(context).translation()
    return (T - S) / np.linalg.norm(T - S)


@pytest.mark.parametrize("crossing_side", [1, -1])
def test_retracting_from_the_double_zero_crosses_on_the_chosen_side(crossing_side):
    # Goal 5 cm toward the shoulder: the task pulls inward, so the Type 1
    # strategy moves the elbow off the lock on the crossing_side and keeps
    # going (eq. 18: away from the singularity).
    q0 = np.array(PUMA_POSES["elbow_wrist_double"])
    params = default_controller_params("puma560")
    params.type1 = Type1Params(crossing="joint", crossing_side=crossing_side)
    simulator, logs, _ = closed_loop(
        "puma560", "paper", q0, params, goal_shift=-0.05 * reach_direction(q0)
    )
    simulator.AdvanceTo(0.3)
    elbow = logged(simulator, logs)["state"][2] - Q3_ELBOW_LOCK
    assert np.all(np.isfinite(elbow))
    # The side: the elbow (largest |grad sigma|) moves with crossing_side.
    assert np.all(crossing_side * elbow[1:] > 0)
    # And it keeps moving away: 0.3 s at up to v_max = 1 rad/s. 0.03 rad
    # separates that from a stall.
    assert crossing_side * elbow[-1] > 0.03
    assert np.all(crossing_side * np.diff(elbow[100:]) > 0)
