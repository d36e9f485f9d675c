"""The ExitTransition system (section 2.2.4, eq. 20), driven through its
state machine with fixed inputs; oracles are the plain laws of
core.task_control, Drake's own frame velocity, and eq. (20) in closed form."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from robot_cases import plant_and_context

from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.task_control import (
    ExitTransitionParams,
    TaskGains,
    pose_error,
    switch_exit_transition,
    update_exit_transition,
    velocity_saturated_command,
)
from singularity_osc.systems.exit_transition import ExitTransition

GAINS = TaskGains()
# Fast ramps so that the defaults are reached in a few samples. The default
# rotation speed is below the exit speed, so that block ramps down.
PARAMS = ExitTransitionParams(
    v_default_translation=0.2,
    v_default_rotation=0.05,
    ramp_rate_translation=20.0,  # 0.02 m/s per sample
    ramp_rate_rotation=50.0,  # 0.05 rad/s per sample
    tolerance_translation=0.005,
    tolerance_rotation=0.02,
    control_period=1e-3,
)
PD_COMMAND = np.array([1.0, -2.0, 3.0, -4.0, 5.0, -6.0])


@pytest.fixture(scope="module")
def robot():
    """Robot quantities of a moving Panda and Drake's own task-frame velocity."""
    plant, info, context = plant_and_context("panda")
    plant.SetPositions(context, info.nominal_q)
    plant.SetVelocities(context, np.linspace(-0.2, 0.3, info.num_joints))
    rq = compute_robot_quantities(plant, context, info.task_frame)
    V = info.task_frame.CalcSpatialVelocityInWorld(context)
    return rq, np.linalg.norm(V.translational()), np.linalg.norm(V.rotational())


def far_goal(rq) -> RigidTransform:
    """0.3 m and 0.6 rad from the task frame: both blocks saturate."""
    return RigidTransform(
        RotationMatrix.MakeYRotation(0.6).multiply(rq.X_WT.rotation()),
        rq.X_WT.translation() + np.array([0.3, 0.0, 0.0]),
    )


def near_goal(rq) -> RigidTransform:
    """1 mm and 0.01 rad from the task frame: within both tolerances."""
    return RigidTransform(
        RotationMatrix.MakeZRotation(0.01).multiply(rq.X_WT.rotation()),
        rq.X_WT.translation() + np.array([0.0, 0.001, 0.0]),
    )


def make(rq, X_WD, inside: float, params=PARAMS):
    dut = ExitTransition(GAINS, params)
    context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_in_neighbourhood().FixValue(context, [inside])
    dut.get_input_port_desired_pose().FixValue(context, X_WD)
    dut.get_input_port_pd_task_command().FixValue(context, PD_COMMAND)
    return dut, context


def step(dut, context):
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    return dut.get_state(context)


def set_inside(dut, context, inside: float):
    dut.get_input_port_in_neighbourhood().FixValue(context, [inside])


def task_command(dut, context):
    return dut.get_output_port_task_command().Eval(context)


def test_ports_and_feedthrough():
    dut = ExitTransition(GAINS, PARAMS)
    inputs = [dut.get_input_port(i).get_name() for i in range(dut.num_input_ports())]
    outputs = [dut.get_output_port(i).get_name() for i in range(dut.num_output_ports())]
    assert inputs == [
        "robot_quantities",
        "in_neighbourhood",
        "desired_pose",
        "pd_task_command",
        "desired_velocity",
    ]
    assert outputs == ["task_command", "exit_state"]
    assert dut.get_input_port_in_neighbourhood().size() == 1
    assert dut.get_input_port_pd_task_command().size() == 6
    assert dut.get_output_port_task_command().size() == 6
    assert dut.get_output_port_exit_state().size() == 3
    task = dut.get_output_port_task_command().get_index()
    exit_state = dut.get_output_port_exit_state().get_index()
    for i in range(dut.num_input_ports()):
        assert dut.HasDirectFeedthrough(i, task)
        assert not dut.HasDirectFeedthrough(i, exit_state)
    assert dut.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 1e-3
    assert dut.GetUniquePeriodicDiscreteUpdateAttribute().offset_sec() == 0.0


def test_default_state_is_normal_and_passes_the_pd_command_through(robot):
    rq, _, _ = robot
    dut, context = make(rq, far_goal(rq), inside=0.0)
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)
    np.testing.assert_array_equal(
        dut.get_output_port_exit_state().Eval(context), [0.0, 0.2, 0.05]
    )
    # Staying outside never starts a transition.
    for _ in range(3):
        assert step(dut, context).mode == 0.0
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)


def test_exit_ramp_and_return(robot):
    rq, v_exit, w_exit = robot
    assert v_exit < PARAMS.v_default_translation < 1.0  # ramps up
    assert w_exit > PARAMS.v_default_rotation  # ramps down
    X_WD = far_goal(rq)
    dut, context = make(rq, X_WD, inside=1.0)

    x = step(dut, context)
    assert x.mode == 0.0 and x.was_in_neighbourhood == 1.0
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)

    # Leaving: exit mode with V_max = the exit speeds.
    set_inside(dut, context, 0.0)
    x = step(dut, context)
    assert x.mode == 1.0 and x.was_in_neighbourhood == 0.0
    assert x.v_max_translation == pytest.approx(v_exit, rel=1e-12)
    assert x.v_max_rotation == pytest.approx(w_exit, rel=1e-12)

    # Eq. (20) in closed form: V_max(k) = V_exit +- k rate dt, clipped at V_def.
    for k in range(1, 21):
        x = step(dut, context)
        assert x.mode == 1.0
        expected_v = min(v_exit + k * 0.02, PARAMS.v_default_translation)
        expected_w = max(w_exit - k * 0.05, PARAMS.v_default_rotation)
        assert x.v_max_translation == pytest.approx(expected_v, rel=1e-12)
        assert x.v_max_rotation == pytest.approx(expected_w, rel=1e-12)
        np.testing.assert_allclose(
            dut.get_output_port_exit_state().Eval(context),
            [1.0, x.v_max_translation, x.v_max_rotation],
        )
        np.testing.assert_allclose(
            task_command(dut, context),
            velocity_saturated_command(
                pose_error(rq.X_WT, X_WD),
                rq.V_WT,
                GAINS,
                x.v_max_translation,
                x.v_max_rotation,
            ),
            rtol=1e-14,
        )
    assert x.v_max_translation == PARAMS.v_default_translation  # exactly
    assert x.v_max_rotation == PARAMS.v_default_rotation

    # The goal within tolerance: back to normal at the next sample.
    dut.get_input_port_desired_pose().FixValue(context, near_goal(rq))
    assert step(dut, context).mode == 0.0
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)


def test_saturated_output_moves_at_v_max_toward_the_goal(robot):
    rq, v_exit, w_exit = robot
    X_WD = far_goal(rq)
    dut, context = make(rq, X_WD, inside=1.0)
    step(dut, context)
    set_inside(dut, context, 0.0)
    step(dut, context)
    # F* = -kv (V - nu xdot_d) = 0 at the commanded velocity nu xdot_d, so
    # F* + kv V = kv nu xdot_d, of magnitude kv V_max, along the error.
    F = task_command(dut, context)
    commanded = (F + GAINS.kv * rq.V_WT) / GAINS.kv
    e = pose_error(rq.X_WT, X_WD)
    assert np.linalg.norm(commanded[:3]) == pytest.approx(v_exit, rel=1e-12)
    assert np.linalg.norm(commanded[3:]) == pytest.approx(w_exit, rel=1e-12)
    np.testing.assert_allclose(np.cross(commanded[:3], e[:3]), 0, atol=1e-12)
    assert commanded[:3] @ e[:3] > 0 and commanded[3:] @ e[3:] > 0


def test_re_entering_the_neighbourhood_returns_to_normal(robot):
    rq, _, _ = robot
    dut, context = make(rq, far_goal(rq), inside=1.0)
    step(dut, context)
    set_inside(dut, context, 0.0)
    assert step(dut, context).mode == 1.0
    assert step(dut, context).mode == 1.0
    set_inside(dut, context, 1.0)
    # The command follows the input at once; the held state at the update.
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)
    assert step(dut, context).mode == 0.0
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)
    # Leaving again restarts the limits from the exit speed.
    set_inside(dut, context, 0.0)
    x = step(dut, context)
    assert x.mode == 1.0
    assert x.v_max_translation == pytest.approx(np.linalg.norm(rq.V_WT[:3]))


def test_exit_within_tolerance_goes_straight_back_to_normal(robot):
    rq, _, _ = robot
    dut, context = make(rq, near_goal(rq), inside=1.0)
    step(dut, context)
    set_inside(dut, context, 0.0)
    np.testing.assert_array_equal(task_command(dut, context), PD_COMMAND)
    assert step(dut, context).mode == 0.0


def test_command_switches_on_the_sample_the_input_changes(robot):
    # The update at t_n sees a discrete classifier's output from t_(n-1), so
    # the output applies the switch itself, before the held state has it.
    rq, v_exit, w_exit = robot
    X_WD = far_goal(rq)
    dut, context = make(rq, X_WD, inside=1.0)
    step(dut, context)
    set_inside(dut, context, 0.0)
    assert dut.get_state(context).mode == 0.0
    np.testing.assert_allclose(
        task_command(dut, context),
        velocity_saturated_command(
            pose_error(rq.X_WT, X_WD), rq.V_WT, GAINS, v_exit, w_exit
        ),
        rtol=1e-12,
    )
    assert dut.get_output_port_exit_state().Eval(context)[0] == 0.0  # held
    # The update that follows holds the same limits; the output still uses
    # them (no ramp in the output).
    step(dut, context)
    np.testing.assert_allclose(
        dut.get_output_port_exit_state().Eval(context), [1.0, v_exit, w_exit]
    )
    np.testing.assert_allclose(
        task_command(dut, context),
        velocity_saturated_command(
            pose_error(rq.X_WT, X_WD), rq.V_WT, GAINS, v_exit, w_exit
        ),
        rtol=1e-12,
    )


class SteppedClassifier(LeafSystem):
    """A stand-in for SingularityClassifier: periodic update, state output,
    inside until ``t_exit``."""

    def __init__(self, t_exit: float):
        super().__init__()
        self._t_exit = t_exit
        state = self.DeclareDiscreteState([0.0])
        self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("in_neighbourhood", state)

    def _update(self, context, discrete_state):
        inside = 1.0 if context.get_time() < self._t_exit else 0.0
        discrete_state.get_mutable_vector(0).SetAtIndex(0, inside)


def test_no_lag_behind_a_discrete_classifier(robot):
    rq, v_exit, w_exit = robot
    X_WD = far_goal(rq)
    builder = DiagramBuilder()
    classifier = builder.AddSystem(SteppedClassifier(t_exit=2.5e-3))
    dut = builder.AddSystem(ExitTransition(GAINS, PARAMS))
    sources = {
        dut.get_input_port_robot_quantities(): ConstantValueSource(
            AbstractValue.Make(rq)
        ),
        dut.get_input_port_desired_pose(): ConstantValueSource(
            AbstractValue.Make(X_WD)
        ),
        dut.get_input_port_pd_task_command(): ConstantVectorSource(PD_COMMAND),
    }
    for port, source in sources.items():
        builder.Connect(builder.AddSystem(source).get_output_port(), port)
    builder.Connect(classifier.get_output_port(), dut.get_input_port_in_neighbourhood())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    saturated = velocity_saturated_command(
        pose_error(rq.X_WT, X_WD), rq.V_WT, GAINS, v_exit, w_exit
    )
    root = simulator.get_context()
    for t_ms, outside in ((0.5, 0), (1.5, 0), (2.5, 0), (3.5, 1), (4.5, 1)):
        simulator.AdvanceTo(t_ms * 1e-3)
        context = dut.GetMyContextFromRoot(root)
        assert dut.get_input_port_in_neighbourhood().Eval(context)[0] == 1 - outside
        expected = saturated if outside else PD_COMMAND
        np.testing.assert_allclose(task_command(dut, context), expected, rtol=1e-12)


def test_set_discrete_state_drives_the_output(robot):
    rq, _, _ = robot
    X_WD = far_goal(rq)
    dut, context = make(rq, X_WD, inside=0.0)
    context.SetDiscreteState([1.0, 0.07, 0.3, 0.0])
    np.testing.assert_allclose(
        task_command(dut, context),
        velocity_saturated_command(
            pose_error(rq.X_WT, X_WD), rq.V_WT, GAINS, 0.07, 0.3
        ),
        rtol=1e-14,
    )
    np.testing.assert_array_equal(
        dut.get_output_port_exit_state().Eval(context), [1.0, 0.07, 0.3]
    )


def test_simulator_timing_initialization_and_period(robot):
    rq, v_exit, _ = robot
    dut, context = make(rq, far_goal(rq), inside=1.0)
    simulator = Simulator(dut, context)
    simulator.Initialize()
    # The initialization event records that the robot starts inside.
    x = dut.get_state(context)
    assert x.was_in_neighbourhood == 1.0 and x.mode == 0.0
    set_inside(dut, context, 0.0)
    # Samples at t = 0, 1, 2, 3 ms: the exit at 0, then three ramp steps.
    simulator.AdvanceTo(0.0035)
    x = dut.get_state(context)
    assert x.mode == 1.0
    assert x.v_max_translation == pytest.approx(v_exit + 3 * 0.02, rel=1e-12)


def not_needed():
    raise AssertionError("the pose error is only needed in exit mode")


def test_update_rule_inside_wins_over_exit_mode():
    state = update_exit_transition(
        [1.0, 0.1, 0.1, 0.0], True, np.ones(6), not_needed, PARAMS
    )
    np.testing.assert_array_equal(state, [0.0, 0.1, 0.1, 1.0])


def test_pose_error_is_not_evaluated_in_normal_mode():
    for inside in (False, True):
        state = [0.0, 0.2, 0.05, 0.0]
        for function in (switch_exit_transition, update_exit_transition):
            x = function(state, inside, np.ones(6), not_needed, PARAMS)
            assert x[0] == 0.0


def test_switch_is_idempotent():
    V, e = np.full(6, 0.1), np.ones(6)
    for state in ([0.0, 0.2, 0.05, 1.0], [1.0, 0.1, 0.1, 0.0], [0.0, 0.2, 0.05, 0]):
        for inside in (False, True):
            once = switch_exit_transition(state, inside, V, lambda: e, PARAMS)
            twice = switch_exit_transition(once, inside, V, lambda: e, PARAMS)
            np.testing.assert_array_equal(once, twice)


@pytest.mark.parametrize(
    ("port", "value"),
    [
        ("in_neighbourhood", [np.nan]),
        ("desired_pose", RigidTransform([np.nan, 0.0, 0.0])),
    ],
)
def test_update_refuses_bad_inputs_naming_the_port(robot, port, value):
    rq, _, _ = robot
    dut, context = make(rq, far_goal(rq), inside=0.0)
    context.SetDiscreteState([1.0, 0.1, 0.1, 0.0])  # exit mode: reads the pose
    dut.GetInputPort(port).FixValue(context, value)
    with pytest.raises(ValueError, match=port):
        dut.EvalUniquePeriodicDiscreteUpdate(context)


def test_output_refuses_bad_inputs_naming_the_port(robot):
    rq, _, _ = robot
    dut, context = make(rq, far_goal(rq), inside=0.0)
    dut.get_input_port_pd_task_command().FixValue(context, [0, 0, 0, np.inf, 0, 0])
    with pytest.raises(ValueError, match="pd_task_command"):
        task_command(dut, context)
    context.SetDiscreteState([1.0, 0.1, 0.1, 0.0])
    dut.get_input_port_desired_pose().FixValue(context, RigidTransform([0, np.nan, 0]))
    with pytest.raises(ValueError, match="desired_pose"):
        task_command(dut, context)


def test_refuses_a_robot_quantities_port_of_another_type(robot):
    rq, _, _ = robot
    dut, context = make(rq, far_goal(rq), inside=0.0)
    dut.get_input_port_robot_quantities().FixValue(context, {"V_WT": np.zeros(6)})
    with pytest.raises(ValueError, match="robot_quantities"):
        task_command(dut, context)


@pytest.mark.parametrize(
    "field",
    [
        "v_default_translation",
        "v_default_rotation",
        "ramp_rate_translation",
        "ramp_rate_rotation",
        "tolerance_translation",
        "tolerance_rotation",
        "control_period",
    ],
)
def test_bad_parameters_raise_naming_the_field(field):
    with pytest.raises(ValueError, match=field):
        ExitTransition(GAINS, ExitTransitionParams(**{field: -1.0}))
