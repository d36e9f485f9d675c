"""The kinematic core against independent oracles: finite differences of
Drake's own Jacobian, Drake's own dynamics calls, and closed-form identities."""

import numpy as np
import pytest
from pydrake.multibody.tree import MultibodyForces
from robot_cases import ROBOTS, plant_and_context, random_configurations

from singularity_osc.core import kinematics
from singularity_osc.core.hessian import kinematic_hessian, second_order_displacement
from singularity_osc.core.inertia import inverse_task_inertia, lambda_per_direction
from singularity_osc.core.robot_quantities import compute_robot_quantities


def jacobian_at(plant, context, frame, q):
    plant.SetPositions(context, q)
    return kinematics.task_jacobian(plant, context, frame)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("tool", [None, (0.05, -0.02, 0.1)])
def test_hessian_matches_central_differences_of_drake_jacobian(robot, tool):
    plant, info, context = plant_and_context(robot, tool_offset=tool)
    frame = info.task_frame
    h = 1e-5
    for q in random_configurations(info, 10, seed=1):
        H = kinematic_hessian(jacobian_at(plant, context, frame, q))
        H_fd = np.empty_like(H)
        for k in range(info.num_joints):
            dq = np.zeros(info.num_joints)
            dq[k] = h
            H_fd[:, :, k] = (
                jacobian_at(plant, context, frame, q + dq)
                - jacobian_at(plant, context, frame, q - dq)
            ) / (2 * h)
        assert np.max(np.abs(H - H_fd)) <= 1e-6 * np.max(np.abs(H_fd))


@pytest.mark.parametrize("robot", ROBOTS)
def test_jacobian_rows_are_translation_then_rotation(robot):
    plant, info, context = plant_and_context(robot)
    q = random_configurations(info, 1, seed=2)[0]
    J = jacobian_at(plant, context, info.task_frame, q)
    # The first joint turns about the base z axis: no angular x, y part, and
    # the translational part is z x p.
    p = info.task_frame.CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(J[3:, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(J[:3, 0], np.cross([0, 0, 1], p), atol=1e-12)
    # Position finite difference along a random direction.
    dq = np.random.default_rng(3).standard_normal(info.num_joints) * 1e-6
    plant.SetPositions(context, q + dq)
    p2 = info.task_frame.CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(p2 - p, J[:3] @ dq, atol=1e-10)


@pytest.mark.parametrize("robot", ROBOTS)
def test_jdot_v_matches_hessian_and_drake_bias_acceleration(robot):
    plant, info, context = plant_and_context(robot)
    rng = np.random.default_rng(4)
    frame = info.task_frame
    for q in random_configurations(info, 5, seed=5):
        v = rng.standard_normal(info.num_joints)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        Jdot_v = kinematics.task_bias_acceleration(plant, context, frame)
        h = 1e-6
        J_fd = (
            jacobian_at(plant, context, frame, q + h * v)
            - jacobian_at(plant, context, frame, q - h * v)
        ) / (2 * h)
        np.testing.assert_allclose(Jdot_v, J_fd @ v, atol=1e-7 * np.abs(Jdot_v).max())
        H = kinematic_hessian(jacobian_at(plant, context, frame, q))
        np.testing.assert_allclose(Jdot_v, np.einsum("ajk,j,k->a", H, v, v), atol=1e-9)


@pytest.mark.parametrize("robot", ROBOTS)
def test_dynamics_signs_and_inertia_identities(robot):
    plant, info, context = plant_and_context(robot)
    rng = np.random.default_rng(6)
    for q in random_configurations(info, 5, seed=7):
        v = rng.standard_normal(info.num_joints)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        rq = compute_robot_quantities(plant, context, info.task_frame)
        # A is symmetric positive definite, and the factorisation reproduces it.
        np.testing.assert_allclose(rq.A, rq.A.T, atol=1e-12)
        assert np.linalg.eigvalsh(rq.A).min() > 0
        np.testing.assert_allclose(rq.A_cholesky @ rq.A_cholesky.T, rq.A, atol=1e-12)
        np.testing.assert_allclose(rq.A_inv @ rq.A, np.eye(info.num_joints), atol=1e-9)
        # Eq. (2): A qdd + b + g = Gamma, checked against Drake's inverse dynamics.
        vdot = rng.standard_normal(info.num_joints)
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(context, forces)
        tau_id = plant.CalcInverseDynamics(context, vdot, forces)
        np.testing.assert_allclose(rq.A @ vdot + rq.b + rq.g, tau_id, atol=1e-9)
        # The neighbourhood test's eigenvalues of Lambda^-1 (ascending,
        # clipped at 0), against eigvalsh of J A^-1 J^T from J and A alone.
        eig = np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))
        np.testing.assert_allclose(
            rq.eigenvalues, np.maximum(eig, 0), rtol=1e-9, atol=1e-14
        )
        assert np.all(np.diff(rq.eigenvalues) >= 0) and rq.eigenvalues.min() >= 0
        # Never above the Rayleigh quotients lambda_dir (a diagnostic now).
        assert rq.eigenvalues[0] <= rq.lambda_dir.min() * (1 + 1e-9)
        # lambda_i = u_i^T Lambda^-1 u_i (reading notes, section 1).
        u_form = np.einsum("ai,ab,bi->i", rq.U, rq.Lambda_inv, rq.U)
        np.testing.assert_allclose(rq.lambda_dir, u_form, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(
            rq.Lambda_inv, rq.J @ np.linalg.solve(rq.A, rq.J.T), rtol=1e-9
        )
        # The SVD reconstructs J, and V is orthonormal.
        np.testing.assert_allclose(
            rq.U @ np.diag(rq.sigma) @ rq.V[:, :6].T, rq.J, atol=1e-12
        )
        np.testing.assert_allclose(rq.V.T @ rq.V, np.eye(info.num_joints), atol=1e-12)


def test_inertia_functions_on_arrays():
    rng = np.random.default_rng(8)
    J = rng.standard_normal((6, 7))
    M = rng.standard_normal((7, 7))
    A = M @ M.T + np.eye(7)
    A_inv = np.linalg.inv(A)
    U, s, Vt = np.linalg.svd(J)
    L = inverse_task_inertia(J, A_inv)
    lam = lambda_per_direction(s, Vt.T, A_inv)
    np.testing.assert_allclose(lam, np.diag(U.T @ L @ U), rtol=1e-10)
    # Sign flips of singular vector pairs leave lambda_i unchanged.
    flips = np.array([1, -1, 1, -1, -1, 1, -1])
    np.testing.assert_allclose(
        lambda_per_direction(s, Vt.T * flips, A_inv), lam, rtol=1e-12
    )


def test_second_order_displacement_is_the_taylor_term():
    plant, info, context = plant_and_context("puma560")
    q = random_configurations(info, 1, seed=9)[0]
    v = np.random.default_rng(10).standard_normal(6)
    v /= np.linalg.norm(v)
    frame = info.task_frame
    H = kinematic_hessian(jacobian_at(plant, context, frame, q))
    e = 1e-4

    def p(qq):
        plant.SetPositions(context, qq)
        return frame.CalcPoseInWorld(context).translation()

    second = (p(q + e * v) - 2 * p(q) + p(q - e * v)) / e**2
    np.testing.assert_allclose(second, second_order_displacement(H, v)[:3], atol=1e-5)


def test_hessian_rejects_wrong_shape():
    with pytest.raises(ValueError, match="6 x n"):
        kinematic_hessian(np.zeros((3, 7)))
