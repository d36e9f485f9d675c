"""Gravity compensation: the torque that holds the robot where it is."""

from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from singularity_osc.core.kinematics import gravity_torque
from singularity_osc.systems.validation import eval_finite


class GravityCompensation(LeafSystem):
    """``actuation = g(q)``, the gravity term of eq. (2).

    .. pydrake_system::

        name: GravityCompensation
        input_ports:
        - estimated_state
        output_ports:
        - actuation

    Ports:
        estimated_state: ``[q; v]`` (2n) of the robot.
        actuation: joint torques (n) [N m], direct feedthrough from
            ``estimated_state``.

    Args:
        plant: a finalized plant holding only the robot (its own copy: the
            system keeps a private context of it).
    """

    def __init__(self, plant: MultibodyPlant):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("GravityCompensation: the plant must be finalized")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        n = plant.num_positions()
        self._estimated_state = self.DeclareVectorInputPort(
            "estimated_state", plant.num_multibody_states()
        )
        self._n = n
        self.DeclareVectorOutputPort(
            "actuation",
            plant.num_actuators(),
            self._calc_actuation,
            prerequisites_of_calc={self._estimated_state.ticket()},
        )

    def get_input_port_estimated_state(self):
        return self._estimated_state

    def get_output_port_actuation(self):
        return self.get_output_port(0)

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        x = eval_finite(self._estimated_state, context)
        self._plant.SetPositions(self._plant_context, x[: self._n])
        output.SetFromVector(gravity_torque(self._plant, self._plant_context))
