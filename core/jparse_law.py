"""J-PARSE (Guptasarma, Strong, Zhen, Kennedy, arXiv 2505.00306) as a peer
torque law: the ``jparse`` variant's joint acceleration.

The singularity-robust inverse is the authors' published package
(``jparse_robotics.JParseCore``, PyPI ``jparse-robotics``, MIT), not a
re-implementation. From the SVD ``J = sum_i sigma_i u_i v_i^T`` it treats the
directions with ``sigma_i <= gamma sigma_max`` as singular and returns

    ``J_P = J_s^+ (U_ns U_ns^T + U_s diag(sigma_i / (gamma sigma_max)) U_s^T K)``

with ``J_s`` the safety Jacobian (singular values clamped up to ``gamma
sigma_max``), ``K`` the singular-direction gain (``diag(k_p x3, k_w x3)``)
and the null-space projector ``N = I - J_s^+ J_s`` (zero for a six-joint
arm). In task space ``J J_P = U_ns U_ns^T + U_s diag(r_i^2) U_s^T K``, ``r_i
= sigma_i / (gamma sigma_max)``: the command passes unchanged along the
non-singular directions and is scaled down by ``r_i^2`` (to 0 at the
singularity) along the singular ones; with ``K = 1`` the joint
acceleration is bounded, ``|J_P| <= 1 / (gamma sigma_max)``.

The law, and how it is fitted to this library's loop
-----------------------------------------------------

The authors' torque-level example (their repository's Panda torque script,
which its README flags "Simulated Torque Control (under development - future
work)"; the paper itself presents J-PARSE as first-order, velocity-level
inverse kinematics) is

    ``qdd = J_Pk [Kp e] + J_Pd [-Kd V] + N qdd_posture``,  ``tau = M qdd``,

with ``J_Pk`` the J-PARSE inverse with singular gain ``Kp`` and ``J_Pd``
with ``Kd``; ``Kp = 3`` (their launch file's ``phi_gain``), ``Kd = Kp / 1.5``
(translation) and ``Kp / 2.5`` (rotation), the position error clipped to
0.05 m, ``gamma = 0.2``, no gravity, Coriolis or ``Jdot v`` compensation
(Gazebo compensates gravity), 50 Hz. Here, so that ``jparse`` differs from
the other variants only in the singularity handling (as ``plain`` and
``damped`` do), it is

    ``qdd = J_P (F* - Jdot v) + N qdd_posture``,  ``tau = A qdd + b + g``,

- **the same task command F\\*** as every variant (``TaskCommand``'s normal
  law, ``core.task_control.normal_task_command``: ``A_d + kv (V_d + nu
  (kp / kv) e - V)``, kp = 100, kv = 20, the error term's speed saturated at
  0.2 m/s and 0.5 rad/s, with the goal's velocity and acceleration fed
  forward): its stiffness part ``A_d + kv (V_d + nu (kp/kv) e)`` is the
  authors' ``Kp e`` (their 5 cm clip bounds the same thing as our catch-up
  speed) and its damping part ``-kv V`` their ``-Kd V``. The authors' gains
  (Kp = 3: a 0.6 s time constant and a 0.15 m/s^2 cap) are not used: with
  them the comparison would measure softer gains, not the inverse;
- **singular-direction gain K = 1** (``JParseParams``'s defaults): the
  authors pass their task gains into ``K`` (``K = Kp`` for ``J_Pk``, ``K =
  Kd`` for ``J_Pd``, "from stability analysis" in their script), but F*
  already carries our gains, and with ``K != 1`` the law is discontinuous at
  ``sigma_i = gamma sigma_max`` (the singular direction's response jumps
  from ``K`` to 1 as it leaves the singular set: a torque step at every
  crossing), while ``K = 1`` is continuous there. It is also what their
  torque script computed at the commit read (its ``Kp_singular`` factor was
  commented out of its own J-PARSE class). With equal gains ``J_Pk =
  J_Pd``, so one inverse maps the whole command: one package call per tick
  (about 0.2 ms) instead of two;
- ``gamma = 0.2``: the authors' launch files. A caveat they do not discuss:
  gamma is relative to ``sigma_max`` of a 6 x n Jacobian whose rows mix
  m/rad (translation) and 1 (rotation), so at gamma = 0.2 some direction
  is "singular" at practically every posture (measured on 200 uniformly
  random postures inside the joint limits, wrapped to +-pi: 100 % for each
  of the Panda, the PUMA 560 and the UR5; 42 %, 56 % and 42 % for the
  position rows alone), and the command along the arm's weakest directions is always
  scaled down by ``r_i^2 < 1``: slower tracking there, by design;
- **the same posture task** (``core.osc.posture_acceleration``, n > 6 only)
  in J-PARSE's null space ``N`` (kinematic, as the authors', not
  dynamically consistent), **the same constraint layer** (``JointLimits``)
  and **the same dynamics compensation** (``A qdd + b + g``; ``OscTorque``
  forms it for every variant), with ``Jdot v`` subtracted as in every
  variant.
"""

# No ``from __future__ import annotations``: ``JParseParams`` is loaded from
# YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses
import warnings

import numpy as np
from jparse_robotics import JParseCore

from singularity_osc.core.validation import require_positive_fields


@dataclasses.dataclass
class JParseParams:
    """Parameters of the ``jparse`` variant (see the module docstring).

    Attributes:
        gamma: J-PARSE's threshold on ``sigma_i / sigma_max`` (0 < gamma <
            1; the authors' launch files: 0.2).
        singular_gain_position: J-PARSE's singular-direction gain on the
            translation rows (1: continuous at the threshold).
        singular_gain_angular: the same on the rotation rows.

    Raises:
        ValueError: a field is not a positive finite number, or gamma is not
            below 1 (naming the field).
    """

    gamma: float = 0.2
    singular_gain_position: float = 1.0
    singular_gain_angular: float = 1.0

    def __post_init__(self):
        require_positive_fields(self)
        if self.gamma >= 1.0:
            raise ValueError(f"JParseParams.gamma must be below 1, got {self.gamma!r}")


def jparse_inverse(
    J: np.ndarray, params: JParseParams
) -> tuple[np.ndarray, np.ndarray]:
    """``(J_P, N)`` of the task Jacobian ``J`` (6 x n, rows ``[v; w]``), from
    ``jparse_robotics.JParseCore(gamma).compute`` (translation rows first).

    The package builds its matrices with ``np.matrix``, which warns
    (``PendingDeprecationWarning``) on every call; that warning, and only
    it, is silenced here."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            message="the matrix subclass is not the recommended way",
            category=PendingDeprecationWarning,
        )
        J_P, N = JParseCore(gamma=params.gamma).compute(
            J,
            singular_direction_gain_position=params.singular_gain_position,
            singular_direction_gain_angular=params.singular_gain_angular,
            position_dimensions=3,
            angular_dimensions=3,
            return_nullspace=True,
        )
    return np.asarray(J_P, dtype=float), np.asarray(N, dtype=float)


def jparse_acceleration(
    J: np.ndarray, a: np.ndarray, params: JParseParams
) -> tuple[np.ndarray, np.ndarray]:
    """``qdd = J_P a`` and J-PARSE's null-space projector ``N``, for the
    task acceleration ``a = F* - Jdot v`` (6); a lower-priority acceleration
    enters as ``N qdd_2``."""
    J_P, N = jparse_inverse(J, params)
    return J_P @ a, N
