"""Task-frame kinematics and joint-space dynamics from a ``MultibodyPlant``.

Plain functions on a plant and a context whose positions and velocities the
caller has set; no Diagram is needed. Row order and signs follow
``core.conventions``: Jacobians and task vectors are ``[v; w]`` in world.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import Context

from singularity_osc.core.conventions import DRAKE_TO_TASK_ROWS

_ORIGIN = np.zeros(3)


def task_pose(plant: MultibodyPlant, context: Context, frame: Frame) -> RigidTransform:
    """``X_WT``: pose of the task frame in world."""
    return frame.CalcPoseInWorld(context)


def task_jacobian(plant: MultibodyPlant, context: Context, frame: Frame) -> np.ndarray:
    """Geometric Jacobian of the task frame (6 x nv), rows ``[v; w]`` in world.

    ``J @ v`` is the translational velocity of the frame's origin followed by
    its angular velocity.
    """
    J_WT = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        frame,
        _ORIGIN,
        plant.world_frame(),
        plant.world_frame(),
    )
    return J_WT[DRAKE_TO_TASK_ROWS, :]


def task_bias_acceleration(
    plant: MultibodyPlant, context: Context, frame: Frame
) -> np.ndarray:
    """``Jdot v`` (6-vector, ``[a; alpha]`` in world): the task acceleration
    at zero joint acceleration."""
    A_bias = plant.CalcBiasSpatialAcceleration(
        context,
        JacobianWrtVariable.kV,
        frame,
        _ORIGIN,
        plant.world_frame(),
        plant.world_frame(),
    )
    return A_bias.get_coeffs()[list(DRAKE_TO_TASK_ROWS)]


def mass_matrix(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """Joint-space mass matrix ``A(q)`` (includes reflected rotor inertia)."""
    return plant.CalcMassMatrix(context)


def gravity_torque(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """``g(q)`` of eq. (2): the joint torque that holds the robot still."""
    return -plant.CalcGravityGeneralizedForces(context)


def coriolis_torque(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """``b(q, qd)`` of eq. (2): Coriolis and centrifugal terms ``C(q, qd) qd``."""
    return plant.CalcBiasTerm(context)
