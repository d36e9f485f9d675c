"""The constraint layer above the task (paper section 2, eq. 1): joint
velocity, position and torque limits, as a system of its own."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State, ValueProducer

from singularity_osc.core.constraints import JointLimitParams, constrained_acceleration
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.validation import require_positive, require_positive_vector
from singularity_osc.systems.last_applied import after_tick, last_applied
from singularity_osc.systems.validation import eval_finite, eval_robot_quantities


class JointLimits(LeafSystem):
    """Keeps a torque command inside the joint velocity, position and torque
    limits, changing the task as little as it can (``core.constraints``).

    The constraint tasks sit above the operational task, as the paper's
    framework puts them (a hierarchy of a constraint task followed by a
    control task, eq. 1), and in every controller variant. The command is
    turned into the joint acceleration it asks for, ``qdd_0 = A^-1 (tau -
    b - g)``; the acceleration applied is the closest one to it, in the task
    metric, that satisfies each joint's velocity bound (the joint approaches
    ``velocity_fraction`` of its limit as a first-order system), its braking
    bound toward each position limit, and the torque limits
    (``constrained_acceleration``); the torque is ``A qdd + b + g``. A
    command the arm cannot follow is slowed, not followed. A command already
    inside every bound passes unchanged. If the bounds and the torque limits
    have no common point, the torque is clipped to the limits and
    ``torque_saturated`` says so.

    With ``torque_rate``, each joint's torque must also stay within
    ``JointLimitParams.rate_fraction`` of its largest step per tick of the
    torque applied at the last tick (the actuators' rate, as Franka's
    controller enforces it), a constraint of the same QP: the task is slowed
    as little as the rate allows, rather than clamped joint by joint at the
    output. ``rate_limit_active`` reports every tick where it binds; where it
    has no common point with the bounds (a joint that must brake faster than
    the rate allows), the rate holds and the velocity and position bounds
    give for that tick (they lie inside the limits; ``core.constraints``).

    .. pydrake_system::

        name: JointLimits
        input_ports:
        - robot_quantities
        - torque_command
        - applied_actuation (optional)
        - posture_torque (optional)
        output_ports:
        - torque_command
        - torque_saturated
        - joint_limit_active
        - position_limit_active
        - rate_limit_active

    Ports:
        robot_quantities: abstract ``RobotQuantities`` (q, v, J, A, b, g).
        torque_command (input): (n) [N m] the task law's torque
            (``OscTorque``).
        torque_command (output): (n) [N m] the constrained torque, within
            the torque limits.
        torque_saturated: (1) 1.0 when the torque had to be clipped.
        joint_limit_active: (n) -1 / 0 / +1: the joint's lower / no / upper
            acceleration bound is active.
        position_limit_active: (n) 1.0 where the active bound comes from a
            position limit (the joint is braking toward it).
        applied_actuation: (n) [N m] the torque applied at the last tick (a
            discrete ``MultibodyPlant``'s ``get_net_actuation_output_port()``,
            as ``TorqueRateLimiter`` reads it); unconnected, this system's
            own output of the last tick. Read only with ``torque_rate``.
        rate_limit_active: (n) 1.0 for each joint whose torque the rate row
            holds at this tick (always 0 without ``torque_rate``).
        posture_torque: (n) [N m] the part of ``torque_command`` that is the
            lowest-priority task, the joint posture (``OscTorque``'s
            ``posture_torque``). Where a bound binds, that part is scaled
            down (by alpha in [0, 1], ``JointLimitParams.
            posture_scale_weight``) before the task acceleration is changed
            (``core.constraints.posture_scaled_qp``). Unconnected (or 0),
            the layer behaves as without it: the whole command is one target.
            A command inside every bound passes unchanged either way.

    Every output has direct feedthrough from the inputs. Without
    ``torque_rate`` the system is stateless; with it, its state is whether
    the first tick is past (the first tick has no rate row: there is no last
    torque) and its last output, set by a periodic unrestricted update at
    ``control_period`` (the phase of the other controller systems).

    Args:
        q_lower, q_upper: [rad] (n) position limits.
        v_limit: [rad/s] (n) velocity limits.
        torque_limit: [N m] (n) effort limits.
        params: ``JointLimitParams``.
        torque_rate: [N m/s] (n) the actuators' torque rate limit
            (``RobotInfo.torque_rate_limit``), or None for no rate rows.
        control_period: [s] the tick (with ``torque_rate``).
    """

    def __init__(
        self,
        q_lower,
        q_upper,
        v_limit,
        torque_limit,
        params: JointLimitParams | None = None,
        torque_rate=None,
        control_period: float = CONTROL_PERIOD,
    ):
        super().__init__()
        self._params = params if params is not None else JointLimitParams()
        if not isinstance(self._params, JointLimitParams):
            raise ValueError("JointLimits: params must be JointLimitParams")
        self._v_limit = require_positive_vector("JointLimits", "v_limit", v_limit)
        n = len(self._v_limit)
        self._n = n
        self._torque_limit = require_positive_vector(
            "JointLimits", "torque_limit", torque_limit, n
        )
        self._q_lower = np.asarray(q_lower, dtype=float)
        self._q_upper = np.asarray(q_upper, dtype=float)
        if (
            self._q_lower.shape != (n,)
            or self._q_upper.shape != (n,)
            or not np.all(np.isfinite(self._q_lower) & np.isfinite(self._q_upper))
        ):
            raise ValueError(f"JointLimits: q_lower and q_upper must be {n} numbers")
        if not np.all(self._q_upper - self._q_lower > 2 * self._params.position_margin):
            raise ValueError(
                "JointLimits: each joint's range must exceed twice "
                "JointLimitParams.position_margin"
            )
        self._step = None
        if torque_rate is not None:
            rate = require_positive_vector(
                "JointLimits", "torque_rate [N m/s]", torque_rate, n
            )
            require_positive("JointLimits", "control_period", control_period)
            self._step = rate * control_period
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._command = self.DeclareVectorInputPort("torque_command", n)
        self._applied = self.DeclareVectorInputPort("applied_actuation", n)
        self._posture = self.DeclareVectorInputPort("posture_torque", n)
        prerequisites = {
            self._robot_quantities.ticket(),
            self._command.ticket(),
            self._posture.ticket(),
        }
        if self._step is not None:
            # [started, last output (n)]
            self._last = self.DeclareDiscreteState(1 + n)
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                control_period, 0.0, self._update
            )
            prerequisites |= {
                self._applied.ticket(),
                self.discrete_state_ticket(self._last),
            }
        self._result = self.DeclareCacheEntry(
            "constrained",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_result
            ),
            prerequisites_of_calc=prerequisites,
        )
        from_result = {self._result.ticket()}
        outputs = (
            ("torque_command", n, 0),
            ("torque_saturated", 1, 1),
            ("joint_limit_active", n, 2),
            ("position_limit_active", n, 3),
            ("rate_limit_active", n, 4),
        )
        self._outputs = {
            name: self.DeclareVectorOutputPort(
                name,
                size,
                lambda c, o, i=i: o.SetFromVector(self._result.Eval(c)[i]),
                prerequisites_of_calc=from_result,
            )
            for name, size, i in outputs
        }

    @property
    def params(self) -> JointLimitParams:
        return self._params

    def get_input_port_robot_quantities(self):
        return self._robot_quantities

    def get_input_port_torque_command(self):
        return self._command

    def get_output_port_torque_command(self):
        return self._outputs["torque_command"]

    def get_output_port_torque_saturated(self):
        return self._outputs["torque_saturated"]

    def get_output_port_joint_limit_active(self):
        return self._outputs["joint_limit_active"]

    def get_output_port_position_limit_active(self):
        return self._outputs["position_limit_active"]

    def get_output_port_rate_limit_active(self):
        return self._outputs["rate_limit_active"]

    def get_input_port_applied_actuation(self):
        return self._applied

    def get_input_port_posture_torque(self):
        return self._posture

    def _last_torque(self, context: Context):
        """The torque applied at the last tick, or None (no rate rows)."""
        if self._step is None:
            return None
        state = context.get_discrete_state(self._last).value()
        return last_applied(self._applied, context, state)

    def _calc_result(self, context: Context, value: AbstractValue) -> None:
        rq = eval_robot_quantities(self._robot_quantities, context, self._n)
        tau_0 = eval_finite(self._command, context)
        bias = rq.b + rq.g
        posture = None
        if self._posture.HasValue(context):
            posture = rq.A_inv @ eval_finite(self._posture, context)
        result = constrained_acceleration(
            rq.A_inv @ (tau_0 - bias),
            rq.q,
            rq.v,
            rq.J,
            rq.A,
            self._q_lower,
            self._q_upper,
            self._v_limit,
            self._params,
            bias=bias,
            torque_limit=self._torque_limit,
            torque_previous=self._last_torque(context),
            torque_step=self._step,
            posture=posture,
        )
        if result.feasible and not np.any(result.active | result.torque_active):
            tau = tau_0  # inside every bound: unchanged
        else:
            tau = rq.A @ result.qdd + bias
        # The QP meets the torque limits to round-off; clipping beyond that
        # (an infeasible tick) is what torque_saturated reports.
        saturated = np.any(np.abs(tau) > self._torque_limit * (1.0 + 1e-9))
        clipped = np.clip(tau, -self._torque_limit, self._torque_limit)
        value.set_value(
            (
                clipped,
                np.array([float(saturated)]),
                result.active.astype(float),
                result.position_active.astype(float),
                result.rate_active.astype(float),
            )
        )

    def _update(self, context: Context, state: State) -> None:
        state.get_mutable_discrete_state(self._last).SetFromVector(
            after_tick(self._result.Eval(context)[0])
        )
