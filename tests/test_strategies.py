"""``core.strategies`` (eqs. 15-19) against independent computations.

Inputs are real: ``compute_robot_quantities`` + ``classify`` (each robot's
``lambda_min``) + ``task_split`` near and at the PUMA elbow lock, the Panda
outstretched elbow and the Type 2 postures of both arms. Oracles: eqs.
(15)-(19) written out again here (the blend included), the literal induced
acceleration ``A^-1 (u^T J N_ns)^T F*_s`` of eq. (16), finite differences of
the singular values of Drake's Jacobian (for "toward / away"), forward
kinematics (which way the arm moves), a walk along +-grad sigma to the
joint limits (the headroom side), and bounds from the blend's largest slope
(continuity of the blended values).
"""

import dataclasses
import functools
import math

import numpy as np
import pytest
from robot_cases import robot_plant

from singularity_osc.core.classification import (
    TYPE1,
    TYPE2,
    ClassifierParams,
    classify_quantities,
    contract_task,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.strategies import (
    SIDE_MEMORY_OVERLAP,
    Type1Params,
    Type2Params,
    blended_type1_task,
    crossing_headroom,
    induced_acceleration_direction,
    initial_type2_side,
    remembered_type2_side,
    rotation_direction,
    strategy_gamma,
    type1_motion,
    type1_task,
    type2_side,
    type2_task,
)
from singularity_osc.core.task_split import task_split
from singularity_osc.models import get_robot_spec
from singularity_osc.models.panda import Q_AXES137, Q_OUTSTRETCHED
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK

T1 = Type1Params()
T2 = Type2Params()
# Frames whose origins are the shoulder and the wrist centre (the reach
# S -> W is what the elbow singularity loses): PUMA standard DH frames 1 (on
# the joint-2 axis) and 4 (wrist centre); Panda Craig DH frames 2 and 5.
REACH_FRAMES = {
    "puma560": ("puma_link1", "puma_link4"),
    "panda": ("panda_link2", "panda_link5"),
}
# The elbow joint of each arm (index into q).
ELBOW = {"puma560": 2, "panda": 3}


def pose(name, base, index=None, offset=0.0):
    q = np.array(base, dtype=float)
    if index is not None:
        q[index] += offset
    return q


def joint_velocity(name, seed=0):
    """A generic joint velocity (0.3 rad/s scale), so that gamma is not 0."""
    n = robot_plant(name)[1].num_joints
    return 0.3 * np.random.default_rng(seed).uniform(-1.0, 1.0, n)


@dataclasses.dataclass
class Case:
    name: str
    q: np.ndarray
    rq: object
    classification: object
    split: object
    outward: np.ndarray  # unit shoulder -> wrist-centre direction (world)


def make_case(name, q, v=None) -> Case:
    plant, info, context = robot_plant(name)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, np.zeros(info.num_joints) if v is None else v)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    c = classify_quantities(
        rq, ClassifierParams(lambda_min=get_robot_spec(name).lambda_min)
    )
    split = task_split(c, rq.U, rq.J, rq.A_inv, rq.Lambda_inv)
    S, W = (plant.GetFrameByName(f).CalcPoseInWorld(context).translation()
            for f in REACH_FRAMES[name])  # fmt: skip
    return Case(name, q, rq, c, split, (W - S) / np.linalg.norm(W - S))


def only(case, kind):
    (d,) = [d for d in case.classification.directions if d.kind == kind]
    return d


def sigmas(name, q):
    """Singular values of Drake's Jacobian at q (no code of this package
    but the row order of the task Jacobian, which does not change them)."""
    plant, info, context = robot_plant(name)
    plant.SetPositions(context, q)
    return np.linalg.svd(
        compute_robot_quantities(plant, context, info.task_frame).J,
        compute_uv=False,
    )


def reach(name, q):
    """Shoulder to wrist-centre distance (forward kinematics only): maximal
    at the elbow lock."""
    plant, _, context = robot_plant(name)
    plant.SetPositions(context, q)
    S, W = (plant.GetFrameByName(f).CalcPoseInWorld(context).translation()
            for f in REACH_FRAMES[name])  # fmt: skip
    return np.linalg.norm(W - S)


def w(x, beta):
    """Eq. (17)'s blend, written out: x clamped to [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return (1.0 - math.exp(-beta * math.sin(math.pi * x / 2))) / (1.0 - math.exp(-beta))


def unit(x):
    return x / np.linalg.norm(x)


def type1_arguments(case, F):
    """``type1_task``'s arguments but the direction and the parameters."""
    info = robot_plant(case.name)[1]
    return dict(
        F_star=F,
        qd=case.rq.v,
        A_inv=case.rq.A_inv,
        N_ns=case.split.N_ns,
        H=case.rq.H,
        lambda_min=case.classification.lambda_min,
        q=case.q,
        q_lower=info.q_lower,
        q_upper=info.q_upper,
        q_nominal=info.nominal_q,
    )


def run_type1(case, d, F, params=T1):
    return type1_task(d, params=params, **type1_arguments(case, F))


def rotation_of(case, d):
    return rotation_direction(d, case.rq.A_inv, case.split.N_ns)


def run_type2(case, d, F, side, params=T2):
    return type2_task(
        d,
        F_star=F,
        qd=case.rq.v,
        rotation=rotation_of(case, d),
        side=side,
        params=params,
    )


# Near (0.05 rad off) the Type 1 elbow singularities: a simple singular value,
# (u, v) an SVD pair with u^T J v = sigma > 0.
NEAR_TYPE1 = {
    "puma_elbow+0.05": ("puma560", PUMA_POSES["elbow_lock"], 2, 0.05),
    "puma_elbow-0.05": ("puma560", PUMA_POSES["elbow_lock"], 2, -0.05),
    "panda_outstretched-0.05": ("panda", Q_OUTSTRETCHED, 3, -0.05),
    "panda_outstretched+0.02": ("panda", Q_OUTSTRETCHED, 3, 0.02),
}
AT_TYPE1 = {
    "puma_elbow_lock": ("puma560", PUMA_POSES["elbow_lock"]),
    "panda_outstretched": ("panda", Q_OUTSTRETCHED),
}


@functools.cache
def near_type1(key):
    name, base, index, offset = NEAR_TYPE1[key]
    return make_case(name, pose(name, base, index, offset), joint_velocity(name))


@functools.cache
def at_type1(key):
    name, base = AT_TYPE1[key]
    return make_case(name, pose(name, base), joint_velocity(name, seed=1))


# ------------------------------------------------------------ Type 1, near


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_near_type1_inputs_are_what_the_tests_assume(key):
    case = near_type1(key)
    d = only(case, TYPE1)
    # A simple singular value, inside the neighbourhood but not at zero.
    assert not d.at_zero and 1e-3 < d.sigma < 0.02
    assert d.lam < case.classification.lambda_min
    # The lost direction is the reach (cos > 0.98 against shoulder -> wrist).
    assert abs(d.u[:3] @ case.outward) > 0.98
    # grad_sigma is the gradient of sigma_6: central differences of the SVD
    # of Drake's Jacobian (h = 1e-6: truncation O(h^2 |H'|) ~ 1e-12,
    # rounding 1e-16 / 1e-6; 1e-6 relative is ample).
    h = 1e-6
    fd = np.array(
        [
            (
                sigmas(case.name, case.q + h * e)[5]
                - sigmas(case.name, case.q - h * e)[5]
            )
            / (2 * h)
            for e in np.eye(len(case.q))
        ]
    )
    np.testing.assert_allclose(d.grad_sigma, fd, atol=1e-6 * np.linalg.norm(fd))


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_induced_acceleration_direction_is_that_of_eq16(key):
    case = near_type1(key)
    d = only(case, TYPE1)
    rq, N_ns = case.rq, case.split.N_ns
    rng = np.random.default_rng(3)
    for F in (rng.standard_normal(6), -rng.standard_normal(6), d.u, -d.u):
        F_s = d.u @ F
        got = induced_acceleration_direction(d, F, rq.A_inv, N_ns)
        # The formula: sign(F*_s) A^-1 N_ns^T v, normalised.
        expected = np.sign(F_s) * unit(rq.A_inv @ N_ns.T @ d.v)
        np.testing.assert_allclose(got, expected, atol=1e-12)
        # Literally eq. (16): qdd_s = A^-1 J_s|ns^T F*_s, J_s|ns = sigma v^T N_ns
        # and (the same row) u^T J N_ns; any sigma > 0 gives the same
        # direction. 1e-9: J^T u = sigma v holds to ~1e-16 |J| / sigma.
        for sigma in (d.sigma, 1e-3, 10.0):
            literal = rq.A_inv @ (sigma * d.v @ N_ns).T * F_s
            np.testing.assert_allclose(got, unit(literal), atol=1e-12)
        literal = rq.A_inv @ (d.u @ rq.J @ N_ns).T * F_s
        np.testing.assert_allclose(got, unit(literal), atol=1e-9)
    # sign(0) counts as +1.
    F0 = np.zeros(6)
    np.testing.assert_allclose(
        induced_acceleration_direction(d, F0, rq.A_inv, N_ns),
        unit(rq.A_inv @ N_ns.T @ d.v),
        atol=1e-12,
    )


def along_v(d, params=T1):
    """The joint direction of the Type 1 speed: v_s signed like grad
    sigma's component on it, that sign ramped to 0 below |v . g_hat| =
    sign_band (``core.strategies`` docstring: the row v_s^T N_ns controls
    only v_s's part of qd_d)."""
    x = float(d.v @ unit(d.grad_sigma))
    return min(max(x / params.sign_band, -1.0), 1.0) * d.v


def expected_type1_near(case, d, F, params=T1):
    """Eqs. (15)-(18) off the singularity, from the literal eq. (16), with
    the speed along v_s (``along_v``) instead of grad sigma, and toward /
    away decided by the rate of sigma of qdd_s's part along v_s, the part
    the row v_s^T N_ns commands (``core.strategies`` docstring), the speed
    ramped to 0 below |v . a_hat| = sign_band."""
    rq = case.rq
    F_s = float(d.u @ F)
    qdd_s = rq.A_inv @ (d.u @ rq.J @ case.split.N_ns) * F_s
    g_hat = unit(d.grad_sigma)
    a_hat = unit(qdd_s)
    c = float(g_hat @ a_hat)
    rate = float(d.v @ g_hat) * float(d.v @ a_hat)
    toward = rate < 0
    terms = [w(abs(F_s) / params.f_max, params.beta_force),
             w(abs(c), params.beta_alignment)]  # fmt: skip
    if toward:
        terms.append(w(d.lam / case.classification.lambda_min, params.beta_lambda))
    eta = min(terms)
    ramp = min(abs(d.v @ a_hat) / params.sign_band, 1.0)
    qd_d = params.v_max * eta * ramp * along_v(d, params) * np.sign(rate)
    gamma = float(d.v @ (-params.kv * (rq.v - qd_d)))
    return dict(toward=toward, c=c, eta=eta, qd_d=qd_d, gamma=gamma)


@pytest.mark.parametrize("magnitude", [0.3, 1.5, 5.0])
@pytest.mark.parametrize("direction", ["outward", "inward"])
@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_near_the_singularity_follows_eqs_15_to_18(key, direction, magnitude):
    case = near_type1(key)
    d = only(case, TYPE1)
    sign = 1.0 if direction == "outward" else -1.0
    # F* along the reach plus a rotational part (which u barely sees).
    F = magnitude * np.r_[sign * case.outward, 0.2, -0.1, 0.3]
    t = run_type1(case, d, F)
    e = expected_type1_near(case, d, F)
    # Pushing the arm outward asks it to straighten: toward the singularity.
    assert t.toward is (direction == "outward") is e["toward"]
    assert (t.c < 0) is t.toward  # c and the v_s part agree at these poses
    assert t.kind == 1 and t.slot == d.slot
    np.testing.assert_array_equal(t.v, d.v)
    # Same formulas, re-evaluated: round-off only (1e-9: J^T u vs sigma v).
    assert t.c == pytest.approx(e["c"], abs=1e-9)
    assert t.eta == pytest.approx(e["eta"], abs=1e-9)
    np.testing.assert_allclose(t.qd_desired, e["qd_d"], atol=1e-9)
    assert t.gamma == pytest.approx(e["gamma"], abs=1e-8)
    # eta: the three terms toward, the two away, and 0 < eta <= 1.
    assert 0 < t.eta <= 1
    if t.toward:
        lam_term = w(d.lam / case.classification.lambda_min, T1.beta_lambda)
        assert t.eta <= lam_term + 1e-15  # expm1 vs exp: last-bit differences
    # Physically: sigma_6 decreases along qd_d toward and increases away
    # (central differences of the SVD; the slope is ~|grad sigma| ~ 0.1).
    h = 1e-6
    step = h * unit(t.qd_desired)
    slope = (
        sigmas(case.name, case.q + step)[5] - sigmas(case.name, case.q - step)[5]
    ) / (2 * h)
    assert slope < -0.05 if t.toward else slope > 0.05


@pytest.mark.parametrize("direction", ["outward", "inward"])
@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_desired_velocity_lies_along_v_with_the_sign_of_grad_sigma(
    key, direction
):
    """The speed v_max eta is commanded along v_s, the only joint direction
    the row v_s^T N_ns of eq. (14) controls, signed so that sigma moves as
    sign(c) says (eq. 15): along grad sigma as eq. (16) writes it, the row
    would see only v_s . g_hat of it."""
    case = near_type1(key)
    d = only(case, TYPE1)
    g_hat = unit(d.grad_sigma)
    assert abs(d.v @ g_hat) > T1.sign_band  # 0.68-0.78 here
    F = 1.5 * np.r_[(1 if direction == "outward" else -1) * case.outward, 0, 0, 0]
    t = run_type1(case, d, F)
    assert t.eta > (1e-3 if t.toward else 0.1)  # toward: eq. (17)'s lambda term
    speed = T1.v_max * t.eta
    assert abs(unit(t.qd_desired) @ d.v) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(t.qd_desired) == pytest.approx(speed, rel=1e-12)
    # sigma's rate along qd_d: negative toward, positive away, |grad sigma|
    # |v . g_hat| of the speed.
    rate = d.grad_sigma @ t.qd_desired
    assert np.sign(rate) == (-1.0 if t.toward else 1.0)
    assert abs(rate) == pytest.approx(
        speed * np.linalg.norm(d.grad_sigma) * abs(d.v @ g_hat), rel=1e-12
    )
    # What the row controls: the whole speed, not v . g_hat of it.
    assert abs(d.v @ t.qd_desired) == pytest.approx(speed, rel=1e-12)
    as_written = speed * g_hat
    assert abs(d.v @ as_written) < 0.8 * abs(d.v @ t.qd_desired)


def test_type1_motion_ramps_its_sign_where_grad_sigma_turns_perpendicular_to_v():
    """``type1_motion`` = clip(v . g_hat / sign_band, -1, 1) v: continuous
    in g_hat (a sweep of v . g_hat through 0 by steps of h moves it by at
    most h / sign_band) and odd in it; the same under (u, v) -> (-u, -v)
    (grad sigma = u^T H v kept)."""
    d = only(near_type1("puma_elbow+0.05"), TYPE1)
    g_hat = unit(d.grad_sigma)
    perp = unit(g_hat - (g_hat @ d.v) * d.v)
    xs = np.linspace(-0.2, 0.2, 401)
    motions = []
    for x in xs:
        g = x * d.v + math.sqrt(1 - x * x) * perp  # unit, v . g = x
        m = type1_motion(d, g, T1.sign_band)
        np.testing.assert_allclose(
            m, min(max(x / T1.sign_band, -1), 1) * d.v, atol=1e-12
        )
        np.testing.assert_allclose(type1_motion(d, -g, T1.sign_band), -m, atol=1e-12)
        flipped = dataclasses.replace(d, u=-d.u, v=-d.v)
        np.testing.assert_allclose(
            type1_motion(flipped, g, T1.sign_band), m, atol=1e-12
        )
        motions.append(m)
    h = xs[1] - xs[0]
    steps = np.linalg.norm(np.diff(motions, axis=0), axis=1)
    assert np.max(steps) <= h / T1.sign_band * (1 + 1e-9)
    assert np.linalg.norm(motions[200]) < 1e-12  # v . g_hat = 0: no motion


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_away_speed_ignores_lambda_and_toward_speed_does_not(key):
    case = near_type1(key)
    d = only(case, TYPE1)
    F = 1.5 * np.r_[case.outward, 0, 0, 0]
    # lambda / lambda_min < 1 here, so the lambda term is active toward:
    # making beta_lambda tiny lowers eta toward, leaves it away unchanged.
    slow = dataclasses.replace(T1, beta_lambda=1e-3)
    assert run_type1(case, d, F, slow).eta < run_type1(case, d, F).eta
    assert run_type1(case, d, -F, slow).eta == run_type1(case, d, -F).eta
    # The away eta is exactly the min of the force and alignment blends.
    t = run_type1(case, d, -F)
    assert t.eta == pytest.approx(
        min(w(abs(d.u @ F) / T1.f_max, T1.beta_force), w(abs(t.c), T1.beta_alignment)),
        abs=1e-12,
    )


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_zero_force_gives_zero_speed(key):
    case = near_type1(key)
    d = only(case, TYPE1)
    # F* orthogonal to u_s: F*_s = 0 up to round-off (~1e-16), the force
    # blend is 0 (slope beta pi / 2 / (1 - e^-beta) / f_max ~ 2.5 at 0).
    F = np.random.default_rng(0).standard_normal(6)
    F -= (d.u @ F) * d.u
    t = run_type1(case, d, F)
    assert t.eta == pytest.approx(0.0, abs=1e-14)
    np.testing.assert_allclose(t.qd_desired, 0.0, atol=1e-14)
    assert t.gamma == pytest.approx(d.v @ (-T1.kv * case.rq.v), abs=1e-12)


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_near_is_invariant_to_a_sign_flip_of_the_pair(key):
    case = near_type1(key)
    d = only(case, TYPE1)
    # (u, v) -> (-u, -v): u^T J v, grad sigma = u^T H v unchanged, d_s flips.
    flipped = dataclasses.replace(d, u=-d.u, v=-d.v, d_s=-d.d_s)
    np.testing.assert_allclose(
        -d.v @ contract_task(-d.u, case.rq.H), d.grad_sigma, atol=1e-15
    )
    for sign in (1.0, -1.0):
        F = np.r_[sign * case.outward, 0.1, 0.2, 0.0]
        a, b = run_type1(case, d, F), run_type1(case, flipped, F)
        assert a.toward is b.toward
        assert a.c == pytest.approx(b.c, abs=1e-12)
        assert a.eta == pytest.approx(b.eta, abs=1e-12)
        np.testing.assert_allclose(a.qd_desired, b.qd_desired, atol=1e-12)
        # gamma = v^T (...) flips with v; J_sjs = v^T N_ns flips with it, so
        # J_sjs^T Lambda_sjs gamma does not.
        assert a.gamma == pytest.approx(-b.gamma, abs=1e-12)


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_v_part_of_the_induced_acceleration_has_the_sign_of_the_force(key):
    """``A^-1 N_ns^T`` is symmetric positive semi-definite, so ``v . a_hat``
    has the sign of F*_s: Type 1's motion along v_s follows the task force
    (``core.strategies`` docstring), whatever grad sigma does."""
    case = near_type1(key)
    d = only(case, TYPE1)
    P = case.rq.A_inv @ case.split.N_ns.T
    np.testing.assert_allclose(P, P.T, atol=1e-9 * np.abs(P).max())
    assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > -1e-9 * np.abs(P).max()
    for F_s in (0.7, -0.7):
        F = F_s * d.u + 0.3 * np.r_[0, 0, 0, 1.0, 0, 0]
        a_hat = induced_acceleration_direction(d, F, case.rq.A_inv, case.split.N_ns)
        assert np.sign(d.v @ a_hat) == np.sign(d.u @ F)


@pytest.mark.parametrize("force_sign", [1.0, -1.0])
@pytest.mark.parametrize("key", [k for k in NEAR_TYPE1 if k.startswith("panda")])
def test_type1_moves_along_v_with_the_task_where_c_disagrees(key, force_sign):
    """Where grad sigma is not along v_s, c = g_hat . a_hat (eq. 16) and the
    rate of sigma of the motion along v_s can have opposite signs (Panda
    campaign seed 0, trial 0). A grad sigma made so (g = v - a_hat: v . g > 0
    and g . a_hat < 0) shows that the decision follows the motion the row
    commands: sigma's rate along qd_d has the sign of the decision, and the
    motion along v_s has the sign of F*_s, so that the task moves with its
    force along u_s (u^T J v = sigma). Only on a redundant arm: with six
    joints the null space of the five non-singular rows is one direction and
    a_hat is +-v_s, so c and the rate always agree."""
    case = near_type1(key)
    d = only(case, TYPE1)
    F = force_sign * 1.5 * d.u
    a_hat = induced_acceleration_direction(d, F, case.rq.A_inv, case.split.N_ns)
    along = float(d.v @ a_hat)
    assert 0.1 < abs(along) < 0.99  # a_hat is not along v_s here
    g = force_sign * d.v - a_hat
    skewed = dataclasses.replace(d, grad_sigma=g)
    g_hat = unit(g)
    assert (d.v @ g_hat) * along > 0 and g_hat @ a_hat < 0
    t = run_type1(case, skewed, F)
    assert t.c == pytest.approx(float(g_hat @ a_hat), abs=1e-12)
    assert t.c < 0 and not t.toward  # eq. (16)'s sign(c) would say toward
    assert np.sign(d.v @ t.qd_desired) == np.sign(d.u @ F)
    assert g @ t.qd_desired > 0  # away: sigma rises along qd_d
    assert np.linalg.norm(t.qd_desired) > 0.05


@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_type1_speed_is_ramped_by_the_v_part_of_the_induced_acceleration(key):
    """Below |v . a_hat| = sign_band the speed is ramped down linearly, so
    that the toward / away flip where v . a_hat crosses 0 is continuous: with
    a band wider than |v . a_hat| the speed is |v . a_hat| / band of the
    speed with the ramp saturated."""
    case = near_type1(key)
    d = only(case, TYPE1)
    F = 1.5 * np.r_[case.outward, 0, 0, 0]
    along = abs(
        float(d.v @ induced_acceleration_direction(
            d, F, case.rq.A_inv, case.split.N_ns
        ))
    )  # fmt: skip
    full = run_type1(case, d, F)  # |v . a_hat| > sign_band: no ramp
    assert along > T1.sign_band
    # A wide band: the speed goes as |v . a_hat| / band; type1_motion's own
    # ramp (|v . g_hat| / band) applies too, so compare with that alone.
    band = 2.0
    wide = run_type1(case, d, F, dataclasses.replace(T1, sign_band=band))
    x_g = abs(float(d.v @ unit(d.grad_sigma)))
    expected = np.linalg.norm(full.qd_desired) * (along / band) * (x_g / band)
    assert np.linalg.norm(wide.qd_desired) == pytest.approx(expected, rel=1e-9)
    assert wide.toward is full.toward


# --------------------------------------------- Type 1, u^T J v < 0 (zero cluster)


@functools.cache
def double_zero_elbow_minus():
    """PUMA double zero with q3 moved 0.05 rad: the elbow's singular value
    (0.0088) sits in the same cluster as the wrist's zero, so the classifier
    aligns u and v independently and returns u^T J v < 0."""
    q = pose("puma560", PUMA_POSES["elbow_wrist_double"], 2, -0.05)
    return make_case("puma560", q, joint_velocity("puma560"))


def test_zero_cluster_neighbour_is_signed_so_that_u_J_v_is_sigma():
    # The elbow direction shares the wrist's zero cluster (u and v are aligned
    # independently there); J pairs them, so u is flipped to u^T J v >= 0.
    case = double_zero_elbow_minus()
    d = only(case, TYPE1)
    assert not d.at_zero and d.sigma > 1e-3
    assert d.u @ case.rq.J @ d.v == pytest.approx(d.sigma, rel=1e-9)
    assert abs(d.u[:3] @ case.outward) > 0.98


@pytest.mark.parametrize("direction", ["outward", "inward"])
def test_type1_in_a_zero_cluster_follows_the_literal_eq16(direction):
    case = double_zero_elbow_minus()
    d = only(case, TYPE1)
    sign = 1.0 if direction == "outward" else -1.0
    F = 1.5 * np.r_[sign * case.outward, 0.0, 0.0, 0.0]
    t = run_type1(case, d, F)
    e = expected_type1_near(case, d, F)
    # Same arm, same elbow as at q3 + 0.05: outward is toward.
    assert e["toward"] is (direction == "outward")
    assert t.toward is e["toward"]
    assert t.c == pytest.approx(e["c"], abs=1e-6)
    np.testing.assert_allclose(t.qd_desired, e["qd_d"], atol=1e-6)


def test_type1_at_an_exact_elbow_lock_inside_a_zero_cluster():
    q = pose("puma560", PUMA_POSES["elbow_wrist_double"], 4, 0.02)
    case = make_case("puma560", q, joint_velocity("puma560"))
    d = only(case, TYPE1)
    # sigma = 1.8e-6, below the zero tolerance (1e-6 sigma_1 ~ 1.9e-6).
    assert q[2] == Q3_ELBOW_LOCK and d.at_zero
    outward = run_type1(case, d, 1.5 * np.r_[case.outward, 0, 0, 0])
    inward = run_type1(case, d, 1.5 * np.r_[-case.outward, 0, 0, 0])
    # Pushing a locked elbow outward: toward, at (nearly) zero speed since
    # lambda ~ 0 (eq. 17); pulling inward: away at the force / alignment speed.
    assert outward.toward and outward.eta < 0.01
    assert not inward.toward and inward.eta > 0.5


# ------------------------------------------------------------- Type 1, at


@pytest.mark.parametrize("key", AT_TYPE1)
def test_at_type1_inputs_are_exactly_singular(key):
    case = at_type1(key)
    d = only(case, TYPE1)
    assert d.sigma < 1e-12 and d.lam < 1e-12
    k = int(np.argmax(np.abs(d.grad_sigma)))
    # The largest |grad sigma| component is the elbow joint (Type1Params doc).
    assert k == ELBOW[case.name]


def expected_away_at(case, d, F, params=T1):
    k = int(np.argmax(np.abs(d.grad_sigma)))
    m = along_v(d, params)
    eta = w(abs(d.u @ F) / params.f_max, params.beta_force)
    qd_d = params.v_max * eta * params.crossing_side * np.sign(m[k]) * m
    return eta, qd_d  # of crossing = "joint"


@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_at_the_singularity_toward_holds_the_posture(key):
    case = at_type1(key)
    d = only(case, TYPE1)
    for magnitude in (0.5, 3.0):
        F = magnitude * np.r_[case.outward, 0.1, 0.0, -0.2]
        t = run_type1(case, d, F)
        assert t.toward is True
        assert t.eta == 0.0
        np.testing.assert_array_equal(t.qd_desired, np.zeros(len(case.q)))
        assert t.gamma == pytest.approx(d.v @ (-T1.kv * case.rq.v), abs=1e-12)
        assert np.isfinite(t.c)


@pytest.mark.parametrize("crossing_side", [1, -1])
@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_at_the_singularity_away_crosses_on_the_chosen_side(key, crossing_side):
    case = at_type1(key)
    d = only(case, TYPE1)
    params = dataclasses.replace(T1, crossing="joint", crossing_side=crossing_side)
    F = 1.2 * np.r_[-case.outward, 0.1, 0.0, -0.2]  # pull inward: retract
    t = run_type1(case, d, F, params)
    eta, qd_d = expected_away_at(case, d, F, params)
    assert t.toward is False
    assert t.eta == pytest.approx(eta, abs=1e-12) and 0 < t.eta < 1
    np.testing.assert_allclose(t.qd_desired, qd_d, atol=1e-12)
    assert t.gamma == pytest.approx(d.v @ (-T1.kv * (case.rq.v - qd_d)), abs=1e-12)
    # Documented convention: the joint with the largest |grad sigma| (the
    # elbow) moves in the crossing_side direction, along +-v_s.
    k = ELBOW[case.name]
    assert np.sign(t.qd_desired[k]) == crossing_side
    assert abs(unit(t.qd_desired) @ d.v) == pytest.approx(1, abs=1e-12)
    # Physically (forward kinematics, no Hessian): a step along qd_d
    # increases sigma_6 from 0 and retracts the wrist toward the shoulder
    # (second order: ~ 0.5 0.02^2 0.4 m ~ 1e-4 m).
    step = 0.02 * unit(t.qd_desired)
    assert sigmas(case.name, case.q + step)[5] > 1e-3
    assert reach(case.name, case.q + step) < reach(case.name, case.q) - 1e-5


@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_crossing_side_picks_the_opposite_posture(key):
    case = at_type1(key)
    d = only(case, TYPE1)
    F = np.r_[-case.outward, 0, 0, 0]
    joint = dataclasses.replace(T1, crossing="joint")
    up = run_type1(case, d, F, dataclasses.replace(joint, crossing_side=1))
    down = run_type1(case, d, F, dataclasses.replace(joint, crossing_side=-1))
    np.testing.assert_allclose(down.qd_desired, -up.qd_desired, atol=1e-15)
    assert np.linalg.norm(up.qd_desired) > 0.1
    # The elbow leaves the lock angle on opposite sides.
    k = ELBOW[case.name]
    q_up = case.q + 0.05 * unit(up.qd_desired)
    q_down = case.q + 0.05 * unit(down.qd_desired)
    assert (q_up[k] - case.q[k]) * (q_down[k] - case.q[k]) < 0
    if case.name == "puma560":
        assert case.q[k] == Q3_ELBOW_LOCK


def hand_flipped(d, flip_u, flip_v, H):
    """The direction with u and / or v negated; grad sigma = u^T H v and d_s
    recomputed from the flipped pair (at exactly zero, the classifier keeps
    u^T H v as the gradient, core.classification._finish)."""
    u = -d.u if flip_u else d.u
    v = -d.v if flip_v else d.v
    uH = contract_task(u, H)
    return dataclasses.replace(d, u=u, v=v, d_s=float(v @ uH @ v), grad_sigma=v @ uH)


@pytest.mark.parametrize("flip_u, flip_v", [(True, True), (True, False), (False, True)])
@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_at_the_singularity_is_invariant_to_sign_flips(key, flip_u, flip_v):
    case = at_type1(key)
    d = only(case, TYPE1)
    flipped = hand_flipped(d, flip_u, flip_v, case.rq.H)
    np.testing.assert_allclose(
        hand_flipped(d, False, False, case.rq.H).grad_sigma, d.grad_sigma, atol=1e-15
    )
    rules = [("joint", 1), ("joint", -1), ("headroom", 1), ("posture", 1)]
    for crossing, crossing_side in rules:
        params = dataclasses.replace(T1, crossing=crossing, crossing_side=crossing_side)
        for sign in (1.0, -1.0):
            F = 1.2 * np.r_[sign * case.outward, 0.1, 0.0, -0.2]
            a = run_type1(case, d, F, params)
            b = run_type1(case, flipped, F, params)
            assert a.toward is b.toward is (sign > 0)
            assert a.eta == pytest.approx(b.eta, abs=1e-12)
            np.testing.assert_allclose(a.qd_desired, b.qd_desired, atol=1e-12)
            # gamma is a coordinate along v: it flips with v.
            expected_gamma = -a.gamma if flip_v else a.gamma
            assert b.gamma == pytest.approx(expected_gamma, abs=1e-12)


def test_type1_zero_gradient_gives_no_motion():
    case = at_type1("puma_elbow_lock")
    d = dataclasses.replace(only(case, TYPE1), grad_sigma=np.zeros(6))
    t = run_type1(case, d, np.r_[-case.outward, 0, 0, 0])
    assert t.eta == 0.0 and not t.toward
    np.testing.assert_array_equal(t.qd_desired, np.zeros(6))
    assert np.isfinite(t.gamma)


def walked_headroom(g, q, q_lower, q_upper, step=1e-3, longest=20.0):
    """How far q can move along the unit g before a joint leaves its limits,
    by walking in steps (no formula of the package)."""
    t = np.arange(0.0, longest, step)
    path = q + t[:, None] * g
    outside = np.any((path > q_upper) | (path < q_lower), axis=1)
    return float(t[np.argmax(outside)] if outside.any() else longest)


def test_crossing_headroom_picks_the_side_with_more_room():
    rng = np.random.default_rng(12)
    for name in ("panda", "puma560"):
        info = robot_plant(name)[1]
        lower, upper = info.q_lower, info.q_upper
        checked = 0
        for _ in range(200):
            q = rng.uniform(lower, upper)
            g = unit(rng.standard_normal(len(q)))
            plus = walked_headroom(g, q, lower, upper)
            minus = walked_headroom(-g, q, lower, upper)
            if abs(plus - minus) < 0.01:
                continue  # too close to call with 1e-3 steps
            assert crossing_headroom(g, q, lower, upper) == (
                1.0 if plus > minus else -1.0
            )
            checked += 1
        assert checked > 150


@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_at_the_singularity_with_headroom_leaves_toward_more_room(key):
    case = at_type1(key)
    d = only(case, TYPE1)
    info = robot_plant(case.name)[1]
    F = 1.2 * np.r_[-case.outward, 0.1, 0.0, -0.2]  # pull inward: retract
    params = dataclasses.replace(T1, crossing="headroom")
    t = run_type1(case, d, F, params)
    assert not t.toward
    # The motion is along +-v_s (signed like grad sigma's part on it).
    m = unit(along_v(d))
    plus = walked_headroom(m, case.q, info.q_lower, info.q_upper)
    minus = walked_headroom(-m, case.q, info.q_lower, info.q_upper)
    assert abs(plus - minus) > 0.05
    side = 1.0 if plus > minus else -1.0
    eta, _ = expected_away_at(case, d, F, dataclasses.replace(T1, crossing="joint"))
    np.testing.assert_allclose(
        t.qd_desired, side * T1.v_max * eta * along_v(d), atol=1e-12
    )


@pytest.mark.parametrize("key", AT_TYPE1)
def test_type1_at_the_singularity_leaves_toward_the_nominal_posture(key):
    # The default rule: of the two sides, the one whose first step brings q
    # nearer the posture target in the distance that weighs each joint by
    # (d sigma / d q_k)^2 (measured on the step itself, not by the sign the
    # package computes), for the robot's nominal posture and for that
    # target mirrored through q, which must flip the side.
    assert T1.crossing == "posture"
    case = at_type1(key)
    d = only(case, TYPE1)
    info = robot_plant(case.name)[1]
    F = 1.2 * np.r_[-case.outward, 0.1, 0.0, -0.2]  # pull inward: retract
    weight = unit(d.grad_sigma) ** 2
    m = along_v(d)
    assert abs(weight @ (m * (info.nominal_q - case.q))) > 1e-3  # not a tie

    def distance(target, p):
        return float(weight @ (target - p) ** 2)

    sides = []
    for target in (info.nominal_q, 2.0 * case.q - info.nominal_q):
        arguments = {**type1_arguments(case, F), "q_nominal": target}
        t = type1_task(d, params=T1, **arguments)
        assert not t.toward and np.linalg.norm(t.qd_desired) > 0.1
        step = 1e-4 * unit(t.qd_desired)
        gap = distance(target, case.q)
        assert distance(target, case.q + step) < gap < distance(target, case.q - step)
        sides.append(unit(t.qd_desired))
    np.testing.assert_allclose(sides[1], -sides[0], atol=1e-12)
    # Where the elbow decides (its |d sigma / d q| the largest), the elbow
    # moves toward its nominal angle: the bent side, not the hyperextended
    # one, at the Panda's outstretched singularity.
    k = ELBOW[case.name]
    assert np.sign(sides[0][k]) == np.sign(info.nominal_q[k] - case.q[k])


def test_type1_crossing_rules_say_what_they_need():
    case = at_type1("puma_elbow_lock")
    d = only(case, TYPE1)
    F = 1.2 * np.r_[-case.outward, 0.1, 0.0, -0.2]
    arguments = type1_arguments(case, F)
    for crossing, missing in (("posture", "q_nominal"), ("headroom", "q_lower")):
        params = dataclasses.replace(T1, crossing=crossing)
        with pytest.raises(ValueError, match=f'crossing = "{crossing}" needs'):
            type1_task(d, params=params, **{**arguments, missing: None})
        with pytest.raises(ValueError, match=f'crossing = "{crossing}" needs'):
            type1_task(d, params=params, **{**arguments, "q": None})


def blend_slope(beta):
    """The largest slope of eq. (17)'s w_beta on [0, 1] (at x = 0)."""
    return beta * math.pi / 2 / (1 - math.exp(-beta))


def run_blended(case, d, F, params=T1):
    return blended_type1_task(d, params=params, **type1_arguments(case, F))


@pytest.mark.parametrize("inward", [False, True])
@pytest.mark.parametrize("key", NEAR_TYPE1)
def test_blended_type1_is_type1_above_the_zero_band(key, inward):
    case = near_type1(key)
    d = only(case, TYPE1)
    assert d.sigma >= T1.zero_band
    F = 1.5 * np.r_[(-1 if inward else 1) * case.outward, 0.2, -0.1, 0.3]
    a, b = run_blended(case, d, F), run_type1(case, d, F)
    e = expected_type1_near(case, d, F)
    assert a.toward is b.toward is e["toward"]
    np.testing.assert_array_equal(a.qd_desired, b.qd_desired)
    assert a.gamma == b.gamma and a.eta == b.eta
    # At exactly sigma = zero_band too.
    at_band = dataclasses.replace(d, sigma=T1.zero_band)
    assert run_blended(case, at_band, F).gamma == b.gamma


@pytest.mark.parametrize("crossing_side", [1, -1])
@pytest.mark.parametrize("key", AT_TYPE1)
def test_blended_type1_at_sigma_zero_is_the_at_singularity_branch(key, crossing_side):
    case = at_type1(key)
    d = only(case, TYPE1)
    params = dataclasses.replace(T1, crossing="joint", crossing_side=crossing_side)
    # Away (pull inward): eq. (18)'s crossing at the force speed.
    F = 1.2 * np.r_[-case.outward, 0.1, 0.0, -0.2]
    t = run_blended(case, dataclasses.replace(d, sigma=0.0), F, params)
    eta, qd_d = expected_away_at(case, d, F, params)
    assert not t.toward
    assert t.eta == pytest.approx(eta, abs=1e-12)
    np.testing.assert_allclose(t.qd_desired, qd_d, atol=1e-12)
    assert t.gamma == pytest.approx(d.v @ (-T1.kv * (case.rq.v - qd_d)), abs=1e-12)
    # Toward (push outward): the posture is held.
    t = run_blended(case, dataclasses.replace(d, sigma=0.0), -F, params)
    assert t.toward and t.eta == 0.0
    np.testing.assert_allclose(t.qd_desired, 0.0, atol=1e-15)


@pytest.mark.parametrize("inward", [False, True])
@pytest.mark.parametrize("key", AT_TYPE1)
def test_blended_type1_is_continuous_in_sigma(key, inward):
    """A sweep of sigma across [0, zero_band] (the robot state fixed): the
    value moves from the at-singularity branch to the normal one with steps
    of at most |gamma_normal - gamma_zero| w'_max h / zero_band, where a
    switch at the classifier's zero tolerance stepped by the whole
    difference."""
    case = at_type1(key)
    d = only(case, TYPE1)
    F = 1.2 * np.r_[(-1 if inward else 1) * case.outward, 0.1, 0.0, -0.2]
    sweep = np.linspace(0.0, 1.2 * T1.zero_band, 241)
    tasks = [run_blended(case, dataclasses.replace(d, sigma=x), F) for x in sweep]
    gamma = np.array([t.gamma for t in tasks])
    qd_d = np.array([t.qd_desired for t in tasks])
    # Both branches command along v_s (``type1_motion``), so the blend does
    # too: the row v_s^T N_ns sees the whole blended speed.
    for x in qd_d:
        np.testing.assert_allclose(x, (x @ d.v) * d.v, atol=1e-12)
    g_zero, g_normal = gamma[0], gamma[-1]
    if inward:
        # Away: the branches differ (eq. 16's alignment speed against eq.
        # 18's force speed), so a switch would step ...
        assert abs(g_normal - g_zero) > 1.0
    else:
        # Toward: both hold the posture (eq. 17's lambda term is 0 here).
        assert abs(g_normal - g_zero) < 1e-9
    # ... the sweep does not.
    h = sweep[1] - sweep[0]
    slope = blend_slope(T1.beta_zero) / T1.zero_band
    bound = abs(g_normal - g_zero) * slope * h
    assert np.max(np.abs(np.diff(gamma))) <= bound * (1 + 1e-9) + 1e-12
    qd_bound = np.linalg.norm(qd_d[-1] - qd_d[0]) * slope * h
    assert np.max(np.linalg.norm(np.diff(qd_d, axis=0), axis=1)) <= qd_bound + 1e-12
    # Monotone between the two branches, and at the normal one from the band.
    assert np.all(np.diff(gamma) * np.sign(g_normal - g_zero) >= -1e-12)
    assert np.all(gamma[sweep >= T1.zero_band] == g_normal)


# ------------------------------------------------------------------ Type 2

F_STAR_PUMA = np.array([0.3, -0.5, 0.4, 0.2, 0.1, -0.3])
TYPE2_CASES = {
    "puma_wrist_lock": ("puma560", PUMA_POSES["wrist_lock"], None, 0.0),
    "puma_wrist_lock+0.02": ("puma560", PUMA_POSES["wrist_lock"], 4, 0.02),
    "panda_axes137": ("panda", Q_AXES137, None, 0.0),
    "panda_axes137+0.02": ("panda", Q_AXES137, 3, 0.02),
    "puma_double": ("puma560", PUMA_POSES["elbow_wrist_double"], None, 0.0),
}


@functools.cache
def type2_case(key):
    name, base, index, offset = TYPE2_CASES[key]
    return make_case(name, pose(name, base, index, offset), joint_velocity(name, 2))


def expected_type2(case, d, F, side, params=T2):
    """Eq. (19): qd_d = v_max w(|c|) side * unit(A^-1 N_ns^T v), with c =
    u^T F* / max(|F*|, alignment_floor)."""
    a = case.rq.A_inv @ case.split.N_ns.T @ d.v
    c = float(d.u @ F) / max(np.linalg.norm(F), params.alignment_floor)
    eta = w(abs(c), params.beta)
    qd_d = params.v_max * eta * side * unit(a)
    gamma = float(d.v @ (-params.kv * (case.rq.v - qd_d)))
    return dict(c=c, eta=eta, qd_d=qd_d, gamma=gamma)


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_follows_eq19(key, side):
    case = type2_case(key)
    d = only(case, TYPE2)
    rng = np.random.default_rng(5)
    for F in (rng.standard_normal(6), 3.0 * d.u + rng.standard_normal(6), 0.01 * d.u):
        np.testing.assert_allclose(
            rotation_of(case, d),
            unit(case.rq.A_inv @ case.split.N_ns.T @ d.v),
            atol=1e-12,
        )
        t = run_type2(case, d, F, side)
        e = expected_type2(case, d, F, side)
        assert t.kind == 2 and t.slot == d.slot
        # Same formula re-evaluated: round-off only.
        assert t.c == pytest.approx(e["c"], abs=1e-12)
        assert t.eta == pytest.approx(e["eta"], abs=1e-12)
        np.testing.assert_allclose(t.qd_desired, e["qd_d"], atol=1e-12)
        assert t.gamma == pytest.approx(e["gamma"], abs=1e-10)
        assert 0 < t.eta <= 1
    # F* along u above the alignment floor gives full speed, scale-free ...
    for scale in (T2.alignment_floor, 3.0, 100.0):
        full = run_type2(case, d, scale * d.u, side)
        assert full.c == pytest.approx(1.0, abs=1e-12)
        assert full.eta == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.norm(full.qd_desired) == pytest.approx(T2.v_max, rel=1e-12)
    # ... below it c = |F*| / floor: the speed goes to 0 with the command
    # (without a floor it was full speed for any F* along u, however small).
    small = run_type2(case, d, 0.01 * d.u, side)
    assert small.c == pytest.approx(0.01 / T2.alignment_floor, rel=1e-12)
    no_floor = dataclasses.replace(T2, alignment_floor=0.0)
    assert run_type2(case, d, 0.01 * d.u, side, no_floor).eta == pytest.approx(1.0)


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_speed_goes_to_zero_with_the_command(key):
    case = type2_case(key)
    d = only(case, TYPE2)
    rng = np.random.default_rng(8)
    direction = unit(d.u + 0.5 * rng.standard_normal(6))
    speeds = []
    for magnitude in np.geomspace(2.0, 1e-6, 40):
        t = run_type2(case, d, magnitude * direction, 1.0)
        speed = np.linalg.norm(t.qd_desired)
        # |c| <= x = |F*| / floor below the floor, and w(x) <= w'(0) x with
        # w'(0) = beta pi / 2 / (1 - e^-beta) (w is concave).
        x = min(1.0, magnitude / T2.alignment_floor)
        slope = T2.beta * math.pi / 2 / (1 - math.exp(-T2.beta))
        assert speed <= T2.v_max * min(1.0, slope * x) + 1e-15
        speeds.append(speed)
    assert speeds[0] > 0.1 * T2.v_max
    assert speeds[-1] < 1e-5
    assert np.all(np.diff(speeds) <= 1e-15)  # monotone in |F*|


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_value_is_continuous_when_the_command_crosses_zero_along_u(key):
    """Without memory the side is sign(F*_s) (``initial_type2_side``) and it
    flips when F*_s crosses 0; ``side * w(|c|)`` is continuous there because
    w(0) = 0: a sweep of F*_s by steps of h changes qd_d by at most v_max
    w'(0) h / max(|F*|, floor) per step."""
    case = type2_case(key)
    d = only(case, TYPE2)
    rng = np.random.default_rng(9)
    F_perp = rng.standard_normal(6)
    F_perp -= (d.u @ F_perp) * d.u
    rotation = rotation_of(case, d)
    h = 1e-3
    slope = T2.beta * math.pi / 2 / (1 - math.exp(-T2.beta))
    previous = None
    for t in np.arange(-0.2, 0.2 + h / 2, h):
        F = F_perp + t * d.u
        side = type2_side(d, F, rotation, np.zeros_like(rotation), T2)
        assert side.applied == side.committed == initial_type2_side(d, F)
        qd_d = run_type2(case, d, F, side.applied).qd_desired
        if previous is not None:
            step = np.linalg.norm(qd_d - previous)
            bound = T2.v_max * slope * h / max(np.linalg.norm(F_perp), 1.0)
            assert step <= bound * (1 + 1e-6) + 1e-12
        previous = qd_d


def sides(d, F, rotation, previous, sigma):
    """(applied, committed) of ``type2_side`` with the direction's sigma
    set to ``sigma`` (the robot state otherwise unchanged)."""
    r = type2_side(d_at(d, sigma), F, rotation, previous, T2)
    return r.applied, r.committed


def d_at(d, sigma):
    return dataclasses.replace(d, sigma=sigma)


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_side_continues_last_tick_s_rotation_at_sigma_zero(key):
    case = type2_case(key)
    d = only(case, TYPE2)
    rotation = rotation_of(case, d)
    n = len(rotation)
    rng = np.random.default_rng(10)
    other = rng.standard_normal(n)
    other -= (rotation @ other) * rotation
    other = unit(other)
    for F in (d.u, -d.u, d.u + rng.standard_normal(6)):
        for kept in (1.0, -1.0):
            # Last tick rotated along kept * rotation (any scale, a little of
            # another direction mixed in): at sigma = 0 (eq. 19's direction
            # 0 / 0) the side is kept, whatever F*_s.
            for scale in (1.0, 0.3, 2.5):
                previous = scale * (kept * rotation + 0.5 * other)
                assert sides(d, F, rotation, previous, 0.0) == (kept, kept)
        # No memory, or memory of an unrelated rotation (overlap at most
        # SIDE_MEMORY_OVERLAP of its norm): the induced acceleration's side.
        initial = 1.0 if d.u @ F >= 0 else -1.0
        assert sides(d, F, rotation, np.zeros(n), 0.0) == (initial, initial)
        assert sides(d, F, rotation, other, 0.0) == (initial, initial)
        just_below = SIDE_MEMORY_OVERLAP * 0.99 * rotation + other
        assert sides(d, F, rotation, -just_below, 0.0) == (initial, initial)
        just_above = SIDE_MEMORY_OVERLAP * 1.5 * rotation + other
        assert sides(d, F, rotation, -just_above, 0.0) == (-1.0, -1.0)
        assert remembered_type2_side(rotation, -just_above) == -1.0
        assert remembered_type2_side(rotation, -just_below) is None


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_side_is_that_of_eq19_away_from_sigma_zero(key):
    """From sigma = side_band on, the side is sign(F*_s) (eq. 19: the
    direction of qdd_s = A^-1 J_s|ns^T F*_s) whatever the memory, and the
    memory takes it; in the band it is b sign(F*_s) + (1 - b) remembered,
    b = w(sigma / side_band), and the memory keeps the remembered side."""
    case = type2_case(key)
    d = only(case, TYPE2)
    rotation = rotation_of(case, d)
    rng = np.random.default_rng(11)
    for F in (d.u, -d.u, d.u + rng.standard_normal(6)):
        induced = 1.0 if d.u @ F >= 0 else -1.0
        # The literal eq. (19) direction at sigma > 0: A^-1 (sigma v^T N_ns)^T
        # F*_s has the side sign(F*_s) relative to the unit rotation.
        literal = case.rq.A_inv @ (0.02 * d.v @ case.split.N_ns) * (d.u @ F)
        assert np.sign(literal @ rotation) == induced
        for remembered in (induced, -induced):
            previous = 0.7 * remembered * rotation
            for sigma in (T2.side_band, 2 * T2.side_band, 1.0):
                assert sides(d, F, rotation, previous, sigma) == (induced, induced)
            for x in (0.1, 0.5, 0.9):
                b = w(x, T2.side_beta)
                applied, committed = sides(d, F, rotation, previous, x * T2.side_band)
                assert applied == pytest.approx(
                    b * induced + (1 - b) * remembered, abs=1e-15
                )
                assert committed == remembered
                assert abs(applied) <= 1.0


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_side_and_value_are_continuous_across_the_side_band(key):
    """A sweep of sigma over [0, 1.2 side_band] with the memory opposite
    to sign(F*_s): the applied side goes from the remembered to the induced
    one by steps of at most 2 w'_max h / side_band, and qd_d and gamma with
    it; the committed side switches only where the applied side already
    equals it (so the next tick's memory changes nothing)."""
    case = type2_case(key)
    d = only(case, TYPE2)
    rotation = rotation_of(case, d)
    F = 1.5 * d.u + 0.2 * np.random.default_rng(12).standard_normal(6)
    induced = 1.0 if d.u @ F >= 0 else -1.0
    previous = -induced * rotation
    sweep = np.linspace(0.0, 1.2 * T2.side_band, 241)
    got = [sides(d, F, rotation, previous, x) for x in sweep]
    applied = np.array([a for a, _ in got])
    committed = np.array([c for _, c in got])
    assert applied[0] == -induced and applied[-1] == induced
    h = sweep[1] - sweep[0]
    slope = blend_slope(T2.side_beta) / T2.side_band
    assert np.max(np.abs(np.diff(applied))) <= 2 * slope * h * (1 + 1e-9)
    assert np.all(np.diff(applied) * induced >= -1e-15)  # monotone
    switch = np.flatnonzero(committed != committed[0])
    assert committed[0] == -induced and len(switch)
    assert np.all(applied[switch] == induced)
    assert np.all(committed[switch] == induced)
    tasks = [
        run_type2(case, d_at(d, x), F, a) for x, a in zip(sweep, applied, strict=True)
    ]
    qd_d = np.array([t.qd_desired for t in tasks])
    gamma = np.array([t.gamma for t in tasks])
    speed = T2.v_max * tasks[0].eta
    assert speed > 0.1 * T2.v_max
    assert np.max(np.linalg.norm(np.diff(qd_d, axis=0), axis=1)) <= (
        2 * speed * slope * h * (1 + 1e-9)
    )
    assert np.max(np.abs(np.diff(gamma))) <= (
        2 * T2.kv * speed * abs(d.v @ rotation) * slope * h * (1 + 1e-9) + 1e-12
    )


def sweep_F_s_through_zero(case, d, F_perp, start_side, h, x=0.5):
    """Ticks of F* = F_perp + t u_s, t from -0.2 to 0.2 by h, at sigma = x
    side_band, with the memory fed back as the strategy system does
    (previous = committed side x rotation). Returns the sides and the
    tasks."""
    rotation = rotation_of(case, d)
    inside = d_at(d, x * T2.side_band)
    previous = start_side * rotation
    sides_, tasks = [], []
    for t in np.arange(-0.2, 0.2 + h / 2, h):
        F = F_perp + t * d.u
        s = type2_side(inside, F, rotation, previous, T2)
        previous = s.committed * rotation
        sides_.append(s)
        tasks.append(run_type2(case, inside, F, s.applied))
    return sides_, tasks


def perpendicular_force(d, seed, scale=1.0):
    """A random F* (6) with no part along u_s."""
    F = scale * np.random.default_rng(seed).standard_normal(6)
    return F - (d.u @ F) * d.u


def assert_qd_steps_within_crossing_bound(tasks, F_perp, h):
    """qd_d moves by at most 2 v_max w'(0) h / max(|F_perp|, floor) per
    step h of F*_s (eq. 19's speed is near 0 where the side steps);
    returns the largest step."""
    bound = 2 * T2.v_max * blend_slope(T2.beta) * h / max(np.linalg.norm(F_perp), 1.0)
    qd = np.array([t.qd_desired for t in tasks])
    steps = np.linalg.norm(np.diff(qd, axis=0), axis=1)
    assert np.max(steps) <= bound * (1 + 1e-6) + 1e-12
    return np.max(steps), bound


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_memory_follows_F_s_through_zero_inside_the_band(key):
    """Inside the band, where F*_s crosses 0 the memory takes sign(F*_s)
    (``Type2Params.side_release``): the side steps by 2, but eq. (19)'s
    speed w(|c|) is near 0 there, so qd_d changes by at most 2 v_max w'(0) h
    / max(|F*|, floor) per step h of F*_s. Before, a side remembered from
    before the crossing was kept for as long as sigma stayed in the band
    (UR5 campaign seed 9, trial 1)."""
    case = type2_case(key)
    d = only(case, TYPE2)
    F_perp = perpendicular_force(d, 13)
    h = 1e-3
    sides_, tasks = sweep_F_s_through_zero(case, d, F_perp, -1.0, h)
    committed = np.array([s.committed for s in sides_])
    applied = np.array([s.applied for s in sides_])
    assert committed[0] == -1.0 and committed[-1] == 1.0
    assert np.count_nonzero(np.diff(committed)) == 1  # once, at the crossing
    assert applied[0] == -1.0 and applied[-1] == 1.0
    largest, bound = assert_qd_steps_within_crossing_bound(tasks, F_perp, h)
    assert largest > 0.4 * bound  # the crossing is in the sweep


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_memory_is_kept_through_F_s_zero_where_the_blend_is_mostly_it(key):
    """Where b = w(sigma / side_band) < 1/2 the remembered side outweighs
    the induced one and a zero crossing of F*_s does not release it; the
    applied side steps by 2b there, at eq. (19)'s speed near 0."""
    case = type2_case(key)
    d = only(case, TYPE2)
    F_perp = perpendicular_force(d, 13)
    h = 1e-3
    x = 0.1
    b = w(x, T2.side_beta)
    assert b < 0.5
    sides_, tasks = sweep_F_s_through_zero(case, d, F_perp, -1.0, h, x)
    assert all(s.committed == -1.0 for s in sides_)
    applied = np.array([s.applied for s in sides_])
    assert applied[0] == -1.0 and applied[-1] == pytest.approx(2 * b - 1, abs=1e-15)
    assert_qd_steps_within_crossing_bound(tasks, F_perp, h)


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_memory_against_F_s_is_kept_until_the_alignment_is_small(key):
    """A memory opposite to sign(F*_s) at full alignment (as after a sign
    change of the pairing at sigma = 0) is kept while |c| >
    ``side_release`` and released at the first tick inside it; the step of
    qd_d there is at most 2 v_max w(side_release)."""
    case = type2_case(key)
    d = only(case, TYPE2)
    F_perp = perpendicular_force(d, 14, scale=0.5)
    h = 1e-3
    sides_, tasks = sweep_F_s_through_zero(case, d, F_perp, 1.0, h)
    scale = max(np.linalg.norm(F_perp), T2.alignment_floor)
    ts = np.arange(-0.2, 0.2 + h / 2, h)
    c = np.abs(ts) / np.array(
        [max(np.linalg.norm(F_perp + t * d.u), T2.alignment_floor) for t in ts]
    )
    committed = np.array([s.committed for s in sides_])
    release = int(np.flatnonzero(committed == -1.0)[0])
    assert c[0] > T2.side_release and np.all(committed[:release] == 1.0)
    assert c[release] <= T2.side_release < c[release - 1]
    assert committed[-1] == 1.0  # and F*_s's own crossing afterwards
    qd = np.array([t.qd_desired for t in tasks])
    steps = np.linalg.norm(np.diff(qd, axis=0), axis=1)
    assert steps[release - 1] <= 2 * T2.v_max * w(T2.side_release, T2.beta) + 1e-12
    # The step itself, from eq. (19) with the applied sides before (b (-1) +
    # (1 - b) (+1)) and after (-1) the release (a is a unit vector).
    b = w(0.5, T2.side_beta)
    before = w(c[release - 1], T2.beta) * (1 - 2 * b)
    after = -w(c[release], T2.beta)
    assert steps[release - 1] == pytest.approx(T2.v_max * abs(after - before), rel=1e-9)
    assert steps[release - 1] > 3 * T2.v_max * blend_slope(T2.beta) * h / scale


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_side_flips_the_desired_velocity(key):
    case = type2_case(key)
    d = only(case, TYPE2)
    F = np.random.default_rng(6).standard_normal(6)
    plus, minus = run_type2(case, d, F, 1.0), run_type2(case, d, F, -1.0)
    assert np.linalg.norm(plus.qd_desired) > 1e-3
    np.testing.assert_allclose(minus.qd_desired, -plus.qd_desired, atol=1e-15)
    assert minus.eta == plus.eta
    # F* -> -F* with the same side: the same rotation (the side is memory).
    np.testing.assert_allclose(
        run_type2(case, d, -F, 1.0).qd_desired, plus.qd_desired, atol=1e-15
    )


def test_strategy_gamma_blends_the_two_strategies_by_the_type1_share():
    case = type2_case("puma_double")
    t1 = run_type1(case, only(case, TYPE1), F_STAR_PUMA)
    t2 = run_type2(case, only(case, TYPE2), F_STAR_PUMA, 1.0)
    assert abs(t1.gamma - t2.gamma) > 0.1
    for share in (0.0, 0.25, 1.0):
        assert strategy_gamma(share, t1, t2) == pytest.approx(
            share * t1.gamma + (1 - share) * t2.gamma, abs=1e-15
        )
    # A strategy whose share is 0 is not run (None).
    assert strategy_gamma(0.0, None, t2) == t2.gamma
    assert strategy_gamma(1.0, t1, None) == t1.gamma


def test_type2_without_a_rotation_gives_zero_speed():
    case = type2_case("puma_wrist_lock")
    d = only(case, TYPE2)
    t = type2_task(
        d, F_star=d.u, qd=case.rq.v, rotation=np.zeros(6), side=1.0, params=T2
    )
    assert t.eta == 0.0
    np.testing.assert_array_equal(t.qd_desired, np.zeros(6))
    # rotation_direction is zeros when A^-1 N_ns^T v vanishes.
    gone = rotation_direction(d, case.rq.A_inv, np.zeros((6, 6)))
    np.testing.assert_array_equal(gone, np.zeros(6))


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_zero_command_gives_zero_speed_and_no_nan(key):
    case = type2_case(key)
    d = only(case, TYPE2)
    t = run_type2(case, d, np.zeros(6), 1.0)
    assert t.eta == 0.0 and t.c == 0.0
    np.testing.assert_array_equal(t.qd_desired, np.zeros(len(case.q)))
    assert t.gamma == pytest.approx(d.v @ (-T2.kv * case.rq.v), abs=1e-12)
    assert initial_type2_side(d, np.zeros(6)) == 1.0


@pytest.mark.parametrize("key", TYPE2_CASES)
def test_type2_direction_leaves_the_non_singular_task_alone(key):
    case = type2_case(key)
    d = only(case, TYPE2)
    t = run_type2(case, d, d.u + 0.3, 1.0)
    # a = A^-1 N_ns^T v: N_ns is dynamically consistent, J_ns A^-1 N_ns^T = 0,
    # so the joint motion along qd_d does not move the task along U_ns to
    # first order. 1e-10 relative: round-off of N_ns (Lambda_ns cond ~1e3).
    J_ns = case.split.J_ns
    scale = np.linalg.norm(J_ns, 2) * np.linalg.norm(t.qd_desired)
    assert scale > 0.01
    np.testing.assert_allclose(J_ns @ t.qd_desired, 0.0, atol=1e-10 * scale)
    np.testing.assert_allclose(
        J_ns @ case.rq.A_inv @ case.split.N_ns.T, 0.0, atol=1e-10 * scale
    )


@pytest.mark.parametrize("key", ["puma_wrist_lock+0.02", "panda_axes137+0.02"])
def test_type2_initial_side_follows_the_induced_acceleration(key):
    # Off the exact singularity (u, v) are an SVD pair with u^T J v > 0: the
    # literal qdd_s = A^-1 (u^T J N_ns)^T F*_s (eq. 16) points along
    # initial_type2_side * a.
    case = type2_case(key)
    d = only(case, TYPE2)
    assert not d.at_zero and d.u @ case.rq.J @ d.v > 1e-5
    rng = np.random.default_rng(7)
    for F in (rng.standard_normal(6), -rng.standard_normal(6), d.u, -d.u):
        side = initial_type2_side(d, F)
        assert side == (1.0 if d.u @ F >= 0 else -1.0)
        qdd = case.rq.A_inv @ (d.u @ case.rq.J @ case.split.N_ns) * (d.u @ F)
        t = run_type2(case, d, F, side)
        # 1e-6: J^T u = sigma v to ~1e-16 |J| / sigma with sigma ~ 1e-4.
        np.testing.assert_allclose(unit(t.qd_desired), unit(qdd), atol=1e-6)


# ------------------------------------------------------- parameter checks

TYPE1_FIELDS = ("v_max", "f_max", "beta_lambda", "beta_force", "beta_alignment",
                "kv", "virtual_step", "zero_band", "beta_zero",
                "sign_band")  # fmt: skip
BAD_VALUES = [0, 0.0, -1.0, math.nan, math.inf]


@pytest.mark.parametrize("bad", BAD_VALUES)
@pytest.mark.parametrize("field", TYPE1_FIELDS)
def test_type1_params_refuse_non_positive_values(field, bad):
    with pytest.raises(ValueError, match=rf"Type1Params\.{field}"):
        Type1Params(**{field: bad})


@pytest.mark.parametrize("bad", [0, 2, -2, 0.5, math.nan])
def test_type1_params_refuse_a_crossing_side_other_than_plus_minus_one(bad):
    with pytest.raises(ValueError, match="crossing_side"):
        Type1Params(crossing_side=bad)


@pytest.mark.parametrize("bad", ["elbow", "", 0, None])
def test_type1_params_refuse_an_unknown_crossing_rule(bad):
    with pytest.raises(ValueError, match=r"Type1Params\.crossing must be one of"):
        Type1Params(crossing=bad)


def test_type1_params_accept_every_crossing_rule_and_both_sides():
    assert Type1Params(crossing_side=-1).crossing_side == -1
    assert Type1Params(crossing_side=1).crossing_side == 1
    for rule in ("posture", "headroom", "joint"):
        assert Type1Params(crossing=rule).crossing == rule
    assert Type1Params().crossing == "posture"  # the default


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_type2_params_refuse_a_bad_alignment_floor(bad):
    with pytest.raises(ValueError, match="alignment_floor"):
        Type2Params(alignment_floor=bad)
    assert Type2Params(alignment_floor=0.0).alignment_floor == 0.0


@pytest.mark.parametrize("bad", BAD_VALUES)
@pytest.mark.parametrize(
    "field", ["v_max", "beta", "kv", "side_band", "side_beta", "side_release"]
)
def test_type2_params_refuse_non_positive_values(field, bad):
    with pytest.raises(ValueError, match=rf"Type2Params\.{field}"):
        Type2Params(**{field: bad})


def test_type2_initial_side_in_a_zero_cluster_follows_the_induced_acceleration():
    # PUMA double zero with q5 + 0.02: the wrist's singular value (0.009)
    # shares the elbow's zero cluster; J pairs its u and v (u^T J v > 0).
    q = pose("puma560", PUMA_POSES["elbow_wrist_double"], 4, 0.02)
    case = make_case("puma560", q, joint_velocity("puma560"))
    d = only(case, TYPE2)
    assert not d.at_zero and d.u @ case.rq.J @ d.v > 1e-3
    F = d.u + 0.1
    qdd = case.rq.A_inv @ (d.u @ case.rq.J @ case.split.N_ns) * (d.u @ F)
    t = run_type2(case, d, F, initial_type2_side(d, F))
    # Same sense: in a zero cluster J^T u is parallel to v only to ~1e-3
    # relative, so the directions are compared by their cosine.
    assert unit(t.qd_desired) @ unit(qdd) > 0.99
