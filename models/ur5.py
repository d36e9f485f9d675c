"""Registry entry of the Universal Robots UR5, from its published URDF.

No model file of ours: example-robot-data's ``ur5_robot.urdf`` is loaded as
published (``models.urdf`` adapts it for Drake at load time), welded at its
``base`` frame (the UR controller's base frame, DH frame 0), with ``tool0``
(DH frame 6) as the flange. Its joint, velocity and torque limits are the
URDF's ``<limit>``. The published wrist links' rotational inertias are much
larger than the real arm's (a known issue of the upstream description, later
fixed there); they are kept as published, for the simulated robot and the
controller's model alike.

The singular postures below come in closed form from Universal Robots'
standard DH table (the URDF's kinematics; the tests check both against an
independent DH product): ``det J = a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234)``.
"""

import math

from singularity_osc.models.registry import (
    BenchPose,
    BenchTracking,
    ClassifierWalk,
    DriveLimits,
    RobotSpec,
    SingularFamily,
    UrdfModel,
    fixed_values,
    register_robot,
)

# UR5 standard DH lengths [m] (Universal Robots; example-robot-data's URDF).
A2 = -0.425
A3 = -0.39225
D5 = 0.09465


def shoulder_lock_q2(q3: float, q4: float, branch: int = 0) -> float:
    """The q2 [rad] of the shoulder singularity, given q3 and q4.

    Solves ``a2 c2 + a3 c23 + d5 s234 = 0``, i.e. ``c2 P + s2 Q = 0`` with
    ``P = a2 + a3 c3 + d5 s34``, ``Q = d5 c34 - a3 s3``: the wrist centre in
    the plane through joint axis 1 parallel to axis 2 (it never reaches axis
    1 itself: it stays d4 from it). ``branch`` 0 or 1 picks one of the two
    solutions (pi apart), wrapped to [-pi, pi].
    """
    if branch not in (0, 1):
        raise ValueError(f"branch must be 0 or 1, got {branch!r}")
    P = A2 + A3 * math.cos(q3) + D5 * math.sin(q3 + q4)
    Q = D5 * math.cos(q3 + q4) - A3 * math.sin(q3)
    return math.remainder(math.atan2(-P, Q) + branch * math.pi, 2 * math.pi)


def _shoulder_lock(q, rng, q_lower, q_upper) -> None:
    """q2 = ``shoulder_lock_q2(q3, q4)`` on a random branch inside the q2
    limits (the other branch if it is not)."""
    first = int(rng.random() < 0.5)
    for branch in (first, 1 - first):
        q2 = shoulder_lock_q2(float(q[2]), float(q[3]), branch)
        if q_lower[1] <= q2 <= q_upper[1]:
            q[1] = q2
            return
    q[1] = shoulder_lock_q2(float(q[2]), float(q[3]), first)


# A regular posture: upper arm up, forearm forward, wrist down.
HOME = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
_WRIST = (0.3, -1.2, 1.5, -0.8, 0.0, 0.4)
_ELBOW = (0.3, -0.9, 0.0, -0.6, 1.2, 0.4)
_SHOULDER = (0.3, shoulder_lock_q2(1.2, -0.5), 1.2, -0.5, 1.0, 0.4)
_DOUBLE = (0.3, -0.9, 0.0, -math.pi / 2, 0.0, 0.4)
_ALL = tuple(range(6))


def _with(q, index: int, value: float) -> tuple[float, ...]:
    return tuple(value if i == index else x for i, x in enumerate(q))


NAMED_POSES = {
    "home": HOME,
    # Axes 4 and 6 parallel (q5 = 0): Type 2.
    "wrist_lock": _WRIST,
    # The arm stretched (q3 = 0): Type 1.
    "elbow_lock": _ELBOW,
    # The wrist centre in the plane of axes 1 and 2: Type 1 by d_s, because
    # of the d4 offset (as the PUMA's shoulder).
    "shoulder_lock": _SHOULDER,
    # Elbow and wrist at once with q4 = -pi/2: two zero singular values (for
    # other q4 the wrist still supplies what the elbow lost: only one).
    "elbow_wrist_double": _DOUBLE,
}

SINGULAR_FAMILIES = {
    "wrist_lock": SingularFamily("Type 2: q5 = 0", (4,), fixed_values({4: 0.0})),
    "elbow_lock": SingularFamily("Type 1: q3 = 0", (2,), fixed_values({2: 0.0})),
    "shoulder_lock": SingularFamily(
        "Type 1 by d_s (wrist offset d4): q2 = shoulder_lock_q2(q3, q4)",
        (1,),
        _shoulder_lock,
    ),
    "double": SingularFamily(
        "elbow and wrist lock with q4 = -pi/2 (two zero singular values)",
        (2, 3, 4),
        fixed_values({2: 0.0, 3: -math.pi / 2, 4: 0.0}),
    ),
}

BENCH_POSES = {
    "regular": BenchPose(HOME, "home"),
    "neighbourhood": BenchPose(_with(_ELBOW, 2, 0.05), "elbow_lock, q3 = 0.05"),
    "degenerate": BenchPose(_DOUBLE, "elbow_wrist_double (double zero)"),
}

CLASSIFIER_WALKS = {
    "regular": ClassifierWalk(HOME, _ALL),
    "one_near(q3+0.05)": ClassifierWalk(_with(_ELBOW, 2, 0.05), _ALL),
    "one_at(elbow_lock)": ClassifierWalk(_ELBOW, (0, 1, 3, 4, 5)),
    "double_zero_cold": ClassifierWalk(_DOUBLE, (0, 1, 5)),
    "double_zero_warm": ClassifierWalk(_DOUBLE, (0, 1, 5), warm=True),
}

register_robot(
    RobotSpec(
        name="ur5",
        model_file=None,
        urdf=UrdfModel(
            package="example-robot-data",
            path="robots/ur_description/urdf/ur5_robot.urdf",
            base_frame="base",
        ),
        flange_frame="tool0",
        nominal_q=HOME,
        named_poses=NAMED_POSES,
        mesh_packages=("example-robot-data",),
        description="Universal Robots UR5, 6 DoF (example-robot-data URDF, as "
        "published)",
        singular_families=SINGULAR_FAMILIES,
        bench_poses=BENCH_POSES,
        classifier_walks=CLASSIFIER_WALKS,
        # From the double zero, 0.1 m outward in 1 s and back in 1 s.
        bench_tracking=BenchTracking(_DOUBLE, 1.0, outward=0.1, back=True),
        # Not in the URDF: our choice, as for the PUMA: 1 % of each joint's
        # torque limit per 1 ms tick; 1.0 m/s and 2.0 rad/s of the task frame.
        drive_limits=DriveLimits(task_speed=(1.0, 2.0), torque_rate_per_limit=10.0),
        # The neighbourhood threshold on the eigenvalues of Lambda^-1: among
        # sampled postures with sigma_6 > 0.1, 1.0 % have an eigenvalue
        # <= 0.02 (0.05: 22 %; `singularity-osc survey --robot ur5 --samples
        # 20000`).
        lambda_min=0.02,
    )
)
