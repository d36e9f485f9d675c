"""``core.osc``: the laws as joint accelerations, against the plant's own
forward dynamics and against eq. (14) written out again here.

Oracles: Drake's forward dynamics of the continuous plant (articulated-body
algorithm, nothing of this package), fed with ``A qdd + b + g``; the
KKT system of ``min qdd^T A qdd s.t. J qdd = a`` (the full-task law is its
solution); eq. (14) and its projectors formed here from ``J``, ``A^-1`` and
the classifier's directions; the blend's largest slope (continuity).
Inside the neighbourhood, eq. (14)'s promises are checked one by one: the
non-singular directions get ``F*``, each singular joint space task gets its
value, and the projector annihilates both.
"""

import dataclasses
import math

import numpy as np
import pytest
from robot_cases import robot_plant

from singularity_osc.core.blending import blend
from singularity_osc.core.classification import ClassifierParams, classify_quantities
from singularity_osc.core.osc import (
    OscParams,
    baseline_acceleration,
    blended_paper_acceleration,
    damped_inertia,
    full_task_acceleration,
    plain_inertia,
    posture_acceleration,
    ramped_speed,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.strategy_weights import WeightParams, entry_weight
from singularity_osc.core.task_split import task_split
from singularity_osc.models import get_robot_spec
from singularity_osc.models.panda import Q_AXES137, Q_OUTSTRETCHED, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES


def quantities(name, q, seed=0, speed=0.5):
    plant, info, context = robot_plant(name)
    v = speed * np.random.default_rng(seed).uniform(-1, 1, info.num_joints)
    plant.SetPositions(context, np.asarray(q, dtype=float))
    plant.SetVelocities(context, v)
    return compute_robot_quantities(plant, context, info.task_frame)


def forward_dynamics(name, rq, tau):
    """Drake's qdd for actuation tau at (rq.q, rq.v). The plant clamps its
    actuation to the effort limits, so the oracle holds only inside them."""
    plant, info, context = robot_plant(name)
    assert np.all(np.abs(tau) <= info.torque_limit), "Drake would clamp tau"
    plant.SetPositions(context, rq.q)
    plant.SetVelocities(context, rq.v)
    plant.get_actuation_input_port().FixValue(context, tau)
    n = len(rq.q)
    return plant.EvalTimeDerivatives(context).CopyToVector()[n:]


def params_of(name):
    return ClassifierParams(lambda_min=get_robot_spec(name).lambda_min)


def classified(name, rq):
    c = classify_quantities(rq, params_of(name))
    return c, task_split(c, rq.U, rq.J, rq.A_inv, rq.Lambda_inv)


def order_of(c):
    """The rows' order: decreasing singular value."""
    return np.argsort([-d.sigma for d in c.directions], kind="stable")


def kkt_acceleration(rq, a):
    """argmin qdd^T A qdd s.t. J qdd = a, from its KKT system."""
    n = rq.num_joints
    K = np.block([[rq.A, rq.J.T], [rq.J, np.zeros((6, 6))]])
    return np.linalg.solve(K, np.r_[np.zeros(n), a])[:n]


def consistent_inverse(A_inv, R):
    """``A^-1 R^T (R A^-1 R^T)^-1`` and ``I - Jbar R`` for rows R."""
    R = np.atleast_2d(R)
    Jbar = A_inv @ R.T @ np.linalg.inv(R @ A_inv @ R.T)
    return Jbar, np.eye(len(A_inv)) - Jbar @ R


F_STAR = np.array([0.4, -0.3, 0.5, 0.2, -0.6, 0.1])
# Near a singularity the full-task law's torque is ~ |F*| / sigma: a command
# small enough to stay inside the effort limits for Drake's oracle.
F_SMALL = 0.05 * F_STAR
REGULAR = {"puma560": PUMA_POSES["qn"], "panda": Q_READY}


def near(base, index, offset, **more):
    q = np.array(base, dtype=float)
    q[index] += offset
    for i, x in more.items():
        q[int(i[1:]) - 1] = x
    return q


Q3 = PUMA_POSES["elbow_lock"][2]
# Inside each robot's neighbourhood (RobotSpec.lambda_min), not at the
# singularity: the full-task law is finite there.
NEAR = {
    "puma_elbow+0.05": ("puma560", near(PUMA_POSES["elbow_lock"], 2, 0.05)),
    "panda_outstretched-0.05": ("panda", near(Q_OUTSTRETCHED, 3, -0.05)),
    # Two directions, one cluster (both near, singular values 0.0034, 0.0047).
    "puma_near_double": (
        "puma560",
        near(PUMA_POSES["elbow_wrist_double"], 2, 0.02, q5=0.01),
    ),
    # Two simple directions, singular values apart.
    "puma_near_double_apart": (
        "puma560",
        near(PUMA_POSES["elbow_wrist_double"], 2, 0.25, q5=0.02),
    ),
    # The Panda's axes 1-3-7 family 0.02 rad off in q4: two directions.
    "panda_axes137+0.05": ("panda", near(Q_AXES137, 3, 0.05)),
}
# At a singularity too (sigma_6 = 0).
NEIGHBOURHOOD = {
    **NEAR,
    "puma_double": ("puma560", np.array(PUMA_POSES["elbow_wrist_double"])),
    "panda_axes137": ("panda", np.array(Q_AXES137)),
}


@pytest.mark.parametrize("key", NEIGHBOURHOOD)
def test_the_cases_are_what_the_tests_assume(key):
    name, q = NEIGHBOURHOOD[key]
    rq = quantities(name, q)
    c, _ = classified(name, rq)
    eig = np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))
    m = int(np.sum(eig <= params_of(name).lambda_min))
    expected = 1 if key in ("puma_elbow+0.05", "panda_outstretched-0.05") else 2
    assert len(c.directions) == m == expected
    if key in NEAR:
        assert rq.sigma[-1] > 1e-4


# ------------------------------------------------------------ full task


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_baseline_with_plain_inertia_gives_the_commanded_acceleration(name):
    rq = quantities(name, REGULAR[name])
    qdd, _ = baseline_acceleration(rq, F_STAR - rq.Jdot_v, plain_inertia(rq))
    qdd_drake = forward_dynamics(name, rq, rq.A @ qdd + rq.b + rq.g)
    # 1e-8: Drake's ABA vs the Cholesky factor of A, cond(A) ~ 1e3, and
    # Coriolis terms of a 0.5 rad/s state; a missing b or Jdot v would be
    # off by ~0.1.
    np.testing.assert_allclose(qdd_drake, qdd, atol=1e-8)
    np.testing.assert_allclose(rq.J @ qdd_drake + rq.Jdot_v, F_STAR, atol=1e-8)
    # It is the A-minimum-norm solution of J qdd = a (KKT).
    np.testing.assert_allclose(qdd, kkt_acceleration(rq, F_STAR - rq.Jdot_v), atol=1e-9)


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_full_task_projector_is_a_dynamically_consistent_null_space(name):
    rq = quantities(name, REGULAR[name])
    _, N = baseline_acceleration(rq, F_STAR, plain_inertia(rq))
    n = rq.num_joints
    # Acceleration form: N qdd_2 does not change the task acceleration, and
    # A N is the torque form's N^T A (dynamically consistent).
    np.testing.assert_allclose(rq.J @ N, 0.0, atol=1e-10)
    np.testing.assert_allclose(N @ N, N, atol=1e-10)
    np.testing.assert_allclose(rq.A @ N, (rq.A @ N).T, atol=1e-9)
    # Its rank is the redundancy: 0 for the PUMA, 1 for the Panda.
    assert np.linalg.matrix_rank(N, tol=1e-8) == n - 6
    if n > 6:
        # A null-space acceleration leaves the task acceleration unchanged
        # (Drake).
        qdd_2 = N @ np.arange(1.0, n + 1)
        base = forward_dynamics(name, rq, rq.b + rq.g)
        moved = forward_dynamics(name, rq, rq.b + rq.g + rq.A @ qdd_2)
        assert np.linalg.norm(moved - base) > 1e-3
        np.testing.assert_allclose(rq.J @ moved, rq.J @ base, atol=1e-8)


@pytest.mark.parametrize("key", ["regular_panda", "regular_puma", *NEAR])
def test_full_task_acceleration_is_the_a_minimum_norm_solution(key):
    if key.startswith("regular"):
        name = "panda" if key == "regular_panda" else "puma560"
        q = REGULAR[name]
    else:
        name, q = NEAR[key]
    rq = quantities(name, q)
    a = F_STAR - rq.Jdot_v
    qdd = full_task_acceleration(rq, a)
    expected = kkt_acceleration(rq, a)
    # Near a singularity |qdd| ~ |a| / sigma_6 (up to ~1e3): relative.
    scale = np.abs(expected).max()
    np.testing.assert_allclose(qdd, expected, atol=1e-8 * scale)
    np.testing.assert_allclose(rq.J @ qdd, a, atol=1e-8 * max(1.0, scale))
    # And the baseline's plain-inertia form agrees (no Lambda needed here).
    qdd_b, _ = baseline_acceleration(rq, a, plain_inertia(rq))
    np.testing.assert_allclose(qdd, qdd_b, atol=1e-7 * scale)


# ------------------------------------------------------------ damped inertia


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_damped_inertia_is_plain_where_every_eigenvalue_exceeds_the_floor(name):
    rq = quantities(name, REGULAR[name])
    mu = np.linalg.eigvalsh(rq.Lambda_inv)
    floor = 0.5 * mu.min()
    plain = plain_inertia(rq)
    # Two inverses of one SPD matrix, cond ~1e3: 1e-10 relative.
    np.testing.assert_allclose(
        damped_inertia(rq, floor), plain, atol=1e-10 * np.abs(plain).max()
    )
    np.testing.assert_allclose(plain, np.linalg.inv(rq.Lambda_inv), rtol=1e-10)


@pytest.mark.parametrize("key", NEIGHBOURHOOD)
def test_damped_inertia_is_bounded_by_the_floor(key):
    name, q = NEIGHBOURHOOD[key]
    rq = quantities(name, q)
    # The robot's default floor: a fifth of its lambda_min
    # (diagrams.controller.DAMPED_FLOOR_FRACTION).
    floor = 0.2 * get_robot_spec(name).lambda_min
    mu, Q = np.linalg.eigh(rq.Lambda_inv)
    assert mu.min() < floor  # the clamp is active here
    Lambda = damped_inertia(rq, floor)
    assert np.all(np.isfinite(Lambda))
    np.testing.assert_allclose(Lambda, Lambda.T, atol=1e-12 / floor)
    eig = np.linalg.eigvalsh(Lambda)
    assert eig.max() <= (1 + 1e-12) / floor
    assert eig.min() > 0
    # Eigenvector by eigenvector: 1 / max(mu, floor).
    for mu_k, q_k in zip(mu, Q.T, strict=True):
        np.testing.assert_allclose(
            Lambda @ q_k, q_k / max(mu_k, floor), atol=1e-9 / floor
        )


# ------------------------------------------------------------ eq. (14)


def gammas(c, seed=1):
    """Arbitrary strategy values (unit-mass joint accelerations) per row."""
    return np.random.default_rng(seed).uniform(-3.0, 3.0, len(c.directions))


@pytest.mark.parametrize("key", NEAR)
def test_blended_law_at_weight_0_is_the_full_task_law(key):
    """Every w = 0: exactly the full-task OSC, acceleration and null-space
    projector alike, whatever the strategies' values."""
    name, q = NEAR[key]
    rq = quantities(name, q)
    c, split = classified(name, rq)
    m = len(c.directions)
    for F in (F_STAR, F_SMALL):
        a = F - rq.Jdot_v
        qdd, N, _ = blended_paper_acceleration(
            rq, split, a, gammas(c), np.zeros(m), order_of(c)
        )
        qdd_full, N_full = baseline_acceleration(rq, a, plain_inertia(rq))
        scale = 1.0 + np.abs(qdd_full).max()
        np.testing.assert_allclose(qdd, qdd_full, atol=1e-8 * scale)
        np.testing.assert_allclose(N, N_full, atol=1e-7)
    # The task acceleration is the command in every direction (Drake; a
    # slow state, so that a = F* - Jdot v stays small too).
    rq = quantities(name, q, speed=0.05)
    c, split = classified(name, rq)
    a = F_SMALL - rq.Jdot_v
    qdd, _, _ = blended_paper_acceleration(
        rq, split, a, gammas(c), np.zeros(m), order_of(c)
    )
    qdd_drake = forward_dynamics(name, rq, rq.A @ qdd + rq.b + rq.g)
    np.testing.assert_allclose(rq.J @ qdd_drake + rq.Jdot_v, F_SMALL, atol=1e-8)


def eq14(rq, split, a, gamma, direction):
    """Eq. (14) for one singular direction, formed here: ``Jbar_ns U_ns^T a
    + A^-1 J_sjs^T Lambda_sjs gamma`` with ``J_sjs = v^T N_ns``."""
    J_ns = split.U_ns.T @ rq.J
    Jbar_ns, N_ns = consistent_inverse(rq.A_inv, J_ns)
    J_sjs = direction.v @ N_ns
    Lambda_sjs = 1.0 / float(J_sjs @ rq.A_inv @ J_sjs)
    return (
        Jbar_ns @ (split.U_ns.T @ a) + rq.A_inv @ J_sjs * Lambda_sjs * gamma,
        np.vstack([J_ns, J_sjs]),
    )


@pytest.mark.parametrize(
    "key", ["puma_elbow+0.05", "panda_outstretched-0.05", "panda_outstretched_at"]
)
def test_blended_law_at_weight_1_is_eq14(key):
    if key == "panda_outstretched_at":
        name, q = "panda", np.array(Q_OUTSTRETCHED)
    else:
        name, q = NEAR[key]
    rq = quantities(name, q)
    c, split = classified(name, rq)
    (direction,) = c.directions
    a = F_STAR - rq.Jdot_v
    gamma = 1.7
    qdd, N, d = blended_paper_acceleration(
        rq, split, a, [gamma], np.ones(1), np.zeros(1, dtype=int)
    )
    expected, J_c = eq14(rq, split, a, gamma, direction)
    scale = 1.0 + np.abs(expected).max()
    np.testing.assert_allclose(qdd, expected, atol=1e-9 * scale)
    assert d[0] == gamma
    # Its promises: the non-singular directions get F*, the sjs task gamma
    # (Drake's forward dynamics of A qdd + b + g).
    qdd_drake = forward_dynamics(name, rq, rq.A @ qdd + rq.b + rq.g)
    np.testing.assert_allclose(
        split.U_ns.T @ (rq.J @ qdd_drake + rq.Jdot_v),
        split.U_ns.T @ F_STAR,
        atol=1e-7,
    )
    assert J_c[-1] @ qdd_drake == pytest.approx(gamma, abs=1e-7)
    # The projector annihilates both, and is idempotent of rank n - 6.
    np.testing.assert_allclose(J_c @ N, 0.0, atol=1e-9)
    np.testing.assert_allclose(N @ N, N, atol=1e-9)
    assert np.linalg.matrix_rank(N, tol=1e-8) == rq.num_joints - len(J_c)


@pytest.mark.parametrize("key", NEIGHBOURHOOD)
def test_blended_law_meets_every_row_of_the_hierarchy(key):
    """Any weights: the non-singular task gets U_ns^T a, and row i (``R_i =
    v_i^T N_prev``, nested in ``order``) gets ``w gamma + (1 - w) f``, f
    from the KKT solution of the full task."""
    name, q = NEIGHBOURHOOD[key]
    rq = quantities(name, q)
    c, split = classified(name, rq)
    m = len(c.directions)
    a = F_STAR - rq.Jdot_v
    gamma = gammas(c, seed=2)
    # w < 1 at sigma = 0 would weigh the full-task law's floored 1 / sigma
    # (its weight is 1 there: the eigenvalue is 0).
    weights = np.where([d.at_zero for d in c.directions], 1.0, np.linspace(1, 0.3, m))
    order = order_of(c)
    qdd, N, d = blended_paper_acceleration(rq, split, a, gamma, weights, order)
    J_ns = split.U_ns.T @ rq.J
    np.testing.assert_allclose(J_ns @ qdd, split.U_ns.T @ a, atol=1e-8)
    if np.all(rq.sigma > 1e-3):
        qdd_full = kkt_acceleration(rq, a)
    else:  # at sigma = 0 the law's own floor (its weight is < 1 only here)
        qdd_full = full_task_acceleration(rq, a)
    _, N_prev = consistent_inverse(rq.A_inv, J_ns)
    rows = [J_ns]
    # f = R qdd_full cancels: at sigma = 0 |qdd_full| ~ |a| / (1e-9 sigma_1).
    tol = 1e-12 * (1.0 + np.abs(qdd_full).max())
    for i in order:
        R = c.directions[i].v @ N_prev
        f = float(R @ qdd_full)
        assert d[i] == pytest.approx(
            weights[i] * gamma[i] + (1 - weights[i]) * f, abs=tol
        )
        assert R @ qdd == pytest.approx(d[i], abs=tol)
        rows.append(R)
        _, N_prev = consistent_inverse(rq.A_inv, np.vstack(rows))
    J_c = np.vstack(rows)
    np.testing.assert_allclose(J_c @ N, 0.0, atol=1e-8)
    np.testing.assert_allclose(N, N_prev, atol=1e-7)


@pytest.mark.parametrize("key", ["puma_near_double_apart", "panda_axes137"])
def test_first_row_at_weight_0_is_the_same_as_a_non_singular_direction(key):
    """Nested rows: the direction with the largest singular value (the next
    to leave) at w = 0 merges into the non-singular task exactly while the
    others keep their values (for an SVD pair u^T J = sigma v^T)."""
    name, q = NEIGHBOURHOOD[key]
    rq = quantities(name, q)
    c, split = classified(name, rq)
    assert len(c.directions) == 2
    order = order_of(c)
    first, second = (c.directions[i] for i in order)
    assert not first.degenerate and first.sigma > 1e-3
    a = F_STAR - rq.Jdot_v
    gamma = np.array([2.0, -1.5])
    weights = np.zeros(2)
    weights[order[1]] = 1.0
    qdd, N, _ = blended_paper_acceleration(rq, split, a, gamma, weights, order)
    # The same classification without the first direction: its SVD column
    # joins the non-singular set.
    column = int(np.argmin(np.abs(rq.sigma - first.sigma)))
    mask = c.singular_mask.copy()
    assert mask[column]
    mask[column] = False
    fewer = dataclasses.replace(c, singular_mask=mask, directions=(second,))
    split_2 = task_split(fewer, rq.U, rq.J, rq.A_inv, rq.Lambda_inv)
    expected, _ = eq14(rq, split_2, a, gamma[order[1]], second)
    scale = 1.0 + np.abs(expected).max()
    np.testing.assert_allclose(qdd, expected, atol=1e-8 * scale)
    qdd_2, N_2, _ = blended_paper_acceleration(
        rq, split_2, a, gamma[order[1:]], np.ones(1), np.zeros(1, dtype=int)
    )
    np.testing.assert_allclose(qdd, qdd_2, atol=1e-8 * scale)
    np.testing.assert_allclose(N, N_2, atol=1e-7)
    # The first direction's task acceleration is the command.
    assert first.u @ rq.J @ qdd == pytest.approx(first.u @ a, abs=1e-8 * scale)


@pytest.mark.parametrize("key", ["puma_elbow+0.05", "panda_outstretched-0.05"])
def test_a_sweep_of_the_eigenvalue_across_the_band_is_continuous(key):
    """The issue's "each blend continuous": a sweep of lambda from above
    lambda_min to 0 by steps of h (the robot state fixed) moves w =
    entry_weight(lambda) by at most w'_max h / ((1 - inner) lambda_min), so
    qdd, linear in w along ``Jbar_1 (gamma - f)``, by at most |Jbar_1| |gamma
    - f| times that, and the torque A qdd by |A Jbar_1| |gamma - f| times
    it."""
    name, q = NEAR[key]
    rq = quantities(name, q)
    c, split = classified(name, rq)
    (direction,) = c.directions
    lambda_min = params_of(name).lambda_min
    wp = WeightParams()
    a = F_STAR - rq.Jdot_v
    gamma = 2.5
    sweep = np.linspace(1.1 * lambda_min, 0.0, 1101)
    h = sweep[0] - sweep[1]
    weights = [entry_weight(x, lambda_min, wp.beta, wp.inner) for x in sweep]
    qdd = np.array(
        [
            blended_paper_acceleration(rq, split, a, [gamma], [w], np.zeros(1, int))[0]
            for w in weights
        ]
    )
    assert weights[0] == 0.0 and weights[-1] == 1.0
    slope = wp.beta * math.pi / 2 / (1 - math.exp(-wp.beta))
    dw = slope * h / ((1 - wp.inner) * lambda_min)
    assert np.max(np.abs(np.diff(weights))) <= dw * (1 + 1e-9)
    # The bound, from the law's structure (formed here).
    J_ns = split.U_ns.T @ rq.J
    _, N_ns = consistent_inverse(rq.A_inv, J_ns)
    R = direction.v @ N_ns
    Jbar_1 = rq.A_inv @ R / float(R @ rq.A_inv @ R)
    f = float(R @ kkt_acceleration(rq, a))
    assert abs(gamma - f) > 0.1  # not a trivial sweep
    step = np.linalg.norm(np.diff(qdd, axis=0), axis=1)
    bound = np.linalg.norm(Jbar_1) * abs(gamma - f) * dw
    assert step.max() <= bound * (1 + 1e-6)
    torque_step = np.linalg.norm(np.diff(qdd @ rq.A, axis=0), axis=1)
    torque_bound = np.linalg.norm(rq.A @ Jbar_1) * abs(gamma - f) * dw
    assert torque_step.max() <= torque_bound * (1 + 1e-6)
    # A switch (w from 0 to 1 in one tick) would step by the whole of it.
    whole = np.linalg.norm(qdd[-1] - qdd[0])
    assert whole == pytest.approx(np.linalg.norm(Jbar_1) * abs(gamma - f), rel=1e-6)
    assert whole > 20 * step.max()


def test_blended_law_outside_the_neighbourhood_is_the_full_task_law():
    rq = quantities("panda", Q_READY)
    c, split = classified("panda", rq)
    assert not c.directions
    a = F_STAR - rq.Jdot_v
    qdd, N, d = blended_paper_acceleration(
        rq, split, a, np.zeros(0), np.zeros(0), np.zeros(0, dtype=int)
    )
    qdd_full, N_full = baseline_acceleration(rq, a, plain_inertia(rq))
    assert d.shape == (0,)
    np.testing.assert_allclose(qdd, qdd_full, atol=1e-9)
    np.testing.assert_allclose(N, N_full, atol=1e-9)


# ------------------------------------------------------------ posture

KP, KV = OscParams().posture_kp, OscParams().posture_kv


def test_posture_is_the_pd_law_below_the_speed_limit():
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, 7)
    qd = rng.uniform(-0.5, 0.5, 7)
    target = q + 0.01 * rng.standard_normal(7)  # (kp / kv) |e| ~ 0.07 rad/s
    np.testing.assert_allclose(
        posture_acceleration(q, qd, target, KP, KV, 0.5),
        KP * (target - q) - KV * qd,
        atol=1e-12,
    )


def test_posture_drives_at_most_v_max_toward_the_target():
    q = np.zeros(7)
    target = np.array([1.0, -2.0, 0.5, 0.0, 0.0, 0.3, -0.1])  # far
    v_max = 0.5
    # qdd = -kv (qd - nu qd_d) vanishes at qd = nu qd_d: speed v_max along
    # the error.
    qd_star = -posture_acceleration(q, np.zeros(7), target, KP, KV, v_max) / -KV
    assert np.linalg.norm(qd_star) == pytest.approx(v_max, rel=1e-12)
    np.testing.assert_allclose(qd_star / v_max, target / np.linalg.norm(target))
    np.testing.assert_allclose(
        posture_acceleration(q, qd_star, target, KP, KV, v_max), 0.0, atol=1e-12
    )
    # Simulated (q fixed far from the target): the speed settles at v_max,
    # never above it.
    qd = np.zeros(7)
    for _ in range(2000):
        qd = qd + 1e-3 * posture_acceleration(q, qd, target, KP, KV, v_max)
        assert np.linalg.norm(qd) <= v_max * (1 + 1e-12)
    assert np.linalg.norm(qd) == pytest.approx(v_max, rel=1e-6)


def test_posture_is_continuous_at_the_speed_limit():
    q, qd = np.zeros(7), np.zeros(7)
    direction = np.ones(7) / math.sqrt(7)
    v_max = 0.5
    # (kp / kv) |e| = v_max at |e| = v_max kv / kp.
    edge = v_max * KV / KP
    below = posture_acceleration(q, qd, (edge - 1e-9) * direction, KP, KV, v_max)
    above = posture_acceleration(q, qd, (edge + 1e-9) * direction, KP, KV, v_max)
    np.testing.assert_allclose(below, above, atol=1e-6)


@pytest.mark.parametrize("key", ["regular", "panda_outstretched-0.05", "panda_axes137"])
def test_posture_in_the_null_space_leaves_every_task_alone(key):
    if key == "regular":
        rq = quantities("panda", Q_READY)
        _, N = baseline_acceleration(rq, F_STAR, plain_inertia(rq))
        J_c = rq.J
    else:
        name, q = NEIGHBOURHOOD[key]
        rq = quantities(name, q)
        c, split = classified(name, rq)
        m = len(c.directions)
        _, N, _ = blended_paper_acceleration(
            rq, split, F_STAR, gammas(c), np.ones(m), order_of(c)
        )
        rows = [split.U_ns.T @ rq.J]
        for i in order_of(c):
            _, N_prev = consistent_inverse(rq.A_inv, np.vstack(rows))
            rows.append(c.directions[i].v @ N_prev)
        J_c = np.vstack(rows)
    qdd_p = N @ posture_acceleration(
        rq.q, rq.v, rq.q - 0.3, KP, KV, OscParams().posture_v_max
    )
    assert np.linalg.norm(qdd_p) > 0.1
    np.testing.assert_allclose(J_c @ qdd_p, 0.0, atol=1e-9 * np.linalg.norm(qdd_p))


def test_ramped_speed_rises_at_the_rate_and_stops_at_the_target():
    v, history = 0.0, []
    for _ in range(700):
        v = ramped_speed(v, 0.5, 1.0, 1e-3)
        history.append(v)
    steps = np.diff([0.0, *history])
    assert np.all(steps <= 1e-3 + 1e-15) and np.all(steps >= 0)
    assert history[499] == pytest.approx(0.5) and history[-1] == 0.5
    assert history[99] == pytest.approx(0.1)
    # A lower target is taken at once (a limit, not a state to ramp down).
    assert ramped_speed(0.5, 0.2, 1.0, 1e-3) == 0.2


@pytest.mark.parametrize(
    "field",
    ["posture_kp", "posture_kv", "posture_v_max", "posture_ramp", "damped_lambda_min"],
)
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_osc_params_refuse_non_positive_values(field, bad):
    with pytest.raises(ValueError, match=rf"OscParams\.{field}"):
        OscParams(**{field: bad})


def test_the_blend_s_largest_slope_is_at_zero():
    # The sweep above relies on w_beta's largest slope being at x = 0.
    beta = WeightParams().beta
    x = np.linspace(0, 1, 10001)
    slope = np.diff(blend(x, beta)) / np.diff(x)
    assert slope.max() <= beta * math.pi / 2 / (1 - math.exp(-beta)) + 1e-9
