"""Every configuration-dependent quantity, once per control tick."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame
from pydrake.systems.framework import Context, LeafSystem, ValueProducer

from singularity_osc.core.robot_quantities import (
    RobotQuantities,
    compute_robot_quantities,
)
from singularity_osc.systems.validation import eval_finite


class RobotModel(LeafSystem):
    """Evaluates ``RobotQuantities`` (pose and velocity of the task frame, J,
    ``Jdot v``, A with its Cholesky factor and inverse, gravity and Coriolis
    terms, the kinematic Hessian, the SVD of J, ``Lambda^-1`` and its
    eigenvalues) from the estimated state, and hands them on.

    .. pydrake_system::

        name: RobotModel
        input_ports:
        - estimated_state
        output_ports:
        - robot_quantities
        - singular_values
        - lambda_per_direction

    Ports:
        estimated_state: ``[q; v]`` (2n) of the robot.
        robot_quantities: abstract ``RobotQuantities`` (read-only: every
            consumer receives the same object).
        singular_values: (6) singular values of J, decreasing.
        lambda_per_direction: (6) lambda_i of each SVD direction (column i
            of U, sigma decreasing): the eigenvalue of ``Lambda^-1`` of the
            same rank (the smallest singular value gets the smallest
            eigenvalue), what the neighbourhood test compares with
            ``lambda_min`` (paper section 2.1).

    All outputs have direct feedthrough from ``estimated_state`` only. The
    quantities live in one cache entry keyed to ``estimated_state``: however
    many systems read them, they are computed once per state. Downstream
    systems share this one abstract output instead of recomputing (see
    ``singularity-osc bench``, section "sharing", for the measured costs of
    both designs).

    Args:
        plant: a finalized plant holding only the robot (the system keeps a
            private context of it), e.g. from ``make_robot_plant``.
        task_frame: the task frame, a frame of ``plant``.
    """

    def __init__(self, plant: MultibodyPlant, task_frame: Frame):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("RobotModel: the plant must be finalized")
        if task_frame.GetParentPlant() is not plant:
            raise ValueError(
                f"RobotModel: task frame '{task_frame.name()}' does not belong "
                "to the given plant"
            )
        self._plant = plant
        self._frame = task_frame
        self._plant_context = plant.CreateDefaultContext()
        self._estimated_state = self.DeclareVectorInputPort(
            "estimated_state", plant.num_multibody_states()
        )
        self._quantities = self.DeclareCacheEntry(
            "robot_quantities",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone,
                calc=self._calc_quantities,
            ),
            prerequisites_of_calc={self._estimated_state.ticket()},
        )
        self._robot_quantities = self.DeclareAbstractOutputPort(
            "robot_quantities",
            lambda: AbstractValue.Make(object()),
            self._calc_output,
            prerequisites_of_calc={self._quantities.ticket()},
        )
        self._singular_values = self.DeclareVectorOutputPort(
            "singular_values",
            6,
            lambda context, out: out.SetFromVector(self.quantities(context).sigma),
            prerequisites_of_calc={self._quantities.ticket()},
        )
        self._lambda = self.DeclareVectorOutputPort(
            "lambda_per_direction",
            6,
            lambda context, out: out.SetFromVector(
                self.quantities(context).eigenvalues[::-1]
            ),
            prerequisites_of_calc={self._quantities.ticket()},
        )

    def get_input_port_estimated_state(self):
        return self._estimated_state

    def get_output_port_robot_quantities(self):
        return self._robot_quantities

    def get_output_port_singular_values(self):
        return self._singular_values

    def get_output_port_lambda_per_direction(self):
        return self._lambda

    def quantities(self, context: Context) -> RobotQuantities:
        """The cached ``RobotQuantities`` of ``context`` (this system's)."""
        return self._quantities.Eval(context)

    def _calc_quantities(self, context: Context, value: AbstractValue) -> None:
        x = eval_finite(self._estimated_state, context)
        self._plant.SetPositionsAndVelocities(self._plant_context, x)
        value.set_value(
            compute_robot_quantities(
                self._plant, self._plant_context, self._frame, state=x
            )
        )

    def _calc_output(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._quantities.Eval(context))
