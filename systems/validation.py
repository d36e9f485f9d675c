"""Input checks shared by the systems: bad values fail loudly, naming the port."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, InputPort

from singularity_osc.core.robot_quantities import RobotQuantities
from singularity_osc.core.validation import all_finite


def _system_name(port: InputPort) -> str:
    system = port.get_system()
    return system.get_name() or type(system).__name__


def eval_finite(port: InputPort, context: Context) -> np.ndarray:
    """``port.Eval(context)`` for a vector port, refusing NaN and infinity.

    Raises:
        ValueError: naming the system and the port, and the offending entries.
    """
    value = port.Eval(context)
    if not all_finite(value):
        bad = np.flatnonzero(~np.isfinite(value))
        raise ValueError(
            f"{_system_name(port)}: input port '{port.get_name()}' has non-finite "
            f"entries at {bad.tolist()}: {value[bad].tolist()}"
        )
    return value


def eval_robot_quantities(
    port: InputPort, context: Context, num_joints: int | None = None
) -> RobotQuantities:
    """``port.Eval(context)`` for a ``robot_quantities`` port (read-only).

    Args:
        num_joints: the number of joints the system was made for, or None
            (any).

    Raises:
        ValueError: naming the system and the port, if the value is not a
            ``RobotQuantities`` (of ``num_joints`` joints).
    """
    rq = port.Eval(context)
    if not isinstance(rq, RobotQuantities):
        raise ValueError(
            f"{_system_name(port)}: input port '{port.get_name()}' must carry "
            f"RobotQuantities, got {type(rq).__name__}"
        )
    if num_joints is not None and rq.num_joints != num_joints:
        raise ValueError(
            f"{_system_name(port)}: input port '{port.get_name()}' has "
            f"{rq.num_joints} joints, expected {num_joints}"
        )
    return rq


def eval_finite_pose(port: InputPort, context: Context) -> RigidTransform:
    """``port.Eval(context)`` for a ``RigidTransform`` port, refusing bad poses.

    pydrake's release build does not check a ``RotationMatrix`` on
    construction, so a non-orthonormal or NaN rotation can reach a port.

    Raises:
        ValueError: naming the system and the port, if the translation is not
            finite or the rotation is not a valid rotation matrix.
    """
    X = port.Eval(context)
    if not (np.isfinite(X.translation()).all() and X.rotation().IsValid()):
        raise ValueError(
            f"{_system_name(port)}: input port '{port.get_name()}' is not a "
            "finite rigid transform with an orthonormal rotation: "
            f"{X.GetAsMatrix34().tolist()}"
        )
    return X


def eval_typed(port: InputPort, context: Context, expected: type | tuple, what: str):
    """``port.Eval(context)`` for an abstract port carrying ``expected``.

    Raises:
        ValueError: naming the system, the port and ``what`` it must carry.
    """
    value = port.Eval(context)
    if not isinstance(value, expected):
        raise ValueError(
            f"{_system_name(port)}: input port '{port.get_name()}' must carry "
            f"{what}, got {type(value).__name__}"
        )
    return value
