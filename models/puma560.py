"""Registry entry of the PUMA 560 (``puma560.sdf``) and its singular postures.

The model uses Corke's standard DH (robotics-toolbox-python ``DH.Puma560``),
so his named postures ``qz``, ``qr``, ``qs``, ``qn`` mean the same arm here.
The singular postures below come in closed form from the DH lengths (see
``ROBOT-PARAMETERS.md`` §3.1); the test checks each against the SVD of the
plant's Jacobian.
"""

import math

from singularity_osc.models.registry import (
    BenchPose,
    BenchTracking,
    ClassifierWalk,
    DriveLimits,
    RobotSpec,
    SingularFamily,
    fixed_values,
    register_robot,
)

# DH lengths the closed forms need [m], as in puma560.sdf: standard DH of
# robotics-toolbox-python roboticstoolbox/models/DH/Puma560.py (a2, a3, d4).
A2 = 0.4318
A3 = 0.0203
D4 = 0.4318

# Elbow lock: a3 sin q3 + d4 cos q3 = 0, the wrist centre on the x2 line through
# the shoulder and elbow axes. This is the outstretched solution, -1.523818 rad;
# the folded one is Q3_ELBOW_LOCK + pi.
Q3_ELBOW_LOCK = math.atan2(-D4, A3)


def shoulder_lock_q3(q2: float, branch: int = 1) -> float:
    """The q3 [rad] that puts the wrist centre in the shoulder singularity.

    Solves a2 cos q2 + a3 cos(q2 + q3) - d4 sin(q2 + q3) = 0: the wrist
    centre's reach in the arm plane is zero, so it lies on the joint-2 axis
    line, d3 from axis 1. With phi = q2 + q3, a3 cos phi - d4 sin phi =
    r cos(phi - Q3_ELBOW_LOCK), r = hypot(a3, d4), hence
    phi = Q3_ELBOW_LOCK + branch * acos(-a2 cos q2 / r); a solution exists for
    every q2 because a2 < r.

    Args:
        q2: joint-2 angle [rad].
        branch: +1 or -1, which of the two solutions; the result is wrapped
            to [-pi, pi]. For q2 = 1.2, +1 gives -0.7826546.
    """
    if branch not in (1, -1):
        raise ValueError(f"branch must be +1 or -1, got {branch!r}")
    r = math.hypot(A3, D4)
    phi = Q3_ELBOW_LOCK + branch * math.acos(-A2 * math.cos(q2) / r)
    return math.remainder(phi - q2, 2 * math.pi)


# Corke's qn has q3 = +pi, outside his own q3 range [-225, 45] deg (the limits
# of puma560.sdf); -pi is the same posture inside it.
QN = (0.0, math.pi / 4, -math.pi, 0.0, math.pi / 4, 0.0)

NAMED_POSES = {
    # Corke's names (robotics-toolbox-python DH.Puma560). qz, qr and qs all
    # have q5 = 0, so they are wrist-singular; qn is regular (sigma_min 0.23).
    "qz": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "qr": (0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0),
    "qs": (0.0, 0.0, -math.pi / 2, 0.0, 0.0, 0.0),
    "qn": QN,
    # Singular test postures away from special values of the other joints.
    "elbow_lock": (0.3, 0.4, Q3_ELBOW_LOCK, 0.5, 0.7, -0.2),
    "wrist_lock": (0.3, 0.4, -0.9, 0.5, 0.0, -0.2),
    "shoulder_lock": (0.3, 1.2, shoulder_lock_q3(1.2), 0.5, 0.7, -0.2),
    # Elbow and wrist lock at once. With q4 = 0, z4 is parallel to the elbow
    # axis, so the locked wrist can still cancel the elbow's rotation: the
    # kernel is 2-D (two zero singular values). For other q4 it is 1-D.
    "elbow_wrist_double": (0.3, 0.4, Q3_ELBOW_LOCK, 0.0, 0.0, -0.2),
}


def _shoulder_lock(q, rng, q_lower, q_upper) -> None:
    """q3 = ``shoulder_lock_q3(q2)`` on a random branch inside the q3 limits
    (the other branch if it is not; the caller redraws the free joints, q2
    among them, if neither is)."""
    first = 1 if rng.random() < 0.5 else -1
    for branch in (first, -first):
        q3 = shoulder_lock_q3(float(q[1]), branch)
        if q_lower[2] <= q3 <= q_upper[2]:
            q[2] = q3
            return
    q[2] = shoulder_lock_q3(float(q[1]), first)


SINGULAR_FAMILIES = {
    "elbow_lock": SingularFamily(
        "Type 1: q3 = Q3_ELBOW_LOCK", (2,), fixed_values({2: Q3_ELBOW_LOCK})
    ),
    "wrist_lock": SingularFamily("Type 2: q5 = 0", (4,), fixed_values({4: 0.0})),
    "shoulder_lock": SingularFamily(
        "Type 1 by d_s (shoulder offset): q3 = shoulder_lock_q3(q2)",
        (2,),
        _shoulder_lock,
    ),
    "double": SingularFamily(
        "elbow and wrist lock with q4 = 0 (two zero singular values)",
        (2, 3, 4),
        fixed_values({2: Q3_ELBOW_LOCK, 3: 0.0, 4: 0.0}),
    ),
}

_ALL = tuple(range(6))
_ELBOW = NAMED_POSES["elbow_lock"]


def _with(q, index: int, value: float) -> tuple[float, ...]:
    return tuple(value if i == index else x for i, x in enumerate(q))


BENCH_POSES = {
    "regular": BenchPose(QN, "qn"),
    "neighbourhood": BenchPose(
        _with(_ELBOW, 2, Q3_ELBOW_LOCK + 0.05), "elbow_lock, q3 = Q3_ELBOW_LOCK + 0.05"
    ),
    "degenerate": BenchPose(
        NAMED_POSES["elbow_wrist_double"], "elbow_wrist_double (double zero)"
    ),
}

CLASSIFIER_WALKS = {
    "regular": ClassifierWalk(QN, _ALL),
    "one_near(q3+0.05)": ClassifierWalk(_with(_ELBOW, 2, Q3_ELBOW_LOCK + 0.05), _ALL),
    # The elbow lock family: q3 fixed, the others free (q5 away from 0).
    "one_at(elbow_lock)": ClassifierWalk(_ELBOW, (0, 1, 3, 4, 5)),
    # q3, q4 = 0, q5 = 0 fixed keep the double zero; the same walk cold and warm.
    "double_zero_cold": ClassifierWalk(NAMED_POSES["elbow_wrist_double"], (0, 1, 5)),
    "double_zero_warm": ClassifierWalk(
        NAMED_POSES["elbow_wrist_double"], (0, 1, 5), warm=True
    ),
}

register_robot(
    RobotSpec(
        name="puma560",
        model_file="puma560.sdf",
        flange_frame="puma_flange",
        nominal_q=QN,
        named_poses=NAMED_POSES,
        mesh_packages=("singularity_osc_puma560",),
        description=(
            "Unimation PUMA 560: Corke's standard DH and consensus dynamics, "
            "AKB motor inertias, 6 DoF"
        ),
        singular_families=SINGULAR_FAMILIES,
        bench_poses=BENCH_POSES,
        classifier_walks=CLASSIFIER_WALKS,
        # From the double zero, 0.1 m outward in 1 s and back in 1 s.
        bench_tracking=BenchTracking(
            NAMED_POSES["elbow_wrist_double"], 1.0, outward=0.1, back=True
        ),
        # No published torque-rate or Cartesian limits: our choice, 1 % of
        # each joint's torque limit per 1 ms tick (10 x the limit per
        # second) and 1.0 m/s, 2.0 rad/s of the task frame.
        drive_limits=DriveLimits(task_speed=(1.0, 2.0), torque_rate_per_limit=10.0),
        # The neighbourhood threshold on the eigenvalues of Lambda^-1: the heavy
        # motors make the PUMA's smallest eigenvalue 0.02-0.025 at regular
        # postures (qn: 0.024), so the Panda's 0.05 would put every posture in
        # the neighbourhood; of the sampled postures with sigma_6 > 0.1,
        # 0.1 % have one <= 0.005 (0.01: 17 %; `singularity-osc survey
        # --robot puma560 --samples 20000`).
        lambda_min=0.005,
    )
)
