"""``core.classification.classify`` and ``task_split`` against independent
computations (finite differences of Drake's forward kinematics, closed-form
singular joint directions, the reading notes' measured values, the
eigenvalues of ``J A^-1 J^T`` by ``numpy.linalg.eigvalsh``) and against the
invariances the module docstring promises (signs, column order, degenerate
bases, count hysteresis, stable slots).

The neighbourhood test is the paper's (m = the number of eigenvalues of
``Lambda^-1`` at or below lambda_min, the m smallest singular directions are
singular), with each robot's own ``lambda_min`` (``RobotSpec.lambda_min``:
Panda 0.05, PUMA 0.005); the expected counts below are derived from the
eigenvalues computed here, not from the classifier."""

import dataclasses

import numpy as np
import pytest
from robot_cases import robot_plant

from singularity_osc.core import kinematics
from singularity_osc.core.classification import (
    TYPE1,
    TYPE2,
    ClassifierParams,
    _Found,
    classify,
    match_cluster_eigenvalues,
    soft_ranks,
)
from singularity_osc.core.classification_blend import corner_params
from singularity_osc.core.degenerate import SearchOptions
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.task_split import task_split
from singularity_osc.models import get_robot_spec
from singularity_osc.models.panda import Q4_OUTSTRETCHED, Q_AXES137, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES

# Each robot's classifier: the library defaults with its lambda_min.
PARAMS = {
    name: ClassifierParams(lambda_min=get_robot_spec(name).lambda_min)
    for name in ("panda", "puma560")
}
PANDA, PUMA = PARAMS["panda"], PARAMS["puma560"]
# The PUMA's wide-gap classification (``wide_degeneracy_gap``, 0.01): one of
# the four that ``core.classification_blend.classify_tick`` computes where a
# cluster may form or split.
PUMA_WIDE_GAP = corner_params(PUMA, (1, 0))
# The two robots of these tests differ in their number of joints.
ROBOT_OF = {7: "panda", 6: "puma560"}
# The q4 / q6 counter-rotation: the wrist lock's singular joint direction.
WRIST_V = np.array([0, 0, 0, 1, 0, -1]) / np.sqrt(2)
# PUMA shoulder offset d3 [m] (puma560.sdf, link 3 pose; Corke's DH).
PUMA_D3 = 0.15005
# The PUMA flange is 0.05625 m along z6 from the wrist centre (puma560.sdf).
PUMA_WRIST_CENTRE = (0.0, 0.0, -0.05625)


def quantities(name, q, tool_offset=None):
    plant, info, context = robot_plant(name, tool_offset)
    plant.SetPositions(context, np.asarray(q, dtype=float))
    return compute_robot_quantities(plant, context, info.task_frame)


def params_of(rq) -> ClassifierParams:
    return PARAMS[ROBOT_OF[rq.num_joints]]


def eigenvalues(rq) -> np.ndarray:
    """The eigenvalues of ``J A^-1 J^T``, ascending, from J and A alone (not
    from ``rq.Lambda_inv``, ``rq.A_inv`` or ``rq.eigenvalues``)."""
    return np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))


def expected_count(rq, lambda_min) -> int:
    """The paper's m: eigenvalues of Lambda^-1 at or below lambda_min."""
    return int(np.count_nonzero(eigenvalues(rq) <= lambda_min))


def run(rq, params=None, previous=(), U=None, V=None):
    """``classify`` on ``rq`` (with its robot's parameters unless given),
    optionally with another SVD basis."""
    params = params_of(rq) if params is None else params
    return classify(
        J=rq.J,
        H=rq.H,
        U=rq.U if U is None else U,
        sigma=rq.sigma,
        V=rq.V if V is None else V,
        Lambda_inv=rq.Lambda_inv,
        lambda_dir=rq.lambda_dir,
        params=params,
        previous=previous,
    )


def kinds(c):
    return [(d.slot, d.kind) for d in c.directions]


def random_orthogonal(n, rng):
    """Haar-random orthogonal matrix (determinant +1 or -1)."""
    Q, R = np.linalg.qr(rng.standard_normal((n, n)))
    return Q * np.sign(np.diag(R))


def puma(name, **changes):
    q = np.array(PUMA_POSES[name])
    for index, value in changes.items():
        q[int(index[1:]) - 1] = value
    return q


def panda_outstretched(seed):
    """q4 = Q4_OUTSTRETCHED, q5 = 0, the other joints random in the limits."""
    _, info, _ = robot_plant("panda")
    q = np.random.default_rng(seed).uniform(info.q_lower, info.q_upper)
    q[3], q[4] = Q4_OUTSTRETCHED, 0.0
    return q


def panda_axes137(seed):
    """Axes 1, 3, 7 collinear with q1, q3, q7 random in the limits."""
    _, info, _ = robot_plant("panda")
    q = np.array(Q_AXES137)
    rng = np.random.default_rng(seed)
    for i in (0, 2, 6):
        q[i] = rng.uniform(info.q_lower[i], info.q_upper[i])
    return q


# --- independent finite-difference oracle ----------------------------------


def fd_jacobian(name, q, h=1e-6):
    """Central differences of Drake's forward kinematics (pose of the task
    frame): rows [v; w], w from (dR/dq) R^T. No Jacobian or Hessian of this
    package is used."""
    plant, info, context = robot_plant(name)

    def pose(qq):
        plant.SetPositions(context, qq)
        X = info.task_frame.CalcPoseInWorld(context)
        return X.translation(), X.rotation().matrix()

    _, R = pose(q)
    J = np.empty((6, len(q)))
    for k, e in enumerate(np.eye(len(q))):
        p1, R1 = pose(q + h * e)
        p0, R0 = pose(q - h * e)
        W = (R1 - R0) @ R.T / (2 * h)  # skew(w) to O(h^2)
        J[:3, k] = (p1 - p0) / (2 * h)
        J[3:, k] = 0.5 * np.array(
            [W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]
        )
    return J


def fd_displacement(name, q, u, v, e=1e-4):
    """``u^T (v^T H v)`` as the derivative of ``J(q + e v) v`` along e."""
    dJ = (fd_jacobian(name, q + e * v) - fd_jacobian(name, q - e * v)) / (2 * e)
    return float(u @ dJ @ v)


# --- PUMA 560 ---------------------------------------------------------------


def test_puma_elbow_lock_is_one_type1_with_the_measured_displacement():
    q = puma("elbow_lock")
    rq = quantities("puma560", q)
    c = run(rq)
    # Eigenvalues of Lambda^-1 here: (0, 0.117, ...): one below 0.005.
    assert expected_count(rq, PUMA.lambda_min) == 1
    assert kinds(c) == [(0, TYPE1)]
    (d,) = c.directions
    # lambda_i is the matched (smallest) eigenvalue.
    assert d.lam == pytest.approx(max(eigenvalues(rq)[0], 0.0), abs=1e-12)
    # Independent: null vectors of the SVD of a finite-difference Jacobian
    # (its sigma_6 is ~1e-10, sigma_5 = 0.34: the null vectors are accurate
    # to ~1e-9), and d_s as a finite difference of J_fd v.
    U, s, Vt = np.linalg.svd(fd_jacobian("puma560", q))
    assert s[-1] < 1e-8 < 0.3 < s[-2]
    u_fd, v_fd = U[:, -1], Vt[-1]
    d_fd = fd_displacement("puma560", q, u_fd, v_fd)
    # FD error: ~1e-10 / 2e-4 from the nested differences, 1e-8 from e^2.
    assert abs(d.d_s) == pytest.approx(abs(d_fd), abs=1e-5)
    assert abs(d.u @ u_fd) == pytest.approx(1.0, abs=1e-8)
    assert abs(d.v @ v_fd) == pytest.approx(1.0, abs=1e-8)
    # The reading notes' value (RTB model, flange): 0.128.
    assert abs(d.d_s) == pytest.approx(0.128, abs=0.005)
    assert d.at_zero and not d.degenerate


@pytest.mark.parametrize("q6", [-0.2, 1.3])
def test_puma_wrist_lock_is_one_type2_along_the_q4_q6_counter_rotation(q6):
    q = puma("wrist_lock", q6=q6)
    rq = quantities("puma560", q)
    c = run(rq)
    # (0, 0.0144, ...): the second eigenvalue is above the PUMA's 0.005.
    assert expected_count(rq, PUMA.lambda_min) == 1
    assert kinds(c) == [(0, TYPE2)]
    (d,) = c.directions
    # q5 = 0 exactly makes z4 = z6: the counter-rotation is an exact null
    # vector, so the SVD returns it to rounding.
    assert abs(d.v @ WRIST_V) == pytest.approx(1.0, abs=1e-12)
    assert abs(d.d_s) < 1e-12
    # Independent: along the counter-rotation the task does not move at
    # second order either (FD noise ~1e-6).
    assert abs(fd_displacement("puma560", q, d.u, WRIST_V)) < 1e-5


def check_puma_double(c, rq):
    """Two zero singular values: one Type 1, one Type 2 (wrist)."""
    assert rq.sigma[4] < 1e-12 * rq.sigma[0]
    assert sorted(d.kind for d in c.directions) == [TYPE1, TYPE2]
    by_kind = {d.kind: d for d in c.directions}
    t1, t2 = by_kind[TYPE1], by_kind[TYPE2]
    # The search returns unit vectors of the kernel and of the lost task
    # directions (J^T u = 0), up to the COBYLA tolerance (1e-7).
    for d in (t1, t2):
        assert d.at_zero and d.degenerate
        assert np.linalg.norm(rq.J @ d.v) < 1e-9
        assert np.linalg.norm(rq.J.T @ d.u) < 1e-9
    assert abs(t1.u @ t2.u) < 1e-6 and abs(t1.v @ t2.v) < 1e-6
    assert abs(t2.v @ WRIST_V) == pytest.approx(1.0, abs=1e-6)
    assert abs(t2.d_s) < 1e-6 < PUMA.d_min < abs(t1.d_s)
    # Two eigenvalues of Lambda^-1 are 0 (the third is 0.177).
    assert expected_count(rq, PUMA.lambda_min) == 2
    return t1, t2


@pytest.mark.parametrize("q4", [0.0, np.pi])
def test_puma_elbow_wrist_double_zero(q4):
    q = puma("elbow_wrist_double", q4=q4)
    rq = quantities("puma560", q)
    t1, t2 = check_puma_double(run(rq), rq)
    # Independent: the displacements of the found pairs by finite differences
    # of the forward kinematics (noise ~1e-6).
    assert fd_displacement("puma560", q, t1.u, t1.v) == pytest.approx(t1.d_s, abs=1e-5)
    assert abs(fd_displacement("puma560", q, t2.u, t2.v)) < 1e-5


@pytest.mark.parametrize("q4", [0.0, np.pi])
@pytest.mark.parametrize("seed", range(5))
def test_puma_double_zero_survives_a_rotated_degenerate_basis(q4, seed):
    rq = quantities("puma560", puma("elbow_wrist_double", q4=q4))
    ref = run(rq)
    rng = np.random.default_rng(seed)
    U, V = rq.U.copy(), rq.V.copy()
    # At zero singular value J pairs nothing: independent rotations are a
    # valid SVD.
    U[:, 4:6] = U[:, 4:6] @ random_orthogonal(2, rng)
    V[:, 4:6] = V[:, 4:6] @ random_orthogonal(2, rng)
    np.testing.assert_allclose(U @ np.diag(rq.sigma) @ V.T, rq.J, atol=1e-12)
    cold = run(rq, U=U, V=V)
    check_puma_double(cold, rq)
    assert kinds(cold) == kinds(ref)
    for a, b in zip(cold.directions, ref.directions, strict=True):
        assert abs(a.d_s) == pytest.approx(abs(b.d_s), abs=1e-6)
        # Without previous the sign is canonical, but the wrist v has two
        # entries of equal size (+-1/sqrt 2), so "largest entry positive" is
        # decided by rounding: compare up to sign.
        assert abs(a.u @ b.u) == pytest.approx(1.0, abs=1e-8)
        assert abs(a.v @ b.v) == pytest.approx(1.0, abs=1e-8)
    warm = run(rq, U=U, V=V, previous=ref.directions)
    assert kinds(warm) == kinds(ref)
    for a, b in zip(warm.directions, ref.directions, strict=True):
        # Aligned with last tick: same vectors up to the search tolerance.
        np.testing.assert_allclose(a.u, b.u, atol=1e-4)
        np.testing.assert_allclose(a.v, b.v, atol=1e-4)
        assert a.d_s == pytest.approx(b.d_s, abs=1e-4)


@pytest.mark.parametrize(
    ("tool", "rel"),
    # With the task point at the wrist centre the identity is exact; the
    # flange is 0.056 m further out and moves |d_s| by 0.15 % (notes: < 0.2 %).
    [(PUMA_WRIST_CENTRE, 1e-9), (None, 3e-3)],
)
def test_puma_shoulder_lock_is_type1_because_of_the_shoulder_offset(tool, rel):
    """The overhead (shoulder) lock with the real d3 = 0.150 m offset.

    The paper's Fig. 1 calls it Type 2, but the literal test of eq. (7) says
    Type 1, and that is what the classifier reports (reading notes section 2:
    d_min is not tuned to force a label). Because of d3 the wrist centre
    cannot reach the joint-1 axis: at the singularity it sits d3 from it,
    along the lost (lateral) direction, so turning joint 1 by e v_1 swings it
    on a circle of radius d3 and moves it inward along u_s by d3 (e v_1)^2 / 2
    at second order: |d_s| = |u^T (v^T H v)| = d3 v_1^2 ~ 0.053 > d_min.
    With d3 = 0 that displacement would vanish (Type 2, as in Fig. 1).

    How many directions: the eigenvalues of ``J A^-1 J^T`` (eigvalsh here)
    are (0, 0.0094, 0.15, ...) at the flange, so at the PUMA's lambda_min =
    0.005 exactly one is singular; at 0.01 (the library default, which the
    PUMA does not use) the lateral reach's 0.0094 would join it.
    """
    rq = quantities("puma560", puma("shoulder_lock"), tool_offset=tool)
    eig = eigenvalues(rq)
    assert eig[0] < 1e-12 and PUMA.lambda_min < eig[1] < 0.01 < eig[2]
    c = run(rq)
    assert expected_count(rq, PUMA.lambda_min) == 1
    assert kinds(c) == [(0, TYPE1)]
    assert len(run(rq, dataclasses.replace(PUMA, lambda_min=0.01)).directions) == 2
    (d,) = c.directions
    assert abs(d.d_s) == pytest.approx(PUMA_D3 * d.v[0] ** 2, rel=rel)
    assert abs(d.d_s) == pytest.approx(0.053, abs=0.001)
    # The lost direction is the lateral translation (no rotation part at the
    # wrist centre).
    assert np.linalg.norm(d.u[:3]) > 0.99


# --- Franka Panda ------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_panda_outstretched_is_type1_at_and_near_the_singularity(seed):
    q = panda_outstretched(seed)
    rq = quantities("panda", q)
    # One eigenvalue of Lambda^-1 at 0; the next is 0.10-0.24 > 0.05.
    assert expected_count(rq, PANDA.lambda_min) == 1
    at = run(rq)
    assert kinds(at) == [(0, TYPE1)]
    (d_at,) = at.directions
    # At the singularity ker J is 2-D (self-motion + singular direction): the
    # redundant-kernel rule picks v.
    assert d_at.degenerate and d_at.at_zero
    for offset in (0.002, -0.002, 0.004, -0.004, 0.01, -0.01):
        q_near = q.copy()
        q_near[3] += offset
        near = run(quantities("panda", q_near))
        assert kinds(near) == [(0, TYPE1)], offset
        assert not near.directions[0].at_zero
    # Near the singularity (offset along v_s, sigma ~ 5e-4) the SVD's v_s is
    # unique; the at-singularity choice must be the same joint direction.
    q_near = q + 0.004 * d_at.v
    (d_near,) = run(quantities("panda", q_near)).directions
    assert d_near.kind == TYPE1 and not d_near.at_zero
    assert abs(d_near.v @ d_at.v) > 0.99
    # The verdict comes with a comparable size of the displacement (notes:
    # 0.08-0.12 along this family; the literal d_s at the singularity is not).
    assert abs(d_at.d_s) == pytest.approx(abs(d_near.d_s), rel=0.05)


def test_panda_outstretched_with_q2_zero_is_still_type1():
    # q2 = 0 adds the q1 / q3 counter-rotation to the kernel (notes §3.2).
    q = np.array([0.0, 0.0, 0.0, Q4_OUTSTRETCHED, 0.0, 1.0, 0.0])
    rq = quantities("panda", q)
    assert expected_count(rq, PANDA.lambda_min) == 1  # (0, 0.238, ...)
    c = run(rq)
    assert kinds(c) == [(0, TYPE1)]


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_panda_axes_1_3_7_collinear_is_type2(seed):
    """The zero singular value is Type 2. Along this family a second singular
    value is small too (0.035-0.048): its eigenvalue of Lambda^-1 (eigvalsh
    here) is 0.011 at ``Q_AXES137`` and 0.035 at seed 1, below the Panda's
    0.05, so the neighbourhood holds two directions there, the second one a
    simple Type 1 direction (checked by finite differences); at seeds 0 and
    2 it is 0.068 and 0.065, and the zero direction is alone."""
    q = np.array(Q_AXES137) if seed is None else panda_axes137(seed)
    rq = quantities("panda", q)
    c = run(rq)
    count = expected_count(rq, PANDA.lambda_min)
    assert count == {None: 2, 0: 1, 1: 2, 2: 1}[seed]
    assert kinds(c) == [(0, TYPE2), (1, TYPE1)][:count]
    d = c.directions[0]
    if count == 2:
        d1 = c.directions[1]
        assert not d1.degenerate and not d1.at_zero
        assert d1.sigma == pytest.approx(rq.sigma[4], rel=1e-9)
        assert d1.lam == pytest.approx(eigenvalues(rq)[1], rel=1e-6)
        d_fd = fd_displacement("panda", q, d1.u, d1.v)
        assert abs(d_fd) > 10 * PANDA.d_min
        assert d1.d_s == pytest.approx(d_fd, abs=1e-5)
    # Equal columns 1, 3, 7 of J: v is a counter-rotation of those joints.
    np.testing.assert_allclose(rq.J[:, 0], rq.J[:, 2], atol=1e-9)
    np.testing.assert_allclose(rq.J[:, 0], rq.J[:, 6], atol=1e-9)
    assert np.linalg.norm(d.v[[1, 3, 4, 5]]) < 1e-9
    assert abs(d.v[0] + d.v[2] + d.v[6]) < 1e-9
    assert abs(d.d_s) < 1e-9


def test_panda_ready_pose_is_regular():
    rq = quantities("panda", Q_READY)
    # Its smallest eigenvalue of Lambda^-1 is 0.094 (models.panda).
    assert eigenvalues(rq)[0] == pytest.approx(0.094, abs=0.001)
    c = run(rq)
    assert not c.in_neighbourhood and not c.singular_mask.any()


@pytest.mark.parametrize("name", ["panda", "puma560"])
def test_random_poses_are_singular_exactly_when_an_eigenvalue_is_small(name):
    """The paper's test: the m smallest singular directions are singular, m
    the number of eigenvalues of ``J A^-1 J^T`` (eigvalsh here) at or below
    lambda_min, and each carries the matched eigenvalue (the k-th smallest
    singular value the k-th smallest eigenvalue) as lambda_i; the Rayleigh
    quotient ``u^T Lambda^-1 u`` stays a diagnostic (``lam_dir``)."""
    _, info, _ = robot_plant(name)
    params = PARAMS[name]
    rng = np.random.default_rng(11)
    regular = singular = 0
    for q in rng.uniform(info.q_lower, info.q_upper, size=(30, info.num_joints)):
        rq = quantities(name, q)
        c = run(rq)
        eig = eigenvalues(rq)
        m = expected_count(rq, params.lambda_min)
        np.testing.assert_array_equal(c.singular_mask, np.arange(6) >= 6 - m)
        assert len(c.directions) == m
        np.testing.assert_allclose(c.eigenvalues, np.maximum(eig, 0), atol=1e-12)
        regular += m == 0
        singular += m > 0
        simple = [d for d in c.directions if not d.degenerate]
        for d in simple:
            # The k-th smallest sigma (column 5 - k) gets the k-th smallest
            # eigenvalue.
            k = 5 - int(np.argmin(np.abs(rq.sigma - d.sigma)))
            assert d.lam == pytest.approx(max(eig[k], 0.0), abs=1e-12)
            assert d.lam_dir == pytest.approx(d.u @ rq.Lambda_inv @ d.u, abs=1e-12)
        if c.directions:
            # Ky Fan: the Rayleigh quotients of m orthonormal directions sum
            # to at least the m smallest eigenvalues.
            lam_dir = sum(d.lam_dir for d in c.directions)
            assert lam_dir >= sum(d.lam for d in c.directions) - 1e-12
    # 14 / 30 (Panda) and 10 / 30 (PUMA) singular: not a vacuous test.
    assert regular >= 10 and singular >= 5


# --- grad sigma (eq. 15) ----------------------------------------------------


@pytest.mark.parametrize(
    ("name", "q"),
    [
        ("puma560", puma("elbow_lock", q3=PUMA_POSES["elbow_lock"][2] + 0.05)),
        ("panda", panda_outstretched(3) + 0.05 * np.eye(7)[3]),
    ],
)
def test_grad_sigma_matches_central_differences_of_sigma(name, q):
    plant, info, context = robot_plant(name)
    rq = quantities(name, q)
    (d,) = run(rq).directions
    assert not d.at_zero and rq.sigma[-2] - rq.sigma[-1] > 0.1  # simple value
    assert d.sigma == pytest.approx(rq.sigma[-1], rel=1e-12)

    def sigma_min(qq):
        plant.SetPositions(context, qq)
        J = kinematics.task_jacobian(plant, context, info.task_frame)
        return np.linalg.svd(J, compute_uv=False)[-1]

    h = 1e-6
    rng = np.random.default_rng(5)
    n = info.num_joints
    directions = [*np.eye(n), *rng.standard_normal((5, n))]
    for e in directions:
        fd = (sigma_min(q + h * e) - sigma_min(q - h * e)) / (2 * h)
        # Central differences: h^2 ~ 1e-12 truncation, ~1e-10 rounding.
        assert d.grad_sigma @ e == pytest.approx(fd, abs=1e-8)


# --- invariances ------------------------------------------------------------

CASES = {
    "puma_elbow": ("puma560", puma("elbow_lock")),
    "puma_wrist": ("puma560", puma("wrist_lock")),
    "puma_shoulder": ("puma560", puma("shoulder_lock")),
    "puma_double": ("puma560", puma("elbow_wrist_double")),
    "puma_near_elbow": (
        "puma560",
        puma("elbow_lock", q3=PUMA_POSES["elbow_lock"][2] + 0.05),
    ),
    # Elbow and wrist both near: close singular values (paired search) ...
    "puma_near_double": (
        "puma560",
        puma("elbow_wrist_double", q3=PUMA_POSES["elbow_lock"][2] + 0.01, q5=0.03),
    ),
    # ... and far enough apart to be two simple values.
    "puma_near_double_apart": (
        "puma560",
        puma("elbow_wrist_double", q3=PUMA_POSES["elbow_lock"][2] + 0.25, q5=0.02),
    ),
    "panda_outstretched": ("panda", panda_outstretched(0)),
    "panda_near_outstretched": ("panda", panda_outstretched(0) + 0.004 * np.eye(7)[3]),
    "panda_axes137": ("panda", panda_axes137(0)),
    # A zero Type 2 direction and a simple Type 1 one (sigma_5 = 0.035).
    "panda_axes137_two": ("panda", np.array(Q_AXES137)),
    "panda_ready": ("panda", np.array(Q_READY)),
}


def assert_same_directions(a, b, tol):
    """Same slots, types, aligned vectors and d_s."""
    assert kinds(a) == kinds(b)
    for x, y in zip(a.directions, b.directions, strict=True):
        np.testing.assert_allclose(x.u, y.u, atol=tol)
        np.testing.assert_allclose(x.v, y.v, atol=tol)
        assert x.d_s == pytest.approx(y.d_s, abs=tol)


def assert_same_verdicts(a, b, tol, J):
    """Same slots, types and |d_s|; vectors up to sign.

    Exception: when a Type 2 direction's v lies in a kernel wider than the
    lost directions (Panda axes 1-3-7: every kernel vector has d = 0), v is
    an arbitrary kernel vector without previous; only ``J v = 0`` is checked.
    """
    assert kinds(a) == kinds(b)
    for x, y in zip(a.directions, b.directions, strict=True):
        assert abs(x.d_s) == pytest.approx(abs(y.d_s), abs=tol)
        assert abs(x.u @ y.u) == pytest.approx(1.0, abs=tol)
        if x.kind == TYPE2 and x.at_zero and J.shape[1] > 6:
            assert np.linalg.norm(J @ x.v) < 1e-9
        else:
            assert abs(x.v @ y.v) == pytest.approx(1.0, abs=tol)


def tolerance(c):
    # 1e-6 when no search ran (closed-form SVD vectors); 1e-4 after COBYLA
    # (final trust-region radius 1e-7 on the sphere, flat optimum).
    return 1e-4 if any(d.degenerate for d in c.directions) else 1e-6


@pytest.mark.parametrize("case", CASES)
def test_flipping_svd_signs_changes_nothing(case):
    name, q = CASES[case]
    rq = quantities(name, q)
    ref = run(rq)
    rng = np.random.default_rng(0)
    zero = rq.sigma <= params_of(rq).zero_tolerance * rq.sigma[0]
    for _ in range(4):
        su = rng.choice([-1.0, 1.0], size=6)
        sv = np.concatenate([su, rng.choice([-1.0, 1.0], size=len(q) - 6)])
        # Pairs (u_i, v_i) flip together; at zero singular value (and in the
        # null space of a redundant arm) each may flip on its own.
        sv[:6][zero] = rng.choice([-1.0, 1.0], size=int(zero.sum()))
        U, V = rq.U * su, rq.V * sv
        np.testing.assert_allclose(U @ np.diag(rq.sigma) @ V[:, :6].T, rq.J, atol=1e-12)
        tol = tolerance(ref)
        assert_same_verdicts(run(rq, U=U, V=V), ref, tol, rq.J)
        assert_same_directions(run(rq, U=U, V=V, previous=ref.directions), ref, tol)


@pytest.mark.parametrize(
    ("case", "columns"),
    [
        ("puma_double", (4, 5)),  # two zero singular values
        ("panda_outstretched", (5, 6)),  # sigma_6 = 0 and the null column
        ("panda_axes137", (5, 6)),
    ],
)
@pytest.mark.parametrize("seed", range(3))
def test_permuting_or_rotating_a_degenerate_basis_changes_nothing(case, columns, seed):
    name, q = CASES[case]
    rq = quantities(name, q)
    ref = run(rq)
    tol = tolerance(ref)
    i, j = columns
    rng = np.random.default_rng(seed)
    swapped = rq.V.copy()
    swapped[:, [i, j]] = swapped[:, [j, i]]
    rotated = rq.V.copy()
    rotated[:, [i, j]] = rotated[:, [i, j]] @ random_orthogonal(2, rng)
    U_swapped, U_rotated = rq.U.copy(), rq.U.copy()
    if j < 6:  # both columns are task directions (the PUMA's double zero)
        U_swapped[:, [i, j]] = U_swapped[:, [j, i]]
        U_rotated[:, [i, j]] = U_rotated[:, [i, j]] @ random_orthogonal(2, rng)
    for U, V in ((U_swapped, swapped), (U_rotated, rotated)):
        assert np.linalg.norm(U @ np.diag(rq.sigma) @ V[:, :6].T - rq.J) < 1e-12
        assert_same_verdicts(run(rq, U=U, V=V), ref, tol, rq.J)
        assert_same_directions(run(rq, U=U, V=V, previous=ref.directions), ref, tol)


@pytest.mark.parametrize("case", CASES)
def test_previous_of_the_same_tick_is_a_fixed_point(case):
    # Classifying again with this tick's own answer as previous (a warm start
    # on the solution) returns the same answer.
    name, q = CASES[case]
    rq = quantities(name, q)
    ref = run(rq)
    assert_same_directions(run(rq, previous=ref.directions), ref, tolerance(ref))


# --- hysteresis and slots ---------------------------------------------------


def test_count_hysteresis_keeps_a_direction_singular_only_if_it_was():
    q_prev = puma("elbow_lock", q3=PUMA_POSES["elbow_lock"][2] + 0.03)
    q_now = puma("elbow_lock", q3=PUMA_POSES["elbow_lock"][2] + 0.05)
    rq_prev, rq_now = quantities("puma560", q_prev), quantities("puma560", q_now)
    lam = eigenvalues(rq_now)[0]
    assert eigenvalues(rq_prev)[0] < lam / 2  # moving away from the singularity
    assert eigenvalues(rq_now)[1] > 100 * lam  # the only small one
    # lambda is 10 % above lambda_min: inside the 20 % hysteresis band.
    params = dataclasses.replace(PUMA, lambda_min=lam / 1.1, hysteresis=0.2)
    (prev,) = run(rq_prev, params).directions
    assert not run(rq_now, params).directions
    (d,) = run(rq_now, params, previous=[prev]).directions
    assert d.kind == TYPE1 and d.slot == prev.slot and d.u @ prev.u > 0.99
    assert d.lam == pytest.approx(lam, abs=1e-12)
    # Outside the band, or without hysteresis, it leaves.
    for leave in (
        dataclasses.replace(params, lambda_min=lam / 1.3),
        dataclasses.replace(params, hysteresis=0.0),
    ):
        assert not run(rq_now, leave, previous=[prev]).directions
    # (The hysteresis is on the count m, not per direction: an earlier test
    # that a previous direction along another task direction kept nothing
    # in tested the Rayleigh-quotient test, which is gone.)


def test_count_hysteresis_never_adds_more_than_last_tick_had():
    """m = max(m_now, min(m_prev, #{eig <= lambda_min (1 + hysteresis)})):
    at the PUMA's near-double posture both eigenvalues (1e-5, 1e-4,
    eigvalsh here) are small; a threshold between them gives m = 1 fresh,
    m = 2 after a tick with two directions when both are within the widened
    band, and still m = 1 when only one was singular last tick."""
    q3 = PUMA_POSES["elbow_lock"][2]
    rq = quantities("puma560", puma("elbow_wrist_double", q3=q3 + 0.02, q5=0.01))
    e1, e2 = eigenvalues(rq)[:2]
    assert 0 < e1 < e2 / 5 and eigenvalues(rq)[2] > 0.1
    two = run(rq, dataclasses.replace(PUMA, lambda_min=2 * e2)).directions
    assert len(two) == 2
    params = dataclasses.replace(PUMA, lambda_min=e2 / 1.1, hysteresis=0.2)
    assert expected_count(rq, params.lambda_min) == 1
    assert len(run(rq, params).directions) == 1
    assert len(run(rq, params, previous=two).directions) == 2
    (one,) = run(rq, params).directions
    assert len(run(rq, params, previous=[one]).directions) == 1
    # The band counts eigenvalues, whatever last tick's directions were.
    narrow = dataclasses.replace(params, lambda_min=e2 / 1.3)
    assert len(run(rq, narrow, previous=two).directions) == 1


def test_slots_follow_the_directions_when_the_svd_order_swaps():
    q3 = PUMA_POSES["elbow_lock"][2]
    # Elbow and wrist both near, singular values apart (gap > degeneracy_gap
    # * sigma_1, so each is a simple value). Tick 1: the wrist direction has
    # the smaller singular value; tick 2: the elbow direction has.
    rq1 = quantities("puma560", puma("elbow_wrist_double", q3=q3 + 0.25, q5=0.02))
    rq2 = quantities("puma560", puma("elbow_wrist_double", q3=q3 + 0.03, q5=0.07))
    # Both directions in the neighbourhood at both ticks: tick 2's second
    # eigenvalue of Lambda^-1 is 0.00507, just above the PUMA's 0.005, so
    # this test of the slots uses 0.01 (both ticks: two eigenvalues below it,
    # the third at 0.18).
    params = dataclasses.replace(PUMA, lambda_min=0.01)
    for rq in (rq1, rq2):
        assert expected_count(rq, params.lambda_min) == 2
        assert (
            rq.sigma[4] - rq.sigma[5] > 1.2 * params.wide_degeneracy_gap * rq.sigma[0]
        )

    def slots(c):
        """{"wrist" or "elbow": slot}, the wrist by its q4 / q6 joint direction."""
        assert len(c.directions) == 2
        return {
            ("wrist" if abs(d.v @ WRIST_V) > 0.99 else "elbow"): d.slot
            for d in c.directions
        }

    tick1 = run(rq1, params)
    assert slots(tick1) == {"wrist": 0, "elbow": 1}
    # Without previous the slots go by SVD order, so they swap ...
    assert slots(run(rq2, params)) == {"wrist": 1, "elbow": 0}
    # ... with previous each direction keeps its slot and its sign.
    tick2 = run(rq2, params, previous=tick1.directions)
    assert slots(tick2) == {"wrist": 0, "elbow": 1}
    for a, b in zip(tick2.directions, tick1.directions, strict=True):
        assert a.u @ b.u > 0.9 and a.v @ b.v > 0.9


def test_near_the_double_zero_the_search_unmixes_the_svd():
    # Elbow and wrist both near: two close non-zero singular values (gap 1e-3,
    # below degeneracy_gap * sigma_1). The SVD's vectors are unique but mixed:
    # the wrist column carries a q3 part, and the literal eq. (7) on the
    # columns calls both Type 1. The cluster search finds the wrist
    # counter-rotation (Type 2; off the exact lock its second-order
    # displacement is small, not zero: |d_s| ~ 3e-6, three orders below
    # d_min) and the elbow direction (Type 1).
    q3 = PUMA_POSES["elbow_lock"][2]
    rq = quantities("puma560", puma("elbow_wrist_double", q3=q3 + 0.02, q5=0.01))
    assert expected_count(rq, PUMA.lambda_min) == 2  # (1e-5, 1e-4, 0.18, ...)
    # gap 0.0013, sigma_1 1.95: inside the narrow degeneracy gap (0.0097).
    assert 0 < rq.sigma[4] - rq.sigma[5] < 0.2 * PUMA.degeneracy_gap * rq.sigma[0]
    literal = run(
        rq,
        dataclasses.replace(PUMA, degeneracy_gap=1e-9, wide_degeneracy_gap=1e-9),
    )
    assert [d.kind for d in literal.directions] == [TYPE1, TYPE1]
    assert all(abs(d.v @ WRIST_V) < 0.99 for d in literal.directions)
    searched = run(rq)
    assert all(d.degenerate for d in searched.directions)
    by_kind = {d.kind: d for d in searched.directions}
    assert sorted(by_kind) == [TYPE1, TYPE2]
    assert abs(by_kind[TYPE2].v @ WRIST_V) > 0.9999
    assert abs(by_kind[TYPE2].d_s) < 1e-3 * PUMA.d_min
    # Inside a degenerate cluster the eigenvalues go to the directions in
    # the order of u^T Lambda^-1 u: the smaller to the one with less inverse
    # inertia along u (with the inertia band shrunk to nothing) ...
    eig = eigenvalues(rq)[:2]
    sharp = run(rq, dataclasses.replace(PUMA, inertia_band=1e-9))
    a, b = sorted(sharp.directions, key=lambda d: d.u @ rq.Lambda_inv @ d.u)
    assert a.lam == pytest.approx(eig[0], abs=1e-12)
    assert b.lam == pytest.approx(eig[1], abs=1e-12)
    # ... and here, where the two inverse inertias are closer than
    # inertia_band * lambda_min, the two share them by their soft ranks.
    x = sorted(d.u @ rq.Lambda_inv @ d.u for d in searched.directions)
    assert x[1] - x[0] < PUMA.inertia_band * PUMA.lambda_min
    rho = 0.5 - (x[1] - x[0]) / (2 * PUMA.inertia_band * PUMA.lambda_min)
    a, b = sorted(searched.directions, key=lambda d: d.u @ rq.Lambda_inv @ d.u)
    assert a.lam == pytest.approx(eig[0] + rho * (eig[1] - eig[0]), abs=1e-15)
    assert b.lam == pytest.approx(eig[1] - rho * (eig[1] - eig[0]), abs=1e-15)


@pytest.mark.parametrize(
    ("joint", "offset"),
    # Elbow 0.02 rad short of its lock with the wrist locked (sigma_5 =
    # 0.0035), or the elbow locked with the wrist 0.02 rad off (0.0092):
    # inside degeneracy_gap * sigma_1 of the exact zero sigma_6.
    [("q3", -0.02), ("q3", 0.02), ("q5", 0.02), ("q5", -0.02)],
)
def test_grad_sigma_of_a_zero_neighbour_is_the_gradient_of_its_sigma(joint, offset):
    plant, info, context = robot_plant("puma560")
    q = puma("elbow_wrist_double")
    q[int(joint[1:]) - 1] += offset
    rq = quantities("puma560", q)
    assert rq.sigma[5] < 1e-12 < 1e-3 < rq.sigma[4]
    c = run(rq)
    assert sorted(d.kind for d in c.directions) == [TYPE1, TYPE2]
    (d,) = [d for d in c.directions if d.sigma > 1e-4]  # J pairs this u and v

    def sigma_5(qq):
        plant.SetPositions(context, qq)
        J = kinematics.task_jacobian(plant, context, info.task_frame)
        return np.linalg.svd(J, compute_uv=False)[4]

    # u comes from the virtual displacement, not from the SVD: within 5 %.
    assert d.sigma == pytest.approx(rq.sigma[4], rel=0.05)
    h = 1e-6
    fd = np.array(
        [(sigma_5(q + h * e) - sigma_5(q - h * e)) / (2 * h) for e in np.eye(6)]
    )
    # A zero cluster with a near-zero neighbour aligns u and v of each member
    # independently, so u^T J v may be negative: grad_sigma must still be the
    # gradient of sigma (an earlier version returned -fd here). Tolerance: u
    # is the virtual-displacement direction, not the SVD's (1 % apart).
    np.testing.assert_allclose(d.grad_sigma, fd, atol=0.02 * np.abs(fd).max())


# --- parameters -------------------------------------------------------------

POSITIVE_FIELDS = ["lambda_min", "d_min", "degeneracy_gap", "zero_tolerance"]
POSITIVE_SEARCH_FIELDS = ["rhobeg", "warm_rhobeg", "tolerance"]
BAD = [0.0, -1.0, float("nan")]


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("field", POSITIVE_FIELDS)
def test_bad_positive_parameter_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"ClassifierParams\.{field} "):
        ClassifierParams(**{field: value})


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("field", POSITIVE_SEARCH_FIELDS)
def test_bad_search_option_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"search\.{field} "):
        ClassifierParams(search=SearchOptions(**{field: value}))


@pytest.mark.parametrize("value", [0, -3, float("nan"), float("inf")])
def test_bad_max_iterations_raises_naming_the_field(value):
    with pytest.raises(ValueError, match=r"search\.max_iterations"):
        ClassifierParams(search=SearchOptions(max_iterations=value))


@pytest.mark.parametrize("value", [-0.1, float("nan")])
def test_bad_hysteresis_raises_naming_the_field(value):
    with pytest.raises(ValueError, match=r"ClassifierParams\.hysteresis"):
        ClassifierParams(hysteresis=value)
    assert ClassifierParams(hysteresis=0.0).hysteresis == 0.0  # 0 is allowed


@pytest.mark.parametrize("value", [0.0, -0.5, 1.5, float("nan")])
def test_bad_warm_start_overlap_raises_naming_the_field(value):
    with pytest.raises(ValueError, match=r"ClassifierParams\.warm_start_overlap"):
        ClassifierParams(warm_start_overlap=value)


# --- task split (eq. 6) -----------------------------------------------------


@pytest.mark.parametrize(
    "case", ["puma_elbow", "puma_double", "puma_near_double", "panda_outstretched"]
)
def test_task_split_identities(case):
    name, q = CASES[case]
    rq = quantities(name, q)
    c = run(rq)
    s = task_split(c, rq.U, rq.J, rq.A_inv, rq.Lambda_inv)
    m = len(c.directions)
    n = len(q)
    assert s.U_ns.shape == (6, 6 - m) and s.U_s.shape == (6, m)
    assert s.V_s.shape == (n, m) and s.N_ns.shape == (n, n)
    np.testing.assert_allclose(s.J_ns, s.U_ns.T @ rq.J, atol=1e-14)
    # [U_ns U_s] is orthonormal: the searches rotate only inside the mask.
    W = np.column_stack([s.U_ns, s.U_s])
    np.testing.assert_allclose(W.T @ W, np.eye(6), atol=1e-9)
    np.testing.assert_allclose(s.U_s, np.column_stack([d.u for d in c.directions]))
    np.testing.assert_allclose(s.V_s, np.column_stack([d.v for d in c.directions]))
    # Projector identities (eq. 6); the tolerances are rounding of
    # inverting Lambda_ns (condition number ~1e3 on the PUMA).
    np.testing.assert_allclose(s.J_ns @ s.Jbar_ns, np.eye(6 - m), atol=1e-9)
    np.testing.assert_allclose(s.J_ns @ s.N_ns, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.N_ns @ s.N_ns, s.N_ns, atol=1e-9)
    # Dynamically consistent: N_ns A^-1 is symmetric.
    NA = s.N_ns @ rq.A_inv
    np.testing.assert_allclose(NA, NA.T, atol=1e-9 * np.abs(NA).max())
    np.testing.assert_allclose(
        s.Lambda_ns, np.linalg.inv(s.J_ns @ rq.A_inv @ s.J_ns.T), rtol=1e-9
    )


def test_task_split_outside_the_neighbourhood_keeps_the_whole_task():
    rq = quantities("panda", Q_READY)
    s = task_split(run(rq), rq.U, rq.J, rq.A_inv, rq.Lambda_inv)
    assert s.U_s.shape == (6, 0) and s.V_s.shape == (7, 0)
    # U_ns = U: Lambda_ns is the task inertia in the singular-vector frame.
    np.testing.assert_allclose(
        s.Lambda_ns, rq.U.T @ np.linalg.inv(rq.Lambda_inv) @ rq.U, rtol=1e-9, atol=1e-9
    )
    # With the full task, N_ns keeps only the self-motion (rank 1 for n = 7).
    assert np.linalg.matrix_rank(s.N_ns, tol=1e-9) == 1


def test_type_hysteresis_keeps_a_drifting_wrist_direction_s_type():
    """Near the PUMA wrist lock |d_s| ~ 0.48 |q5| crosses d_min = 0.01 at
    q5 ~ 0.021: inside the band [0.5, 1.5] d_min a direction keeps last
    tick's type, outside it takes the literal verdict of eq. (7)."""

    def wrist(q5):
        return quantities("puma560", puma("wrist_lock", q5=q5))

    def single(c):
        (d,) = c.directions
        return d

    # The PUMA's lambda_min (0.005): one eigenvalue of Lambda^-1 below it
    # (0.00001-0.0006 along this sweep; the next is 0.0144, eigvalsh). The
    # earlier 0.02 would now also take that second direction in.
    params = PUMA
    for q5 in (0.006, 0.015, 0.025, 0.04):
        assert expected_count(wrist(q5), params.lambda_min) == 1
    in_band = wrist(0.025)  # |d_s| ~ 0.012
    literal = single(run(in_band, params))
    assert literal.kind == TYPE1 and 0.005 < abs(literal.d_s) < 0.015
    as_type2 = dataclasses.replace(literal, kind=TYPE2)
    assert single(run(in_band, params, previous=(as_type2,))).kind == TYPE2
    beyond = wrist(0.04)  # |d_s| ~ 0.019 > 1.5 d_min
    assert single(run(beyond, params, previous=(as_type2,))).kind == TYPE1
    # Type 1 -> Type 2 only below 0.5 d_min.
    low = wrist(0.015)  # |d_s| ~ 0.007
    as_type1 = dataclasses.replace(single(run(low, params)), kind=TYPE1)
    assert abs(as_type1.d_s) > 0.005
    assert single(run(low, params, previous=(as_type1,))).kind == TYPE1
    lower = wrist(0.006)  # |d_s| ~ 0.003
    assert single(run(lower, params, previous=(as_type1,))).kind == TYPE2
    # Without the band the literal verdict is taken.
    no_band = dataclasses.replace(params, type_hysteresis=0.0)
    assert single(run(in_band, no_band, previous=(as_type2,))).kind == TYPE1


def test_classify_quantities_matches_classify_and_skips_the_hessian_when_regular():
    from singularity_osc.core.classification import classify_quantities

    regular = quantities("panda", Q_READY)
    c = classify_quantities(regular, PANDA)
    assert not c.directions and not c.singular_mask.any()
    assert "H" not in vars(regular)  # the lazy Hessian was never computed
    singular = quantities("puma560", PUMA_POSES["elbow_wrist_double"])
    a, b = classify_quantities(singular, PUMA), run(singular)
    assert kinds(a) == kinds(b)
    for d, e in zip(a.directions, b.directions, strict=True):
        np.testing.assert_allclose(d.v, e.v, atol=1e-12)
        assert d.d_s == pytest.approx(e.d_s, abs=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_a_non_zero_degenerate_cluster_is_classified_independently_of_its_basis(seed):
    """Two close non-zero singular values (0.048, 0.031) classified as one
    cluster: the same verdicts for every rotation of the cluster's basis.
    With the literal paired form of eq. (8), d(x) = sum_j x_j x^T A_j x is an
    odd cubic with a zero on every great circle, and whether the Type 2
    search found it depended on the basis: this posture is from a PUMA
    campaign (seed 0, trial 230, tick 833) where SVD sign flips changed the
    verdict between "1, 1" and "1, 2".

    The gap (0.017, 0.0088 sigma_1) is now between the narrow (0.005) and
    the wide (0.01) degeneracy gap: a cluster of the wide-gap classification
    (``PUMA_WIDE_GAP``), two simple values in the narrow one. Both
    eigenvalues of Lambda^-1 (0.0006, 0.0016) are below the PUMA's 0.005."""
    q = [-1.564443, 1.554153, -1.341219, -0.484171, -1.301829, -1.333983]
    rq = quantities("puma560", q)
    assert expected_count(rq, PUMA.lambda_min) == 2
    assert not any(d.degenerate for d in run(rq).directions)
    base = run(rq, PUMA_WIDE_GAP)
    cluster = [i for i in range(6) if base.singular_mask[i]]
    assert len(cluster) == 2 and rq.sigma[cluster[-1]] > 0.01
    assert all(d.degenerate for d in base.directions)
    rng = np.random.default_rng(seed)
    R = random_orthogonal(2, rng)
    U, V = rq.U.copy(), rq.V.copy()
    # The spans do not change, so neither may the verdict.
    U[:, cluster] = U[:, cluster] @ R
    V[:, cluster] = V[:, cluster] @ R
    rotated = run(rq, PUMA_WIDE_GAP, U=U, V=V)
    assert sorted(d.kind for d in rotated.directions) == sorted(
        d.kind for d in base.directions
    )


@pytest.mark.parametrize("signs", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_a_two_direction_cluster_verdict_does_not_depend_on_its_signs(signs):
    """sigma_5 = 0.040 and sigma_6 = 0.024 form one cluster whose d has two
    local minima on the circle, the global one Type 2 (d = 0.0008). A local
    search from the eq. (11) start found it or not depending on the signs of
    the (u, v) pairs (the chart flips with them): PUMA campaign seed 0,
    trial 817, tick 150. The closed-form circle optimum finds it always.

    As above, a cluster of the wide-gap classification (gap 0.0096 sigma_1);
    eigenvalues 0.0005 and 0.0046, both below the PUMA's 0.005."""
    q = [2.378497, 2.409623, -3.065643, 2.110694, -0.098436, -4.184951]
    rq = quantities("puma560", q)
    assert expected_count(rq, PUMA.lambda_min) == 2
    S = np.diag([1.0, 1.0, 1.0, 1.0, *signs])
    c = run(rq, PUMA_WIDE_GAP, U=rq.U @ S, V=rq.V @ S)
    cluster = [i for i in range(6) if c.singular_mask[i]]
    assert cluster == [4, 5]
    assert (
        rq.sigma[5] > 0.02
        and PUMA.degeneracy_gap * rq.sigma[0]
        < rq.sigma[4] - rq.sigma[5]
        < PUMA_WIDE_GAP.degeneracy_gap * rq.sigma[0]
    )
    assert sorted(d.kind for d in c.directions) == [TYPE1, TYPE2]
    (t2,) = [d for d in c.directions if d.kind == TYPE2]
    assert t2.degenerate


# --- a cluster's eigenvalues: soft ranks by inverse inertia --------------------


def test_soft_ranks_are_the_ranks_where_the_values_are_a_band_apart():
    x = np.array([0.3, 0.1, 0.5, 0.2])
    assert soft_ranks(x, 0.1).tolist() == [2.0, 0.0, 3.0, 1.0]
    # Permuting the values permutes their ranks.
    order = np.array([2, 0, 3, 1])
    assert soft_ranks(x[order], 0.1).tolist() == [3.0, 2.0, 1.0, 0.0]
    # Equal values share their two ranks.
    assert soft_ranks([0.2, 0.2, 0.9], 0.1).tolist() == [0.5, 0.5, 2.0]


def test_soft_ranks_move_continuously_as_two_values_cross():
    band = 0.01
    sweep = np.linspace(-0.03, 0.03, 6001)
    ranks = np.array([soft_ranks([0.1 + dx, 0.1, 0.5], band) for dx in sweep])
    # Lipschitz: a step dx moves each rank by at most dx / band.
    assert np.abs(np.diff(ranks, axis=0)).max() <= (sweep[1] - sweep[0]) / band + 1e-12
    assert np.allclose(ranks.sum(axis=1), 3.0)  # 0 + 1 + 2, always
    assert ranks[0, :2].tolist() == [0.0, 1.0] and ranks[-1, :2].tolist() == [1.0, 0.0]


def _found(u):
    return _Found(TYPE1, np.asarray(u, dtype=float), np.zeros(7), True, False)


def test_a_clusters_eigenvalues_follow_the_inverse_inertia_continuously():
    # Two unit directions in the (x, y) plane turning through each other's
    # inverse inertia (Lambda^-1 = diag(1, 2, ...) x 0.01): their eigenvalues
    # swap, continuously, and outside the band each has its rank's.
    Lambda_inv = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 0.01
    eigs = [0.002, 0.006]
    band = 0.001
    lams = []
    for a in np.linspace(0.0, np.pi / 2, 2001):
        f = [
            _found([np.cos(a), np.sin(a), 0, 0, 0, 0]),
            _found([-np.sin(a), np.cos(a), 0, 0, 0, 0]),
        ]
        match_cluster_eigenvalues(f, eigs, Lambda_inv, band)
        lams.append([f[0].eig, f[1].eig])
    lams = np.array(lams)
    assert lams[0].tolist() == [0.002, 0.006]  # f0 along x: less inertia
    assert lams[-1].tolist() == [0.006, 0.002]
    assert np.allclose(lams.sum(axis=1), 0.008)
    # d(u^T Lambda^-1 u) / da is at most 0.01 here, so a step of the angle
    # moves a rank by at most 0.01 da / band and a lambda by that x 0.004.
    da = np.pi / 2 / 2000
    assert np.abs(np.diff(lams, axis=0)).max() <= 0.01 * da / band * 0.004 + 1e-15


def test_a_lone_direction_and_extra_zero_cluster_directions_get_their_eigenvalues():
    Lambda_inv = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 0.01
    lone = [_found([0, 1, 0, 0, 0, 0])]
    match_cluster_eigenvalues(lone, [0.004], Lambda_inv, 0.001)
    assert lone[0].eig == 0.004
    # Three directions for two eigenvalues (a zero cluster with a kernel
    # direction): the extra rank takes the largest eigenvalue.
    three = [_found(np.eye(6)[k]) for k in (2, 0, 1)]
    match_cluster_eigenvalues(three, [0.005, 0.001], Lambda_inv, 0.001)
    assert [f.eig for f in three] == [0.005, 0.001, 0.005]
