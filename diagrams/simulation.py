"""Closed-loop simulation of a scenario (paper section 3): plant, controller,
task trajectory, loggers, Meshcat; and the run that writes the results.

``MakeSimulation(scenario)`` builds the Diagram; ``run_simulation(scenario,
out_dir=...)`` simulates it and writes, all at once at the end:

- ``log.npz``: the logged signals, one row per 1 ms control tick
  (``LOG_KEYS``);
- ``summary.json``: the metrics of ``SUMMARY_KEYS`` (and more);
- ``plots.png``: the panels of the paper's figures 2-4;
- ``replay.html``: the Meshcat recording (``Meshcat.StaticHtml()``).

Derived quantities are computed after the run from the logged q, not in the
loop: the task pose ``X_WT`` (a plant context of the simulated plant), the
desired pose (``TaskTrajectory.evaluate`` at the logged times), the pose
error ``core.task_control.pose_error(X_WT, X_WD)`` and its component
orthogonal to the singular task directions. Those directions (``u_s`` per
slot of the classification, eq. 5-6) are the one thing logged for it, by the
small ``SingularDirections`` system.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import logging
import math
import platform
import time
from pathlib import Path

import numpy as np
import scipy
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
    SceneGraph,
    StartMeshcat,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

import singularity_osc
from singularity_osc.core.classification import NUM_TASK_DIRECTIONS, Classification
from singularity_osc.core.osc import VARIANTS
from singularity_osc.core.task_control import pose_error
from singularity_osc.core.trajectories import TaskTrajectory
from singularity_osc.diagrams.controller import (
    COMMON_OUTPUTS,
    ControllerParams,
    MakeController,
)
from singularity_osc.diagrams.progress import ProgressBar
from singularity_osc.diagrams.scenarios import (
    MakeTaskTrajectory,
    Scenario,
    controller_params,
    initial_positions,
    nominal_positions,
    validate_scenario,
)
from singularity_osc.diagrams.staging import staged_folder
from singularity_osc.models import RobotInfo, add_robot
from singularity_osc.systems.singularity_classifier import SingularityClassifier
from singularity_osc.systems.task_trajectory import TaskTrajectorySource

TIME_STEP = 1e-3  # [s] plant step and control period (the paper's 1 kHz)
LOG_PERIOD = TIME_STEP  # [s] one logged row per control tick
PROGRESS_STEP = 0.1  # [s] simulated time between progress bar updates
# [rad] beyond a position limit that counts as a violation: the discrete
# plant's limit constraint lets a joint resting on its limit exceed it by
# ~1e-8 rad. Within JOINT_LIMIT_BAND of a limit a joint counts as "at" it.
JOINT_LIMIT_TOLERANCE = 1e-6
JOINT_LIMIT_BAND = 1e-3

# The keys of log.npz (one row per tick; poses are [x, y, z, qw, qx, qy, qz]).
LOG_KEYS = (
    "time",
    "q",
    "v",
    "torque",
    "torque_unsaturated",
    "torque_saturated",
    "task_pose",
    "desired_pose",
    "singular_values",
    "lambda_per_direction",
    "singular_types",
    "in_neighbourhood",
    "type1_active",
    "type2_active",
    "exit_mode",
    "task_command",
    "position_error",
    "orientation_error",
    "position_error_nonsingular",
)
# The keys summary.json always has (other tools read them).
SUMMARY_KEYS = (
    "scenario",
    "controller",
    "versions",
    "any_nan",
    "peak_abs_torque",
    "peak_torque_step",
    "torque_limit",
    "ticks_at_torque_limit_fraction",
    "peak_abs_joint_velocity",
    "joint_limit_violation",
    "position_error_final",
    "position_error_rms",
    "orientation_error_final",
    "orientation_error_rms",
    "position_error_nonsingular_rms",
    "time_in_neighbourhood",
    "strategy_intervals",
    "real_time_factor",
    "paper_joint",
    "duration",
    "peak_torque_step_paper_joint",
)
OUTPUT_FILES = ("log.npz", "summary.json", "plots.png", "replay.html")

# Controller outputs logged for every variant, and for the paper's only.
_LOGGED_COMMON = (
    "actuation",
    "unsaturated_actuation",
    "torque_saturated",
    "singular_values",
    "lambda_per_direction",
    "task_command",
)
_LOGGED_PAPER = (
    "in_neighbourhood",
    "singular_types",
    "type1_active",
    "type2_active",
    "exit_state",
)
_CURVE_LABELS = {
    "paper": "with strategy",
    "plain": "without strategy",
    "damped": "damped (eigenvalue floor)",
}


class SingularDirections(LeafSystem):
    """The singular task directions ``u_s`` of a ``Classification``, per slot
    (diagnostics: the log needs them for the error orthogonal to them).

    .. pydrake_system::

        name: SingularDirections
        input_ports:
        - classification
        output_ports:
        - singular_directions

    Ports:
        classification: abstract ``Classification`` (``SingularityClassifier``).
        singular_directions: (36) ``u_s`` (6, ``[v; w]``) of slots 0-5 in
            turn; zeros for an empty slot.
    """

    def __init__(self):
        super().__init__()
        self._classification = self.DeclareAbstractInputPort(
            "classification", AbstractValue.Make(object())
        )
        self.DeclareVectorOutputPort(
            "singular_directions",
            NUM_TASK_DIRECTIONS * 6,
            self._calc,
            prerequisites_of_calc={self._classification.ticket()},
        )

    def get_input_port_classification(self):
        return self._classification

    def _calc(self, context: Context, output) -> None:
        c = self._classification.Eval(context)
        u = np.zeros((NUM_TASK_DIRECTIONS, 6))
        if isinstance(c, Classification):
            for d in c.directions:
                u[d.slot] = d.u
        output.SetFromVector(u.ravel())


@dataclasses.dataclass
class SimulationHandles:
    """What ``MakeSimulation`` returns besides the Diagram.

    Attributes:
        scenario: the (validated) scenario.
        variant: the controller variant simulated.
        params: the controller's parameters (scenario overrides applied).
        plant, scene_graph: the simulated robot and its SceneGraph.
        robot: the ``RobotInfo`` of the simulated plant.
        controller: the controller Diagram (``MakeController``).
        source: the ``TaskTrajectorySource``.
        trajectory: its ``TaskTrajectory``.
        q0: [rad] (n) the initial positions (velocities start at 0).
        X0: task pose at q0, the trajectory's start.
        loggers: name -> ``VectorLogSink`` (``state``, the controller outputs
            of ``_LOGGED_COMMON`` and ``_LOGGED_PAPER`` (the latter from the
            diagnostics classifier for ``plain``/``damped``),
            ``singular_directions``).
        diagnostics_classifier: the ``SingularityClassifier`` outside the
            controller (``plain`` and ``damped`` only), else None.
        visualizer: the ``MeshcatVisualizer``, or None.
    """

    scenario: Scenario
    variant: str
    params: ControllerParams
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: RobotInfo
    controller: Diagram
    source: TaskTrajectorySource
    trajectory: TaskTrajectory
    q0: np.ndarray
    X0: RigidTransform
    loggers: dict[str, VectorLogSink]
    diagnostics_classifier: SingularityClassifier | None
    visualizer: MeshcatVisualizer | None


def _variant(scenario: Scenario, variant: str | None) -> str:
    variant = scenario.controller if variant is None else variant
    if variant not in VARIANTS:
        raise ValueError(
            f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}"
        )
    return variant


def MakeSimulation(
    scenario: Scenario,
    *,
    variant: str | None = None,
    meshcat: Meshcat | None = None,
) -> tuple[Diagram, SimulationHandles]:
    """Builds the closed loop of ``scenario``: a discrete ``MultibodyPlant``
    (1 ms step; default sampled output ports, so the controller's discrete
    updates at t_k see the state it actuates from, see
    ``systems/singularity_classifier.py``), the controller, the task
    trajectory from the task pose at q0, and the loggers (one sample per
    1 ms tick). ``plain`` and ``damped`` get a diagnostics-only
    ``SingularityClassifier`` outside the controller, fed by its
    ``robot_quantities``, so that their runs log the neighbourhood and the
    types too (its cost is not the controller's).

    The initial state is not set here: set q0 (``handles.q0``) in the
    plant's context, as ``run_simulation`` does.

    Args:
        scenario: a ``Scenario`` (validated here).
        variant: ``"paper"``, ``"plain"`` or ``"damped"``; None: the
            scenario's ``controller``.
        meshcat: add a ``MeshcatVisualizer`` (illustration role) on it.

    Returns:
        (diagram, ``SimulationHandles``)
    """
    validate_scenario(scenario)
    variant = _variant(scenario, variant)
    params = controller_params(scenario)
    tool_offset = np.array(scenario.tool_offset, dtype=float)
    q0 = initial_positions(scenario)

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=TIME_STEP), builder
    )
    robot = add_robot(plant, scenario.robot, tool_offset=tool_offset)
    plant.Finalize()

    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, robot.model_instance, q0)
    X0 = robot.task_frame.CalcPoseInWorld(plant_context)
    trajectory = MakeTaskTrajectory(scenario, X0)

    controller = builder.AddNamedSystem(
        "controller",
        MakeController(
            scenario.robot,
            variant=variant,
            params=params,
            tool_offset=tool_offset,
            q_nominal=nominal_positions(scenario),
        ),
    )
    source = builder.AddNamedSystem("task_trajectory", TaskTrajectorySource(trajectory))
    state = plant.get_state_output_port(robot.model_instance)
    builder.Connect(state, controller.GetInputPort("estimated_state"))
    builder.Connect(
        controller.GetOutputPort("actuation"),
        plant.get_actuation_input_port(robot.model_instance),
    )
    for name in ("desired_pose", "desired_velocity", "desired_acceleration"):
        builder.Connect(source.GetOutputPort(name), controller.GetInputPort(name))

    def log(port, name):
        logger = LogVectorOutput(port, builder, LOG_PERIOD)
        logger.set_name(f"log_{name}")
        return logger

    loggers = {"state": log(state, "state")}
    for name in _LOGGED_COMMON:
        assert name in COMMON_OUTPUTS
        loggers[name] = log(controller.GetOutputPort(name), name)
    directions = builder.AddNamedSystem("singular_directions", SingularDirections())
    diagnostics = None
    if variant == "paper":
        for name in _LOGGED_PAPER:
            loggers[name] = log(controller.GetOutputPort(name), name)
        classification = controller.GetOutputPort("classification")
    else:
        diagnostics = builder.AddNamedSystem(
            "diagnostics_classifier",
            SingularityClassifier(
                robot.num_joints, params.classifier, params.control_period
            ),
        )
        builder.Connect(
            controller.GetOutputPort("robot_quantities"),
            diagnostics.get_input_port_robot_quantities(),
        )
        for name in ("in_neighbourhood", "singular_types"):
            loggers[name] = log(diagnostics.GetOutputPort(name), name)
        classification = diagnostics.get_output_port_classification()
    builder.Connect(classification, directions.get_input_port_classification())
    loggers["singular_directions"] = log(
        directions.GetOutputPort("singular_directions"), "singular_directions"
    )

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration),
        )
    diagram = builder.Build()
    diagram.set_name(f"{scenario.name}_{variant}_simulation")
    return diagram, SimulationHandles(
        scenario=scenario,
        variant=variant,
        params=params,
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
        visualizer=visualizer,
    )


# --- running -------------------------------------------------------------------


def start_recording_meshcat() -> Meshcat:
    """A Meshcat used only to record a replay: started without Drake's
    "listening for connections" INFO line (nobody is meant to connect)."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        return StartMeshcat()
    finally:
        logger.setLevel(level)


@dataclasses.dataclass
class SimulationRun:
    """One simulated run: ``log`` (``LOG_KEYS`` -> arrays) and its timing."""

    handles: SimulationHandles
    log: dict[str, np.ndarray]
    simulated_time: float  # [s]
    wall_time: float  # [s] of the AdvanceTo calls


def check_duration(duration) -> None:
    """A ``ValueError`` unless ``duration`` is a positive finite number [s]."""
    if not (isinstance(duration, int | float) and math.isfinite(duration)):
        raise ValueError(f"duration must be a finite number [s], got {duration!r}")
    if duration <= 0:
        raise ValueError(f"duration must be positive [s], got {duration!r}")


def simulate(
    scenario: Scenario,
    *,
    variant: str | None = None,
    duration: float | None = None,
    meshcat: Meshcat | None = None,
    live: bool = False,
    progress: bool = True,
) -> SimulationRun:
    """Simulates ``scenario`` from rest at q0 and returns the log.

    Args:
        variant: controller variant (None: the scenario's).
        duration: [s] simulated time (None: the scenario's).
        meshcat: record the run on it (``StartRecording``); with ``live``,
            the visualisation is also updated during the run.
        progress: draw a progress bar on stderr.
    """
    duration = scenario.duration if duration is None else duration
    check_duration(duration)
    diagram, h = MakeSimulation(scenario, variant=variant, meshcat=meshcat)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = h.plant.GetMyMutableContextFromRoot(context)
    h.plant.SetPositions(plant_context, h.robot.model_instance, h.q0)
    h.plant.SetVelocities(plant_context, h.robot.model_instance, np.zeros(len(h.q0)))
    if h.visualizer is not None:
        h.visualizer.StartRecording(set_transforms_while_recording=live)
    bar = ProgressBar(
        f"{scenario.name} ({h.variant})", duration, progress, unit="s", fmt="{:.1f}"
    )
    wall = 0.0
    try:
        t0 = time.perf_counter()
        simulator.Initialize()
        wall += time.perf_counter() - t0
        t = 0.0
        bar.update(t)
        steps = max(1, math.ceil(duration / PROGRESS_STEP - 1e-9))
        for k in range(1, steps + 1):
            t = min(duration, k * PROGRESS_STEP)
            t0 = time.perf_counter()
            simulator.AdvanceTo(t)
            wall += time.perf_counter() - t0
            bar.update(t)
    finally:
        bar.close()
    if h.visualizer is not None:
        h.visualizer.StopRecording()
        h.visualizer.PublishRecording()
    return SimulationRun(h, _collect_log(h, context), duration, wall)


def _pose_rows(poses: list[RigidTransform]) -> np.ndarray:
    """[x, y, z, qw, qx, qy, qz] per pose; quaternion signs kept continuous."""
    rows = np.empty((len(poses), 7))
    previous = None
    for i, X in enumerate(poses):
        wxyz = X.rotation().ToQuaternion().wxyz()
        if previous is not None and wxyz @ previous < 0:
            wxyz = -wxyz
        rows[i, :3] = X.translation()
        rows[i, 3:] = wxyz
        previous = wxyz
    return rows


def _nonsingular_position_error(e: np.ndarray, u_slots: np.ndarray, types):
    """|translation part of e_ns| per tick, e_ns = e - Q Q^T e with Q an
    orthonormal basis of the active ``u_s`` (= U_ns U_ns^T e, eq. 6)."""
    out = np.linalg.norm(e[:, :3], axis=1)
    for i in np.flatnonzero(np.any(types > 0, axis=1)):
        U_s = u_slots[i].reshape(NUM_TASK_DIRECTIONS, 6)[types[i] > 0].T
        Q, _ = np.linalg.qr(U_s)
        e_ns = e[i] - Q @ (Q.T @ e[i])
        out[i] = np.linalg.norm(e_ns[:3])
    return out


def _collect_log(h: SimulationHandles, context: Context) -> dict[str, np.ndarray]:
    def data(name):
        return h.loggers[name].FindLog(context).data().T

    t = h.loggers["state"].FindLog(context).sample_times()
    n = h.robot.num_joints
    x = data("state")
    q, v = x[:, :n], x[:, n:]
    # Task pose from the logged q, with a context of the simulated plant.
    plant_context = h.plant.CreateDefaultContext()
    task_poses = []
    for qi in q:
        h.plant.SetPositions(plant_context, h.robot.model_instance, qi)
        task_poses.append(h.robot.task_frame.CalcPoseInWorld(plant_context))
    desired_poses = [h.trajectory.evaluate(ti)[0] for ti in t]
    e = np.array(
        [pose_error(X, X_d) for X, X_d in zip(task_poses, desired_poses, strict=True)]
    ).reshape(-1, 6)
    types = data("singular_types")
    zeros = np.zeros(len(t))
    if h.variant == "paper":
        type1 = np.any(data("type1_active") > 0.5, axis=1)
        type2 = np.any(data("type2_active") > 0.5, axis=1)
        exit_mode = data("exit_state")[:, 0]
    else:
        type1, type2, exit_mode = zeros > 0, zeros > 0, zeros
    return {
        "time": t,
        "q": q,
        "v": v,
        "torque": data("actuation"),
        "torque_unsaturated": data("unsaturated_actuation"),
        "torque_saturated": data("torque_saturated")[:, 0],
        "task_pose": _pose_rows(task_poses),
        "desired_pose": _pose_rows(desired_poses),
        "singular_values": data("singular_values"),
        "lambda_per_direction": data("lambda_per_direction"),
        "singular_types": types,
        "in_neighbourhood": data("in_neighbourhood")[:, 0],
        "type1_active": type1,
        "type2_active": type2,
        "exit_mode": exit_mode,
        "task_command": data("task_command"),
        "position_error": np.linalg.norm(e[:, :3], axis=1),
        "orientation_error": np.linalg.norm(e[:, 3:], axis=1),
        "position_error_nonsingular": _nonsingular_position_error(
            e, data("singular_directions"), types
        ),
    }


# --- summary ---------------------------------------------------------------------


SWITCH_WINDOW = 5  # [ticks] around a neighbourhood entry or exit


def _switch_steps(tau: np.ndarray, inside: np.ndarray) -> dict:
    """The largest per-tick torque change (per joint) within
    ``SWITCH_WINDOW`` ticks of each entry into and exit from the singular
    neighbourhood, and the number of entries and exits: the switches of the
    torque law, where discontinuities would show."""
    inside = np.asarray(inside, dtype=bool)
    step = np.abs(np.diff(tau, axis=0))
    changes = np.flatnonzero(inside[1:] != inside[:-1])  # step index k: k -> k+1
    out = {}
    entering = inside[changes + 1]
    for name, count, keep in (
        ("entry", "entries", entering),
        ("exit", "exits", ~entering),
    ):
        peak = np.zeros(tau.shape[1])
        for k in changes[keep]:
            window = step[max(0, k - SWITCH_WINDOW) : k + SWITCH_WINDOW + 1]
            peak = np.maximum(peak, window.max(axis=0))
        out[f"neighbourhood_{count}"] = int(np.count_nonzero(keep))
        out[f"peak_torque_step_at_{name}"] = peak.tolist()
    return out


def _intervals(t: np.ndarray, active: np.ndarray, dt: float) -> list[list[float]]:
    """[[t_first, t_last + dt], ...] of the runs of consecutive active ticks."""
    active = np.asarray(active, dtype=bool)
    if not active.any():
        return []
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    # Rounded to 1 us: the sample times are multiples of the 1 ms period.
    return [
        [round(float(t[a]), 6), round(float(t[b] + dt), 6)]
        for a, b in zip(starts, ends, strict=True)
    ]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0


def versions() -> dict[str, str]:
    return {
        "singularity_osc": singularity_osc.__version__,
        "drake": importlib.metadata.version("drake"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
    }


def summarize(run: SimulationRun) -> dict:
    """The metrics of ``SUMMARY_KEYS`` (and a few more) of one run.

    Per-joint lists are ordered base to tip; torques in [N m], velocities in
    [rad/s], errors in [m] and [rad], times in [s]. Definitions:

    - ``peak_torque_step``: max over ticks of ``|tau[k+1] - tau[k]|`` of the
      applied (clipped) torque, per joint [N m per 1 ms tick].
    - ``ticks_at_torque_limit_fraction``: ticks with any joint clipped.
    - ``joint_limit_violation``: a joint beyond a position limit by more than
      ``JOINT_LIMIT_TOLERANCE``; ``ticks_at_joint_limit_fraction``: ticks
      with a joint within ``JOINT_LIMIT_BAND`` of a limit.
    - position / orientation errors: ``|e_p|`` and the angle of
      ``core.task_control.pose_error(X_WT, X_WD)`` (the controller's error).
    - ``position_error_nonsingular_rms``: RMS of ``|(e_ns)_p|``, the
      translation part of ``e_ns = U_ns U_ns^T e`` (eq. 6), i.e. the 6-D
      pose error with its components along the singular task directions
      ``u_s`` (logged per tick from the classification) removed; outside the
      neighbourhood ``e_ns = e``.
    - ``time_in_neighbourhood``: ticks with ``in_neighbourhood`` times 1 ms.
    - ``peak_torque_step_at_entry`` / ``_at_exit``: per joint, the largest
      per-tick torque change within ``SWITCH_WINDOW`` ticks of an entry into
      (exit from) the neighbourhood; ``neighbourhood_entries`` / ``_exits``
      count them.
    - ``strategy_intervals``: runs of consecutive ticks with a Type 1 /
      Type 2 strategy active on any slot, or in exit mode, as
      ``[t_first, t_last + 1 ms]``.
    - ``real_time_factor``: simulated time over the wall time of
      ``Simulator.Initialize`` and the ``AdvanceTo`` calls.
    """
    h, log = run.handles, run.log
    robot = h.robot
    t = log["time"]
    tau = log["torque"]
    paper_joint = h.scenario.paper_joint
    step = (
        np.max(np.abs(np.diff(tau, axis=0)), axis=0)
        if len(tau) > 1
        else np.zeros(robot.num_joints)
    )
    q = log["q"]
    margin = np.minimum(q - robot.q_lower, robot.q_upper - q)  # < 0: beyond
    # maximum(0, .) first: q exactly at a limit gives +0.0, not -0.0
    limit_excess = float(np.max(np.maximum(0.0, -margin))) if len(q) else 0.0
    near_limit = margin < JOINT_LIMIT_BAND
    peak_v = np.max(np.abs(log["v"]), axis=0)
    t1, t2 = log["type1_active"], log["type2_active"]
    lam3 = np.sort(log["lambda_per_direction"], axis=1)[:, :3]
    return {
        "scenario": h.scenario.name,
        "controller": h.variant,
        "robot": robot.name,
        "versions": versions(),
        "any_nan": bool(
            not all(np.all(np.isfinite(log[k])) for k in ("q", "v", "torque"))
        ),
        "peak_abs_torque": np.max(np.abs(tau), axis=0).tolist(),
        "peak_torque_step": step.tolist(),
        "torque_limit": robot.torque_limit.tolist(),
        "ticks_at_torque_limit_fraction": float(np.mean(log["torque_saturated"] > 0.5)),
        "peak_abs_joint_velocity": peak_v.tolist(),
        "velocity_limit": robot.v_limit.tolist(),
        "joint_velocity_limit_exceeded": bool(np.any(peak_v > robot.v_limit)),
        "joint_limit_violation": bool(limit_excess > JOINT_LIMIT_TOLERANCE),
        "max_joint_limit_excess": limit_excess,
        "ticks_at_joint_limit_fraction": float(np.mean(np.any(near_limit, axis=1))),
        "joints_at_limit": [
            int(j) + 1 for j in np.flatnonzero(np.any(near_limit, axis=0))
        ],
        "position_error_final": float(log["position_error"][-1]),
        "position_error_rms": _rms(log["position_error"]),
        "position_error_max": float(np.max(log["position_error"])),
        "orientation_error_final": float(log["orientation_error"][-1]),
        "orientation_error_rms": _rms(log["orientation_error"]),
        "orientation_error_max": float(np.max(log["orientation_error"])),
        "position_error_nonsingular_rms": _rms(log["position_error_nonsingular"]),
        "position_error_nonsingular_final": float(
            log["position_error_nonsingular"][-1]
        ),
        "time_in_neighbourhood": float(np.sum(log["in_neighbourhood"] > 0.5))
        * LOG_PERIOD,
        "strategy_intervals": {
            "type1": _intervals(t, t1, LOG_PERIOD),
            "type2": _intervals(t, t2, LOG_PERIOD),
            "exit": _intervals(t, log["exit_mode"] > 0.5, LOG_PERIOD),
        },
        "singular_types_seen": sorted(
            {int(k) for k in np.unique(log["singular_types"]) if k > 0}
        ),
        "lambda_min": h.params.classifier.lambda_min,
        "smallest_lambda": float(np.min(lam3[:, 0])),
        "real_time_factor": run.simulated_time / run.wall_time
        if run.wall_time > 0
        else math.inf,
        "wall_time": run.wall_time,
        "paper_joint": paper_joint,
        "duration": run.simulated_time,
        "peak_torque_step_paper_joint": float(step[paper_joint - 1]),
        "peak_abs_torque_paper_joint": float(np.max(np.abs(tau[:, paper_joint - 1]))),
        **_switch_steps(tau, log["in_neighbourhood"] > 0.5),
        "samples": len(t),
        "q0": h.q0.tolist(),
        "tool_offset": list(map(float, h.scenario.tool_offset)),
    }


# --- plots ------------------------------------------------------------------------


def _strategy_shading(ax, log) -> None:
    t = log["time"]
    t1, t2 = log["type1_active"], log["type2_active"]
    classes = (
        ("type 1", t1 & ~t2, "red"),
        ("type 2", t2 & ~t1, "green"),
        ("both", t1 & t2, "gold"),
        ("exit", (log["exit_mode"] > 0.5) & ~t1 & ~t2, "grey"),
    )
    for label, mask, color in classes:
        for i, (a, b) in enumerate(_intervals(t, mask, LOG_PERIOD)):
            ax.axvspan(
                a, b, color=color, alpha=0.25, lw=0, label=label if i == 0 else None
            )


def write_plots(path: Path, run: SimulationRun, compare: SimulationRun | None) -> None:
    """The panels of the paper's figures 2-4: task position against its
    desired value, the orientation error, the three smallest ``lambda_i``
    (the inverse task inertia along the SVD directions, ``lambda_per_direction``)
    with ``lambda_min`` and the active strategies shaded (type 1 red, type 2
    green, both yellow, exit grey), and the torque of the paper's joint."""
    # A bare Figure (no pyplot): no global backend switch, so a notebook's
    # inline plots keep working after a run.
    from matplotlib.figure import Figure

    h, log = run.handles, run.log
    t = log["time"]
    j = h.scenario.paper_joint
    fig = Figure(figsize=(9, 11))
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    for k, (name, color) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
        ax.plot(t, log["task_pose"][:, k], color=color, label=name)
        ax.plot(t, log["desired_pose"][:, k], color=color, ls="--", lw=1)
    ax.set_ylabel("task position [m]")
    ax.set_title(f"{h.scenario.name}: {h.robot.name}, {h.variant} (dashed: desired)")
    ax.legend(loc="upper right", ncol=3, fontsize="small")

    ax = axes[1]
    ax.plot(t, log["position_error"], label="|position error| [m]")
    ax.plot(t, log["position_error_nonsingular"], label="non-singular part [m]")
    ax.plot(t, log["orientation_error"], label="orientation error [rad]")
    ax.set_ylabel("task error")
    ax.legend(loc="upper right", fontsize="small")

    ax = axes[2]
    lam3 = np.sort(log["lambda_per_direction"], axis=1)[:, :3]
    for k in range(3):
        ax.semilogy(t, np.maximum(lam3[:, k], 1e-12), label=f"lambda ({k + 1})")
    ax.axhline(h.params.classifier.lambda_min, color="red", ls="--", label="lambda_min")
    _strategy_shading(ax, log)
    ax.set_ylabel("smallest lambda_i of Lambda^-1")
    ax.legend(loc="lower right", ncol=2, fontsize="small")

    ax = axes[3]
    ax.plot(t, log["torque"][:, j - 1], label=_CURVE_LABELS[h.variant])
    if compare is not None:
        ax.plot(
            compare.log["time"],
            compare.log["torque"][:, j - 1],
            label=_CURVE_LABELS[compare.handles.variant],
            alpha=0.8,
        )
    limit = h.robot.torque_limit[j - 1]
    for sign in (1, -1):
        ax.axhline(sign * limit, color="k", ls=":", lw=1)
    ax.set_ylabel(f"joint {j} torque [N m]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# --- the run that writes the files -----------------------------------------------


def json_ready(x):
    """``x`` with NaN and infinities replaced by None (JSON has neither)."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None  # JSON has no NaN or infinity
    return x


def run_simulation(
    scenario: Scenario,
    *,
    variant: str | None = None,
    duration: float | None = None,
    out_dir: str | Path,
    meshcat: Meshcat | None = None,
    progress: bool = True,
    compare_with: str | None = None,
) -> dict:
    """Simulates ``scenario`` and writes ``OUTPUT_FILES`` into ``out_dir``.

    Everything is written into a temporary sibling folder first and moved
    into place at the end: an error leaves no (or, when ``out_dir`` existed,
    an unchanged) output directory behind.

    Args:
        scenario: a ``Scenario``.
        variant: controller variant (None: the scenario's).
        duration: [s] (None: the scenario's).
        out_dir: output folder (created; files of ours in it are replaced).
        meshcat: visualise the run live on it (and record it); None: record
            on a headless Meshcat made for this run.
        progress: progress bar on stderr.
        compare_with: also run this variant (no visualisation), overlay its
            paper-joint torque in the plot and store its summary under
            ``summary["compare_with"]`` (its log in
            ``log_<variant>.npz``).

    Returns:
        The summary (also in ``summary.json``).
    """
    validate_scenario(scenario)
    variant = _variant(scenario, variant)
    if compare_with is not None:
        _variant(scenario, compare_with)
        if compare_with == variant:
            raise ValueError(f"compare_with must differ from the variant {variant!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out_dir {out_dir} exists and is not a directory")
    live = meshcat is not None
    if meshcat is None:
        meshcat = start_recording_meshcat()
    with staged_folder(out_dir) as staging:
        meshcat.Delete()
        meshcat.DeleteRecording()
        run = simulate(
            scenario,
            variant=variant,
            duration=duration,
            meshcat=meshcat,
            live=live,
            progress=progress,
        )
        compare = None
        if compare_with is not None:
            compare = simulate(
                scenario,
                variant=compare_with,
                duration=run.simulated_time,
                progress=progress,
            )
        summary = summarize(run)
        if compare is not None:
            summary["compare_with"] = summarize(compare)
            np.savez_compressed(staging / f"log_{compare_with}.npz", **compare.log)
        np.savez_compressed(staging / "log.npz", **run.log)
        (staging / "summary.json").write_text(
            json.dumps(json_ready(summary), indent=2) + "\n"
        )
        write_plots(staging / "plots.png", run, compare)
        (staging / "replay.html").write_text(meshcat.StaticHtml())
    return summary
