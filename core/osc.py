"""Operational space control laws as joint accelerations: the paper's (eq. 14,
blended at its borders) and the two baselines (the J-PARSE peer is
``core.jparse_law``).

Every law returns a desired joint acceleration ``qdd`` and the dynamically
consistent null-space projector ``N`` of everything it controls (acceleration
form: a lower-priority acceleration ``qdd_2`` enters as ``N qdd_2``), so that
the constraint layer (``core.constraints``) can act on ``qdd`` before the
torque ``Gamma = A qdd + b + g`` (eq. 2) is formed. Every law compensates
``Jdot v``: the closed loop in the controlled directions is ``xdd = F*``
(unit-mass command), ``a = F* - Jdot v`` below.

``qdd = A^-1 J^T Lambda a`` is the acceleration form of the full-task torque
``J^T Lambda a`` (plus ``b + g``); in the neighbourhood the paper's torque
``J_ns^T F_ns + J_sjs^T Lambda_sjs gamma`` (eq. 14) is, in the same form,
``Jbar_ns U_ns^T a + Jbar_sjs gamma`` with the dynamically consistent
inverses ``Jbar = A^-1 J^T Lambda``.
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses
import math

import numpy as np

from singularity_osc.core.robot_quantities import RobotQuantities
from singularity_osc.core.task_split import TaskSplit
from singularity_osc.core.validation import require_positive_fields

# The controller variants: the paper's, the two baselines built from the same
# parts, and J-PARSE as a peer (``core.jparse_law``).
VARIANTS = ("paper", "plain", "damped", "jparse")


@dataclasses.dataclass
class OscParams:
    """Parameters of the torque law.

    Attributes:
        posture_kp: [1/s^2] joint posture stiffness (unit mass).
        posture_kv: [1/s] joint posture damping: it damps the self-motion in
            the null space of the task.
        posture_v_max: [rad/s] the speed at which the posture task may drive
            the joints toward ``q_nominal`` (``posture_acceleration``): the
            plain PD drove self-motions at up to 5 rad/s from a posture far
            from the nominal one.
        posture_ramp: [rad/s^2] ``posture_v_max`` is reached from 0 at this
            rate after the controller starts, so that a start far from the
            nominal posture does not step the torque (measured: 1.25 N m in
            the first tick with the plain PD).
        damped_lambda_min: ``damped`` variant only: the floor on the
            eigenvalues of ``Lambda^-1`` (same units as the classifier's
            ``lambda_min``; the robot's default is a fifth of its
            ``lambda_min``, ``diagrams.controller.default_controller_params``).
    """

    posture_kp: float = 25.0
    posture_kv: float = 10.0
    posture_v_max: float = 0.5
    posture_ramp: float = 1.0
    damped_lambda_min: float = 0.01

    def __post_init__(self):
        require_positive_fields(self)


def _inv(M: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.inv(M)
    except np.linalg.LinAlgError:  # exactly singular: what plain OSC meets
        return np.linalg.pinv(M)


def plain_inertia(rq: RobotQuantities) -> np.ndarray:
    """``Lambda = (J A^-1 J^T)^-1``: the paper's controller without strategy."""
    return _inv(rq.Lambda_inv)


def damped_inertia(rq: RobotQuantities, lambda_floor: float) -> np.ndarray:
    """Eigenvalue-clamped task inertia: ``Lambda^-1 = Q diag(mu) Q^T`` is
    inverted as ``Q diag(1 / max(mu, lambda_floor)) Q^T``.

    The usual remedy: the inertia, hence the force, stays bounded along the
    directions the robot is losing, at the price of a task that is no longer
    decoupled there."""
    mu, Q = np.linalg.eigh(rq.Lambda_inv)
    return (Q / np.maximum(mu, lambda_floor)) @ Q.T


def baseline_acceleration(
    rq: RobotQuantities, a: np.ndarray, Lambda: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``qdd = A^-1 J^T Lambda a`` and ``N = I - Jbar J`` (``Jbar = A^-1 J^T
    Lambda``): the full-task OSC of the ``plain`` and ``damped`` variants."""
    Jbar = rq.A_inv @ rq.J.T @ Lambda
    return Jbar @ a, np.eye(rq.num_joints) - Jbar @ rq.J


def full_task_acceleration(
    rq: RobotQuantities, a: np.ndarray, sigma_floor: float = 1e-9
) -> np.ndarray:
    """The full-task law's joint acceleration ``A^-1 J^T Lambda a`` computed
    from the SVD (no ``Lambda`` formed): the A-minimum-norm solution of
    ``J qdd = a``, ``p = V_6 Sigma^-1 U^T a`` plus the null-space part
    ``-Z (Z^T A Z)^-1 Z^T A p`` (Z = V's last n - 6 columns). Singular values
    are floored at ``sigma_floor * sigma_1``; the paper's law weighs the
    result by ``1 - w``, which is 0 wherever that matters."""
    sigma = np.maximum(rq.sigma, sigma_floor * max(float(rq.sigma[0]), 1e-300))
    V6 = rq.V[:, : len(sigma)]
    p = V6 @ ((rq.U.T @ a) / sigma)
    Z = rq.V[:, len(sigma) :]
    if Z.shape[1]:
        AZ = rq.A @ Z
        p = p - Z @ np.linalg.solve(Z.T @ AZ, AZ.T @ p)
    return p


def blended_paper_acceleration(
    rq: RobotQuantities,
    split: TaskSplit,
    a: np.ndarray,
    gamma: np.ndarray,
    weights: np.ndarray,
    order: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (14) with a blended desired value per singular joint-space row.

    The hierarchy is ``J_ns qdd = U_ns^T a`` (the non-singular task, eq. 6)
    followed by one row per singular direction i, ``R_i = v_i^T N_prev``
    (eq. 12) with the desired value

        ``d_i = w_i gamma_i + (1 - w_i) f_i``,

    ``gamma_i`` the strategy's unit-mass value (eq. 13), ``f_i = R_i
    qdd_full`` what the full-task law would give in that row
    (``full_task_acceleration``), ``w_i`` the
    direction's strategy weight (``core.strategy_weights``). For an SVD pair
    ``u_i^T J = sigma_i v_i^T``, so the full law's row along ``u_i`` and
    ``v_i^T N`` span the same row space: with every ``w_i = 0`` this is
    exactly the full-task OSC (acceleration and null-space projector alike: a
    dynamically consistent projector depends only on the row space and A),
    with ``w_i = 1`` it is eq. (14). For the directions of a degenerate
    cluster (``core.degenerate``) V_s spans the cluster's joint directions,
    so the same holds for the cluster as a whole.

    The rows are a strict hierarchy in ``order`` (indices into gamma /
    weights; the caller orders by decreasing singular value): each row is in
    the null space of the non-singular task and of the rows before it. The
    first row is then the direction that leaves the singular set next, and
    at w = 0 it merges into the non-singular task exactly while the others
    stay. At one level (eq. 14 as written, ``v_i^T N_ns``) it does not: the
    other rows change meaning when the non-singular task gains a row
    (measured: 15.9 N m in one tick on puma_multi). With one singular
    direction both are eq. (14).

    Returns:
        (qdd, N, d): joint acceleration, null-space projector of the whole
        hierarchy, and the rows' desired values (in the caller's order).
    """
    qdd = split.Jbar_ns @ (split.U_ns.T @ a)
    N = split.N_ns
    m = split.V_s.shape[1]
    if m == 0:
        return qdd, N, np.zeros(0)
    gamma = np.asarray(gamma, dtype=float)
    weights = np.asarray(weights, dtype=float)
    qdd_full = None
    if np.any(weights < 1.0):
        qdd_full = full_task_acceleration(rq, a)
    d = np.zeros(m)
    scale = max(1.0, float(np.abs(rq.A_inv).max()))
    for i in order:
        R = split.V_s[:, i] @ N
        AR = rq.A_inv @ R
        s = float(R @ AR)
        d[i] = gamma[i]
        if weights[i] < 1.0:
            d[i] = weights[i] * gamma[i] + (1.0 - weights[i]) * float(R @ qdd_full)
        if s <= 1e-14 * scale:
            continue  # dependent on the rows above: nothing left to control
        Jbar = AR / s
        qdd = qdd + Jbar * d[i]
        N = N - np.outer(Jbar, R)
    return qdd, N, d


def posture_acceleration(
    q: np.ndarray,
    qd: np.ndarray,
    q_nominal: np.ndarray,
    kp: float,
    kv: float,
    v_max: float,
) -> np.ndarray:
    """The joint posture command, velocity-saturated (Khatib 1987 in joint
    space): ``qd_d = (kp / kv) (q_nominal - q)``, ``nu = min(1, v_max /
    |qd_d|)``, ``qdd = -kv (qd - nu qd_d)``; equal to the PD law
    ``kp (q_nominal - q) - kv qd`` while ``|qd_d| <= v_max``. It damps the
    self-motion (kv) and bounds the speed at which the posture task drives
    it, however far the posture is from its target (reading notes section
    6: it runs in the null space of every task above it).
    """
    qd_d = (kp / kv) * (q_nominal - q)
    speed = math.sqrt(float(qd_d @ qd_d))
    nu = 1.0 if speed <= v_max else v_max / speed
    return -kv * (qd - nu * qd_d)


def ramped_speed(previous: float, target: float, rate: float, dt: float) -> float:
    """``min(target, previous + rate dt)``: a speed limit ramped up from 0."""
    return min(target, previous + rate * dt)
