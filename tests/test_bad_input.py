"""Bad input on every public system, parameter class and command.

Each test states the handling we want: a clear ``ValueError`` (or, on the
command line, one line on stderr and exit code 2) naming the port, field, key
or option at fault, raised where the bad value is first seen, and never a NaN
output or a half-written output folder. Cases the code does not handle yet
are marked ``xfail(strict=True)`` with the gap in the reason.
"""

import dataclasses
import functools
import math
import subprocess
import sys

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import PortDataType
from robot_cases import robot_plant

from singularity_osc import cli
from singularity_osc.analysis import run
from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.classification_blend import ClassifierMemory, classify_tick
from singularity_osc.core.constraints import JointLimitParams
from singularity_osc.core.degenerate import SearchOptions
from singularity_osc.core.osc import VARIANTS, OscParams
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.strategies import Type1Params, Type2Params
from singularity_osc.core.strategy_weights import WeightParams
from singularity_osc.core.task_control import ExitTransitionParams, TaskGains
from singularity_osc.core.trajectories import Hold, TaskTrajectory
from singularity_osc.diagrams.controller import (
    ControllerParams,
    MakeController,
    default_controller_params,
)
from singularity_osc.diagrams.scenarios import LoadScenario
from singularity_osc.models import add_robot, get_robot_spec, make_robot_plant
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.systems.gravity_compensation import GravityCompensation
from singularity_osc.systems.joint_limits import JointLimits
from singularity_osc.systems.osc_torque import OscTorque
from singularity_osc.systems.robot_model import RobotModel
from singularity_osc.systems.singularity_classifier import SingularityClassifier
from singularity_osc.systems.strategies import Type1Strategy, Type2Strategy
from singularity_osc.systems.task_command import TaskCommand
from singularity_osc.systems.task_trajectory import TaskTrajectorySource
from singularity_osc.systems.torque_rate_limiter import TorqueRateLimiter

PUMA = "puma560"
F_STAR = np.array([0.8, -0.4, 1.1, 0.3, -0.5, 0.2])
ZERO6 = np.zeros(6)
Q_PUMA = "0.3,0.4,-1.5,0.2,0.5,-0.2"

# A check that reads an input only in some modes accepts a NaN there.


# --- valid inputs ---------------------------------------------------------------


def puma():
    return robot_plant(PUMA)[:2]


def state(pose: str) -> np.ndarray:
    """``[q; v]`` at a named PUMA pose, moving a little."""
    return np.concatenate([PUMA_POSES[pose], np.full(6, 0.1)])


PARAMS = default_controller_params(PUMA)


@functools.cache
def quantities(pose: str):
    """(RobotQuantities, TickClassification) at a PUMA pose."""
    plant, info = puma()
    context = plant.CreateDefaultContext()
    x = state(pose)
    plant.SetPositionsAndVelocities(context, x)
    rq = compute_robot_quantities(plant, context, info.task_frame, state=x)
    tick = classify_tick(
        rq, PARAMS.classifier, PARAMS.weights, ClassifierMemory.empty(), 1e-3
    )
    return rq, tick


def goal(rq) -> RigidTransform:
    """A goal 0.1 m from the task pose (outside the exit tolerance)."""
    return RigidTransform(
        rq.X_WT.rotation(), np.add(rq.X_WT.translation(), [0.1, 0, 0])
    )


def fix(system, context, **values):
    for name, value in values.items():
        port = system.GetInputPort(name)
        if port.get_data_type() == PortDataType.kVectorValued:
            value = np.asarray(value, dtype=float)
        port.FixValue(context, value)
    return system, context


def robot_model():
    plant, info = puma()
    s = RobotModel(plant, info.task_frame)
    return fix(s, s.CreateDefaultContext(), estimated_state=state("qn"))


def gravity_compensation():
    s = GravityCompensation(puma()[0])
    return fix(s, s.CreateDefaultContext(), estimated_state=state("qn"))


def task_command(pose: str):
    rq, tick = quantities(pose)
    s = TaskCommand()
    return fix(
        s,
        s.CreateDefaultContext(),
        robot_quantities=rq,
        desired_pose=goal(rq),
        desired_velocity=ZERO6,
        desired_acceleration=ZERO6,
        classification=tick,
    )


def strategy(cls, pose: str):
    rq, tick = quantities(pose)
    info = puma()[1]
    s = (
        Type1Strategy(6, PARAMS.type1, info.q_lower, info.q_upper, info.nominal_q)
        if cls is Type1Strategy
        else Type2Strategy(6, PARAMS.type2)
    )
    return fix(
        s,
        s.CreateDefaultContext(),
        robot_quantities=rq,
        classification=tick,
        task_command=F_STAR,
    )


def osc_torque(variant: str):
    rq, tick = quantities("qn")
    s = OscTorque(6, puma()[1].nominal_q, variant=variant)
    context = s.CreateDefaultContext()
    fix(s, context, robot_quantities=rq, task_command=F_STAR)
    if variant == "paper":
        fix(s, context, classification=tick, type1_tasks=(), type2_tasks=())
    return s, context


def joint_limits():
    rq = quantities("qn")[0]
    info = puma()[1]
    s = JointLimits(
        info.q_lower,
        info.q_upper,
        info.v_limit,
        info.torque_limit,
        torque_rate=info.torque_rate_limit,
    )
    context = s.CreateDefaultContext()
    context.SetDiscreteState(0, np.r_[1.0, rq.g])  # a tick has passed
    return fix(
        s,
        context,
        robot_quantities=rq,
        torque_command=rq.g,
        applied_actuation=rq.g,
        posture_torque=0.1 * rq.g,
    )


def rate_limiter():
    s = TorqueRateLimiter(np.full(6, 100.0))
    return fix(
        s, s.CreateDefaultContext(), torque_command=ZERO6, applied_actuation=ZERO6
    )


def controller(variant: str):
    d = MakeController(PUMA, variant=variant)
    return fix(
        d,
        d.CreateDefaultContext(),
        estimated_state=state("qn"),
        desired_pose=goal(quantities("qn")[0]),
        desired_velocity=ZERO6,
        desired_acceleration=ZERO6,
        applied_actuation=ZERO6,
    )


# case -> (builder, its vector input ports)
CASES = {
    "RobotModel": (robot_model, ("estimated_state",)),
    "GravityCompensation": (gravity_compensation, ("estimated_state",)),
    **{
        f"TaskCommand[{pose}]": (
            functools.partial(task_command, pose),
            ("desired_velocity", "desired_acceleration"),
        )
        for pose in ("qn", "elbow_lock")
    },
    "JointLimits": (
        joint_limits,
        ("torque_command", "applied_actuation", "posture_torque"),
    ),
    "TorqueRateLimiter": (rate_limiter, ("torque_command", "applied_actuation")),
    "Type1Strategy[elbow_lock]": (
        functools.partial(strategy, Type1Strategy, "elbow_lock"),
        ("task_command",),
    ),
    "Type1Strategy[regular]": (
        functools.partial(strategy, Type1Strategy, "qn"),
        ("task_command",),
    ),
    "Type2Strategy[wrist_lock]": (
        functools.partial(strategy, Type2Strategy, "wrist_lock"),
        ("task_command",),
    ),
    "Type2Strategy[regular]": (
        functools.partial(strategy, Type2Strategy, "qn"),
        ("task_command",),
    ),
    **{
        f"OscTorque[{v}]": (functools.partial(osc_torque, v), ("task_command",))
        for v in VARIANTS
    },
    **{
        f"MakeController[{v}]": (
            functools.partial(controller, v),
            (
                "estimated_state",
                "desired_velocity",
                "desired_acceleration",
                "applied_actuation",
            ),
        )
        for v in VARIANTS
    },
}


def vector_cases():
    cases = []
    for case, (_, ports) in CASES.items():
        for port in ports:
            cases.append(pytest.param(case, port, id=f"{case}-{port}"))
    return cases


def assert_rejected(system, context, port_name: str) -> None:
    """Every output with direct feedthrough from the port raises a ValueError
    naming it; every other vector output stays finite."""
    index = system.GetInputPort(port_name).get_index()
    rejected = 0
    for j in range(system.num_output_ports()):
        out = system.get_output_port(j)
        if system.HasDirectFeedthrough(index, j):
            try:
                value = out.Eval(context)
            except ValueError as e:
                assert f"input port '{port_name}'" in str(e), str(e)
            else:
                pytest.fail(f"output '{out.get_name()}' gave {value!r}, no error")
            rejected += 1
        elif out.get_data_type() == PortDataType.kVectorValued:
            assert np.all(np.isfinite(out.Eval(context))), out.get_name()
    assert rejected, "no output depends on the port"


# --- vector inputs: NaN, infinity, wrong length ---------------------------------------


@pytest.mark.parametrize("case", CASES)
def test_case_lists_every_vector_input(case):
    builder, ports = CASES[case]
    system, context = builder()
    vector_ports = {
        system.get_input_port(i).get_name()
        for i in range(system.num_input_ports())
        if system.get_input_port(i).get_data_type() == PortDataType.kVectorValued
    }
    assert vector_ports == set(ports)
    # The valid inputs give finite outputs.
    for j in range(system.num_output_ports()):
        out = system.get_output_port(j)
        if out.get_data_type() == PortDataType.kVectorValued:
            assert np.all(np.isfinite(out.Eval(context))), out.get_name()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("case, port", vector_cases())
def test_non_finite_vector_input_is_rejected_at_eval(case, port, bad):
    system, context = CASES[case][0]()
    p = system.GetInputPort(port)
    value = np.array(p.Eval(context), dtype=float)
    value[-1 if bad > 0 else 0] = bad
    p.FixValue(context, value)  # accepted here: the check is at Eval
    assert_rejected(system, context, port)


@pytest.mark.parametrize("delta", [-1, 1])
@pytest.mark.parametrize(
    "case, port", [(c, p) for c, (_, ps) in CASES.items() for p in ps]
)
def test_wrong_length_vector_is_refused_naming_the_port(case, port, delta):
    system, context = CASES[case][0]()
    p = system.GetInputPort(port)
    with pytest.raises((RuntimeError, ValueError), match=f"input port '{port}'"):
        p.FixValue(context, np.zeros(p.size() + delta))


# --- abstract inputs of the wrong kind ----------------------------------------------

ROBOT_QUANTITIES_CASES = (
    "TaskCommand[qn]",
    "TaskCommand[elbow_lock]",
    "JointLimits",
    "Type1Strategy[elbow_lock]",
    "Type2Strategy[wrist_lock]",
    "OscTorque[paper]",
    "OscTorque[plain]",
)


@pytest.mark.parametrize("case", ROBOT_QUANTITIES_CASES)
def test_robot_quantities_of_the_wrong_kind(case):
    system, context = CASES[case][0]()
    system.GetInputPort("robot_quantities").FixValue(context, "not quantities")
    assert_rejected(system, context, "robot_quantities")


def test_classifier_rejects_wrong_quantities():
    s = SingularityClassifier(6)
    context = s.CreateDefaultContext()
    port = s.get_input_port_robot_quantities()
    port.FixValue(context, "not quantities")
    assert_rejected(s, context, "robot_quantities")
    # Quantities of a robot with another number of joints.
    plant, info = make_robot_plant("panda")
    plant_context = plant.CreateDefaultContext()
    port.FixValue(
        context, compute_robot_quantities(plant, plant_context, info.task_frame)
    )
    with pytest.raises(ValueError, match="'robot_quantities' has 7 joints"):
        s.get_output_port_classification().Eval(context)


@pytest.mark.parametrize(
    "case",
    [
        "TaskCommand[elbow_lock]",
        "Type1Strategy[elbow_lock]",
        "Type2Strategy[wrist_lock]",
        "OscTorque[paper]",
    ],
)
def test_a_classification_of_the_wrong_kind(case):
    system, context = CASES[case][0]()
    system.GetInputPort("classification").FixValue(context, "not a classification")
    assert_rejected(system, context, "classification")


# --- malformed goals --------------------------------------------------------------


def bad_pose(kind: str) -> RigidTransform:
    X = goal(quantities("qn")[0])
    if kind == "nan_translation":
        return RigidTransform(X.rotation(), [np.nan, 0.0, 0.0])
    if kind == "non_orthonormal":
        # pydrake's release build does not check the matrix on construction.
        return RigidTransform(RotationMatrix(np.diag([1.0, 2.0, 1.0])), X.translation())
    if kind == "nan_rotation":
        return RigidTransform(RotationMatrix(np.full((3, 3), np.nan)), X.translation())
    raise AssertionError(kind)


GOAL_CASES = [
    "TaskCommand[qn]",
    "TaskCommand[elbow_lock]",
    "MakeController[paper]",
    "MakeController[plain]",
    "MakeController[damped]",
]


@pytest.mark.parametrize("kind", ["nan_translation", "non_orthonormal", "nan_rotation"])
@pytest.mark.parametrize("case", GOAL_CASES)
def test_malformed_desired_pose_is_rejected(case, kind):
    system, context = CASES[case][0]()
    system.GetInputPort("desired_pose").FixValue(context, bad_pose(kind))
    assert_rejected(system, context, "desired_pose")


@pytest.mark.parametrize(
    "port",
    [
        "estimated_state",
        "desired_pose",
        "desired_velocity",
        "desired_acceleration",
        "applied_actuation",
    ],
)
@pytest.mark.parametrize("variant", VARIANTS)
def test_controller_actuation_rejects_a_bad_input(variant, port):
    system, context = controller(variant)
    p = system.GetInputPort(port)
    if port == "desired_pose":
        p.FixValue(context, bad_pose("nan_translation"))
    else:
        value = np.array(p.Eval(context), dtype=float)
        value[1] = np.nan
        p.FixValue(context, value)
    names = ["actuation", "rate_limited"]
    if port != "applied_actuation":  # read by the rate limiter only
        names += ["torque_command", "osc_torque", "torque_saturated"]
    for name in names:
        with pytest.raises(ValueError, match=f"input port '{port}'"):
            system.GetOutputPort(name).Eval(context)


@pytest.mark.parametrize(
    "X0",
    [
        pytest.param(RigidTransform([np.nan, 0.0, 0.0]), id="nan_translation"),
        pytest.param(
            RigidTransform(RotationMatrix(np.diag([1.0, 2.0, 1.0])), [0.5, 0, 0.5]),
            id="non_orthonormal",
        ),
    ],
)
def test_task_trajectory_rejects_a_malformed_start(X0):
    with pytest.raises(ValueError, match="X0"):
        TaskTrajectory(X0, [Hold(1.0)])


def test_task_trajectory_rejects_bad_times_and_sources():
    trajectory = TaskTrajectory(RigidTransform(), [Hold(1.0)])
    with pytest.raises(ValueError, match="t must be finite"):
        trajectory.evaluate(math.nan)
    with pytest.raises(ValueError, match="trajectory must be a TaskTrajectory"):
        TaskTrajectorySource("not a trajectory")


# --- robots, frames and tool offsets -----------------------------------------------


def test_unknown_robot_names():
    for call in (
        lambda: get_robot_spec("kr6"),
        lambda: add_robot(MultibodyPlant(0.0), "kr6"),
        lambda: make_robot_plant("kr6"),
        lambda: MakeController("kr6"),
        lambda: MakeController("kr6", variant="plain"),
    ):
        with pytest.raises(
            ValueError, match=r"unknown robot 'kr6'.*panda, puma560, ur5"
        ):
            call()


def test_robot_model_frames():
    plant = puma()[0]
    other_info = make_robot_plant(PUMA)[1]
    with pytest.raises(ValueError, match="task frame 'task' does not belong"):
        RobotModel(plant, other_info.task_frame)
    unfinalized = MultibodyPlant(0.0)
    unfinalized_info = add_robot(unfinalized, PUMA)
    with pytest.raises(ValueError, match="must be finalized"):
        RobotModel(unfinalized, unfinalized_info.task_frame)


def test_gravity_compensation_needs_a_finalized_plant():
    plant = MultibodyPlant(0.0)
    add_robot(plant, PUMA)
    with pytest.raises(ValueError, match="finalized"):
        GravityCompensation(plant)


@pytest.mark.parametrize(
    "tool_offset",
    [
        [0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [[0.0, 0.0, 0.0]],
        [0.0, 0.0, math.nan],
        [math.inf, 0.0, 0.0],
        "abc",
        {"x": 0.1},
    ],
    ids=repr,
)
def test_bad_tool_offset(tool_offset):
    with pytest.raises(ValueError, match="tool_offset must be"):
        add_robot(MultibodyPlant(0.0), PUMA, tool_offset=tool_offset)


@pytest.mark.parametrize(
    "call",
    [
        lambda: make_robot_plant(PUMA, tool_offset=[0.0, 0.0]),
        lambda: MakeController(PUMA, tool_offset=[0.0, math.nan, 0.0]),
    ],
    ids=["make_robot_plant", "MakeController"],
)
def test_bad_tool_offset_through_the_builders(call):
    with pytest.raises(ValueError, match="tool_offset must be"):
        call()


def test_bad_constructor_arguments_of_the_systems():
    info = puma()[1]
    with pytest.raises(ValueError, match="q_nominal must be 6 finite numbers"):
        OscTorque(6, q_nominal=[0.0] * 5)
    with pytest.raises(ValueError, match="q_nominal must be 6 finite numbers"):
        MakeController(PUMA, q_nominal=[0.0, 0.0, math.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="variant must be one of"):
        OscTorque(6, info.nominal_q, variant="pid")
    limits = (info.q_lower, info.q_upper, info.v_limit, info.torque_limit)
    with pytest.raises(ValueError, match="JointLimits: v_limit must be positive"):
        JointLimits(*limits[:2], -info.v_limit, limits[3])
    with pytest.raises(ValueError, match="JointLimits: torque_limit must be a vector"):
        JointLimits(*limits[:3], info.torque_limit[:5])
    with pytest.raises(ValueError, match="JointLimits: q_lower and q_upper"):
        JointLimits(info.q_lower[:5], *limits[1:])
    with pytest.raises(ValueError, match=r"twice JointLimitParams\.position_margin"):
        JointLimits(info.q_lower, info.q_lower + 0.05, *limits[2:])
    with pytest.raises(ValueError, match="params must be JointLimitParams"):
        JointLimits(*limits, params=TaskGains())
    with pytest.raises(ValueError, match="TorqueRateLimiter: max_rate"):
        TorqueRateLimiter([1.0, math.nan])
    with pytest.raises(ValueError, match="variant must be one of"):
        MakeController(PUMA, variant="pid")
    with pytest.raises(ValueError, match="num_joints must be an integer >= 6"):
        SingularityClassifier(5)
    with pytest.raises(ValueError, match="params must be ClassifierParams"):
        SingularityClassifier(6, params=TaskGains())


@pytest.mark.parametrize("period", [0.0, -1e-3, math.nan, math.inf])
def test_non_positive_control_periods_of_the_systems(period):
    for make, name in (
        (
            lambda: SingularityClassifier(6, control_period=period),
            "SingularityClassifier",
        ),
        (lambda: Type2Strategy(6, control_period=period), "Type2Strategy"),
        (lambda: TaskCommand(control_period=period), "TaskCommand"),
        (lambda: OscTorque(6, np.zeros(6), control_period=period), "OscTorque"),
        (lambda: TorqueRateLimiter([1.0], control_period=period), "TorqueRateLimiter"),
    ):
        with pytest.raises(ValueError, match=rf"{name}\.control_period"):
            make()


# --- parameter dataclasses -------------------------------------------------------

PARAMETER_CLASSES = (
    SearchOptions,
    ClassifierParams,
    WeightParams,
    Type1Params,
    Type2Params,
    TaskGains,
    ExitTransitionParams,
    OscParams,
    JointLimitParams,
    ControllerParams,
)
# Numeric fields whose valid range is not "positive": their own bad values.
NOT_STRICTLY_POSITIVE = {
    ("ClassifierParams", "hysteresis"): (-0.1, math.nan, math.inf),  # >= 0
    ("ClassifierParams", "type_hysteresis"): (-0.1, 1.0, math.nan),  # [0, 1)
    ("ClassifierParams", "type_blend_band"): (0.0, 1.0, -0.5, math.nan),  # (0, 1)
    ("ClassifierParams", "warm_start_overlap"): (0.0, -0.5, 1.5, math.nan),  # (0, 1]
    ("ClassifierParams", "wide_degeneracy_gap"): (1e-3, 0.0, math.nan),  # >= narrow
    ("ClassifierParams", "wide_zero_tolerance"): (1e-9, 0.0, math.nan),  # >= narrow
    ("WeightParams", "inner"): (1.0, 0.0, math.nan),  # (0, 1)
    ("WeightParams", "late_outer"): (0.1, 1.5, math.nan),  # (late_inner, 1]
    ("Type1Params", "crossing_side"): (0, 2, -2, math.nan),  # +1 or -1
    ("Type2Params", "alignment_floor"): (-1.0, math.nan, math.inf),  # >= 0
    ("JointLimitParams", "velocity_fraction"): (0.0, 1.5, math.nan),  # (0, 1]
}
NO_VALIDATION: dict[tuple[str, str], str] = {}


def numeric_fields():
    cases = []
    for cls in PARAMETER_CLASSES:
        for f in dataclasses.fields(cls):
            if not isinstance(f.default, int | float) or isinstance(f.default, bool):
                continue  # nested parameter groups, required fields
            key = (cls.__name__, f.name)
            bad_values = NOT_STRICTLY_POSITIVE.get(key, (0.0, -1.0, math.nan, math.inf))
            for bad in bad_values:
                marks = ()
                if key in NO_VALIDATION:
                    marks = pytest.mark.xfail(strict=True, reason=NO_VALIDATION[key])
                cases.append(
                    pytest.param(
                        cls,
                        f.name,
                        bad,
                        marks=marks,
                        id=f"{cls.__name__}.{f.name}={bad}",
                    )
                )
    return cases


def test_every_numeric_field_is_covered():
    covered = {(c.__name__, f) for c, f, _ in (p.values for p in numeric_fields())}
    assert ("ClassifierParams", "lambda_min") in covered
    assert ("SearchOptions", "max_iterations") in covered
    assert ("ControllerParams", "control_period") in covered
    # Every special rule still names a field that exists.
    names = {
        (c.__name__, f.name) for c in PARAMETER_CLASSES for f in dataclasses.fields(c)
    }
    assert set(NOT_STRICTLY_POSITIVE) <= names
    # The defaults are valid.
    for cls in PARAMETER_CLASSES:
        cls()


@pytest.mark.parametrize("cls, name, bad", numeric_fields())
def test_bad_parameter_is_rejected_naming_the_field(cls, name, bad):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        cls(**{name: bad})


def test_bad_parameter_through_a_scenario_override():
    text = SCENARIO.replace(
        "classifier: {degeneracy_gap: 0.008}", "classifier: {d_min: 0}"
    )
    with pytest.raises(ValueError, match=r"controller_params\.classifier: .*d_min"):
        LoadScenario(data=text)


# --- scenario files ----------------------------------------------------------------

SCENARIO = """\
name: bad_input
robot: puma560
q0: qn
duration: 0.2
paper_joint: 3
tool_offset: [0.0, 0.0, 0.0]
trajectory:
- {type: move, offset: [0.05, 0.0, 0.0], duration: 0.1}
- {type: hold, duration: 0.1}
controller_params:
  classifier: {degeneracy_gap: 0.008}
"""


def edited(old: str, new: str) -> str:
    assert old in SCENARIO
    return SCENARIO.replace(old, new)


SCENARIO_ERRORS = [
    (
        "misspelled_key",
        edited("duration: 0.2", "durtion: 0.2"),
        "unknown key 'durtion'",
    ),
    ("misspelled_hint", edited("duration: 0.2", "durtion: 0.2"), "'duration'?"),
    ("missing_key", edited("paper_joint: 3\n", ""), "missing key 'paper_joint'"),
    (
        "misspelled_segment_key",
        edited("offset: [0.05", "ofset: [0.05"),
        "unknown key 'ofset' in trajectory[0] (move)",
    ),
    (
        "missing_segment_key",
        edited("- {type: hold, duration: 0.1}", "- {type: hold}"),
        "missing key 'duration' in trajectory[1] (hold)",
    ),
    (
        "misspelled_segment_type",
        edited("type: move", "type: mvoe"),
        "unknown segment type 'mvoe'",
    ),
    (
        "misspelled_group",
        edited("classifier:", "clasifier:"),
        "unknown key 'clasifier' in controller_params",
    ),
    (
        "misspelled_parameter",
        edited("degeneracy_gap", "degeneracy_gpa"),
        "unknown key 'degeneracy_gpa' in controller_params.classifier",
    ),
    (
        "misspelled_nested_parameter",
        edited("{degeneracy_gap: 0.008}", "{search: {rhobeg_: 0.5}}"),
        "unknown key 'rhobeg_' in controller_params.classifier.search",
    ),
    ("unknown_robot", edited("robot: puma560", "robot: kr6"), "unknown robot 'kr6'"),
    ("unknown_pose", edited("q0: qn", "q0: qq"), "unknown named pose 'qq'"),
    ("bad_tool_offset", edited("[0.0, 0.0, 0.0]", "[0.0, 0.0]"), "tool_offset"),
    ("nan_goal", edited("[0.05, 0.0, 0.0]", "[.nan, 0.0, 0.0]"), "Move.offset"),
    ("zero_duration", edited("duration: 0.2", "duration: 0"), "duration"),
    ("non_positive_parameter", edited("0.008}", "-0.008}"), "degeneracy_gap"),
    ("not_a_number", edited("duration: 0.2", "duration: abc"), "duration"),
]


@pytest.mark.parametrize(
    "text, fragment",
    [p[1:] for p in SCENARIO_ERRORS],
    ids=[p[0] for p in SCENARIO_ERRORS],
)
def test_bad_scenario_file(capsys, tmp_path, text, fragment):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        LoadScenario(filename=path)
    assert str(e.value).startswith(f"{path}: ")
    assert fragment in str(e.value)
    out = tmp_path / "out"
    code, _, err = run_cli(
        capsys,
        ["simulate", "--scenario-file", str(path), "--out", str(out)],
    )
    assert_cli_error(code, err, "simulate", str(path), fragment)
    assert not out.exists()


def test_the_valid_scenario_loads():
    assert LoadScenario(data=SCENARIO).name == "bad_input"


# --- the command line -------------------------------------------------------------


def run_cli(capsys, argv):
    """``singularity-osc ARGV`` in this process: (exit code, stdout, stderr)."""
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse's own errors
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_cli_error(code, err: str, command: str, *fragments: str) -> None:
    assert code == 2
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(f"singularity-osc {command}: error: "), err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


INSPECT = ["inspect", "--robot", PUMA, "--q", Q_PUMA]
CLI_ERRORS = [
    (["inspect", "--robot", "kr6", "--q", Q_PUMA], "unknown robot 'kr6'"),
    (["inspect", "--robot", PUMA, "--q", "0,0,0"], "--q needs 6 values"),
    (["inspect", "--robot", PUMA, "--q", "0,0,nan,0,0,0"], "--q values must be finite"),
    (["inspect", "--robot", PUMA, "--q", "0,0,inf,0,0,0"], "--q values must be finite"),
    (["inspect", "--robot", PUMA, "--q", "0,0,x,0,0,0"], "--q expects comma-separated"),
    ([*INSPECT, "--tool", "0,0"], "--tool needs 3 values"),
    ([*INSPECT, "--tool", "nan,0,0"], "--tool values must be finite"),
    ([*INSPECT, "--lambda-min", "0"], "--lambda-min must be a positive"),
    ([*INSPECT, "--lambda-min", "-1"], "--lambda-min must be a positive"),
    ([*INSPECT, "--lambda-min", "nan"], "--lambda-min must be a positive"),
    ([*INSPECT, "--d-min", "0"], "--d-min must be a positive"),
    (["simulate", "--scenario", "nope"], "unknown scenario 'nope'"),
    (["simulate", "--scenario-file", "/nonexistent.yaml"], "no such scenario file"),
    (["simulate", "--duration", "0"], "--duration must be a positive"),
    (["simulate", "--duration", "-1"], "--duration must be a positive"),
    (["simulate", "--duration", "nan"], "--duration must be a positive"),
    (["simulate", "--duration", "x"], "--duration expects seconds"),
    (["simulate", "--controller", "pid"], "unknown controller 'pid'"),
    (["compare", "--scenario", "nope"], "unknown scenario 'nope'"),
    (["compare", "--robot", "kr6"], "unknown robot 'kr6'"),
    (["compare", "--duration", "0"], "--duration must be a positive"),
    (["compare", "--duration", "nan"], "--duration must be a positive"),
    (["compare", "--workers", "0"], "--workers must be at least 1"),
    (["compare", "--workers", "-2"], "--workers must be at least 1"),
    (["compare", "--workers", "x"], "--workers expects an integer"),
]


@pytest.mark.parametrize(
    "argv, fragment", CLI_ERRORS, ids=[" ".join(a) for a, _ in CLI_ERRORS]
)
def test_cli_error_is_one_line(capsys, tmp_path, argv, fragment):
    out = tmp_path / "out"
    if argv[0] != "inspect":
        argv = [*argv, "--out", str(out)]
    code, stdout, err = run_cli(capsys, argv)
    assert_cli_error(code, err, argv[0], fragment)
    assert stdout == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_cli_out_that_is_a_file(capsys, tmp_path, command):
    out = tmp_path / "out"
    out.write_text("mine")
    code, _, err = run_cli(capsys, [command, "--out", str(out)])
    assert_cli_error(code, err, command, "exists and is not a folder")
    assert out.read_text() == "mine"


@pytest.mark.parametrize(
    "argv",
    [
        ["inspect", "--q", "0"],
        ["compare", "--bogus"],
        ["simulate", "--scenario", "puma_multi", "--scenario-file", "x.yaml"],
    ],
    ids=["missing_option", "unknown_option", "exclusive_options"],
)
def test_cli_usage_error_is_one_line(capsys, argv):
    code, _, err = run_cli(capsys, argv)
    assert code == 2
    assert err.count("\n") == 1, err


class FailingSimulator(Simulator):
    """Fails mid-run with a ValueError, as a bad value met in a tick would."""

    def AdvanceTo(self, t):
        if t > 0.05:
            raise ValueError("robot_model: input port 'estimated_state' is bad")
        return super().AdvanceTo(t)


def failing_simulate(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(run, "Simulator", FailingSimulator)
    out = tmp_path / "out"
    argv = ["simulate", "--scenario", "puma_multi", "--duration", "0.2"]
    code, _, err = run_cli(capsys, [*argv, "--no-progress", "--out", str(out)])
    return code, err


def test_a_run_that_fails_leaves_no_folder(monkeypatch, capsys, tmp_path):
    code, err = failing_simulate(monkeypatch, capsys, tmp_path)
    assert code == 2 and "Traceback" not in err
    assert err.splitlines()[-1] == (
        "singularity-osc simulate: error: robot_model: input port "
        "'estimated_state' is bad"
    )
    assert list(tmp_path.iterdir()) == []


# The Meshcat log line goes to stderr only outside pytest (whose logging
# capture takes it in this process): a fresh interpreter, with the same
# simulated failure.
FAILING_CLI = """\
import sys
from pydrake.systems.analysis import Simulator
from singularity_osc import cli
from singularity_osc.analysis import run

class FailingSimulator(Simulator):
    def AdvanceTo(self, t):
        if t > 0.05:
            raise ValueError("robot_model: input port 'estimated_state' is bad")
        return super().AdvanceTo(t)

run.Simulator = FailingSimulator
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_run_that_fails_prints_one_line(tmp_path):
    out = tmp_path / "out"
    argv = ["simulate", "--scenario", "puma_multi", "--duration", "0.2"]
    result = subprocess.run(
        [sys.executable, "-c", FAILING_CLI, *argv, "--no-progress", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert not out.exists()
    assert result.stderr.count("\n") == 1, result.stderr


# --- an unreachable goal ------------------------------------------------------------

# From the Panda's "ready" pose the task point is commanded 3 m along +X (the
# arm reaches ~0.86 m from its shoulder: the goal is more than 2 m outside
# the workspace) in 0.05 s, then held.
UNREACHABLE = """\
name: unreachable
robot: panda
q0: ready
duration: 0.2
paper_joint: 4
trajectory:
- {type: move, offset: [3.0, 0.0, 0.0], duration: 0.05}
- {type: hold, duration: 0.15}
"""


@pytest.fixture(scope="module")
def unreachable_runs(tmp_path_factory):
    """variant -> (summary, log) of ``simulate`` toward the unreachable goal."""
    import json

    root = tmp_path_factory.mktemp("unreachable")
    path = root / "unreachable.yaml"
    path.write_text(UNREACHABLE)
    runs = {}
    for variant in VARIANTS:
        out = root / variant
        argv = ["simulate", "--scenario-file", str(path), "--controller", variant]
        assert cli.main([*argv, "--out", str(out), "--no-progress"]) == 0
        with np.load(out / "log.npz") as log:
            runs[variant] = (
                json.loads((out / "summary.json").read_text()),
                {k: log[k] for k in ("q", "v", "torque")},
            )
    return runs


@pytest.mark.parametrize("variant", VARIANTS)
def test_unreachable_goal_stays_finite_within_torque_limits(unreachable_runs, variant):
    summary, log = unreachable_runs[variant]
    limit = np.array(summary["torque_limit"])
    assert summary["any_nan"] is False
    for key in ("q", "v", "torque"):
        assert np.all(np.isfinite(log[key])), key
    assert np.all(np.abs(log["torque"]) <= limit * (1 + 1e-12))
    assert np.all(np.array(summary["peak_abs_torque"]) <= limit * (1 + 1e-12))
    assert summary["joint_limit_violation"] is False
    # Bounded: the arm stays short of the goal, the error does not run away.
    assert 1.5 < summary["position_error_final"] < 3.5


# J-PARSE's run once went over joint 6's limit (1.88 x): its law's torque
# steps by up to 92 N m per tick here, the torque-rate limiter at the output
# clamped joints 1-4 and the torques applied lagged the constraint layer's.
# With the torque rate as rows of the constraint layer's QP the velocity
# bound and the rate are met together, in every variant.
@pytest.mark.parametrize("variant", VARIANTS)
def test_unreachable_goal_stays_within_velocity_limits(unreachable_runs, variant):
    # 3 m in 50 ms: the constraint layer slows what the arm cannot follow.
    summary, log = unreachable_runs[variant]
    assert summary["joint_velocity_limit_exceeded"] is False
    assert np.all(np.abs(log["v"]) <= np.array(summary["velocity_limit"]))
