"""A classification's singular directions.

``SingularDirection`` and ``Classification`` are what ``core.classification``
returns; ``per_slot`` and ``slot_directions`` lay them out by slot, as the
classifier's vector outputs do.
"""

from __future__ import annotations

import dataclasses

import numpy as np

TYPE1 = 1
TYPE2 = 2
NUM_TASK_DIRECTIONS = 6


@dataclasses.dataclass(eq=False)
class SingularDirection:
    """One singular direction of the task.

    Attributes:
        slot: stable index (0-5) that follows the direction across ticks.
        kind: ``TYPE1`` or ``TYPE2``.
        sigma: its singular value ``u^T J v`` (>= 0).
        lam: lambda_i, the eigenvalue of ``Lambda^-1`` matched to this
            direction (``core.classification``), used by eq. (17) and the
            blends.
        d_s: ``u^T (v^T H v)`` (eq. 7), sign aligned with ``u``, ``v``.
        u: unit task direction (6, ``[v; w]``), the lost direction.
        v: unit joint direction (n), the singular joint space basis vector.
        grad_sigma: ``u^T H v`` (n), the gradient of sigma (eq. 15); u and v
            are signed so that ``sigma = u^T J v >= 0``.
        degenerate: found by the search of ``core.degenerate``.
        at_zero: its singular value is zero (below ``zero_tolerance *
            sigma_1``): u and v are not paired by J, and every motion along
            v leaves the singularity.
    """

    slot: int
    kind: int
    sigma: float
    lam: float
    d_s: float
    u: np.ndarray
    v: np.ndarray
    grad_sigma: np.ndarray
    degenerate: bool = False
    at_zero: bool = False
    lam_dir: float = 0.0  # u^T Lambda^-1 u (a diagnostic, >= lam)


@dataclasses.dataclass(eq=False)
class Classification:
    """``classify``'s answer at one tick.

    Attributes:
        sigma: (6) singular values of J, decreasing.
        lambda_dir: (6) ``u_i^T Lambda^-1 u_i`` of the SVD directions (a
            diagnostic: the test uses ``eigenvalues``).
        singular_mask: (6) bool, per SVD direction (column of U), whether it
            is in the singular set.
        directions: the singular directions, ordered by slot.
        lambda_min: the neighbourhood threshold used (the Type 1 strategy
            scales its speed by ``lambda / lambda_min``, eq. 17).
    """

    sigma: np.ndarray
    lambda_dir: np.ndarray
    singular_mask: np.ndarray
    directions: tuple[SingularDirection, ...]
    lambda_min: float
    eigenvalues: np.ndarray | None = None  # of Lambda^-1, ascending

    @property
    def in_neighbourhood(self) -> bool:
        return bool(self.directions)


def per_slot(directions, field) -> np.ndarray:
    """``field(d)`` of each direction at its slot (6); 0 for empty slots."""
    out = np.zeros(NUM_TASK_DIRECTIONS)
    for d in directions:
        out[d.slot] = field(d)
    return out


def slot_directions(directions) -> np.ndarray:
    """``u_s`` of slots 0-5 in turn (36); zeros for an empty slot."""
    out = np.zeros((NUM_TASK_DIRECTIONS, 6))
    for d in directions:
        out[d.slot] = d.u
    return out.ravel()
