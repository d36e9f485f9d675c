"""The whole controller as one Drake Diagram, in four variants."""

# No ``from __future__ import annotations``: ``ControllerParams`` is loaded
# from YAML by ``yaml_load_typed``, which needs real field types.
import copy
import dataclasses
import math

from pydrake.systems.framework import Diagram, DiagramBuilder

from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.constraints import JointLimitParams
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.jparse_law import JParseParams
from singularity_osc.core.osc import VARIANTS, OscParams
from singularity_osc.core.strategies import Type1Params, Type2Params
from singularity_osc.core.strategy_weights import WeightParams
from singularity_osc.core.task_control import ExitTransitionParams, TaskGains
from singularity_osc.models import RobotInfo, get_robot_spec, make_robot_plant
from singularity_osc.systems.joint_limits import JointLimits
from singularity_osc.systems.osc_torque import OscTorque
from singularity_osc.systems.robot_model import RobotModel
from singularity_osc.systems.singularity_classifier import SingularityClassifier
from singularity_osc.systems.strategies import Type1Strategy, Type2Strategy
from singularity_osc.systems.task_command import TaskCommand
from singularity_osc.systems.torque_rate_limiter import TorqueRateLimiter


@dataclasses.dataclass
class ControllerParams:
    """Every parameter of the controller, with validated defaults.

    A plain (mutable) dataclass, like Drake's config structs, so that a
    scenario file can override any field (``yaml_load_typed`` with
    defaults); ``__post_init__`` validates every group, and is called again
    after such a load. ``MakeController`` copies the parameters it is given.

    The defaults of a bare ``ControllerParams()`` are the library's; a
    robot's are ``default_controller_params(robot)`` (its ``lambda_min``),
    which ``MakeController`` and the scenarios start from.

    Attributes:
        task_gains: PD gains and catch-up speeds of the task command and the
            exit law.
        classifier: neighbourhood and classification thresholds.
        weights: the strategy weight schedules across the neighbourhood's
            border.
        type1, type2: strategy parameters (eqs. 15-19).
        exit_transition: eq. (20) parameters.
        osc: posture task and the damped baseline's floor.
        jparse: the ``jparse`` variant's J-PARSE threshold and gains.
        joint_limits: the constraint layer (velocity and position limits).
        control_period: [s] the controller's sample period (1 kHz).
    """

    task_gains: TaskGains = dataclasses.field(default_factory=TaskGains)
    classifier: ClassifierParams = dataclasses.field(default_factory=ClassifierParams)
    weights: WeightParams = dataclasses.field(default_factory=WeightParams)
    type1: Type1Params = dataclasses.field(default_factory=Type1Params)
    type2: Type2Params = dataclasses.field(default_factory=Type2Params)
    exit_transition: ExitTransitionParams = dataclasses.field(
        default_factory=ExitTransitionParams
    )
    osc: OscParams = dataclasses.field(default_factory=OscParams)
    jparse: JParseParams = dataclasses.field(default_factory=JParseParams)
    joint_limits: JointLimitParams = dataclasses.field(default_factory=JointLimitParams)
    control_period: float = CONTROL_PERIOD

    def __post_init__(self):
        period = self.control_period
        if not (isinstance(period, int | float) and math.isfinite(period)) or (
            period <= 0
        ):
            raise ValueError(
                "ControllerParams.control_period must be a positive number [s], "
                f"got {period!r}"
            )
        for name, cls in PARAMETER_GROUPS.items():
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise ValueError(
                    f"ControllerParams.{name} must be a {cls.__name__}, got "
                    f"{type(value).__name__}"
                )
            try:
                value.__post_init__()  # its fields may have been set one by one
            except ValueError as e:
                raise ValueError(f"controller_params.{name}: {e}") from None


# Parameter group (a field of ControllerParams) -> its class.
PARAMETER_GROUPS: dict[str, type] = {
    "task_gains": TaskGains,
    "classifier": ClassifierParams,
    "weights": WeightParams,
    "type1": Type1Params,
    "type2": Type2Params,
    "exit_transition": ExitTransitionParams,
    "osc": OscParams,
    "jparse": JParseParams,
    "joint_limits": JointLimitParams,
}

# The damped baseline's eigenvalue floor, as a fraction of the robot's
# lambda_min: inside the band where the paper's law blends, so that the two
# act in the same region.
DAMPED_FLOOR_FRACTION = 0.2


def default_controller_params(robot: str) -> ControllerParams:
    """The library defaults with ``robot``'s neighbourhood threshold
    (``RobotSpec.lambda_min``) and the damped baseline's floor
    (``DAMPED_FLOOR_FRACTION`` of it)."""
    params = ControllerParams()
    lambda_min = get_robot_spec(robot).lambda_min
    if lambda_min is not None:
        params.classifier.lambda_min = lambda_min
        params.osc.damped_lambda_min = DAMPED_FLOOR_FRACTION * lambda_min
    params.__post_init__()
    return params


# Output ports every variant exports, and those only the paper's has.
COMMON_OUTPUTS = (
    "actuation",
    "torque_command",
    "osc_torque",
    "rate_limited",
    "torque_saturated",
    "joint_limit_active",
    "position_limit_active",
    "rate_limit_active",
    "robot_quantities",
    "singular_values",
    "lambda_per_direction",
    "task_command",
    "exit_task_command",
    "exit_count",
)
PAPER_OUTPUTS = (
    "classification",
    "in_neighbourhood",
    "singular_types",
    "singular_sigma",
    "singular_lambda",
    "singular_d_s",
    "singular_weights",
    "singular_directions",
    "type1_active",
    "type2_active",
)


def MakeController(
    robot: str,
    *,
    variant: str = "paper",
    params: ControllerParams | None = None,
    tool_offset=None,
    q_nominal=None,
) -> Diagram:
    """Builds the controller of ``robot`` as one Diagram.

    The systems, in the order of a tick: ``RobotModel`` (every
    configuration-dependent quantity, once), for the paper's variant
    ``SingularityClassifier``, ``TaskCommand`` (the normal command and the
    exit transitions), for the paper's ``Type1Strategy`` and
    ``Type2Strategy``, ``OscTorque`` (the variant's law), ``JointLimits``
    (the constraint layer) and ``TorqueRateLimiter`` (the last safety net,
    as libfranka's ``limitRate``).

    Input ports: ``estimated_state`` ([q; v], 2n), ``desired_pose``
    (abstract ``RigidTransform`` X_WD of the task frame), ``desired_velocity``
    (6, [v; w]), ``desired_acceleration`` (6, [a; alpha]) and
    ``applied_actuation`` (n, optional: the torque the robot applied at the
    last tick, e.g. a discrete ``MultibodyPlant``'s
    ``get_net_actuation_output_port()``; unconnected, the rate limiter uses
    its own last output).
    Output ports: ``COMMON_OUTPUTS`` (``actuation`` first: the torque to
    apply; ``torque_command``: the command before the rate limiter, what the
    metrics measure; ``osc_torque``: before the constraint layer) and, for
    the ``"paper"`` variant, ``PAPER_OUTPUTS``.

    Args:
        robot: a registered robot name (``"panda"``, ``"puma560"``,
            ``"ur5"``); the controller builds its own model of it.
        variant: ``"paper"`` (with the strategies), ``"plain"`` (no
            handling), ``"damped"`` (eigenvalue-clamped task inertia) or
            ``"jparse"`` (J-PARSE's inverse, ``core.jparse_law``).
        params: ``ControllerParams`` (default: ``default_controller_params``
            of ``robot``).
        tool_offset: the task frame's offset from the flange (see
            ``add_robot``); must match the simulated robot's.
        q_nominal: posture target of the null-space task (default: the
            robot's nominal posture).
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    # A copy: the systems keep these objects, and the caller's may change.
    params = (
        copy.deepcopy(params)
        if params is not None
        else default_controller_params(robot)
    )
    params.__post_init__()
    plant, info = make_robot_plant(robot, tool_offset=tool_offset)
    return _build(plant, info, variant, params, q_nominal)


def _build(plant, info: RobotInfo, variant, params: ControllerParams, q_nominal):
    n = info.num_joints
    dt = params.control_period
    b = DiagramBuilder()
    model = b.AddNamedSystem("robot_model", RobotModel(plant, info.task_frame))
    task = b.AddNamedSystem(
        "task_command", TaskCommand(params.task_gains, params.exit_transition, dt)
    )
    q_nominal = info.nominal_q if q_nominal is None else q_nominal
    torque = b.AddNamedSystem(
        "osc_torque",
        OscTorque(
            n,
            q_nominal,
            variant=variant,
            params=params.osc,
            jparse_params=params.jparse,
            control_period=dt,
        ),
    )
    limits = b.AddNamedSystem(
        "joint_limits",
        JointLimits(
            info.q_lower,
            info.q_upper,
            info.v_limit,
            info.torque_limit,
            params.joint_limits,
            torque_rate=info.torque_rate_limit,
            control_period=dt,
        ),
    )
    limiter = b.AddNamedSystem(
        "torque_rate_limiter", TorqueRateLimiter(info.torque_rate_limit, dt)
    )
    rq = model.get_output_port_robot_quantities()
    b.ExportInput(model.get_input_port_estimated_state(), "estimated_state")
    for name in ("desired_pose", "desired_velocity", "desired_acceleration"):
        b.ExportInput(task.GetInputPort(name), name)
    b.ExportInput(limiter.get_input_port_applied_actuation(), "applied_actuation")
    b.ConnectToSame(
        limiter.get_input_port_applied_actuation(),
        limits.get_input_port_applied_actuation(),
    )
    for system in (task, torque, limits):
        b.Connect(rq, system.get_input_port_robot_quantities())

    if variant == "paper":
        classifier = b.AddNamedSystem(
            "singularity_classifier",
            SingularityClassifier(n, params.classifier, params.weights, dt),
        )
        type1 = b.AddNamedSystem(
            "type1_strategy",
            Type1Strategy(n, params.type1, info.q_lower, info.q_upper, q_nominal),
        )
        type2 = b.AddNamedSystem("type2_strategy", Type2Strategy(n, params.type2, dt))
        classification = classifier.get_output_port_classification()
        b.Connect(rq, classifier.get_input_port_robot_quantities())
        b.Connect(classification, task.get_input_port_classification())
        for strategy in (type1, type2):
            b.Connect(rq, strategy.get_input_port_robot_quantities())
            b.Connect(classification, strategy.get_input_port_classification())
            b.Connect(
                task.get_output_port_task_command(),
                strategy.get_input_port_task_command(),
            )
        b.Connect(classification, torque.get_input_port_classification())
        b.Connect(type1.get_output_port_tasks(), torque.get_input_port_type1_tasks())
        b.Connect(type2.get_output_port_tasks(), torque.get_input_port_type2_tasks())
    b.Connect(
        task.get_output_port_exit_task_command(), torque.get_input_port_task_command()
    )
    b.Connect(
        torque.get_output_port_torque_command(), limits.get_input_port_torque_command()
    )
    # Every variant: the constraint layer scales the posture (the lowest
    # priority) before the task where a bound binds.
    b.Connect(
        torque.get_output_port_posture_torque(), limits.get_input_port_posture_torque()
    )
    b.Connect(
        limits.get_output_port_torque_command(),
        limiter.get_input_port_torque_command(),
    )

    exported = {
        "actuation": limiter.get_output_port_actuation(),
        "torque_command": limits.get_output_port_torque_command(),
        "osc_torque": torque.get_output_port_torque_command(),
        "rate_limited": limiter.get_output_port_rate_limited(),
        "torque_saturated": limits.get_output_port_torque_saturated(),
        "joint_limit_active": limits.get_output_port_joint_limit_active(),
        "position_limit_active": limits.get_output_port_position_limit_active(),
        "rate_limit_active": limits.get_output_port_rate_limit_active(),
        "robot_quantities": rq,
        "singular_values": model.get_output_port_singular_values(),
        "lambda_per_direction": model.get_output_port_lambda_per_direction(),
        "task_command": task.get_output_port_task_command(),
        "exit_task_command": task.get_output_port_exit_task_command(),
        "exit_count": task.get_output_port_exit_count(),
    }
    for name in COMMON_OUTPUTS:
        b.ExportOutput(exported[name], name)
    if variant == "paper":
        others = {
            "type1_active": type1.get_output_port_active(),
            "type2_active": type2.get_output_port_active(),
        }
        for name in PAPER_OUTPUTS:  # the classifier's ports have these names
            port = others[name] if name in others else classifier.GetOutputPort(name)
            b.ExportOutput(port, name)
    diagram = b.Build()
    diagram.set_name(f"{info.name}_{variant}_controller")
    return diagram
