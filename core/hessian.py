"""Closed-form kinematic Hessian of a serial chain of revolute joints.

For revolute joint j with unit axis ``z_j`` through point ``p_j`` (world), the
geometric Jacobian column of the task point ``p`` is
``J[:, j] = [z_j x (p - p_j); z_j]``. Differentiating (Haviland and Corke,
"Manipulator Differential Kinematics", part II):

    d Jv_j / d q_k = z_k x Jv_j      for k <= j,   z_j x Jv_k   for k > j
    d Jw_j / d q_k = z_k x z_j       for k <  j,   0            for k >= j

so the translational part is symmetric in (j, k), ``Hv[:, j, k] =
z_min(j,k) x Jv_max(j,k)``, and everything comes from the columns of J itself:
no extra plant query is needed.
"""

from __future__ import annotations

import functools

import numpy as np

# Levi-Civita symbol arranged so that (_EPS @ z).reshape(3, 3) is skew(z):
# (z x w)_a = eps[a, b, c] z_b w_c.
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0
_SKEW = _EPS.transpose(0, 2, 1).reshape(9, 3)  # rows (a, c), columns b


@functools.lru_cache(maxsize=8)
def _pair_indices(n: int):
    j, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.minimum(j, k), np.maximum(j, k), k, j + n, (k < j).astype(float)


def kinematic_hessian(J: np.ndarray) -> np.ndarray:
    """The Hessian ``H[a, j, k] = d J[a, j] / d q[k]`` (6 x n x n).

    Args:
        J: geometric task Jacobian (6 x n, rows ``[v; w]`` in world) of a
            serial chain of revolute joints whose columns are ordered from the
            base to the tip.

    The translational block is symmetric in its last two indices; only the
    symmetric part of ``H[a]`` enters ``v^T H v`` (eq. 7).
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != 6:
        raise ValueError(f"kinematic_hessian: J must be 6 x n, got shape {J.shape}")
    n = J.shape[1]
    imin, imax, kk, jj_n, strictly_lower = _pair_indices(n)
    # skew(z_k) for every joint, stacked: rows (a, k), columns c.
    Zx = (_SKEW @ J[3:]).reshape(3, 3, n).transpose(0, 2, 1).reshape(3 * n, 3)
    # X[a, k, m] = (z_k x B_m)_a with B = [Jv | Z] (3 x 2n).
    B = J.reshape(2, 3, n).transpose(1, 0, 2).reshape(3, 2 * n)
    X = (Zx @ B).reshape(3, n, 2 * n)
    H = np.empty((6, n, n))
    H[:3] = X[:, imin, imax]
    H[3:] = X[:, kk, jj_n] * strictly_lower
    return H


def second_order_displacement(H: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v^T H v`` (6-vector): twice the second-order task displacement for a
    joint displacement along ``v`` (the bracket of eq. 7)."""
    return np.einsum("ajk,j,k->a", H, v, v)
