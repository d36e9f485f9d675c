"""How much of each singular direction the strategies own: the weight w that
blends the full-task law into eq. (14) across the border of the singular
neighbourhood (reading notes section 5b).

The weight belongs to an eigenvalue of ``Lambda^-1`` (rank k: the k-th
smallest), not to a classification's direction, so that every
classification of a tick (``core.classification_blend``) gives the same
weight to the same direction. ``w = 0`` at ``lambda_min`` (there the law is
the full-task OSC, ``core.osc.blended_paper_acceleration``), 1 deep inside.
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses

import numpy as np

from singularity_osc.core.blending import blend
from singularity_osc.core.validation import require_positive_fields


@dataclasses.dataclass
class WeightParams:
    """The schedules of the strategy weight.

    Attributes:
        beta: blend coefficient of both schedules (eq. 17's w_beta; 0.3 is
            close to ``sin(pi x / 2)``).
        inner: the early schedule rises over ``[inner lambda_min,
            lambda_min]``: the full-task law is only used where its inertia
            along the direction is at most ``1 / (inner lambda_min)``.
        entry_time: [s] the applied weight moves toward the early schedule
            by at most ``dt / entry_time`` per tick: a fast crossing (joints
            at their speed limits) blends over at least this long.
        late_inner, late_outer: the late schedule rises over ``[late_inner
            lambda_min, late_outer lambda_min]``; the applied weight never
            falls below it, so the full-task law is never used where its
            inertia exceeds ``1 / (late_inner lambda_min)``.

    Measured on panda_type1's -Y entry (joints at their speed limits, the
    band crossed in 60 ms): band ``[lambda_min / 2, lambda_min]`` with beta 1
    gave 0.91 N m in one tick, ``[lambda_min / 4, lambda_min]`` with beta 0.3
    0.43 N m.
    """

    beta: float = 0.3
    inner: float = 0.25
    entry_time: float = 0.15
    late_inner: float = 0.125
    late_outer: float = 0.5

    def __post_init__(self):
        require_positive_fields(self)
        if not self.inner < 1:
            raise ValueError(f"WeightParams.inner must be < 1, got {self.inner!r}")
        if not self.late_inner < self.late_outer <= 1:
            raise ValueError(
                "WeightParams: need late_inner < late_outer <= 1, got "
                f"{self.late_inner!r}, {self.late_outer!r}"
            )


def entry_weight(
    lam: float, lambda_min: float, beta: float, inner: float = 0.5
) -> float:
    """``w = w_beta(x)``, ``x = (lambda_min - lambda) / ((1 - inner)
    lambda_min)`` clamped to [0, 1] (eq. 17's blend function): 0 at the
    border of the neighbourhood (lambda = lambda_min), 1 from ``inner
    lambda_min`` down."""
    return float(blend((lambda_min - lam) / ((1.0 - inner) * lambda_min), beta))


def rate_bounded_weight(
    previous: float, early: float, late: float, step: float
) -> float:
    """The strategy weight of one eigenvalue rank at this tick.

    It moves toward the early schedule ``early`` by at most ``step`` per
    tick, and is kept inside ``[late, early]`` (``late <= early``). A slow
    crossing follows the early schedule exactly; a fast one blends over at
    least ``1 / step`` ticks as long as the late schedule allows. Continuous
    in time: w changes by at most ``max(step, change of the schedules)`` per
    tick.
    """
    w = previous + min(max(early - previous, -step), step)
    return min(max(w, late), early)


def rank_weights(
    eigenvalues: np.ndarray,
    count: int,
    previous: np.ndarray,
    lambda_min: float,
    params: WeightParams,
    dt: float,
) -> np.ndarray:
    """The weights of the ``count`` smallest eigenvalues of ``Lambda^-1``
    (ascending ``eigenvalues``) at this tick; NaN for the other ranks.

    ``previous``: last tick's (NaN where a rank was not in the singular set:
    it starts on the late schedule).
    """
    out = np.full(len(eigenvalues), np.nan)
    step = dt / params.entry_time
    for k in range(count):
        lam = float(eigenvalues[k])
        early = entry_weight(lam, lambda_min, params.beta, params.inner)
        late = entry_weight(
            lam,
            params.late_outer * lambda_min,
            params.beta,
            params.late_inner / params.late_outer,
        )
        before = float(previous[k])
        out[k] = rate_bounded_weight(
            late if np.isnan(before) else before, early, late, step
        )
    return out


def weight_of(weights: np.ndarray, eigenvalues: np.ndarray, lam: float) -> float:
    """The weight of the direction whose eigenvalue is ``lam``: at a rank's
    eigenvalue, that rank's weight (0 outside the singular set, NaN);
    between two ranks' eigenvalues (a degenerate cluster's direction,
    ``core.classification``), the two weights interpolated linearly in
    lambda, so that the weight is continuous in ``lam``; beyond the first
    or last eigenvalue, the nearest rank's."""
    w = np.nan_to_num(np.asarray(weights, dtype=float), nan=0.0)
    eig = np.asarray(eigenvalues, dtype=float)
    k = int(np.argmin(np.abs(eig - lam)))
    if eig[k] == lam:
        return float(w[k])
    return float(np.interp(lam, eig, w))
