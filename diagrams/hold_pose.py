"""A robot holding its pose under gravity compensation, with Meshcat."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from singularity_osc.models import add_robot, make_robot_plant
from singularity_osc.systems.gravity_compensation import GravityCompensation

TIME_STEP = 1e-3  # [s], the paper's 1 kHz control rate


@dataclasses.dataclass
class HoldPoseResult:
    robot: str
    duration: float
    max_joint_drift: float  # max |q(t) - q(0)| [rad]
    replay_html: Path | None


def MakeHoldPoseDiagram(robot: str, *, meshcat: Meshcat | None = None):
    """Plant (1 ms step) + gravity compensation (+ Meshcat illustration).

    Returns:
        (diagram, plant, visualizer or None)
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=TIME_STEP)
    add_robot(plant, robot)
    plant.Finalize()
    control_plant, _ = make_robot_plant(robot)
    controller = builder.AddNamedSystem(
        "gravity_compensation", GravityCompensation(control_plant)
    )
    builder.Connect(plant.get_state_output_port(), controller.get_input_port())
    builder.Connect(controller.get_output_port(), plant.get_actuation_input_port())
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration),
        )
    diagram = builder.Build()
    diagram.set_name(f"{robot}_hold_pose")
    return diagram, plant, visualizer


def run_hold_pose(
    robot: str,
    *,
    duration: float = 1.0,
    meshcat: Meshcat | None = None,
    replay_html: Path | None = None,
) -> HoldPoseResult:
    """Simulates ``robot`` from its nominal posture for ``duration`` seconds.

    With ``meshcat``, the run is recorded; with ``replay_html`` too, the
    recording is written as a self-contained ``Meshcat.StaticHtml()`` page.
    """
    diagram, plant, visualizer = MakeHoldPoseDiagram(robot, meshcat=meshcat)
    _, info = make_robot_plant(robot)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, info.nominal_q)
    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=False)
    drift = 0.0
    t = 0.0
    while t < duration - 1e-12:
        t = min(duration, t + 0.05)
        simulator.AdvanceTo(t)
        q = plant.GetPositions(plant_context)
        drift = max(drift, float(np.max(np.abs(q - info.nominal_q))))
    written = None
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
        if replay_html is not None:
            replay_html.parent.mkdir(parents=True, exist_ok=True)
            replay_html.write_text(meshcat.StaticHtml())
            written = replay_html
    return HoldPoseResult(robot, duration, drift, written)
