"""Singular neighbourhood, task split and Type 1 / Type 2 classification.

Paper section 2.1 (eqs. 5-11) and reading notes sections 1-3, as plain
functions on arrays. ``classify`` takes one tick's SVD and Hessian and the
previous tick's directions (for hysteresis, sign alignment, stable slots and
warm starts) and returns the singular directions with their types.

Decisions (each tested in ``tests/test_classification.py``):

- Neighbourhood (the paper's test, ``D(q) = {q | lambda(Lambda^-1) <=
  lambda_min}``, reading notes section 1): m = the number of eigenvalues of
  ``Lambda^-1`` at or below ``lambda_min``; the m smallest singular
  directions (u_i, v_i) are the singular ones, and each carries the matching
  eigenvalue (the k-th smallest singular value gets the k-th smallest
  eigenvalue) as its ``lam``, the lambda_i of eq. (17) and of the blends. A
  direction that was singular last tick stays so until its eigenvalue exceeds
  ``lambda_min (1 + hysteresis)`` (m never drops below last tick's count while
  that many eigenvalues are within the widened threshold), so that the set
  and its labels do not chatter at the border; the torque law blends to the
  full-task law there anyway (``core.osc``), so this band costs nothing.
  (An earlier version tested the Rayleigh quotient ``u_i^T Lambda^-1 u_i``,
  which is never below the smallest eigenvalue and fired late or never.)
- Type: ``d_s = u_s^T (v_s^T H v_s)`` (eq. 7); Type 2 when ``|d_s| <= d_min``,
  with a band around ``d_min`` (``type_hysteresis``) inside which a direction
  keeps last tick's type.
- Degenerate singular values (relative gap below ``degeneracy_gap``, measured
  against ``sigma_1``) are classified as a cluster by the search of
  ``core.degenerate``: Type 2 first, then Type 1, with ``u_s`` taken from the
  task displacement of a virtual displacement along ``v_s`` (the paper does
  so at zero singular value; for equal non-zero ones the paired form of
  eq. 8 is an odd cubic with a zero on every great circle, see
  ``core.degenerate``). A zero singular value (below ``zero_tolerance *
  sigma_1``) makes its cluster a zero cluster. For a redundant arm
  (n > 6) a zero cluster's joint basis also holds the n - 6 null-space
  columns of V: at an exact singularity ``ker J`` is larger than the number of
  lost task directions and the SVD's ``v_s`` is an arbitrary vector of it. The
  lost directions then take, one by one, the joint direction that maximises
  the displacement (the largest ``|eigenvalue|`` of the second-order form
  restricted to ``ker J``, reading notes section 2); this gives the same
  verdict at the singularity as near it, where ``v_s`` is unique. If even the
  maximum is below ``d_min`` the remaining directions are Type 2, and their
  ``v_s`` is taken from the kernel as close as possible to last tick's.
- Signs: a direction's ``(u, v)`` are flipped to agree with the direction in
  the same slot last tick (``v`` first; independently for ``u`` and ``v`` at
  zero singular value, where J does not pair them); without a previous tick,
  the largest entry of ``v`` is made positive (``u`` follows J, or the
  virtual displacement at zero). ``|d_s|``, the type and ``grad sigma`` are
  sign-invariant; ``u``, ``v``, ``d_s`` are aligned.
- Slots: each direction keeps the slot (0-5) of the previous direction it
  overlaps most (``|u.u'| + |v.v'|``), so that strategies with memory can
  follow it; new directions take the lowest free slot.
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses
from collections.abc import Sequence

import numpy as np

from singularity_osc.core.classifier_params import ClassifierParams
from singularity_osc.core.degenerate import (
    complement,
    displacement,
    displacement_forms,
    search,
)
from singularity_osc.core.singular_directions import (
    NUM_TASK_DIRECTIONS,
    TYPE1,
    TYPE2,
    Classification,
    SingularDirection,
)

_TINY = float(np.finfo(float).tiny)  # guards the scale sigma_1 against 0


def neighbourhood_eigenvalues(Lambda_inv: np.ndarray) -> np.ndarray:
    """The eigenvalues of ``Lambda^-1`` (6), ascending, clipped at 0."""
    return np.maximum(np.linalg.eigvalsh(Lambda_inv), 0.0)


def singular_mask(
    eigenvalues: np.ndarray,
    params: ClassifierParams,
    previous: Sequence[SingularDirection] = (),
) -> np.ndarray:
    """Which SVD directions (columns of U, sigma decreasing) are singular.

    The paper's test: m = #{eigenvalues of Lambda^-1 <= lambda_min}; the m
    smallest singular directions are singular. With last tick's count m'
    (``len(previous)``), m is at least ``min(m', #{eig <= lambda_min (1 +
    hysteresis)})``.
    """
    k = len(eigenvalues)
    m = int(np.count_nonzero(eigenvalues <= params.lambda_min))
    if previous:
        wide = int(
            np.count_nonzero(eigenvalues <= params.lambda_min * (1 + params.hysteresis))
        )
        m = max(m, min(len(previous), wide))
    mask = np.zeros(k, dtype=bool)
    if m:
        mask[k - m :] = True
    return mask


def eigenvalue_of_index(eigenvalues: np.ndarray, index: int) -> float:
    """The eigenvalue matched to SVD column ``index`` (sigma decreasing):
    the k-th smallest singular value gets the k-th smallest eigenvalue."""
    return float(eigenvalues[len(eigenvalues) - 1 - index])


def group_singular_values(
    sigma: np.ndarray, mask: np.ndarray, params: ClassifierParams
) -> list[tuple[list[int], bool]]:
    """Splits the singular set into clusters of (near-)equal singular values.

    Consecutive singular values (sorted) closer than ``degeneracy_gap *
    sigma_1`` share a cluster. A cluster that holds a zero singular value
    (below ``zero_tolerance * sigma_1``) is a zero cluster: J's first-order
    pairing of its u and v is no pairing at all there (near the PUMA's double
    zero, LAPACK pairs the elbow's lost translation with the wrist's null
    rotation), and a redundant arm's kernel columns join its joint basis.

    Returns:
        (indices sorted by decreasing sigma, holds a zero) per cluster.
    """
    return _group(sigma, mask, params.degeneracy_gap, params.zero_tolerance)


def _group(
    sigma: np.ndarray, mask: np.ndarray, degeneracy_gap: float, zero_tolerance: float
) -> list[tuple[list[int], bool]]:
    """``group_singular_values`` with the two thresholds as numbers."""
    # On Python floats: the same double arithmetic as numpy's scalars, cheaper.
    s = sigma.tolist()
    scale = max(s[0], _TINY)
    indices = sorted(np.flatnonzero(mask).tolist(), key=s.__getitem__)
    clusters: list[list[int]] = []
    zero = zero_tolerance * scale
    gap = degeneracy_gap * scale
    for i in indices:
        if clusters and (s[i] - s[clusters[-1][-1]] <= gap):
            clusters[-1].append(i)
        else:
            clusters.append([i])
    return [(sorted(c, key=lambda i: -s[i]), s[c[0]] <= zero) for c in clusters]


@dataclasses.dataclass
class _Found:
    """A classified direction before slots and signs are assigned."""

    kind: int
    u: np.ndarray
    v: np.ndarray
    degenerate: bool
    unpaired: bool  # from a cluster search: u from the virtual displacement
    eig: float = 0.0  # the matched eigenvalue of Lambda^-1


def contract_task(u: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``sum_a u_a H[a]`` (n x n): the Hessian seen along task direction u."""
    n = H.shape[1]
    return (u @ H.reshape(6, n * n)).reshape(n, n)


def _kind_with_hysteresis(
    f: _Found, prev: SingularDirection, H: np.ndarray, params: ClassifierParams
) -> int:
    """A simple direction keeps last tick's type inside the band
    ``d_min (1 -+ type_hysteresis)``: Type 2 becomes Type 1 only above
    ``d_min (1 + type_hysteresis)``, Type 1 becomes Type 2 only below
    ``d_min (1 - type_hysteresis)``."""
    d = abs(float(f.v @ contract_task(f.u, H) @ f.v))
    band = params.type_hysteresis * params.d_min
    if prev.kind == TYPE2:
        return TYPE1 if d > params.d_min + band else TYPE2
    return TYPE2 if d < params.d_min - band else TYPE1


def _kind(d: float, params: ClassifierParams) -> int:
    return TYPE2 if abs(d) <= params.d_min else TYPE1


def _warm(
    basis: np.ndarray, hints: Sequence[np.ndarray], params: ClassifierParams
) -> np.ndarray | None:
    """Last tick's joint direction expressed in ``basis``, if it lies in it."""
    best = None
    for h in hints:
        x = basis.T @ h
        norm = np.sqrt(x @ x)
        if norm >= params.warm_start_overlap and (best is None or norm > best[0]):
            best = (norm, x / norm)
    return None if best is None else best[1]


def _orthonormal_in(basis: np.ndarray, candidates: Sequence[np.ndarray], count: int):
    """``count`` orthonormal vectors of span(basis), each as close as possible
    (in order) to the candidates, completed by the basis itself."""
    chosen: list[np.ndarray] = []
    pool = [*candidates, *basis.T]
    for c in pool:
        if len(chosen) == count:
            break
        w = basis @ (basis.T @ c)
        for e in chosen:
            w = w - (e @ w) * e
        norm = np.linalg.norm(w)
        if norm > 1e-6:
            chosen.append(w / norm)
    return chosen


def _classify_cluster(
    H: np.ndarray,
    U_0: np.ndarray,
    V_0: np.ndarray,
    params: ClassifierParams,
    hints: dict[int, list[np.ndarray]],
) -> list[_Found]:
    """A degenerate cluster: u from the virtual displacement along v.

    U_0 (6 x m) spans the cluster's lost task directions, V_0 (n x p,
    p >= m) its joint directions (with the kernel columns of a redundant arm
    for a zero cluster).
    """
    m, p = U_0.shape[1], V_0.shape[1]
    if m == p == 1:  # one zero singular value: nothing to search
        u, v = U_0[:, 0], V_0[:, 0]
        d = float(v @ contract_task(u, H) @ v)
        return [_Found(_kind(d, params), u if d >= 0 else -u, v, False, True)]
    if params.continuation and m == p == 2:
        return _classify_pair_continued(H, U_0, V_0, params, hints)
    # From here on p >= 2: every direction found is degenerate.
    type2_v: list[np.ndarray] = []
    if p == m:
        # Eq. (8), Type 2 first; their u are what Type 1 leaves of U_0.
        while V_0.shape[1] > 0:
            A = displacement_forms(H, U_0, V_0)
            x = search(
                A,
                maximise=False,
                options=params.search,
                warm_start=_warm(V_0, hints.get(TYPE2, ()), params),
                keep_warm=None if params.continuation else params.d_min,
            )
            if np.linalg.norm(displacement(A, x)) > params.d_min:
                break
            type2_v.append(V_0 @ x)
            V_0 = V_0 @ complement(x)
    found = []
    U_left = U_0
    # Type 1 by maximisation. With a redundant kernel (p > m) this also picks,
    # among the kernel directions, the ones the lost directions belong to.
    while U_left.shape[1] > len(type2_v) and V_0.shape[1] > 0:
        A = displacement_forms(H, U_left, V_0)
        x = search(
            A,
            maximise=True,
            options=params.search,
            warm_start=_warm(V_0, hints.get(TYPE1, ()), params),
            keep_warm=None if params.continuation else params.d_min,
        )
        D = displacement(A, x)
        norm = np.linalg.norm(D)
        if norm <= params.d_min:
            break  # the rest are Type 2
        u = U_left @ (D / norm)
        found.append(_Found(TYPE1, u, V_0 @ x, True, True))
        V_0 = V_0 @ complement(x)
        U_left = U_left @ complement(D / norm)
    remaining = U_left.shape[1]
    if len(type2_v) < remaining:
        # Redundant kernel, all remaining Type 2: v as close to last tick's.
        type2_v += _orthonormal_in(V_0, hints.get(TYPE2, []), remaining - len(type2_v))
    for k in range(remaining):
        found.append(_Found(TYPE2, U_left[:, k], type2_v[k], True, True))
    return found


def _classify_pair_continued(
    H: np.ndarray,
    U_0: np.ndarray,
    V_0: np.ndarray,
    params: ClassifierParams,
    hints: dict[int, list[np.ndarray]],
) -> list[_Found]:
    """A two-direction cluster split continuously (``continuation``).

    Always the Type 2 search first (eq. 8), followed from last tick's
    solution (the previous direction with the smaller |d_s|), its
    complement second; u of the second from its virtual displacement, u of
    the first the complement of that in span(U_0). This is the paper's
    decomposition whenever the first is Type 2 and the second Type 1; it is
    kept when |d| of the first crosses d_min (the types then follow |d_s|,
    blended by the strategies), so the directions do not jump there.
    """
    A = displacement_forms(H, U_0, V_0)
    warm = _warm(V_0, hints.get("pair", ()), params)
    x1 = search(
        A, maximise=False, options=params.search, warm_start=warm, keep_warm=None
    )
    x2 = complement(x1)[:, 0]
    D2 = displacement(A, x2)
    n2 = float(np.linalg.norm(D2))
    if n2 > 1e-12:
        u2 = U_0 @ (D2 / n2)
    else:
        u2 = U_0[:, 1]
    u1 = U_0 @ complement(U_0.T @ u2)[:, 0]
    v1, v2 = V_0 @ x1, V_0 @ x2
    d1 = float(v1 @ contract_task(u1, H) @ v1)
    return [
        _Found(_kind(d1, params), u1, v1, True, True),
        _Found(_kind(n2, params), u2, v2, True, True),
    ]


def _canonical_sign(x: np.ndarray) -> float:
    """+1 or -1 so that the first of the largest entries (ties within 1e-9,
    e.g. the PUMA wrist's +-(1, -1)/sqrt 2) becomes positive."""
    a = np.abs(x)
    first = int(np.flatnonzero(a >= a.max() - 1e-9)[0])
    return 1.0 if x[first] >= 0 else -1.0


def _assign_slots(
    found: list[_Found], previous: Sequence[SingularDirection]
) -> list[tuple[_Found, SingularDirection | None, int]]:
    """Greedy matching of new directions to last tick's slots."""
    pairs = []
    if len(found) == 1 and len(previous) == 1:
        # One and one (the common case): the same score and test as below.
        f, p = found[0], previous[0]
        if not abs(f.u @ p.u) + abs(f.v @ p.v) < 0.5:
            pairs.append((0, 0))
    elif previous:
        scores = np.array(
            [[abs(f.u @ p.u) + abs(f.v @ p.v) for p in previous] for f in found]
        ).reshape(len(found), len(previous))
        for flat in np.argsort(-scores, axis=None):
            i, k = divmod(int(flat), len(previous))
            if scores[i, k] < 0.5:
                break
            if any(i == a for a, _ in pairs) or any(k == b for _, b in pairs):
                continue
            pairs.append((i, k))
    matched = dict(pairs)
    used = {previous[k].slot for k in matched.values()}
    free = (s for s in range(NUM_TASK_DIRECTIONS) if s not in used)
    out = []
    for i, f in enumerate(found):
        if i in matched:
            prev = previous[matched[i]]
            out.append((f, prev, prev.slot))
        else:
            out.append((f, None, next(free)))
    return out


@dataclasses.dataclass(eq=False)
class _Aligned:
    """A direction with its slot and signs aligned to last tick's, before
    the one step that depends on the zero tolerance (``_finish``)."""

    found: _Found
    slot: int
    u: np.ndarray
    v: np.ndarray
    sigma: float  # u^T J v


def _align(f: _Found, prev: SingularDirection | None, slot: int, J) -> _Aligned:
    """Aligns the signs of ``(u, v)`` (module docstring, "Signs")."""
    u, v = f.u, f.v
    if f.unpaired:
        # From a zero cluster: align each on its own (``_finish`` then flips
        # u where J pairs them, see there).
        if prev is not None:
            su = 1.0 if u @ prev.u >= 0 else -1.0
            sv = 1.0 if v @ prev.v >= 0 else -1.0
        else:
            su = 1.0 if f.kind == TYPE1 else _canonical_sign(u)
            sv = _canonical_sign(v)
        u, v = su * u, sv * v
    else:
        if prev is not None:
            dv = v @ prev.v
            s = 1.0 if (dv if abs(dv) > 0.1 else u @ prev.u) >= 0 else -1.0
        else:
            s = _canonical_sign(v)
        u, v = s * u, s * v
    return _Aligned(f, slot, u, v, float(u @ J @ v))


def _zero_decisions(aligned: Sequence[_Aligned], zero: float) -> tuple[bool, ...]:
    """Everything ``_finish`` decides from ``zero``: per direction, whether u
    flips and whether it is at zero. Two zero tolerances with the same
    decisions give the same directions."""
    out = []
    for a in aligned:
        out.append(a.found.unpaired and a.sigma < -zero)
        out.append(abs(a.sigma) <= zero)
    return tuple(out)


def _finish(
    a: _Aligned, H: np.ndarray, Lambda_inv: np.ndarray, zero: float
) -> SingularDirection:
    """Evaluates sigma, lambda, d_s and grad sigma of an aligned direction.

    ``zero`` is the absolute zero tolerance (``zero_tolerance * sigma_1``):
    a direction from a zero cluster whose u and v J does pair (a near-zero
    neighbour) has its u flipped so that ``u^T J v = sigma >= 0``.
    """
    f, u, v, sigma = a.found, a.u, a.v, a.sigma
    if f.unpaired and sigma < -zero:
        u, sigma = -u, -sigma
    uH = contract_task(u, H)
    return SingularDirection(
        slot=a.slot,
        kind=f.kind,
        sigma=abs(sigma),
        lam=f.eig,
        d_s=float(v @ uH @ v),
        u=u,
        v=v,
        grad_sigma=v @ uH,
        degenerate=f.degenerate,
        at_zero=abs(sigma) <= zero,
        lam_dir=max(0.0, float(u @ Lambda_inv @ u)),
    )


def classify(
    *,
    J: np.ndarray,
    H: np.ndarray,
    U: np.ndarray,
    sigma: np.ndarray,
    V: np.ndarray,
    Lambda_inv: np.ndarray,
    lambda_dir: np.ndarray,
    params: ClassifierParams,
    previous: Sequence[SingularDirection] = (),
) -> Classification:
    """Neighbourhood test, SVD split and classification at one tick.

    Args:
        J, H: task Jacobian (6 x n) and kinematic Hessian (6 x n x n).
        U, sigma, V: SVD of J (``core.robot_quantities``), sigma decreasing.
        Lambda_inv, lambda_dir: ``J A^-1 J^T`` and ``lambda_i``.
        params: thresholds.
        previous: last tick's directions (empty at the first tick).
    """
    eig = neighbourhood_eigenvalues(Lambda_inv)
    mask = singular_mask(eig, params, previous)
    if not mask.any():
        return Classification(sigma, lambda_dir, mask, (), params.lambda_min, eig)
    return _classify_singular(
        mask, J, H, U, sigma, V, Lambda_inv, lambda_dir, params, previous, eig
    )


def _classify_singular(
    mask: np.ndarray,
    J: np.ndarray,
    H: np.ndarray,
    U: np.ndarray,
    sigma: np.ndarray,
    V: np.ndarray,
    Lambda_inv: np.ndarray,
    lambda_dir: np.ndarray,
    params: ClassifierParams,
    previous: Sequence[SingularDirection],
    eig: np.ndarray,
) -> Classification:
    """``classify`` once ``singular_mask`` has found a singular direction."""
    clusters = group_singular_values(sigma, mask, params)
    aligned = _aligned_directions(
        clusters, J, H, U, V, Lambda_inv, params, previous, eig
    )
    zero = params.zero_tolerance * max(float(sigma[0]), _TINY)
    return _finished(aligned, H, sigma, Lambda_inv, lambda_dir, mask, params, eig, zero)


def soft_ranks(values: Sequence[float], band: float) -> np.ndarray:
    """Each value's rank (0 for the smallest), made continuous: ``rho_k =
    sum_{j != k} clip(1/2 + (x_k - x_j) / (2 band), 0, 1)``. With every gap
    at least ``band`` it is the integer rank; two values closer than that
    share two ranks linearly (1/2 each where they are equal), so the ranks
    move continuously as the values cross. The ranks sum to ``m (m - 1) /
    2``, as integer ranks do."""
    x = np.asarray(values, dtype=float)
    pair = np.clip(0.5 + (x[:, None] - x[None, :]) / (2.0 * band), 0.0, 1.0)
    return pair.sum(axis=1) - 0.5  # the diagonal's 1/2 is not a pair


def match_cluster_eigenvalues(
    found: Sequence[_Found],
    cluster_eigs: Sequence[float],
    Lambda_inv: np.ndarray,
    band: float,
) -> None:
    """Sets each direction's ``eig`` (the lambda its strategy weight and eq.
    17 read): the cluster's eigenvalues, ascending, go to its directions in
    the order of their inverse inertia ``u^T Lambda^-1 u``, by
    ``soft_ranks`` (``ClassifierParams.inertia_band``: ``band`` is that
    times ``lambda_min``), interpolated linearly between ranks; a direction
    alone in its cluster gets the cluster's eigenvalue. A zero cluster can
    give more directions than eigenvalues: the extra ranks take the largest.
    """
    eigs = sorted(float(e) for e in cluster_eigs)
    if len(found) == 1:
        found[0].eig = eigs[0]
        return
    ranks = soft_ranks([f.u @ Lambda_inv @ f.u for f in found], band)
    by_rank = [eigs[min(r, len(eigs) - 1)] for r in range(len(found))]
    for f, rho in zip(found, ranks, strict=True):
        f.eig = float(np.interp(rho, np.arange(len(found)), by_rank))


def _aligned_directions(
    clusters: list[tuple[list[int], bool]],
    J: np.ndarray,
    H: np.ndarray,
    U: np.ndarray,
    V: np.ndarray,
    Lambda_inv: np.ndarray,
    params: ClassifierParams,
    previous: Sequence[SingularDirection],
    eig: np.ndarray,
) -> list[_Aligned]:
    """The directions of the clusters, typed, in their slots, signs aligned:
    all of the classification that does not depend on the zero tolerance
    (nor on the gap, once the clusters are made)."""
    hints: dict = {TYPE1: [], TYPE2: []}
    for d in previous:
        hints[d.kind].append(d.v)
    # For a continued pair: last tick's directions, smaller |d_s| first.
    hints["pair"] = [d.v for d in sorted(previous, key=lambda d: abs(d.d_s))][:1]
    null = list(range(NUM_TASK_DIRECTIONS, V.shape[1]))  # ker J of a redundant arm
    found: list[_Found] = []
    for cluster, has_zero in clusters:
        if has_zero:
            new = _classify_cluster(
                H, U[:, cluster], V[:, cluster + null], params, hints
            )
        elif len(cluster) == 1:
            i = cluster[0]
            u, v = U[:, i], V[:, i]
            d = float(v @ contract_task(u, H) @ v)
            new = [_Found(_kind(d, params), u, v, False, False)]
        else:
            # Equal non-zero singular values: the same search, without the
            # kernel columns (core.degenerate explains why not the paired
            # form of eq. 8).
            new = _classify_cluster(H, U[:, cluster], V[:, cluster], params, hints)
        match_cluster_eigenvalues(
            new,
            [eigenvalue_of_index(eig, i) for i in cluster],
            Lambda_inv,
            params.inertia_band * params.lambda_min,
        )
        found += new
    aligned = []
    for f, prev, slot in _assign_slots(found, previous):
        if prev is not None and not f.degenerate and f.kind != prev.kind:
            f.kind = _kind_with_hysteresis(f, prev, H, params)
        aligned.append(_align(f, prev, slot, J))
    return aligned


def _finished(
    aligned: Sequence[_Aligned],
    H: np.ndarray,
    sigma: np.ndarray,
    Lambda_inv: np.ndarray,
    lambda_dir: np.ndarray,
    mask: np.ndarray,
    params: ClassifierParams,
    eig: np.ndarray,
    zero: float,
) -> Classification:
    directions = [_finish(a, H, Lambda_inv, zero) for a in aligned]
    directions.sort(key=lambda d: d.slot)
    return Classification(
        sigma, lambda_dir, mask, tuple(directions), params.lambda_min, eig
    )


def classify_quantities(
    rq, params: ClassifierParams, previous: Sequence[SingularDirection] = ()
) -> Classification:
    """``classify`` on a ``core.robot_quantities.RobotQuantities``.

    Outside the neighbourhood it returns before reading ``rq.H``, which
    ``RobotQuantities`` computes on first use, so a regular tick does not pay
    for the Hessian.
    """
    return TickClassifications(rq, params).classify(
        params.degeneracy_gap, params.zero_tolerance, previous
    )


_SCALARS = ("sigma", "lam", "d_s", "lam_dir")
_VECTORS = ("u", "v", "grad_sigma")


def _same_directions(
    a: Sequence[SingularDirection], b: Sequence[SingularDirection]
) -> bool:
    """Whether two tuples of directions are the same objects or equal
    bitwise in every field (a classification from either is the same)."""
    if a is b:
        return True
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if x is y:
            continue
        if (x.slot, x.kind, x.degenerate, x.at_zero) != (
            y.slot,
            y.kind,
            y.degenerate,
            y.at_zero,
        ):
            return False
        scalars_x = np.array([getattr(x, f) for f in _SCALARS])
        scalars_y = np.array([getattr(y, f) for f in _SCALARS])
        if scalars_x.tobytes() != scalars_y.tobytes():
            return False
        for f in _VECTORS:
            u, w = getattr(x, f), getattr(y, f)
            if u.shape != w.shape or u.tobytes() != w.tobytes():
                return False
    return True


@dataclasses.dataclass(eq=False)
class _Stage:
    """The part of a classification that ``TickClassifications`` shares."""

    previous: Sequence[SingularDirection]
    mask: np.ndarray
    clusters: list[tuple[list[int], bool]]
    aligned: list[_Aligned]
    results: dict[tuple[bool, ...], Classification]  # by ``_zero_decisions``


class TickClassifications:
    """``classify_quantities`` of one tick's quantities ``rq`` under
    ``params`` with any ``(degeneracy_gap, zero_tolerance)`` in place of
    theirs (the corners of ``core.classification_blend``), each answer the
    same as ``classify_quantities`` gives, but the work done once where it
    is the same: the two thresholds only make the clusters and decide, per
    direction, the zero-cluster sign flip and ``at_zero``
    (``_zero_decisions``). So a classification with the same previous
    directions (the same objects, or bitwise equal ones:
    ``_same_directions``) and the same clusters reuses the typed,
    slotted and aligned directions of an earlier one, and with the same zero
    decisions too, its answer (the same ``Classification`` object, which is
    read-only).
    """

    def __init__(self, rq, params: ClassifierParams):
        self._rq = rq
        self._params = params
        self._stages: list[_Stage] = []
        self._masks: dict[int, np.ndarray] = {}

    def classify(
        self,
        degeneracy_gap: float,
        zero_tolerance: float,
        previous: Sequence[SingularDirection] = (),
    ) -> Classification:
        rq, params = self._rq, self._params
        eig = rq.eigenvalues
        # The mask depends on the previous directions only by their count.
        mask = self._masks.get(len(previous))
        if mask is None:
            mask = self._masks[len(previous)] = singular_mask(eig, params, previous)
        if not mask.any():
            return Classification(
                rq.sigma, rq.lambda_dir, mask, (), params.lambda_min, eig
            )
        sigma = rq.sigma
        clusters = _group(sigma, mask, degeneracy_gap, zero_tolerance)
        for stage in self._stages:
            if stage.clusters == clusters and _same_directions(
                stage.previous, previous
            ):
                break
        else:
            aligned = _aligned_directions(
                clusters, rq.J, rq.H, rq.U, rq.V, rq.Lambda_inv, params, previous, eig
            )
            stage = _Stage(previous, mask, clusters, aligned, {})
            self._stages.append(stage)
        zero = zero_tolerance * max(float(sigma[0]), _TINY)
        decisions = _zero_decisions(stage.aligned, zero)
        c = stage.results.get(decisions)
        if c is None:
            c = _finished(
                stage.aligned,
                rq.H,
                sigma,
                rq.Lambda_inv,
                rq.lambda_dir,
                stage.mask,
                params,
                eig,
                zero,
            )
            stage.results[decisions] = c
        return c
