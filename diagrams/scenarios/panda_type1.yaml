# Paper section 3, Type 1 experiment (Fig. 2; reading notes section 7.1).
# From the "ready" posture the task point is commanded along +X, +Y, -Y and +Z
# in turn, to goals outside the reachable workspace (0.8 m along X and Y, 0.6 m
# along Z: from "ready" with the flange pointing down, the highest reachable
# point is about 0.36 m up), with the initial orientation held. Each goal:
# move in 4 s (minimum jerk, peak 0.3 m/s), hold 2 s, return in 4 s, hold 2 s;
# 48 s in all. Expected: the arm stretches to the workspace boundary (the
# outstretched-elbow Type 1 singularity), settles there with a steady-state
# position error and retracts; joint 4 torque stays smooth with the strategy
# and spikes without it.
# Why these numbers: 0.8 m along X and Y and 0.6 m along Z put every goal
# beyond the boundary (the paper's "outside the reachable workspace");
# 4 s moves give a 0.3 m/s peak, well inside Franka's 1.7 m/s; the holds are
# long enough to settle at the boundary and back home. The controller
# parameters are the Panda's defaults (diagrams.controller).
name: panda_type1
description: Panda, Type 1 - straight-line goals outside the workspace in +X, +Y, -Y, +Z
robot: panda
q0: ready
duration: 48.0
controller: paper
paper_joint: 4
trajectory:
- {type: move, offset: [0.8, 0.0, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.8, 0.0], duration: 4.0}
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
