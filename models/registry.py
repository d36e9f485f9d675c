"""The robots this package knows, and the one function that adds one to a plant.

Adding a robot takes one ``RobotSpec`` registered by its module, with
either a model file of ours in this folder or a published URDF
(``UrdfModel``: a data package's file, adapted for Drake at load time, see
``models.urdf``); everything else reads the limits from the parsed plant. A
robot's module also names its singular families (exactly singular postures
with some joints free, for the campaign) and its benchmark poses, so that no
other folder lists them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    Frame,
    JointActuator,
    ModelInstanceIndex,
    RevoluteJoint,
)

from singularity_osc.models.meshes import MESH_PACKAGES, register_mesh_packages
from singularity_osc.models.urdf import adapt_urdf

MODELS_DIR = Path(__file__).resolve().parent


@dataclasses.dataclass(frozen=True)
class SingularFamily:
    """Exactly singular postures with some joints free.

    Attributes:
        description: what is singular (and its type), one line.
        fixed_joints: 0-based indices of the joints the family fixes; the
            others are free.
        apply: ``apply(q, rng, q_lower, q_upper)`` sets the fixed joints of
            ``q`` (n, the free ones already drawn) in place; ``rng`` is a
            ``numpy.random.Generator`` for families with a choice of branch.
    """

    description: str
    fixed_joints: tuple[int, ...]
    apply: Callable


def fixed_values(values: Mapping[int, float]) -> Callable:
    """An ``apply`` for a family whose fixed joints take constant values."""

    def apply(q, rng, q_lower, q_upper) -> None:
        for i, value in values.items():
            q[i] = value

    return apply


@dataclasses.dataclass(frozen=True)
class BenchPose:
    """A posture the benchmarks measure the controller at.

    Attributes:
        q: [rad] (n) the posture.
        description: how it was made, one line.
        locked_joints: 0-based joints locked in the simulated plant
            (``Joint.Lock``) so that the held arm stays on an exact singular
            family; the controller does not know.
    """

    q: tuple[float, ...]
    description: str
    locked_joints: tuple[int, ...] = ()


@dataclasses.dataclass(frozen=True)
class BenchTracking:
    """The moving goal of the benchmark's real-time factor run: from ``q0``,
    the task point moves by ``offset`` [m] (world) or, with ``outward``
    [m], that far away from the shoulder (the origin of the first moving
    body); in ``duration`` [s], then back in as long when ``back``."""

    q0: tuple[float, ...]
    duration: float
    offset: tuple[float, float, float] | None = None
    outward: float | None = None
    back: bool = False


@dataclasses.dataclass(frozen=True)
class ClassifierWalk:
    """A random walk of the classifier benchmark: from ``q0``, steps on the
    ``free_joints`` only (so that an exact singular family stays exact);
    ``warm`` gives each call the previous call's directions."""

    q0: tuple[float, ...]
    free_joints: tuple[int, ...]
    warm: bool = False


@dataclasses.dataclass(frozen=True)
class UrdfModel:
    """A published URDF, loaded as it is (``models.urdf.adapt_urdf``).

    Attributes:
        package: the data package that ships it, a name of
            ``meshes.MESH_PACKAGES`` (its folder is registered in the
            parser's ``PackageMap`` for the file's ``package://`` paths).
        path: the file inside the package's folder.
        base_frame: the frame welded to the world (at the identity).
    """

    package: str
    path: str
    base_frame: str

    def text(self) -> str:
        """The file's text, as published."""
        return (MESH_PACKAGES[self.package]() / self.path).read_text()


@dataclasses.dataclass(frozen=True)
class DriveLimits:
    """Limits of the robot's controller beyond the joints' own (documented
    with their sources in each robot's module).

    Attributes:
        task_speed: ([m/s], [rad/s]) the largest Cartesian speed of the
            task frame a task may command (the campaign draws its goals
            inside it).
        torque_rate: [N m/s] the largest rate of change of a joint torque
            command the robot's controller accepts, per joint; the
            ``TorqueRateLimiter`` clamps to it (the Panda: Franka's 1000 N
            m/s, i.e. 1 N m per 1 ms tick); or None with
        torque_rate_per_limit: [1/s] the rate as a multiple of each joint's
            torque limit (10: 1 % of the limit per 1 ms tick).
    """

    task_speed: tuple[float, float]
    torque_rate: tuple[float, ...] | None = None
    torque_rate_per_limit: float | None = None

    def __post_init__(self):
        if (self.torque_rate is None) == (self.torque_rate_per_limit is None):
            raise ValueError(
                "DriveLimits: give exactly one of torque_rate and torque_rate_per_limit"
            )


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """What the registry knows of a robot beyond its model file.

    Attributes:
        name: registry key, e.g. ``"panda"``.
        model_file: a model file of ours in ``models/`` that welds the base
            to the world itself, or None with ``urdf``.
        flange_frame: name of the flange (tip) frame in the model; the task
            frame is placed at a tool offset from it.
        nominal_q: a regular posture inside the joint limits [rad].
        named_poses: named postures [rad], e.g. Corke's ``qz``, ``qn``.
        mesh_packages: ``package://`` names the model's visuals use; they are
            registered in the parser's ``PackageMap`` (see ``meshes.py``).
        description: one line for ``--help`` texts.
        singular_families: name -> ``SingularFamily`` (the campaign's
            singular starts).
        bench_poses: ``"regular"``, ``"neighbourhood"`` and ``"degenerate"``
            -> ``BenchPose`` (the controller benchmark).
        classifier_walks: case name -> ``ClassifierWalk`` (the classifier
            benchmark).
        bench_tracking: the benchmark's tracking run (``BenchTracking``).
        urdf: the published URDF to load instead of ``model_file``.
        drive_limits: ``DriveLimits`` (torque rate, Cartesian speed).
        lambda_min: the controller's neighbourhood threshold on the
            eigenvalues of ``Lambda^-1`` for this robot (their scale is the
            inverse of the robot's effective mass, so it is a property of
            the robot; each model module gives its reason).
    """

    name: str
    model_file: str | None
    flange_frame: str
    nominal_q: tuple[float, ...]
    named_poses: Mapping[str, tuple[float, ...]]
    mesh_packages: tuple[str, ...]
    description: str
    singular_families: Mapping[str, SingularFamily] = dataclasses.field(
        default_factory=dict
    )
    bench_poses: Mapping[str, BenchPose] = dataclasses.field(default_factory=dict)
    classifier_walks: Mapping[str, ClassifierWalk] = dataclasses.field(
        default_factory=dict
    )
    bench_tracking: BenchTracking | None = None
    urdf: UrdfModel | None = None
    drive_limits: DriveLimits | None = None
    lambda_min: float | None = None

    def __post_init__(self):
        if (self.model_file is None) == (self.urdf is None):
            raise ValueError(
                f"robot {self.name!r}: give exactly one of model_file and urdf"
            )
        if self.lambda_min is not None and not (
            math.isfinite(self.lambda_min) and self.lambda_min > 0
        ):
            raise ValueError(
                f"robot {self.name!r}: lambda_min must be positive, got "
                f"{self.lambda_min!r}"
            )


@dataclasses.dataclass(frozen=True)
class RobotInfo:
    """What ``add_robot`` returns: handles into the plant and the robot's data.

    Joint arrays are ordered base to tip, which is also the order of the
    robot's generalized positions and velocities in the plant (checked).
    """

    name: str
    spec: RobotSpec
    model_instance: ModelInstanceIndex
    joints: tuple[RevoluteJoint, ...]
    actuators: tuple[JointActuator, ...]
    flange_frame: Frame
    task_frame: Frame
    X_FT: RigidTransform
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_limit: np.ndarray
    torque_limit: np.ndarray
    nominal_q: np.ndarray
    named_poses: Mapping[str, np.ndarray]
    torque_rate_limit: np.ndarray  # [N m/s] per joint (DriveLimits)
    task_speed_limit: np.ndarray  # [m/s, rad/s] (DriveLimits)

    @property
    def num_joints(self) -> int:
        return len(self.joints)


ROBOTS: dict[str, RobotSpec] = {}


def register_robot(spec: RobotSpec) -> None:
    """Adds ``spec`` to ``ROBOTS`` (a model module calls this on import)."""
    if spec.name in ROBOTS:
        raise ValueError(f"robot {spec.name!r} is already registered")
    ROBOTS[spec.name] = spec


def robot_names() -> list[str]:
    return sorted(ROBOTS)


def get_robot_spec(name: str) -> RobotSpec:
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(
            f"unknown robot {name!r}; known robots: {', '.join(robot_names())}"
        ) from None


def _as_tool_transform(tool_offset) -> RigidTransform:
    if tool_offset is None:
        return RigidTransform()
    if isinstance(tool_offset, RigidTransform):
        return tool_offset
    message = (
        f"tool_offset must be a RigidTransform or 3 finite numbers [m] "
        f"(x, y, z in the flange frame), got {tool_offset!r}"
    )
    try:
        p = np.asarray(tool_offset, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(message) from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(message)
    return RigidTransform(p)


def add_robot(
    plant: MultibodyPlant,
    name: str,
    *,
    tool_offset=None,
    parser: Parser | None = None,
) -> RobotInfo:
    """Adds the registered robot ``name`` to ``plant`` (not yet finalized).

    The robot's base is welded to the world (by our model file, or by
    ``add_robot`` at the URDF's ``base_frame``). A frame named
    ``task`` is added to the robot's model instance at ``tool_offset`` from
    the flange; it is the task frame every controller in this package uses.

    Args:
        plant: a ``MultibodyPlant`` that is not finalized.
        name: a key of ``ROBOTS`` (``robot_names()``).
        tool_offset: pose of the task frame in the flange frame, as a
            ``RigidTransform`` or a translation (3 numbers, metres).
        parser: a ``Parser`` for ``plant`` to use (default: a new one).

    Returns:
        A ``RobotInfo`` with the model instance, joints, frames and limits.

    Raises:
        ValueError: unknown robot name, bad tool offset, finalized plant.
    """
    spec = get_robot_spec(name)
    if plant.is_finalized():
        raise ValueError("add_robot needs a plant that is not finalized yet")
    X_FT = _as_tool_transform(tool_offset)
    if parser is None:
        parser = Parser(plant)
    if plant.geometry_source_is_registered():
        # Only a plant with a SceneGraph loads visuals; converting or finding
        # mesh files is not paid by kinematics-only users.
        register_mesh_packages(parser.package_map(), spec.mesh_packages)
    if spec.urdf is None:
        (instance,) = parser.AddModels(str(MODELS_DIR / spec.model_file))
    else:
        instance = _add_urdf(plant, parser, spec)

    joints = tuple(
        plant.get_joint(j)
        for j in plant.GetJointIndices(instance)
        if plant.get_joint(j).num_velocities() > 0
    )
    if not all(isinstance(j, RevoluteJoint) for j in joints):
        raise ValueError(f"{spec.model_file}: every moving joint must be revolute")
    # A serial chain listed base to tip: each joint's parent is the previous
    # joint's child. (Velocity indices exist only after Finalize; joints are
    # numbered in this order, which the Hessian's closed form relies on.)
    parents = [j.parent_body().index() for j in joints[1:]]
    if parents != [j.child_body().index() for j in joints[:-1]]:
        raise ValueError(f"{spec.model_file}: joints are not a base-to-tip chain")
    # Per-instance actuator lookup needs a finalized plant; filter instead.
    actuators = tuple(
        a
        for a in map(plant.get_joint_actuator, plant.GetJointActuatorIndices())
        if a.model_instance() == instance
    )
    by_joint = {a.joint().index(): a for a in actuators}
    if set(by_joint) != {j.index() for j in joints}:
        raise ValueError(f"{spec.model_file}: every joint needs one actuator")
    actuators = tuple(by_joint[j.index()] for j in joints)

    flange = plant.GetFrameByName(spec.flange_frame, instance)
    task = plant.AddFrame(FixedOffsetFrame("task", flange, X_FT, instance))

    n = len(joints)
    nominal_q = np.array(spec.nominal_q, dtype=float)
    if nominal_q.shape != (n,):
        raise ValueError(f"{name}: nominal_q must have {n} entries")
    if spec.drive_limits is None:
        raise ValueError(f"{name}: the RobotSpec needs drive_limits")
    torque_limit = np.array([a.effort_limit() for a in actuators])
    limits = spec.drive_limits
    if limits.torque_rate is None:
        torque_rate = limits.torque_rate_per_limit * torque_limit
    else:
        torque_rate = np.array(limits.torque_rate, dtype=float)
    if torque_rate.shape != (n,) or not np.all(torque_rate > 0):
        raise ValueError(f"{name}: drive_limits.torque_rate must be {n} positive rates")
    return RobotInfo(
        name=name,
        spec=spec,
        model_instance=instance,
        joints=joints,
        actuators=actuators,
        flange_frame=flange,
        task_frame=task,
        X_FT=X_FT,
        q_lower=np.array([j.position_lower_limits()[0] for j in joints]),
        q_upper=np.array([j.position_upper_limits()[0] for j in joints]),
        v_limit=np.array([j.velocity_upper_limits()[0] for j in joints]),
        torque_limit=torque_limit,
        nominal_q=nominal_q,
        named_poses={k: np.array(v, dtype=float) for k, v in spec.named_poses.items()},
        torque_rate_limit=torque_rate,
        task_speed_limit=np.array(spec.drive_limits.task_speed, dtype=float),
    )


def _add_urdf(plant: MultibodyPlant, parser: Parser, spec: RobotSpec):
    """Parses the spec's published URDF, adapted in memory, and welds its
    base frame to the world."""
    urdf = spec.urdf
    register_mesh_packages(parser.package_map(), (urdf.package,))
    text, _ = adapt_urdf(urdf.text())
    (instance,) = parser.AddModelsFromString(text, "urdf")
    base = plant.GetFrameByName(urdf.base_frame, instance)
    plant.WeldFrames(plant.world_frame(), base, RigidTransform())
    return instance


def make_robot_plant(
    name: str, *, tool_offset=None, time_step: float = 0.0
) -> tuple[MultibodyPlant, RobotInfo]:
    """A finalized plant holding only the robot ``name`` (no SceneGraph).

    This is the controller's own model of the robot: every generalized
    velocity of the plant is one of the robot's joints.
    """
    plant = MultibodyPlant(time_step=time_step)
    info = add_robot(plant, name, tool_offset=tool_offset)
    plant.Finalize()
    # Controllers index joints, velocities and actuators alike.
    n = info.num_joints
    if [j.velocity_start() for j in info.joints] != list(
        range(n)
    ) or not np.array_equal(plant.MakeActuationMatrix(), np.eye(n)):
        raise ValueError(f"{name}: joints, velocities and actuators are not aligned")
    return plant, info
