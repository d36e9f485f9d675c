"""The singularity classifier (paper section 2.1, eqs. 5-11) as a LeafSystem."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    LeafSystem,
    State,
    ValueProducer,
)

from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.classification_blend import (
    ClassifierMemory,
    TickClassification,
    classify_tick,
)
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.singular_directions import (
    NUM_TASK_DIRECTIONS,
    per_slot,
    slot_directions,
)
from singularity_osc.core.strategy_weights import WeightParams, weight_of
from singularity_osc.core.validation import require_positive
from singularity_osc.systems.validation import eval_robot_quantities


class SingularityClassifier(LeafSystem):
    """Decides the singular neighbourhood from the eigenvalues of
    ``Lambda^-1``, splits the task with the SVD of J, labels each singular
    direction Type 1 or Type 2 and gives it its strategy weight (paper
    section 2.1; ``core.classification`` and ``core.classification_blend``).

    .. pydrake_system::

        name: SingularityClassifier
        input_ports:
        - robot_quantities
        output_ports:
        - classification
        - in_neighbourhood
        - singular_types
        - singular_sigma
        - singular_lambda
        - singular_d_s
        - singular_weights
        - singular_directions

    Ports:
        robot_quantities: abstract ``RobotQuantities`` from ``RobotModel``.
        classification: abstract ``TickClassification``: the corners'
            classifications (directions with slot, type, sigma, lambda, d_s,
            u_s, v_s, grad sigma), their shares, task splits (eq. 6), Type 1
            shares and strategy weights, and the weight of each eigenvalue
            rank. What the strategies, the task command and the torque law
            read.
        in_neighbourhood: (1) 1.0 inside the singular neighbourhood.
        singular_types: (6) per slot, of the primary classification: 0 (no
            direction), 1 (Type 1), 2 (Type 2).
        singular_sigma, singular_lambda, singular_d_s: (6) per slot.
        singular_weights: (6) per slot, the strategy weight w (0: the
            full-task law, 1: the strategy).
        singular_directions: (36) ``u_s`` (6, ``[v; w]``) of slots 0-5 in
            turn; zeros for an empty slot.

    Every output has direct feedthrough from ``robot_quantities``: it is
    this tick's classification, computed once (one cache entry) from the
    current quantities and the memory of last tick's (abstract state, a
    ``ClassifierMemory``: each corner's directions, for hysteresis, sign
    alignment, stable slots and warm starts, and the rank weights). A
    periodic unrestricted update at ``control_period`` stores the
    classification as the memory. It is unrestricted because a discrete
    ``MultibodyPlant`` with sampled output ports (Drake's default) steps in
    an unrestricted update too: both then see the state of tick k, so the
    classification that the torque of tick k uses is the one that tick k
    stores, computed once (a discrete update would see the plant's next
    state and classify again). To evaluate the outputs for a fixed input,
    just evaluate them; a ``Simulator`` of this system advances the memory.

    Args:
        num_joints: n, the robot's number of joints.
        params: thresholds (validated by ``ClassifierParams``).
        weights: the strategy weight schedules.
        control_period: [s] period of the update (the paper's 1 kHz), also
            the dt of the weights' rate bound.
    """

    def __init__(
        self,
        num_joints: int,
        params: ClassifierParams | None = None,
        weights: WeightParams | None = None,
        control_period: float = CONTROL_PERIOD,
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
        self._weights = weights if weights is not None else WeightParams()
        if not isinstance(self._weights, WeightParams):
            raise ValueError("SingularityClassifier: weights must be WeightParams")
        require_positive("SingularityClassifier", "control_period", control_period)
        self._n = int(num_joints)
        self._dt = float(control_period)
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._memory = self.DeclareAbstractState(
            AbstractValue.Make(ClassifierMemory.empty())
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        self._tick = self.DeclareCacheEntry(
            "tick",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_tick
            ),
            prerequisites_of_calc={
                self.abstract_state_ticket(self._memory),
                self._robot_quantities.ticket(),
            },
        )
        from_tick = {self._tick.ticket()}
        self._classification = self.DeclareAbstractOutputPort(
            "classification",
            lambda: AbstractValue.Make(object()),
            lambda c, v: v.set_value(self._tick.Eval(c)),
            prerequisites_of_calc=from_tick,
        )

        def slots(field):
            return lambda c, out: out.SetFromVector(
                per_slot(self._tick.Eval(c).classification.directions, field)
            )

        def weight(c, out):
            tick = self._tick.Eval(c)
            out.SetFromVector(
                per_slot(
                    tick.classification.directions,
                    lambda d: weight_of(tick.rank_weights, tick.eigenvalues, d.lam),
                )
            )

        vectors = [
            (
                "in_neighbourhood",
                1,
                lambda c, o: o.SetAtIndex(0, self._tick.Eval(c).in_neighbourhood),
            ),
            ("singular_types", 6, slots(lambda d: d.kind)),
            ("singular_sigma", 6, slots(lambda d: d.sigma)),
            ("singular_lambda", 6, slots(lambda d: d.lam)),
            ("singular_d_s", 6, slots(lambda d: d.d_s)),
            ("singular_weights", 6, weight),
            (
                "singular_directions",
                NUM_TASK_DIRECTIONS * 6,
                lambda c, o: o.SetFromVector(
                    slot_directions(self._tick.Eval(c).classification.directions)
                ),
            ),
        ]
        self._vector_ports = {
            name: self.DeclareVectorOutputPort(
                name, size, calc, prerequisites_of_calc=from_tick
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

    def get_output_port_in_neighbourhood(self):
        return self._vector_ports["in_neighbourhood"]

    def get_output_port_singular_types(self):
        return self._vector_ports["singular_types"]

    def get_output_port_singular_sigma(self):
        return self._vector_ports["singular_sigma"]

    def get_output_port_singular_lambda(self):
        return self._vector_ports["singular_lambda"]

    def get_output_port_singular_d_s(self):
        return self._vector_ports["singular_d_s"]

    def get_output_port_singular_weights(self):
        return self._vector_ports["singular_weights"]

    def get_output_port_singular_directions(self):
        return self._vector_ports["singular_directions"]

    def classification(self, context: Context) -> TickClassification:
        """This tick's classification in ``context`` (this system's)."""
        return self._tick.Eval(context)

    def memory(self, context: Context) -> ClassifierMemory:
        """The memory (last tick's classification) held in ``context``."""
        return context.get_abstract_state(self._memory).get_value()

    def _calc_tick(self, context: Context, value: AbstractValue) -> None:
        rq = eval_robot_quantities(self._robot_quantities, context, self._n)
        value.set_value(
            classify_tick(
                rq, self._params, self._weights, self.memory(context), self._dt
            )
        )

    def _update(self, context: Context, state: State) -> None:
        memory = self._tick.Eval(context).memory()
        state.get_mutable_abstract_state(self._memory).set_value(memory)
