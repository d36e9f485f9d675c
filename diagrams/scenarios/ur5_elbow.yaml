# The paper's Type 1 experiment (section 3, Fig. 2) on the UR5 (models/ur5.py,
# example-robot-data's URDF as published).
# From "home", q = (0, -pi/2, pi/2, -pi/2, -pi/2, 0) (upper arm up, forearm
# forward, tool pointing down; task point tool0 at (-0.487, -0.109, 0.432) m),
# the task point is commanded outward along -X, sideways along -Y and up
# along +Z in turn, to goals outside the reachable workspace, with the
# initial orientation held. Each goal: move in 4 s (minimum jerk), hold 2 s,
# return in 4 s, hold 2 s; 36 s in all.
# Expected: the arm stretches to the workspace boundary (the elbow
# singularity, q3 = 0: Type 1, |d_s| ~ 0.13), settles there with a
# steady-state position error and retracts.
# Why these numbers:
# - 0.6 m along -X and +Z, 0.8 m along -Y: every goal beyond the boundary:
#   with the orientation held, the goal's wrist centre (0.0823 m above the
#   task point) would be 1.17 m, 1.12 m and 1.14 m from the shoulder point
#   (0, 0, d1 = 0.089 m), against 0.66 m at home, and no posture puts it
#   farther than 0.92 m (the largest of 20 000 random postures; 0.905 m
#   stretched);
# - 4 s moves: a minimum-jerk peak of 0.28 m/s (-X, +Z) and 0.38 m/s (-Y),
#   inside the UR5's 1 m/s task speed limit (models/ur5.py); the holds are
#   long enough to settle at the boundary and back home;
# - the joints stay inside the URDF's limits (+-2 pi; q3 +-pi);
# - paper_joint 3: the elbow.
# The controller parameters are the UR5's defaults (diagrams.controller).
name: ur5_elbow
description: UR5, Type 1 - goals outside the workspace along -X, -Y, +Z (the elbow stretched)
robot: ur5
q0: home
duration: 36.0
controller: paper
paper_joint: 3
trajectory:
- {type: move, offset: [-0.6, 0.0, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, -0.8, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.0, 0.6], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
