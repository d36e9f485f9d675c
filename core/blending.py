"""The smooth blending function ``w_beta`` of eq. (17)."""

from __future__ import annotations

import math

import numpy as np

# Below this beta the first-order series of w_beta in beta is exact to double
# precision (its error is O(beta^2)); it also avoids the numerator underflowing
# to zero for subnormal beta.
_SERIES_BETA = 1e-9


def blend(x, beta: float):
    """``w_beta(x) = (1 - exp(-beta sin(pi x / 2))) / (1 - exp(-beta))``, eq. (17).

    A smooth, increasing map of [0, 1] onto [0, 1] with ``w(0) = 0`` and
    ``w(1) = 1``; x is clamped to [0, 1] first. Larger beta rises faster near
    x = 0; as beta -> 0 it tends to ``sin(pi x / 2)``. Written with ``expm1``
    so that small beta loses no precision (the raw form is 0 / 0 in the limit).

    Args:
        x: a scalar or an array (any shape). NaN entries give NaN.
        beta: the blending coefficient, positive and finite.

    Returns:
        A float for a scalar x, otherwise an array of x's shape.

    Raises:
        ValueError: beta is not a positive finite number.
    """
    beta_value = float(beta)
    if not math.isfinite(beta_value) or beta_value <= 0.0:
        raise ValueError(f"beta must be a positive finite number, got {beta!r}")
    if isinstance(x, float | int) and beta_value >= _SERIES_BETA:
        # Scalar fast path (the strategies call it per direction and tick).
        if x != x:
            return math.nan
        s = math.sin(0.5 * math.pi * min(max(float(x), 0.0), 1.0))
        return math.expm1(-beta_value * s) / math.expm1(-beta_value)
    s = np.sin(0.5 * np.pi * np.clip(np.asarray(x, dtype=float), 0.0, 1.0))
    if beta_value < _SERIES_BETA:
        w = s + 0.5 * beta_value * s * (1.0 - s)
    else:
        w = np.expm1(-beta_value * s) / np.expm1(-beta_value)
    return float(w) if w.ndim == 0 else w
