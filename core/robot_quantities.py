"""Every configuration-dependent quantity the controller needs, computed once.

``compute_robot_quantities`` evaluates them from a plant context in one pass;
``RobotQuantities`` carries them to the classifier, the strategies and the
torque law, none of which recomputes any of them.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame
from pydrake.systems.framework import Context
from scipy.linalg import lapack

from singularity_osc.core import kinematics
from singularity_osc.core.compiled import MATRIX, jit
from singularity_osc.core.hessian import kinematic_hessian
from singularity_osc.core.inertia import inverse_task_inertia, lambda_per_direction


@dataclasses.dataclass(eq=False)
class RobotQuantities:
    """Configuration-dependent quantities at one control tick (read-only).

    Task vectors and Jacobian rows are ``[v; w]`` in world
    (``core.conventions``); n is the number of joints.

    The fields that need the plant are evaluated when the object is made.
    Those that follow from them by array algebra alone (``H``, the SVD,
    ``Lambda_inv``, ``lambda_dir``) are evaluated on first use and then kept:
    a controller that never reads them (the ``plain`` baseline never reads
    the Hessian) does not pay for them, and none is ever computed twice.

    Attributes:
        q, v: joint positions [rad] and velocities [rad/s] (n).
        X_WT: pose of the task frame in world.
        V_WT: task-frame velocity ``J v`` (6).
        J: geometric task Jacobian (6 x n).
        Jdot_v: ``Jdot v`` (6).
        A: joint-space mass matrix (n x n).
        A_cholesky: lower Cholesky factor L of A (A = L L^T).
        A_inv: ``A^-1`` (n x n), from the Cholesky factor (symmetric).
        g: gravity torque of eq. (2) (n), the torque that holds the robot.
        b: Coriolis and centrifugal torque ``C(q, v) v`` (n).
        H: kinematic Hessian ``H[a, j, k] = dJ[a, j]/dq[k]`` (6 x n x n).
        U, sigma, V: SVD ``J = U diag(sigma) V[:, :6]^T``; U is 6 x 6, sigma
            (6) decreasing, V is n x n (for n > 6 its last columns span the
            null space of J).
        Lambda_inv: inverse task inertia ``J A^-1 J^T`` (6 x 6).
        lambda_dir: ``lambda_i = sigma_i^2 v_i^T A^-1 v_i`` (6), the inverse
            inertia along ``u_i`` (a Rayleigh quotient of ``Lambda^-1``: a
            diagnostic, never below the smallest eigenvalue).
        eigenvalues: the eigenvalues of ``Lambda^-1`` (6), ascending,
            clipped at 0: what the neighbourhood test compares with
            ``lambda_min`` (paper section 2.1).
    """

    q: np.ndarray
    v: np.ndarray
    X_WT: RigidTransform
    V_WT: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    A: np.ndarray
    A_cholesky: np.ndarray
    A_inv: np.ndarray
    g: np.ndarray
    b: np.ndarray

    @property
    def num_joints(self) -> int:
        return len(self.q)

    @functools.cached_property
    def H(self) -> np.ndarray:
        return kinematic_hessian(self.J)

    @functools.cached_property
    def _svd(self):
        return singular_value_decomposition(self.J)

    @property
    def U(self) -> np.ndarray:
        return self._svd[0]

    @property
    def sigma(self) -> np.ndarray:
        return self._svd[1]

    @property
    def V(self) -> np.ndarray:
        return self._svd[2]

    @functools.cached_property
    def Lambda_inv(self) -> np.ndarray:
        return inverse_task_inertia(self.J, self.A_inv)

    @functools.cached_property
    def lambda_dir(self) -> np.ndarray:
        return lambda_per_direction(self.sigma, self.V, self.A_inv)

    @functools.cached_property
    def eigenvalues(self) -> np.ndarray:
        return np.maximum(np.linalg.eigvalsh(self.Lambda_inv), 0.0)


@jit((MATRIX,))
def _cholesky_and_inverse(A):
    """L (lower, A = L L^T, from A's lower triangle) and A^-1 (from L^-1,
    exactly symmetric); info > 0: the leading minor of that order is not
    positive definite (L and A^-1 then hold nothing)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:  # also NaN
            return L, np.zeros((n, n)), j + 1
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    W = np.zeros((n, n))  # L^-1, lower
    for j in range(n):
        W[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * W[k, j]
            W[i, j] = t / L[i, i]
    A_inv = np.empty((n, n))  # L^-T L^-1
    for i in range(n):
        for j in range(i, n):
            t = 0.0
            for k in range(j, n):
                t += W[k, i] * W[k, j]
            A_inv[i, j] = t
            A_inv[j, i] = t
    return L, A_inv, 0


def cholesky_and_inverse(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factor L of A (A = L L^T, from A's lower triangle) and
    A^-1, compiled (``core.compiled``).

    Not LAPACK's potrf/potri through scipy: scipy's OpenBLAS runs potri
    multi-threaded even at n = 7, and on a loaded machine its threads'
    hand-offs cost up to a millisecond per call (``bench`` and the notes of
    issue 10); the loops here run in the calling thread.

    Raises:
        ValueError: A is not symmetric positive definite.
    """
    L, A_inv, info = _cholesky_and_inverse(np.ascontiguousarray(A, dtype=float))
    if info != 0:
        raise ValueError(
            f"the mass matrix is not positive definite (leading minor {info})"
        )
    return L, A_inv


def singular_value_decomposition(J: np.ndarray):
    """``U, sigma, V`` with ``J = U diag(sigma) V[:, :6]^T``, V square.

    LAPACK gesdd directly (half the cost of ``np.linalg.svd`` on 6 x 7);
    falls back to numpy's driver if gesdd does not converge.
    """
    U, sigma, Vt, info = lapack.dgesdd(J, compute_uv=1, full_matrices=1)
    if info != 0:
        U, sigma, Vt = np.linalg.svd(J)
    return U, sigma, Vt.T


def compute_robot_quantities(
    plant: MultibodyPlant,
    context: Context,
    frame: Frame,
    state: np.ndarray | None = None,
) -> RobotQuantities:
    """Evaluates every field of ``RobotQuantities`` at the state in ``context``.

    Args:
        plant: the robot's plant (every velocity belongs to the robot).
        context: a context of ``plant`` with positions and velocities set.
        frame: the task frame.
        state: ``[q; v]`` already set in ``context``, if the caller has it
            (saves reading it back).
    """
    if state is None:
        q, v = plant.GetPositions(context), plant.GetVelocities(context)
    else:
        n = plant.num_positions()
        q, v = state[:n], state[n:]
    J = kinematics.task_jacobian(plant, context, frame)
    A = kinematics.mass_matrix(plant, context)
    L, A_inv = cholesky_and_inverse(A)
    return RobotQuantities(
        q=q,
        v=v,
        X_WT=kinematics.task_pose(plant, context, frame),
        V_WT=J @ v,
        J=J,
        Jdot_v=kinematics.task_bias_acceleration(plant, context, frame),
        A=A,
        A_cholesky=L,
        A_inv=A_inv,
        g=kinematics.gravity_torque(plant, context),
        b=kinematics.coriolis_torque(plant, context),
    )
