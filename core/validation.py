"""Parameter checks shared by the parameter dataclasses of ``core``."""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from singularity_osc.core.compiled import VECTOR, jit


@jit((VECTOR,))
def _all_finite(x) -> bool:
    for value in x:
        if not math.isfinite(value):
            return False
    return True


def all_finite(x: np.ndarray) -> bool:
    """Whether every entry of ``x`` is finite: a compiled loop for the 1-D
    float arrays that ports give (every input port of every system is checked
    every tick: 0.5 us a call against 2.3 for numpy's ``isfinite(x.sum())``,
    measured), numpy for anything else."""
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype.kind == "f":
        return _all_finite(x)
    return bool(np.all(np.isfinite(x)))


def is_finite_real(value) -> bool:
    """Whether ``value`` is a finite real number (a bool is not one)."""
    return (
        not isinstance(value, bool)
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
    )


def require_positive(owner: str, name: str, value) -> float:
    """``value`` as a float when it is a real number (not a bool), finite and
    strictly positive.

    Raises:
        ValueError: naming ``owner.name`` and the value.
    """
    if not is_finite_real(value) or value <= 0.0:
        raise ValueError(
            f"{owner}.{name} must be a positive finite number, got {value!r}"
        )
    return float(value)


def require_positive_fields(obj, names=None, owner: str | None = None) -> None:
    """``require_positive`` on the dataclass fields ``names`` of ``obj``
    (default: all of them)."""
    owner = owner or type(obj).__name__
    for name in names or [f.name for f in dataclasses.fields(obj)]:
        require_positive(owner, name, getattr(obj, name))


def require_positive_vector(owner: str, name: str, value, size=None) -> np.ndarray:
    """``value`` as a float vector (of ``size`` entries, when given) whose
    entries are all finite and strictly positive.

    Raises:
        ValueError: naming ``owner: name`` and, for bad entries, the values.
    """
    x = np.asarray(value, dtype=float)
    if x.ndim != 1 or (size is not None and len(x) != size):
        raise ValueError(f"{owner}: {name} must be a vector of {size or 'n'} values")
    if not np.all(np.isfinite(x) & (x > 0)):
        raise ValueError(f"{owner}: {name} must be positive, got {x.tolist()}")
    return x
