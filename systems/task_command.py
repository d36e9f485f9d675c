"""The task command: the normal law and the exit transition (section 2.2.4,
eq. 20), one job."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import (
    Context,
    InputPort,
    LeafSystem,
    State,
    ValueProducer,
)

from singularity_osc.core.classification_blend import TickClassification
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.singular_directions import NUM_TASK_DIRECTIONS
from singularity_osc.core.task_control import (
    DirectionExit,
    ExitTransitionParams,
    TaskGains,
    exit_task_command,
    normal_task_command,
    pose_error,
    update_direction_exits,
)
from singularity_osc.core.validation import require_positive
from singularity_osc.systems.validation import (
    eval_finite,
    eval_finite_pose,
    eval_robot_quantities,
    eval_typed,
)

_SIZE = 1 + NUM_TASK_DIRECTIONS * DirectionExit.SIZE


def _pack(exits) -> np.ndarray:
    x = np.zeros(_SIZE)
    x[0] = len(exits)
    for i, e in enumerate(exits):
        x[1 + i * DirectionExit.SIZE :][: DirectionExit.SIZE] = e.pack()
    return x


def _unpack(x: np.ndarray) -> list[DirectionExit]:
    return [
        DirectionExit.unpack(x[1 + i * DirectionExit.SIZE :][: DirectionExit.SIZE])
        for i in range(int(x[0]))
    ]


class TaskCommand(LeafSystem):
    """The unit-mass task command F* (6), with the exit transition of each
    direction that leaves the singular set.

    The normal command is the PD law with a bounded catch-up speed
    (``core.task_control.normal_task_command``): what the strategies read as
    the task's intent. When a direction leaves the singular set (its
    strategy weight, from the classifier, drops below 1 after being 1), its
    part of the command becomes eq. (20)'s velocity-saturated goal command
    (``core.task_control.exit_task_command``) until the error along it is
    within tolerance; that is the command the torque law's non-singular task
    and full-task part receive. All 6-vectors are ``[v; w]`` /
    ``[a; alpha]`` in world.

    .. pydrake_system::

        name: TaskCommand
        input_ports:
        - robot_quantities
        - desired_pose
        - desired_velocity
        - desired_acceleration
        - classification (optional)
        output_ports:
        - task_command
        - exit_task_command
        - exit_count

    Ports:
        robot_quantities: ``RobotQuantities`` (read for X_WT, V_WT and U).
        desired_pose: ``X_WD``, a ``RigidTransform``.
        desired_velocity: ``V_WD`` (6) [m/s; rad/s].
        desired_acceleration: ``A_WD`` (6) [m/s^2; rad/s^2].
        classification: the ``TickClassification`` of
            ``SingularityClassifier`` (its rank weights); unconnected: no
            exit transitions (the baselines).
        task_command: the normal F* (6) [m/s^2; rad/s^2].
        exit_task_command: F* with the exiting directions' parts replaced
            (6); equal to ``task_command`` when no direction is exiting.
        exit_count: (1) how many directions are in their exit transition
            after this tick (one that ends at this tick is not counted).

    Every output has direct feedthrough from every input: the exits of this
    tick are last tick's (discrete state, up to six ``DirectionExit``)
    followed along the SVD columns, started or cancelled by this tick's
    weights, and applied at once. A periodic unrestricted update at
    ``control_period`` (in the phase of a discrete plant's step, see
    ``SingularityClassifier``) stores them, stepped by eq. (20) (the Delta t
    of the ramp), for the next tick.

    Args:
        gains: the task gains (also the exit law's).
        exit_params: eq. (20)'s parameters.
        control_period: [s].
    """

    def __init__(
        self,
        gains: TaskGains | None = None,
        exit_params: ExitTransitionParams | None = None,
        control_period: float = CONTROL_PERIOD,
    ):
        super().__init__()
        require_positive("TaskCommand", "control_period", control_period)
        self._gains = gains if gains is not None else TaskGains()
        self._exit = exit_params if exit_params is not None else ExitTransitionParams()
        self._dt = float(control_period)
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._desired_pose = self.DeclareAbstractInputPort(
            "desired_pose", AbstractValue.Make(RigidTransform())
        )
        self._desired_velocity = self.DeclareVectorInputPort("desired_velocity", 6)
        self._desired_acceleration = self.DeclareVectorInputPort(
            "desired_acceleration", 6
        )
        self._classification = self.DeclareAbstractInputPort(
            "classification", AbstractValue.Make(object())
        )
        self._exits = self.DeclareDiscreteState(np.zeros(_SIZE))
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        inputs = (
            self._robot_quantities,
            self._desired_pose,
            self._desired_velocity,
            self._desired_acceleration,
            self._classification,
        )
        self._tick = self.DeclareCacheEntry(
            "tick",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_tick
            ),
            prerequisites_of_calc={p.ticket() for p in inputs}
            | {self.discrete_state_ticket(self._exits)},
        )
        from_tick = {self._tick.ticket()}
        self._task_command = self.DeclareVectorOutputPort(
            "task_command",
            6,
            lambda c, o: o.SetFromVector(self._tick.Eval(c)[0]),
            prerequisites_of_calc=from_tick,
        )
        self._exit_task_command = self.DeclareVectorOutputPort(
            "exit_task_command",
            6,
            lambda c, o: o.SetFromVector(self._tick.Eval(c)[1]),
            prerequisites_of_calc=from_tick,
        )
        self._exit_count = self.DeclareVectorOutputPort(
            "exit_count",
            1,
            lambda c, o: o.SetAtIndex(0, len(self._tick.Eval(c)[2])),
            prerequisites_of_calc=from_tick,
        )

    @property
    def gains(self) -> TaskGains:
        return self._gains

    def get_input_port_robot_quantities(self) -> InputPort:
        return self._robot_quantities

    def get_input_port_desired_pose(self) -> InputPort:
        return self._desired_pose

    def get_input_port_desired_velocity(self) -> InputPort:
        return self._desired_velocity

    def get_input_port_desired_acceleration(self) -> InputPort:
        return self._desired_acceleration

    def get_input_port_classification(self) -> InputPort:
        return self._classification

    def get_output_port_task_command(self):
        return self._task_command

    def get_output_port_exit_task_command(self):
        return self._exit_task_command

    def get_output_port_exit_count(self):
        return self._exit_count

    def _calc_tick(self, context: Context, value: AbstractValue) -> None:
        rq = eval_robot_quantities(self._robot_quantities, context)
        X_WD = eval_finite_pose(self._desired_pose, context)
        V_WD = eval_finite(self._desired_velocity, context)
        A_WD = eval_finite(self._desired_acceleration, context)
        e = pose_error(rq.X_WT, X_WD)
        F = normal_task_command(e, rq.V_WT, V_WD, A_WD, self._gains)
        if not self._classification.HasValue(context):
            value.set_value((F, F, []))
            return
        tick = eval_typed(
            self._classification, context, TickClassification, "a TickClassification"
        )
        stored = _unpack(context.get_discrete_state(self._exits).value())
        exits = stored
        if stored or tick.in_neighbourhood:
            exits = update_direction_exits(
                stored,
                rq.U,
                tick.rank_weights,
                tick.previous_rank_weights,
                rq.V_WT - V_WD,
                self._exit,
            )
        F_exit, remaining = exit_task_command(
            F, exits, e, rq.V_WT, V_WD, A_WD, self._gains, self._dt
        )
        value.set_value((F, F_exit, remaining))

    def _update(self, context: Context, state: State) -> None:
        state.get_mutable_discrete_state(self._exits).SetFromVector(
            _pack(self._tick.Eval(context)[2])
        )
