"""The inverse task inertia and its per-direction values.

``Lambda^-1 = J A^-1 J^T`` (eq. 4). With ``J = U diag(sigma) V^T`` and
``J^T u_i = sigma_i v_i``, the inverse inertia along the left singular vector
``u_i`` is

    lambda_i = u_i^T Lambda^-1 u_i = sigma_i^2 v_i^T A^-1 v_i,

which ties the paper's neighbourhood test (eigenvalues of ``Lambda^-1``) to
its SVD split: it equals an eigenvalue when ``u_i`` is an eigenvector, and it
goes to zero exactly as ``sigma_i`` does (reading notes, section 1).
"""

from __future__ import annotations

import numpy as np


def inverse_task_inertia(J: np.ndarray, A_inv: np.ndarray) -> np.ndarray:
    """``Lambda^-1 = J A^-1 J^T`` (6 x 6, symmetric)."""
    L = J @ A_inv @ J.T
    return 0.5 * (L + L.T)


def lambda_per_direction(
    sigma: np.ndarray, V: np.ndarray, A_inv: np.ndarray
) -> np.ndarray:
    """``lambda_i = sigma_i^2 v_i^T A^-1 v_i`` for each of the ``len(sigma)``
    singular directions (V's columns are the right singular vectors)."""
    Vm = V[:, : len(sigma)]
    return sigma**2 * np.einsum("ji,ji->i", Vm, A_inv @ Vm)
