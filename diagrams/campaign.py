"""A randomised campaign of short closed-loop runs through singular neighbourhoods.

Each trial starts the ``paper`` controller at rest at a random posture and
asks for a random goal pose: a minimum-jerk ``Move`` of ``MOVE_TIME`` (1 s),
then a ``Hold`` (0.5 s at the default ``DEFAULT_DURATION`` of 1.5 s; for a
shorter ``duration`` the move takes 2/3 of it and the hold the rest). The
trials are drawn so that a large share crosses a singular neighbourhood;
``aggregate`` turns the per-trial dicts into the campaign's table.

Sampling (``sample_trial``), reproducible from ``(seed, index)`` alone, so
any worker can compute trial ``index``: the trial's seed sequence is
``numpy.random.SeedSequence(seed, spawn_key=(index,))`` (the ``index``-th
child of ``SeedSequence(seed).spawn``); of its two children, the first seeds
the ``numpy.random.default_rng`` that draws the trial (in the order below),
the second the one that draws the SVD sign flips of the classifier check.

- Start: with probability ``P_SINGULAR_START`` (0.3) an exactly singular
  posture of one of the robot's singular families (``SINGULAR_FAMILIES``,
  chosen uniformly), the family's fixed joints at their closed-form values
  (``models.panda``, ``models.puma560``) and its free joints uniform inside
  the limits shrunk by ``LIMIT_MARGIN`` (0.1 rad); else every joint uniform
  inside the shrunk limits.
- Goal: with probability ``P_UNREACHABLE_GOAL`` (0.4) unreachable: the
  position ``S + r d`` with ``d`` uniform on the unit sphere and ``r``
  uniform in ``UNREACHABLE_FACTOR`` (1.3-2) times ``reach_bound``, an upper
  bound of the distance of the task point from the shoulder point ``S`` (on
  joint axis 1) at every posture, so that the goal is unreachable by
  construction; the orientation is the start's. Else reachable: the task
  pose at ``q_goal = clip(q0 + delta, shrunk limits)``, ``delta`` uniform in
  ``+-GOAL_OFFSET`` (0.6 rad) per joint, so it is reachable by construction.

Running: ``run_trial(robot, seed, index, duration)`` is a top-level
(picklable) function that builds the closed loop on first use in each
process (and thread: the Python systems keep scratch plant contexts) and
then only makes a fresh context per trial; the trajectory is an abstract
parameter of the context (``TaskTrajectorySource.set_trajectory``). ``run_local``
runs the trials in a ``ProcessPoolExecutor`` (spawned workers), and
``run_dask`` sends the same calls to a Dask cluster (``dask.distributed`` is
an optional extra, imported only there). A trial's dict is the same, bit for
bit, whichever runner computed it, except ``TIMING_KEYS`` -- provided every
process runs numpy with one BLAS thread (``OMP_NUM_THREADS=1``: the CLI,
``run_local``'s workers and Dask's nannies set it); with OpenBLAS threads
the last digits differ (and the controller runs several times slower).

Measured (2 shared cores): building the closed loop takes 0.2-0.26 s, a
1.5 s trial 1.6-2.5 s of CPU, so the per-process cache saves ~5-10 % of a
default trial and ~35 % of a 0.3 s one.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import itertools
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
)
from pydrake.systems.primitives import LogVectorOutput

from singularity_osc.core.classification import ClassifierParams, classify
from singularity_osc.core.inertia import lambda_per_direction
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.task_control import pose_error
from singularity_osc.core.trajectories import Hold, Move, TaskTrajectory
from singularity_osc.diagrams.controller import MakeController
from singularity_osc.diagrams.progress import ProgressBar
from singularity_osc.diagrams.simulation import (
    JOINT_LIMIT_BAND,
    JOINT_LIMIT_TOLERANCE,
    TIME_STEP,
    check_duration,
)
from singularity_osc.models import add_robot, get_robot_spec, make_robot_plant
from singularity_osc.models.panda import Q4_OUTSTRETCHED, axes137_q4_q6
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK, shoulder_lock_q3
from singularity_osc.systems.task_trajectory import TaskTrajectorySource

DEFAULT_DURATION = 1.5  # [s] simulated per trial
MOVE_TIME = 1.0  # [s] minimum-jerk move to the goal (at most 2/3 of a run)
P_SINGULAR_START = 0.3
P_UNREACHABLE_GOAL = 0.4
LIMIT_MARGIN = 0.1  # [rad] the limits are shrunk by this for sampling
GOAL_OFFSET = 0.6  # [rad] per-joint offset of a reachable goal's posture
UNREACHABLE_FACTOR = (1.3, 2.0)  # goal distance over the reach bound
# [N m] |tau| above the effort limit by more than this is a violation; the
# controller clips to the limit exactly, so only round-off may remain.
TORQUE_LIMIT_TOLERANCE = 1e-9
# Classifier check: every FLIP_STRIDE-th logged state, plus FLIP_NEIGHBOURHOOD
# states spread over the ticks in the neighbourhood, FLIPS_PER_STATE random
# sign flips (and permutations of equal singular values) each.
FLIP_STRIDE = 50
FLIP_NEIGHBOURHOOD = 10
FLIPS_PER_STATE = 2
# Singular values closer than this (relative to sigma_1) count as equal and
# may be permuted; a sigma this small also pairs with ker J (n > 6).
EQUAL_SIGMA_TOLERANCE = 1e-12
# Per-trial keys that depend on the machine, not on (robot, seed, index,
# duration): everything else of a trial dict is reproducible.
TIMING_KEYS = ("wall_time_s", "build_time_s")
# The keys ``aggregate`` always returns (``--json`` prints them).
SUMMARY_KEYS = (
    "robot",
    "trials",
    "crossed_neighbourhood",
    "nan_runs",
    "torque_limit_violations",
    "joint_limit_violations",
    "worst_torque_step",
    "worst_final_error_reachable",
    "verdict_changes_under_sign_flip",
)

DASK_INSTALL_HINT = "pip install 'singularity-osc[dask]'"


class CampaignError(Exception):
    """A user-facing error of a campaign (missing extra, no scheduler, ...)."""


# --- singular families ------------------------------------------------------------


def _panda_outstretched(q: np.ndarray, rng: np.random.Generator, info) -> None:
    q[3] = Q4_OUTSTRETCHED
    q[4] = 0.0


def _panda_axes137(q: np.ndarray, rng: np.random.Generator, info) -> None:
    q[1] = 0.0
    q[4] = 0.0
    q[3], q[5] = axes137_q4_q6()


def _puma_elbow_lock(q: np.ndarray, rng: np.random.Generator, info) -> None:
    q[2] = Q3_ELBOW_LOCK


def _puma_wrist_lock(q: np.ndarray, rng: np.random.Generator, info) -> None:
    q[4] = 0.0


def _puma_shoulder_lock(q: np.ndarray, rng: np.random.Generator, info) -> None:
    # A branch of q3(q2) inside the q3 limits; the caller checks the limits
    # and redraws the free joints (q2 among them) if neither branch is.
    first = 1 if rng.random() < 0.5 else -1
    lo, hi = info.q_lower[2], info.q_upper[2]
    for branch in (first, -first):
        q3 = shoulder_lock_q3(float(q[1]), branch)
        if lo <= q3 <= hi:
            q[2] = q3
            return
    q[2] = shoulder_lock_q3(float(q[1]), first)


def _puma_double(q: np.ndarray, rng: np.random.Generator, info) -> None:
    q[2] = Q3_ELBOW_LOCK
    q[3] = 0.0
    q[4] = 0.0


# Robot -> family name -> f(q, rng, info) setting the family's fixed joints
# of q in place (the others are already drawn).
SINGULAR_FAMILIES: dict[str, dict[str, Callable]] = {
    "panda": {
        "outstretched": _panda_outstretched,  # Type 1: q4 outstretched, q5 = 0
        "axes137": _panda_axes137,  # Type 2: axes 1, 3, 7 collinear
    },
    "puma560": {
        "elbow_lock": _puma_elbow_lock,  # q3 = Q3_ELBOW_LOCK
        "wrist_lock": _puma_wrist_lock,  # q5 = 0
        "shoulder_lock": _puma_shoulder_lock,  # q3 = shoulder_lock_q3(q2)
        "double": _puma_double,  # elbow and wrist lock with q4 = 0
    },
}


# --- per-process models -------------------------------------------------------------


_local = threading.local()


@dataclasses.dataclass
class _Model:
    """The controller's model of a robot, for kinematics outside the loop."""

    plant: object
    info: object
    context: Context
    shoulder: np.ndarray  # S, a point of joint axis 1 [m]
    reach: float  # upper bound of |p_WT - S| over all postures [m]


@dataclasses.dataclass
class _Loop:
    """The closed loop of one robot, built once per process and thread."""

    diagram: object
    plant: object
    info: object
    source: TaskTrajectorySource
    loggers: dict
    exit_state_size: int
    build_time: float  # [s]


def _cache() -> dict:
    if not hasattr(_local, "cache"):
        _local.cache = {}
    return _local.cache


def reach_bound(plant, info, context: Context) -> tuple[np.ndarray, float]:
    """A point S on joint axis 1 and an upper bound of ``|p_WT - S|``.

    The origin P_k of revolute joint k is fixed on the bodies on both sides
    of it, so ``|P_k P_(k+1)|`` (k >= 2) and ``|P_n T|`` do not depend on the
    posture; P_2 turns about axis 1, so ``|S P_2|`` with S its projection on
    axis 1 does not either. Their sum bounds the distance of the task point
    from S (triangle inequality).
    """
    plant.SetPositions(context, np.zeros(info.num_joints))
    X1 = info.joints[0].frame_on_child().CalcPoseInWorld(context)
    axis = X1.rotation() @ info.joints[0].revolute_axis()
    points = [
        j.frame_on_child().CalcPoseInWorld(context).translation()
        for j in info.joints[1:]
    ]
    points.append(info.task_frame.CalcPoseInWorld(context).translation())
    p1 = X1.translation()
    shoulder = p1 + axis * float(axis @ (points[0] - p1))
    reach = float(np.linalg.norm(points[0] - shoulder))
    reach += sum(float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points))
    return shoulder, reach


def _model(robot: str) -> _Model:
    cache = _cache()
    key = ("model", robot)
    if key not in cache:
        plant, info = make_robot_plant(robot)
        context = plant.CreateDefaultContext()
        shoulder, reach = reach_bound(plant, info, context)
        cache[key] = _Model(plant, info, context, shoulder, reach)
    return cache[key]


def _task_pose(model: _Model, q: np.ndarray) -> RigidTransform:
    model.plant.SetPositions(model.context, q)
    return model.info.task_frame.CalcPoseInWorld(model.context)


# --- sampling ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class TrialSpec:
    """One trial, as drawn by ``sample_trial``.

    Attributes:
        robot, seed, index: what it was drawn from.
        q0: [rad] (n) the start posture (at rest).
        start_family: the singular family of q0, or None (uniform start).
        goal_reachable: whether the goal is reachable by construction.
        q_goal: [rad] (n) the posture whose task pose is the goal (reachable
            goals only), else None.
        X_goal: the goal pose of the task frame.
        X0: the task pose at q0.
    """

    robot: str
    seed: int
    index: int
    q0: np.ndarray
    start_family: str | None
    goal_reachable: bool
    q_goal: np.ndarray | None
    X_goal: RigidTransform
    X0: RigidTransform

    @property
    def start_singular(self) -> bool:
        return self.start_family is not None


def _generators(seed: int, index: int) -> tuple[np.random.Generator, ...]:
    ss = np.random.SeedSequence(seed, spawn_key=(index,))
    return tuple(np.random.default_rng(s) for s in ss.spawn(2))


def _check_seed_index(seed, index) -> None:
    for name, value in (("seed", seed), ("index", index)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")


def sample_trial(robot: str, seed: int, index: int) -> TrialSpec:
    """Trial ``index`` of the campaign ``seed`` (see the module docstring)."""
    get_robot_spec(robot)  # ValueError for an unknown robot
    _check_seed_index(seed, index)
    model = _model(robot)
    info = model.info
    rng, _ = _generators(seed, index)
    lo = info.q_lower + LIMIT_MARGIN
    hi = info.q_upper - LIMIT_MARGIN
    families = SINGULAR_FAMILIES[robot]

    family = None
    if rng.random() < P_SINGULAR_START:
        family = sorted(families)[int(rng.integers(len(families)))]
    for _ in range(100):
        q0 = rng.uniform(lo, hi)
        if family is not None:
            families[family](q0, rng, info)
        if np.all(q0 >= info.q_lower) and np.all(q0 <= info.q_upper):
            break
    else:  # pragma: no cover - every family has postures inside the limits
        raise RuntimeError(f"no {family} posture of {robot} inside the limits")
    X0 = _task_pose(model, q0)

    if rng.random() < P_UNREACHABLE_GOAL:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        r = rng.uniform(*UNREACHABLE_FACTOR) * model.reach
        X_goal = RigidTransform(X0.rotation(), model.shoulder + r * d)
        q_goal = None
    else:
        q_goal = np.clip(q0 + rng.uniform(-GOAL_OFFSET, GOAL_OFFSET, len(q0)), lo, hi)
        X_goal = _task_pose(model, q_goal)
    return TrialSpec(
        robot=robot,
        seed=int(seed),
        index=int(index),
        q0=q0,
        start_family=family,
        goal_reachable=q_goal is not None,
        q_goal=q_goal,
        X_goal=X_goal,
        X0=X0,
    )


def trial_trajectory(spec: TrialSpec, duration: float) -> TaskTrajectory:
    """Minimum-jerk move from ``X0`` to ``X_goal`` over ``min(MOVE_TIME, 2/3
    duration)``, then hold for the rest of ``duration``."""
    move = min(MOVE_TIME, 2.0 * duration / 3.0)
    aa = spec.X_goal.rotation().multiply(spec.X0.rotation().inverse()).ToAngleAxis()
    segments = [
        Move(
            move,
            offset=spec.X_goal.translation() - spec.X0.translation(),
            rotation_axis=aa.axis(),
            rotation_angle=aa.angle(),
        )
    ]
    if duration - move > 1e-12:
        segments.append(Hold(duration - move))
    return TaskTrajectory(spec.X0, segments)


# --- the closed loop ----------------------------------------------------------------


_LOGGED = (
    "actuation",
    "unsaturated_actuation",
    "in_neighbourhood",
    "singular_types",
    "exit_state",
)


def _build_loop(robot: str) -> _Loop:
    """Plant (discrete, ``TIME_STEP``), ``paper`` controller, trajectory
    source and loggers (one row per tick), as ``diagrams.simulation``."""
    t0 = time.perf_counter()
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP), builder)
    info = add_robot(plant, robot)
    plant.Finalize()
    controller = builder.AddNamedSystem(
        "controller", MakeController(robot, variant="paper")
    )
    source = builder.AddNamedSystem(
        "task_trajectory", TaskTrajectorySource(TaskTrajectory(RigidTransform()))
    )
    state = plant.get_state_output_port(info.model_instance)
    builder.Connect(state, controller.GetInputPort("estimated_state"))
    builder.Connect(
        controller.GetOutputPort("actuation"),
        plant.get_actuation_input_port(info.model_instance),
    )
    for name in ("desired_pose", "desired_velocity", "desired_acceleration"):
        builder.Connect(source.GetOutputPort(name), controller.GetInputPort(name))
    loggers = {"state": LogVectorOutput(state, builder, TIME_STEP)}
    for name in _LOGGED:
        loggers[name] = LogVectorOutput(
            controller.GetOutputPort(name), builder, TIME_STEP
        )
    diagram = builder.Build()
    diagram.set_name(f"{robot}_campaign")
    exit_state_size = controller.GetOutputPort("exit_state").size()
    return _Loop(
        diagram,
        plant,
        info,
        source,
        loggers,
        exit_state_size,
        time.perf_counter() - t0,
    )


def _loop(robot: str) -> tuple[_Loop, bool]:
    """The cached closed loop of ``robot`` and whether it was built now."""
    cache = _cache()
    key = ("loop", robot)
    built = key not in cache
    if built:
        cache[key] = _build_loop(robot)
    return cache[key], built


# --- the classifier check -----------------------------------------------------------


def _verdict(c) -> tuple[int, ...]:
    return tuple(sorted(d.kind for d in c.directions))


def flipped_svd(U, sigma, V, rng: np.random.Generator):
    """Another valid SVD of the same J: random signs of the (u_i, v_i)
    pairs (and of V's null-space columns), and random permutations among
    equal singular values (``EQUAL_SIGMA_TOLERANCE``; a zero sigma_i may
    also trade v_i with a null-space column of V, n > 6)."""
    m = len(sigma)
    n = V.shape[0]
    s = rng.choice([-1.0, 1.0], size=n)
    U = U * s[:m]
    V = V * s
    order = np.arange(m)
    tol = EQUAL_SIGMA_TOLERANCE * max(float(sigma[0]), np.finfo(float).tiny)
    i = 0
    while i < m:
        j = i
        while j + 1 < m and sigma[i] - sigma[j + 1] <= tol:
            j += 1
        order[i : j + 1] = rng.permutation(np.arange(i, j + 1))
        i = j + 1
    U, sigma, V6 = U[:, order], sigma[order], V[:, order]
    V = np.column_stack([V6, V[:, m:]])
    zero = np.flatnonzero(sigma <= tol)
    if n > m and len(zero):
        cols = np.concatenate([zero, np.arange(m, n)])
        V[:, cols] = V[:, rng.permutation(cols)]
    return U, sigma, V


def sign_flip_check(
    model: _Model,
    q: np.ndarray,
    v: np.ndarray,
    ticks: Iterable[int],
    params: ClassifierParams,
    rng: np.random.Generator,
) -> tuple[int, int]:
    """(checks, verdict changes): at each tick, ``classify`` (no previous
    tick) on the RobotQuantities of the logged state, against
    ``FLIPS_PER_STATE`` classifications of flipped SVDs (``flipped_svd``);
    a change is a check whose multiset of types differs (or that raised
    where the unflipped one did not). ``lambda_dir`` is recomputed from the
    flipped SVD; J, H and ``Lambda_inv`` are the same."""
    checks = changes = 0
    n = model.info.num_joints
    for k in ticks:
        model.plant.SetPositionsAndVelocities(
            model.context, np.concatenate([q[k], v[k]])
        )
        rq = compute_robot_quantities(model.plant, model.context, model.info.task_frame)
        common = dict(J=rq.J, H=rq.H, Lambda_inv=rq.Lambda_inv, params=params)
        try:
            base = _verdict(
                classify(
                    U=rq.U, sigma=rq.sigma, V=rq.V, lambda_dir=rq.lambda_dir, **common
                )
            )
        except Exception:  # the controller would have failed here: no verdict
            continue
        for _ in range(FLIPS_PER_STATE):
            U, sigma, V = flipped_svd(rq.U, rq.sigma, rq.V, rng)
            assert V.shape == (n, n)
            lam = lambda_per_direction(sigma, V, rq.A_inv)
            try:
                verdict = _verdict(
                    classify(U=U, sigma=sigma, V=V, lambda_dir=lam, **common)
                )
            except Exception:
                verdict = None  # failing on a valid SVD is a change too
            checks += 1
            changes += verdict != base
    return checks, changes


def _check_ticks(in_neighbourhood: np.ndarray) -> list[int]:
    ticks = set(range(0, len(in_neighbourhood), FLIP_STRIDE))
    inside = np.flatnonzero(in_neighbourhood > 0.5)
    if len(inside):
        pick = np.linspace(0, len(inside) - 1, min(FLIP_NEIGHBOURHOOD, len(inside)))
        ticks |= {int(inside[round(i)]) for i in pick}
    return sorted(ticks)


# --- one trial ---------------------------------------------------------------------


def _finite_max(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else 0.0


@dataclasses.dataclass(eq=False)
class TrialLog:
    """What ``simulate_trial`` logged, one row per 1 ms tick (t = 0 first).

    Attributes:
        spec: the trial.
        info: the simulated robot.
        time: [s]; q [rad], v [rad/s] (rows x n) the plant's state.
        tau: [N m] the applied torque (the controller's ``actuation``).
        tau_unsaturated: [N m] the controller's torque before clipping.
        in_neighbourhood: 1.0 inside the singular neighbourhood.
        singular_types: per slot 0, 1 (Type 1) or 2 (Type 2) (rows x 6).
        exit_mode: the exit transition's mode (``exit_state[0]``).
        error: the message of an exception the simulation raised, or None.
        build_time: [s] building the closed loop (0 when it was cached).
    """

    spec: TrialSpec
    info: object
    time: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    tau_unsaturated: np.ndarray
    in_neighbourhood: np.ndarray
    singular_types: np.ndarray
    exit_mode: np.ndarray
    error: str | None
    build_time: float


def simulate_trial(
    robot: str, seed: int, index: int, duration: float = DEFAULT_DURATION
) -> TrialLog:
    """Simulates trial ``index`` of campaign ``seed`` from rest at its q0 for
    ``duration`` [s] on this thread's cached closed loop (a fresh context
    per call) and returns the logs. An exception of the simulation (a
    diverged run) is caught: the logs up to it are returned with ``error``.
    """
    check_duration(duration)
    spec = sample_trial(robot, seed, index)
    loop, built = _loop(robot)
    info = loop.info
    n = info.num_joints
    context = loop.diagram.CreateDefaultContext()
    loop.source.set_trajectory(
        loop.source.GetMyMutableContextFromRoot(context),
        trial_trajectory(spec, duration),
    )
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    loop.plant.SetPositions(plant_context, info.model_instance, spec.q0)
    loop.plant.SetVelocities(plant_context, info.model_instance, np.zeros(n))
    simulator = Simulator(loop.diagram, context)
    error = None
    try:
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    except Exception as e:  # a diverged run: keep its logs up to the failure
        error = f"{type(e).__name__}: {e}".splitlines()[0]

    def data(name, width):
        log = loop.loggers[name].FindLog(simulator.get_context())
        return log.data().T.reshape(-1, width)

    x = data("state", 2 * n)
    state_log = loop.loggers["state"].FindLog(simulator.get_context())
    return TrialLog(
        spec=spec,
        info=info,
        time=state_log.sample_times().copy(),
        q=x[:, :n],
        v=x[:, n:],
        tau=data("actuation", n),
        tau_unsaturated=data("unsaturated_actuation", n),
        in_neighbourhood=data("in_neighbourhood", 1)[:, 0],
        singular_types=data("singular_types", 6),
        exit_mode=data("exit_state", loop.exit_state_size)[:, 0],
        error=error,
        build_time=loop.build_time if built else 0.0,
    )


def _step_event(k: int, log: TrialLog, saturated: np.ndarray) -> str:
    """What happened between ticks k and k + 1: ``"entry"`` / ``"exit"``
    (``in_neighbourhood`` 0 -> 1 / 1 -> 0), ``"types"`` (the multiset of
    singular types changed), ``"saturated"`` (a joint clipped at either
    tick), else ``""`` (in that order of precedence)."""
    a, b = log.in_neighbourhood[k] > 0.5, log.in_neighbourhood[k + 1] > 0.5
    if b and not a:
        return "entry"
    if a and not b:
        return "exit"
    types = log.singular_types
    if sorted(types[k][types[k] > 0]) != sorted(types[k + 1][types[k + 1] > 0]):
        return "types"
    if saturated[k] or saturated[k + 1]:
        return "saturated"
    return ""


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
    - ``crossed_neighbourhood``: the controller's ``in_neighbourhood`` was 1
      at a tick; ``time_in_neighbourhood`` [s] (ticks x 1 ms);
      ``singular_types_seen``: the types (1, 2) of its ``singular_types``;
    - ``max_torque_excess`` [N m]: max over ticks and joints of
      ``|tau| - limit`` of the applied torque (the controller's
      ``actuation``, what the plant receives); ``torque_limit_violation``:
      it exceeds ``TORQUE_LIMIT_TOLERANCE``; ``saturated_tick_fraction``:
      ticks with a joint at its limit (within the tolerance);
    - ``max_joint_limit_excess`` [rad]: max over ticks and joints of the
      distance of q outside its limits; ``joint_limit_violation``: it
      exceeds ``JOINT_LIMIT_TOLERANCE`` (1e-6 rad);
    - ``max_torque_step`` [N m]: max over ticks and joints of
      ``|tau(k+1) - tau(k)|`` (finite values only), at joint
      ``max_torque_step_joint`` (1-based) and time
      ``max_torque_step_time`` [s] (of tick k + 1);
    - ``max_torque_step_event``: what happened at that step
      (``_step_event``: ``"entry"``, ``"exit"``, ``"types"``,
      ``"saturated"`` or ``""``); ``max_unsaturated_torque_step`` [N m]:
      the max over the steps with no joint clipped at either tick;
    - ``joints_at_limit``: joints (1-based) within ``JOINT_LIMIT_BAND``
      (1e-3 rad) of a position limit at some tick;
      ``velocity_limit_exceeded``: some ``|v_j|`` above the model's velocity
      limit (not enforced by the plant; informative);
    - ``final_position_error`` [m], ``final_orientation_error`` [rad]: of
      the task pose at the last logged q from the goal pose
      (``core.task_control.pose_error``);
    - ``sign_flip_checks``, ``verdict_changes``: see ``sign_flip_check``
      (states of ``_check_ticks``: every ``FLIP_STRIDE``-th tick and
      ``FLIP_NEIGHBOURHOOD`` spread over the neighbourhood);
    - ``wall_time_s`` (the whole call), ``build_time_s`` (building the
      closed loop, 0 when cached): the only machine-dependent keys.
    """
    t_start = time.perf_counter()
    log = simulate_trial(robot, seed, index, duration)
    spec, info, error = log.spec, log.info, log.error
    n = info.num_joints
    model = _model(robot)
    q, v, tau = log.q, log.v, log.tau
    x = np.hstack([q, v])
    in_nbhd = log.in_neighbourhood
    types = log.singular_types
    finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(tau)))

    limit = info.torque_limit
    torque_excess = _finite_max(np.abs(tau) - limit) if len(tau) else -math.inf
    saturated = np.any(np.abs(tau) >= limit - TORQUE_LIMIT_TOLERANCE, axis=1)
    joint_excess = (
        _finite_max(np.maximum(info.q_lower - q, q - info.q_upper)) if len(q) else 0.0
    )
    steps = np.abs(np.diff(tau, axis=0)) if len(tau) > 1 else np.zeros((1, n))
    steps = np.where(np.isfinite(steps), steps, -1.0)
    step_tick, step_joint = np.unravel_index(int(np.argmax(steps)), steps.shape)
    step = max(0.0, float(steps[step_tick, step_joint]))
    event = _step_event(step_tick, log, saturated) if len(tau) > 1 else ""
    unsaturated = ~(saturated[:-1] | saturated[1:]) if len(tau) > 1 else []
    step_unsaturated = (
        max(0.0, float(np.max(steps[unsaturated]))) if np.any(unsaturated) else 0.0
    )
    margin = np.minimum(q - info.q_lower, info.q_upper - q)
    at_limit = np.flatnonzero(np.any(margin < JOINT_LIMIT_BAND, axis=0))
    speed_excess = _finite_max(np.abs(v) - info.v_limit) if len(v) else -math.inf

    e = np.full(6, math.nan)
    if len(q) and np.all(np.isfinite(q[-1])):
        e = pose_error(_task_pose(model, q[-1]), spec.X_goal)

    flip_rng = _generators(seed, index)[1]
    ok = np.all(np.isfinite(x), axis=1)
    ticks = [k for k in _check_ticks(in_nbhd) if ok[k]]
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
        "error": error,
        "ticks": len(q),
        "any_nan": (not finite) or error is not None,
        "crossed_neighbourhood": bool(np.any(in_nbhd > 0.5)),
        "time_in_neighbourhood": float(np.sum(in_nbhd > 0.5)) * TIME_STEP,
        "singular_types_seen": sorted(
            {int(k) for k in np.unique(types[np.isfinite(types)]) if k > 0}
        ),
        "max_torque_excess": torque_excess,
        "torque_limit_violation": bool(torque_excess > TORQUE_LIMIT_TOLERANCE),
        "saturated_tick_fraction": float(np.mean(saturated)) if len(tau) else 0.0,
        "max_unsaturated_torque_step": step_unsaturated,
        "max_torque_step_event": event,
        "max_joint_limit_excess": joint_excess,
        "joint_limit_violation": bool(joint_excess > JOINT_LIMIT_TOLERANCE),
        "max_torque_step": step,
        "max_torque_step_joint": int(step_joint) + 1,
        "max_torque_step_time": float(step_tick + 1) * TIME_STEP,
        "joints_at_limit": [int(j) + 1 for j in at_limit],
        "velocity_limit_exceeded": bool(speed_excess > 0.0),
        "final_position_error": float(np.linalg.norm(e[:3])),
        "final_orientation_error": float(np.linalg.norm(e[3:])),
        "sign_flip_checks": checks,
        "verdict_changes": changes,
        "wall_time_s": time.perf_counter() - t_start,
        "build_time_s": log.build_time,
    }


# --- aggregation -----------------------------------------------------------------


def _worst(values: Sequence[float]) -> float | None:
    finite = [float(x) for x in values if x is not None and math.isfinite(x)]
    return max(finite) if finite else None


def _argworst(trials: Sequence[dict], key: str) -> int | None:
    """``index`` of the trial with the largest finite ``trial[key]``."""
    best = None
    for t in trials:
        x = t[key]
        if x is not None and math.isfinite(x) and (best is None or x > best[0]):
            best = (x, int(t["index"]))
    return None if best is None else best[1]


def aggregate(robot: str, trials: Sequence[dict], **extra) -> dict:
    """The campaign's table from the per-trial dicts of ``run_trial`` (pure).

    Definitions (counts are numbers of runs):

    - ``trials``: runs; ``starts_singular``, ``unreachable_goals``: runs
      with a singular start / an unreachable goal;
    - ``crossed_neighbourhood``: runs whose ``in_neighbourhood`` was 1 at
      some tick;
    - ``nan_runs``: runs with a non-finite q, v or applied torque, or whose
      simulation raised (``failed_runs``, messages in ``errors``);
    - ``torque_limit_violations``: runs where the applied torque exceeded an
      effort limit by more than ``TORQUE_LIMIT_TOLERANCE`` at some tick
      (saturating at the limit is allowed);
    - ``joint_limit_violations``: runs where q left its position limits by
      more than ``JOINT_LIMIT_TOLERANCE`` at some tick;
    - ``worst_torque_step`` [N m]: max over runs, ticks and joints of
      ``|tau(k+1) - tau(k)|``;
    - ``worst_final_error_reachable`` [m] and
      ``worst_final_orientation_error_reachable`` [rad]: max over the runs
      with a reachable goal (and no NaN) of the final position / orientation
      error (None without such runs);
    - ``verdict_changes_under_sign_flip``: checks (over all runs) whose
      multiset of types changed under an SVD sign flip / permutation of equal
      singular values (should be 0), out of ``sign_flip_checks``;
    - ``runs_at_joint_limit``: runs with a joint within 1e-3 rad of a
      position limit at some tick; ``velocity_limit_exceeded_runs``: runs
      with a joint faster than its (unenforced) velocity limit;
    - ``worst_unsaturated_torque_step`` [N m]: the same over the steps with
      no joint clipped at either tick;
    - ``max_torque_step_events``: event -> runs whose largest torque step
      happened at it (``_step_event``; ``""``: none of them);
    - ``worst_torque_step_trial``, ``worst_final_error_reachable_trial``,
      ``worst_unsaturated_torque_step_trial``: the ``index`` of the trial
      with that worst value;
    - ``simulated_time_s``: the sum of the runs' durations.

    Worst values are over finite values; None when there are none. ``extra``
    (e.g. ``seed``, ``wall_time_s``) is added as is.
    """
    trials = list(trials)
    reachable = [t for t in trials if t["goal_reachable"] and not t["any_nan"]]
    errors = sorted({t["error"] for t in trials if t.get("error") is not None}, key=str)
    summary = {
        "robot": robot,
        "trials": len(trials),
        "crossed_neighbourhood": sum(bool(t["crossed_neighbourhood"]) for t in trials),
        "nan_runs": sum(bool(t["any_nan"]) for t in trials),
        "torque_limit_violations": sum(
            bool(t["torque_limit_violation"]) for t in trials
        ),
        "joint_limit_violations": sum(bool(t["joint_limit_violation"]) for t in trials),
        "worst_torque_step": _worst([t["max_torque_step"] for t in trials]),
        "worst_final_error_reachable": _worst(
            [t["final_position_error"] for t in reachable]
        ),
        "verdict_changes_under_sign_flip": sum(
            int(t["verdict_changes"]) for t in trials
        ),
        "worst_final_orientation_error_reachable": _worst(
            [t["final_orientation_error"] for t in reachable]
        ),
        "sign_flip_checks": sum(int(t["sign_flip_checks"]) for t in trials),
        "starts_singular": sum(bool(t["start_singular"]) for t in trials),
        "unreachable_goals": sum(not t["goal_reachable"] for t in trials),
        "failed_runs": sum(t.get("error") is not None for t in trials),
        "runs_at_joint_limit": sum(bool(t["joints_at_limit"]) for t in trials),
        "velocity_limit_exceeded_runs": sum(
            bool(t["velocity_limit_exceeded"]) for t in trials
        ),
        "worst_torque_step_trial": _argworst(trials, "max_torque_step"),
        "worst_unsaturated_torque_step": _worst(
            [t["max_unsaturated_torque_step"] for t in trials]
        ),
        "worst_unsaturated_torque_step_trial": _argworst(
            trials, "max_unsaturated_torque_step"
        ),
        "max_torque_step_events": {
            event: sum(t["max_torque_step_event"] == event for t in trials)
            for event in ("entry", "exit", "types", "saturated", "")
        },
        "worst_final_error_reachable_trial": _argworst(
            reachable, "final_position_error"
        ),
        "errors": errors,
        "simulated_time_s": float(sum(t["duration"] for t in trials)),
    }
    summary.update(extra)
    return summary


# --- runners -----------------------------------------------------------------------


def _check_campaign(robot: str, trials: int, seed: int, duration: float) -> None:
    get_robot_spec(robot)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
    _check_seed_index(seed, 0)
    check_duration(duration)


def run_local(
    robot: str,
    trials: int,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    workers: int | None = None,
    progress: bool = False,
) -> list[dict]:
    """``run_trial`` for indices ``0 .. trials - 1`` in a
    ``ProcessPoolExecutor(max_workers=workers)`` of spawned processes
    (default ``os.cpu_count()``; ``workers=1`` runs in this process).
    Returns the trial dicts ordered by index.

    The workers are spawned (not forked): a script that calls this needs the
    usual ``if __name__ == "__main__":`` guard.

    Raises:
        CampaignError: a worker process died.
    """
    _check_campaign(robot, trials, seed, duration)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    # Spawned workers inherit the environment: one BLAS thread each (with
    # OpenBLAS threads, the controller's 7 x 7 Cholesky takes ~6 ms instead
    # of ~10 us on a loaded machine). This process's numpy is already loaded.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    bar = ProgressBar(f"campaign {robot}", trials, progress, unit="runs")
    results = []
    try:
        if workers == 1:
            for i in range(trials):
                results.append(run_trial(robot, seed, i, duration))
                bar.update(len(results))
        else:
            with concurrent.futures.ProcessPoolExecutor(
                max_workers=min(workers, trials),
                mp_context=multiprocessing.get_context("spawn"),
            ) as pool:
                futures = [
                    pool.submit(run_trial, robot, seed, i, duration)
                    for i in range(trials)
                ]
                try:
                    for f in concurrent.futures.as_completed(futures):
                        results.append(f.result())
                        bar.update(len(results))
                except concurrent.futures.process.BrokenProcessPool as e:
                    raise CampaignError(
                        f"a worker process died ({e}); a script that runs a "
                        "campaign needs an `if __name__ == '__main__':` guard "
                        "(the workers are spawned)"
                    ) from None
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    finally:
        bar.close()
    return sorted(results, key=lambda r: r["index"])


def _import_dask():
    try:
        from dask import distributed
    except ImportError:
        raise CampaignError(
            f"--dask-scheduler needs dask.distributed; install it with "
            f"{DASK_INSTALL_HINT}"
        ) from None
    return distributed


def _event_loop_running() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


async def _probe(distributed, address: str, timeout: float) -> None:
    """Opens and closes one connection to ``address`` (raises if it fails)."""
    args = distributed.Security().get_connection_args("client")
    comm = await distributed.comm.connect(address, timeout=timeout, **args)
    await comm.close()


def run_dask(
    robot: str,
    trials: int,
    address: str,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    progress: bool = False,
    timeout: float = 10.0,
) -> list[dict]:
    """The ``run_trial`` calls of ``run_local`` on the Dask cluster at
    ``address`` (``dask.distributed.Client(address)``, ``client.map`` and
    ``as_completed``). The workers need this package installed.

    Raises:
        CampaignError: dask.distributed is not installed, the scheduler does
            not answer within ``timeout`` [s], or it has no worker then.
    """
    _check_campaign(robot, trials, seed, duration)
    distributed = _import_dask()
    try:
        # Probed first: a Client whose constructor fails to connect hangs for
        # 2 x timeout in its __del__ and prints a traceback at exit.
        if not _event_loop_running():  # e.g. Jupyter: no asyncio.run there
            asyncio.run(_probe(distributed, address, timeout))
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as e:
        message = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CampaignError(
            f"cannot connect to the Dask scheduler at {address!r} within "
            f"{timeout:g} s: {message}"
        ) from None
    bar = None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception:
            raise CampaignError(
                f"the Dask scheduler at {address!r} has no worker "
                f"(waited {timeout:g} s)"
            ) from None
        bar = ProgressBar(f"campaign {robot} (dask)", trials, progress, unit="runs")
        futures = client.map(
            run_trial,
            [robot] * trials,
            [seed] * trials,
            list(range(trials)),
            [duration] * trials,
            pure=False,
        )
        results = []
        for f in distributed.as_completed(futures, loop=client.loop):
            results.append(f.result())
            bar.update(len(results))
    finally:
        if bar is not None:
            bar.close()
        client.close()
    return sorted(results, key=lambda r: r["index"])


def run_campaign(
    robot: str,
    trials: int,
    *,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    workers: int | None = None,
    dask_scheduler: str | None = None,
    dask_timeout: float = 10.0,
    progress: bool = False,
) -> tuple[dict, list[dict]]:
    """Runs the campaign (locally, or on Dask with ``dask_scheduler``) and
    returns ``(aggregate(...), trial dicts)``; the summary also holds
    ``seed``, ``duration``, ``wall_time_s``, ``runs_per_second`` and
    ``runner``."""
    t0 = time.perf_counter()
    if dask_scheduler is not None:
        results = run_dask(
            robot,
            trials,
            dask_scheduler,
            seed=seed,
            duration=duration,
            progress=progress,
            timeout=dask_timeout,
        )
        runner = f"dask {dask_scheduler}"
    else:
        workers = (os.cpu_count() or 1) if workers is None else workers
        results = run_local(
            robot,
            trials,
            seed=seed,
            duration=duration,
            workers=workers,
            progress=progress,
        )
        runner = f"local, {workers} worker(s)"
    wall = time.perf_counter() - t0
    summary = aggregate(
        robot,
        results,
        seed=seed,
        duration=duration,
        runner=runner,
        wall_time_s=wall,
        runs_per_second=len(results) / wall if wall > 0 else math.inf,
    )
    return summary, results
