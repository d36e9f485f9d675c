"""Sampling the campaign's trials, reproducible from ``(seed, index)`` alone.

Each trial starts the controller (each variant of the campaign in turn, on
the same task) at rest at a random posture and asks for a random goal pose
inside the robot's Cartesian limits (``RobotInfo.task_speed_limit``): a
minimum-jerk ``Move`` of ``MOVE_TIME`` (1 s), longer where the goal is so
far that the move's peak speed would pass the limit (up to about
``MAX_MOVE_TIME``), then a ``Hold`` for the rest of the trial
(``DEFAULT_DURATION``, 4 s: a reachable goal is held for at least 2 s; a
shorter ``duration`` caps the move at 2/3 of it).

Any worker can compute trial ``index``: its seed sequence is
``numpy.random.SeedSequence(seed, spawn_key=(index,))`` (the ``index``-th
child of ``SeedSequence(seed).spawn``); of its two children, the first seeds
the ``numpy.random.default_rng`` that draws the trial (in the order below),
the second the one that draws the SVD sign flips of the classifier check.

- Start: with probability ``P_SINGULAR_START`` an exactly singular posture
  of one of the robot's singular families (``RobotSpec.singular_families``,
  chosen uniformly): the free joints uniform inside the limits shrunk by
  ``LIMIT_MARGIN``, the fixed ones at their closed-form values; else every
  joint uniform inside the shrunk limits.
- Goal: with probability ``P_UNREACHABLE_GOAL`` unreachable: the position
  ``S + r d`` with ``d`` uniform on the unit sphere and ``r`` uniform in
  ``UNREACHABLE_FACTOR`` times ``reach_bound``, an upper bound of the
  distance of the task point from the shoulder point ``S`` (on joint axis
  1) at every posture, so that the goal is unreachable by construction; the
  orientation is the start's; it is redrawn until a ``MAX_MOVE_TIME`` move
  reaches it at the speed limit (``_unreachable_goal``). Else reachable: the
  task pose at
  ``q_goal = clip(q0 + delta, shrunk limits)``, ``delta`` uniform in
  ``+-GOAL_OFFSET`` per joint.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context

from singularity_osc.core.trajectories import Hold, Move, TaskTrajectory
from singularity_osc.models import get_robot_spec, make_robot_plant

DEFAULT_DURATION = 4.0  # [s] simulated per trial: the move, then a hold
MOVE_TIME = 1.0  # [s] shortest minimum-jerk move to the goal
# [s] the longest move: an unreachable goal is brought closer to the start
# (along the same line) until the move fits in it at the speed limit.
MAX_MOVE_TIME = 2.0
# Peak speed of a minimum-jerk move over T of length d: 15 / 8 d / T.
MIN_JERK_PEAK = 15.0 / 8.0
P_SINGULAR_START = 0.3
P_UNREACHABLE_GOAL = 0.4
LIMIT_MARGIN = 0.1  # [rad] the limits are shrunk by this for sampling
GOAL_OFFSET = 0.6  # [rad] per-joint offset of a reachable goal's posture
UNREACHABLE_FACTOR = (1.05, 2.0)  # goal distance over the reach bound
GOAL_DRAWS = 100  # draws of an unreachable goal inside the speed limit


_local = threading.local()


@dataclasses.dataclass
class RobotModelCache:
    """The controller's model of a robot, for kinematics outside the loop
    (one per process and thread: the plant context is scratch space)."""

    plant: object
    info: object
    context: Context
    shoulder: np.ndarray  # S, a point of joint axis 1 [m]
    reach: float  # upper bound of |p_WT - S| over all postures [m]


def process_cache() -> dict:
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


def robot_model(robot: str) -> RobotModelCache:
    cache = process_cache()
    key = ("model", robot)
    if key not in cache:
        plant, info = make_robot_plant(robot)
        context = plant.CreateDefaultContext()
        shoulder, reach = reach_bound(plant, info, context)
        cache[key] = RobotModelCache(plant, info, context, shoulder, reach)
    return cache[key]


def task_pose(model: RobotModelCache, q: np.ndarray) -> RigidTransform:
    model.plant.SetPositions(model.context, q)
    return model.info.task_frame.CalcPoseInWorld(model.context)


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


def generators(seed: int, index: int) -> tuple[np.random.Generator, ...]:
    ss = np.random.SeedSequence(seed, spawn_key=(index,))
    return tuple(np.random.default_rng(s) for s in ss.spawn(2))


def check_seed_index(seed, index) -> None:
    for name, value in (("seed", seed), ("index", index)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")


def sample_trial(robot: str, seed: int, index: int) -> TrialSpec:
    """Trial ``index`` of the campaign ``seed`` (see the module docstring)."""
    get_robot_spec(robot)  # ValueError for an unknown robot
    check_seed_index(seed, index)
    model = robot_model(robot)
    info = model.info
    rng, _ = generators(seed, index)
    lo = info.q_lower + LIMIT_MARGIN
    hi = info.q_upper - LIMIT_MARGIN
    families = get_robot_spec(robot).singular_families

    family = None
    if rng.random() < P_SINGULAR_START:
        family = sorted(families)[int(rng.integers(len(families)))]
    for _ in range(100):
        q0 = rng.uniform(lo, hi)
        if family is not None:
            families[family].apply(q0, rng, info.q_lower, info.q_upper)
        if np.all(q0 >= info.q_lower) and np.all(q0 <= info.q_upper):
            break
    else:  # pragma: no cover - every family has postures inside the limits
        raise RuntimeError(f"no {family} posture of {robot} inside the limits")
    X0 = task_pose(model, q0)

    if rng.random() < P_UNREACHABLE_GOAL:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        X_goal = RigidTransform(X0.rotation(), _unreachable_goal(model, X0, d, rng))
        q_goal = None
    else:
        q_goal = np.clip(q0 + rng.uniform(-GOAL_OFFSET, GOAL_OFFSET, len(q0)), lo, hi)
        X_goal = task_pose(model, q_goal)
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


def move_time(spec: TrialSpec) -> float:
    """[s] the minimum-jerk move to the goal: ``MOVE_TIME``, or longer, so
    that its peak speed stays inside the robot's Cartesian limits."""
    aa = spec.X_goal.rotation().multiply(spec.X0.rotation().inverse()).ToAngleAxis()
    distance = float(np.linalg.norm(spec.X_goal.translation() - spec.X0.translation()))
    v_max, w_max = robot_model(spec.robot).info.task_speed_limit
    return max(
        MOVE_TIME,
        MIN_JERK_PEAK * distance / v_max,
        MIN_JERK_PEAK * abs(aa.angle()) / w_max,
    )


def _unreachable_goal(model, X0, d, rng) -> np.ndarray:
    """``S + r d`` with r uniform in ``UNREACHABLE_FACTOR`` times the reach
    bound, redrawn (direction and radius) until the goal lies within the
    distance a ``MAX_MOVE_TIME`` move covers at the speed limit; after
    ``GOAL_DRAWS`` draws, the nearest such point beyond the reach bound, on
    the line from S through the start."""
    far = model.info.task_speed_limit[0] * MAX_MOVE_TIME / MIN_JERK_PEAK
    p0 = X0.translation()
    for _ in range(GOAL_DRAWS):
        p = model.shoulder + rng.uniform(*UNREACHABLE_FACTOR) * model.reach * d
        if np.linalg.norm(p - p0) <= far:
            return p
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
    out = p0 - model.shoulder
    return model.shoulder + UNREACHABLE_FACTOR[0] * model.reach * out / np.linalg.norm(
        out
    )


def trial_trajectory(spec: TrialSpec, duration: float) -> TaskTrajectory:
    """Minimum-jerk move from ``X0`` to ``X_goal`` over ``move_time(spec)``
    (at most 2/3 of ``duration``), then hold for the rest of ``duration``."""
    move = min(move_time(spec), 2.0 * duration / 3.0)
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
