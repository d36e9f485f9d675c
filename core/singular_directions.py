"""A classification's singular directions, and how the classifier stores them.

``SingularDirection`` and ``Classification`` are what ``core.classification``
returns; ``DirectionsLayout`` packs a tuple of directions into the flat
vector that ``SingularityClassifier`` keeps as its memory (discrete state:
Drake's vector state is cheap to copy, and a periodic discrete update runs
in the same phase as a discrete plant's step) and unpacks it again.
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


class DirectionsLayout:
    """How a tuple of ``SingularDirection`` is stored in a flat vector (the
    classifier's discrete state: Drake's vector state is cheap to copy).

    One record per slot, ``[active, kind, sigma, lambda, d_s, degenerate,
    at_zero, lam_dir, u (6), v (n), grad_sigma (n)]``.

    Args:
        num_joints: n, the robot's number of joints.
    """

    SCALARS = 8

    def __init__(self, num_joints: int):
        self.n = num_joints
        self.record = self.SCALARS + 6 + 2 * num_joints
        self.size = NUM_TASK_DIRECTIONS * self.record

    def pack(self, directions) -> np.ndarray:
        x = np.zeros(self.size)
        r0 = self.SCALARS
        for d in directions:
            r = x[d.slot * self.record :][: self.record]
            r[:r0] = (
                1.0,
                d.kind,
                d.sigma,
                d.lam,
                d.d_s,
                d.degenerate,
                d.at_zero,
                d.lam_dir,
            )
            r[r0 : r0 + 6] = d.u
            r[r0 + 6 : r0 + 6 + self.n] = d.v
            r[r0 + 6 + self.n :] = d.grad_sigma
        return x

    def unpack(self, x: np.ndarray) -> tuple[SingularDirection, ...]:
        records = x.reshape(NUM_TASK_DIRECTIONS, self.record)
        r0, n = self.SCALARS, self.n
        return tuple(
            SingularDirection(
                slot=slot,
                kind=int(r[1]),
                sigma=float(r[2]),
                lam=float(r[3]),
                d_s=float(r[4]),
                u=r[r0 : r0 + 6].copy(),
                v=r[r0 + 6 : r0 + 6 + n].copy(),
                grad_sigma=r[r0 + 6 + n :].copy(),
                degenerate=bool(r[5]),
                at_zero=bool(r[6]),
                lam_dir=float(r[7]),
            )
            for slot, r in enumerate(records)
            if r[0] == 1.0
        )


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
