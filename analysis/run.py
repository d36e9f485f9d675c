"""Running a scenario's closed loop into a log, one row per control tick.

``simulate(scenario)`` builds the loop (``diagrams.closed_loop``) with the
loggers of ``logged_signals``, simulates it from rest at q0 and returns a
``SimulationRun`` whose ``log`` holds ``LOG_KEYS``; ``collect_log`` turns a
loop's loggers into that dict (the campaign calls it too). Derived
quantities come from the logged q after the run, not from the loop: the
task pose (a context of the simulated plant), the desired pose (the
trajectory at the logged times), the pose error and its part orthogonal to
the singular task directions.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context

from singularity_osc.analysis.progress import progress_bar
from singularity_osc.core.singular_directions import NUM_TASK_DIRECTIONS
from singularity_osc.core.task_control import pose_error
from singularity_osc.diagrams.closed_loop import STATE, ClosedLoop, MakeClosedLoop
from singularity_osc.diagrams.scenarios import Scenario, check_variant

PROGRESS_STEP = 0.1  # [s] simulated time between progress bar updates

# The keys of log.npz (one row per tick; poses are [x, y, z, qw, qx, qy, qz]).
LOG_KEYS = (
    "time",
    "q",
    "v",
    "torque",
    "torque_command",
    "osc_torque",
    "torque_saturated",
    "rate_limited",
    "joint_limit_active",
    "position_limit_active",
    "rate_limit_active",
    "task_pose",
    "desired_pose",
    "singular_values",
    "lambda_per_direction",
    "singular_types",
    "in_neighbourhood",
    "type1_active",
    "type2_active",
    "exit_count",
    "exit_mode",
    "task_command",
    "position_error",
    "orientation_error",
    "position_error_nonsingular",
)

# Controller outputs logged for every variant, and for the paper's only; a
# baseline's classifier outputs come from a diagnostics classifier.
_LOGGED_COMMON = (
    "actuation",
    "torque_command",
    "osc_torque",
    "torque_saturated",
    "rate_limited",
    "joint_limit_active",
    "position_limit_active",
    "rate_limit_active",
    "singular_values",
    "lambda_per_direction",
    "task_command",
    "exit_count",
    "in_neighbourhood",
    "singular_types",
    "singular_directions",
)
_LOGGED_PAPER = ("type1_active", "type2_active")


def logged_signals(variant: str) -> tuple[str, ...]:
    """What ``collect_log`` needs logged for ``variant``."""
    extra = _LOGGED_PAPER if variant == "paper" else ()
    return (STATE, *_LOGGED_COMMON, *extra)


def check_duration(duration) -> float:
    """``duration`` [s] if it is a positive finite number, else a ValueError."""
    if isinstance(duration, bool) or not (
        isinstance(duration, int | float) and math.isfinite(duration)
    ):
        raise ValueError(f"duration must be a finite number [s], got {duration!r}")
    if duration <= 0:
        raise ValueError(f"duration must be positive [s], got {duration!r}")
    return float(duration)


@dataclasses.dataclass
class SimulationRun:
    """One simulated run: ``log`` (``LOG_KEYS`` -> arrays) and its timing."""

    loop: ClosedLoop
    log: dict[str, np.ndarray]
    simulated_time: float  # [s]
    wall_time: float  # [s] of Simulator.Initialize and the AdvanceTo calls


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
        meshcat: record the run on it; with ``live``, the visualisation is
            also updated during the run.
        progress: a progress bar on stderr (on a terminal only).
    """
    duration = check_duration(scenario.duration if duration is None else duration)
    variant = check_variant(scenario.controller if variant is None else variant)
    loop = MakeClosedLoop(
        scenario, variant=variant, meshcat=meshcat, log=logged_signals(variant)
    )
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=live)
    wall = 0.0
    label = f"{scenario.name} ({variant})"
    with progress_bar(label, round(duration, 6), progress, unit="s") as bar:
        t0 = time.perf_counter()
        simulator.Initialize()
        wall += time.perf_counter() - t0
        done = 0.0
        steps = max(1, math.ceil(duration / PROGRESS_STEP - 1e-9))
        for k in range(1, steps + 1):
            t = min(duration, k * PROGRESS_STEP)
            t0 = time.perf_counter()
            simulator.AdvanceTo(t)
            wall += time.perf_counter() - t0
            bar.update(round(t - done, 6))
            done = t
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return SimulationRun(loop, collect_log(loop, context), duration, wall)


def _pose_rows(poses: list[RigidTransform | None]) -> np.ndarray:
    """[x, y, z, qw, qx, qy, qz] per pose (NaN for None); quaternion signs
    kept continuous."""
    rows = np.full((len(poses), 7), np.nan)
    previous = None
    for i, X in enumerate(poses):
        if X is None:
            continue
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


def collect_log(loop: ClosedLoop, context: Context) -> dict[str, np.ndarray]:
    """The loop's loggers in ``context`` as ``LOG_KEYS`` -> arrays (rows are
    ticks); the loop must log ``logged_signals`` of its variant."""

    def data(name):
        return loop.loggers[name].FindLog(context).data().T

    t = loop.loggers[STATE].FindLog(context).sample_times()
    n = loop.robot.num_joints
    x = data(STATE)
    q, v = x[:, :n], x[:, n:]
    # Task pose from the logged q, with a context of the simulated plant (a
    # diverged run's non-finite rows stay NaN).
    plant_context = loop.plant.CreateDefaultContext()
    trajectory = loop.trajectory_of(context)
    task_poses, desired_poses = [], []
    e = np.full((len(t), 6), np.nan)
    for i, (ti, qi) in enumerate(zip(t, q, strict=True)):
        X_d = trajectory.evaluate(ti)[0]
        desired_poses.append(X_d)
        if not np.all(np.isfinite(qi)):
            task_poses.append(None)
            continue
        loop.plant.SetPositions(plant_context, loop.robot.model_instance, qi)
        X = loop.robot.task_frame.CalcPoseInWorld(plant_context)
        task_poses.append(X)
        e[i] = pose_error(X, X_d)
    types = data("singular_types")
    zeros = np.zeros(len(t))
    if "type1_active" in loop.loggers:
        # A strategy is active where it has a part in some direction's command.
        type1 = np.any(data("type1_active") > 0.0, axis=1)
        type2 = np.any(data("type2_active") > 0.0, axis=1)
    else:
        type1, type2 = zeros > 0, zeros > 0
    exit_count = data("exit_count")[:, 0]
    return {
        "time": t,
        "q": q,
        "v": v,
        "torque": data("actuation"),
        "torque_command": data("torque_command"),
        "osc_torque": data("osc_torque"),
        "torque_saturated": data("torque_saturated")[:, 0],
        "rate_limited": data("rate_limited"),
        "joint_limit_active": data("joint_limit_active"),
        "position_limit_active": data("position_limit_active"),
        "rate_limit_active": data("rate_limit_active"),
        "task_pose": _pose_rows(task_poses),
        "desired_pose": _pose_rows(desired_poses),
        "singular_values": data("singular_values"),
        "lambda_per_direction": data("lambda_per_direction"),
        "singular_types": types,
        "in_neighbourhood": data("in_neighbourhood")[:, 0],
        "type1_active": type1,
        "type2_active": type2,
        "exit_count": exit_count,
        "exit_mode": (exit_count > 0).astype(float),
        "task_command": data("task_command"),
        "position_error": np.linalg.norm(e[:, :3], axis=1),
        "orientation_error": np.linalg.norm(e[:, 3:], axis=1),
        "position_error_nonsingular": _nonsingular_position_error(
            e, data("singular_directions"), types
        ),
    }
