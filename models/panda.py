"""Registry entry of the Franka Panda (``panda.sdf``) and its special postures.

The DH table lives in ``panda.sdf``; the few lengths below are repeated only to
compute the singular postures in closed form. All are from frankaemika/docs
``source/dh-parameters.csv`` (Craig convention, row = joint index).
"""

from __future__ import annotations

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

# DH lengths [m] (frankaemika/docs dh-parameters.csv).
_D3 = 0.316  # row 3, d: shoulder to elbow along link 3
_A4 = 0.0825  # row 4, a: elbow offset
_A5 = -0.0825  # row 5, a: elbow offset back
_D5 = 0.384  # row 5, d: elbow to wrist along link 5
_A7 = 0.088  # row 7, a: offset of axis 7 from the wrist point

# Elbow angle at which the shoulder S (axes 1-3) and the wrist point W (axes 5,
# 6) are farthest apart: the two elbow offsets then line up with SW. With
# q5 = 0 this is the Panda's outstretched (Type 1) singularity; the other
# joints are free.
Q4_OUTSTRETCHED = -(math.atan(_A4 / _D3) + math.atan(-_A5 / _D5))


def axes137_q4_q6() -> tuple[float, float]:
    """(q4, q6) that put joint axis 7 on joint axis 1 when q1=q2=q3=q5=q7=0.

    With q1 = q2 = q3 = q5 = 0 the arm lies in the world x-z plane: axes 1 and
    3 are the world z axis, axes 4 and 6 are along -y. Let u(psi) = (sin psi,
    0, cos psi) be the in-plane unit vector at angle psi from +z towards +x.
    Following the DH chain:

    * frames 4 and 5: the forearm direction is z5 = u(-q4), and x5 = x4 =
      u(pi/2 - q4);
    * the wrist point W (origin of frames 5 and 6) has
      W_x = a4 + a5 cos q4 - d5 sin q4;
    * frame 6: x6 = u(pi/2 - q4 - q6); frame 7: z7 = u(pi - q4 - q6), and axis
      7 passes through O7 = W + a7 x6.

    Axis 7 lies on axis 1 if it is vertical and O7_x = 0. Pointing up
    (z7 = +z) needs q6 = pi - q4, and then x6 = -x, so W_x = a7:

        d5 sin q4 - a5 cos q4 = a4 - a7,
        i.e. R cos(q4 - delta) = a4 - a7,
        R = hypot(a5, d5), delta = atan2(d5, -a5),

    whose root inside the q4 limits is q4 = delta - acos((a4 - a7) / R)
    = -0.225631, q6 = 3.367223. (Pointing down, q6 = -q4 with W_x = -a7, has
    no root inside the q4 limits.) Axes 1, 3 and 7 are then collinear, so the
    columns of joints 1, 3 and 7 of the geometric Jacobian are equal: a Type 2
    singularity with q1, q3 and q7 free.
    """
    r = math.hypot(_A5, _D5)
    delta = math.atan2(_D5, -_A5)
    q4 = delta - math.acos((_A4 - _A7) / r)
    return q4, math.pi - q4


_Q4_AXES137, _Q6_AXES137 = axes137_q4_q6()

# franka_ros / libfranka "ready" posture; regular (sigma_min = 0.224).
Q_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
# Outstretched elbow (Type 1); q1, q2, q3, q6, q7 are arbitrary regular values.
Q_OUTSTRETCHED = (0.5, -0.6, 0.8, Q4_OUTSTRETCHED, 0.0, 1.0, 1.1)
# Axes 1, 3, 7 collinear (Type 2).
Q_AXES137 = (0.0, 0.0, 0.0, _Q4_AXES137, 0.0, _Q6_AXES137, 0.0)

_ALL = tuple(range(7))
_OUTSTRETCHED_NEAR = tuple(
    Q4_OUTSTRETCHED + 0.1 if i == 3 else q for i, q in enumerate(Q_OUTSTRETCHED)
)

SINGULAR_FAMILIES = {
    "outstretched": SingularFamily(
        "Type 1: q4 outstretched, q5 = 0",
        (3, 4),
        fixed_values({3: Q4_OUTSTRETCHED, 4: 0.0}),
    ),
    "axes137": SingularFamily(
        "Type 2: axes 1, 3, 7 collinear",
        (1, 3, 4, 5),
        fixed_values({1: 0.0, 4: 0.0, 3: _Q4_AXES137, 5: _Q6_AXES137}),
    ),
}

BENCH_POSES = {
    "regular": BenchPose(Q_READY, "ready"),
    "neighbourhood": BenchPose(
        _OUTSTRETCHED_NEAR, "outstretched, q4 = Q4_OUTSTRETCHED + 0.1"
    ),
    # The 1 ms time stepping would move the held arm off the exact
    # singularity within ~5 ticks: q4 and q5 are locked in the simulated
    # plant (the kernel search of the redundant arm then keeps running).
    "degenerate": BenchPose(
        Q_OUTSTRETCHED,
        "outstretched exact (redundant kernel search; q4, q5 locked)",
        locked_joints=(3, 4),
    ),
}

CLASSIFIER_WALKS = {
    "regular": ClassifierWalk(Q_READY, _ALL),
    "one_near(q4+0.05)": ClassifierWalk(
        tuple(q + 0.05 if i == 3 else q for i, q in enumerate(Q_OUTSTRETCHED)), _ALL
    ),
    # q4 = Q4_OUTSTRETCHED and q5 = 0 fixed keep the exact singularity.
    "outstretched_exact_cold": ClassifierWalk(Q_OUTSTRETCHED, (0, 1, 2, 5, 6)),
    "outstretched_exact_warm": ClassifierWalk(
        Q_OUTSTRETCHED, (0, 1, 2, 5, 6), warm=True
    ),
}

SPEC = RobotSpec(
    name="panda",
    model_file="panda.sdf",
    flange_frame="panda_link8",
    nominal_q=Q_READY,
    named_poses={
        "ready": Q_READY,
        "outstretched": Q_OUTSTRETCHED,
        "axes137": Q_AXES137,
    },
    mesh_packages=("example-robot-data",),
    description="Franka Emika Panda, 7 dof (Craig DH, Gaz et al. 2019 inertias)",
    singular_families=SINGULAR_FAMILIES,
    bench_poses=BENCH_POSES,
    classifier_walks=CLASSIFIER_WALKS,
    # 0.8 m along +x from ready in 2 s: into the outstretched neighbourhood.
    bench_tracking=BenchTracking(Q_READY, 2.0, offset=(0.8, 0.0, 0.0)),
    # frankaemika/docs control parameters: the torque rate limit 1000 N m/s
    # of every joint (the controller aborts above it); Cartesian speed
    # 1.7 m/s and 2.5 rad/s (ROBOT-PARAMETERS.md section 2.2).
    drive_limits=DriveLimits(task_speed=(1.7, 2.5), torque_rate=(1000.0,) * 7),
    # The neighbourhood threshold on the eigenvalues of Lambda^-1: of the
    # postures sampled uniformly within the joint limits with sigma_6 > 0.1,
    # 5.5 % have an eigenvalue <= 0.05 (0.1: 84 %; `singularity-osc survey
    # --robot panda --samples 20000`); the ready posture's smallest is 0.094.
    lambda_min=0.05,
)

register_robot(SPEC)
