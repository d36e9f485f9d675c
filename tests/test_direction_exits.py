"""The per-direction exit transition (section 2.2.4, eq. 20) of
``core.task_control``: which directions are exiting (``update_direction_exits``)
and their command (``exit_task_command``).

Oracles: Khatib's (1987) velocity-saturated law and the PD law along one
direction written out here, eq. (20) in closed form, and a simulated unit
mass along the direction (the exit ends at the goal, never faster than its
ramped limit). Replaces the test of the old whole-neighbourhood
``ExitTransition`` system, which no longer exists.
"""

import dataclasses

import numpy as np
import pytest

from singularity_osc.core.task_control import (
    EXIT_FOLLOW_OVERLAP,
    EXIT_MATCH_OVERLAP,
    DirectionExit,
    ExitTransitionParams,
    TaskGains,
    direction_exit_command,
    exit_task_command,
    normal_task_command,
    start_direction_exit,
    update_direction_exits,
)

DT = 1e-3
GAINS = TaskGains()  # kp 100, kv 20 in both blocks
# Different gains per block, for the per-block checks.
MIXED_GAINS = TaskGains(kp_translation=100.0, kv_translation=20.0,
                        kp_rotation=50.0, kv_rotation=10.0)  # fmt: skip
PARAMS = ExitTransitionParams(
    v_default_translation=0.2,
    v_default_rotation=0.5,
    ramp_rate_translation=20.0,  # 0.02 m/s per tick
    ramp_rate_rotation=50.0,  # 0.05 rad/s per tick
    tolerance_translation=0.005,
    tolerance_rotation=0.02,
)
NAN = np.nan


def random_orthogonal(n, rng):
    Q, R = np.linalg.qr(rng.standard_normal((n, n)))
    return Q * np.sign(np.diag(R))


def rotated(U, angle, i=5, j=4):
    """U with columns i and j turned by ``angle`` in their plane."""
    U = U.copy()
    c, s = np.cos(angle), np.sin(angle)
    U[:, [i, j]] = U[:, [i, j]] @ np.array([[c, -s], [s, c]])
    return U


U0 = random_orthogonal(6, np.random.default_rng(0))
V_REL = np.array([0.05, -0.1, 0.02, 0.3, 0.0, -0.2])  # V - V_d


def weights(*values):
    """Rank weights (6): the given ones for ranks 0, 1, ..., NaN beyond."""
    out = np.full(6, NAN)
    out[: len(values)] = values
    return out


# ------------------------------------------------------ which directions


def test_an_exit_starts_when_a_rank_s_weight_drops_below_1():
    exits = update_direction_exits([], U0, weights(0.99), weights(1.0), V_REL, PARAMS)
    (x,) = exits
    # Rank 0 (the smallest eigenvalue) is the last SVD column.
    np.testing.assert_array_equal(x.u, U0[:, 5])
    assert x.v_max == pytest.approx(abs(U0[:, 5] @ V_REL), rel=1e-14)
    np.testing.assert_array_equal(
        x.pack(), start_direction_exit(U0[:, 5], V_REL, PARAMS).pack()
    )
    # Rank 1 is column 4; both ranks leaving start two exits.
    two = update_direction_exits(
        [], U0, weights(0.5, 0.8), weights(1.0, 1.0), V_REL, PARAMS
    )
    assert len(two) == 2
    np.testing.assert_array_equal(two[0].u, U0[:, 5])
    np.testing.assert_array_equal(two[1].u, U0[:, 4])
    # Only the rank that left: rank 1 stays owned by its strategy.
    (only,) = update_direction_exits(
        [], U0, weights(1.0, 0.8), weights(1.0, 1.0), V_REL, PARAMS
    )
    np.testing.assert_array_equal(only.u, U0[:, 4])


@pytest.mark.parametrize(
    ("now", "before"),
    [
        (weights(1.0), weights(1.0)),  # still owned by the strategy
        (weights(0.7), weights(0.8)),  # was not at 1: no exit to start
        (weights(0.7), weights(NAN)),  # entering, not leaving
        (weights(NAN), weights(1.0)),  # the rank left the singular set at once
        (weights(), weights()),  # outside the neighbourhood
    ],
)
def test_no_exit_starts_otherwise(now, before):
    assert update_direction_exits([], U0, now, before, V_REL, PARAMS) == []


def test_an_exit_is_cancelled_when_the_weight_is_back_at_1():
    (x,) = update_direction_exits([], U0, weights(0.9), weights(1.0), V_REL, PARAMS)
    # Still below 1: it stays (and is not started twice).
    kept = update_direction_exits([x], U0, weights(0.8), weights(0.9), V_REL, PARAMS)
    assert len(kept) == 1
    again = update_direction_exits([x], U0, weights(0.8), weights(1.0), V_REL, PARAMS)
    assert len(again) == 1 and again[0].v_max == x.v_max  # not restarted
    # Back at 1: the strategy owns the direction again.
    assert (
        update_direction_exits([x], U0, weights(1.0), weights(0.8), V_REL, PARAMS) == []
    )
    # Other ranks at 1 do not cancel it.
    kept = update_direction_exits(
        [x], U0, weights(0.8, 1.0), weights(0.9, 1.0), V_REL, PARAMS
    )
    assert len(kept) == 1
    # Leaving again restarts from the new exit speed.
    V_new = 2.0 * V_REL
    (y,) = update_direction_exits([], U0, weights(0.9), weights(1.0), V_new, PARAMS)
    assert y.v_max == pytest.approx(2.0 * x.v_max)


def test_an_exit_outside_the_singular_set_is_kept():
    # The rank has left the singular set (NaN weight): the exit goes on until
    # its own end (exit_task_command), along its SVD column.
    (x,) = update_direction_exits([], U0, weights(0.9), weights(1.0), V_REL, PARAMS)
    (y,) = update_direction_exits([x], U0, weights(), weights(0.9), V_REL, PARAMS)
    np.testing.assert_array_equal(y.u, x.u)
    assert y.v_max == x.v_max


def test_an_exit_follows_its_svd_column_and_its_sign():
    (x,) = update_direction_exits([], U0, weights(0.9), weights(1.0), V_REL, PARAMS)
    # The SVD flips the column's sign: the exit keeps its own sign.
    U = U0.copy()
    U[:, 5] *= -1
    (y,) = update_direction_exits([x], U, weights(0.9), weights(0.9), V_REL, PARAMS)
    np.testing.assert_array_equal(y.u, x.u)
    # The column turns (0.3 rad): the exit turns with it, sign aligned.
    U = rotated(U0, 0.3)
    (y,) = update_direction_exits([x], -U, weights(0.9), weights(0.9), V_REL, PARAMS)
    np.testing.assert_allclose(y.u, U[:, 5], atol=1e-15)
    assert y.u @ x.u == pytest.approx(np.cos(0.3))
    # The column order swaps (another singular value became smaller): it
    # follows the column it overlaps most, now column 4.
    U = U0[:, [0, 1, 2, 3, 5, 4]]
    (y,) = update_direction_exits([x], U, weights(0.9), weights(0.9), V_REL, PARAMS)
    np.testing.assert_array_equal(y.u, x.u)
    # A frozen value: following makes a new exit, the old one is unchanged.
    assert dataclasses.is_dataclass(x)
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.v_max = 1.0  # type: ignore[misc]


def basis_with_overlaps(u, a):
    """An orthonormal basis Q whose first column overlaps the unit u by a and
    each other column by b = sqrt((1 - a^2) / 5): W has u as its first
    column, the Householder H maps e_1 onto (a, b, ..., b), and Q = W H."""
    W, R = np.linalg.qr(np.column_stack([u, np.eye(6)[:, 1:]]))
    W = W * np.sign(np.diag(R))
    b = np.sqrt((1 - a * a) / 5)
    h = np.eye(6)[0] - np.array([a, b, b, b, b, b])
    return W @ (np.eye(6) - 2 * np.outer(h, h) / (h @ h)), b


def test_an_exit_is_dropped_when_its_column_has_turned_away():
    (x,) = update_direction_exits([], U0, weights(0.9), weights(1.0), V_REL, PARAMS)
    # Just above the threshold (0.51; the others 0.39) it is kept, snapped
    # onto the column it overlaps most, sign aligned.
    Q, b = basis_with_overlaps(x.u, EXIT_FOLLOW_OVERLAP + 0.01)
    np.testing.assert_allclose(Q.T @ Q, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(Q.T @ x.u, [0.51, *[b] * 5], atol=1e-12)
    (y,) = update_direction_exits([x], Q, weights(), weights(), V_REL, PARAMS)
    np.testing.assert_allclose(y.u, Q[:, 0], atol=1e-15)
    (y,) = update_direction_exits([x], -Q, weights(), weights(), V_REL, PARAMS)
    np.testing.assert_allclose(y.u, Q[:, 0], atol=1e-15)
    # Just below (0.49, the others 0.39): no column is it any more.
    Q, _ = basis_with_overlaps(x.u, EXIT_FOLLOW_OVERLAP - 0.01)
    assert np.abs(Q.T @ x.u).max() < EXIT_FOLLOW_OVERLAP
    assert update_direction_exits([x], Q, weights(), weights(), V_REL, PARAMS) == []


def test_a_new_exit_needs_its_rank_s_column_free():
    # An exit that overlaps rank 0's column by more than EXIT_MATCH_OVERLAP
    # is that rank's: no second one starts.
    u = rotated(U0, 0.2)[:, 5]  # overlap cos(0.2) = 0.98 > 0.9
    assert abs(u @ U0[:, 5]) > EXIT_MATCH_OVERLAP
    mine = start_direction_exit(u, V_REL, PARAMS)
    # (Following snaps it onto the column first.)
    kept = update_direction_exits([mine], U0, weights(0.9), weights(1.0), V_REL, PARAMS)
    assert len(kept) == 1
    # The weight back at 1 cancels it too.
    assert (
        update_direction_exits([mine], U0, weights(1.0), weights(0.9), V_REL, PARAMS)
        == []
    )


def test_start_weights_the_parameters_by_the_translation_part():
    for u, t in (
        (np.array([1.0, 0, 0, 0, 0, 0]), 1.0),
        (np.array([0, 0, 0, 0, 0, 1.0]), 0.0),
        (np.array([0.6, 0, 0, 0.8, 0, 0]), 0.36),
    ):
        x = start_direction_exit(u, V_REL, PARAMS)
        r = 1.0 - t
        assert x.v_default == pytest.approx(0.2 * t + 0.5 * r)
        assert x.ramp == pytest.approx(20.0 * t + 50.0 * r)
        assert x.tolerance == pytest.approx(0.005 * t + 0.02 * r)
        assert x.v_max == pytest.approx(abs(u @ V_REL))


def test_pack_and_unpack_round_trip():
    x = DirectionExit(U0[:, 2].copy(), 0.12, 0.2, 20.0, 0.005)
    packed = x.pack()
    assert packed.shape == (DirectionExit.SIZE,)
    y = DirectionExit.unpack(packed)
    np.testing.assert_array_equal(y.u, x.u)
    assert (y.v_max, y.v_default, y.ramp, y.tolerance) == (0.12, 0.2, 20.0, 0.005)
    # The unpacked u is a copy: editing the vector does not change it.
    packed[0] = 99.0
    assert y.u[0] == x.u[0]


# ------------------------------------------------------ the command


def khatib_along(u, e, V, V_d, A_d, gains, v_max):
    """Eq. (20)'s command along u, written out: xdot_c = u^T (kp / kv) e,
    nu = min(1, v_max / |xdot_c|), F_u = u^T A_d + kv_u (u^T V_d + nu xdot_c -
    u^T V), kv_u = u^T diag(kv) u."""
    kp = np.repeat([gains.kp_translation, gains.kp_rotation], 3)
    kv = np.repeat([gains.kv_translation, gains.kv_rotation], 3)
    xdot_c = float(u @ (kp / kv * e))
    nu = min(1.0, v_max / abs(xdot_c)) if xdot_c != 0 else 1.0
    kv_u = float(u @ (kv * u))
    return float(u @ A_d) + kv_u * (u @ V_d + nu * xdot_c - u @ V), nu


RNG = np.random.default_rng(4)
E_FAR = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2])
V = RNG.uniform(-0.2, 0.2, 6)
V_D = RNG.uniform(-0.1, 0.1, 6)
A_D = RNG.uniform(-1.0, 1.0, 6)


@pytest.mark.parametrize("gains", [GAINS, MIXED_GAINS])
def test_exit_command_replaces_only_the_exiting_directions_part(gains):
    F = normal_task_command(E_FAR, V, V_D, A_D, gains)
    exits = [
        DirectionExit(U0[:, 5].copy(), 0.05, 0.2, 20.0, 0.005),
        DirectionExit(U0[:, 3].copy(), 0.3, 0.5, 50.0, 0.02),
    ]
    F_exit, _ = exit_task_command(F, exits, E_FAR, V, V_D, A_D, gains, DT)
    # Along the other directions: the normal command.
    others = U0[:, [0, 1, 2, 4]]
    np.testing.assert_allclose(others.T @ F_exit, others.T @ F, atol=1e-12)
    # Along each exiting direction: eq. (20)'s, saturated here (nu < 1).
    for x in exits:
        expected, nu = khatib_along(x.u, E_FAR, V, V_D, A_D, gains, x.v_max)
        assert nu < 1
        assert x.u @ F_exit == pytest.approx(expected, abs=1e-12)
        got, nu_got = direction_exit_command(x.u, E_FAR, V, V_D, A_D, gains, x.v_max)
        assert got == pytest.approx(expected, abs=1e-12) and nu_got == nu
    # No exits: the command passes unchanged.
    same, left = exit_task_command(F, [], E_FAR, V, V_D, A_D, gains, DT)
    np.testing.assert_array_equal(same, F)
    assert left == []


def test_saturated_exit_moves_at_v_max_relative_to_the_goal():
    u = U0[:, 5]
    v_max = 0.07
    _, nu = direction_exit_command(u, E_FAR, V, V_D, A_D, GAINS, v_max)
    assert nu < 1
    # F_u = u^T A_d + kv (u^T V_d + nu xdot_c - u^T V) vanishes (A_d = 0)
    # at u^T V = u^T V_d +- v_max: the speed relative to the goal is v_max,
    # toward the goal.
    zero_A = np.zeros(6)
    F0, _ = direction_exit_command(u, E_FAR, np.zeros(6), V_D, zero_A, GAINS, v_max)
    relative = F0 / GAINS.kv_translation - u @ V_D
    assert abs(relative) == pytest.approx(v_max, rel=1e-12)
    assert relative * (u @ E_FAR) > 0


@pytest.mark.parametrize("gains", [GAINS, MIXED_GAINS])
def test_with_nu_1_the_exit_command_is_the_pd_law_along_u(gains):
    e_small = 1e-4 * E_FAR / np.linalg.norm(E_FAR)
    kp = np.repeat([gains.kp_translation, gains.kp_rotation], 3)
    kv = np.repeat([gains.kv_translation, gains.kv_rotation], 3)
    pd = A_D + kp * e_small + kv * (V_D - V)
    # A pure translation and a pure rotation direction with any gains; a
    # mixed one when both blocks have the same gains.
    directions = [np.eye(6)[1], np.eye(6)[4]]
    if gains.kv_translation == gains.kv_rotation:
        directions += [U0[:, 5], U0[:, 0]]
    for u in directions:
        F_u, nu = direction_exit_command(u, e_small, V, V_D, A_D, gains, 0.2)
        assert nu == 1.0
        assert F_u == pytest.approx(u @ pd, abs=1e-12)
    # So when the exit ends nothing jumps: with the normal law also in its
    # PD regime, the exit command is the normal command.
    F = normal_task_command(e_small, V, V_D, A_D, gains)
    exits = [DirectionExit(u, 0.2, 0.2, 20.0, 1e-6) for u in directions]
    F_exit, _ = exit_task_command(F, exits, e_small, V, V_D, A_D, gains, DT)
    np.testing.assert_allclose(F_exit, F, atol=1e-12)


def test_v_max_is_ramped_by_eq20_toward_v_default():
    gains = GAINS
    for v0, v_def, rate in ((0.03, 0.2, 20.0), (0.9, 0.5, 50.0)):
        exits = [DirectionExit(U0[:, 5].copy(), v0, v_def, rate, 1e-9)]
        for k in range(1, 40):
            F = normal_task_command(E_FAR, V, V_D, A_D, gains)
            _, exits = exit_task_command(F, exits, E_FAR, V, V_D, A_D, gains, DT)
            (x,) = exits
            # Closed form: V_max(k) = V_0 +- k rate dt, clipped at V_def.
            if v_def > v0:
                expected = min(v0 + k * rate * DT, v_def)
            else:
                expected = max(v0 - k * rate * DT, v_def)
            assert x.v_max == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert x.v_max == v_def  # exactly, once reached


def test_the_command_of_a_tick_uses_its_v_max_before_the_ramp():
    x = DirectionExit(U0[:, 5].copy(), 0.05, 0.2, 20.0, 1e-9)
    F = normal_task_command(E_FAR, V, V_D, A_D, GAINS)
    F_exit, (y,) = exit_task_command(F, [x], E_FAR, V, V_D, A_D, GAINS, DT)
    expected, _ = khatib_along(x.u, E_FAR, V, V_D, A_D, GAINS, 0.05)
    assert x.u @ F_exit == pytest.approx(expected, abs=1e-12)
    assert y.v_max == pytest.approx(0.05 + 20.0 * DT)


def test_an_exit_ends_when_nu_is_1_and_the_error_along_u_is_within_tolerance():
    u = np.eye(6)[0]
    x = DirectionExit(u, 0.2, 0.2, 20.0, 0.005)

    def remaining(e, v_max=0.2):
        F = normal_task_command(e, V, V_D, A_D, GAINS)
        return exit_task_command(
            F, [dataclasses.replace(x, v_max=v_max)], e, V, V_D, A_D, GAINS, DT
        )[1]

    inside = np.array([0.004, 0.3, 0, 0, 0.5, 0])  # only u's error counts
    assert remaining(inside) == []
    assert remaining(np.array([0.005, 0, 0, 0, 0, 0])) == []  # the boundary
    assert len(remaining(np.array([0.0051, 0, 0, 0, 0, 0]))) == 1
    assert len(remaining(np.array([-0.0051, 0, 0, 0, 0, 0]))) == 1
    # Within tolerance but still saturated (nu < 1: v_max below the catch-up
    # speed kp / kv |e_u| = 0.02): it goes on.
    assert len(remaining(np.array([0.004, 0, 0, 0, 0, 0]), v_max=0.01)) == 1


def test_a_simulated_exit_reaches_the_goal_within_its_ramped_speed():
    """A unit mass along u (x'' = F_u, a fixed goal 0.2 m away, leaving at
    0.02 m/s away from it; the default parameters): its speed never exceeds
    the ramped V_max (the law is a first-order velocity servo toward +-V_max,
    which lags a rising limit from below), the limit rises at the ramp rate
    to V_def, and the exit ends with the error within tolerance and nu = 1,
    after which the PD law settles it."""
    params = ExitTransitionParams()
    u = np.eye(6)[0]
    x_pos, x_vel = 0.0, -0.02
    goal = 0.2
    exits = [start_direction_exit(u, x_vel * u, params)]
    assert exits[0].v_max == pytest.approx(0.02)
    limits, speeds, ended = [], [], None
    for k in range(3000):
        e = (goal - x_pos) * u
        V_now = x_vel * u
        F = normal_task_command(e, V_now, np.zeros(6), np.zeros(6), GAINS)
        limits.append(exits[0].v_max if exits else np.inf)
        F_exit, exits = exit_task_command(
            F, exits, e, V_now, np.zeros(6), np.zeros(6), GAINS, DT
        )
        if not exits and ended is None:
            ended = k
            assert abs(goal - x_pos) <= params.tolerance_translation
        x_vel += DT * float(u @ F_exit)
        x_pos += DT * x_vel
        speeds.append(abs(x_vel))
    assert ended is not None
    # The limit rose from the exit speed to V_def at the ramp rate.
    ramp = np.array(limits[:ended])
    assert ramp[0] == pytest.approx(0.02)
    assert ramp.max() == params.v_default_translation
    steps = np.diff(ramp)
    assert np.all((steps >= 0) & (steps <= params.ramp_rate_translation * DT + 1e-15))
    # 0.02 -> 0.2 m/s at 0.5 m/s^2: 0.36 s of ramp before the cruise.
    assert np.argmax(ramp == params.v_default_translation) == pytest.approx(360, abs=2)
    assert np.all(np.array(speeds[:ended]) <= ramp + 1e-12)
    assert max(speeds[:ended]) > 0.9 * params.v_default_translation
    assert abs(goal - x_pos) < 1e-4  # the PD law settles it afterwards


@pytest.mark.parametrize(
    "field", [f.name for f in dataclasses.fields(ExitTransitionParams)]
)
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ExitTransitionParams(**{field: value})
