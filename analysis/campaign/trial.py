"""One trial of the campaign: trial ``index`` of campaign ``seed`` run with
one controller variant, simulated on a closed loop built once per process
(and thread: the Python systems keep scratch plant contexts) and variant,
with a fresh context per trial whose trajectory is set as a parameter
(``ClosedLoop.set_trajectory``); measured with ``analysis.metrics``. The
sampled task depends on (seed, index) only, never on the variant."""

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
from singularity_osc.analysis.metrics import (
    REACH_ORIENTATION_TOLERANCE,
    REACH_POSITION_TOLERANCE,
    summarize_log,
)
from singularity_osc.analysis.outputs import json_ready
from singularity_osc.analysis.run import check_duration, collect_log, logged_signals
from singularity_osc.core.osc import VARIANTS
from singularity_osc.core.task_control import pose_error
from singularity_osc.diagrams.closed_loop import ClosedLoop, MakeClosedLoop
from singularity_osc.diagrams.scenarios import Scenario, check_variant
from singularity_osc.models import get_robot_spec

# Per-trial keys that depend on the machine, not on (robot, seed, index,
# duration, variant): everything else of a trial dict is reproducible.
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
    "command_steps_over_limit",
    "command_over_limit_ticks",
    "max_command_step",
    "max_command_step_joint",
    "max_command_step_time",
    "max_command_step_event",
    "command_step_p999_max",
    "law_step_p999_max",
    "rate_limited_ticks",
    "rate_bound_ticks",
    "law_over_limit_ticks",
    "max_velocity_ratio",
    "velocity_limit_ticks",
    "max_joint_limit_excess",
    "joint_limit_violation",
    "joints_at_limit",
    "at_limit_ticks",
    "activation_zone_ticks",
    "settle_time",
    "position_error_nonsingular_rms_inside",
    "position_error_nonsingular_rms_exit",
)
# The variant whose trials run the classifier's sign-flip check: the check
# is of the classifier, not of the variant, so it runs once per trial index.
SIGN_FLIP_VARIANT = "paper"


def check_variants(variants) -> tuple[str, ...]:
    """``variants`` (names of ``core.osc.VARIANTS``, at least one, each
    once) in ``VARIANTS`` order, else a ValueError that names the problem."""
    if isinstance(variants, str):
        raise ValueError(
            f"variants must be a sequence of controller names, got the string "
            f"{variants!r}"
        )
    variants = tuple(variants)
    if not variants:
        raise ValueError("variants must name at least one controller")
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(
                f"unknown controller {v!r}; choose from {', '.join(VARIANTS)}"
            )
        if variants.count(v) > 1:
            raise ValueError(f"controller {v!r} is given more than once")
    return tuple(v for v in VARIANTS if v in variants)


@dataclasses.dataclass
class _CachedLoop:
    loop: ClosedLoop
    build_time: float  # [s]


def _loop(robot: str, variant: str) -> tuple[_CachedLoop, bool]:
    """This process's closed loop of ``robot`` with controller ``variant``
    (the library defaults) and whether it was built now."""
    cache = process_cache()
    key = ("loop", robot, variant)
    built = key not in cache
    if built:
        t0 = time.perf_counter()
        scenario = Scenario(
            name=f"{robot}_campaign",
            robot=robot,
            q0=list(get_robot_spec(robot).nominal_q),
        )
        loop = MakeClosedLoop(scenario, variant=variant, log=logged_signals(variant))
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
    robot: str,
    seed: int,
    index: int,
    duration: float = DEFAULT_DURATION,
    variant: str = "paper",
) -> TrialRun:
    """Simulates trial ``index`` of campaign ``seed`` with controller
    ``variant`` from rest at its q0 for ``duration`` [s]. An exception of the
    simulation (a diverged run) is caught: the logs up to it are returned
    with ``error``."""
    check_duration(duration)
    check_variant(variant)
    spec = sample_trial(robot, seed, index)
    cached, built = _loop(robot, variant)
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
    robot: str,
    seed: int,
    index: int,
    duration: float = DEFAULT_DURATION,
    variant: str = "paper",
) -> dict:
    """Simulates trial ``index`` of campaign ``seed`` for ``duration`` [s]
    with controller ``variant`` (``core.osc.VARIANTS``); the task (start,
    goal) is that of (seed, index), the same for every variant.

    Returns a dict of plain Python values (JSON- and pickle-ready: NaN and
    infinities are None, as the journal stores them):

    - ``robot``, ``controller`` (the variant), ``seed``, ``index``,
      ``duration``;
    - ``start_family`` (None: uniform), ``start_singular``,
      ``goal_reachable``, ``q0`` [rad], ``goal_position`` [m],
      ``goal_quaternion_wxyz``;
    - ``error``: the message of an exception the simulation raised, else
      None (the logs up to it are evaluated);
    - ``ticks``: logged rows (one per 1 ms tick, t = 0 included);
    - ``any_nan``: a non-finite q, v or applied torque at a logged tick, or
      an exception;
    - the metrics of ``analysis.metrics.summarize_log`` named in
      ``_METRICS`` (their definitions are there; ``max_command_step*`` and
      ``command_*`` are of the command before the rate limiter,
      ``max_torque_step*`` of the applied torque);
    - ``saturated_tick_fraction``: its ``ticks_at_torque_limit_fraction``;
      ``velocity_limit_exceeded``: its ``joint_velocity_limit_exceeded``;
    - ``final_position_error`` [m], ``final_orientation_error`` [rad]: of
      the task pose at the last logged q from the goal pose
      (``core.task_control.pose_error``; None when that q is not finite);
      ``goal_reached``: both within ``REACH_POSITION_TOLERANCE`` and
      ``REACH_ORIENTATION_TOLERANCE`` (1 mm, 0.01 rad) and no NaN;
    - ``sign_flip_checks``, ``verdict_changes``: see
      ``sign_flips.sign_flip_check`` (at the states of
      ``sign_flips.check_ticks``); run in the ``SIGN_FLIP_VARIANT``
      (``paper``) trial only, 0 and 0 in the others (the check is of the
      classifier, once per trial index);
    - ``wall_time_s`` (the whole call), ``build_time_s`` (building the
      closed loop, 0 when cached): the only machine-dependent keys.
    """
    t_start = time.perf_counter()
    run = simulate_trial(robot, seed, index, duration, variant)
    spec, log = run.spec, run.log
    model = robot_model(robot)
    q, v = log["q"], log["v"]
    params = run.loop.scenario.controller_params
    metrics = summarize_log(
        log,
        run.loop.robot,
        params.control_period,
        activation_zone=params.joint_limits.activation_zone,
    )

    e = np.full(6, np.nan)
    if len(q) and np.all(np.isfinite(q[-1])):
        e = pose_error(task_pose(model, q[-1]), spec.X_goal)
    checks, changes = 0, 0
    if variant == SIGN_FLIP_VARIANT:
        flip_rng = generators(seed, index)[1]
        ok = np.all(np.isfinite(np.hstack([q, v])), axis=1)
        ticks = [k for k in check_ticks(log["in_neighbourhood"]) if ok[k]]
        checks, changes = sign_flip_check(
            model,
            q,
            v,
            ticks,
            params.classifier,
            flip_rng,
        )
    any_nan = metrics["any_nan"] or run.error is not None
    position_error = float(np.linalg.norm(e[:3]))
    orientation_error = float(np.linalg.norm(e[3:]))
    trial = {
        "robot": robot,
        "controller": variant,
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
        "any_nan": any_nan,
        **{key: metrics[key] for key in _METRICS},
        "saturated_tick_fraction": metrics["ticks_at_torque_limit_fraction"],
        "velocity_limit_exceeded": metrics["joint_velocity_limit_exceeded"],
        "final_position_error": position_error,
        "final_orientation_error": orientation_error,
        "goal_reached": bool(
            not any_nan
            and position_error <= REACH_POSITION_TOLERANCE
            and orientation_error <= REACH_ORIENTATION_TOLERANCE
        ),
        "sign_flip_checks": checks,
        "verdict_changes": changes,
        "wall_time_s": time.perf_counter() - t_start,
        "build_time_s": run.build_time,
    }
    return json_ready(trial)
