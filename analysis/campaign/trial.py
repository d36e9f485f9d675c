"""One trial of the campaign: simulated on a closed loop built once per
process (and thread: the Python systems keep scratch plant contexts), with
a fresh context per trial whose trajectory is set as a parameter
(``ClosedLoop.set_trajectory``); measured with ``analysis.metrics``."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from singularity_osc.analysis.campaign.sampling import (
    DEFAULT_DURATION,
    generators,
    process_cache,
    robot_model,
    sample_trial,
    task_pose,
    trial_trajectory,
)
from singularity_osc.analysis.campaign.sign_flips import check_ticks, sign_flip_check
from singularity_osc.analysis.metrics import summarize_log
from singularity_osc.analysis.run import check_duration, collect_log, logged_signals
from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.task_control import pose_error
from singularity_osc.diagrams.closed_loop import ClosedLoop, MakeClosedLoop
from singularity_osc.diagrams.scenarios import Scenario
from singularity_osc.models import get_robot_spec

# Per-trial keys that depend on the machine, not on (robot, seed, index,
# duration): everything else of a trial dict is reproducible.
TIMING_KEYS = ("wall_time_s", "build_time_s")
# The metrics of ``summarize_log`` that a trial dict carries as they are.
_METRICS = (
    "crossed_neighbourhood",
    "time_in_neighbourhood",
    "singular_types_seen",
    "max_torque_excess",
    "torque_limit_violation",
    "max_torque_step",
    "max_torque_step_joint",
    "max_torque_step_time",
    "max_torque_step_event",
    "max_command_step",
    "max_joint_limit_excess",
    "joint_limit_violation",
    "joints_at_limit",
)


@dataclasses.dataclass
class _CachedLoop:
    loop: ClosedLoop
    build_time: float  # [s]


def _loop(robot: str) -> tuple[_CachedLoop, bool]:
    """This process's closed loop of ``robot`` (the ``paper`` controller
    with the library defaults) and whether it was built now."""
    cache = process_cache()
    key = ("loop", robot)
    built = key not in cache
    if built:
        t0 = time.perf_counter()
        scenario = Scenario(
            name=f"{robot}_campaign",
            robot=robot,
            q0=list(get_robot_spec(robot).nominal_q),
        )
        loop = MakeClosedLoop(scenario, variant="paper", log=logged_signals("paper"))
        cache[key] = _CachedLoop(loop, time.perf_counter() - t0)
    return cache[key], built


@dataclasses.dataclass(eq=False)
class TrialRun:
    """What ``simulate_trial`` returns: the trial, its log
    (``analysis.run.LOG_KEYS``; up to a failure), the loop, the message of
    an exception the simulation raised (or None) and the build time [s] (0
    when the loop was cached)."""

    spec: object
    loop: ClosedLoop
    log: dict
    error: str | None
    build_time: float


def simulate_trial(
    robot: str, seed: int, index: int, duration: float = DEFAULT_DURATION
) -> TrialRun:
    """Simulates trial ``index`` of campaign ``seed`` from rest at its q0 for
    ``duration`` [s]. An exception of the simulation (a diverged run) is
    caught: the logs up to it are returned with ``error``."""
    check_duration(duration)
    spec = sample_trial(robot, seed, index)
    cached, built = _loop(robot)
    loop = cached.loop
    context = loop.diagram.CreateDefaultContext()
    loop.set_trajectory(context, trial_trajectory(spec, duration))
    plant_context = loop.plant_context(context)
    loop.plant.SetPositions(plant_context, loop.robot.model_instance, spec.q0)
    loop.plant.SetVelocities(
        plant_context, loop.robot.model_instance, np.zeros(len(spec.q0))
    )
    simulator = Simulator(loop.diagram, context)
    error = None
    try:
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    except Exception as e:  # a diverged run: keep its logs up to the failure
        error = f"{type(e).__name__}: {e}".splitlines()[0]
    log = collect_log(loop, simulator.get_context())
    return TrialRun(spec, loop, log, error, cached.build_time if built else 0.0)


def run_trial(
    robot: str, seed: int, index: int, duration: float = DEFAULT_DURATION
) -> dict:
    """Simulates trial ``index`` of campaign ``seed`` for ``duration`` [s].

    Returns a dict of plain Python values (JSON- and pickle-ready):

    - ``robot``, ``seed``, ``index``, ``duration``;
    - ``start_family`` (None: uniform), ``start_singular``,
      ``goal_reachable``, ``q0`` [rad], ``goal_position`` [m],
      ``goal_quaternion_wxyz``;
    - ``error``: the message of an exception the simulation raised, else
      None (the logs up to it are evaluated);
    - ``ticks``: logged rows (one per 1 ms tick, t = 0 included);
    - ``any_nan``: a non-finite q, v or applied torque at a logged tick, or
      an exception;
    - the metrics of ``analysis.metrics.summarize_log`` named in
      ``_METRICS`` (their definitions are there);
    - ``saturated_tick_fraction``: its ``ticks_at_torque_limit_fraction``;
      ``velocity_limit_exceeded``: its ``joint_velocity_limit_exceeded``;
    - ``final_position_error`` [m], ``final_orientation_error`` [rad]: of
      the task pose at the last logged q from the goal pose
      (``core.task_control.pose_error``);
    - ``sign_flip_checks``, ``verdict_changes``: see
      ``sign_flips.sign_flip_check`` (at the states of
      ``sign_flips.check_ticks``);
    - ``wall_time_s`` (the whole call), ``build_time_s`` (building the
      closed loop, 0 when cached): the only machine-dependent keys.
    """
    t_start = time.perf_counter()
    run = simulate_trial(robot, seed, index, duration)
    spec, log = run.spec, run.log
    model = robot_model(robot)
    q, v = log["q"], log["v"]
    metrics = summarize_log(
        log, run.loop.robot, run.loop.scenario.controller_params.control_period
    )

    e = np.full(6, np.nan)
    if len(q) and np.all(np.isfinite(q[-1])):
        e = pose_error(task_pose(model, q[-1]), spec.X_goal)
    flip_rng = generators(seed, index)[1]
    ok = np.all(np.isfinite(np.hstack([q, v])), axis=1)
    ticks = [k for k in check_ticks(log["in_neighbourhood"]) if ok[k]]
    checks, changes = sign_flip_check(model, q, v, ticks, ClassifierParams(), flip_rng)
    return {
        "robot": robot,
        "seed": int(seed),
        "index": int(index),
        "duration": float(duration),
        "start_family": spec.start_family,
        "start_singular": spec.start_singular,
        "goal_reachable": spec.goal_reachable,
        "q0": spec.q0.tolist(),
        "goal_position": spec.X_goal.translation().tolist(),
        "goal_quaternion_wxyz": spec.X_goal.rotation().ToQuaternion().wxyz().tolist(),
        "error": run.error,
        "ticks": len(q),
        "any_nan": metrics["any_nan"] or run.error is not None,
        **{key: metrics[key] for key in _METRICS},
        "saturated_tick_fraction": metrics["ticks_at_torque_limit_fraction"],
        "velocity_limit_exceeded": metrics["joint_velocity_limit_exceeded"],
        "final_position_error": float(np.linalg.norm(e[:3])),
        "final_orientation_error": float(np.linalg.norm(e[3:])),
        "sign_flip_checks": checks,
        "verdict_changes": changes,
        "wall_time_s": time.perf_counter() - t_start,
        "build_time_s": run.build_time,
    }
