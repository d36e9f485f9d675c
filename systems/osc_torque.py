"""The operational space torque law (eq. 14) and its baselines, as a system."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State, ValueProducer

from singularity_osc.core import osc
from singularity_osc.core.classification_blend import TickClassification
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.jparse_law import JParseParams, jparse_acceleration
from singularity_osc.core.strategies import strategy_gamma
from singularity_osc.core.validation import require_positive
from singularity_osc.systems.validation import (
    eval_finite,
    eval_robot_quantities,
    eval_typed,
)


class OscTorque(LeafSystem):
    """Joint torques from the task command, the strategies' tasks, gravity
    and Coriolis compensation and, for a redundant arm, a joint posture task.

    ``variant`` selects the law (``core.osc``):

    - ``"paper"``: outside the singular neighbourhood the full-task OSC;
      inside, eq. (14) blended at its borders
      (``core.osc.blended_paper_acceleration``): per singular direction the
      strategies' value (Type 1 and Type 2 blended by the direction's Type 1
      share) weighed by the direction's strategy weight w against the
      full-task law's, the rows nested by decreasing singular value; with
      several classifications (a degenerate cluster forming or splitting)
      their laws blended by their shares.
    - ``"plain"``: the full-task OSC everywhere with ``Lambda = (J A^-1
      J^T)^-1``: the paper's "without strategy".
    - ``"damped"``: the full-task OSC with the eigenvalues of ``Lambda^-1``
      floored at ``params.damped_lambda_min`` (``core.osc.damped_inertia``).
    - ``"jparse"``: J-PARSE's singularity-robust inverse (the authors'
      ``jparse-robotics`` package) on the same task command, ``qdd = J_P
      (F* - Jdot v)``, the posture in J-PARSE's null space
      (``core.jparse_law``, whose docstring gives the law, its gains and
      how it is fitted to this loop).

    Each gives a joint acceleration ``qdd``; for n > 6 the posture task
    (``core.osc.posture_acceleration``) is added in the null space of
    everything above it; the torque is ``A qdd + b + g`` (eq. 2). It is not
    clipped here: the constraint layer (``JointLimits``) keeps it inside the
    torque, velocity and position limits.

    .. pydrake_system::

        name: OscTorque
        input_ports:
        - robot_quantities
        - task_command
        - classification
        - type1_tasks
        - type2_tasks
        output_ports:
        - torque_command
        - posture_torque

    Ports:
        robot_quantities: abstract ``RobotQuantities``.
        task_command: (6) unit-mass task command F* ``[v; w]`` [m/s^2,
            rad/s^2]: ``TaskCommand.exit_task_command`` (with the exit
            transitions).
        classification: abstract ``TickClassification`` (paper only; the
            baselines leave it, and the two below, unconnected).
        type1_tasks, type2_tasks: the strategies' tasks (paper only).
        torque_command: (n) [N m] the task law's torque.
        posture_torque: (n) [N m] the part of ``torque_command`` that is the
            posture task, ``A N qdd_posture`` (summed over the blended laws
            with their shares, as in the torque); 0 for n <= 6. Connected
            to ``JointLimits``' ``posture_torque`` input, it lets the
            constraint layer scale the posture, the lowest priority, before
            the task where a bound binds.

    Both outputs have direct feedthrough from every input. State: the
    posture task's speed limit, ramped from 0 to ``posture_v_max`` at
    ``posture_ramp`` by a periodic unrestricted update at ``control_period``
    (a start far from the nominal posture does not step the torque).

    Args:
        num_joints: n.
        variant: ``"paper"``, ``"plain"``, ``"damped"`` or ``"jparse"``.
        params: ``OscParams`` (posture gains, damped floor).
        jparse_params: ``JParseParams`` (``"jparse"`` only).
        q_nominal: posture target (n) [rad] (used when n > 6).
        control_period: [s].
    """

    def __init__(
        self,
        num_joints: int,
        q_nominal,
        *,
        variant: str = "paper",
        params: osc.OscParams | None = None,
        jparse_params: JParseParams | None = None,
        control_period: float = CONTROL_PERIOD,
    ):
        super().__init__()
        if variant not in osc.VARIANTS:
            raise ValueError(
                f"OscTorque: variant must be one of {osc.VARIANTS}, got {variant!r}"
            )
        require_positive("OscTorque", "control_period", control_period)
        self._variant = variant
        self._params = params if params is not None else osc.OscParams()
        self._jparse = jparse_params if jparse_params is not None else JParseParams()
        n = int(num_joints)
        self._n = n
        self._dt = float(control_period)
        self._q_nominal = np.asarray(q_nominal, dtype=float)
        if self._q_nominal.shape != (n,) or not np.all(np.isfinite(self._q_nominal)):
            raise ValueError(f"OscTorque: q_nominal must be {n} finite numbers")
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._task_command = self.DeclareVectorInputPort("task_command", 6)
        # Every variant has the same ports, so that a diagram can be rewired
        # from one variant to another; only "paper" reads the last three.
        self._classification = self.DeclareAbstractInputPort(
            "classification", AbstractValue.Make(object())
        )
        self._type1 = self.DeclareAbstractInputPort(
            "type1_tasks", AbstractValue.Make(())
        )
        self._type2 = self.DeclareAbstractInputPort(
            "type2_tasks", AbstractValue.Make(())
        )
        self._posture_speed = self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        inputs = [self._robot_quantities, self._task_command]
        if variant == "paper":
            inputs += [self._classification, self._type1, self._type2]
        tickets = {p.ticket() for p in inputs}
        tickets.add(self.discrete_state_ticket(self._posture_speed))
        # (torque, posture torque), computed together.
        self._law = self.DeclareCacheEntry(
            "law",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_law
            ),
            prerequisites_of_calc=tickets,
        )
        from_law = {self._law.ticket()}
        self._torque = self.DeclareVectorOutputPort(
            "torque_command",
            n,
            lambda c, o: o.SetFromVector(self._law.Eval(c)[0]),
            prerequisites_of_calc=from_law,
        )
        self._posture_torque = self.DeclareVectorOutputPort(
            "posture_torque",
            n,
            lambda c, o: o.SetFromVector(self._law.Eval(c)[1]),
            prerequisites_of_calc=from_law,
        )

    @property
    def variant(self) -> str:
        return self._variant

    def get_input_port_robot_quantities(self):
        return self._robot_quantities

    def get_input_port_task_command(self):
        return self._task_command

    def get_input_port_classification(self):
        return self._classification

    def get_input_port_type1_tasks(self):
        return self._type1

    def get_input_port_type2_tasks(self):
        return self._type2

    def get_output_port_torque_command(self):
        return self._torque

    def get_output_port_posture_torque(self):
        return self._posture_torque

    def _with_posture(self, rq, qdd, N, v_max: float):
        """(qdd with the posture task added, the posture's part (n))."""
        if self._n <= 6:
            return qdd, np.zeros(self._n)
        p = self._params
        posture = N @ osc.posture_acceleration(
            rq.q, rq.v, self._q_nominal, p.posture_kp, p.posture_kv, v_max
        )
        return qdd + posture, posture

    def _tasks(self, context: Context, port, tick: TickClassification):
        tasks = eval_typed(port, context, tuple, "a tuple of SjsTask tuples")
        if tasks and len(tasks) != len(tick.corners):
            raise ValueError(
                f"{self.get_name() or 'OscTorque'}: input port "
                f"'{port.get_name()}' has {len(tasks)} corners, the "
                f"classification {len(tick.corners)}"
            )
        return tasks

    def _paper(self, context, rq, a, v_max):
        tick = eval_typed(
            self._classification, context, TickClassification, "a TickClassification"
        )
        if not tick.classification.directions:
            qdd, N = osc.baseline_acceleration(rq, a, osc.plain_inertia(rq))
            return self._with_posture(rq, qdd, N, v_max)
        type1 = self._tasks(context, self._type1, tick)
        type2 = self._tasks(context, self._type2, tick)
        qdd = np.zeros(self._n)
        posture = np.zeros(self._n)
        for k, corner in enumerate(tick.corners):
            if corner.share <= 0.0:
                continue
            if corner.split is None:  # no direction in this corner
                qdd_c, N = osc.baseline_acceleration(rq, a, osc.plain_inertia(rq))
            else:
                gamma = np.array(
                    [
                        strategy_gamma(s, t1, t2)
                        for s, t1, t2 in zip(
                            corner.type1_shares, type1[k], type2[k], strict=True
                        )
                    ]
                )
                qdd_c, N, _ = osc.blended_paper_acceleration(
                    rq, corner.split, a, gamma, corner.weights, corner.order
                )
            qdd_k, posture_k = self._with_posture(rq, qdd_c, N, v_max)
            qdd = qdd + corner.share * qdd_k
            posture = posture + corner.share * posture_k
        return qdd, posture

    def _calc_law(self, context: Context, value: AbstractValue) -> None:
        rq = eval_robot_quantities(self._robot_quantities, context, self._n)
        a = eval_finite(self._task_command, context) - rq.Jdot_v
        v_max = float(context.get_discrete_state(self._posture_speed).value()[0])
        if self._variant == "paper":
            qdd, posture = self._paper(context, rq, a, v_max)
        elif self._variant == "jparse":
            qdd, N = jparse_acceleration(rq.J, a, self._jparse)
            qdd, posture = self._with_posture(rq, qdd, N, v_max)
        else:
            if self._variant == "damped":
                Lambda = osc.damped_inertia(rq, self._params.damped_lambda_min)
            else:
                Lambda = osc.plain_inertia(rq)
            qdd, N = osc.baseline_acceleration(rq, a, Lambda)
            qdd, posture = self._with_posture(rq, qdd, N, v_max)
        value.set_value((rq.A @ qdd + rq.b + rq.g, rq.A @ posture))

    def _update(self, context: Context, state: State) -> None:
        p = self._params
        v = context.get_discrete_state(self._posture_speed).value()[0]
        state.get_mutable_discrete_state(self._posture_speed).SetFromVector(
            [osc.ramped_speed(v, p.posture_v_max, p.posture_ramp, self._dt)]
        )
