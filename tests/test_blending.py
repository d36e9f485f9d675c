"""The blending function of eq. (17) against its closed form and its limits."""

import math

import numpy as np
import pytest

from singularity_osc.core.blending import blend

BETAS = (1e-300, 1e-12, 1e-6, 0.1, 1.0, 5.0, 50.0, 1000.0)


def oracle(x: float, beta: float) -> float:
    """Eq. (17) written directly (fine away from beta -> 0)."""
    s = math.sin(math.pi * min(max(x, 0.0), 1.0) / 2)
    return (1 - math.exp(-beta * s)) / (1 - math.exp(-beta))


@pytest.mark.parametrize("beta", BETAS)
def test_endpoints_are_zero_and_one(beta):
    assert blend(0.0, beta) == 0.0
    assert blend(1.0, beta) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("beta", BETAS)
def test_monotone_increasing_and_in_unit_interval(beta):
    w = blend(np.linspace(0.0, 1.0, 1001), beta)
    assert np.all(np.diff(w) >= 0.0)
    assert np.all((w >= 0.0) & (w <= 1.0 + 1e-15))


@pytest.mark.parametrize("beta", (0.1, 1.0, 5.0, 50.0))
def test_matches_closed_form(beta):
    for x in np.linspace(0.0, 1.0, 11):
        assert blend(x, beta) == pytest.approx(oracle(x, beta), rel=1e-12, abs=1e-15)


def test_larger_beta_rises_faster():
    x = np.linspace(0.05, 0.95, 19)
    assert np.all(blend(x, 10.0) > blend(x, 1.0))


def test_clamps_x_to_unit_interval():
    np.testing.assert_array_equal(blend(np.array([-3.0, -1e-9]), 2.0), [0.0, 0.0])
    np.testing.assert_allclose(blend(np.array([1.0 + 1e-9, 7.0]), 2.0), [1.0, 1.0])


@pytest.mark.parametrize("beta", (1e-300, 5e-324, 1e-12, 1e-9, 1.01e-9))
def test_small_beta_tends_to_sine(beta):
    x = np.linspace(0.0, 1.0, 21)
    np.testing.assert_allclose(blend(x, beta), np.sin(np.pi * x / 2), atol=1e-9)


def test_continuous_across_the_series_switch():
    # The implementation switches to a series below beta = 1e-9.
    x = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(blend(x, 0.999e-9), blend(x, 1.001e-9), atol=1e-15)


def test_small_beta_first_order_term():
    # d w / d beta at beta = 0 is s (1 - s) / 2, s = sin(pi x / 2).
    x = np.linspace(0.0, 1.0, 11)
    s = np.sin(np.pi * x / 2)
    beta = 1e-4
    np.testing.assert_allclose(
        (blend(x, beta) - s) / beta, s * (1 - s) / 2, rtol=1e-3, atol=1e-12
    )


def test_scalar_in_float_out_array_keeps_shape():
    assert isinstance(blend(0.3, 2.0), float)
    assert blend(np.zeros((2, 3)), 2.0).shape == (2, 3)


def test_nan_propagates():
    assert math.isnan(blend(float("nan"), 2.0))


@pytest.mark.parametrize("beta", (0.0, -1.0, float("nan"), float("inf")))
def test_bad_beta_raises(beta):
    with pytest.raises(ValueError, match="beta"):
        blend(0.5, beta)
