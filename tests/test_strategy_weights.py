"""``core.strategy_weights``: the strategy weight w across the border of the
singular neighbourhood.

Oracles: eq. (17)'s w_beta written out here, the schedules' end points, and
sweeps of the eigenvalue (slow, fast, back and forth) in which the applied
weight may move by at most the larger of its rate step and the schedules'
own change per tick (the issue's "each blend continuous").
"""

import dataclasses
import math

import numpy as np
import pytest

from singularity_osc.core.strategy_weights import (
    WeightParams,
    entry_weight,
    rank_weights,
    rate_bounded_weight,
    weight_of,
)

WP = WeightParams()
LAMBDA_MIN = 0.05  # the Panda's
DT = 1e-3


def w_beta(x, beta):
    x = min(max(x, 0.0), 1.0)
    return (1 - math.exp(-beta * math.sin(math.pi * x / 2))) / (1 - math.exp(-beta))


def early(lam, params=WP, lambda_min=LAMBDA_MIN):
    """The early schedule, from its documented band [inner, 1] lambda_min."""
    x = (lambda_min - lam) / ((1 - params.inner) * lambda_min)
    return w_beta(x, params.beta)


def late(lam, params=WP, lambda_min=LAMBDA_MIN):
    """The late schedule: band [late_inner, late_outer] lambda_min."""
    outer, inner = params.late_outer * lambda_min, params.late_inner * lambda_min
    return w_beta((outer - lam) / (outer - inner), params.beta)


# ------------------------------------------------------------ entry_weight


@pytest.mark.parametrize("inner", [0.25, 0.5])
@pytest.mark.parametrize("beta", [0.3, 1.0, 3.0])
def test_entry_weight_is_0_at_lambda_min_and_1_at_inner_lambda_min(beta, inner):
    assert entry_weight(LAMBDA_MIN, LAMBDA_MIN, beta, inner) == 0.0
    assert entry_weight(2 * LAMBDA_MIN, LAMBDA_MIN, beta, inner) == 0.0
    assert entry_weight(inner * LAMBDA_MIN, LAMBDA_MIN, beta, inner) == pytest.approx(
        1.0, abs=1e-15
    )
    assert entry_weight(0.0, LAMBDA_MIN, beta, inner) == pytest.approx(1.0, abs=1e-15)
    p = WeightParams(beta=beta, inner=inner)
    for lam in np.linspace(0, 1.2 * LAMBDA_MIN, 25):
        assert entry_weight(lam, LAMBDA_MIN, beta, inner) == pytest.approx(
            early(lam, p), abs=1e-12
        )


def test_entry_weight_is_monotone_and_lipschitz_in_lambda():
    lams = np.linspace(1.2 * LAMBDA_MIN, 0.0, 6001)
    w = np.array([entry_weight(x, LAMBDA_MIN, WP.beta, WP.inner) for x in lams])
    h = lams[0] - lams[1]
    assert np.all(np.diff(w) >= 0)
    slope = WP.beta * math.pi / 2 / (1 - math.exp(-WP.beta))
    assert np.max(np.diff(w)) <= slope * h / ((1 - WP.inner) * LAMBDA_MIN) * (1 + 1e-9)


def test_the_late_schedule_is_below_the_early_one():
    for lam in np.linspace(0, 1.2 * LAMBDA_MIN, 121):
        assert late(lam) <= early(lam) + 1e-15
    assert late(WP.late_outer * LAMBDA_MIN) == 0.0
    assert late(WP.late_inner * LAMBDA_MIN) == pytest.approx(1.0)


# ------------------------------------------------------------ rate bound


def test_rate_bounded_weight_moves_toward_early_by_at_most_step():
    assert rate_bounded_weight(0.0, 1.0, 0.0, 0.01) == pytest.approx(0.01)
    assert rate_bounded_weight(0.5, 0.0, 0.0, 0.01) == 0.0  # kept <= early
    assert rate_bounded_weight(0.5, 0.52, 0.0, 0.01) == pytest.approx(0.51)
    assert rate_bounded_weight(0.5, 0.505, 0.0, 0.01) == pytest.approx(0.505)
    # Kept >= late, however far behind it was.
    assert rate_bounded_weight(0.0, 1.0, 0.6, 0.01) == 0.6
    # Between the schedules whatever the inputs.
    rng = np.random.default_rng(0)
    for _ in range(1000):
        lo, hi = np.sort(rng.uniform(0, 1, 2))
        w = rate_bounded_weight(rng.uniform(0, 1), hi, lo, rng.uniform(0, 0.1))
        assert lo <= w <= hi


def eigenvalue_sweeps():
    """Eigenvalue trajectories (per tick): a slow entry, a fast one (the
    band in 20 ms), an entry and exit, a noisy one, and a jump."""
    t = np.arange(0, 1.0, DT)
    yield "slow", LAMBDA_MIN * (1.2 - 1.2 * t)
    yield "fast", np.clip(LAMBDA_MIN * (1.2 - 60 * t), 0, None)
    yield "in_and_out", LAMBDA_MIN * (0.6 + 0.6 * np.cos(2 * np.pi * t))
    rng = np.random.default_rng(1)
    yield (
        "noisy",
        np.clip(
            LAMBDA_MIN
            * (0.5 + 0.4 * np.sin(9 * t) + 0.05 * rng.standard_normal(len(t))),
            0,
            None,
        ),
    )
    yield "jump", np.where(t < 0.5, 1.2 * LAMBDA_MIN, 0.0)


@pytest.mark.parametrize("sweep", [name for name, _ in eigenvalue_sweeps()])
def test_rank_weight_in_a_sweep_moves_at_most_by_the_step_or_the_schedules(sweep):
    lam = dict(eigenvalue_sweeps())[sweep]
    step = DT / WP.entry_time
    previous = np.full(6, np.nan)
    history = []
    for x in lam:
        eig = np.array([x, 1.0, 2.0, 3.0, 4.0, 5.0])
        count = int(x <= LAMBDA_MIN)
        w = rank_weights(eig, count, previous, LAMBDA_MIN, WP, DT)
        assert np.all(np.isnan(w[count:]))
        history.append(w[0])
        previous = w
    w = np.array(history)
    inside = ~np.isnan(w)
    assert inside.any()
    lam_in = lam[inside]
    w_in = w[inside]
    e = np.array([early(x) for x in lam_in])
    lt = np.array([late(x) for x in lam_in])
    assert np.all(w_in >= lt - 1e-12) and np.all(w_in <= e + 1e-12)
    # Consecutive ticks inside the set: |dw| <= max(step, |d early|, |d late|).
    both = inside[1:] & inside[:-1]
    dw = np.abs(np.diff(w))[both]
    de = np.abs(np.diff([early(x) for x in lam]))[both]
    dl = np.abs(np.diff([late(x) for x in lam]))[both]
    assert np.all(dw <= np.maximum(step, np.maximum(de, dl)) + 1e-12)
    # Entering, a rank starts from the late schedule (0 at lambda_min) and
    # takes its first step: from 0 outside the set (no strategy) to at most
    # max(step, early), the same bound.
    first = int(np.argmax(inside))
    lf, ef = late(lam[first]), early(lam[first])
    assert w[first] == pytest.approx(min(ef, max(lf, lf + step)), abs=1e-12)
    if sweep == "slow":
        # 1.2 s across the band: the early schedule moves by less than the
        # step per tick, so w follows it exactly once it caught up.
        np.testing.assert_allclose(w_in[-500:], e[-500:], atol=1e-12)
    if sweep == "fast":
        # The band in 20 ms: w blends over at least 1 / step ticks unless
        # the late schedule pulls it up (it reaches 1 at late_inner).
        reaches = np.flatnonzero(w_in >= 1.0 - 1e-12)[0]
        assert reaches >= min(int(1 / step), int(np.flatnonzero(lt >= 1.0 - 1e-12)[0]))


def test_rank_weights_are_nan_beyond_the_count_and_per_rank():
    eig = np.array([0.0, 0.02, 0.04, 0.3, 0.5, 1.0])
    previous = np.array([1.0, 0.2, np.nan, np.nan, np.nan, np.nan])
    w = rank_weights(eig, 3, previous, LAMBDA_MIN, WP, DT)
    assert np.all(np.isnan(w[3:])) and not np.any(np.isnan(w[:3]))
    step = DT / WP.entry_time
    # Rank 0 at lambda = 0: both schedules 1.
    assert w[0] == 1.0
    # Rank 1 continues from 0.2 toward early(0.02) by one step (or to late).
    expected = min(max(0.2 + min(early(0.02) - 0.2, step), late(0.02)), early(0.02))
    assert w[1] == pytest.approx(expected, abs=1e-12)
    # Rank 2 is new (NaN before): it starts from the late schedule.
    assert w[2] == pytest.approx(min(late(0.04) + step, early(0.04)), abs=1e-12)
    assert np.all(np.isnan(rank_weights(eig, 0, previous, LAMBDA_MIN, WP, DT)))


def test_weight_of_is_the_ranks_weight_at_its_eigenvalue_and_linear_between():
    eig = np.array([0.001, 0.03, 0.2, 0.3, 0.5, 1.0])
    weights = np.array([1.0, 0.4, np.nan, np.nan, np.nan, np.nan])
    assert weight_of(weights, eig, 0.001) == 1.0
    assert weight_of(weights, eig, 0.03) == 0.4
    assert weight_of(weights, eig, 0.2) == 0.0  # not singular: no strategy
    # Between two ranks (a degenerate cluster's direction): linear in lambda.
    assert weight_of(weights, eig, 0.0155) == pytest.approx(0.7, abs=1e-12)
    assert weight_of(weights, eig, 0.115) == pytest.approx(0.2, abs=1e-12)
    assert weight_of(weights, eig, 0.0) == 1.0  # below the first: the first's
    # Continuous: a sweep of lambda moves the weight by at most the slope
    # of the steepest interval times the sweep step.
    sweep = np.linspace(0.0, 1.2, 12001)
    w = np.array([weight_of(weights, eig, x) for x in sweep])
    slope = max(0.6 / 0.029, 0.4 / 0.17)
    assert np.abs(np.diff(w)).max() <= slope * (sweep[1] - sweep[0]) + 1e-12


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(WeightParams)])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_weight_params_refuse_non_positive_values(field, bad):
    with pytest.raises(ValueError, match=field):
        WeightParams(**{field: bad})


@pytest.mark.parametrize(
    "changes",
    [
        {"inner": 1.0},
        {"late_inner": 0.5, "late_outer": 0.5},
        {"late_inner": 0.6, "late_outer": 0.5},
        {"late_outer": 1.5},
    ],
)
def test_weight_params_refuse_inconsistent_bands(changes):
    with pytest.raises(ValueError, match="WeightParams"):
        WeightParams(**changes)
