"""``core.constraints``: the joint-limit constraint tasks and their QPs.

Oracles: the braking curve's closed-form limits and finite differences (C1
at the stop point), ``scipy.optimize.minimize`` (SLSQP) on random strictly
convex QPs, the KKT conditions, and a simulated double integrator driven
by a command twice too fast (the velocity bound and the position limits
must hold whatever the command).
"""

import dataclasses
import math

import numpy as np
import pytest
from robot_cases import robot_plant
from scipy.optimize import minimize, nnls

from singularity_osc.core.compiled import uncompiled
from singularity_osc.core.constraints import (
    JointLimitParams,
    _acceleration_bounds,
    box_qp,
    braking_speed_cap,
    constrained_acceleration,
    dual_qp,
    joint_acceleration_bounds,
    posture_scaled_qp,
    task_metric,
    torque_rows,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities

# SLSQP (the oracle) clips its own trial steps to the bounds and says so.
pytestmark = pytest.mark.filterwarnings(
    "ignore:Values in x were outside bounds:RuntimeWarning"
)
PARAMS = JointLimitParams()
A_B, T_B = PARAMS.braking_acceleration, PARAMS.braking_time


def panda():
    return robot_plant("panda")[1]


# ------------------------------------------------------------ braking curve


def test_braking_cap_is_d_over_t_for_small_d():
    for d in (1e-8, 1e-6, 1e-4):
        v = float(braking_speed_cap(d, A_B, T_B))
        # v = c (sqrt(1 + 2 d / (c T)) - 1) = d / T - d^2 / (2 c T^2) + ...
        # (c = a_b T_b): relative error d / (2 a_b T_b^2) = 2.5 d here.
        assert v == pytest.approx(d / T_B, rel=3 * d / (2 * A_B * T_B**2) + 1e-12)
        assert v <= d / T_B


def test_braking_cap_is_the_braking_curve_for_large_d():
    for d in (1.0, 10.0, 1e4):
        v = float(braking_speed_cap(d, A_B, T_B))
        braking = math.sqrt(2 * A_B * d)
        # Below the braking curve (a joint at v_cap stops within d at a_b),
        # by at most a_b T_b.
        assert braking - A_B * T_B <= v <= braking
    assert float(braking_speed_cap(1e8, A_B, T_B)) / math.sqrt(2 * A_B * 1e8) == (
        pytest.approx(1.0, abs=1e-4)
    )


def test_braking_cap_is_c1_at_the_stop_point_and_pushes_back_beyond_it():
    h = 1e-7
    v = braking_speed_cap(np.array([-2 * h, -h, 0.0, h, 2 * h]), A_B, T_B)
    assert v[2] == 0.0
    left = (v[2] - v[1]) / h, (v[1] - v[0]) / h
    right = (v[3] - v[2]) / h, (v[4] - v[3]) / h
    # Both one-sided slopes are 1 / T_b (continuous derivative).
    for slope in (*left, *right):
        assert slope == pytest.approx(1 / T_B, rel=1e-5)
    # Past the stop point (d < 0) the cap is negative: move back at d / T_b.
    assert float(braking_speed_cap(-0.01, A_B, T_B)) == pytest.approx(-0.01 / T_B)
    # Monotone increasing in d.
    d = np.linspace(-0.1, 3.0, 3001)
    assert np.all(np.diff(braking_speed_cap(d, A_B, T_B)) > 0)


# ------------------------------------------------------------ the QPs


def random_spd(n, rng):
    B = rng.standard_normal((n, n))
    return B @ B.T + 0.1 * np.eye(n)


def reference(G, x0, constraints, bounds=None, start=None):
    """SLSQP, tight tolerances. Status 8 ("positive directional derivative
    for linesearch") is SLSQP saying it cannot improve any more at 1e-14; on
    these problems its point is then optimal to ~1e-10 in the objective, so
    it is accepted (and the KKT certificate below checks ours anyway)."""
    result = minimize(
        lambda x: (x - x0) @ G @ (x - x0),
        x0 if start is None else start,
        jac=lambda x: 2 * G @ (x - x0),
        bounds=bounds,
        constraints=constraints,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert result.status in (0, 8), result.message
    return result.x


def assert_kkt(G, x0, C, b, x, scale):
    """A certificate of optimality, independent of any solver: x is feasible
    and 2 G (x - x0) = C_a^T lambda with lambda >= 0 on the constraints met
    with equality (nonnegative least squares)."""
    slack = C @ x - b
    assert np.all(slack >= -1e-9 * scale)
    tight = slack <= 1e-7 * scale
    g = 2 * G @ (x - x0)
    if not tight.any():
        np.testing.assert_allclose(g, 0.0, atol=1e-8 * scale)
        return
    _, residual = nnls(C[tight].T, g)
    assert residual <= 1e-7 * scale * (1 + np.linalg.norm(g))


def test_box_qp_matches_scipy_on_random_problems():
    rng = np.random.default_rng(1)
    active_seen = 0
    for _ in range(200):
        n = int(rng.integers(2, 8))
        G = random_spd(n, rng)
        x0 = 3 * rng.standard_normal(n)
        lo = -rng.uniform(0.2, 3.0, n)
        hi = rng.uniform(0.2, 3.0, n)
        x, active = box_qp(G, x0, lo, hi)
        expected = reference(G, x0, (), bounds=list(zip(lo, hi, strict=True)))
        scale = 1 + np.abs(expected).max()
        np.testing.assert_allclose(x, expected, atol=1e-5 * scale)
        # Feasible, and the active flags are the bounds it sits at.
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
        np.testing.assert_array_equal(x[active < 0], lo[active < 0])
        np.testing.assert_array_equal(x[active > 0], hi[active > 0])
        # KKT: the gradient pushes out of the box at the active bounds and
        # vanishes on the free joints.
        g = G @ (x - x0)
        free = active == 0
        np.testing.assert_allclose(g[free], 0.0, atol=1e-9 * (1 + np.abs(g).max()))
        assert np.all(g[active > 0] <= 1e-9) and np.all(g[active < 0] >= -1e-9)
        active_seen += int(np.count_nonzero(active))
    assert active_seen > 200  # the bounds bind: not a vacuous test


def test_box_qp_returns_x0_inside_the_box():
    G = random_spd(4, np.random.default_rng(2))
    x0 = np.array([0.1, -0.2, 0.3, 0.0])
    x, active = box_qp(G, x0, -np.ones(4), np.ones(4))
    np.testing.assert_array_equal(x, x0)
    assert not active.any()


def test_dual_qp_matches_scipy_on_random_problems():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 8))
        m = int(rng.integers(1, 2 * n + 1))
        G = random_spd(n, rng)
        x0 = 3 * rng.standard_normal(n)
        C = rng.standard_normal((m, n))
        # Feasible by construction: x_f satisfies C x_f >= b with slack.
        x_f = rng.standard_normal(n)
        b = C @ x_f - rng.uniform(0.0, 1.0, m)
        x, active, feasible = dual_qp(G, x0, C, b)
        assert feasible
        rows = {"type": "ineq", "fun": lambda x, C=C, b=b: C @ x - b,
                "jac": lambda x, C=C: C}  # fmt: skip
        expected = reference(G, x0, [rows], start=x_f)
        scale = 1 + np.abs(expected).max()
        np.testing.assert_allclose(x, expected, atol=1e-5 * scale)
        assert_kkt(G, x0, C, b, x, scale)
        assert np.all(C @ x - b >= -1e-9 * (1 + np.abs(b).max()))
        # The active set holds the constraints met with equality.
        np.testing.assert_allclose(C[active] @ x, b[active], atol=1e-9 * scale)


def test_dual_qp_agrees_with_box_qp_on_boxes():
    rng = np.random.default_rng(4)
    for _ in range(50):
        n = 7
        G = random_spd(n, rng)
        x0 = 5 * rng.standard_normal(n)
        lo, hi = -rng.uniform(0.5, 3, n), rng.uniform(0.5, 3, n)
        x, _ = box_qp(G, x0, lo, hi)
        C = np.vstack([np.eye(n), -np.eye(n)])
        y, _, feasible = dual_qp(G, x0, C, np.concatenate([lo, -hi]))
        assert feasible
        np.testing.assert_allclose(x, y, atol=1e-8 * (1 + np.abs(x).max()))


def test_dual_qp_reports_infeasible_constraints():
    G = np.eye(2)
    # x_1 >= 1 and x_1 <= 0.
    C = np.array([[1.0, 0.0], [-1.0, 0.0]])
    _, _, feasible = dual_qp(G, np.zeros(2), C, np.array([1.0, 0.0]))
    assert not feasible
    # Random: c^T x >= 1 and -c^T x >= 0, among feasible others.
    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(2, 8))
        c = rng.standard_normal(n)
        others = rng.standard_normal((3, n))
        C = np.vstack([others, c, -c])
        b = np.concatenate([others @ rng.standard_normal(n) - 1.0, [1.0, 0.0]])
        _, _, feasible = dual_qp(random_spd(n, rng), rng.standard_normal(n), C, b)
        assert not feasible


# ------------------------------------------------------------ the layer


def metric_here(J, A, params):
    """M = J^T W J + eps A + eps_tau A^T A, W = diag(1, 1, 1, w_r, w_r, w_r)."""
    W = np.diag([1.0, 1.0, 1.0] + [params.task_weight_rotation] * 3)
    return (
        J.T @ W @ J + params.regularization * A + params.torque_regularization * A.T @ A
    )


@pytest.fixture(scope="module")
def panda_ready():
    plant, info, context = robot_plant("panda")
    plant.SetPositions(context, info.nominal_q)
    plant.SetVelocities(context, np.zeros(info.num_joints))
    return compute_robot_quantities(plant, context, info.task_frame)


def test_task_metric_is_the_documented_form(panda_ready):
    rq = panda_ready
    M = task_metric(rq.J, rq.A, PARAMS)
    np.testing.assert_allclose(M, metric_here(rq.J, rq.A, PARAMS), atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0


def test_a_command_inside_the_bounds_passes_unchanged(panda_ready):
    rq, info = panda_ready, panda()
    q, qd = rq.q, 0.3 * np.ones(7)
    bounds = joint_acceleration_bounds(
        q, qd, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    qdd_0 = 0.5 * (bounds.lo + bounds.hi) + 0.1 * (bounds.hi - bounds.lo) * np.sin(
        np.arange(7)
    )
    result = constrained_acceleration(
        qdd_0, q, qd, rq.J, rq.A, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    np.testing.assert_array_equal(result.qdd, qdd_0)
    assert not result.active.any() and not result.position_active.any()
    assert result.feasible


def numpy_acceleration_bounds(q, qd, q_lower, q_upper, v_limit, params):
    """The bounds of the module doc in numpy, the oracle of the compiled
    ``_acceleration_bounds``: (lo, hi, position_binding_lo,
    position_binding_hi)."""
    k = params.velocity_gain
    v_safe = params.velocity_fraction * v_limit
    hi_v, lo_v = k * (v_safe - qd), -k * (v_safe + qd)
    a_b, t_b = params.braking_acceleration, params.braking_time
    d_up = (q_upper - params.position_margin) - q
    d_lo = q - (q_lower + params.position_margin)
    cap_up = np.maximum(braking_speed_cap(d_up, a_b, t_b), -0.5 * v_safe)
    cap_lo = np.maximum(braking_speed_cap(d_lo, a_b, t_b), -0.5 * v_safe)
    hi_p, lo_p = k * (cap_up - qd), -k * (cap_lo + qd)
    hi, lo = np.minimum(hi_v, hi_p), np.maximum(lo_v, lo_p)
    mid = 0.5 * (lo + hi)
    bad = lo > hi
    return np.where(bad, mid, lo), np.where(bad, mid, hi), lo_p > lo_v, hi_p < hi_v


@pytest.mark.parametrize("seed", range(5))
def test_compiled_bounds_equal_numpy_bitwise(seed):
    # Joints inside their range, near and past the stop points, fast and
    # slow, and a range narrower than two margins (the midpoint guard).
    info = panda()
    rng = np.random.default_rng(seed)
    span = info.q_upper - info.q_lower
    q = info.q_lower + span * rng.uniform(-0.05, 1.05, 7)
    q[seed % 7] = info.q_upper[seed % 7] - PARAMS.position_margin  # at a stop point
    qd = rng.uniform(-1.2, 1.2, 7) * info.v_limit
    params = PARAMS
    q_lower, q_upper = info.q_lower, info.q_upper
    if seed == 4:
        q_lower, q_upper = q - 0.04, q + 0.04
        params = dataclasses.replace(PARAMS, braking_time=0.01)
    b = joint_acceleration_bounds(q, qd, q_lower, q_upper, info.v_limit, params)
    got = (b.lo, b.hi, b.position_binding_lo, b.position_binding_hi)
    for kernel in (
        got,
        _acceleration_bounds_python(q, qd, q_lower, q_upper, info.v_limit, params),
    ):
        for x, y in zip(
            kernel,
            numpy_acceleration_bounds(q, qd, q_lower, q_upper, info.v_limit, params),
            strict=True,
        ):
            assert x.dtype == y.dtype
            assert x.tobytes() == y.tobytes()
    if seed == 4:
        assert np.all(b.lo <= b.hi)


@pytest.mark.parametrize("seed", range(3))
def test_compiled_torque_rows_equal_numpy_bitwise(seed):
    # The numpy of the rows (the oracle), with last torques inside, at and
    # outside the limits.
    rng = np.random.default_rng(seed)
    limit = rng.uniform(5.0, 90.0, 7)
    previous = limit * rng.uniform(-1.3, 1.3, 7)
    previous[seed] = limit[seed]
    step = rng.uniform(0.1, 2.0, 7)
    fraction = 0.9
    rate_lo, rate_hi = previous - fraction * step, previous + fraction * step
    oracle = (
        np.minimum(np.maximum(-limit, rate_lo), limit),
        np.maximum(np.minimum(limit, rate_hi), -limit),
        rate_lo > -limit,
        rate_hi < limit,
    )
    for x, y in zip(torque_rows(limit, previous, step, fraction), oracle, strict=True):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()


def _acceleration_bounds_python(q, qd, q_lower, q_upper, v_limit, p):
    return uncompiled(_acceleration_bounds)(
        q,
        qd,
        q_lower,
        q_upper,
        v_limit,
        p.velocity_gain,
        p.velocity_fraction,
        p.position_margin,
        p.braking_acceleration,
        p.braking_time,
    )


def test_velocity_bounds_are_the_first_order_approach_of_v_safe():
    info = panda()
    q = 0.5 * (info.q_lower + info.q_upper)  # far from the position limits
    qd = np.linspace(-1.0, 1.5, 7)
    b = joint_acceleration_bounds(
        q, qd, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    k, v_safe = PARAMS.velocity_gain, PARAMS.velocity_fraction * info.v_limit
    np.testing.assert_allclose(b.hi, k * (v_safe - qd))
    np.testing.assert_allclose(b.lo, -k * (v_safe + qd))
    assert not b.position_binding_hi.any() and not b.position_binding_lo.any()


def test_a_joint_moving_toward_its_position_limit_gets_a_braking_bound(panda_ready):
    rq, info = panda_ready, panda()
    q = rq.q.copy()
    q[3] = info.q_upper[3] - 0.15  # Panda q4: 0.1 rad before the stop point
    qd = np.zeros(7)
    qd[3] = 1.5  # toward the upper limit
    b = joint_acceleration_bounds(
        q, qd, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    # The cap written out: the distance to the stop point, the curve of the
    # module doc (v_cap = c (sqrt(1 + 2 d / (c T_b)) - 1), c = a_b T_b).
    d = (info.q_upper[3] - PARAMS.position_margin) - q[3]
    c = A_B * T_B
    v_cap = c * (math.sqrt(1 + 2 * d / (c * T_B)) - 1)
    assert v_cap < qd[3]  # too fast for the distance left
    assert b.hi[3] == pytest.approx(PARAMS.velocity_gain * (v_cap - qd[3]))
    assert b.hi[3] < 0  # it must brake
    assert (
        b.position_binding_hi[3] and not b.position_binding_hi[[0, 1, 2, 4, 5, 6]].any()
    )
    # A task pulling the joint on toward the limit is held at the bound.
    qdd_0 = np.zeros(7)
    qdd_0[3] = 30.0
    result = constrained_acceleration(
        qdd_0, q, qd, rq.J, rq.A, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    assert result.active[3] == 1 and result.position_active[3]
    assert result.qdd[3] == pytest.approx(b.hi[3])
    # The rest is the QP's minimal change in the metric (SLSQP on the box).
    M = metric_here(rq.J, rq.A, PARAMS)
    expected = reference(M, qdd_0, (), bounds=list(zip(b.lo, b.hi, strict=True)))
    np.testing.assert_allclose(
        result.qdd, expected, atol=1e-5 * (1 + np.abs(expected).max())
    )


def simulate(qdd_command, q0, info, A, J, seconds, dt=1e-3, params=PARAMS, **extra):
    """The discrete double integrator q' = q + v dt, v' = v + qdd dt with qdd
    the constrained value of ``qdd_command(q, v)``."""
    q, v = np.array(q0, dtype=float), np.zeros(len(q0))
    qs, vs = [q], [v]
    for _ in range(round(seconds / dt)):
        qdd_0 = qdd_command(q, v)
        r = constrained_acceleration(
            qdd_0, q, v, J, A, info.q_lower, info.q_upper, info.v_limit, params, **extra
        )
        q, v = q + v * dt, v + r.qdd * dt
        qs.append(q)
        vs.append(v)
    return np.array(qs), np.array(vs)


@pytest.mark.parametrize("model", ["identity", "panda_ready"])
def test_the_velocity_bound_holds_for_a_command_twice_too_fast(model, panda_ready):
    """A servo to twice each joint's velocity limit (alternating signs), for
    3 s: no joint ever exceeds its limit (the bound gives v_safe = 0.9 of
    it), and none passes a position limit, though the command drives every
    joint into one within 1.5 s."""
    info = panda()
    if model == "identity":
        A, J = np.eye(7), np.eye(6, 7)
    else:
        A, J = panda_ready.A, panda_ready.J
    sign = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0])

    def twice_too_fast(q, v):
        return 40.0 * (2.0 * sign * info.v_limit - v)

    qs, vs = simulate(twice_too_fast, info.nominal_q, info, A, J, 3.0)
    peak = np.abs(vs).max(axis=0)
    assert np.all(peak <= info.v_limit)
    assert np.all(peak <= PARAMS.velocity_fraction * info.v_limit * (1 + 1e-9))
    # It did run at the bound (joint 2 brakes before it gets there: 0.93 rad
    # to its stop point, less than v_safe^2 / (2 a_b) = 0.96 rad).
    assert np.count_nonzero(peak > 0.85 * info.v_limit) >= 6
    assert np.all(qs >= info.q_lower) and np.all(qs <= info.q_upper)
    # It ends parked before the stop points of the limits it was driven to.
    stop = (
        np.where(sign > 0, info.q_upper, info.q_lower) - sign * PARAMS.position_margin
    )
    np.testing.assert_allclose(qs[-1], stop, atol=0.02)
    # Without the layer the same command would pass the limits.
    unconstrained = info.nominal_q + 3.0 * 2.0 * sign * info.v_limit
    assert np.any(unconstrained > info.q_upper) and np.any(unconstrained < info.q_lower)


def test_the_layer_keeps_a_joint_off_its_limit_when_the_task_pulls_it_there(
    panda_ready,
):
    """The task pulls Panda joint 4 into its upper limit (-0.07 rad) at
    50 rad/s^2 from rest: it arrives without passing the stop point by more
    than the approach's overshoot, and never reaches the limit."""
    info = panda()

    def pull(q, v):
        qdd = -5.0 * v
        qdd[3] = 50.0
        return qdd

    q0 = info.nominal_q.copy()
    qs, vs = simulate(pull, q0, info, panda_ready.A, panda_ready.J, 3.0)
    assert qs[:, 3].max() < info.q_upper[3] - 0.5 * PARAMS.position_margin
    assert qs[-1, 3] == pytest.approx(
        info.q_upper[3] - PARAMS.position_margin, abs=5e-3
    )
    assert np.all(np.abs(vs) <= info.v_limit)


def test_torque_limits_join_the_qp(panda_ready):
    rq, info = panda_ready, panda()
    # Lowered torque limits (a third of the Panda's), so that a command
    # inside the velocity bounds asks for more torque than allowed.
    tau_limit = info.torque_limit / 3
    bias = rq.b + rq.g
    qdd_0 = np.array([30.0, -30.0, 30.0, 30.0, -30.0, 30.0, 30.0])
    b = joint_acceleration_bounds(
        rq.q, rq.v, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    assert np.all(qdd_0 >= b.lo) and np.all(qdd_0 <= b.hi)
    assert np.any(np.abs(rq.A @ qdd_0 + bias) > tau_limit)  # too much torque
    result = constrained_acceleration(
        qdd_0, rq.q, rq.v, rq.J, rq.A, info.q_lower, info.q_upper, info.v_limit,
        PARAMS, bias=bias, torque_limit=tau_limit,
    )  # fmt: skip
    assert result.feasible and result.torque_active.any()
    tau = rq.A @ result.qdd + bias
    assert np.all(np.abs(tau) <= tau_limit * (1 + 1e-9))
    lo, hi = result.bounds.lo, result.bounds.hi
    assert np.all(result.qdd >= lo - 1e-9) and np.all(result.qdd <= hi + 1e-9)
    # The QP's optimum (SLSQP with the torque rows as inequalities).
    M = metric_here(rq.J, rq.A, PARAMS)
    rows = [
        {"type": "ineq", "fun": lambda x: tau_limit - (rq.A @ x + bias)},
        {"type": "ineq", "fun": lambda x: tau_limit + (rq.A @ x + bias)},
    ]
    expected = reference(
        M, qdd_0, rows, bounds=list(zip(lo, hi, strict=True)), start=np.zeros(7)
    )
    np.testing.assert_allclose(
        result.qdd, expected, atol=1e-5 * (1 + np.abs(expected).max())
    )


@pytest.mark.parametrize(
    "field", [f.name for f in dataclasses.fields(JointLimitParams)]
)
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_joint_limit_params_refuse_non_positive_values(field, bad):
    with pytest.raises(ValueError, match=field):
        JointLimitParams(**{field: bad})


def test_velocity_fraction_must_be_at_most_1():
    with pytest.raises(ValueError, match="velocity_fraction"):
        JointLimitParams(velocity_fraction=1.1)


def test_rate_fraction_must_be_at_most_1():
    with pytest.raises(ValueError, match="rate_fraction"):
        JointLimitParams(rate_fraction=1.5)


# ------------------------------------------------------------ torque rate


def rate_case(rq, info, qdd_0, tau_previous, params=PARAMS):
    step = info.torque_rate_limit * 1e-3
    return constrained_acceleration(
        qdd_0, rq.q, rq.v, rq.J, rq.A, info.q_lower, info.q_upper, info.v_limit,
        params, bias=rq.b + rq.g, torque_limit=info.torque_limit,
        torque_previous=tau_previous, torque_step=step,
    ), step  # fmt: skip


def test_torque_rows_are_the_limits_narrowed_to_the_rate():
    limit = np.array([10.0, 10.0, 10.0])
    lo, hi, r_lo, r_hi = torque_rows(limit, np.array([0.0, 9.5, -10.0]), 1.0, 0.5)
    np.testing.assert_allclose(lo, [-0.5, 9.0, -10.0])
    np.testing.assert_allclose(hi, [0.5, 10.0, -9.5])
    assert list(r_lo) == [True, True, False] and list(r_hi) == [True, False, True]
    lo, hi, r_lo, r_hi = torque_rows(limit, None, None, 0.5)
    np.testing.assert_allclose(hi, limit)
    assert not (r_lo.any() or r_hi.any())


def test_a_command_within_the_rate_passes_unchanged(panda_ready):
    rq, info = panda_ready, panda()
    qdd_0 = np.full(7, 0.5)
    tau_0 = rq.A @ qdd_0 + rq.b + rq.g
    step = info.torque_rate_limit * 1e-3
    previous = tau_0 + 0.5 * PARAMS.rate_fraction * step
    result, _ = rate_case(rq, info, qdd_0, previous)
    np.testing.assert_array_equal(result.qdd, qdd_0)
    assert not result.rate_active.any() and not result.bounds_relaxed
    # One step further than the rate allows and the rows hold it.
    result, _ = rate_case(rq, info, qdd_0, tau_0 + 1.01 * step)
    assert result.rate_active.any()


def test_the_rate_rows_give_the_qps_optimum_within_one_step(panda_ready):
    rq, info = panda_ready, panda()
    bias = rq.b + rq.g
    # The task asks for 30 rad/s^2 on every joint from a torque that held the
    # arm (qdd = 0): tens of N m in one tick, inside the velocity bounds.
    qdd_0 = np.array([30.0, -30.0, 30.0, 30.0, -30.0, 30.0, 30.0])
    result, step = rate_case(rq, info, qdd_0, bias.copy())
    assert result.feasible and not result.bounds_relaxed
    tau = rq.A @ result.qdd + bias
    allowed = PARAMS.rate_fraction * step
    assert np.all(np.abs(tau - bias) <= allowed * (1 + 1e-9))
    held = np.isclose(np.abs(tau - bias), allowed, rtol=1e-7)
    assert held.any() and np.array_equal(result.rate_active, held)
    lo, hi = result.bounds.lo, result.bounds.hi
    M = metric_here(rq.J, rq.A, PARAMS)
    rows = [
        {"type": "ineq", "fun": lambda x: bias + allowed - (rq.A @ x + bias)},
        {"type": "ineq", "fun": lambda x: (rq.A @ x + bias) - (bias - allowed)},
    ]
    expected = reference(
        M, qdd_0, rows, bounds=list(zip(lo, hi, strict=True)), start=np.zeros(7)
    )
    np.testing.assert_allclose(
        result.qdd, expected, atol=1e-5 * (1 + np.abs(expected).max())
    )


def test_the_rate_holds_and_the_bounds_give_when_they_conflict(panda_ready):
    rq, info = panda_ready, panda()
    bias = rq.b + rq.g
    # Joint 1 at 3 times v_safe: its velocity bound asks it to brake at
    # 2 k v_safe = 78 rad/s^2 at once, more than one tick's torque step on
    # every joint allows from a torque that held the arm (the QP reaches
    # about 8 rad/s^2).
    v_safe = PARAMS.velocity_fraction * info.v_limit
    rq_fast = dataclasses.replace(rq, v=np.r_[3.0 * v_safe[0], np.zeros(6)])
    rq_fast.b = rq.b  # C(q, v) v of the test's own choosing: the bias stays
    result, step = rate_case(rq_fast, info, np.zeros(7), bias.copy())
    assert result.bounds.hi[0] < 0
    assert result.feasible and result.bounds_relaxed
    tau = rq.A @ result.qdd + bias
    assert np.all(np.abs(tau - bias) <= PARAMS.rate_fraction * step * (1 + 1e-6))
    # Joint 1 brakes, as hard as the rate lets it, toward its bound.
    assert result.qdd[0] < 0 and result.rate_active.any()


def test_an_ill_conditioned_active_set_does_not_break_the_rate():
    # A PUMA 560 tick of a damped-variant campaign run (trial 0, seed 0,
    # t = 0.952 s) where the QP's active set held all six torque rows and a
    # joint bound: a dual step on round-off once gave a 16 N m step here.
    plant, info, context = robot_plant("puma560")
    q = [
        1.7169177992849607,
        2.2620857186862566,
        -1.6258862147382807,
        1.9116187911410547,
        1.3635824258612934,
        3.794693385008651,
    ]
    v = [
        -0.6648015355308258,
        0.4757170728958643,
        0.14911828249450443,
        0.7471490943985262,
        0.6948422569512654,
        -0.5930371320360913,
    ]
    tau_law = np.array(
        [
            50.14711675180619,
            -636.8666120921463,
            150.9789799182273,
            2.6687648345153594,
            5.445147574369554,
            -17.546669219995877,
        ]
    )
    tau_previous = np.array([13.171175743217269, -144.19797110598097,
                             30.929927231756103, -0.37473828839658035,
                             0.17141940989979043, -4.208718014728849])  # fmt: skip
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    bias = rq.b + rq.g
    result, step = rate_case(rq, info, rq.A_inv @ (tau_law - bias), tau_previous)
    assert result.feasible
    tau = rq.A @ result.qdd + bias
    assert np.all(np.abs(tau - tau_previous) <= PARAMS.rate_fraction * step + 1e-9)


# ------------------------------------------------------------ posture scale


def posture_case(c, weight=PARAMS.posture_scale_weight, v=None):
    """A Panda tick like campaign seed 0 trial 10's: joint 1 (the one the
    nominal posture's null space moves most) 2 mm before its upper stop
    point, a small task acceleration ``x_t`` (0.2 m/s^2 along x) and a
    posture part ``p = c N e_1`` pushing joint 1 into its bound.
    Returns (rq, info, params, x_t, p, j)."""
    plant, info, context = robot_plant("panda")
    params = dataclasses.replace(PARAMS, posture_scale_weight=weight)
    q = info.nominal_q.copy()
    q[0] = info.q_upper[0] - params.position_margin - 0.002
    plant.SetPositions(context, q)
    plant.SetVelocities(context, np.zeros(7) if v is None else v)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    Lambda = np.linalg.inv(rq.J @ rq.A_inv @ rq.J.T)
    Jbar = rq.A_inv @ rq.J.T @ Lambda
    x_t = Jbar @ np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    N = np.eye(7) - Jbar @ rq.J
    assert N[0, 0] == max(np.diag(N))
    return rq, info, params, x_t, c * N[:, 0], 0


def posture_run(rq, info, params, qdd_0, posture, **extra):
    return constrained_acceleration(
        qdd_0, rq.q, rq.v, rq.J, rq.A, info.q_lower, info.q_upper, info.v_limit,
        params, bias=rq.b + rq.g, torque_limit=info.torque_limit,
        posture=posture, **extra,
    )  # fmt: skip


def scaled_reference(M, x_t, p, weight, lo, hi, rows=()):
    """SLSQP on (x, alpha): ``(x - x_t - alpha p)^T M (...) + rho (1 -
    alpha)^2``, rho = weight p^T M p, lo <= x <= hi, 0 <= alpha <= 1 and
    the extra inequality rows (functions of x)."""
    rho = weight * p @ M @ p

    def cost(z):
        d = z[:-1] - x_t - z[-1] * p
        return d @ M @ d + rho * (1 - z[-1]) ** 2

    def grad(z):
        d = z[:-1] - x_t - z[-1] * p
        g = 2 * M @ d
        return np.r_[g, -g @ p - 2 * rho * (1 - z[-1])]

    result = minimize(
        cost,
        np.r_[np.clip(x_t, lo, hi), 0.5],
        jac=grad,
        bounds=[*zip(lo, hi, strict=True), (0.0, 1.0)],
        constraints=[{"type": "ineq", "fun": lambda z, f=f: f(z[:-1])} for f in rows],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    assert result.status in (0, 8), result.message
    return result.x[:-1], result.x[-1]


def test_posture_scaled_qp_matches_scipy_with_alpha():
    rng = np.random.default_rng(7)
    for _ in range(30):
        n = 5
        G = random_spd(n, rng)
        x_t, p = rng.standard_normal(n), 3 * rng.standard_normal(n)
        lo, hi = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
        eye = np.eye(n)
        C, b = np.vstack([eye, -eye]), np.r_[lo, -hi]
        x, _, ok, alpha = posture_scaled_qp(G, x_t + p, C, b, p, 0.05)
        assert ok and 0.0 <= alpha <= 1.0
        expected, alpha_ref = scaled_reference(G, x_t, p, 0.05, lo, hi)
        np.testing.assert_allclose(x, expected, atol=1e-5)
        assert alpha == pytest.approx(alpha_ref, abs=1e-5)


@pytest.mark.parametrize("c", [1.0, 5.0, 20.0])
def test_a_clamped_joint_scales_the_posture_and_keeps_the_task(c):
    rq, info, params, x_t, p, j = posture_case(c)
    qdd_0 = x_t + p
    before = posture_run(rq, info, params, qdd_0, None)
    after = posture_run(rq, info, params, qdd_0, p)
    assert after.active[j] == 1 and after.position_active[j]
    assert after.qdd[j] == pytest.approx(after.bounds.hi[j])
    assert 0.0 < after.posture_scale < 1.0
    # The task acceleration J qdd: without the posture part, the
    # correction of the posture's push leaks into it; with it, the
    # posture gives way instead (the leak shrinks by ~ the weight).
    leak_before = np.linalg.norm(rq.J @ (before.qdd - x_t))
    leak_after = np.linalg.norm(rq.J @ (after.qdd - x_t))
    assert leak_after < 0.02 * leak_before
    # The optimum of the same QP with alpha (SLSQP, torque rows too).
    M = metric_here(rq.J, rq.A, params)
    bias, limit = rq.b + rq.g, info.torque_limit
    rows = (
        lambda x: limit - (rq.A @ x + bias),
        lambda x: limit + (rq.A @ x + bias),
    )
    lo, hi = after.bounds.lo, after.bounds.hi
    expected, alpha = scaled_reference(
        M, x_t, p, params.posture_scale_weight, lo, hi, rows
    )
    np.testing.assert_allclose(after.qdd, expected, atol=1e-5 * (1 + c))
    assert after.posture_scale == pytest.approx(alpha, abs=1e-5)


def test_a_command_inside_every_bound_is_unchanged_with_a_posture_part():
    rq, info, params, x_t, p, _ = posture_case(0.1)
    qdd_0 = x_t + p
    result = posture_run(rq, info, params, qdd_0, p)
    np.testing.assert_array_equal(result.qdd, qdd_0)
    assert result.posture_scale == 1.0 and not result.active.any()
    # A zero posture part is no posture part: bitwise the same as None.
    rq, info, params, x_t, p, _ = posture_case(5.0)
    a = posture_run(rq, info, params, x_t + p, np.zeros(7))
    b = posture_run(rq, info, params, x_t + p, None)
    np.testing.assert_array_equal(a.qdd, b.qdd)
    assert a.posture_scale == 1.0


def test_the_posture_scale_is_continuous_as_the_bound_engages():
    rq, info, params, x_t, unit, j = posture_case(1.0)
    hi = joint_acceleration_bounds(
        rq.q, rq.v, info.q_lower, info.q_upper, info.v_limit, params
    ).hi[j]
    onset = (hi - x_t[j]) / unit[j]  # c at which qdd_0[j] reaches the bound
    cs = onset * (1.0 + np.linspace(-1e-3, 1e-3, 201))
    qdd, alpha = [], []
    for c in cs:
        r = posture_run(rq, info, params, x_t + c * unit, c * unit)
        qdd.append(r.qdd)
        alpha.append(r.posture_scale)
    qdd, alpha = np.array(qdd), np.array(alpha)
    assert alpha[0] == 1.0 and alpha[-1] < 1.0
    # alpha = 1 at the onset, then decreasing, in steps of the grid's order.
    assert np.all(np.diff(alpha) <= 1e-12)
    assert np.max(np.abs(np.diff(alpha))) < 1e-4
    step = np.linalg.norm(np.diff(cs)[0] * unit)
    assert np.max(np.linalg.norm(np.diff(qdd, axis=0), axis=1)) < 2 * step


def test_the_posture_scale_holds_with_the_rate_rows(panda_ready):
    # The dual_qp path with the rate rows: the torque may move one step.
    rq, info, params, x_t, p, _ = posture_case(5.0)
    bias = rq.b + rq.g
    tau_previous = rq.A @ x_t + bias  # the last tick followed the task
    step = info.torque_rate_limit * 1e-3
    result = posture_run(
        rq, info, params, x_t + p, p, torque_previous=tau_previous, torque_step=step
    )
    assert result.feasible and not result.bounds_relaxed
    tau = rq.A @ result.qdd + bias
    allowed = params.rate_fraction * step
    assert np.all(np.abs(tau - tau_previous) <= allowed * (1 + 1e-9))
    assert 0.0 < result.posture_scale < 1.0
    M = metric_here(rq.J, rq.A, params)
    rows = (
        lambda x: tau_previous + allowed - (rq.A @ x + bias),
        lambda x: (rq.A @ x + bias) - (tau_previous - allowed),
    )
    expected, alpha = scaled_reference(
        M, x_t, p, params.posture_scale_weight, result.bounds.lo, result.bounds.hi,
        rows,
    )  # fmt: skip
    np.testing.assert_allclose(result.qdd, expected, atol=1e-5)
    assert result.posture_scale == pytest.approx(alpha, abs=1e-5)


# 0.01: a posture part too small to matter, which made the QP in alpha
# ill-conditioned (the relaxed QP failed, the torque rows were dropped)
# before alpha was scaled by sqrt(p^T G p).
@pytest.mark.parametrize("c", [0.01, 1.0, 5.0])
def test_the_relaxed_bounds_path_takes_a_posture_part(panda_ready, c):
    # test_the_rate_holds_and_the_bounds_give_when_they_conflict's tick,
    # with a posture part: the rate still holds and the bounds give.
    rq, info = panda_ready, panda()
    bias = rq.b + rq.g
    v_safe = PARAMS.velocity_fraction * info.v_limit
    rq_fast = dataclasses.replace(rq, v=np.r_[3.0 * v_safe[0], np.zeros(6)])
    rq_fast.b = rq.b
    Lambda = np.linalg.inv(rq.J @ rq.A_inv @ rq.J.T)
    N = np.eye(7) - rq.A_inv @ rq.J.T @ Lambda @ rq.J
    p = N @ np.r_[c, np.zeros(6)]  # pushes joint 1 on, the way it runs
    step = info.torque_rate_limit * 1e-3
    result = constrained_acceleration(
        p, rq_fast.q, rq_fast.v, rq.J, rq.A, info.q_lower, info.q_upper,
        info.v_limit, PARAMS, bias=bias, torque_limit=info.torque_limit,
        torque_previous=bias.copy(), torque_step=step, posture=p,
    )  # fmt: skip
    assert result.feasible and result.bounds_relaxed
    tau = rq.A @ result.qdd + bias
    # To dual_qp's own feasibility tolerance (1e-6 of the largest |b|, the
    # torque limits here): measured 4e-5 of the row (5e-7 without the
    # posture part), inside the full rate the limiter after it allows.
    assert np.all(np.abs(tau - bias) <= PARAMS.rate_fraction * step * (1 + 1e-4))
    assert result.qdd[0] < 0 and result.rate_active.any()
    assert result.posture_scale < 1e-3  # the posture gives all it has


def test_the_box_path_takes_a_posture_part():
    # No torque rows (bias and torque_limit not given): the bounds alone.
    rq, info, params, x_t, p, j = posture_case(5.0)
    result = constrained_acceleration(
        x_t + p, rq.q, rq.v, rq.J, rq.A, info.q_lower, info.q_upper,
        info.v_limit, params, posture=p,
    )  # fmt: skip
    assert result.active[j] == 1 and 0.0 < result.posture_scale < 1.0
    M = metric_here(rq.J, rq.A, params)
    expected, alpha = scaled_reference(
        M, x_t, p, params.posture_scale_weight, result.bounds.lo, result.bounds.hi
    )
    np.testing.assert_allclose(result.qdd, expected, atol=1e-5)
    assert result.posture_scale == pytest.approx(alpha, abs=1e-5)
