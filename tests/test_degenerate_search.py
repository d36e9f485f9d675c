"""``core.degenerate``: the closed-form optimum on the circle against a dense
scan of the circle (an independent oracle), and the rule that a warm start
never changes the verdict of the search."""

import numpy as np
import pytest

from singularity_osc.core.degenerate import (
    SearchOptions,
    circle_local_optimum,
    circle_optimum,
    displacement,
    search,
)

# 200,001 angles over the half circle (d is even in x): spacing 1.6e-5 rad.
ANGLES = np.linspace(0.0, np.pi, 200_001)
CIRCLE = np.stack([np.cos(ANGLES), np.sin(ANGLES)], axis=1)


def random_forms(m, rng):
    A = rng.standard_normal((m, 2, 2))
    return A + A.transpose(0, 2, 1)


def d2(A, x):
    D = displacement(A, x)
    return float(D @ D)


def scanned(A):
    D = np.einsum("kp,jpq,kq->kj", CIRCLE, A, CIRCLE)
    return (D**2).sum(axis=1)


@pytest.mark.parametrize("m", [1, 2, 3, 6])
@pytest.mark.parametrize("maximise", [False, True])
def test_circle_optimum_is_the_global_optimum_of_a_dense_scan(m, maximise):
    rng = np.random.default_rng(m)
    for _ in range(50):
        A = random_forms(m, rng)
        x = circle_optimum(A, maximise)
        assert np.linalg.norm(x) == pytest.approx(1.0, abs=1e-12)
        values = scanned(A)
        if maximise:
            assert d2(A, x) >= values.max() - 1e-12
        else:
            assert d2(A, x) <= values.min() + 1e-12


def test_circle_optimum_without_the_second_harmonic():
    """A_j = diag(a_j, a_j): d^2 is constant on the circle, so the quartic
    vanishes; any unit x is optimal and the function must still return one."""
    A = np.array([np.eye(2) * 0.3, np.eye(2) * -0.1])
    for maximise in (False, True):
        x = circle_optimum(A, maximise)
        assert np.linalg.norm(x) == pytest.approx(1.0)
        assert d2(A, x) == pytest.approx(0.1)


def sign_flipped(A, S, rng):
    """The forms after flipping the basis columns by S (diagonal +-1) and the
    lost task directions by random signs s: ``A_j -> s_j S A_j S``."""
    s = rng.choice([-1.0, 1.0], size=len(A))
    return s[:, None, None] * (S @ A @ S)


@pytest.mark.parametrize("signs", [(1, -1), (-1, 1), (-1, -1)])
def test_cold_search_is_invariant_under_a_sign_flip_of_the_basis(signs):
    """Flipping basis columns maps A_j to s_j S A_j S; the optimum value may
    not change (the local COBYLA search's did: the chart flips with S)."""
    rng = np.random.default_rng(7)
    S = np.diag(np.array(signs, dtype=float))
    options = SearchOptions()
    for _ in range(50):
        A = random_forms(2, rng)
        flipped = sign_flipped(A, S, rng)
        for maximise in (False, True):
            a = d2(A, search(A, maximise=maximise, options=options))
            b = d2(flipped, search(flipped, maximise=maximise, options=options))
            assert a == pytest.approx(b, rel=1e-9, abs=1e-15)


def two_minima_forms():
    """D(phi) = (0.02 cos phi, 0.01 sin phi + 0.002) with phi = 2 t: a local
    minimum of d at x = (1, 1)/sqrt 2 (d = 0.012) and the global one at
    x = (1, -1)/sqrt 2 (d = 0.008)."""
    return np.array([[[0.02, 0.0], [0.0, -0.02]], [[0.002, 0.01], [0.01, 0.002]]])


def two_maxima_forms():
    """D(phi) = (0.02 cos phi + 0.004, 0.01 sin phi): the global maximum of d
    at x = (1, 0) (d = 0.024), a local one at x = (0, 1) (d = 0.016)."""
    return np.array([[[0.024, 0.0], [0.0, -0.016]], [[0.0, 0.01], [0.01, 0.0]]])


def unit(x):
    x = np.asarray(x, dtype=float)
    return x / np.linalg.norm(x)


def test_the_example_forms_have_the_optima_they_claim():
    for A, x, d in [
        (two_minima_forms(), unit([1, 1]), 0.012),
        (two_minima_forms(), unit([1, -1]), 0.008),
        (two_maxima_forms(), unit([1, 0]), 0.024),
        (two_maxima_forms(), unit([0, 1]), 0.016),
    ]:
        assert np.sqrt(d2(A, x)) == pytest.approx(d, rel=1e-3)
    assert np.sqrt(scanned(two_minima_forms()).min()) == pytest.approx(0.008, 1e-3)
    assert np.sqrt(scanned(two_maxima_forms()).max()) == pytest.approx(0.024, 1e-3)


def test_warm_type2_search_is_kept_only_when_it_gives_type2():
    A = two_minima_forms()
    warm = unit([1.0, 0.9])
    options = SearchOptions()
    local = search(A, maximise=False, options=options, warm_start=warm)
    assert np.sqrt(d2(A, local)) == pytest.approx(0.012, rel=1e-3)  # stays local
    # With d_min = 0.01 the local minimum is not Type 2: the cold search runs.
    x = search(A, maximise=False, options=options, warm_start=warm, keep_warm=0.01)
    assert np.sqrt(d2(A, x)) == pytest.approx(0.008, rel=1e-3)
    # With d_min = 0.015 it is, and the warm (continuous) answer is kept.
    x = search(A, maximise=False, options=options, warm_start=warm, keep_warm=0.015)
    np.testing.assert_allclose(x, local)


def test_warm_type1_search_is_kept_only_when_it_gives_type1():
    A = two_maxima_forms()
    warm = unit([0.1, 1.0])
    options = SearchOptions()
    local = search(A, maximise=True, options=options, warm_start=warm)
    assert np.sqrt(d2(A, local)) == pytest.approx(0.016, rel=1e-3)
    x = search(A, maximise=True, options=options, warm_start=warm, keep_warm=0.02)
    assert np.sqrt(d2(A, x)) == pytest.approx(0.024, rel=1e-3)
    x = search(A, maximise=True, options=options, warm_start=warm, keep_warm=0.01)
    np.testing.assert_allclose(x, local)


def descent_on_the_scan(A, x0, maximise):
    """Oracle for ``circle_local_optimum``: walk the dense scan of the half
    circle (periodic: t and t + pi are the same direction) from the point
    nearest ``x0`` to neighbours that are better, until none is."""
    values = -scanned(A) if maximise else scanned(A)
    values = values[:-1]  # the last angle (pi) repeats the first (0)
    n = len(values)
    i = int(np.argmax(np.abs(CIRCLE[:-1] @ x0)))
    while True:
        left, right = values[(i - 1) % n], values[(i + 1) % n]
        if min(left, right) >= values[i]:
            return CIRCLE[i]
        i = (i - 1) % n if left < right else (i + 1) % n


@pytest.mark.parametrize("m", [1, 2, 3, 6])
@pytest.mark.parametrize("maximise", [False, True])
def test_circle_local_optimum_is_the_optimum_a_descent_reaches(m, maximise):
    rng = np.random.default_rng(100 + m)
    for _ in range(30):
        A = random_forms(m, rng)
        x0 = unit(rng.standard_normal(2))
        x = circle_local_optimum(A, x0, maximise)
        oracle = descent_on_the_scan(A, x0, maximise)
        assert np.linalg.norm(x) == pytest.approx(1.0, abs=1e-12)
        assert x @ x0 >= 0.0  # signed along the warm start
        assert abs(x @ oracle) == pytest.approx(1.0, abs=1e-8)  # same direction
        # and it is a stationary point at least as good as the scan's
        if maximise:
            assert d2(A, x) >= d2(A, oracle) - 1e-12
        else:
            assert d2(A, x) <= d2(A, oracle) + 1e-12


def test_circle_local_optimum_at_an_optimum_stays_there():
    A = two_minima_forms()
    for x0 in (unit([1, 1]), unit([1, -1]), -unit([1, 1])):
        np.testing.assert_allclose(circle_local_optimum(A, x0, False), x0, atol=1e-9)


@pytest.mark.parametrize("signs", [(1, -1), (-1, 1), (-1, -1)])
def test_warm_search_follows_a_sign_flip_of_the_basis(signs):
    """With the basis columns flipped by S and the warm start with them, the
    warm solution is S times the unflipped one: same direction, same type."""
    rng = np.random.default_rng(11)
    S = np.diag(np.array(signs, dtype=float))
    options = SearchOptions()
    for _ in range(50):
        A = random_forms(2, rng)
        flipped = sign_flipped(A, S, rng)
        warm = unit(rng.standard_normal(2))
        for maximise in (False, True):
            for keep in (None, 0.5, 2.0):
                x = search(
                    A,
                    maximise=maximise,
                    options=options,
                    warm_start=warm,
                    keep_warm=keep,
                )
                y = search(
                    flipped,
                    maximise=maximise,
                    options=options,
                    warm_start=S @ warm,
                    keep_warm=keep,
                )
                assert abs((S @ x) @ y) == pytest.approx(1.0, abs=1e-8)
