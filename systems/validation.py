"""Input checks shared by the systems: bad values fail loudly, naming the port."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, InputPort


def eval_finite(port: InputPort, context: Context) -> np.ndarray:
    """``port.Eval(context)`` for a vector port, refusing NaN and infinity.

    Raises:
        ValueError: naming the system and the port, and the offending entries.
    """
    value = port.Eval(context)
    if not np.all(np.isfinite(value)):
        bad = np.flatnonzero(~np.isfinite(value))
        raise ValueError(
            f"{port.get_system().get_name() or type(port.get_system()).__name__}: "
            f"input port '{port.get_name()}' has non-finite entries at {bad.tolist()}: "
            f"{value[bad].tolist()}"
        )
    return value


def require_positive(name: str, value: float) -> float:
    """Validates a strictly positive, finite scalar parameter."""
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value
