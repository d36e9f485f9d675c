"""The closed loop of a scenario: the one place where plant, controller and
desired-pose source are wired (manipulation's ``MakeHardwareStation`` is the
model: one builder that every user of the loop calls).

``MakeClosedLoop(scenario)`` adds a discrete ``MultibodyPlant`` (the
scenario's ``plant_config``, with its 1 ms step and Drake's default sampled
output ports, so that the controller's periodic updates at t_k see the state
it actuates from) with the robot, finalizes it, adds the controller
(``MakeController`` of the scenario's variant, or any system with the same
ports) and a ``TaskTrajectorySource``, optionally Meshcat and per-tick
loggers, and returns the built Diagram with handles.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from pydrake.geometry import Meshcat, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink
from pydrake.visualization import ApplyVisualizationConfig

from singularity_osc.core.trajectories import TaskTrajectory
from singularity_osc.diagrams.controller import MakeController
from singularity_osc.diagrams.scenarios import (
    MakeTaskTrajectory,
    Scenario,
    check_variant,
    initial_positions,
    nominal_positions,
    tool_offset,
    validate_closed_loop_fields,
)
from singularity_osc.models import RobotInfo, add_robot
from singularity_osc.systems.singular_directions_visualizer import (
    SingularDirectionsVisualizer,
)
from singularity_osc.systems.singularity_classifier import SingularityClassifier
from singularity_osc.systems.task_trajectory import TaskTrajectorySource

# The plant's state, logged under this name.
STATE = "state"
# Classifier outputs that a baseline's loop logs from a diagnostics-only
# classifier (the baselines' controllers have none).
CLASSIFIER_OUTPUTS = (
    "in_neighbourhood",
    "singular_types",
    "singular_weights",
    "singular_directions",
)
DESIRED_INPUTS = ("desired_pose", "desired_velocity", "desired_acceleration")


@dataclasses.dataclass
class ClosedLoop:
    """What ``MakeClosedLoop`` returns.

    Attributes:
        diagram: the built Diagram; a new context starts at ``q0`` at rest
            (the plant's default positions) with the default trajectory.
        scenario: the scenario it was built from (validated).
        variant: the controller variant, or None for a custom controller.
        plant, scene_graph: the simulated robot and its SceneGraph.
        robot: the ``RobotInfo`` of the simulated plant.
        controller: the controller system.
        source: the ``TaskTrajectorySource`` (None when the controller takes
            no desired pose); ``source.set_trajectory`` changes a context's.
        trajectory: the default trajectory (the scenario's, from ``X0``).
        q0: [rad] (n) the initial positions; ``X0``: the task pose there.
        loggers: signal name -> ``VectorLogSink`` (one sample per control
            period): ``STATE`` and the controller outputs asked for.
        diagnostics_classifier: the ``SingularityClassifier`` outside a
            baseline controller that feeds its ``CLASSIFIER_OUTPUTS`` loggers
            (its cost is not the controller's), else None.
    """

    diagram: Diagram
    scenario: Scenario
    variant: str | None
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: RobotInfo
    controller: System
    source: TaskTrajectorySource | None
    trajectory: TaskTrajectory
    q0: np.ndarray
    X0: RigidTransform
    loggers: dict[str, VectorLogSink]
    diagnostics_classifier: SingularityClassifier | None

    def plant_context(self, root_context):
        """The plant's (mutable) context inside ``root_context``."""
        return self.plant.GetMyMutableContextFromRoot(root_context)

    def trajectory_of(self, root_context) -> TaskTrajectory:
        """The trajectory ``root_context`` plays (``set_trajectory`` may have
        given it another than the default)."""
        if self.source is None:
            return self.trajectory
        return self.source.get_trajectory(
            self.source.GetMyContextFromRoot(root_context)
        )

    def set_trajectory(self, root_context, trajectory: TaskTrajectory) -> None:
        """Plays ``trajectory`` in ``root_context``."""
        if self.source is None:
            raise ValueError("this closed loop's controller takes no desired pose")
        self.source.set_trajectory(
            self.source.GetMyMutableContextFromRoot(root_context), trajectory
        )


def _has_input(system: System, name: str) -> bool:
    return any(
        system.get_input_port(i).get_name() == name
        for i in range(system.num_input_ports())
    )


def _has_output(system: System, name: str) -> bool:
    return any(
        system.get_output_port(i).get_name() == name
        for i in range(system.num_output_ports())
    )


def MakeClosedLoop(
    scenario: Scenario,
    *,
    variant: str | None = None,
    controller: System | None = None,
    source: System | None = None,
    meshcat: Meshcat | None = None,
    draw_singular_directions: bool = True,
    log: Sequence[str] = (),
) -> ClosedLoop:
    """Builds the closed loop of ``scenario``.

    Args:
        scenario: robot, q0, tool offset, posture target, trajectory,
            controller parameters, plant and visualization configs (checked
            by ``validate_closed_loop_fields``; name, duration and paper
            joint are not needed).
        variant: ``"paper"``, ``"plain"``, ``"damped"`` or ``"jparse"``; None: the
            scenario's ``controller``.
        controller: a system to use instead of ``MakeController``: its
            output ``actuation`` drives the plant, and those of its inputs
            ``estimated_state`` ([q; v]), ``desired_pose``,
            ``desired_velocity`` and ``desired_acceleration`` that it has
            are fed by the plant's state and the trajectory source.
            ``variant`` is then ignored (``ClosedLoop.variant`` is None).
        source: a system with the outputs ``desired_pose``,
            ``desired_velocity`` and ``desired_acceleration`` to use instead
            of the scenario's ``TaskTrajectorySource`` (e.g. the sliders of
            ``diagrams.teleop``).
        meshcat: visualize on it (``ApplyVisualizationConfig`` with the
            scenario's ``visualization``), with the singular directions
            (``SingularDirectionsVisualizer``) unless
            ``draw_singular_directions`` is False.
        log: signals to log once per control period: ``STATE`` and names of
            the controller's output ports; for a baseline variant,
            ``CLASSIFIER_OUTPUTS`` come from a diagnostics classifier.

    Raises:
        ValueError: a bad scenario field, or a logged signal the controller
            does not have.
    """
    validate_closed_loop_fields(scenario)
    params = scenario.controller_params
    q0 = initial_positions(scenario)
    offset = tool_offset(scenario)

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    robot = add_robot(plant, scenario.robot, tool_offset=offset)
    plant.Finalize()
    plant.SetDefaultPositions(robot.model_instance, q0)
    plant_context = plant.CreateDefaultContext()
    X0 = robot.task_frame.CalcPoseInWorld(plant_context)
    trajectory = MakeTaskTrajectory(scenario, X0)

    if controller is None:
        variant = check_variant(scenario.controller if variant is None else variant)
        controller = MakeController(
            scenario.robot,
            variant=variant,
            params=params,
            tool_offset=offset,
            q_nominal=nominal_positions(scenario),
        )
    else:
        variant = None
    builder.AddNamedSystem("controller", controller)
    state = plant.get_state_output_port(robot.model_instance)
    if _has_input(controller, "estimated_state"):
        builder.Connect(state, controller.GetInputPort("estimated_state"))
    builder.Connect(
        controller.GetOutputPort("actuation"),
        plant.get_actuation_input_port(robot.model_instance),
    )
    if _has_input(controller, "applied_actuation"):
        # The actuation of the plant's last step (its sampled output): the
        # rate limiter's reference, as libfranka's last commanded torque.
        builder.Connect(
            plant.get_net_actuation_output_port(robot.model_instance),
            controller.GetInputPort("applied_actuation"),
        )
    if _has_input(controller, "desired_pose"):
        if source is None:
            source = TaskTrajectorySource(trajectory)
        builder.AddNamedSystem("task_trajectory", source)
        for name in DESIRED_INPUTS:
            if _has_input(controller, name):
                builder.Connect(
                    source.GetOutputPort(name), controller.GetInputPort(name)
                )

    loggers: dict[str, VectorLogSink] = {}
    diagnostics = None
    period = params.control_period

    def classifier_output(name: str):
        """A classifier output of the controller, or of a diagnostics-only
        classifier outside a baseline's controller; None if neither."""
        nonlocal diagnostics
        if _has_output(controller, name):
            return controller.GetOutputPort(name)
        if name not in CLASSIFIER_OUTPUTS or not _has_output(
            controller, "robot_quantities"
        ):
            return None
        if diagnostics is None:
            diagnostics = builder.AddNamedSystem(
                "diagnostics_classifier",
                SingularityClassifier(
                    robot.num_joints, params.classifier, params.weights, period
                ),
            )
            builder.Connect(
                controller.GetOutputPort("robot_quantities"),
                diagnostics.get_input_port_robot_quantities(),
            )
        return diagnostics.GetOutputPort(name)

    for name in log:
        port = state if name == STATE else classifier_output(name)
        if port is None:
            raise ValueError(f"MakeClosedLoop: the controller has no output {name!r}")
        logger = LogVectorOutput(port, builder, period)
        logger.set_name(f"log_{name}")
        loggers[name] = logger

    if meshcat is not None:
        ApplyVisualizationConfig(
            scenario.visualization,
            builder,
            plant=plant,
            scene_graph=scene_graph,
            meshcat=meshcat,
        )
        inputs = ("singular_directions", "singular_types", "lambda_per_direction")
        ports = {name: classifier_output(name) for name in inputs}
        if draw_singular_directions and None not in ports.values():
            arrows = builder.AddNamedSystem(
                "singular_directions_visualizer",
                SingularDirectionsVisualizer(meshcat),
            )
            builder.Connect(
                controller.GetOutputPort("robot_quantities"),
                arrows.get_input_port_robot_quantities(),
            )
            for name, port in ports.items():
                builder.Connect(port, arrows.GetInputPort(name))
    diagram = builder.Build()
    diagram.set_name(f"{scenario.name or scenario.robot}_closed_loop")
    return ClosedLoop(
        diagram=diagram,
        scenario=scenario,
        variant=variant,
        plant=plant,
        scene_graph=scene_graph,
        robot=robot,
        controller=controller,
        source=source,
        trajectory=trajectory,
        q0=q0,
        X0=X0,
        loggers=loggers,
        diagnostics_classifier=diagnostics,
    )
