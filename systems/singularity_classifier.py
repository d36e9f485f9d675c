"""The singularity classifier (paper section 2.1, eqs. 5-11) as a LeafSystem."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from singularity_osc.core.classification import (
    NUM_TASK_DIRECTIONS,
    Classification,
    ClassifierParams,
    SingularDirection,
    classify_quantities,
    task_split,
)
from singularity_osc.core.robot_quantities import RobotQuantities
from singularity_osc.systems.timing import timed
from singularity_osc.systems.validation import require_positive


class ClassificationLayout:
    """How a ``Classification`` is stored in the classifier's discrete state.

    Header ``[count, mask (6), sigma (6), lambda (6)]``, then one record per
    slot ``[active, kind, sigma, lambda, d_s, degenerate, at_zero, u (6),
    v (n), grad_sigma (n)]``.
    """

    HEADER = 1 + 3 * NUM_TASK_DIRECTIONS
    SCALARS = 7

    def __init__(self, num_joints: int):
        self.n = num_joints
        self.record = self.SCALARS + 6 + 2 * num_joints
        self.size = self.HEADER + NUM_TASK_DIRECTIONS * self.record

    def pack(self, c: Classification) -> np.ndarray:
        x = np.zeros(self.size)
        x[0] = len(c.directions)
        x[1:7] = c.singular_mask
        x[7:13] = c.sigma
        x[13:19] = c.lambda_dir
        for d in c.directions:
            r = x[self.HEADER + d.slot * self.record :][: self.record]
            r[:7] = (1.0, d.kind, d.sigma, d.lam, d.d_s, d.degenerate, d.at_zero)
            r[7:13] = d.u
            r[13 : 13 + self.n] = d.v
            r[13 + self.n :] = d.grad_sigma
        return x

    def unpack(self, x: np.ndarray, lambda_min: float) -> Classification:
        directions = []
        for slot in range(NUM_TASK_DIRECTIONS):
            r = x[self.HEADER + slot * self.record :][: self.record]
            if r[0] != 1.0:
                continue
            directions.append(
                SingularDirection(
                    slot=slot,
                    kind=int(r[1]),
                    sigma=float(r[2]),
                    lam=float(r[3]),
                    d_s=float(r[4]),
                    u=r[7:13].copy(),
                    v=r[13 : 13 + self.n].copy(),
                    grad_sigma=r[13 + self.n :].copy(),
                    degenerate=bool(r[5]),
                    at_zero=bool(r[6]),
                )
            )
        return Classification(
            sigma=x[7:13].copy(),
            lambda_dir=x[13:19].copy(),
            singular_mask=x[1:7] > 0.5,
            directions=tuple(directions),
            lambda_min=lambda_min,
        )

    def slot_field(self, x: np.ndarray, index: int) -> np.ndarray:
        """One scalar of every slot record (0 for inactive slots)."""
        records = x[self.HEADER :].reshape(NUM_TASK_DIRECTIONS, self.record)
        return records[:, index] * records[:, 0]


class SingularityClassifier(LeafSystem):
    """Decides the singular neighbourhood, splits the task with the SVD of J
    and labels each singular direction Type 1 or Type 2 (paper section 2.1;
    the decisions are documented in ``core.classification``).

    .. pydrake_system::

        name: SingularityClassifier
        input_ports:
        - robot_quantities
        output_ports:
        - classification
        - task_split
        - in_neighbourhood
        - singular_values
        - lambda_per_direction
        - singular_types
        - singular_sigma
        - singular_lambda
        - singular_d_s

    Ports:
        robot_quantities: abstract ``RobotQuantities`` from ``RobotModel``.
        classification: abstract ``Classification``: singular values,
            lambda_i, the singular mask and the singular directions (slot,
            type, sigma, lambda, d_s, u_s, v_s, grad sigma = u_s^T H v_s of
            eq. 15).
        task_split: abstract ``TaskSplit`` (eq. 6: U_ns, U_s, V_s, J_ns,
            Lambda_ns, Jbar_ns, N_ns), or None outside the neighbourhood.
        in_neighbourhood: (1) 1.0 inside the singular neighbourhood.
        singular_values, lambda_per_direction: (6) of the SVD directions.
        singular_types: (6) per slot: 0 (no direction), 1 (Type 1), 2
            (Type 2).
        singular_sigma, singular_lambda, singular_d_s: (6) per slot.

    Timing: the classification runs in a periodic discrete update at
    ``control_period`` (and at initialization); its result is the discrete
    state, which the outputs read. Under a discrete ``MultibodyPlant`` with
    sampled output ports (Drake's default) the update at t_k sees the state
    the plant will be actuated from at t_k+1, so the result is not delayed;
    and the classification, with its optimisation, runs once per tick
    however many systems read it. The state also carries last tick's
    directions, used for hysteresis, sign alignment, stable slots and warm
    starts. Only ``task_split`` has direct feedthrough (from
    ``robot_quantities``): it is computed from the current quantities and the
    stored directions. To evaluate the outputs for a fixed input without a
    Simulator, apply the update first, e.g.
    ``context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))``.

    Args:
        num_joints: n, the robot's number of joints.
        params: thresholds (validated by ``ClassifierParams``).
        control_period: [s] period of the update (the paper's 1 kHz).
    """

    def __init__(
        self,
        num_joints: int,
        params: ClassifierParams | None = None,
        control_period: float = 1e-3,
    ):
        super().__init__()
        if int(num_joints) != num_joints or num_joints < 6:
            raise ValueError(
                f"SingularityClassifier: num_joints must be an integer >= 6 "
                f"(a 6-D task), got {num_joints!r}"
            )
        self._params = params if params is not None else ClassifierParams()
        if not isinstance(self._params, ClassifierParams):
            raise ValueError("SingularityClassifier: params must be ClassifierParams")
        require_positive("SingularityClassifier control_period", control_period)
        self._n = int(num_joints)
        self._layout = ClassificationLayout(self._n)
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._state = self.DeclareDiscreteState(self._layout.size)
        self.DeclarePeriodicDiscreteUpdateEvent(control_period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

        state_only = {self.discrete_state_ticket(self._state)}
        self._classification = self.DeclareAbstractOutputPort(
            "classification",
            lambda: AbstractValue.Make(object()),
            self._calc_classification,
            prerequisites_of_calc=state_only,
        )
        self._task_split = self.DeclareAbstractOutputPort(
            "task_split",
            lambda: AbstractValue.Make(object()),
            self._calc_task_split,
            prerequisites_of_calc={
                self.discrete_state_ticket(self._state),
                self._robot_quantities.ticket(),
            },
        )
        L = self._layout

        def header(sl):
            return lambda context, out: out.SetFromVector(self._stored(context)[sl])

        def per_slot(index):
            return lambda context, out: out.SetFromVector(
                L.slot_field(self._stored(context), index)
            )

        vectors = [
            (
                "in_neighbourhood",
                1,
                lambda c, o: o.SetAtIndex(0, self._stored(c)[0] > 0),
            ),
            ("singular_values", 6, header(slice(7, 13))),
            ("lambda_per_direction", 6, header(slice(13, 19))),
            ("singular_types", 6, per_slot(1)),
            ("singular_sigma", 6, per_slot(2)),
            ("singular_lambda", 6, per_slot(3)),
            ("singular_d_s", 6, per_slot(4)),
        ]
        self._vector_ports = {
            name: self.DeclareVectorOutputPort(
                name, size, calc, prerequisites_of_calc=state_only
            )
            for name, size, calc in vectors
        }

    @property
    def params(self) -> ClassifierParams:
        return self._params

    def get_input_port_robot_quantities(self):
        return self._robot_quantities

    def get_output_port_classification(self):
        return self._classification

    def get_output_port_task_split(self):
        return self._task_split

    def get_output_port_in_neighbourhood(self):
        return self._vector_ports["in_neighbourhood"]

    def get_output_port_singular_values(self):
        return self._vector_ports["singular_values"]

    def get_output_port_lambda_per_direction(self):
        return self._vector_ports["lambda_per_direction"]

    def get_output_port_singular_types(self):
        return self._vector_ports["singular_types"]

    def get_output_port_singular_sigma(self):
        return self._vector_ports["singular_sigma"]

    def get_output_port_singular_lambda(self):
        return self._vector_ports["singular_lambda"]

    def get_output_port_singular_d_s(self):
        return self._vector_ports["singular_d_s"]

    def _stored(self, context: Context) -> np.ndarray:
        return context.get_discrete_state(self._state).value()

    def _input(self, context: Context) -> RobotQuantities:
        rq = self._robot_quantities.Eval(context)
        if not isinstance(rq, RobotQuantities):
            raise ValueError(
                f"{self.get_name() or 'SingularityClassifier'}: input port "
                "'robot_quantities' must carry RobotQuantities, got "
                f"{type(rq).__name__}"
            )
        if rq.num_joints != self._n:
            raise ValueError(
                f"{self.get_name() or 'SingularityClassifier'}: input port "
                f"'robot_quantities' has {rq.num_joints} joints, expected {self._n}"
            )
        return rq

    @timed(kind="update")
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        rq = self._input(context)
        # The held classification through the output port: Drake caches its
        # unpacking on the state, so the update and the output share it.
        previous = self._classification.Eval(context)
        result = classify_quantities(rq, self._params, previous.directions)
        discrete_state.set_value(self._state, self._layout.pack(result))

    @timed
    def _calc_classification(self, context: Context, value: AbstractValue) -> None:
        value.set_value(
            self._layout.unpack(self._stored(context), self._params.lambda_min)
        )

    @timed
    def _calc_task_split(self, context: Context, value: AbstractValue) -> None:
        c = self._classification.Eval(context)
        if not c.directions:
            value.set_value(None)
            return
        rq = self._input(context)
        value.set_value(task_split(c, rq.U, rq.J, rq.A_inv, rq.Lambda_inv))
