"""The classifier check of the campaign: the same verdict under another
valid SVD of the same Jacobian (random signs of the singular vector pairs,
permutations of equal singular values)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from singularity_osc.analysis.campaign.sampling import RobotModelCache
from singularity_osc.core.classification import ClassifierParams, classify
from singularity_osc.core.classification_blend import CORNERS, corner_params
from singularity_osc.core.inertia import lambda_per_direction
from singularity_osc.core.robot_quantities import compute_robot_quantities

# Every FLIP_STRIDE-th logged state, plus FLIP_NEIGHBOURHOOD states spread
# over the ticks in the neighbourhood, FLIPS_PER_STATE random sign flips (and
# permutations of equal singular values) each.
FLIP_STRIDE = 50
FLIP_NEIGHBOURHOOD = 10
FLIPS_PER_STATE = 2
# Singular values closer than this (relative to sigma_1) count as equal and
# may be permuted; a sigma this small also pairs with ker J (n > 6).
EQUAL_SIGMA_TOLERANCE = 1e-12


def _verdict(c) -> tuple[int, ...]:
    return tuple(sorted(d.kind for d in c.directions))


def flipped_svd(U, sigma, V, rng: np.random.Generator):
    """Another valid SVD of the same J: random signs of the (u_i, v_i)
    pairs (and of V's null-space columns), and random permutations among
    equal singular values (``EQUAL_SIGMA_TOLERANCE``; a zero sigma_i may
    also trade v_i with a null-space column of V, n > 6)."""
    m = len(sigma)
    n = V.shape[0]
    s = rng.choice([-1.0, 1.0], size=n)
    U = U * s[:m]
    V = V * s
    order = np.arange(m)
    tol = EQUAL_SIGMA_TOLERANCE * max(float(sigma[0]), np.finfo(float).tiny)
    i = 0
    while i < m:
        j = i
        while j + 1 < m and sigma[i] - sigma[j + 1] <= tol:
            j += 1
        order[i : j + 1] = rng.permutation(np.arange(i, j + 1))
        i = j + 1
    U, sigma, V6 = U[:, order], sigma[order], V[:, order]
    V = np.column_stack([V6, V[:, m:]])
    zero = np.flatnonzero(sigma <= tol)
    if n > m and len(zero):
        cols = np.concatenate([zero, np.arange(m, n)])
        V[:, cols] = V[:, rng.permutation(cols)]
    return U, sigma, V


def sign_flip_check(
    model: RobotModelCache,
    q: np.ndarray,
    v: np.ndarray,
    ticks: Iterable[int],
    params: ClassifierParams,
    rng: np.random.Generator,
) -> tuple[int, int]:
    """(checks, verdict changes): at each tick, ``classify`` (no previous
    tick) on the RobotQuantities of the logged state, against
    ``FLIPS_PER_STATE`` classifications of flipped SVDs (``flipped_svd``),
    with each corner's parameters (``core.classification_blend.CORNERS``:
    the controller classifies with all four); a change is a check whose
    multiset of types differs (or that raised where the unflipped one did
    not). ``lambda_dir`` is recomputed from the flipped SVD; J, H and
    ``Lambda_inv`` are the same."""
    checks = changes = 0
    n = model.info.num_joints
    corner_sets = [corner_params(params, key) for key in CORNERS]
    for k in ticks:
        model.plant.SetPositionsAndVelocities(
            model.context, np.concatenate([q[k], v[k]])
        )
        rq = compute_robot_quantities(model.plant, model.context, model.info.task_frame)
        flips = []
        for _ in range(FLIPS_PER_STATE):
            U, sigma, V = flipped_svd(rq.U, rq.sigma, rq.V, rng)
            assert V.shape == (n, n)
            flips.append((U, sigma, V, lambda_per_direction(sigma, V, rq.A_inv)))
        for corner in corner_sets:
            common = dict(J=rq.J, H=rq.H, Lambda_inv=rq.Lambda_inv, params=corner)
            try:
                base = _verdict(
                    classify(
                        U=rq.U,
                        sigma=rq.sigma,
                        V=rq.V,
                        lambda_dir=rq.lambda_dir,
                        **common,
                    )
                )
            except Exception:  # the controller would have failed here
                continue
            for U, sigma, V, lam in flips:
                try:
                    verdict = _verdict(
                        classify(U=U, sigma=sigma, V=V, lambda_dir=lam, **common)
                    )
                except Exception:
                    verdict = None  # failing on a valid SVD is a change too
                checks += 1
                changes += verdict != base
    return checks, changes


def check_ticks(in_neighbourhood: np.ndarray) -> list[int]:
    ticks = set(range(0, len(in_neighbourhood), FLIP_STRIDE))
    inside = np.flatnonzero(in_neighbourhood > 0.5)
    if len(inside):
        pick = np.linspace(0, len(inside) - 1, min(FLIP_NEIGHBOURHOOD, len(inside)))
        ticks |= {int(inside[round(i)]) for i in pick}
    return sorted(ticks)
