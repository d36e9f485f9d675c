"""The torque applied at the last tick, as the systems that bound the torque
rate keep it (``JointLimits``' rate rows, ``TorqueRateLimiter``).

Their discrete state is ``[started, last output (n)]``: ``started`` is 0
until their first periodic update (a controller that takes over has no last
torque of its own), then 1 with the output of that tick (``after_tick``).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, InputPort

from singularity_osc.systems.validation import eval_finite


def last_applied(
    applied: InputPort, context: Context, state: np.ndarray
) -> np.ndarray | None:
    """The torque applied at the last tick: the ``applied`` port when it is
    connected (read and checked at every tick, the first included), else
    the system's own last output; None before the first tick."""
    if applied.HasValue(context):
        torque = eval_finite(applied, context)
    else:
        torque = state[1:]
    return torque if state[0] >= 0.5 else None


def after_tick(output: np.ndarray) -> np.ndarray:
    """The state that a tick with ``output`` leaves: ``[1, output]``."""
    return np.concatenate(([1.0], output))
