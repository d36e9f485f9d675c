"""``core.classification_blend``: the four classifications of a tick, their
shares, the Type 1 share, and what a tick remembers.

Oracles: the shares' formulas written out here from the singular values
(eq. 17's w_beta on the documented bands), the eigenvalues of ``J A^-1
J^T`` by ``eigvalsh``, the weight schedules of ``core.strategy_weights``
re-derived here; the memory a tick leaves for the next (immutable, so that
Drake's copies of abstract state are the object itself).
"""

import copy
import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from robot_cases import robot_plant

from singularity_osc.core.classification import ClassifierParams, classify_quantities
from singularity_osc.core.classification_blend import (
    CORNERS,
    ClassifierMemory,
    classify_tick,
    corner_directions,
    corner_params,
    corner_shares,
    split_weights,
    type1_share,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.singular_directions import TYPE1, TYPE2
from singularity_osc.core.strategy_weights import WeightParams
from singularity_osc.models import get_robot_spec
from singularity_osc.models.panda import Q_AXES137, Q_OUTSTRETCHED, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES

WP = WeightParams()
DT = 1e-3
GAPS = (0.005, 0.01)
ZEROS = (1e-6, 1e-3)


def w_beta(x, beta=1.0):
    x = min(max(x, 0.0), 1.0)
    return (1 - math.exp(-beta * math.sin(math.pi * x / 2))) / (1 - math.exp(-beta))


def params_of(name):
    return ClassifierParams(lambda_min=get_robot_spec(name).lambda_min)


def quantities(name, q):
    plant, info, context = robot_plant(name)
    plant.SetPositions(context, np.asarray(q, dtype=float))
    plant.SetVelocities(context, np.zeros(info.num_joints))
    return compute_robot_quantities(plant, context, info.task_frame)


# ------------------------------------------------------------ split weights


def sigma_with(values, sigma_1=2.0):
    """Six singular values, decreasing: sigma_1 and regular ones, then the
    given small ones (relative to sigma_1) last."""
    regular = [sigma_1, 1.5, 1.0, 0.8, 0.6][: 6 - len(values)]
    return np.array(regular + sorted((sigma_1 * v for v in values), reverse=True))


def mask_of(count):
    return np.arange(6) >= 6 - count


def test_split_weights_outside_and_with_one_direction():
    sigma = sigma_with([0.3, 0.2])
    assert split_weights(sigma, mask_of(0), GAPS, ZEROS) == (1.0, 1.0)
    # One direction: no gap (b_gap = 1); its sigma decides b_zero.
    b_gap, b_zero = split_weights(sigma, mask_of(1), GAPS, ZEROS)
    assert b_gap == 1.0 and b_zero == 1.0


@pytest.mark.parametrize("beta", [1.0, 0.3])
def test_b_gap_is_0_and_1_at_the_band_ends_and_w_beta_between(beta):
    lo, hi = GAPS
    for gap, expected in ((0.0, 0.0), (lo, 0.0), (hi, 1.0), (0.05, 1.0)):
        sigma = sigma_with([0.1 + gap, 0.1])
        b_gap, _ = split_weights(sigma, mask_of(2), GAPS, ZEROS, beta)
        assert b_gap == pytest.approx(expected, abs=1e-12)
    # In between: w_beta((gap - lo) / (hi - lo)) of the smallest gap.
    for gap in np.linspace(lo, hi, 11):
        sigma = sigma_with([0.1 + gap, 0.1, 0.1 + gap + 0.05])
        b_gap, b_zero = split_weights(sigma, mask_of(3), GAPS, ZEROS, beta)
        assert b_gap == pytest.approx(w_beta((gap - lo) / (hi - lo), beta), abs=1e-9)
        assert b_zero == 1.0


def test_b_zero_is_0_and_1_at_the_band_ends_and_w_beta_between():
    lo, hi = ZEROS
    for s, expected in ((0.0, 0.0), (lo, 0.0), (hi, 1.0), (0.01, 1.0)):
        _, b_zero = split_weights(sigma_with([0.3, s]), mask_of(2), GAPS, ZEROS)
        assert b_zero == pytest.approx(expected, abs=1e-12)
    for s in np.linspace(lo, hi, 11):
        _, b_zero = split_weights(sigma_with([0.3, s]), mask_of(2), GAPS, ZEROS)
        assert b_zero == pytest.approx(w_beta((s - lo) / (hi - lo)), abs=1e-9)


def test_split_weights_are_continuous_in_the_singular_values():
    """A sweep of one singular value through both bands: each weight moves
    by at most w'_max times the step over the band width."""
    steps = np.linspace(0.0, 0.02, 20001)
    h = steps[1] - steps[0]
    values = np.array(
        [split_weights(sigma_with([0.2, x]), mask_of(2), GAPS, ZEROS) for x in steps]
    )
    slope = math.pi / 2 / (1 - math.exp(-1.0))  # w'_max at beta = 1
    assert (
        np.max(np.abs(np.diff(values[:, 1])))
        <= slope * h / (ZEROS[1] - ZEROS[0]) + 1e-12
    )
    values = np.array(
        [
            split_weights(sigma_with([0.2 + x, 0.2]), mask_of(2), GAPS, ZEROS)
            for x in steps
        ]
    )
    assert (
        np.max(np.abs(np.diff(values[:, 0]))) <= slope * h / (GAPS[1] - GAPS[0]) + 1e-12
    )
    assert values[0, 0] == 0.0 and values[-1, 0] == 1.0


def test_corner_shares_are_bilinear_and_sum_to_1():
    params = ClassifierParams()
    rng = np.random.default_rng(0)
    for _ in range(300):
        small = rng.uniform(0, 0.02, int(rng.integers(1, 3)))
        sigma = sigma_with(list(small))
        mask = mask_of(len(small))
        shares = corner_shares(sigma, mask, params)
        b_gap, b_zero = split_weights(sigma, mask, GAPS, ZEROS)
        assert sum(shares) == pytest.approx(1.0, abs=1e-14)
        assert all(s >= 0 for s in shares)
        expected = (
            b_gap * b_zero,
            (1 - b_gap) * b_zero,
            b_gap * (1 - b_zero),
            (1 - b_gap) * (1 - b_zero),
        )
        np.testing.assert_allclose(shares, expected, atol=1e-15)
    assert CORNERS[0] == (0, 0)  # the narrow corner first


def test_corner_params_take_the_wide_values():
    params = ClassifierParams()
    for (wide_gap, wide_zero), c in zip(
        CORNERS, [corner_params(params, k) for k in CORNERS], strict=True
    ):
        assert c.degeneracy_gap == (0.01 if wide_gap else 0.005)
        assert c.zero_tolerance == (1e-3 if wide_zero else 1e-6)
        assert c.lambda_min == params.lambda_min


# ------------------------------------------------------------ Type 1 share


@pytest.mark.parametrize("band", [0.5, 0.2])
def test_type1_share_is_0_below_and_1_above_the_band(band):
    params = dataclasses.replace(ClassifierParams(), type_blend_band=band)
    d_min = params.d_min
    for d, expected in (
        (0.0, 0.0),
        (d_min * (1 - band), 0.0),
        (d_min * (1 + band), 1.0),
        (0.1, 1.0),
    ):
        for sign in (1, -1):
            assert type1_share(sign * d, params) == pytest.approx(expected, abs=1e-12)
    ds = np.linspace(0, 2 * d_min, 2001)
    shares = np.array([type1_share(d, params) for d in ds])
    assert np.all(np.diff(shares) >= 0)
    for d, s in zip(ds, shares, strict=True):
        x = (d - d_min * (1 - band)) / (2 * band * d_min)
        assert s == pytest.approx(w_beta(x, params.type_blend_beta), abs=1e-12)
    # Half way at d_min itself.
    assert type1_share(d_min, params) == pytest.approx(w_beta(0.5), abs=1e-12)


def test_bad_blend_parameters_raise():
    for changes in (
        {"type_blend_band": 0.0},
        {"type_blend_band": 1.0},
        {"type_blend_beta": 0.0},
        {"wide_degeneracy_gap": 0.001},
        {"wide_zero_tolerance": 1e-7},
    ):
        with pytest.raises(ValueError, match="ClassifierParams"):
            ClassifierParams(**changes)


# ------------------------------------------------------------ classify_tick

TICK_CASES = {
    # One zero Type 1 direction (eigenvalues 0, 0.24, ...).
    "panda_outstretched": ("panda", Q_OUTSTRETCHED),
    # A zero Type 2 and a simple Type 1 (sigma 0.035, eigenvalue 0.011).
    "panda_axes137": ("panda", Q_AXES137),
    # Two zero singular values: Type 1 and Type 2.
    "puma_double": ("puma560", PUMA_POSES["elbow_wrist_double"]),
    # Two close non-zero ones (0.048, 0.031: gap 0.0088 sigma_1, inside the
    # gap band), from a PUMA campaign.
    "puma_cluster": (
        "puma560",
        [-1.564443, 1.554153, -1.341219, -0.484171, -1.301829, -1.333983],
    ),
}


def shares_here(rq, count):
    """The four shares from the singular values, written out."""
    values = np.sort(rq.sigma[6 - count :]) / rq.sigma[0]
    gaps = np.diff(values)
    b_gap = min((w_beta((g - GAPS[0]) / (GAPS[1] - GAPS[0])) for g in gaps), default=1)
    b_zero = w_beta((values[0] - ZEROS[0]) / (ZEROS[1] - ZEROS[0]))
    if values[0] <= ZEROS[0]:
        b_zero = 0.0
    return (
        b_gap * b_zero,
        (1 - b_gap) * b_zero,
        b_gap * (1 - b_zero),
        (1 - b_gap) * (1 - b_zero),
    )


def late(lam, lambda_min):
    outer, inner = WP.late_outer * lambda_min, WP.late_inner * lambda_min
    return w_beta((outer - lam) / (outer - inner), WP.beta)


def early(lam, lambda_min):
    return w_beta((lambda_min - lam) / ((1 - WP.inner) * lambda_min), WP.beta)


@pytest.mark.parametrize("case", TICK_CASES)
def test_classify_tick_at_singular_poses(case):
    name, q = TICK_CASES[case]
    rq = quantities(name, q)
    params = params_of(name)
    tick = classify_tick(rq, params, WP, ClassifierMemory.empty(), DT)
    # The paper's count, from eigvalsh of J A^-1 J^T.
    eig = np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))
    count = int(np.sum(eig <= params.lambda_min))
    assert tick.count == count == {"panda_outstretched": 1}.get(case, 2)
    assert tick.in_neighbourhood
    np.testing.assert_allclose(tick.eigenvalues, np.maximum(eig, 0), atol=1e-12)
    # Four corners, the narrow one first, each classified by its own params.
    assert [c.key for c in tick.corners] == list(CORNERS)
    for corner in tick.corners:
        alone = classify_quantities(rq, corner_params(params, corner.key))
        assert [(d.slot, d.kind) for d in corner.directions] == [
            (d.slot, d.kind) for d in alone.directions
        ]
    # Their shares, from the singular values.
    shares = [c.share for c in tick.corners]
    np.testing.assert_allclose(shares, shares_here(rq, count), atol=1e-9)
    assert sum(shares) == pytest.approx(1.0)
    assert tick.primary == int(np.argmax(shares))
    assert tick.classification is tick.corners[tick.primary].classification
    # Rank weights: a first tick (no memory) starts each rank from the late
    # schedule and takes one rate step toward the early one.
    step = DT / WP.entry_time
    lm = params.lambda_min
    for k in range(count):
        lam = max(eig[k], 0.0)
        expected = min(late(lam, lm) + step, early(lam, lm))
        assert tick.rank_weights[k] == pytest.approx(expected, abs=1e-9)
    assert np.all(np.isnan(tick.rank_weights[count:]))
    assert np.all(np.isnan(tick.previous_rank_weights))
    for corner in tick.corners:
        dirs = corner.directions
        # Each direction's weight is its eigenvalue's rank's.
        for d, w in zip(dirs, corner.weights, strict=True):
            rank = int(np.argmin(np.abs(eig - d.lam)))
            assert w == tick.rank_weights[rank]
        # The Type 1 share: 0 for the Type 2 directions (|d_s| ~ 0), 1 for
        # the Type 1 ones (|d_s| 0.08-0.14 > 1.5 d_min) here.
        for d, s in zip(dirs, corner.type1_shares, strict=True):
            assert s == (1.0 if d.kind == TYPE1 else 0.0)
        # The rows' order: decreasing singular value.
        sigmas = [dirs[i].sigma for i in corner.order]
        assert sigmas == sorted(sigmas, reverse=True)
        # A split where the law needs one.
        assert (corner.split is not None) == (corner.share > 0)
    used = corner_directions(tick)
    assert {id(c) for c, _, _ in used} == {id(c) for c in tick.corners if c.share > 0}


def test_classify_tick_verdicts_of_the_named_singular_poses():
    kinds = {}
    for case, (name, q) in TICK_CASES.items():
        tick = classify_tick(
            quantities(name, q), params_of(name), WP, ClassifierMemory.empty(), DT
        )
        kinds[case] = sorted(d.kind for d in tick.classification.directions)
    assert kinds == {
        "panda_outstretched": [TYPE1],
        "panda_axes137": [TYPE1, TYPE2],
        "puma_double": [TYPE1, TYPE2],
        "puma_cluster": [TYPE1, TYPE1],
    }


def test_classify_tick_outside_the_neighbourhood_and_without_blending():
    rq = quantities("panda", Q_READY)
    tick = classify_tick(rq, params_of("panda"), WP, ClassifierMemory.empty(), DT)
    assert tick.count == 0 and not tick.in_neighbourhood
    assert len(tick.corners) == 1 and tick.corners[0].share == 1.0
    assert tick.corners[0].split is None
    assert np.all(np.isnan(tick.rank_weights))
    assert "H" not in vars(rq)  # a regular tick does not pay for the Hessian
    name, q = TICK_CASES["puma_cluster"]
    one = dataclasses.replace(params_of(name), blend_classifications=False)
    tick = classify_tick(quantities(name, q), one, WP, ClassifierMemory.empty(), DT)
    assert [c.key for c in tick.corners] == [CORNERS[0]]
    assert tick.corners[0].share == 1.0


@pytest.mark.parametrize("case", TICK_CASES)
def test_a_second_tick_continues_from_the_memory(case):
    name, q = TICK_CASES[case]
    rq = quantities(name, q)
    params = params_of(name)
    first = classify_tick(rq, params, WP, ClassifierMemory.empty(), DT)
    second = classify_tick(rq, params, WP, first.memory(), DT)
    np.testing.assert_array_equal(second.previous_rank_weights, first.rank_weights)
    step = DT / WP.entry_time
    lm = params.lambda_min
    for k in range(second.count):
        lam = second.eigenvalues[k]
        before = first.rank_weights[k]
        target = early(lam, lm)
        expected = min(
            max(before + min(max(target - before, -step), step), late(lam, lm)), target
        )
        assert second.rank_weights[k] == pytest.approx(expected, abs=1e-12)
    # The same verdicts, slots and (aligned) vectors.
    for a, b in zip(first.corners, second.corners, strict=True):
        assert [(d.slot, d.kind) for d in a.directions] == [
            (d.slot, d.kind) for d in b.directions
        ]
        for d, e in zip(a.directions, b.directions, strict=True):
            assert d.u @ e.u > 0.999 and d.v @ e.v > 0.999


# ------------------------------------------------------------ memory


@pytest.mark.parametrize("case", TICK_CASES)
def test_the_memory_is_each_corner_s_directions_and_the_rank_weights(case):
    name, q = TICK_CASES[case]
    rq = quantities(name, q)
    tick = classify_tick(rq, params_of(name), WP, ClassifierMemory.empty(), DT)
    memory = tick.memory()
    assert len(memory.directions) == len(CORNERS)
    for corner, directions in zip(tick.corners, memory.directions, strict=True):
        assert directions == corner.directions  # the same objects, by corner
    # NaN marks the ranks outside the singular set, and is kept.
    np.testing.assert_array_equal(memory.rank_weights, tick.rank_weights)
    assert np.isnan(memory.rank_weights).sum() == 6 - tick.count
    # Drake copies abstract state at every update: the memory is immutable,
    # so a copy (copy, deepcopy, AbstractValue.Clone) is the object itself.
    assert copy.copy(memory) is memory and copy.deepcopy(memory) is memory
    assert AbstractValue.Make(memory).Clone().get_value() is memory
    with pytest.raises(dataclasses.FrozenInstanceError):
        memory.rank_weights = np.zeros(6)  # type: ignore[misc]
    # The next tick from the stored memory is the next tick from the tick.
    stored = AbstractValue.Make(memory).Clone().get_value()
    a = classify_tick(rq, params_of(name), WP, tick.memory(), DT)
    b = classify_tick(rq, params_of(name), WP, stored, DT)
    np.testing.assert_array_equal(a.rank_weights, b.rank_weights)
    for x, y in zip(a.corners, b.corners, strict=True):
        assert x.share == y.share
        for d, e in zip(x.directions, y.directions, strict=True):
            np.testing.assert_array_equal(d.u, e.u)
            np.testing.assert_array_equal(d.v, e.v)


def test_the_empty_memory_and_a_regular_tick_s_memory():
    memory = ClassifierMemory.empty()
    assert memory.directions == ((),) * len(CORNERS)
    assert memory.rank_weights.shape == (6,) and np.all(np.isnan(memory.rank_weights))
    # Outside the neighbourhood only the narrow corner is computed; the
    # others are remembered as empty.
    tick = classify_tick(
        quantities("panda", Q_READY), params_of("panda"), WP, memory, DT
    )
    assert tick.memory().directions == ((),) * len(CORNERS)
    assert np.all(np.isnan(tick.memory().rank_weights))


# ------------------------------------------- corners' shared work, unchanged


def _same_direction(a, b):
    assert (a.slot, a.kind, a.degenerate, a.at_zero) == (
        b.slot,
        b.kind,
        b.degenerate,
        b.at_zero,
    )
    assert (a.sigma, a.lam, a.d_s, a.lam_dir) == (b.sigma, b.lam, b.d_s, b.lam_dir)
    for field in ("u", "v", "grad_sigma"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.parametrize(
    "name, q0, joint, step",
    [
        # From the PUMA's double zero along q5: the zero cluster splits and
        # sigma_min crosses both zero tolerances, so the corners disagree.
        ("puma560", PUMA_POSES["elbow_wrist_double"], 4, 2e-4),
        # From the campaign's near cluster along q3: the gap crosses its band.
        ("puma560", TICK_CASES["puma_cluster"][1], 2, 2e-4),
        # The Panda from the axes-1-3-7 start along q4.
        ("panda", Q_AXES137, 3, 2e-3),
    ],
)
def test_shared_corner_work_gives_each_corner_its_own_classification(
    name, q0, joint, step
):
    # TickClassifications shares work between corners; each corner's answer
    # must be exactly (bitwise) what classify_quantities gives it alone with
    # that corner's memory, whether the corners agree (shared objects) or not.
    params = params_of(name)
    memory = ClassifierMemory.empty()
    shared = distinct = 0
    for k in range(60):
        q = np.array(q0, dtype=float)
        q[joint] += k * step
        rq = quantities(name, q)
        tick = classify_tick(rq, params, WP, memory, DT)
        if len(tick.corners) == len(CORNERS):
            ids = {id(c.classification) for c in tick.corners}
            shared += len(ids) < len(CORNERS)
            distinct += len(ids) > 1
        for corner, previous in zip(tick.corners, memory.directions, strict=False):
            alone = classify_quantities(rq, corner_params(params, corner.key), previous)
            np.testing.assert_array_equal(
                corner.classification.singular_mask, alone.singular_mask
            )
            assert len(corner.directions) == len(alone.directions)
            for a, b in zip(corner.directions, alone.directions, strict=True):
                _same_direction(a, b)
        memory = tick.memory()
    assert shared > 0
    if name == "puma560":
        assert distinct > 0
