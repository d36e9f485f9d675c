"""One tick's classification as the torque law uses it: up to four
classifications blended where a degenerate cluster forms or splits, the
strategy weight of each direction, the Type 1 share of its value and the task
split (reading notes section 5b).

Why four. A degenerate cluster's directions (the search of
``core.degenerate``: u from the virtual displacement, v from the second-order
form; for a redundant arm's zero cluster, a kernel direction) differ from the
SVD pairs the same singular values give once they separate, so switching the
clustering when a gap grows past ``degeneracy_gap``, or sigma past
``zero_tolerance``, steps the torque (measured: 12.8 N m in one tick on the
Panda from an axes-1-3-7 start, 75 N m on the PUMA's double singularity).
``classify_tick`` classifies with the four corners (narrow | wide gap) x
(narrow | wide zero tolerance) of ``ClassifierParams`` and gives each corner
a share (``corner_shares``) that is 0 exactly where that corner's own
clustering changes; the torque law is the shares' blend of the corners' laws.
Outside the neighbourhood, or with ``blend_classifications`` off, only the
narrow corner is computed.

``TickClassification`` is also what the next tick needs to remember:
``memory()`` gives each corner's directions (hysteresis, signs, slots, warm
starts) and the rank weights.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from singularity_osc.core.blending import blend
from singularity_osc.core.classification import (
    ClassifierParams,
    TickClassifications,
)
from singularity_osc.core.singular_directions import (
    NUM_TASK_DIRECTIONS,
    Classification,
    SingularDirection,
)
from singularity_osc.core.strategy_weights import WeightParams, rank_weights, weight_of
from singularity_osc.core.task_split import TaskSplit, task_split

# (wide gap, wide zero tolerance) of each corner; the first is the narrow one.
CORNERS = ((0, 0), (1, 0), (0, 1), (1, 1))
_TINY = float(np.finfo(float).tiny)


def corner_tolerances(
    params: ClassifierParams, corner: tuple[int, int]
) -> tuple[float, float]:
    """``(degeneracy_gap, zero_tolerance)`` of one corner: the wide gap and /
    or the wide zero tolerance in place of the narrow ones."""
    wide_gap, wide_zero = corner
    return (
        params.wide_degeneracy_gap if wide_gap else params.degeneracy_gap,
        params.wide_zero_tolerance if wide_zero else params.zero_tolerance,
    )


def corner_params(params: ClassifierParams, corner: tuple[int, int]):
    """The ``ClassifierParams`` of one corner (``corner_tolerances``)."""
    gap, zero = corner_tolerances(params, corner)
    return dataclasses.replace(params, degeneracy_gap=gap, zero_tolerance=zero)


def _band_weight(values: np.ndarray, band: tuple[float, float], beta: float) -> float:
    # The smallest over the values; clamped below the band: there the narrow
    # corner agrees with the wide one in its clustering but not in its memory
    # (warm starts, slots), so its weight stays 0 rather than "either".
    if len(values) == 0:
        return 1.0
    lo, hi = band
    if hi <= lo:  # no band: a switch at the threshold
        return float(np.all(values > lo))
    return min(float(blend((v - lo) / (hi - lo), beta)) for v in values)


def split_weights(
    sigma: np.ndarray,
    mask: np.ndarray,
    gaps: tuple[float, float],
    zeros: tuple[float, float],
    beta: float = 1.0,
) -> tuple[float, float]:
    """Weights ``(b_gap, b_zero)`` in [0, 1] of the narrow gap and the narrow
    zero tolerance.

    ``b_gap = w_beta((gap - narrow) / (wide - narrow))`` for the smallest
    adjacent gap of the singular set's singular values (relative to
    sigma_1), ``b_zero`` the same for its smallest singular value. Corner
    (wide gap, .) weighs ``1 - b_gap``, (narrow gap, .) ``b_gap``, (., wide
    zero) ``1 - b_zero``, (., narrow zero) ``b_zero`` (``corner_shares``).
    """
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return 1.0, 1.0
    values = np.sort(sigma[idx]) / max(float(sigma[0]), _TINY)
    return (
        _band_weight(np.diff(values), gaps, beta),
        _band_weight(values[:1], zeros, beta),
    )


def corner_shares(
    sigma: np.ndarray, mask: np.ndarray, params: ClassifierParams
) -> tuple[float, float, float, float]:
    """The share of each corner of ``CORNERS`` (bilinear in
    ``split_weights``; they sum to 1)."""
    b_gap, b_zero = split_weights(
        sigma,
        mask,
        (params.degeneracy_gap, params.wide_degeneracy_gap),
        (params.zero_tolerance, params.wide_zero_tolerance),
    )
    return (
        b_gap * b_zero,
        (1 - b_gap) * b_zero,
        b_gap * (1 - b_zero),
        (1 - b_gap) * (1 - b_zero),
    )


def type1_share(d_s: float, params: ClassifierParams) -> float:
    """The Type 1 share of a direction's value: ``w_beta(x)``, ``x = (|d_s| -
    d_min (1 - b)) / (2 b d_min)`` with b = ``type_blend_band``: 0 (Type 2)
    below ``d_min (1 - b)``, 1 (Type 1) above ``d_min (1 + b)``."""
    b = params.type_blend_band
    x = (abs(d_s) - params.d_min * (1.0 - b)) / (2.0 * b * params.d_min)
    return float(blend(x, params.type_blend_beta))


@dataclasses.dataclass(eq=False)
class Corner:
    """One classification of the tick and what the torque law needs of it.

    Attributes:
        key: its corner (``CORNERS``).
        classification: the ``Classification``.
        share: the weight of its law in the torque (0 to 1).
        split: the task split (eq. 6) when it has directions and a share,
            else None.
        type1_shares: (per direction, in ``classification.directions``
            order) the Type 1 share of the direction's value.
        weights: (per direction) the strategy weight w (its eigenvalue's).
        order: the directions' indices by decreasing singular value: the
            rows of ``core.osc.blended_paper_acceleration``.
    """

    key: tuple[int, int]
    classification: Classification
    share: float
    split: TaskSplit | None
    type1_shares: np.ndarray
    weights: np.ndarray
    order: np.ndarray

    @property
    def directions(self) -> tuple[SingularDirection, ...]:
        return self.classification.directions


@dataclasses.dataclass(eq=False)
class TickClassification:
    """The classifier's answer at one tick (read-only).

    Attributes:
        corners: the computed corners, the narrow one first.
        primary: index into ``corners`` of the largest share: the one whose
            directions are reported (diagnostics, the visualizer).
        eigenvalues: of ``Lambda^-1`` (6), ascending.
        count: how many directions are singular (the paper's m, with the
            narrow corner's hysteresis).
        rank_weights: (6) the strategy weight of each eigenvalue rank (the
            k-th smallest), NaN beyond ``count``.
        previous_rank_weights: (6) last tick's.
    """

    corners: tuple[Corner, ...]
    primary: int
    eigenvalues: np.ndarray
    count: int
    rank_weights: np.ndarray
    previous_rank_weights: np.ndarray

    @property
    def classification(self) -> Classification:
        """The primary corner's classification."""
        return self.corners[self.primary].classification

    @property
    def in_neighbourhood(self) -> bool:
        return self.count > 0

    def memory(self) -> ClassifierMemory:
        """What the next tick's ``classify_tick`` needs."""
        previous = {c.key: c.directions for c in self.corners}
        return ClassifierMemory(
            tuple(previous.get(key, ()) for key in CORNERS), self.rank_weights
        )


@dataclasses.dataclass(frozen=True, eq=False)
class ClassifierMemory:
    """Last tick's directions per corner (``CORNERS`` order; empty for a
    corner not computed) and rank weights (NaN: not singular).

    Immutable by contract (nothing writes into its arrays or directions), so
    that a copy is the object itself: Drake copies a system's state at every
    update, and deep copies of Python objects in abstract state would cost
    more than the classification.
    """

    directions: tuple[tuple[SingularDirection, ...], ...]
    rank_weights: np.ndarray

    @classmethod
    def empty(cls) -> ClassifierMemory:
        return cls(((),) * len(CORNERS), np.full(NUM_TASK_DIRECTIONS, np.nan))

    def __copy__(self) -> ClassifierMemory:
        return self

    def __deepcopy__(self, memo) -> ClassifierMemory:
        return self


@dataclasses.dataclass(eq=False)
class _CornerParts:
    """What a corner computes from its classification alone."""

    classification: Classification  # kept alive while its id is a key
    type1_shares: np.ndarray
    weights: np.ndarray
    order: np.ndarray
    split: TaskSplit | None = None  # made when a corner with a share needs it


def _corner(
    key, c: Classification, share: float, rq, params, weights: np.ndarray, done=None
) -> Corner:
    """The corner of classification ``c``. ``done``: a dict in which the
    corners of one tick share what they compute from the same ``c`` (the
    same object: ``TickClassifications`` hands out one where corners agree);
    its arrays, as the classification, are read-only by contract."""
    dirs = c.directions
    parts = None if done is None else done.get(id(c))
    if parts is None:
        parts = _CornerParts(
            c,
            np.array([type1_share(d.d_s, params) for d in dirs]),
            np.array([weight_of(weights, c.eigenvalues, d.lam) for d in dirs]),
            np.array(
                sorted(range(len(dirs)), key=lambda k: (-dirs[k].sigma, dirs[k].slot)),
                dtype=int,
            ),
        )
        if done is not None:
            done[id(c)] = parts
    split = None
    if dirs and share > 0.0:
        if parts.split is None:
            parts.split = task_split(c, rq.U, rq.J, rq.A_inv, rq.Lambda_inv)
        split = parts.split
    return Corner(
        key=key,
        classification=c,
        share=float(share),
        split=split,
        type1_shares=parts.type1_shares,
        weights=parts.weights,
        order=parts.order,
    )


def classify_tick(
    rq,
    params: ClassifierParams,
    weight_params: WeightParams,
    memory: ClassifierMemory,
    dt: float,
) -> TickClassification:
    """Classifies one tick (``core.classification.classify_quantities`` per
    corner, through ``TickClassifications``, which shares the corners'
    work), with the strategy weights of ``core.strategy_weights``.

    Args:
        rq: the tick's ``RobotQuantities``.
        params: the classifier's thresholds.
        weight_params: the weight schedules.
        memory: last tick's ``TickClassification.memory()`` (or
            ``ClassifierMemory.empty()`` at the first tick).
        dt: [s] the control period.
    """
    classifications = TickClassifications(rq, params)
    narrow = classifications.classify(
        *corner_tolerances(params, CORNERS[0]), memory.directions[0]
    )
    count = int(np.count_nonzero(narrow.singular_mask))
    weights = rank_weights(
        narrow.eigenvalues,
        count,
        memory.rank_weights,
        params.lambda_min,
        weight_params,
        dt,
    )
    classified = [(CORNERS[0], narrow, 1.0)]
    if narrow.directions and params.blend_classifications:
        shares = corner_shares(narrow.sigma, narrow.singular_mask, params)
        classified = [(CORNERS[0], narrow, shares[0])]
        for key, share, previous in zip(
            CORNERS[1:], shares[1:], memory.directions[1:], strict=True
        ):
            # Classified even at share 0, so that its memory (slots, signs,
            # warm starts) is continuous when its share rises.
            c = classifications.classify(*corner_tolerances(params, key), previous)
            classified.append((key, c, share))
    done: dict = {}
    corners = tuple(
        _corner(key, c, share, rq, params, weights, done)
        for key, c, share in classified
    )
    primary = max(range(len(corners)), key=lambda i: corners[i].share)
    return TickClassification(
        corners=corners,
        primary=primary,
        eigenvalues=narrow.eigenvalues,
        count=count,
        rank_weights=weights,
        previous_rank_weights=np.asarray(memory.rank_weights, dtype=float),
    )


def corner_directions(
    tick: TickClassification,
) -> Sequence[tuple[Corner, int, SingularDirection]]:
    """Every (corner, index, direction) of the corners with a share."""
    return [
        (c, i, d)
        for c in tick.corners
        if c.share > 0.0
        for i, d in enumerate(c.directions)
    ]
