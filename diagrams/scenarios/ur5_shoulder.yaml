# A Type 1 experiment at the UR5's shoulder singularity (models/ur5.py,
# example-robot-data's URDF as published), in the style of the paper's
# Type 1 experiment (section 3, Fig. 2): a goal outside the workspace, here
# past its inner boundary.
# The UR5's wrist centre (where the axes of joints 5 and 6 meet) never
# reaches the axis of joint 1: the offset d4 = 0.10915 m keeps it on or
# outside a cylinder of that radius about the axis. On the cylinder it lies
# in the plane through axis 1 parallel to axis 2: the shoulder singularity
# (models/ur5.py: shoulder_lock_q2), Type 1 by d_s (|d_s| = d4 v1^2, the
# same offset; tests/test_model_ur5.py).
# From "home" (tool pointing down, task point tool0 at (-0.487, -0.109,
# 0.432) m, the wrist centre 0.0823 m straight above it), the task point is
# commanded to the point of the axis of joint 1 at the same height, with the
# orientation held: move in 4 s (minimum jerk), hold 2 s, return in 4 s, hold
# 2 s; 12 s in all.
# Expected: the arm folds until the wrist centre meets the cylinder (the
# shoulder singularity), holds there with a steady-state position error of
# d4 and retracts.
# Why these numbers:
# - offset [0.4869, 0.1092, 0] m: from tool0 at home to the axis of joint 1
#   (x = y = 0 in the base frame), 0.499 m;
# - 4 s: a minimum-jerk peak of 0.23 m/s, inside the UR5's 1 m/s task speed
#   limit (models/ur5.py);
# - the joints stay inside the URDF's limits (+-2 pi; q3 +-pi: the elbow
#   folds from 1.57 to about 2.05 rad);
# - paper_joint 1: its rotation swings the wrist centre on a circle of radius
#   d4 about axis 1, the second-order motion d_s that makes this Type 1.
# The controller parameters are the UR5's defaults (diagrams.controller).
name: ur5_shoulder
description: UR5, Type 1 - a goal on the axis of joint 1 (the shoulder singularity, inner workspace boundary)
robot: ur5
q0: home
duration: 12.0
controller: paper
paper_joint: 1
trajectory:
- {type: move, offset: [0.4869, 0.1092, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
